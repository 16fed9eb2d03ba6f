"""Cooperative dual task-space (CDTS, Adorno 2011; thesis §4.5.1 and §6.1.3).

For two end-effector poses x1, x2 (unit DQs) with pose Jacobians J1, J2 (8 x n):

- relative pose  x_r = x2* x1 (frame 1 seen from frame 2),
  J_rel = H+8(x2*) J1 + H-8(x1) C8 J2;
  of the two unit DQs x_r and -x_r of that pose, the one with a non-negative real part (r2 . r1 >= 0: the
  relative rotation's angle in [-pi, pi]) -- see :func:`relative_sign`;
- absolute pose  x_a = x2 x_r^(1/2) (a frame "between" both end-effectors),
  J_abs = H-8(x_r^(1/2)) J2 + H+8(x2) J_half,

where x_r^(1/2) = exp(log(x_r) / 2) (Def. A.23): its rotation is r_r^(1/2) and its translation p_r / 2,
so J_half follows from the Jacobians of the quaternion log and exp below. Both Jacobians are
tested against finite differences. Equality constraints (4.58)-(4.59) use J_rel q_dot = 0 and the
rotation rows of J_abs.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from wbcvfi.dq import algebra as dqa
from wbcvfi.dq.quaternion import haminus4, hamiplus4, qlog_unit
from wbcvfi.errors import ShapeError
from wbcvfi.kinematics.cdts_compiled import cdts_frames, flips_relative
from wbcvfi.kinematics.jacobians import rotation_jacobian, translation_jacobian, twist_jacobian

__all__ = [
    "CooperativeFrames",
    "relative_pose",
    "relative_sign",
    "relative_pose_jacobian",
    "absolute_pose",
    "absolute_pose_jacobian",
    "quaternion_log_jacobian",
    "quaternion_exp_jacobian",
]


def relative_sign(x1: np.ndarray, x2: np.ndarray) -> np.ndarray | float:
    """The sign s (±1; +1 on a tie) that makes x_r = x2* (s x1) the unit DQ of the relative pose with a
    non-negative real part, r2 · (s r1) ≥ 0.

    x and −x are one pose, and the sites' poses carry whatever sign their kinematics gives (here: the joint
    frame's quaternion with a non-negative real part, which flips when that frame's world rotation angle passes
    π -- e.g. a gripper pointing down). x_r's rotation is then the relative rotation through its angle φ or
    φ + 2π, and the half pose x_r^(1/2) (Def. A.23) -- so the absolute frame -- differs by a half turn between the
    two. Fixing r_r's real part ≥ 0 makes the absolute frame a function of the two poses only: the frame half
    way along the shorter relative rotation (orientation R2 exp(½ log(R2ᵀ R1)), position (p1 + p2)/2),
    continuous except where the relative rotation is a half turn (where "half way" has two answers)."""
    dot = np.sum(np.asarray(x1)[..., :4] * np.asarray(x2)[..., :4], axis=-1)
    return np.where(dot < 0.0, -1.0, 1.0)


def relative_pose(x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """x_r = x2* x1 (..., 8), of non-negative real part (:func:`relative_sign`)."""
    return np.asarray(relative_sign(x1, x2))[..., None] * dqa.mul(dqa.conj(x2), x1)


def relative_pose_jacobian(x1: np.ndarray, J1: np.ndarray, x2: np.ndarray, J2: np.ndarray) -> np.ndarray:
    """J_rel (..., 8, n): vec8(x_r_dot) = J_rel q_dot (x_r of :func:`relative_pose`)."""
    s = np.asarray(relative_sign(x1, x2))[..., None, None]
    return s * (dqa.hamiplus8(dqa.conj(x2)) @ J1 + dqa.haminus8(x1) @ (dqa.C8 @ J2))


def absolute_pose(x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """x_a = x2 x_r^(1/2) (..., 8)."""
    return dqa.mul(x2, dqa.pow(relative_pose(x1, x2), 0.5))


def quaternion_log_jacobian(r: np.ndarray) -> np.ndarray:
    """d vec4(log r) / d vec4(r) (..., 4, 4) for a unit quaternion r (log r = theta u, theta = atan2(|v|, w)).

    Derived from log r = v theta(w, s) / s with s = |v|: d/dv = (theta/s) I + (w s - theta)/s^3 v v^T,
    d/dw = -v (using |r| = 1); a series is used for s < 1e-6 (both terms stay finite).
    """
    r = np.asarray(r, dtype=float)
    w, v = r[..., 0], r[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    theta = np.arctan2(s, w)
    small = s < 1e-6
    s_safe = np.where(small, 1.0, s)
    a = np.where(small, 1.0 / np.where(np.abs(w) > 0, w, 1.0), theta / s_safe)  # theta / s
    b = np.where(small, -2.0 / 3.0, (w * s - theta) / s_safe**3)  # (w s - theta) / s^3
    out = np.zeros(r.shape[:-1] + (4, 4))
    out[..., 1:, 0] = -v
    out[..., 1:, 1:] = a[..., None, None] * np.eye(3) + b[..., None, None] * v[..., :, None] * v[..., None, :]
    return out


def quaternion_exp_jacobian(g: np.ndarray) -> np.ndarray:
    """d vec4(exp g) / d vec4(g) (..., 4, 4) for a pure quaternion g = theta u (exp g = cos theta + u sin theta)."""
    g = np.asarray(g, dtype=float)
    wv = g[..., 1:]
    th = np.linalg.norm(wv, axis=-1)
    small = th < 1e-6
    t_safe = np.where(small, 1.0, th)
    sinc = np.where(small, 1.0 - th**2 / 6.0, np.sin(th) / t_safe)
    dsinc = np.where(small, -1.0 / 3.0, (th * np.cos(th) - np.sin(th)) / t_safe**3)  # d(sinc)/dth / th
    out = np.zeros(g.shape[:-1] + (4, 4))
    out[..., 0, 1:] = -sinc[..., None] * wv  # d cos(th) = -sin(th) w^T / th
    out[..., 1:, 1:] = sinc[..., None, None] * np.eye(3) + dsinc[..., None, None] * wv[..., :, None] * wv[..., None, :]
    return out


def _half_pose_jacobian(xr: np.ndarray, J_r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x_r^(1/2) and its Jacobian from x_r and J_rel."""
    r = xr[..., :4]
    g = 0.5 * qlog_unit(r)
    J_rot_half = quaternion_exp_jacobian(g) @ (0.5 * quaternion_log_jacobian(r)) @ rotation_jacobian(J_r)
    J_p_half = 0.5 * translation_jacobian(xr, J_r)
    xh = dqa.pow(xr, 0.5)
    rh = xh[..., :4]
    ph = dqa.translation(xh)
    # x = r + eps (1/2) p r  =>  J_D = (1/2) (H-4(r) J_p + H+4(p) J_r)
    J_dual = 0.5 * (haminus4(rh) @ J_p_half + hamiplus4(ph) @ J_rot_half)
    return xh, np.concatenate([J_rot_half, J_dual], axis=-2)


