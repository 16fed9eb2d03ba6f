"""DQ kinematics of a Pinocchio model: poses and pose Jacobians of any frame, in DQ algebra.

Pinocchio supplies the model (joint placements, joint types, inertias) and, for the readers of
:attr:`Kinematics.data`, one forward pass of joint placements per :meth:`Kinematics.update`, run when ``data``
is first read after the update (``placements_current``: a step whose items read only q and v, e.g. the compiled
coal rows, runs none); every Jacobian and derivative is then computed
in DQ algebra from the joints' world-frame motion axes (no ``pinocchio.getFrameJacobian``):

- each joint DOF k has a constant motion axis xi_k^loc = omega + eps v in its joint frame
  (Pinocchio's motion subspace S, reordered as [omega; v]);
- its world-frame axis is xi_k = Ad(x_joint) xi_k^loc, a pure DQ (A.11);
- a site s (a frame with an optional offset) moved by DOF k has vec8(x_s_dot) = 1/2 H-8(x_s) vec8(xi_k) q_dot_k
  (from x_dot = 1/2 xi x, A.19), so J_x = 1/2 H-8(x_s) [xi_1 ... xi_n] with the columns of the joints
  that do not support s set to zero;
- the axes move with their joint frame, xi_k_dot = T_joint(k) x xi_k (DQ cross product; T is the world
  twist of the joint frame), which gives J_x_dot = 1/2 H-8(x_s_dot) Xi + 1/2 H-8(x_s) Xi_dot.

Everything is batched over sites: one call computes the poses and Jacobians of many frames.

Speed (a control step calls this a few times with ~10-20 sites): when every joint is a 1-DOF revolute or
prismatic joint with a constant axis, the joint poses come from the DQ product of the local factors
x_placement_i exp(q_i xi_i / 2) = c_i A_i + s_i B_i (c, s = cos, sin of q_i/2, or 1, q_i), taken over the
tree by pointer doubling on the Hamilton matrices H+8 (ceil(log2(depth)) batched products); other models
read Pinocchio's joint placements (Shepperd's quaternion). Both give the pose with a non-negative real part.
The world axes xi_k = Ad(x_joint) xi_k^loc are one contraction of the outer product x (x) x with a constant
tensor, and the per-site constants (joint index, H-8 of the site placement, support mask) are cached per
site list, so a query is a handful of batched numpy calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence, Union

import numpy as np
import pinocchio as pin

from wbcvfi.dq import algebra as dqa
from wbcvfi.errors import ShapeError, UnknownNameError, WbcvfiError
from wbcvfi.kinematics.forward import DQJointPoses
from wbcvfi.kinematics._tables import (
    _Batch,
    _HSP8,
    _IM8,
    _IP8,
    _SM8,
    _SiteTable,
    _TABLE_CACHE,
    _adjoint_tensor,
    _cross6_tensor,
)
from wbcvfi.kinematics.primitives import PrimitiveRows

__all__ = ["Site", "Kinematics", "SiteSpec"]


@dataclass(frozen=True)
class Site:
    """A frame rigidly attached to a joint: ``placement`` (8,) is its unit DQ pose in the joint frame."""

    name: str
    joint: int
    placement: np.ndarray


SiteSpec = Union[str, int, Site]


class Kinematics(PrimitiveRows):
    """DQ forward kinematics and Jacobians of a ``pinocchio.Model``.

    Call :meth:`update` once per control step with q (and v for the Jacobian derivatives);
    all queries afterwards reuse that single forward pass.
    """

    def __init__(self, model: pin.Model) -> None:
        self.model = model
        self._data = model.createData()
        self.nv = model.nv
        nj = model.njoints
        self._dof_joint = np.zeros(model.nv, dtype=int)
        self._xi_local = np.zeros((model.nv, 8))
        self._mask = np.zeros((nj, model.nv))  # mask[i, k] = 1 if DOF k moves joint frame i
        self._local_axes()
        for i in range(1, nj):
            for j in model.supports[i]:
                if j == 0:
                    continue
                jm = model.joints[j]
                self._mask[i, jm.idx_v : jm.idx_v + jm.nv] = 1.0
        self._site_cache: dict[Any, Site] = {}
        self._tables: dict[tuple, _SiteTable] = {}
        self._com_sites: list[Site] | None = None
        self.q: np.ndarray | None = None
        self.placements_current = False  # whether data (oMi) is at q (update() leaves it to the first read of data)
        self.poses_current = False  # whether the DQ poses are those of q (update(..., poses=False) leaves them unset)
        self.v: np.ndarray | None = None
        self._X: np.ndarray | None = dqa.identity((nj,))
        self._X_any = self._X
        self._Xi = np.zeros((model.nv, 8))
        self._XiT = np.zeros((8, model.nv))
        self._XiS = np.zeros((2 * model.nv, 8))  # [Xi; Xi_dot]
        self._XX = self._XiS.T  # [Xi^T | Xi_dot^T]
        self._Xi_dot: np.ndarray | None = None
        self._T: np.ndarray | None = None
        self._cross: dict[int, np.ndarray] = {}  # cross-product tables of the axes, per update, on first use
        self._used: dict[tuple, Any] = {}  # primitive queries since the last update (key -> (table, 2nd order))
        self._expected: dict[tuple, Any] = {}  # those of the step before: evaluated in one batch
        self._fused: Any = None
        self._batches: dict[tuple, _Batch] = {}
        self._cross_idx: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._adj = np.ascontiguousarray(np.stack([_adjoint_tensor(h) for h in self._xi_local])) if model.nv else None
        self._cross_E = _cross6_tensor()
        self._fk = DQJointPoses.build(model, self._xi_local)

    # ------------------------------------------------------------------ setup
    def _local_axes(self) -> None:
        """Motion axes of every DOF in its joint frame, checked constant in q."""
        m, d = self.model, self._data
        qa = pin.randomConfiguration(m, -np.ones(m.nq), np.ones(m.nq)) if m.nq else np.zeros(0)
        pin.forwardKinematics(m, d, qa)
        Sa = [np.array(d.joints[i].S).reshape(6, -1) for i in range(1, m.njoints)]
        qb = pin.randomConfiguration(m, -np.ones(m.nq), np.ones(m.nq)) if m.nq else np.zeros(0)
        pin.forwardKinematics(m, d, qb)
        for i in range(1, m.njoints):
            S = np.array(d.joints[i].S).reshape(6, -1)
            if not np.allclose(S, Sa[i - 1], atol=1e-12):
                raise WbcvfiError(
                    f"joint {m.names[i]!r} ({m.joints[i].shortname()}) has a configuration-dependent motion "
                    "subspace, which the DQ kinematics does not support"
                )
            jm = m.joints[i]
            for c in range(jm.nv):
                k = jm.idx_v + c
                self._dof_joint[k] = i
                self._xi_local[k, 1:4] = S[3:6, c]
                self._xi_local[k, 5:8] = S[0:3, c]

    def site(self, frame: SiteSpec, offset: Any = None) -> Site:
        """Resolve a frame name / id (or a :class:`Site`) with an optional offset into a :class:`Site`.

        ``offset`` is a translation (3,) [m] in the frame, a unit DQ (8,), or a ``pinocchio.SE3``.
        """
        if isinstance(frame, Site) and offset is None:
            return frame
        key = (frame, None if offset is None else np.asarray(getattr(offset, "homogeneous", offset)).tobytes())
        if key in self._site_cache:
            return self._site_cache[key]
        if isinstance(frame, Site):
            base = frame
        else:
            if isinstance(frame, (int, np.integer)):
                if not 0 <= frame < self.model.nframes:
                    raise UnknownNameError("frame id", frame, [str(i) for i in range(self.model.nframes)])
                fid = int(frame)
            else:
                if not isinstance(frame, str) or not self.model.existFrame(frame):
                    raise UnknownNameError("frame", frame, [f.name for f in self.model.frames])
                fid = self.model.getFrameId(frame)
            f = self.model.frames[fid]
            base = Site(f.name, int(f.parentJoint), dqa.from_se3(f.placement))
        placement = base.placement
        name = base.name
        if offset is not None:
            placement = dqa.mul(placement, _offset_dq(offset))
            name = f"{base.name}+offset"
        s = Site(name, base.joint, placement)
        self._site_cache[key] = s
        return s

    def joint_site(self, joint: int, placement: np.ndarray | None = None, name: str = "") -> Site:
        """A site on joint ``joint`` (id) with an optional local placement (unit DQ)."""
        return Site(name or self.model.names[joint], int(joint), dqa.identity() if placement is None else placement)

    # ----------------------------------------------------------------- update
    @property
    def data(self) -> pin.Data:
        """Pinocchio's Data with the joint placements ``oMi`` at the last :meth:`update`'s q: the forward pass
        (``pinocchio.forwardKinematics``) runs here, on the first read after an update (``placements_current``), at a
        copy of that q taken by the update (a caller that changes its q array in place after the update, e.g. a
        simulator integrating in place, does not move the placements)."""
        if not self.placements_current and self.q is not None:
            pin.forwardKinematics(self.model, self._data, self._q_placed)
            self.placements_current = True
        return self._data

    def update(self, q: np.ndarray, v: np.ndarray | None = None, *, poses: bool = True) -> "Kinematics":
        """One forward pass at configuration q (nq,), with joint velocities v (nv,) if derivatives are needed.

        Pinocchio's joint placements (``data.oMi``) follow when :attr:`data` is next read. ``poses=False``: only
        ``q``, ``v`` (what the compiled items read); the DQ poses, axes and twists are left unset
        (``poses_current`` False), so that reading them fails instead of returning those of an older state."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,):
            raise ShapeError(f"q must have shape ({self.model.nq},), got {q.shape}")
        if not math.isfinite(np.vdot(q, q)) and not np.all(np.isfinite(q)):  # (vdot: one call, no warnings; exact if it overflows)
            raise ShapeError("q contains NaN or inf")
        if not poses:
            if v is not None:
                v = np.asarray(v, dtype=float)
                if v.shape != (self.nv,):
                    raise ShapeError(f"v must have shape ({self.nv},), got {v.shape}")
            return self.set_state(q, v)
        self.q, self.placements_current = q, False  # (data's oMi: computed at q when data is next read)
        self._q_placed = q.copy()
        self.poses_current = True
        if self._fk is not None:
            # the products give x or -x; the sign is fixed (non-negative real part) only where poses are read:
            # the world axes and the primitives are quadratic in x
            X = self._X_any = self._fk(q)
            self._X = None
        else:
            H = np.array([M.homogeneous for M in self.data.oMi])
            X = self._X = self._X_any = dqa.from_matrix(H[:, :3, :3], H[:, :3, 3])
        nv = self.nv
        if nv:
            Xd = X.take(self._dof_joint, axis=0)
            # Ad(x) xi_loc = x xi_loc x*: quadratic in x, one contraction per DOF
            self._Xi = (((Xd[:, :, None] * Xd[:, None, :]).reshape(nv, 1, 64)) @ self._adj)[:, 0, :]
        else:
            self._Xi = np.zeros((0, 8))
        XiS = self._XiS = np.empty((2 * nv, 8))  # [Xi; Xi_dot] (Xi_dot filled with v)
        XiS[:nv] = self._Xi
        self._XX = XiS.T
        self._XiT = self._Xi.T
        self._cross = {}
        self._expected, self._used, self._fused = self._used, {}, None
        if v is not None:
            v = np.asarray(v, dtype=float)
            if v.shape != (self.nv,):
                raise ShapeError(f"v must have shape ({self.nv},), got {v.shape}")
            self.v = v
            T = self._T = self._mask @ (self._Xi * v[:, None])  # world twist of each joint frame
            Td = T.take(self._dof_joint, axis=0)
            self._Xi_dot = ((Td[:, :, None] * self._Xi[:, None, :]).reshape(nv, 64)) @ self._cross_E
            XiS[nv:] = self._Xi_dot
        else:
            self.v = None
            self._T = None
            self._Xi_dot = None
        return self

    def set_state(self, q: np.ndarray, v: np.ndarray | None = None, placed: np.ndarray | None = None) -> "Kinematics":
        """``update(q, v, poses=False)`` without its checks: q (nq,) and v (nv,) or None, float64 and finite (the
        caller's checked arrays, e.g. the controller's), for items that read only q and v. No pass runs: the DQ
        poses are left unset (``poses_current`` False) and Pinocchio's placements follow when :attr:`data` is read.
        ``placed``: a copy of q that no one writes (the controller's own, ``compiled_values[1]``), kept as the
        placements' q instead of a new copy."""
        self.q, self.v = q, v
        # (the placements' q: a copy, as a caller may change its array in place before data is read)
        self._q_placed = q.copy() if placed is None else placed
        self.placements_current = self.poses_current = False
        self._X = self._X_any = self._Xi = self._XiS = self._XX = self._XiT = self._T = self._Xi_dot = None
        self._cross, self._fused = {}, None
        return self

    def _need_v(self) -> None:
        if self._Xi_dot is None:
            raise WbcvfiError("Jacobian derivatives need joint velocities: call update(q, v)")

    def _sites(self, sites: SiteSpec | Sequence[SiteSpec]) -> tuple[list[Site], bool]:
        if isinstance(sites, (str, int, np.integer, Site)):
            return [self.site(sites)], True
        return [self.site(s) for s in sites], False

    def _table(self, sites: SiteSpec | Sequence[SiteSpec]) -> tuple[_SiteTable, bool]:
        """Cached constants of a site list (keyed by the ids of its entries, which the table keeps alive)."""
        single = isinstance(sites, (str, int, np.integer, Site))
        items = (sites,) if single else tuple(sites)
        key = tuple(map(id, items))
        tab = self._tables.get(key)
        if tab is None:
            ss = [self.site(s) for s in items]
            joints = np.array([s.joint for s in ss], dtype=np.intp)
            right = dqa.haminus8(np.stack([s.placement for s in ss])) if ss else np.zeros((0, 8, 8))
            tab = _SiteTable(items, ss, joints, np.ascontiguousarray(right), 0.5 * self._mask[joints][:, None, :])
            if len(self._tables) >= _TABLE_CACHE:
                self._tables.clear()
            self._tables[key] = tab
        return tab, single

    def _poses(self) -> np.ndarray:
        """Joint poses with a non-negative real part (as quat_from_matrix gives them), made on first use."""
        X = self._X
        if X is None:
            Xa = self._X_any
            X = self._X = Xa * np.copysign(1.0, Xa[:, :1])
        return X

    def _site_poses(self, tab: _SiteTable) -> np.ndarray:
        return (tab.right @ self._poses().take(tab.joints, axis=0)[:, :, None])[:, :, 0]

    # ------------------------------------------------------------------ poses
    def poses(self, sites: SiteSpec | Sequence[SiteSpec]) -> np.ndarray:
        """Unit DQ poses (k, 8) of the sites (or (8,) for a single site)."""
        tab, single = self._table(sites)
        x = self._site_poses(tab)
        return x[0] if single else x

    def joint_poses(self) -> np.ndarray:
        """World poses (njoints, 8) of all joint frames at the last update (index 0: the world)."""
        return self._poses().copy()

    def motion_axes(self) -> np.ndarray:
        """World-frame motion axes xi_k (nv, 8) of all DOFs (pure DQs, [omega; v at the origin])."""
        return self._Xi.copy()

    def pose_jacobians(self, sites: SiteSpec | Sequence[SiteSpec]) -> tuple[np.ndarray, np.ndarray]:
        """Poses x (k, 8) and pose Jacobians J_x (k, 8, nv): vec8(x_dot) = J_x v."""
        tab, single = self._table(sites)
        x = self._site_poses(tab)
        J = ((x[:, _IM8] * _SM8) @ self._XiT) * tab.hmask
        return (x[0], J[0]) if single else (x, J)

    def pose_jacobian_derivatives(
        self, sites: SiteSpec | Sequence[SiteSpec]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """x (k, 8), J_x (k, 8, nv), x_dot (k, 8) and J_x_dot (k, 8, nv) at the last update(q, v)."""
        self._need_v()
        tab, single = self._table(sites)
        x = self._site_poses(tab)
        x_dot = ((self._T[tab.joints][:, _IP8] * _HSP8) @ x[:, :, None])[:, :, 0]  # 1/2 T x
        nv = self.nv
        R = (x[:, _IM8] * _SM8) @ self._XX  # H-8(x) [Xi | Xi_dot]
        J = R[:, :, :nv] * tab.hmask
        J_dot = ((x_dot[:, _IM8] * _SM8) @ self._XiT + R[:, :, nv:]) * tab.hmask
        if single:
            return x[0], J[0], x_dot[0], J_dot[0]
        return x, J, x_dot, J_dot

    def site_twists(self, sites: SiteSpec | Sequence[SiteSpec]) -> np.ndarray:
        """World-frame twists (k, 8) of the sites' joint frames (xi = omega + eps (p_dot + p x omega))."""
        self._need_v()
        tab, single = self._table(sites)
        T = self._T[tab.joints]
        return T[0] if single else T

    # --------------------------------------------------------- centre of mass
    def body_com_sites(self) -> list[Site]:
        """One site per body at its centre of mass (axes parallel to the joint frame)."""
        if self._com_sites is None:
            out = []
            for i in range(1, self.model.njoints):
                lever = np.asarray(self.model.inertias[i].lever)
                out.append(Site(f"com:{self.model.names[i]}", i, dqa.from_translation(lever)))
            self._com_sites = out
        return list(self._com_sites)  # the same Site objects each time (their site table is cached)

    def com(self) -> np.ndarray:
        """Centre of mass of the whole model (3,) [m] at the last update."""
        ss = self.body_com_sites()
        m = np.array([self.model.inertias[s.joint].mass for s in ss])
        p = dqa.translation(self.poses(ss))[:, 1:]
        return m @ p / m.sum()

    def com_jacobian(self) -> tuple[np.ndarray, np.ndarray]:
        """CoM position (3,) [m] and its Jacobian (3, nv): p_com_dot = J_com v."""
        from wbcvfi.kinematics.jacobians import translation_jacobian

        ss = self.body_com_sites()
        m = np.array([self.model.inertias[s.joint].mass for s in ss])
        x, J = self.pose_jacobians(ss)
        Jt = translation_jacobian(x, J)[:, 1:, :]
        p = dqa.translation(x)[:, 1:]
        return m @ p / m.sum(), np.tensordot(m, Jt, axes=1) / m.sum()

    def com_jacobian_derivative(self) -> np.ndarray:
        """Time derivative of the CoM Jacobian (3, nv) at the last update(q, v)."""
        from wbcvfi.kinematics.jacobians import translation_jacobian_derivative

        ss = self.body_com_sites()
        m = np.array([self.model.inertias[s.joint].mass for s in ss])
        x, J, xd, Jd = self.pose_jacobian_derivatives(ss)
        return np.tensordot(m, translation_jacobian_derivative(x, J, xd, Jd)[:, 1:, :], axes=1) / m.sum()


def _offset_dq(offset: Any) -> np.ndarray:
    if hasattr(offset, "rotation") and hasattr(offset, "translation"):
        return dqa.from_se3(offset)
    o = np.asarray(offset, dtype=float)
    if o.shape == (3,):
        return dqa.from_translation(o)
    if o.shape == (8,):
        return dqa.check_unit(o, "offset")
    raise ShapeError(f"offset must be a translation (3,), a unit DQ (8,) or a pinocchio.SE3; got shape {o.shape}")
