"""A temporal lower bound of the coal pairs' distances: the coal step's second broad phase
(:class:`~wbcvfi.vfi.geometry_step.CoalStep`), which skips the exact query of a pair that cannot have come within
the threshold since its last exact query.

Bound. A rigid body X (its points x in its geometry frame) placed at (R, p) and later at (R', p') moves each point
by ‖(R' − R) x + (p' − p)‖. With c the body's centre (the bounding sphere's, :func:`~wbcvfi.vfi.geometry_rows.
bounding_sphere`; x = c + y) and its reach ρ = max ‖x − c‖ over the body (:func:`geometry_reach`), every point moves
by at most

    δ_X = ‖R' − R‖₂ ρ + ‖c_w' − c_w‖,    c_w = R c + p (the centre in the world),

and for two bodies A, B (any two placements: the bound holds for any jump of the state, not only for small steps)

    d(A', B') ≥ d(A, B) − δ_A − δ_B

(for a' = the moved a, b' = the moved b: ‖a' − b'‖ ≥ ‖a − b‖ − δ_A − δ_B ≥ d(A, B) − δ_A − δ_B). For a rotation
change by θ, R' − R = R (Q − I) has singular values (2 sin(θ/2), 2 sin(θ/2), 0), so ‖R' − R‖₂ = ‖R' − R‖_F / √2:
computed from the entries' differences (no cancellation, unlike √(3 − tr(R'ᵀR)) near θ = 0), plus
:data:`_ROTATION_SLACK` for the rotations' rounding (singular values are 1-Lipschitz). A body of infinite reach
(plane, halfspace, a shape without a known bound) contributes δ = ‖c_w' − c_w‖ if its rotation did not change at all
(a translation moves every point by the same vector), else ∞.

The pair's d(A, B) is coal's exact distance at its last successful query (only a separated one, d > 0), the
placements those of that query (stored per pair: both rotations and world centres, :func:`remember`). coal's GJK
stops within ``gjk_tolerance`` (1 + d) of the distance (``wbcvfi.vfi.geometry_pairs``' accuracy note), so the bound
is lowered by ``margin[0] + margin[1] (1 + d)`` [m] (:func:`coherence_margin`: 1e-7 m + 100 tolerances (1 + d)).
A pair whose bound is above the threshold ``within`` (and > 0) is not queried: exactly like a pair that the
bounding-volume broad phase skips (its row reports this lower bound, J = 0, ``last_exact`` False).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import coal
import numba
import numpy as np

from wbcvfi.address_table import cview
from wbcvfi.vfi.geometry_rows import polytope_vertices

__all__ = ["coherence_margin", "geometry_reach", "reaches"]

_JIT = {"cache": True, "nogil": True}

#: an upper bound of ‖R' − R‖₂ − ‖R' − R‖_F / √2 for rotation matrices rounded to double precision
_ROTATION_SLACK = 1e-14

#: the bound's absolute margin [m] (rounding of the placements and of coal's results)
ABSOLUTE_MARGIN = 1e-7


def coherence_margin(gjk_tolerance: float) -> np.ndarray:
    """(absolute [m], relative) margin of the bound below coal's distance d: ``margin[0] + margin[1] (1 + d)``;
    coal's GJK stops within ``gjk_tolerance`` (1 + d), taken 100 times."""
    return np.array([ABSOLUTE_MARGIN, 100.0 * float(gjk_tolerance)])


def geometry_reach(geometry: Any, centre: np.ndarray) -> float:
    """ρ = max ‖x − centre‖ [m] over the geometry's points x (geometry frame; ``centre`` (3,) [m]), rounded up: the
    vertices of a box, a convex hull or a mesh; sphere, capsule, cylinder, cone, ellipsoid from their dimensions
    (about their origin, plus ‖centre‖); plus the swept-sphere radius of a coal shape; ∞ for a plane, a halfspace
    or any other geometry."""
    c = np.asarray(centre, dtype=float).reshape(3)
    swept = float(geometry.getSweptSphereRadius()) if hasattr(geometry, "getSweptSphereRadius") else 0.0
    V = polytope_vertices(geometry)
    if V is None and isinstance(geometry, coal.BVHModelBase) and geometry.num_vertices > 0:
        V = np.asarray(geometry.vertices(), dtype=float).reshape(-1, 3)
    if V is not None:
        if len(V) == 0:
            return np.inf
        r = float(np.sqrt(np.max(np.sum((V - c) ** 2, axis=1))))
    elif isinstance(geometry, coal.Sphere):
        r = float(geometry.radius) + float(np.linalg.norm(c))
    elif isinstance(geometry, coal.Capsule):
        r = float(geometry.halfLength + geometry.radius) + float(np.linalg.norm(c))
    elif isinstance(geometry, (coal.Cylinder, coal.Cone)):
        r = float(np.hypot(geometry.halfLength, geometry.radius)) + float(np.linalg.norm(c))
    elif isinstance(geometry, coal.Ellipsoid):
        r = float(np.max(np.asarray(geometry.radii, dtype=float))) + float(np.linalg.norm(c))
    else:
        return np.inf
    return (r + swept) * (1.0 + 1e-12) + 1e-12


