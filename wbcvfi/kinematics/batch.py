"""Batched DQ forward kinematics and pose / twist Jacobians for many configurations at once.

Everything is computed in DQ algebra from the model's joint placements (``model.jointPlacements``),
the joints' constant motion axes and ``model.parents``; Pinocchio is only asked for the model.
Arrays carry a leading sample axis: q (N, nq), v (N, nv); poses (N, k, 8); Jacobians (N, k, r, n).
A single sample (nq,) gives results without the sample axis.

Forward kinematics (one DQ product per joint, vectorised over samples):

    x_i = x_parent(i) X_placement_i X_joint(q_i),
    X_joint = cos(q/2) + sin(q/2) u        (revolute about the unit axis u, a pure quaternion),
    X_joint = 1 + eps (q/2) u              (prismatic along u),

so the local factor is L_i = c0 A_i + c1 B_i with constant A_i = X_placement_i and
B_i = X_placement_i u (or X_placement_i eps u / 2) and (c0, c1) = (cos q/2, sin q/2) or (1, q).
The products along the tree are taken either joint by joint (``method="loop"``, N large) or by
pointer doubling over the ancestors (``method="doubling"``: ceil(log2(depth)) rounds, each a
single vectorised DQ product over all joints; fewer numpy calls when N is small).

Jacobians (thesis (5.2), (5.61), DQ Robotics conventions):

- world motion axis of DOF k (a pure DQ, vec6 = [omega; v at the world origin]):
  xi_k = Ad(x_joint(k)) xi_k^loc (A.11);
- pose Jacobian of a site s: J_x = 1/2 H-8(x_s) [xi_1 ... xi_n] (columns of non-supporting DOFs zero),
  J_x_dot = 1/2 H-8(x_s_dot) Xi + 1/2 H-8(x_s) Xi_dot with Xi_dot_k = T_joint(k) x xi_k and
  x_s_dot = 1/2 T_joint(s) x_s (T = world twist of a joint frame);
- body-frame twist Jacobian (5.2), rows [omega; v] in the site frame:
  J_xi = 2 I6 H+8(x_s*) J_x, whose column k equals vec6(Ad(x_s*) xi_k) = vec6(x_s* xi_k x_s)
  (since 2 x* (1/2 xi x) = x* xi x); this adjoint form is what is evaluated;
- its derivative: d/dt Ad(x_s*) xi_k = Ad(x_s*)((T_joint(k) - T_s) x xi_k), hence column k of
  J_xi_dot is (W_k - V_s) x J_xi[:, k] with W_k = Ad(x_s*) T_joint(k) and V_s = J_xi q_dot the
  site's body twist; equal to (5.61) 2 I6 (H+8(x_dot*) J_x + H+8(x*) J_x_dot) (tests check both
  against finite differences and the single-sample :class:`~wbcvfi.kinematics.Kinematics`).

Supported joints: 1-DOF revolute / prismatic with a constant axis (aligned or unaligned), and
unbounded revolute joints (nq = 2, q = (cos, sin)). With ``floating_root=True`` a free-flyer root
joint is allowed and becomes the reference frame: poses and Jacobians are then relative to the
root joint frame and q, v are the remaining joint coordinates (used by the floating-base DQGP).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pinocchio as pin

from wbcvfi.dq import algebra as dqa
from wbcvfi.errors import ShapeError, UnknownNameError, WbcvfiError
from wbcvfi.kinematics.batch_tensors import AD as _AD
from wbcvfi.kinematics.batch_tensors import TWIST as _TWIST
from wbcvfi.kinematics.batch_tensors import ad6, inverse_adjoint6, motion_cross
from wbcvfi.kinematics.batch_tensors import embed_twist as _embed
from wbcvfi.kinematics.batch_tensors import outer as _outer
from wbcvfi.kinematics.model import Site

__all__ = ["BatchKinematics", "MotionState", "ad6", "inverse_adjoint6", "motion_cross", "com_sites"]

_SMALL_BATCH = 16  # below this many samples the doubling product is used by default


def com_sites(model: pin.Model) -> list[Site]:
    """One site per body with non-zero mass at its centre of mass, axes parallel to the joint frame."""
    out = []
    for i in range(1, model.njoints):
        Y = model.inertias[i]
        if Y.mass <= 0.0:
            continue
        out.append(Site(f"com:{model.names[i]}", i, dqa.from_translation(np.asarray(Y.lever))))
    return out


@dataclass
class MotionState:
    """Joint-level quantities of one batched evaluation (N samples).

    X: world poses of all joint frames (N, njoints, 8) (index 0: world, identity);
    Xi: world motion axes of the DOFs as vec6 [omega; v] (N, n, 6);
    T: world twists of all joint frames as vec6 (N, njoints, 6), or None without velocities.
    """

    X: np.ndarray
    Xi: np.ndarray
    T: np.ndarray | None


@dataclass(frozen=True)
class _SiteTable:
    joint: np.ndarray  # (k,) joint id of each site
    right: np.ndarray  # (k, 8, 8): vec8(x_joint p) = right[s] @ vec8(x_joint), i.e. H-8(p)
    mask: np.ndarray  # (k, 1, n): 1 where DOF supports the site
    mask2: np.ndarray  # (k, 1, 2n): mask twice, for [J | J_dot]


class BatchKinematics:
    """Batched DQ kinematics of a ``pinocchio.Model`` (see module docstring).

    Attributes: ``nq``, ``nv`` (= n, the number of DOFs covered), ``njoints``, ``parents``.
    """

    def __init__(self, model: pin.Model, *, floating_root: bool = False) -> None:
        self.model = model
        self.floating_root = bool(floating_root)
        nj = model.njoints
        self.njoints = nj
        self.parents = np.array([int(p) for p in model.parents])
        first = 1
        if nj > 1 and model.joints[1].shortname() == "JointModelFreeFlyer":
            if not floating_root:
                raise WbcvfiError(
                    "model has a free-flyer root joint: use BatchKinematics(model, floating_root=True) "
                    "(poses relative to the root) or wbcvfi.dynamics.FloatingBaseDQGP"
                )
            first = 2
        elif floating_root:
            raise WbcvfiError("floating_root=True needs a model whose joint 1 is a JointModelFreeFlyer")
        self._fixed = set(range(first))  # joint frames held at the identity (world, and the root if floating)
        self._q_off = model.joints[1].nq if first == 2 else 0
        self._v_off = model.joints[1].nv if first == 2 else 0
        self.nq = model.nq - self._q_off
        self.nv = model.nv - self._v_off
        self._movable = list(range(first, nj))
        self._setup_joints()
        self._setup_doubling()
        mask = np.zeros((nj, self.nv))
        for i in self._movable:
            for j in model.supports[i]:
                if j >= first:
                    mask[i, self._dof[j]] = 1.0
        self._joint_mask = mask  # (nj, n): DOF k moves joint frame i
        # world axes: Xi_k = reshape(outer(X_joint(k)) @ AD, (6, 6)) @ xi_loc_k  ->  one (32, 6) tensor per DOF
        self._xi_tensor = np.einsum("kab,nb->nka", _AD.reshape(32, 6, 6), self._xi_loc)
        self._site_tables: dict[tuple, _SiteTable] = {}
        self._com_sites = com_sites(model)

    # ------------------------------------------------------------------ setup
    def _setup_joints(self) -> None:
        m = self.model
        d = m.createData()
        lo, hi = -np.ones(m.nq), np.ones(m.nq)
        qa, qb = pin.randomConfiguration(m, lo, hi), pin.randomConfiguration(m, lo, hi)
        pin.forwardKinematics(m, d, qa)
        Sa = {i: np.array(d.joints[i].S).reshape(6, -1).copy() for i in map(int, self._movable)}
        pin.forwardKinematics(m, d, qb)
        n = len(self._movable)
        self._dof = {}
        self._xi_loc = np.zeros((n, 6))
        K = np.zeros((n, 2, 8))
        self._qidx = np.zeros(n, dtype=int)
        self._unbounded = np.zeros(n, dtype=bool)
        self._revolute = np.zeros(n, dtype=bool)
        for c, i in enumerate(self._movable):
            jm = m.joints[i]
            S = np.array(d.joints[i].S).reshape(6, -1)
            if jm.nv != 1 or jm.nq not in (1, 2) or not np.allclose(S, Sa[i], atol=1e-12):
                raise WbcvfiError(
                    f"joint {m.names[i]!r} ({jm.shortname()}) is not supported by the batched DQ kinematics: "
                    "only 1-DOF revolute/prismatic joints with a constant axis (and a free-flyer root)"
                )
            lin, ang = S[:3, 0], S[3:, 0]
            A = dqa.from_se3(m.jointPlacements[i])
            if np.linalg.norm(lin) < 1e-12 and abs(np.linalg.norm(ang) - 1.0) < 1e-9:
                self._revolute[c] = True
                u = dqa.dq(dqa.pure3(ang), np.zeros(4))
            elif np.linalg.norm(ang) < 1e-12 and abs(np.linalg.norm(lin) - 1.0) < 1e-9 and jm.nq == 1:
                u = dqa.dq(np.zeros(4), dqa.pure3(0.5 * lin))
            else:
                raise WbcvfiError(f"joint {m.names[i]!r} ({jm.shortname()}): motion axis {S[:, 0]} is neither "
                                  "a unit rotation nor a unit translation")
            K[c, 0], K[c, 1] = A, dqa.mul(A, u)
            self._xi_loc[c, :3], self._xi_loc[c, 3:] = ang, lin
            self._dof[i] = jm.idx_v - self._v_off
            self._qidx[c] = jm.idx_q - self._q_off
            self._unbounded[c] = jm.nq == 2
        self._K = K
        # right-multiplication matrices [H-8(A)^T | H-8(B)^T] (8, 16) of the loop method
        self._HK = np.ascontiguousarray(np.concatenate([(dqa.haminus8(K[:, 0])).swapaxes(-1, -2),
                                                        (dqa.haminus8(K[:, 1])).swapaxes(-1, -2)], axis=-1))
        self._all_revolute = bool(self._revolute.all()) and not self._unbounded.any()
        self._direct_angles = not self._unbounded.any() and np.array_equal(self._qidx, np.arange(self.nq))
        self._dof_joint = np.array([i for i in self._movable])  # DOF k belongs to joint _dof_joint[k]
        order = np.argsort([self._dof[i] for i in self._movable])
        if not np.array_equal(order, np.arange(n)):
            raise WbcvfiError("joint velocity indices are not in joint order; unsupported model layout")

    def _setup_doubling(self) -> None:
        """Ancestor maps of the pointer-doubling rounds, R[j] <- R[anc[j]] R[j] for all j at once.

        Fixed frames (world, floating root) map to slot 0, which holds the identity, so frames whose
        product is complete are multiplied by 1 and stay unchanged.
        """
        anc = self.parents.copy()
        for f in self._fixed:
            anc[f] = 0
        self._rounds: list[np.ndarray] = []
        while any(anc[j] not in self._fixed for j in self._movable):
            self._rounds.append(anc.copy())
            anc = np.where(np.isin(anc, list(self._fixed)), 0, anc[anc])

    # --------------------------------------------------------------- helpers
    def _batch(self, a: np.ndarray, size: int, name: str) -> tuple[np.ndarray, bool]:
        a = np.asarray(a, dtype=float)
        if a.ndim == 1:
            a, single = a[None, :], True
        elif a.ndim == 2:
            single = False
        else:
            raise ShapeError(f"{name} must have shape ({size},) or (N, {size}), got {a.shape}")
        if a.shape[-1] != size:
            raise ShapeError(f"{name} must have shape ({size},) or (N, {size}), got {a.shape}")
        return a, single

    def sites(self, sites: Sequence[Site | str | int] | None = None) -> list[Site]:
        """Resolve frame names / ids / :class:`Site` objects; ``None`` gives the body CoM sites."""
        if sites is None:
            return list(self._com_sites)
        out = []
        for s in sites:
            if isinstance(s, Site):
                out.append(s)
                continue
            if isinstance(s, (int, np.integer)):
                if not 0 <= int(s) < self.model.nframes:
                    raise UnknownNameError("frame id", s, [str(i) for i in range(self.model.nframes)])
                f = self.model.frames[int(s)]
            else:
                if not self.model.existFrame(str(s)):
                    raise UnknownNameError("frame", s, [f.name for f in self.model.frames])
                f = self.model.frames[self.model.getFrameId(str(s))]
            out.append(Site(f.name, int(f.parentJoint), dqa.from_se3(f.placement)))
        return out

    def _table(self, sites: Sequence[Site]) -> _SiteTable:
        key = tuple((s.joint, s.placement.tobytes()) for s in sites)
        tab = self._site_tables.get(key)
        if tab is None:
            for s in sites:
                if self.floating_root and s.joint == 0:
                    raise WbcvfiError(f"site {s.name!r} is on the world joint, which is not attached to the floating root")
            joint = np.array([s.joint for s in sites], dtype=int)
            right = np.stack([dqa.haminus8(s.placement) for s in sites])
            mask = self._joint_mask[joint][:, None, :]
            tab = _SiteTable(joint, right, mask, np.concatenate([mask, mask], axis=-1))
            self._site_tables[key] = tab
        return tab

    # ------------------------------------------------------------ kinematics
    def local_transforms(self, q: np.ndarray) -> np.ndarray:
        """X_placement_i X_joint(q_i) for every movable joint: (N, n, 8)."""
        c0, c1 = self._coefficients(q)
        return c0[..., None] * self._K[:, 0] + c1[..., None] * self._K[:, 1]

    def _coefficients(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(c0, c1) (N, n) with X_placement X_joint(q) = c0 A + c1 B: (cos q/2, sin q/2) or (1, q)."""
        theta = q if self._direct_angles else q[:, self._qidx]
        if self._unbounded.any():
            u = self._qidx[self._unbounded]
            theta[:, self._unbounded] = np.arctan2(q[:, u + 1], q[:, u])
        if self._all_revolute:
            h = 0.5 * theta
            c0, c1 = np.cos(h), np.sin(h)
        else:
            h = 0.5 * theta
            c0 = np.where(self._revolute, np.cos(h), 1.0)
            c1 = np.where(self._revolute, np.sin(h), theta)
        return c0, c1

    def joint_poses(self, q: np.ndarray, method: str = "auto") -> np.ndarray:
        """World (or root-relative) poses of all joint frames, (N, njoints, 8) or (njoints, 8).

        ``method``: ``"loop"`` (one DQ product per joint), ``"doubling"`` (pointer doubling over
        ancestors) or ``"auto"`` (doubling below 16 samples).
        """
        q, single = self._batch(q, self.nq, "q")
        X = self._joint_poses(q, method)
        return X[0] if single else X

    def _joint_poses(self, q: np.ndarray, method: str = "auto") -> np.ndarray:
        N = q.shape[0]
        L = self.local_transforms(q)
        X = np.zeros((N, self.njoints, 8))
        X[:, :, 0] = 1.0
        if method == "auto":
            method = "doubling" if N < _SMALL_BATCH else "loop"
        if method == "doubling":
            X[:, self._movable] = L
            Hp = dqa.hamiplus8(X)  # H+8(R_j); H+8(a b) = H+8(a) H+8(b) and H+8(x) e_0 = x
            for anc in self._rounds:
                Hp = Hp[:, anc] @ Hp
            X = Hp[..., :, 0]
        elif method == "loop":
            # x_parent (c0 A + c1 B) = c0 H-8(A) x_parent + c1 H-8(B) x_parent: one GEMM per joint
            c0, c1 = self._coefficients(q)
            for c, i in enumerate(self._movable):
                P = X[:, self.parents[i]] @ self._HK[c]
                X[:, i] = c0[:, c, None] * P[:, :8] + c1[:, c, None] * P[:, 8:]
        else:
            raise UnknownNameError("method", method, ["auto", "loop", "doubling"], where="BatchKinematics.joint_poses")
        return X

    def motion(self, q: np.ndarray, v: np.ndarray | None = None, method: str = "auto") -> MotionState:
        """Joint poses, world DOF axes and (with v) world joint-frame twists; batched arrays (N, ...)."""
        q, _ = self._batch(q, self.nq, "q")
        X = self._joint_poses(q, method)
        O = _outer(X[:, self._dof_joint])  # (N, n, 32)
        if O.shape[0] < _SMALL_BATCH:
            Xi = (O[:, :, None, :] @ self._xi_tensor)[:, :, 0, :]  # (N, n, 6)
        else:
            Xi = (np.swapaxes(O, 0, 1) @ self._xi_tensor).swapaxes(0, 1)
        T = None
        if v is not None:
            v, _ = self._batch(v, self.nv, "v")
            if v.shape[0] != q.shape[0]:
                raise ShapeError(f"q and v must hold the same number of samples, got {q.shape[0]} and {v.shape[0]}")
            N = q.shape[0]
            Xv = (Xi * v[:, :, None]).swapaxes(0, 1).reshape(self.nv, N * 6)
            T = ((self._joint_mask @ Xv).reshape(self.njoints, N, 6)).swapaxes(0, 1)  # (N, nj, 6)
        return MotionState(X, Xi, T)

    def _site_poses(self, st: MotionState, tab: _SiteTable) -> np.ndarray:
        Xj = st.X[:, tab.joint]
        if Xj.shape[0] < _SMALL_BATCH:
            return (tab.right @ Xj[..., None])[..., 0]
        return (np.swapaxes(Xj, 0, 1) @ np.swapaxes(tab.right, -1, -2)).swapaxes(0, 1)

    def poses(self, q: np.ndarray, sites: Sequence[Site | str | int] | None = None) -> np.ndarray:
        """Site poses (N, k, 8) (default sites: body CoMs)."""
        q, single = self._batch(q, self.nq, "q")
        X = self._joint_poses(q)
        x = self._site_poses(MotionState(X, np.zeros((q.shape[0], self.nv, 6)), None), self._table(self.sites(sites)))
        return x[0] if single else x

    # -------------------------------------------------------- pose Jacobians
    def pose_jacobians(self, q: np.ndarray, sites: Sequence[Site | str | int] | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Site poses x (N, k, 8) and pose Jacobians J_x (N, k, 8, n): vec8(x_dot) = J_x v."""
        single = np.ndim(q) == 1
        st = self.motion(q)
        tab = self._table(self.sites(sites))
        x = self._site_poses(st, tab)
        J = self._pose_jacobian(x, st.Xi, tab)
        return (x[0], J[0]) if single else (x, J)

    def _pose_jacobian(self, x: np.ndarray, Xi: np.ndarray, tab: _SiteTable) -> np.ndarray:
        return 0.5 * (dqa.haminus8(x)[..., _TWIST] @ Xi.swapaxes(-1, -2)[:, None]) * tab.mask

    def pose_jacobian_derivatives(self, q: np.ndarray, v: np.ndarray,
                                  sites: Sequence[Site | str | int] | None = None
                                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """x (N, k, 8), J_x (N, k, 8, n), x_dot (N, k, 8) and J_x_dot (N, k, 8, n)."""
        single = np.ndim(q) == 1
        st = self.motion(q, v)
        tab = self._table(self.sites(sites))
        x = self._site_poses(st, tab)
        XiT = st.Xi.swapaxes(-1, -2)[:, None]  # (N, 1, 6, n)
        Xi_dot = motion_cross(st.T[:, self._dof_joint].swapaxes(-1, -2), XiT[:, 0])[:, None]
        x_dot = 0.5 * dqa.mul(_embed(st.T[:, tab.joint]), x)
        J = 0.5 * (dqa.haminus8(x)[..., _TWIST] @ XiT) * tab.mask
        J_dot = 0.5 * (dqa.haminus8(x_dot)[..., _TWIST] @ XiT + dqa.haminus8(x)[..., _TWIST] @ Xi_dot) * tab.mask
        out = (x, J, x_dot, J_dot)
        return tuple(a[0] for a in out) if single else out  # type: ignore[return-value]

    # ------------------------------------------------------- twist Jacobians
    def twist_jacobians(self, q: np.ndarray, sites: Sequence[Site | str | int] | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Site poses x (N, k, 8) and body-frame twist Jacobians J_xi (N, k, 6, n) of (5.2)."""
        single = np.ndim(q) == 1
        st = self.motion(q)
        tab = self._table(self.sites(sites))
        x = self._site_poses(st, tab)
        J = self._twist_jacobian(inverse_adjoint6(x), st.Xi, tab)
        return (x[0], J[0]) if single else (x, J)

    def _twist_jacobian(self, adc: np.ndarray, Xi: np.ndarray, tab: _SiteTable) -> np.ndarray:
        return (adc @ Xi.swapaxes(-1, -2)[:, None]) * tab.mask

    def twist_jacobian_derivatives(self, q: np.ndarray, v: np.ndarray,
                                   sites: Sequence[Site | str | int] | None = None
                                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """x (N, k, 8), J_xi (N, k, 6, n), body twists xi (N, k, 6) = J_xi v, and J_xi_dot (N, k, 6, n)."""
        single = np.ndim(q) == 1
        v_b, _ = self._batch(v, self.nv, "v")
        st = self.motion(q, v_b)
        tab = self._table(self.sites(sites))
        x = self._site_poses(st, tab)
        adc = inverse_adjoint6(x)
        J, V, J_dot = self.body_jacobians(adc, st, tab, v_b)
        out = (x, J, V, J_dot)
        return tuple(a[0] for a in out) if single else out  # type: ignore[return-value]

    def body_jacobians(self, adc: np.ndarray, st: MotionState, tab: _SiteTable, v: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """J_xi, body twists V = J_xi v and J_xi_dot from the inverse adjoints ``adc`` of the sites."""
        JJ, V = self.stacked_body_jacobians(adc, st, tab, v)
        n = self.nv
        return JJ[..., :n], V, JJ[..., n:]

    def stacked_body_jacobians(self, adc: np.ndarray, st: MotionState, tab: _SiteTable, v: np.ndarray
                               ) -> tuple[np.ndarray, np.ndarray]:
        """[J_xi | J_xi_dot] (N, k, 6, 2n) and the body twists V (N, k, 6) in one pass.

        Column k of J_xi is Ad(x_s*) xi_k; differentiating, J_xi_dot = Ad(x_s*) Xi_dot - ad(V_s) J_xi,
        with Xi_dot_k = T_joint(k) x xi_k and ad(V) h = V x h (equal to the column form
        (W_k - V_s) x J_xi[:, k] of the module docstring, since Ad preserves the cross product).
        """
        n = self.nv
        JD = self.adjoint_axes(adc, st, tab)
        V = JD[..., :n] @ v[:, None, :, None]  # (N, k, 6, 1)
        JD[..., n:] -= ad6(V[..., 0]) @ JD[..., :n]
        return JD, V[..., 0]

    def adjoint_axes(self, adc: np.ndarray, st: MotionState, tab: _SiteTable) -> np.ndarray:
        """[J_xi | Ad(x_s*) Xi_dot] (N, k, 6, 2n), masked: the twist Jacobian and the part of its
        derivative due to the motion of the axes (J_xi_dot = second block - ad(V_s) J_xi)."""
        XiT = st.Xi.swapaxes(-1, -2)  # (N, 6, n)
        Xi_dot = motion_cross(st.T[:, self._dof_joint].swapaxes(-1, -2), XiT)
        N, k = adc.shape[:2]
        JD = adc.reshape(N, k * 6, 6) @ np.concatenate([XiT, Xi_dot], axis=-1)  # one product per sample
        return JD.reshape(N, k, 6, -1) * tab.mask2

    def site_table(self, sites: Sequence[Site | str | int] | None = None) -> _SiteTable:
        """Precomputed per-site tables (for the dynamics' fast path)."""
        return self._table(self.sites(sites))

    def site_poses(self, st: MotionState, tab: _SiteTable) -> np.ndarray:
        """Site poses (N, k, 8) from a :class:`MotionState`."""
        return self._site_poses(st, tab)