def absolute_pose_jacobian(x1: np.ndarray, J1: np.ndarray, x2: np.ndarray, J2: np.ndarray) -> np.ndarray:
    """J_abs (..., 8, n): vec8(x_a_dot) = J_abs q_dot."""
    xr = relative_pose(x1, x2)
    J_r = relative_pose_jacobian(x1, J1, x2, J2)
    xh, J_h = _half_pose_jacobian(xr, J_r)
    return dqa.haminus8(xh) @ J2 + dqa.hamiplus8(x2) @ J_h


class CooperativeFrames:
    """The CDTS frames of two sites of a :class:`~wbcvfi.kinematics.Kinematics`, refreshed by :meth:`update`.

    After ``update()`` (call it after ``kin.update(q)``): ``x_abs``, ``J_abs`` (absolute pose and Jacobian),
    ``x_rel``, ``J_rel`` (relative pose x2* x1 and Jacobian), first order only.
    """

    def __init__(self, kin: Any, frames: Sequence[Any]) -> None:
        if len(frames) != 2:
            raise ShapeError(f"CDTS needs exactly two frames, got {list(frames)}")
        self.kin = kin
        self.sites = [kin.site(f) for f in frames]  # unknown frames fail here, naming the valid ones
        self.names = [str(f) for f in frames]

    def update(self) -> "CooperativeFrames":
        """Recompute from the last ``kin.update`` (once per configuration: later calls reuse the result)."""
        q = self.kin.q
        if q is not None and getattr(self, "_q", None) is not None and np.array_equal(q, self._q):
            return self
        self._q = None if q is None else np.array(q, copy=True)
        (x1, x2), (J1, J2) = self.kin.pose_jacobians(self.sites)
        self.sign = -1.0 if flips_relative(x1, x2) else 1.0  # x1's sign in x_r (cdts_frames applies it itself)
        n = J1.shape[-1]
        self.x_rel, self.J_rel, self.x_abs, self.J_abs = np.empty(8), np.empty((8, n)), np.empty(8), np.empty((8, n))
        # the formulas above in one compiled call (the numpy functions are its test oracle)
        cdts_frames(np.ascontiguousarray(x1, dtype=float), np.ascontiguousarray(J1, dtype=float),
                    np.ascontiguousarray(x2, dtype=float), np.ascontiguousarray(J2, dtype=float),
                    self.x_rel, self.J_rel, self.x_abs, self.J_abs)
        return self

    def relative_twist_jacobian(self) -> np.ndarray:
        """J (6, n) of the relative twist [omega; v] (5.2): J q_dot = 0 holds the relative pose (x_r_dot = 0)."""
        return twist_jacobian(self.x_rel, self.J_rel)
