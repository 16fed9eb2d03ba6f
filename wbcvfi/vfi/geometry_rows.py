"""Broad phase and near-parallel contact rows of :class:`~wbcvfi.vfi.geometry_pairs.CollisionPairs`.

Broad phase
-----------
Every distance geometry gets a body-fixed bounding sphere (centre c, radius r: exact for spheres,
boxes, capsules, cylinders; the bounding-box centre and farthest vertex for convex hulls; infinite
for halfspaces, planes and meshes). For a pair, ``|c1 − c2| − r1 − r2`` is a lower bound of the
signed distance (the spheres contain the shapes). :class:`BroadPhase` computes these bounds from
the geometry placements with a few numpy calls.

Contact rows (issue 9 §2)
-------------------------
One witness row per pair constrains only the current closest point. When a polytope is nearly
parallel to a face of the other body, the closest vertex alternates from step to step and the
command chatters. :class:`ContactRows` adds, for such a pair, up to ``extra`` rows, each the
signed distance of one hull vertex v of one body (side A) to the supporting plane of the other
body (side B) through its witness point, with coal's normal n fixed to body B:

    d_v = n·(p2 − v) = d + g_v   (v on body 1),      d_v = n·(v − p1) = d + g_v   (v on body 2),

g_v ≥ 0 the vertex's support gap along n. Both are smooth point-vs-plane distances with

    ḋ_v = nᵀ(V2(v) − V1(v)),      d̈_v = nᵀ(A2(v) − A1(v)) + 2 (ω_B × n)ᵀ (V2(v) − V1(v)),

V_i, A_i the material velocity/acceleration fields of body i at the world point v and ω_B the
angular velocity of the plane's body (the velocity of v relative to body B, rotated by ω_B, enters
twice: once through ṅ = ω_B × n and once through the change of V_B along the moving point).

Candidates: side B must present a face at its witness point (its support set along ∓n within
the scaled tolerance of :class:`~wbcvfi.vfi.geometry_features.PolytopeBatch` spans a plane, or B
is a halfspace/plane); the vertices of A within ``margin`` m of A's support value whose projection
onto the plane lies within B's face (its support set's bounding circle, widened by ``margin``).
Out of these, up to ``extra`` rows are chosen by farthest-point sampling in the plane, starting
from the witness point, so that they surround the contact patch. Since g_v ≥ 0, every such row is
≥ d at the current step and the pair's minimum over its rows is coal's distance.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import coal
import numpy as np

from wbcvfi.vfi.geometry_features import DEFAULT_FEATURE_TOL, DEFAULT_NORMAL_TOL, _box_corners

__all__ = ["BroadPhase", "ContactRows", "VertexRow", "bounding_sphere", "polytope_vertices"]


def polytope_vertices(geometry: coal.CollisionGeometry) -> np.ndarray | None:
    """Local vertices (N, 3) [m] of a box or convex hull, else ``None``."""
    if isinstance(geometry, coal.Box):
        return _box_corners(np.asarray(geometry.halfSide, dtype=float))
    if isinstance(geometry, coal.ConvexBase):
        return np.asarray(geometry.points(), dtype=float)
    return None


def bounding_sphere(geometry: coal.CollisionGeometry) -> tuple[np.ndarray, float]:
    """Body-fixed centre (3,) [m] and radius [m] of a sphere containing the geometry (inf: unbounded)."""
    zero = np.zeros(3)
    if isinstance(geometry, coal.Sphere):
        return zero, float(geometry.radius)
    if isinstance(geometry, coal.Capsule):
        return zero, float(geometry.halfLength + geometry.radius)
    if isinstance(geometry, coal.Cylinder):
        return zero, float(np.hypot(geometry.halfLength, geometry.radius))
    V = polytope_vertices(geometry)
    if V is None or len(V) == 0:
        return zero, np.inf
    c = 0.5 * (V.min(axis=0) + V.max(axis=0))
    return c, float(np.sqrt(np.max(np.sum((V - c) ** 2, axis=1))) * (1.0 + 1e-12) + 1e-12)


class BroadPhase:
    """Bounding-sphere lower bounds (k,) [m] of k pair distances.

    Args:
        geometries: coal geometry of every geometry id.
        pair_geoms: (k, 2) geometry ids of each pair.
    """

    def __init__(self, geometries: Sequence[coal.CollisionGeometry], pair_geoms: np.ndarray) -> None:
        spheres = [bounding_sphere(g) for g in geometries]
        self.centre = np.array([c for c, _ in spheres]).reshape(-1, 3)
        self.radius = np.array([r for _, r in spheres])
        self.pair_geoms = np.asarray(pair_geoms, dtype=int).reshape(-1, 2)
        self.rsum = self.radius[self.pair_geoms].sum(axis=1)

    def lower_bounds(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Lower bounds of the pair distances for geometry poses R (g, 3, 3), t (g, 3); −inf if unbounded."""
        c = np.einsum("gij,gj->gi", R, self.centre) + t
        a, b = self.pair_geoms[:, 0], self.pair_geoms[:, 1]
        gap = np.sqrt(np.sum((c[a] - c[b]) ** 2, axis=1)) - self.rsum
        return np.where(np.isfinite(self.rsum), gap, -np.inf)


