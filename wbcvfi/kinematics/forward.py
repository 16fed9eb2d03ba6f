"""DQ forward kinematics of chains and trees of 1-DOF joints (thesis App. A: x_i = x_parent x_placement exp(q xi / 2)).

Each joint's local factor x_placement_i exp(q_i xi_i / 2) = c_i A_i + s_i B_i (c, s = cos, sin of q_i / 2,
or 1, q_i for a prismatic joint) is linear in (c, s), so its Hamilton matrix is c H+8(A) + s H+8(B);
the products over each joint's ancestors are taken by pointer doubling, ceil(log2(depth)) batched
matrix products. Built only where it applies (every joint 1-DOF revolute or prismatic with a constant
axis) and checked against Pinocchio's placements at two random configurations when built.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from wbcvfi.dq import algebra as dqa

__all__ = ["DQJointPoses"]


class DQJointPoses:
    """``poses(q)`` -> world poses (njoints, 8) of all joint frames (index 0: the world), either sign."""

    def __init__(self, tables: tuple[Any, ...]) -> None:
        self.tables = tables

    @classmethod
    def build(cls, model: pin.Model, xi_local: np.ndarray) -> "DQJointPoses | None":
        """The DQ forward kinematics of ``model``, or None (then read Pinocchio's joint placements).

        Used when every joint 1..njoints-1 is a 1-DOF revolute or prismatic joint with a constant axis; the
        result is checked against Pinocchio at two random configurations.
        """
        m = model
        nj = m.njoints
        if nj < 2 or m.nv == 0:
            return None
        A = np.zeros((nj - 1, 8))
        B = np.zeros((nj - 1, 8))
        qidx = np.zeros(nj - 1, dtype=int)
        prismatic = np.zeros(nj - 1, dtype=bool)
        for i in range(1, nj):
            jm = m.joints[i]
            if jm.nq != 1 or jm.nv != 1:
                return None
            xi = xi_local[jm.idx_v]
            ang, lin = xi[1:4], xi[5:8]
            P = dqa.from_se3(m.jointPlacements[i])
            if np.linalg.norm(lin) == 0.0 and abs(np.linalg.norm(ang) - 1.0) < 1e-12:
                u = np.zeros(8)
                u[1:4] = ang  # exp(q xi / 2) = cos(q/2) + sin(q/2) u
            elif np.linalg.norm(ang) == 0.0 and abs(np.linalg.norm(lin) - 1.0) < 1e-12:
                u = np.zeros(8)
                u[5:8] = 0.5 * lin  # exp(q xi / 2) = 1 + eps (q/2) u
                prismatic[i - 1] = True
            else:
                return None
            A[i - 1], B[i - 1] = P, dqa.mul(P, u)
            qidx[i - 1] = jm.idx_q
        anc = np.array([int(p) for p in m.parents])
        anc[0] = 0
        rounds = []
        while np.any(anc[1:] != 0):
            rounds.append(anc.copy())
            anc = np.where(anc == 0, 0, anc[anc])
        HAB = np.stack([dqa.hamiplus8(A), dqa.hamiplus8(B)], axis=1).reshape(nj - 1, 2, 64)
        Hp = np.zeros((nj, 8, 8))
        Hp[0] = np.eye(8)
        fk = cls((np.ascontiguousarray(HAB), qidx, None if np.array_equal(qidx, np.arange(nj - 1)) else qidx,
                    np.flatnonzero(prismatic) if prismatic.any() else None, rounds, Hp, np.zeros((nj - 1, 1, 2))))
        d = m.createData()
        rng = np.random.default_rng(12345)  # a local generator: the global random state is left alone
        for _ in range(2):
            q = rng.uniform(-2.0, 2.0, m.nq)  # 1-DOF joints only here: any vector is a configuration
            pin.forwardKinematics(m, d, q)
            ref = np.array([M.homogeneous for M in d.oMi])
            ref = dqa.from_matrix(ref[:, :3, :3], ref[:, :3, 3])
            X = fk(q)
            if not np.allclose(X * np.copysign(1.0, X[:, :1]), ref, atol=1e-9):
                return None
        return fk

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """World poses (njoints, 8) of the joint frames by the DQ product of the local factors."""
        HAB, _, qidx, prismatic, rounds, Hp, cs = self.tables
        theta = q if qidx is None else q[qidx]
        h = theta * 0.5
        np.cos(h, out=cs[:, 0, 0])
        np.sin(h, out=cs[:, 0, 1])
        if prismatic is not None:
            cs[prismatic, 0, 0] = 1.0
            cs[prismatic, 0, 1] = theta[prismatic]
        np.matmul(cs, HAB, out=Hp[1:].reshape(-1, 1, 64))  # H+8(c A + s B) = c H+8(A) + s H+8(B)
        H = Hp
        for anc in rounds:  # H+8(a b) = H+8(a) H+8(b): products over ancestors by pointer doubling
            H = H.take(anc, axis=0) @ H
        return H[:, :, 0]  # H+8(x) e_0 = x (either sign: see _poses)
