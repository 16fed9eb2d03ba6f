"""Geometric primitives in DQ algebra: points, Plücker lines, planes (thesis §4, DESIGN.md).

- point: pure quaternion p = i p_x + j p_y + k p_z, shape (..., 4), in m.
- line: Plücker line l = l + eps m (l unit direction, m = p x l the moment), pure DQ (..., 8).
- plane: pi = n + eps d (n unit normal, pure; d = <p, n> the signed distance of the plane from
  the origin, in m, stored as the real part of the dual quaternion), shape (..., 8).
"""

from __future__ import annotations

import numpy as np

from wbcvfi.errors import ShapeError
from wbcvfi.dq.algebra import check_unit, pure3, rotation, translation
from wbcvfi.dq.quaternion import qcross, qmul, qconj

__all__ = [
    "AXES",
    "point",
    "line_from_point_direction",
    "line_from_pose",
    "plane_from_point_normal",
    "plane_from_pose",
    "line_direction",
    "line_moment",
    "plane_normal",
    "plane_offset",
]

AXES = {"x": np.array([0.0, 1, 0, 0]), "y": np.array([0.0, 0, 1, 0]), "z": np.array([0.0, 0, 0, 1])}
"""Frame axes i, j, k as pure quaternions."""


def _axis(axis: str) -> np.ndarray:
    try:
        return AXES[axis]
    except KeyError:
        raise ShapeError(f"unknown axis {axis!r}; valid choices: x, y, z") from None


def point(p: np.ndarray) -> np.ndarray:
    """Point as a pure quaternion (..., 4) from coordinates (..., 3) [m]."""
    return pure3(p)


def _unit3(v: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape[-1] != 3:
        raise ShapeError(f"{name} must have shape (..., 3), got {v.shape}")
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(n < 1e-12):
        raise ShapeError(f"{name} must be non-zero")
    return v / n


def line_from_point_direction(p: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Plücker line through point p (..., 3) [m] along ``direction`` (..., 3, normalised): l + eps p x l (4.24)."""
    ld = pure3(_unit3(direction, "direction"))
    pq = pure3(np.asarray(p, dtype=float))
    return np.concatenate([ld, qcross(pq, ld)], axis=-1)


def line_from_pose(x: np.ndarray, axis: str = "z") -> np.ndarray:
    """Line along a frame axis: l = r k r*, m = p x l, for the unit DQ pose x (..., 8)."""
    x = check_unit(x, "pose")
    r = rotation(x)
    ld = qmul(qmul(r, _axis(axis)), qconj(r))
    return np.concatenate([ld, qcross(translation(x), ld)], axis=-1)


def plane_from_point_normal(p: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Plane through p (..., 3) [m] with unit normal ``normal`` (..., 3): n + eps <p, n>."""
    n = _unit3(normal, "normal")
    p = np.asarray(p, dtype=float)
    d = np.sum(p * n, axis=-1)
    out = np.zeros(np.broadcast_shapes(n.shape, p.shape)[:-1] + (8,))
    out[..., 1:4] = n
    out[..., 4] = d
    return out


def plane_from_pose(x: np.ndarray, axis: str = "z") -> np.ndarray:
    """Plane through the frame origin, normal to the given axis of the pose x (..., 8): n + eps <p, n>."""
    x = check_unit(x, "pose")
    r = rotation(x)
    n = qmul(qmul(r, _axis(axis)), qconj(r))
    out = np.zeros(x.shape)
    out[..., :4] = n
    out[..., 4] = np.sum(translation(x) * n, axis=-1)
    return out


def line_direction(line: np.ndarray) -> np.ndarray:
    """Direction l (pure quaternion, (..., 4)) of a Plücker line."""
    return np.asarray(line)[..., :4]


def line_moment(line: np.ndarray) -> np.ndarray:
    """Moment m = p x l (pure quaternion, (..., 4)) of a Plücker line."""
    return np.asarray(line)[..., 4:]


def plane_normal(plane: np.ndarray) -> np.ndarray:
    """Unit normal n (pure quaternion, (..., 4)) of a plane."""
    return np.asarray(plane)[..., :4]


def plane_offset(plane: np.ndarray) -> np.ndarray:
    """Offset d = <p, n> [m] of a plane, shape (...)."""
    return np.asarray(plane)[..., 4]
