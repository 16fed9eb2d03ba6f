"""Support polygon (approximation) area and its Jacobian (thesis §4.4, (4.41)-(4.54)).

The SPA is the polygon of contact points p_i projected on the ground (x-y) plane ("p_xy: the first
two lines of vec3 p", after (4.41)), e.g. foot corners (fixed) and a hand contact point (moving).
The thesis writes the area of the quadrilateral as two triangles, A = ½ |e d sin α + a b sin φ_c|
(4.41), and differentiates φ_c = arccos((a² + b² - c²)/(2ab)) (4.46)-(4.52). That Jacobian divides
by a, b and by sin φ_c (through (4.47)), so it degrades as the triangle degenerates.

Here the same area is computed with the shoelace formula on the vertices taken in order,

    A = ½ Σ_i (x_i y_{i+1} - x_{i+1} y_i)                            [m²],

which is the (4.41) area for a convex polygon whose vertices are listed counter-clockwise
(positive; negative for clockwise order), and is a polynomial in the coordinates: its gradient
∂A/∂p_i = ½ S (p_{i+1} - p_{i-1}), S = [[0, 1], [-1, 0]], and every higher derivative are finite
and exact for any configuration, including collinear (zero-area) triangles, where |A| would
have a kink. The sign is kept deliberately (the vertex order fixes the orientation); use
:func:`ccw_order` once to order the vertices.

    Ȧ = Σ_i ∂A/∂p_i · ṗ_i = J_A q̇,  J_A = Σ_i ∂A/∂p_iᵀ J_{p_i,xy}     (4.52)-(4.54)
    J̇_A q̇ = Σ_i ½ (S (ṗ_{i+1} - ṗ_{i-1}))ᵀ ṗ_i + Σ_i ∂A/∂p_iᵀ J̇_{p_i,xy} q̇.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from wbcvfi.dq import algebra as dqa
from wbcvfi.errors import ShapeError
from wbcvfi.kinematics import Kinematics, Site, translation_jacobian, translation_jacobian_derivative
from wbcvfi.vfi.types import DistanceTerms

__all__ = ["polygon_area", "polygon_area_gradient", "ccw_order", "support_polygon_area_terms", "support_polygon_area"]

_S = np.array([[0.0, 1.0], [-1.0, 0.0]])


def _xy(p: Any, name: str = "points") -> np.ndarray:
    a = np.asarray(p, dtype=float)
    if a.ndim != 2 or a.shape[1] not in (2, 3, 4) or a.shape[0] < 3:
        raise ShapeError(f"{name} must have shape (m >= 3, 2 | 3 | 4), got {a.shape}")
    return a[:, 1:3] if a.shape[1] == 4 else a[:, :2]  # pure quaternion (0, x, y, z), or (x, y[, z])


def polygon_area(points: np.ndarray) -> float:
    """Signed area [m²] of the polygon with vertices ``points`` (m, 2 | 3 | 4) in order, projected on x-y."""
    p = _xy(points)
    nxt = np.roll(p, -1, axis=0)
    return 0.5 * float(np.sum(p[:, 0] * nxt[:, 1] - nxt[:, 0] * p[:, 1]))


def polygon_area_gradient(points: np.ndarray) -> np.ndarray:
    """∂A/∂p_i = ½ S (p_{i+1} - p_{i-1}) (m, 2) [m] of :func:`polygon_area` w.r.t. the x-y coordinates."""
    p = _xy(points)
    return 0.5 * (np.roll(p, -1, axis=0) - np.roll(p, 1, axis=0)) @ _S.T


def ccw_order(points: np.ndarray) -> np.ndarray:
    """Indices ordering ``points`` (m, 2 | 3 | 4) counter-clockwise about their x-y centroid.

    For vertices of a convex polygon this is the order that makes :func:`polygon_area` positive.
    """
    p = _xy(points)
    c = p - p.mean(axis=0)
    return np.argsort(np.arctan2(c[:, 1], c[:, 0]), kind="stable")


def support_polygon_area_terms(
    points: np.ndarray,
    J_points: np.ndarray,
    *,
    qdot: np.ndarray | None = None,
    J_points_dot: np.ndarray | None = None,
    name: str = "support_polygon_area",
) -> DistanceTerms:
    """Area A (4.41), Jacobian J_A (4.54) and (with ``qdot`` and ``J_points_dot``) J̇_A q̇ of a polygon.

    Args:
        points: vertex positions (m, 3) [m] (or pure quaternions (m, 4)), in polygon order.
        J_points: their translation Jacobians (m, 3 | 4, n) (rows x, y, z, or 0, x, y, z); zero for
            fixed points.
        qdot: joint velocities (n,), J_points_dot: time derivatives of J_points, for second order.

    Returns:
        one row: d = A [m²], J = J_A [m² per unit q̇], ζ = 0 (contact points move only with q).
    """
    p = _xy(points)
    Jp = np.asarray(J_points, dtype=float)
    if Jp.ndim != 3 or Jp.shape[0] != p.shape[0] or Jp.shape[1] != np.shape(points)[1]:
        raise ShapeError(f"J_points must have shape ({p.shape[0]}, {np.shape(points)[1]}, n), got {Jp.shape}")
    rows = slice(1, 3) if Jp.shape[1] == 4 else slice(0, 2)
    Jxy = Jp[:, rows, :]
    G = polygon_area_gradient(p)
    J = np.einsum("mi,min->n", G, Jxy)
    Jdq = None
    if qdot is not None and J_points_dot is not None:
        qd = np.asarray(qdot, dtype=float)
        pd = Jxy @ qd  # (m, 2)
        Gd = 0.5 * (np.roll(pd, -1, axis=0) - np.roll(pd, 1, axis=0)) @ _S.T
        Jxy_dot = np.asarray(J_points_dot, dtype=float)[:, rows, :]
        Jdq = float(np.sum(Gd * pd) + np.einsum("mi,mi->", G, Jxy_dot @ qd))
    return DistanceTerms(np.array([polygon_area(p)]), J[None], None, None if Jdq is None else [Jdq], None, [name])


def support_polygon_area(
    kin: Kinematics,
    vertices: Sequence[Any],
    *,
    second_order: bool = False,
    name: str = "support_polygon_area",
) -> DistanceTerms:
    """Support-polygon-approximation area (4.41)-(4.54) of ``vertices`` at the last ``kin.update``.

    Each vertex, in polygon order (counter-clockwise for a positive area), is either a robot site
    (frame name / id / :class:`Site`, e.g. a hand contact point) or a fixed world point (3,) [m]
    (e.g. a foot corner of fixed feet, as assumed by the thesis). The area is to be *maximised*
    (a task with η < 0 in §6.2) or kept above a bound (a keep-away VFI on A - A_min).
    """
    n = kin.nv
    m = len(vertices)
    P = np.zeros((m, 3))
    J = np.zeros((m, 3, n))
    Jd = np.zeros((m, 3, n)) if second_order else None
    robot = [i for i, v in enumerate(vertices) if isinstance(v, (str, int, np.integer, Site))]
    for i in set(range(m)) - set(robot):
        P[i] = np.asarray(vertices[i], dtype=float).reshape(3)
    if robot:
        sites = [vertices[i] for i in robot]
        if second_order:
            x, Jx, xd, Jxd = kin.pose_jacobian_derivatives(sites)
            Jd[robot] = translation_jacobian_derivative(x, Jx, xd, Jxd)[:, 1:, :]
        else:
            x, Jx = kin.pose_jacobians(sites)
        P[robot] = dqa.translation(x)[:, 1:]
        J[robot] = translation_jacobian(x, Jx)[:, 1:, :]
    return support_polygon_area_terms(
        P, J, qdot=kin.v if second_order else None, J_points_dot=Jd, name=name
    )
