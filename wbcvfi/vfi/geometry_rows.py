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

Vertices are the polytope's (boxes, convex hulls), or points sampled on a cylinder's rims
(:func:`contact_vertices`). Candidates: side B must present a face at its witness point (its
support set along ∓n within the scaled tolerance of
:class:`~wbcvfi.vfi.geometry_features.PolytopeBatch` spans a plane, or B is a halfspace/plane;
:meth:`ContactRows.screen` tests this for all near pairs in one batch); the vertices of A within
``margin`` m of A's support value whose projection onto the plane lies within B's face (its
support set's bounding circle, widened by ``margin``). Of candidates that project into the same
``spacing``-sized square of the plane only the lowest is kept (a prism's upper rim never shadows
its lower rim); out of these, up to ``extra`` rows are chosen by farthest-point sampling in the
plane, starting from the witness point, so that they surround the contact patch; the sampling
maximises the in-plane distance to the rows already chosen minus 10 times the gap (a vertex 1 mm
higher must be 1 cm farther out to be preferred).

Soundness: B lies in its supporting halfspace, so d_v ≤ the distance from v to B: holding
d_v ≥ d_safe is conservative (the plane is unbounded; near B's face boundary it may constrain a
little more than needed). Since g_v ≥ 0 every row is ≥ d at the current step, and the pair's
minimum over its rows is coal's distance. The rows change vertex from step to step; the row
*slots* (names, count) do not.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import coal
import numpy as np

from wbcvfi.vfi.geometry_features import DEFAULT_FEATURE_TOL, DEFAULT_NORMAL_TOL, PolytopeBatch, _box_corners

_SCREEN_MIN = 4  # ContactRows.screen batches the face test from this many near pairs on
_GAP_WEIGHT = 10.0  # in-plane distance (m) a vertex must gain per m of support gap to be preferred

__all__ = ["BroadPhase", "ContactRows", "VertexRow", "bounding_sphere", "contact_vertices", "polytope_vertices"]


def polytope_vertices(geometry: coal.CollisionGeometry) -> np.ndarray | None:
    """Local vertices (N, 3) [m] of a box or convex hull, else ``None``."""
    if isinstance(geometry, coal.Box):
        return _box_corners(np.asarray(geometry.halfSide, dtype=float))
    if isinstance(geometry, coal.ConvexBase):
        return np.asarray(geometry.points(), dtype=float)
    return None


#: Points sampled on each rim of a cylinder for its contact rows (a cap against a face).
CYLINDER_RIM_POINTS = 24


def contact_vertices(geometry: coal.CollisionGeometry) -> np.ndarray | None:
    """Local points (N, 3) [m] of the contact rows: polytope vertices, or for a cylinder
    ``CYLINDER_RIM_POINTS`` points on each rim (surface points: their rows are exact point-vs-plane
    distances, and the caps act as faces); else ``None``."""
    if isinstance(geometry, coal.Cylinder):
        r, hl = float(geometry.radius), float(geometry.halfLength)
        a = np.linspace(0.0, 2 * np.pi, CYLINDER_RIM_POINTS, endpoint=False)
        ring = np.stack([r * np.cos(a), r * np.sin(a), np.zeros_like(a)], axis=1)
        return np.concatenate([ring + [0.0, 0.0, -hl], ring + [0.0, 0.0, hl]])
    return polytope_vertices(geometry)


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


def bounding_box(geometry: coal.CollisionGeometry) -> np.ndarray:
    """Half extents (3,) [m] of a box in the geometry's frame, centred at :func:`bounding_sphere`'s centre, that
    contains the geometry (an oriented bounding box once placed); −1 (3,) if unbounded (halfspace, plane)."""
    if isinstance(geometry, coal.Sphere):
        return np.full(3, float(geometry.radius))
    if isinstance(geometry, coal.Capsule):
        r = float(geometry.radius)
        return np.array([r, r, float(geometry.halfLength) + r])
    if isinstance(geometry, coal.Cylinder):
        r = float(geometry.radius)
        return np.array([r, r, float(geometry.halfLength)])
    V = polytope_vertices(geometry)
    if V is None or len(V) == 0:
        return np.full(3, -1.0)
    return 0.5 * (V.max(axis=0) - V.min(axis=0)) * (1.0 + 1e-12) + 1e-12


def _plane_basis(n: np.ndarray) -> np.ndarray:
    """Orthonormal basis (3, 2) of the plane orthogonal to the unit vector n."""
    if abs(n[0]) < 0.9:  # n × e_x, then n × t1
        t1 = np.array([0.0, n[2], -n[1]])
    else:  # n × e_y
        t1 = np.array([-n[2], 0.0, n[0]])
    t1 /= np.sqrt(t1 @ t1)
    t2 = np.array([n[1] * t1[2] - n[2] * t1[1], n[2] * t1[0] - n[0] * t1[2], n[0] * t1[1] - n[1] * t1[0]])
    return np.stack([t1, t2], axis=1)


class BroadPhase:
    """Lower bounds (k,) [m] of k pair distances: the bounding spheres' |c1 − c2| − r1 − r2, and where one side is
    a box or a halfspace the signed distance of the other side's bounding sphere to it (its box SDF minus r, or
    n·c − offset − r), which is tighter there (a robot link above a table), and where both sides are bounded the
    separation of their oriented bounding boxes (:func:`bounding_box`) along the centre line and the six box axes,
    a·(c2 − c1) − Σ h1_i |a·e1_i| − Σ h2_i |a·e2_i| with a the better sign (tighter for long links side by side);
    the largest bound is kept. Each is ≤ the signed distance of the geometries, in penetration too (a body inside a
    sphere needs at most the sphere's separating translation; the signed distance of convex bodies is the largest
    separation along any unit axis, and a body's support along an axis is at most its box's).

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
        # side kinds: 1 box (half extents in ``half``), 2 halfspace {x : n·x <= offset} (``plane`` = n, offset)
        self.kind = np.array([1 if isinstance(g, coal.Box) else 2 if isinstance(g, coal.Halfspace) else 0
                              for g in geometries], dtype=np.int64)
        self.half = np.array([np.asarray(g.halfSide, float) if k == 1 else np.zeros(3)
                              for g, k in zip(geometries, self.kind)]).reshape(-1, 3)
        self.plane = np.array([np.r_[np.asarray(g.n, float), float(g.d)] if k == 2 else np.zeros(4)
                               for g, k in zip(geometries, self.kind)]).reshape(-1, 4)
        self.box_half = np.array([bounding_box(g) for g in geometries]).reshape(-1, 3)
        pg = self.pair_geoms
        self._boxed = np.flatnonzero((self.box_half[pg[:, 0], 0] >= 0) & (self.box_half[pg[:, 1], 0] >= 0))
        self._sides = [(s, kind, np.flatnonzero((self.kind[pg[:, s]] == kind) & np.isfinite(self.radius[pg[:, 1 - s]])))
                       for s in (0, 1) for kind in (1, 2)]

    def lower_bounds(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Lower bounds of the pair distances for geometry poses R (g, 3, 3), t (g, 3); −inf if unbounded."""
        c = np.einsum("gij,gj->gi", R, self.centre) + t
        a, b = self.pair_geoms[:, 0], self.pair_geoms[:, 1]
        gap = np.sqrt(np.sum((c[a] - c[b]) ** 2, axis=1)) - self.rsum
        gap = np.where(np.isfinite(self.rsum), gap, -np.inf)
        for s, kind, i in self._sides:
            if not i.size:
                continue
            gs, go = self.pair_geoms[i, s], self.pair_geoms[i, 1 - s]
            x = np.einsum("kji,kj->ki", R[gs], c[go] - t[gs])  # the sphere's centre in the box / halfspace frame
            if kind == 1:
                e = np.abs(x) - self.half[gs]
                sdf = np.sqrt(np.sum(np.maximum(e, 0.0) ** 2, axis=1)) + np.minimum(e.max(axis=1), 0.0)
            else:
                sdf = np.sum(x * self.plane[gs, :3], axis=1) - self.plane[gs, 3]
            gap[i] = np.maximum(gap[i], sdf - self.radius[go])
        i = self._boxed
        if i.size:  # oriented boxes: separation along the centre line and the 6 box axes (rows of ``axes``)
            a, b = self.pair_geoms[i, 0], self.pair_geoms[i, 1]
            dc = c[b] - c[a]
            length = np.sqrt(np.sum(dc**2, axis=1))
            u = dc / np.where(length > 0.0, length, 1.0)[:, None]
            axes = np.concatenate([u[:, None, :], np.swapaxes(R[a], 1, 2), np.swapaxes(R[b], 1, 2)], axis=1)
            support = (np.abs(axes @ R[a]) * self.box_half[a][:, None, :]).sum(axis=2) + (
                np.abs(axes @ R[b]) * self.box_half[b][:, None, :]).sum(axis=2)
            sep = np.abs(np.einsum("kaj,kj->ka", axes, dc)) - support
            sep[length == 0.0, 0] = -np.inf  # (no centre line)
            gap[i] = np.maximum(gap[i], sep.max(axis=1))
        return gap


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
        margin: support-gap window (m) for candidate vertices (``spacing`` = margin / 4).
        tol, normal_tol: the support-set tolerances of the face test (m, rad).
    """

    def __init__(self, geometries: Sequence[coal.CollisionGeometry], pair_geoms: np.ndarray, extra: int,
                 margin: float, tol: float = DEFAULT_FEATURE_TOL, normal_tol: float = DEFAULT_NORMAL_TOL) -> None:
        self.extra, self.margin, self.tol, self.normal_tol = int(extra), float(margin), tol, normal_tol
        self.spacing = 0.25 * self.margin
        self.vertices = [contact_vertices(g) for g in geometries]
        self.flat = [isinstance(g, (coal.Halfspace, coal.Plane)) for g in geometries]
        self.pair_geoms = np.asarray(pair_geoms, dtype=int).reshape(-1, 2)
        #: pairs that get the extra rows: one side with vertices, the other able to present a face
        self.eligible = np.array([self.extra > 0 and any(
            self.vertices[a] is not None and (self.vertices[b] is not None or self.flat[b])
            for a, b in ((g1, g2), (g2, g1))) for g1, g2 in self.pair_geoms], dtype=bool)
        # face sides of the eligible pairs (a polytope B facing a vertex side A), screened in one batch
        has_v = [v is not None for v in self.vertices]
        pg = self.pair_geoms
        combos = [(i, b) for i in np.flatnonzero(self.eligible) for b in (0, 1) if has_v[pg[i, 1 - b]] and has_v[pg[i, b]]]
        self._combo = np.array(combos, dtype=int).reshape(-1, 2)
        self._always = np.array([any(self.flat[pg[i, b]] and has_v[pg[i, 1 - b]] for b in (0, 1))
                                 for i in range(len(pg))], dtype=bool)  # a vertex side against a halfspace/plane
        self._screen = PolytopeBatch([self.vertices[self.pair_geoms[i, b]] for i, b in self._combo], tol, normal_tol)

    def screen(self, pairs: np.ndarray, R: np.ndarray, t: np.ndarray, n: np.ndarray) -> np.ndarray:
        """The subset of ``pairs`` (indices) where a side may present a face (3+ support vertices, or a
        halfspace/plane): only those can get contact rows. n: (k, 3) normals of all pairs."""
        if len(pairs) <= _SCREEN_MIN:  # select() tests the face itself; the batch pays off for many pairs
            return pairs
        keep = self._always[pairs]
        if len(self._combo):
            want = np.zeros(len(self.pair_geoms), bool)
            want[pairs] = True
            use = want[self._combo[:, 0]]
            if use.any():
                i, b = self._combo[use, 0], self._combo[use, 1]
                gid = self.pair_geoms[i, b]
                rows, sub = self._screen._subset(use) if not use.all() else (np.arange(len(use)), self._screen)
                S = np.where((b == 1)[:, None], -n[i], n[i])  # B's outward direction towards A
                _, near, _ = sub.support_sets(R[gid], S)
                count = np.add.reduceat(near.astype(np.int64), sub.starts)
                face_pairs = np.zeros(len(self.pair_geoms), bool)
                face_pairs[i[count >= 3]] = True
                keep |= face_pairs[pairs]
        return pairs[keep]

    def _face(self, gid: int, R: np.ndarray, t: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, float] | None:
        """Centre (3,) and radius [m] of the face of geometry gid extreme along s, or None (no face;
        (centre ignored, inf) for a halfspace/plane)."""
        if self.flat[gid]:
            return np.zeros(3), np.inf
        V = self.vertices[gid]
        if V is None:
            return None
        h = V @ (R.T @ s)  # local support values
        top = int(np.argmax(h))
        rel = V - V[top]
        lever = np.sqrt(np.einsum("ij,ij->i", rel, rel))
        F = V[h >= h[top] - self.tol - self.normal_tol * lever]
        if len(F) < 3:
            return None
        E = F - F[0]
        sq = np.einsum("ij,ij->i", E, E)
        j = int(np.argmax(sq))
        e = E[j] / np.sqrt(sq[j])
        off = sq - (E @ e) ** 2
        if off.max() <= (self.tol + self.normal_tol * np.sqrt(sq[j])) ** 2:  # collinear: an edge
            return None
        centre = F.mean(axis=0)
        s_loc = R.T @ s
        C = F - centre
        C = C - np.outer(C @ s_loc, s_loc)
        return R @ centre + t, float(np.sqrt(np.max(np.einsum("ij,ij->i", C, C))))

    def select(self, i: int, R: np.ndarray, t: np.ndarray, p1: np.ndarray, p2: np.ndarray,
               n: np.ndarray) -> list[VertexRow]:
        """Up to ``extra`` rows of pair i (geometry poses R (g, 3, 3), t (g, 3); witnesses p1, p2 (3,);
        unit normal n (3,) from body 1 to body 2)."""
        if not self.eligible[i]:
            return []
        cand_x, cand_side, cand_gap = [], [], []
        witness = (p1, p2)
        B = _plane_basis(n)
        mid = 0.5 * (p1 + p2)
        for side in (0, 1):
            ga, gb = self.pair_geoms[i, side], self.pair_geoms[i, 1 - side]
            V = self.vertices[ga]
            if V is None or not (self.flat[gb] or self.vertices[gb] is not None):
                continue
            s_a = n if side == 0 else -n  # A's outward direction towards B
            gap = s_a @ (witness[side] - t[ga]) - V @ (R[ga].T @ s_a)  # (in local coordinates: one matvec)
            near = np.flatnonzero(gap <= self.margin)
            X, gap = V[near] @ R[ga].T + t[ga], gap[near]
            lat = (X - mid) @ B
            ok = np.einsum("ij,ij->i", lat, lat) > self.spacing**2  # not redundant with the witness row
            if not ok.any():
                continue
            face = self._face(gb, R[gb], t[gb], -s_a)
            if face is None:
                continue
            if np.isfinite(face[1]):
                fl = lat - (face[0] - mid) @ B
                ok &= np.einsum("ij,ij->i", fl, fl) <= (face[1] + self.margin) ** 2
            cand_x.append(X[ok])
            cand_side.append(np.full(int(ok.sum()), side))
            cand_gap.append(np.maximum(gap[ok], 0.0))
        if not cand_x:
            return []
        X, sides, gaps = np.concatenate(cand_x), np.concatenate(cand_side), np.concatenate(cand_gap)
        if len(X) == 0:
            return []
        lat = (X - mid) @ B  # in-plane coordinates (m, 2), origin at the witness
        # of vertices in the same spacing-sized cell of the plane, keep the lowest (smallest gap)
        order = np.argsort(gaps, kind="stable")
        cells = np.floor(lat[order] / self.spacing).astype(np.int64)
        _, first = np.unique(cells[:, 0] * (1 << 31) + cells[:, 1], return_index=True)
        keep = order[first]
        X, sides, gaps, lat = X[keep], sides[keep], gaps[keep], lat[keep]
        dist = np.sqrt(np.einsum("ij,ij->i", lat, lat))
        chosen: list[int] = []
        for _ in range(min(self.extra, len(X))):
            j = int(np.argmax(dist - _GAP_WEIGHT * gaps))
            if dist[j] <= 1e-9:
                break  # the rest coincide with rows already chosen
            chosen.append(j)
            dl = lat - lat[j]
            dist = np.minimum(dist, np.sqrt(np.einsum("ij,ij->i", dl, dl)))
        chosen.sort()  # (a deterministic slot order: by cell)
        return [VertexRow(X[j], int(sides[j]), float(gaps[j])) for j in chosen]
