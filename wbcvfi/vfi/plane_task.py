"""Plane-to-plane contact task (thesis §4.5.1, (4.55)-(4.56)) and sliding-contact constraint (4.61).

A plane π(q) = n + ε d, d = <p, n>, is attached to the end-effector (normal along ``axis`` of the
site, through its origin) and a plane π_d = n_d + ε d_d to the contact surface. The task error

    π̃ = π - π_d                                                      (4.55)

vanishes exactly when the two planes coincide with equal orientation (n = n_d: the hand faces
the surface as the target plane does) and the hand is on the surface (d = d_d); its rate is

    vec8(π̃̇) = J_π q̇ - vec8(π̇_d),                                  (4.56)

with J_π the plane Jacobian. Second order: vec8(π̃̈) = J_π q̈ + J̇_π q̇ - vec8(π̈_d).

Rows: vec8 of a plane has four structurally zero entries (the real part of n and the imaginary
part of the dual), so by default (``rows="compact"``) only [n_x, n_y, n_z, d] are returned
(dimensionless, dimensionless, dimensionless, m); ``rows="vec8"`` gives all eight as in (4.56).
The *sliding contact* of (4.61) is J_π q̇ = 0 on the plane attached to the hand once in contact:
the ``J`` of this task (at the contact pose, with π_d = π) used as an equality constraint.
The plane passes through the site origin, so rotating the hand about the normal or sliding it
within the plane leaves π unchanged: those three DOF stay free for other tasks (§4.2, relaxed tasks).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from wbcvfi.dq.primitives import plane_from_pose
from wbcvfi.errors import ShapeError
from wbcvfi.kinematics import Kinematics, SiteSpec, plane_jacobian, plane_jacobian_derivative
from wbcvfi.vfi.types import DistanceTerms

__all__ = ["PLANE_ROWS", "check_plane", "plane_task_error", "plane_task"]

PLANE_ROWS: dict[str, tuple[np.ndarray, tuple[str, ...]]] = {
    "compact": (np.array([1, 2, 3, 4]), ("nx", "ny", "nz", "d")),
    "vec8": (np.arange(8), tuple(f"{i}" for i in range(8))),
}
"""Selected vec8 rows of a plane and their name suffixes."""


def check_plane(plane: Any, name: str = "plane", *, tol: float = 1e-8) -> np.ndarray:
    """A plane n + ε d as an (..., 8) array: checks unit pure normal and zero dual imaginary part."""
    a = np.asarray(plane, dtype=float)
    if a.shape[-1:] != (8,):
        raise ShapeError(f"{name} must have shape (..., 8), got {a.shape}")
    if np.any(np.abs(a[..., 0]) > tol) or np.any(np.abs(a[..., 5:]) > tol):
        raise ShapeError(f"{name} must be n + eps d: zero real part of n and zero imaginary dual part")
    if np.any(np.abs(np.linalg.norm(a[..., 1:4], axis=-1) - 1.0) > tol):
        raise ShapeError(f"{name} must have a unit normal")
    return a


def _rows(rows: str) -> tuple[np.ndarray, tuple[str, ...]]:
    try:
        return PLANE_ROWS[rows]
    except KeyError:
        raise ShapeError(f"unknown rows {rows!r}; valid choices: {', '.join(PLANE_ROWS)}") from None


def plane_task_error(plane: np.ndarray, target: np.ndarray) -> np.ndarray:
    """vec8(π - π_d) (4.55) of planes (..., 8)."""
    return check_plane(plane) - check_plane(target, "target")


def _rate(value: Any, name: str) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != (8,):
        raise ShapeError(f"{name} must have shape (8,), got {a.shape}")
    return a


def plane_task(
    kin: Kinematics,
    site: SiteSpec,
    target: np.ndarray,
    *,
    axis: str = "z",
    target_dot: np.ndarray | None = None,
    target_ddot: np.ndarray | None = None,
    second_order: bool = False,
    rows: str = "compact",
    name: str = "plane_task",
) -> DistanceTerms:
    """Plane-plane task error π̃ = π(q) - π_d (4.55) with J_π (4.56) at the last ``kin.update``.

    ``target`` is the contact-surface plane (8,) (e.g. from ``plane_from_point_normal``), with
    optional rates ``target_dot``/``target_ddot`` (8,) [per s, s²] for a moving surface;
    ``second_order`` (needs ``kin.update(q, v)``) adds J̇_π q̇ and ζ̇ = -π̈_d. Rows named
    ``<name>.<suffix>`` (see :data:`PLANE_ROWS`).
    """
    idx, suffix = _rows(rows)
    target = check_plane(target, "target")
    if second_order:
        x, J, xd, Jd = kin.pose_jacobian_derivatives(site)
        Jdq = (plane_jacobian_derivative(x, J, xd, Jd, axis) @ kin.v)[idx]
        zeta_dot = np.zeros(8) if target_ddot is None else -_rate(target_ddot, "target_ddot")
        zeta_dot = zeta_dot[idx]
    else:
        x, J = kin.pose_jacobians(site)
        Jdq = zeta_dot = None
    err = plane_task_error(plane_from_pose(x, axis), target)
    zeta = None if target_dot is None else -_rate(target_dot, "target_dot")[idx]
    return DistanceTerms(
        err[idx], plane_jacobian(x, J, axis)[idx], zeta, Jdq, zeta_dot, [f"{name}.{s}" for s in suffix]
    )
