"""Per-joint DQ factors of a fixed-base tree in joint-axis frames, for the fast DQGP paths.

Every movable joint frame X_i is replaced by X'_i = X_i Q_i, with Q_i a constant unit quaternion
that takes k (the z axis) onto the joint's unit axis u_i. Because exp(theta u/2) Q = Q exp(theta k/2)
when Q k Q* = u, every joint then moves about (or along) its own z axis:

    X'_i = X'_par (A'_i) exp(theta_i k / 2)        revolute,   A'_i = Q_par* A_i Q_i,
    X'_i = X'_par (A'_i) (1 + eps theta_i k / 2)   prismatic,

with A_i = ``model.jointPlacements[i]`` as a unit DQ and Q_world = 1. A site s (placement p_s on
joint i) is x_s = X_i p_s = X'_i p'_s with p'_s = Q_i* p_s. World poses of the sites are unchanged;
only the intermediate joint frames are re-oriented, so the DOF axis in its own frame is e_z
(revolute: omega_z, row 2 of vec6) or eps e_z (prismatic: v_z, row 5).

Adjoint matrices act on vec6 = [omega; v] (6x6); Ad(x*) = Pi Ad(x)^T Pi with Pi the swap of the
two 3-blocks (Ad(x) = [[R, 0], [S(p) R, R]]). For the local factor L'_i = c A'_i + s B'_i
(B'_i = A'_i k or A'_i eps k/2; (c, s) = (cos theta/2, sin theta/2) or (1, theta)), Ad(L') is
quadratic in (c, s), hence linear in (1, cos theta, sin theta) or (1, theta):

    Ad(L'_i*) = C0_i + f1 C1_i + f2 C2_i,   (f1, f2) = (cos theta, sin theta) or (theta, 0),

and, split into constant and joint parts, Ad(L'_i*) = Ad(exp*) Ad(A'_i*): a rotation by -theta about
z of both 3-blocks, or the shear v -> v - theta e_z x omega. The coefficient matrices come from the
bilinear adjoint tensor (DQ products of basis elements), so they are DQ algebra, not Pinocchio.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from wbcvfi.dq import algebra as dqa
from wbcvfi.errors import WbcvfiError
from wbcvfi.kinematics.batch_tensors import adjoint_tensor
from wbcvfi.kinematics.model import Site

__all__ = ["JointFactors", "SWAP", "swap_transpose"]

SWAP = np.array([3, 4, 5, 0, 1, 2])
"""Pi as an index map: (Pi h)[r] = h[SWAP[r]]."""

_T64 = adjoint_tensor(False)


def swap_transpose(M: np.ndarray) -> np.ndarray:
    """Pi M^T Pi for (..., 6, 6): Ad(x*) from Ad(x)."""
    return M.swapaxes(-1, -2)[..., SWAP, :][..., SWAP]


def _adjoint_bilinear(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Symmetrised bilinear form of Ad: (Ad(a, b) + Ad(b, a))/2 as (..., 6, 6); Ad(x) = _adjoint_bilinear(x, x)."""
    ab = (a[..., :, None] * b[..., None, :]).reshape(a.shape[:-1] + (64,))
    return (ab @ _T64).reshape(a.shape[:-1] + (6, 6))