def reaches(geometries: Sequence[Any], centres: np.ndarray) -> np.ndarray:
    """:func:`geometry_reach` (g,) [m] of every geometry about its centre (``centres`` (g, 3) [m])."""
    return np.array([geometry_reach(g, c) for g, c in zip(geometries, np.asarray(centres).reshape(-1, 3))], float)


@numba.njit(inline="always", **_JIT)
def coherence_arrays(F, QF, k, g, af, aq):  # noqa: ANN001, ANN201, PLR0913
    """The bound's arrays packed by :class:`~wbcvfi.vfi.geometry_step.CoalStep`: reach (g,) [m] and margin (2,) at
    offset af of F, d0 (k,) [m] and M0 (k, 2, 12) at offset aq of QF."""
    return F[af:af + g], F[af + g:af + g + 2], QF[aq:aq + k], cview(QF, aq + k, (k, 2, 12))


@numba.njit(inline="always", **_JIT)
def _world_centre(R, pos, centre, g, a):  # noqa: ANN001, ANN202
    """Component a of geometry g's centre in the world [m]: R c + p."""
    return R[g, a, 0] * centre[g, 0] + R[g, a, 1] * centre[g, 1] + R[g, a, 2] * centre[g, 2] + pos[g, a]


@numba.njit(inline="always", **_JIT)
def remember(R, pos, centre, pg, d, measured, d0, M0):  # noqa: ANN001, ANN201
    """After a step's exact queries (coal's distances d (k,) [m] of the ``measured`` pairs at the placements R
    (g, 3, 3), pos (g, 3)): a measured pair's d0 = d and M0[i, s] = (R row-major (9), world centre (3)) of its
    side s if d > 0; d0 = 0 (no bound) if not. The other pairs keep theirs (still a valid bound). ``measured`` is
    cleared (the step's read sets it again after the next query: a step stopped between its placements and its
    read cannot pair these distances with the next placements)."""
    for i in range(pg.shape[0]):
        if not measured[i]:
            continue
        measured[i] = False
        if not (d[i] > 0.0):  # (touching, penetrating or NaN: no bound)
            d0[i] = 0.0
            continue
        d0[i] = d[i]
        for s in range(2):
            g = pg[i, s]
            for a in range(3):
                for b in range(3):
                    M0[i, s, 3 * a + b] = R[g, a, b]
                M0[i, s, 9 + a] = _world_centre(R, pos, centre, g, a)


@numba.njit(inline="always", **_JIT)
def _drift(R, pos, centre, reach, g, M0, i, s):  # noqa: ANN001, ANN202, PLR0913
    """δ [m]: how far any point of geometry g can have moved since its placement M0[i, s] (the module docstring)."""
    f = 0.0
    for a in range(3):
        for b in range(3):
            e = R[g, a, b] - M0[i, s, 3 * a + b]
            f += e * e
    t = 0.0
    for a in range(3):
        e = _world_centre(R, pos, centre, g, a) - M0[i, s, 9 + a]
        t += e * e
    drift = np.sqrt(t)
    if f > 0.0:  # (∞ for an unbounded geometry that rotated)
        drift += (np.sqrt(0.5 * f) + _ROTATION_SLACK) * reach[g]
    return drift


@numba.njit(inline="always", **_JIT)
def temporal_bound(R, pos, centre, reach, margin, d0, M0, i, pg):  # noqa: ANN001, ANN201, PLR0913
    """Pair i's lower bound [m] at the placements R, pos: d0 − δ_A − δ_B − margin (−∞ without a bound)."""
    if not (d0[i] > 0.0):
        return -np.inf
    drift = _drift(R, pos, centre, reach, pg[i, 0], M0, i, 0) + _drift(R, pos, centre, reach, pg[i, 1], M0, i, 1)
    return d0[i] - drift - (margin[0] + margin[1] * (1.0 + d0[i]))


@numba.njit(inline="always", **_JIT)
def raise_bounds(R, pos, centre, reach, margin, pg, within, d0, M0, lb):  # noqa: ANN001, ANN201, PLR0913
    """lb[i] = pair i's :func:`temporal_bound` where lb[i] ≤ within [m] and the temporal bound is > within and > 0
    (the pair is then skipped); the other lb unchanged (the queried pairs keep the broad phase's bound)."""
    for i in range(pg.shape[0]):
        if not (lb[i] > within) and d0[i] > 0.0:
            b = temporal_bound(R, pos, centre, reach, margin, d0, M0, i, pg)
            if b > within and b > 0.0:
                lb[i] = b


@numba.njit(**_JIT)
def temporal_bounds(R, pos, centre, reach, margin, pg, d0, M0, out):  # noqa: ANN001, ANN201, PLR0913
    """Every pair's :func:`temporal_bound` into out (k,) [m] (the tests' entry point)."""
    for i in range(pg.shape[0]):
        out[i] = temporal_bound(R, pos, centre, reach, margin, d0, M0, i, pg)


@numba.njit(**_JIT)
def remember_all(R, pos, centre, pg, d, measured, d0, M0):  # noqa: ANN001, ANN201
    """:func:`remember` as a call (the tests' entry point)."""
    remember(R, pos, centre, pg, d, measured, d0, M0)
