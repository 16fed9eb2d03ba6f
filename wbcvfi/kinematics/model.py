"""DQ kinematics of a Pinocchio model: poses and pose Jacobians of any frame, in DQ algebra.

Pinocchio supplies the model (joint placements, joint types, inertias) and one forward pass of
joint placements per :meth:`Kinematics.update`; every Jacobian and derivative is then computed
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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence, Union

import numpy as np
import pinocchio as pin

from wbcvfi.dq import algebra as dqa
from wbcvfi.errors import ShapeError, UnknownNameError, WbcvfiError

__all__ = ["Site", "Kinematics", "SiteSpec"]


@dataclass(frozen=True)
class Site:
    """A frame rigidly attached to a joint: ``placement`` (8,) is its unit DQ pose in the joint frame."""

    name: str
    joint: int
    placement: np.ndarray


SiteSpec = Union[str, int, Site]


_CROSS_I1 = np.array([2, 3, 1, 6, 7, 5])
_CROSS_I2 = np.array([3, 1, 2, 7, 5, 6])


def _cross6(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """DQ cross product of pure DQs (..., 8): omega_a x omega_b + eps (omega_a x v_b + v_a x omega_b)."""
    # index form of the 3-D cross product, per block: (u x w)_i = u_{i+1} w_{i+2} - u_{i+2} w_{i+1}
    i1, i2 = _CROSS_I1, _CROSS_I2
    ap, bp = a[..., i1], b[..., i2]
    am, bm = a[..., i2], b[..., i1]
    out = np.zeros(np.broadcast_shapes(a.shape, b.shape))
    out[..., 1:4] = ap[..., :3] * bp[..., :3] - am[..., :3] * bm[..., :3]
    out[..., 5:8] = (ap[..., :3] * bp[..., 3:] - am[..., :3] * bm[..., 3:]) + (ap[..., 3:] * bp[..., :3] - am[..., 3:] * bm[..., :3])
    return out


class Kinematics:
    """DQ forward kinematics and Jacobians of a ``pinocchio.Model``.

    Call :meth:`update` once per control step with q (and v for the Jacobian derivatives);
    all queries afterwards reuse that single forward pass.
    """

    def __init__(self, model: pin.Model) -> None:
        self.model = model
        self.data = model.createData()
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
        self.q: np.ndarray | None = None
        self.v: np.ndarray | None = None
        self._X = dqa.identity((nj,))
        self._Xi = np.zeros((model.nv, 8))
        self._Xi_dot: np.ndarray | None = None
        self._T: np.ndarray | None = None

    # ------------------------------------------------------------------ setup
    def _local_axes(self) -> None:
        """Motion axes of every DOF in its joint frame, checked constant in q."""
        m, d = self.model, self.data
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
    def update(self, q: np.ndarray, v: np.ndarray | None = None) -> "Kinematics":
        """One forward pass at configuration q (nq,), with joint velocities v (nv,) if derivatives are needed."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,):
            raise ShapeError(f"q must have shape ({self.model.nq},), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ShapeError("q contains NaN or inf")
        pin.forwardKinematics(self.model, self.data, q)
        H = np.array([M.homogeneous for M in self.data.oMi])
        X = self._X = dqa.from_matrix(H[:, :3, :3], H[:, :3, 3])
        self._Xi = dqa.Ad(X[self._dof_joint], self._xi_local)
        self.q = q
        if v is not None:
            v = np.asarray(v, dtype=float)
            if v.shape != (self.nv,):
                raise ShapeError(f"v must have shape ({self.nv},), got {v.shape}")
            self.v = v
            self._T = self._mask @ (self._Xi * v[:, None])  # world twist of each joint frame
            self._Xi_dot = _cross6(self._T[self._dof_joint], self._Xi)
        else:
            self.v = None
            self._T = None
            self._Xi_dot = None
        return self

    def _need_v(self) -> None:
        if self._Xi_dot is None:
            raise WbcvfiError("Jacobian derivatives need joint velocities: call update(q, v)")

    def _sites(self, sites: SiteSpec | Sequence[SiteSpec]) -> tuple[list[Site], bool]:
        if isinstance(sites, (str, int, np.integer, Site)):
            return [self.site(sites)], True
        return [self.site(s) for s in sites], False

    # ------------------------------------------------------------------ poses
    def poses(self, sites: SiteSpec | Sequence[SiteSpec]) -> np.ndarray:
        """Unit DQ poses (k, 8) of the sites (or (8,) for a single site)."""
        ss, single = self._sites(sites)
        x = dqa.mul(self._X[[s.joint for s in ss]], np.stack([s.placement for s in ss]))
        return x[0] if single else x

    def joint_poses(self) -> np.ndarray:
        """World poses (njoints, 8) of all joint frames at the last update (index 0: the world)."""
        return self._X.copy()

    def motion_axes(self) -> np.ndarray:
        """World-frame motion axes xi_k (nv, 8) of all DOFs (pure DQs, [omega; v at the origin])."""
        return self._Xi.copy()

    def pose_jacobians(self, sites: SiteSpec | Sequence[SiteSpec]) -> tuple[np.ndarray, np.ndarray]:
        """Poses x (k, 8) and pose Jacobians J_x (k, 8, nv): vec8(x_dot) = J_x v."""
        ss, single = self._sites(sites)
        joints = [s.joint for s in ss]
        x = dqa.mul(self._X[joints], np.stack([s.placement for s in ss]))
        J = 0.5 * (dqa.haminus8(x) @ self._Xi.T) * self._mask[joints][:, None, :]
        return (x[0], J[0]) if single else (x, J)

    def pose_jacobian_derivatives(
        self, sites: SiteSpec | Sequence[SiteSpec]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """x (k, 8), J_x (k, 8, nv), x_dot (k, 8) and J_x_dot (k, 8, nv) at the last update(q, v)."""
        self._need_v()
        ss, single = self._sites(sites)
        joints = [s.joint for s in ss]
        x = dqa.mul(self._X[joints], np.stack([s.placement for s in ss]))
        mask = self._mask[joints][:, None, :]
        x_dot = 0.5 * dqa.mul(self._T[joints], x)
        J = 0.5 * (dqa.haminus8(x) @ self._Xi.T) * mask
        J_dot = 0.5 * (dqa.haminus8(x_dot) @ self._Xi.T + dqa.haminus8(x) @ self._Xi_dot.T) * mask
        if single:
            return x[0], J[0], x_dot[0], J_dot[0]
        return x, J, x_dot, J_dot

    def site_twists(self, sites: SiteSpec | Sequence[SiteSpec]) -> np.ndarray:
        """World-frame twists (k, 8) of the sites' joint frames (xi = omega + eps (p_dot + p x omega))."""
        self._need_v()
        ss, single = self._sites(sites)
        T = self._T[[s.joint for s in ss]]
        return T[0] if single else T

    # --------------------------------------------------------- centre of mass
    def body_com_sites(self) -> list[Site]:
        """One site per body at its centre of mass (axes parallel to the joint frame)."""
        out = []
        for i in range(1, self.model.njoints):
            lever = np.asarray(self.model.inertias[i].lever)
            out.append(Site(f"com:{self.model.names[i]}", i, dqa.from_translation(lever)))
        return out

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