@dataclass(frozen=True)
class VertexRow:
    """One contact row: world vertex ``point`` (3,) [m] on side ``vertex_side`` (0: body 1, 1: body 2),
    against the plane through the other side's witness point with normal n fixed to that side;
    ``gap`` = d_v − d ≥ 0 [m]."""

    point: np.ndarray
    vertex_side: int
    gap: float


class ContactRows:
    """Selection of the near-parallel vertex-vs-plane rows of k pairs (module docstring).

    Args:
        geometries: coal geometry of every geometry id.
        pair_geoms: (k, 2) geometry ids.
        extra: rows per pair besides the witness row (0: none).
        margin: support-gap window (m) for candidate vertices.
        tol, normal_tol: the support-set tolerances of the face test (m, rad).
    """

    def __init__(self, geometries: Sequence[coal.CollisionGeometry], pair_geoms: np.ndarray, extra: int,
                 margin: float, tol: float = DEFAULT_FEATURE_TOL, normal_tol: float = DEFAULT_NORMAL_TOL) -> None:
        self.extra, self.margin, self.tol, self.normal_tol = int(extra), float(margin), tol, normal_tol
        self.vertices = [polytope_vertices(g) for g in geometries]
        self.flat = [isinstance(g, (coal.Halfspace, coal.Plane)) for g in geometries]
        self.pair_geoms = np.asarray(pair_geoms, dtype=int).reshape(-1, 2)
        #: pairs that get the extra rows: one side with vertices, the other able to present a face
        self.eligible = np.array([self.extra > 0 and any(
            self.vertices[a] is not None and (self.vertices[b] is not None or self.flat[b])
            for a, b in ((g1, g2), (g2, g1))) for g1, g2 in self.pair_geoms], dtype=bool)

    def _face(self, gid: int, R: np.ndarray, t: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, float] | None:
        """Centre (3,) and radius [m] of the face of geometry gid extreme along s, or None (no face;
        (centre ignored, inf) for a halfspace/plane)."""
        if self.flat[gid]:
            return np.zeros(3), np.inf
        V = self.vertices[gid]
        if V is None:
            return None
        X = V @ R.T + t
        h = X @ s
        top = int(np.argmax(h))
        lever = np.linalg.norm(X - X[top], axis=1)
        F = X[h >= h[top] - self.tol - self.normal_tol * lever]
        if len(F) < 3:
            return None
        centre = F.mean(axis=0)
        sv = np.linalg.svd(F - centre, compute_uv=False)
        if sv[1] <= self.tol + self.normal_tol * sv[0]:  # collinear: an edge
            return None
        Fp = (F - centre) - np.outer((F - centre) @ s, s)
        return centre, float(np.sqrt(np.max(np.sum(Fp**2, axis=1))))

    def select(self, i: int, R: np.ndarray, t: np.ndarray, p1: np.ndarray, p2: np.ndarray,
               n: np.ndarray) -> list[VertexRow]:
        """Up to ``extra`` rows of pair i (geometry poses R (g, 3, 3), t (g, 3); witnesses p1, p2 (3,);
        unit normal n (3,) from body 1 to body 2)."""
        if not self.eligible[i]:
            return []
        cand_x, cand_side, cand_gap = [], [], []
        witness = (p1, p2)
        for side in (0, 1):
            ga, gb = self.pair_geoms[i, side], self.pair_geoms[i, 1 - side]
            V = self.vertices[ga]
            if V is None:
                continue
            s_a = n if side == 0 else -n  # A's outward direction towards B
            face = self._face(gb, R[gb], t[gb], -s_a)
            if face is None:
                continue
            X = V @ R[ga].T + t[ga]
            gap = s_a @ witness[side] - X @ s_a
            ok = gap <= self.margin
            if np.isfinite(face[1]):
                rel = X - face[0]
                lat = rel - np.outer(rel @ n, n)
                ok &= np.sum(lat**2, axis=1) <= (face[1] + self.margin) ** 2
            cand_x.append(X[ok])
            cand_side.append(np.full(int(ok.sum()), side))
            cand_gap.append(np.maximum(gap[ok], 0.0))
        if not cand_x:
            return []
        X, sides, gaps = np.concatenate(cand_x), np.concatenate(cand_side), np.concatenate(cand_gap)
        if len(X) == 0:
            return []
        lat = X - np.outer(X @ n, n)  # in-plane coordinates
        ref = 0.5 * (p1 + p2)
        dist = np.sum((lat - (ref - (ref @ n) * n)) ** 2, axis=1)
        chosen: list[int] = []
        for _ in range(min(self.extra, len(X))):
            j = int(np.argmax(dist))
            if chosen and dist[j] <= 1e-12:
                break  # the rest coincide with rows already chosen
            chosen.append(j)
            dist = np.minimum(dist, np.sum((lat - lat[j]) ** 2, axis=1))
        return [VertexRow(X[j], int(sides[j]), float(gaps[j])) for j in chosen]
