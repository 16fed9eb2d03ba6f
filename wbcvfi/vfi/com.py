"""Centre-of-mass projection against planes (thesis §4.5.2, (4.62), Fig. 4.17).

The ground projection p_xy = P p_com, P = diag(1, 1, 0), of the whole-body centre of mass is kept
inside the support polygon by point-to-plane constraints against vertical planes π_i = n_i + ε d_i
bounding the region (π_i = n_i + ε δ_i, δ_i = <p, n_i> for any p on the plane), normals
pointing *inwards*:

    d_i = <P p_com, n_i> - δ_i            [m], signed, ≥ 0 inside,                     (4.62)
    ḋ_i = n_iᵀ P J_com q̇ + ζ_i,          ζ_i = <P p_com, ṅ_i> - δ̇_i (moving planes),
    J̇_i q̇ = ṅ_iᵀ P J_com q̇ + n_iᵀ P J̇_com q̇,   ζ̇_i = <P ṗ_com, ṅ_i> + <P p_com, n̈_i> - δ̈_i,

so (4.62), -J q̇ ≤ η (d - d_safe), is the keep-away VFI ḋ ≥ -η (d - d_safe) on these rows.
For vertical planes (n_z = 0) the projection changes nothing; for other planes ``project=True``
measures the distance of the point (x, y, 0). :func:`support_planes` builds the inward vertical
planes of a polygon's edges.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from wbcvfi.errors import ShapeError
from wbcvfi.kinematics import Kinematics
from wbcvfi.vfi.plane_task import check_plane
from wbcvfi.vfi.types import DistanceTerms

__all__ = ["support_planes", "com_plane_distances"]

_PROJ = np.diag([1.0, 1.0, 0.0])


def support_planes(vertices: np.ndarray, *, margin: float = 0.0) -> np.ndarray:
    """Vertical planes (m, 8) through the edges p_i -> p_{i+1} of a counter-clockwise polygon.

    ``vertices`` (m, 2 | 3) [m] (z ignored); the normals point inwards (left of each edge), and
    ``margin`` [m] moves every plane inwards. A clockwise polygon raises :class:`ShapeError`.
    """
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[0] < 3 or v.shape[1] not in (2, 3):
        raise ShapeError(f"vertices must have shape (m >= 3, 2 | 3), got {v.shape}")
    p = v[:, :2]
    e = np.roll(p, -1, axis=0) - p
    if 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]) <= 0:
        raise ShapeError("support_planes needs the vertices in counter-clockwise order (positive area)")
    length = np.linalg.norm(e, axis=1)
    if np.any(length < 1e-12):
        raise ShapeError("support_planes: repeated consecutive vertices")
    n = np.column_stack([-e[:, 1], e[:, 0]]) / length[:, None]
    out = np.zeros((p.shape[0], 8))
    out[:, 1:3] = n
    out[:, 4] = np.sum(p * n, axis=1) + margin
    return out


def com_plane_distances(
    kin: Kinematics,
    planes: np.ndarray,
    *,
    plane_dots: np.ndarray | None = None,
    plane_ddots: np.ndarray | None = None,
    project: bool = True,
    second_order: bool = False,
    names: Sequence[str] | None = None,
) -> DistanceTerms:
    """Signed distances (4.62) of the (projected) CoM to ``planes`` (k, 8) at the last ``kin.update``.

    ``plane_dots``/``plane_ddots`` (k, 8) are the planes' rates (moving support region; default
    static). ``second_order`` needs ``kin.update(q, v)``. Rows ``com_plane_<i>`` by default.
    """
    pl = check_plane(np.atleast_2d(np.asarray(planes, dtype=float)), "planes")
    k = pl.shape[0]
    P = _PROJ if project else np.eye(3)
    p, Jc = kin.com_jacobian()
    n, off = pl[:, 1:4], pl[:, 4]
    pp = P @ p
    d = n @ pp - off
    J = n @ (P @ Jc)
    rate = _rates(plane_dots, k, "plane_dots")
    zeta = None if rate is None else rate[:, 1:4] @ pp - rate[:, 4]
    Jdq = zd = None
    if second_order:
        PJdq = P @ (kin.com_jacobian_derivative() @ kin.v)
        pd = P @ (Jc @ kin.v)
        Jdq = n @ PJdq
        zd = np.zeros(k)
        if rate is not None:
            Jdq = Jdq + rate[:, 1:4] @ pd
            zd += rate[:, 1:4] @ pd
        acc = _rates(plane_ddots, k, "plane_ddots")
        if acc is not None:
            zd += acc[:, 1:4] @ pp - acc[:, 4]
    names = list(names) if names is not None else [f"com_plane_{i}" for i in range(k)]
    return DistanceTerms(d, J, zeta, Jdq, zd, names)


def _rates(value: Any, k: int, name: str) -> np.ndarray | None:
    if value is None:
        return None
    a = np.atleast_2d(np.asarray(value, dtype=float))
    if a.shape != (k, 8):
        raise ShapeError(f"{name} must have shape ({k}, 8), got {a.shape}")
    return a