def _rotation_k_to(u: np.ndarray) -> np.ndarray:
    """Unit quaternion r with r k r* = u (u a unit 3-vector); the shortest rotation."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.clip(z @ u, -1.0, 1.0))
    if c > 1.0 - 1e-15:
        return np.array([1.0, 0.0, 0.0, 0.0])
    if c < -1.0 + 1e-15:
        return np.array([0.0, 1.0, 0.0, 0.0])  # half turn about x
    axis = np.cross(z, u)
    axis /= np.linalg.norm(axis)
    angle = np.arctan2(np.linalg.norm(np.cross(z, u)), c)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


class JointFactors:
    """Constant per-joint and per-site factors of a fixed-base :class:`~wbcvfi.kinematics.BatchKinematics`.

    Attributes (n movable joints, movable index c = DOF index, joint id ``joints[c]``):

    - ``parent`` (n,): movable index of the parent joint, -1 for the world;
    - ``revolute`` (n,) bool; ``axis_row`` (n,): 2 (omega_z) or 5 (v_z), the DOF's row in its frame;
    - ``coefficients`` (n, 3, 6, 6): C0, C1, C2 of Ad(L'*) (module docstring);
    - ``constant`` (n, 6, 6): Ad(A'*), the constant part;
    - ``site_joint`` (k,): movable index of each site's joint; ``site_adjoint`` (k, 6, 6): Ad(p'_s*).
    """

    def __init__(self, kin, sites: Sequence[Site]) -> None:
        if kin.floating_root:
            raise WbcvfiError("JointFactors needs a fixed-base BatchKinematics")
        m = kin.model
        mv = [int(i) for i in kin._movable]
        self.n = n = len(mv)
        self.joints = np.array(mv, dtype=int)
        index = {j: c for c, j in enumerate(mv)}
        self.parent = np.array([index.get(int(kin.parents[j]), -1) for j in mv], dtype=int)
        self.revolute = kin._revolute.copy()
        self.axis_row = np.where(self.revolute, 2, 5)
        Q = np.zeros((n, 8))
        for c in range(n):
            xi = kin._xi_loc[c]
            u = xi[:3] if self.revolute[c] else xi[3:]
            Q[c] = dqa.dq(_rotation_k_to(u / np.linalg.norm(u)), np.zeros(4))
        self.rotations = Q
        k_rev = dqa.dq(np.array([0.0, 0, 0, 1]), np.zeros(4))
        k_pri = dqa.dq(np.zeros(4), np.array([0.0, 0, 0, 0.5]))
        A = np.zeros((n, 8))
        for c, j in enumerate(mv):
            Qp = Q[self.parent[c]] if self.parent[c] >= 0 else dqa.identity()
            A[c] = dqa.mul(dqa.mul(dqa.conj(Qp), dqa.from_se3(m.jointPlacements[j])), Q[c])
        B = dqa.mul(A, np.where(self.revolute[:, None], k_rev, k_pri))
        AA, AB, BB = _adjoint_bilinear(A, A), _adjoint_bilinear(A, B), _adjoint_bilinear(B, B)
        rev = self.revolute[:, None, None]
        C = np.stack([np.where(rev, 0.5 * (AA + BB), AA), np.where(rev, 0.5 * (AA - BB), 2.0 * AB),
                      np.where(rev, AB, 0.0)], axis=1)  # Ad(L') = C0 + f1 C1 + f2 C2
        self.coefficients = np.ascontiguousarray(swap_transpose(C))
        self.constant = np.ascontiguousarray(swap_transpose(AA))
        self._qidx = kin._qidx.copy()
        self._unbounded = kin._unbounded.copy()
        self._direct = bool(kin._direct_angles)
        self.site_joint = np.array([index[s.joint] if s.joint in index else -1 for s in sites], dtype=int)
        if (self.site_joint < 0).any():
            raise WbcvfiError("JointFactors: every site must sit on a movable joint")
        P = np.array([dqa.mul(dqa.conj(Q[c]), s.placement) for c, s in zip(self.site_joint, sites)]).reshape(-1, 8)
        self.site_adjoint = np.ascontiguousarray(swap_transpose(_adjoint_bilinear(P, P)))

    def angles(self, q: np.ndarray) -> np.ndarray:
        """Joint coordinates theta (N, n) from q (N, nq): angles [rad] or displacements [m];
        unbounded revolute joints (cos, sin) give atan2(sin, cos)."""
        if self._direct:
            return q
        theta = q[:, self._qidx]
        if self._unbounded.any():
            u = self._qidx[self._unbounded]
            theta[:, self._unbounded] = np.arctan2(q[:, u + 1], q[:, u])
        return theta

    def local_adjoint(self, theta: np.ndarray) -> np.ndarray:
        """Ad(L'_i*) (N, n, 6, 6) from the coefficient form (reference for tests)."""
        f1 = np.where(self.revolute, np.cos(theta), theta)
        f2 = np.where(self.revolute, np.sin(theta), 0.0)
        C = self.coefficients
        return C[:, 0] + f1[..., None, None] * C[:, 1] + f2[..., None, None] * C[:, 2]
