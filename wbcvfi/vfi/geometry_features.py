"""Local contact features of coal shapes and the second-order (normal-rate) term of a distance.

Second-order model
------------------
Let p1, p2 be coal's witness points and n the unit normal from body 1 to body 2, so that
p2 − p1 = d n (d the signed distance, negative in penetration). Each witness point lies on a
*feature* of its shape, written as a *core* swept by a radius ρ ≥ 0:

=================  =============================  ======  ==============================
shape / situation  core (body-fixed affine set)   ρ       tangent space T (dimension m)
=================  =============================  ======  ==============================
sphere             its centre (point)              r       {} (m = 0)
capsule, interior  its axis (line)                 r       axis (m = 1)
capsule, end cap   segment end point               r       {} (m = 0)
polytope vertex    the vertex                      0       {} (m = 0)
polytope edge      the edge's line                 0       edge direction (m = 1)
polytope face      the face's plane                0       face plane (m = 2)
halfspace, plane   the plane                       0       the plane (m = 2)
cylinder side      its axis (line)                 r       axis (m = 1)
cylinder cap       the cap's plane                 0       cap plane (m = 2)
anything else      unknown (cylinder rim, cone, ellipsoid, mesh)
=================  =============================  ======  ==============================

with core points c1 = p1 − ρ1 n, c2 = p2 + ρ2 n and w = c2 − c1 = D n, D = d + ρ1 + ρ2.
Polytopes (boxes, convex hulls) are classified from the set of vertices that attain the
support value in the witness direction (within ``tol`` m).

As long as the features persist, the cores' closest points slide on their cores:
ċ_i = V_i(c_i) + T_i σ_i, with V_i the velocity field of body i. Differentiating the
optimality conditions T_iᵀ w = 0 (T_i rotates with body i) gives, with G = [T1, T2],
τ = [−σ1; σ2], u = V2(c2) − V1(c1):

    GᵀG τ = −Gᵀu − [(ω1 × T1)ᵀ w; (ω2 × T2)ᵀ w],     ẇ = u + G τ   (minimum-norm τ),

and, since ḋ = nᵀu identically,

    d̈ = nᵀ(A2(c2) − A1(c1)) + κ,     κ = ṅᵀu + nᵀ(ω2 × T2σ2 − ω1 × T1σ1),

with A_i the material accelerations (J q̈ + J̇ q̇ for a robot body), ṅ = ω_f × n when body f
contributes a face (exact for any D), else ṅ = (I − n nᵀ) ẇ / D (set to 0 when |D| < 1e-9 m:
vertex/edge contact at zero distance, where n itself is undefined).

This is exact for sphere/capsule/halfspace pairs and for polytopes away from feature switches
(vertex ↔ edge ↔ face); at a switch d̈ is not defined (d is only piecewise smooth), and the
value of the current feature is returned. For *unknown* features κ = 0: the witness points are
treated as attached to their bodies and the normal's rotation is neglected.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import coal
import numpy as np

__all__ = ["Features", "LocalShape", "PairFeatures", "PolytopeBatch", "curvature_terms", "local_shape", "plane_bases"]

#: Support-set tolerance (m) for classifying polytope features.
DEFAULT_FEATURE_TOL = 1e-7
#: Angular tolerance (rad) of the polytope feature classification: a vertex at distance r (m) from
#: the extreme vertex joins the support set when its support value is within
#: ``tol + DEFAULT_NORMAL_TOL * r`` of the maximum. Measured on UR5 hull pairs (300 random states):
#: the smallest angle between the extreme vertex and another one is either < 1e-12 (exactly
#: coplanar), 1e-7–1e-6 (hull facets of float32 mesh vertices: coplanar up to rounding) or above
#: ~3e-6 (real geometry); coal warm-started from the previous query (``gjk_cache``) adds normal errors
#: of 1e-6–4e-5 rad, which split a face into a single "vertex" far from the witness point (issue 9 §2).
DEFAULT_NORMAL_TOL = 2e-6
#: A feature whose core lies farther than this (m) from coal's witness point is inconsistent with
#: it; such a side falls back to the attached-point ("unknown") model.
_CORE_TOL = 1e-6
_ANGLE_TOL = 1e-6  # rad, for cylinder side / cap classification


@dataclass
class Features:
    """Local features of m witness points (one side of m pairs), in the world frame.

    Attributes:
        kind: m kind names: "centre", "line", "end", "vertex", "edge", "face", "plane", "unknown".
        core: (m, 3) core points c [m] (witness point moved by ρ against the outward normal).
        rho: (m,) sweep radii ρ [m].
        T: (m, 3, 2) orthonormal tangent bases of the cores, zero-padded to 2 columns.
        face: (m,) True where the core is a plane (its normal is body-fixed).
        known: (m,) False where the second-order model cannot describe the feature.
    """

    kind: list[str]
    core: np.ndarray
    rho: np.ndarray
    T: np.ndarray
    face: np.ndarray
    known: np.ndarray

    @classmethod
    def unknown(cls, P: np.ndarray) -> Features:
        """m unknown features at the witness points P (m, 3) (attached-point model)."""
        m = len(P)
        return cls(["unknown"] * m, np.array(P, dtype=float), np.zeros(m), np.zeros((m, 3, 2)),
                   np.zeros(m, bool), np.zeros(m, bool))

    def set(self, i: int, kind: str, core: np.ndarray, rho: float = 0.0, T: np.ndarray | None = None,
            face: bool = False) -> None:
        """Overwrite feature i (``T``: (3, k) tangent columns, k <= 2)."""
        self.kind[i], self.core[i], self.rho[i], self.face[i], self.known[i] = kind, core, rho, face, True
        self.T[i] = 0.0
        if T is not None:
            self.T[i, :, : T.shape[1]] = T


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (broadcasting), without np.cross's overhead."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def plane_bases(normals: np.ndarray) -> np.ndarray:
    """Orthonormal bases (m, 3, 2) of the planes orthogonal to unit ``normals`` (m, 3)."""
    a = np.zeros_like(normals)
    use_x = np.abs(normals[:, 0]) < 0.9
    a[use_x, 0] = 1.0
    a[~use_x, 1] = 1.0
    t1 = _cross3(normals, a)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return np.stack([t1, _cross3(normals, t1)], axis=2)


class LocalShape:
    """Feature classifier of one coal geometry (built once; :meth:`features` per query).

    ``features(R, t, P, S)`` takes the geometry's world pose (R (3, 3), t (3,)), m witness points
    P (m, 3) on it and the outward directions S (m, 3) in which they are extreme (+n for body 1,
    −n for body 2). The base class knows no features (attached-point model).
    """

    def __init__(self, tol: float = DEFAULT_FEATURE_TOL) -> None:
        self.tol = tol

    def features(self, R: np.ndarray, t: np.ndarray, P: np.ndarray, S: np.ndarray) -> Features:
        return Features.unknown(P)


class _Sphere(LocalShape):
    def __init__(self, radius: float, tol: float) -> None:
        super().__init__(tol)
        self.radius = radius

    def features(self, R, t, P, S):
        m = len(P)
        return Features(["centre"] * m, np.tile(np.asarray(t, dtype=float), (m, 1)), np.full(m, self.radius),
                        np.zeros((m, 3, 2)), np.zeros(m, bool), np.ones(m, bool))


class _Swept(LocalShape):
    """Capsule (swept segment; ``flat=False``) or cylinder (``flat=True``) along local z."""

    def __init__(self, radius: float, half_length: float, flat: bool, tol: float) -> None:
        super().__init__(tol)
        self.radius, self.hl, self.flat = radius, half_length, flat

    def features(self, R, t, P, S):
        out = Features.unknown(P)
        axis = R[:, 2:3]
        s_ax = S @ R[:, 2]
        for i in range(len(P)):
            if self.flat:  # cylinder: side (line), cap (face) or rim (unknown)
                if abs(s_ax[i]) < _ANGLE_TOL:
                    out.set(i, "line", P[i] - self.radius * S[i], self.radius, axis)
                elif abs(s_ax[i]) > 1.0 - 0.5 * _ANGLE_TOL**2:
                    out.set(i, "face", P[i], 0.0, plane_bases(S[i : i + 1])[0], face=True)
                continue
            c = P[i] - self.radius * S[i]
            z = float(R[:, 2] @ (c - t))
            if abs(z) < self.hl - self.tol:
                out.set(i, "line", c, self.radius, axis)
            else:
                out.set(i, "end", t + np.copysign(self.hl, z) * R[:, 2], self.radius)
        return out


def _first_per_segment(mask: np.ndarray, seg: np.ndarray, nseg: int) -> np.ndarray:
    """Index of the first True of ``mask`` in each segment (``seg``: sorted segment ids; every
    segment must contain a True)."""
    hits = np.flatnonzero(mask)
    first = hits[np.r_[True, seg[hits][1:] != seg[hits][:-1]]]
    if len(first) != nseg:
        raise AssertionError("segment without a hit")
    return first


class PolytopeBatch:
    """Feature classification of m witness points on polytopes, vectorised over all of them.

    Built once from the local vertex arrays (N_i, 3) of the m sides (one per pair side; a geometry
    shared by several pairs is repeated). :meth:`features` classifies every side in a fixed number
    of numpy calls: support values h = V_i · (R_iᵀ s_i), the support set
    {h ≥ max h − (tol + normal_tol · r)} with r the distance (m) of a vertex from the extreme one
    (so that an error of ``normal_tol`` rad in the direction s cannot split a face or an edge), and
    for sets of 2+ vertices the collinearity test (edge, same scaled tolerance) or not (face).

    Consistency with the witness point: a "vertex" must coincide with it and an "edge" line pass
    through it (within 1e-6 m plus the scaled tolerance); otherwise the side is "unknown" (the
    attached-point model, exact at first order). So the result depends on coal's normal only
    through features that are within ``normal_tol`` of a switch, never on a 1e-7 m coincidence.
    """

    def __init__(self, vertices: list[np.ndarray], tol: float = DEFAULT_FEATURE_TOL,
                 normal_tol: float = DEFAULT_NORMAL_TOL, reach: np.ndarray | None = None) -> None:
        self.m, self.tol, self.normal_tol = len(vertices), tol, normal_tol
        sizes = np.array([len(v) for v in vertices], dtype=int)
        self.V = np.concatenate([np.asarray(v, dtype=float) for v in vertices]) if vertices else np.zeros((0, 3))
        self.seg = np.repeat(np.arange(self.m), sizes)
        self.starts = np.r_[0, np.cumsum(sizes)[:-1]] if self.m else np.zeros(0, int)
        self._vertices = vertices
        self._reach = reach if reach is not None else np.array(
            [2.0 * np.sqrt(np.max(np.sum((v - v.mean(axis=0)) ** 2, axis=1))) if len(v) else 0.0
             for v in vertices])  # >= the largest vertex-to-vertex distance [m]
        self._subsets: dict[bytes, tuple[np.ndarray, PolytopeBatch]] = {}
        self.last_near = np.zeros(len(self.V), bool)
        self._last_sub: tuple[np.ndarray, PolytopeBatch] | None = None

    def support_indices(self) -> list[tuple[int, ...]]:
        """Vertex indices (local to each side) of the support sets of the last :meth:`features` call
        (empty for sides left out by its ``active`` mask)."""
        if self._last_sub is not None:
            out: list[tuple[int, ...]] = [()] * self.m
            for i, idx in zip(self._last_sub[0], self._last_sub[1].support_indices()):
                out[i] = idx
            return out
        ends = np.r_[self.starts[1:], len(self.V)].astype(int) if self.m else np.zeros(0, int)
        return [tuple(np.flatnonzero(self.last_near[a:b]).tolist()) for a, b in zip(self.starts, ends)]

    def _subset(self, active: np.ndarray) -> tuple[np.ndarray, PolytopeBatch]:
        """The batch of the ``active`` sides only (cached per mask; masks change slowly in a loop)."""
        key = np.packbits(active).tobytes()
        hit = self._subsets.get(key)
        if hit is None:
            if len(self._subsets) >= 64:
                self._subsets.clear()
            rows = np.flatnonzero(active)
            hit = self._subsets[key] = (rows, PolytopeBatch([self._vertices[i] for i in rows], self.tol,
                                                            self.normal_tol, self._reach[rows]))
        return hit

    def support_sets(self, R: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Extreme vertex index (m,), support mask (N,) and support values h (N,) [m] for directions S (m, 3)."""
        seg, V = self.seg, self.V
        s_loc = np.einsum("kji,kj->ki", R, S)  # R^T s
        h = np.einsum("ij,ij->i", V, s_loc[seg])
        hmax = np.maximum.reduceat(h, self.starts)
        top = _first_per_segment(h >= hmax[seg], seg, self.m)
        floor = hmax[seg] - self.tol
        near = h >= floor - self.normal_tol * self._reach[seg]  # a superset: lever <= reach
        cand = np.flatnonzero(near)
        rel = V[cand] - V[top][seg[cand]]
        near[cand] = h[cand] >= floor[cand] - self.normal_tol * np.sqrt(np.einsum("ij,ij->i", rel, rel))
        return top, near, h

    def features(self, R: np.ndarray, t: np.ndarray, P: np.ndarray, S: np.ndarray,
                 active: np.ndarray | None = None) -> Features:
        """Features of the m sides: poses R (m, 3, 3), t (m, 3), witnesses P (m, 3), directions S (m, 3);
        ``active`` (m,) bool: classify only those sides (the others are "unknown")."""
        self._last_sub = None
        if active is not None and not active.all():
            rows, sub = self._subset(active)
            out = Features.unknown(P)
            if len(rows):
                _scatter(out, rows, sub.features(R[rows], t[rows], P[rows], S[rows]), np.arange(len(rows)))
            self._last_sub = (rows, sub)
            return out
        m, seg, V = self.m, self.seg, self.V
        top, near, _ = self.support_sets(R, S)
        self.last_near = near
        multi = np.add.reduceat(near.astype(np.int64), self.starts) > 1
        core = np.einsum("kij,kj->ki", R, V[top]) + t  # vertex rows; others get the witness point
        T = np.zeros((m, 3, 2))
        face = np.zeros(m, bool)
        known = np.ones(m, bool)
        kind = ["vertex"] * m
        known[np.sum((core - P) ** 2, axis=1) > _CORE_TOL**2] = False  # coal's point is not on that vertex
        if multi.any():
            rows = np.flatnonzero(multi)
            core[rows] = P[rows]
            known[rows] = True
            idx = np.flatnonzero(near & multi[seg])  # support-set entries of the multi rows
            r_of = seg[idx]
            change = np.r_[False, r_of[1:] != r_of[:-1]]
            local = np.cumsum(change)  # 0..len(rows)-1 per entry
            starts = np.flatnonzero(np.r_[True, change[1:]])
            E = V[idx] - V[idx[starts]][local]  # from the set's first vertex
            sq = np.einsum("ij,ij->i", E, E)
            sqmax = np.maximum.reduceat(sq, starts)
            longest = _first_per_segment(sq >= sqmax[local], local, len(rows))
            e = E[longest] / np.sqrt(np.maximum(sqmax, 1e-300))[:, None]
            off = np.maximum.reduceat(sq - np.einsum("ij,ij->i", E, e[local]) ** 2, starts)
            band = self.tol + self.normal_tol * np.sqrt(sqmax)
            is_edge = off < band**2
            er = rows[is_edge]
            T[er, :, 0] = np.einsum("kij,kj->ki", R[er], e[is_edge])
            # the edge's line must pass through coal's witness point
            w = P[er] - (np.einsum("kij,kj->ki", R[er], V[idx[starts]][is_edge]) + t[er])
            perp = w - np.einsum("ki,ki->k", w, T[er, :, 0])[:, None] * T[er, :, 0]
            known[er[np.sum(perp**2, axis=1) > (_CORE_TOL + band[is_edge]) ** 2]] = False
            face[rows[~is_edge]] = True
            if face.any():
                T[face] = plane_bases(S[face])
            for r, edge in zip(rows, is_edge):
                kind[r] = "edge" if edge else "face"
        if not known.all():
            bad = np.flatnonzero(~known)
            core[bad], T[bad], face[bad] = P[bad], 0.0, False
            for r in bad:
                kind[r] = "unknown"
        return Features(kind, core, np.zeros(m), T, face, known)


class _Polytope(LocalShape):
    """A single polytope (box corners or hull points); batched by :class:`PolytopeBatch`."""

    def __init__(self, vertices: np.ndarray, tol: float) -> None:
        super().__init__(tol)
        self.vertices = np.ascontiguousarray(vertices, dtype=float)

    def features(self, R, t, P, S):
        m = len(P)
        batch = PolytopeBatch([self.vertices] * m, self.tol)
        return batch.features(np.broadcast_to(R, (m, 3, 3)), np.broadcast_to(t, (m, 3)), P, S)


class _Flat(LocalShape):
    def features(self, R, t, P, S):
        m = len(P)
        return Features(["plane"] * m, np.array(P, dtype=float), np.zeros(m), plane_bases(S),
                        np.ones(m, bool), np.ones(m, bool))


def _box_corners(half: np.ndarray) -> np.ndarray:
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
    return signs * half


def local_shape(geometry: coal.CollisionGeometry, tol: float = DEFAULT_FEATURE_TOL) -> LocalShape:
    """The :class:`LocalShape` classifier of a coal geometry (unknown kinds: attached model)."""
    if isinstance(geometry, coal.Sphere):
        return _Sphere(float(geometry.radius), tol)
    if isinstance(geometry, coal.Capsule):
        return _Swept(float(geometry.radius), float(geometry.halfLength), False, tol)
    if isinstance(geometry, coal.Cylinder):
        return _Swept(float(geometry.radius), float(geometry.halfLength), True, tol)
    if isinstance(geometry, coal.Box):
        return _Polytope(_box_corners(np.asarray(geometry.halfSide, dtype=float)), tol)
    if isinstance(geometry, coal.ConvexBase):
        return _Polytope(np.asarray(geometry.points(), dtype=float), tol)
    if isinstance(geometry, (coal.Halfspace, coal.Plane)):
        return _Flat(tol)
    return LocalShape(tol)


class PairFeatures:
    """Features of both sides of k pairs, classified with as few numpy calls as possible.

    Args:
        geometries: coal geometry of every geometry id used by the pairs.
        pair_geoms: (k, 2) geometry ids of (body 1, body 2) of each pair.
        tol: polytope support-set tolerance (m).

    All polytope sides go through one :class:`PolytopeBatch`; other shapes are classified per
    (side, geometry) group.
    """

    def __init__(self, geometries: Sequence[coal.CollisionGeometry], pair_geoms: np.ndarray,
                 tol: float = DEFAULT_FEATURE_TOL) -> None:
        shapes = [local_shape(g, tol) for g in geometries]
        self.k = len(pair_geoms)
        self.pair_geoms = np.asarray(pair_geoms, dtype=int).reshape(-1, 2)
        poly = [(side, row) for side in (0, 1) for row in range(self.k)
                if isinstance(shapes[self.pair_geoms[row, side]], _Polytope)]
        self._poly_side = np.array([s for s, _ in poly], dtype=int)
        self._poly_row = np.array([r for _, r in poly], dtype=int)
        self._poly = PolytopeBatch([shapes[self.pair_geoms[r, s]].vertices for s, r in poly], tol)
        self._groups = []  # (side, geometry id, rows, LocalShape) of the non-polytope shapes
        for side in (0, 1):
            for gid in np.unique(self.pair_geoms[:, side]):
                if not isinstance(shapes[gid], _Polytope):
                    rows = np.flatnonzero(self.pair_geoms[:, side] == gid)
                    self._groups.append((side, int(gid), rows, shapes[gid]))

    def features(self, R: np.ndarray, t: np.ndarray, p1: np.ndarray, p2: np.ndarray,
                 n: np.ndarray, active: np.ndarray | None = None) -> tuple[Features, Features]:
        """Features of sides 1 and 2 given all geometry poses R (g, 3, 3), t (g, 3), witness points
        p1, p2 (k, 3) and normals n (k, 3); ``active`` (k,) bool: pairs to classify (polytope sides of
        the others are left "unknown")."""
        P, S = (p1, p2), (n, -n)
        sides = [Features.unknown(p1), Features.unknown(p2)]
        if self._poly.m:
            sd, rw = self._poly_side, self._poly_row
            gid = self.pair_geoms[rw, sd]
            Pp = np.where((sd == 0)[:, None], p1[rw], p2[rw])
            Sp = np.where((sd == 0)[:, None], n[rw], -n[rw])
            f = self._poly.features(R[gid], t[gid], Pp, Sp, None if active is None else active[rw])
            for side in (0, 1):
                sel = np.flatnonzero(sd == side)
                _scatter(sides[side], rw[sel], f, sel)
        for side, gid, rows, shape in self._groups:
            f = shape.features(R[gid], t[gid], P[side][rows], S[side][rows])
            _scatter(sides[side], rows, f, np.arange(len(rows)))
        self._last_kinds = (list(sides[0].kind), list(sides[1].kind))
        return sides[0], sides[1]

    def signatures(self) -> list[tuple[tuple, tuple]]:
        """Per pair of the last :meth:`features` call, the identity of both features: the support-set
        vertex indices of a polytope side, the kind name otherwise (two calls give equal signatures
        iff no feature switched in between, up to switches of a non-polytope's kind-preserving core)."""
        sig: list[list[tuple]] = [[(kind,) for kind in side] for side in self._last_kinds]
        if self._poly.m:
            for (side, row), idx in zip(zip(self._poly_side, self._poly_row), self._poly.support_indices()):
                sig[side][row] = idx
        return list(zip(sig[0], sig[1]))


def _scatter(dst: Features, rows: np.ndarray, src: Features, sel: np.ndarray) -> None:
    """dst[rows] = src[sel] for every field."""
    dst.core[rows], dst.rho[rows], dst.T[rows] = src.core[sel], src.rho[sel], src.T[sel]
    dst.face[rows], dst.known[rows] = src.face[sel], src.known[sel]
    for r, i in zip(rows, sel):
        dst.kind[r] = src.kind[i]


def curvature_terms(
    n: np.ndarray,
    D: np.ndarray,
    u: np.ndarray,
    omega1: np.ndarray,
    omega2: np.ndarray,
    T1: np.ndarray,
    T2: np.ndarray,
    face1: np.ndarray,
    face2: np.ndarray,
    known: np.ndarray,
    d_min: float = 1e-9,
) -> tuple[np.ndarray, np.ndarray]:
    """Batched κ (k,) [m/s²] and ṅ (k, 3) [1/s] of the module docstring.

    Args:
        n: (k, 3) unit normals from body 1 to body 2.
        D: (k,) core distances d + ρ1 + ρ2 [m] (w = D n).
        u: (k, 3) relative velocity V2(c2) − V1(c1) of the body-fixed core points [m/s].
        omega1, omega2: (k, 3) world angular velocities [rad/s].
        T1, T2: (k, 3, 2) zero-padded tangent bases of the cores.
        face1, face2: (k,) bool, the core of that side is a plane.
        known: (k,) bool, both features are modelled (else κ = 0, ṅ = 0).
        d_min: |D| below which ṅ is set to 0 when no face is involved (m).
    """
    w = D[:, None] * n
    G = np.concatenate([T1, T2], axis=2)  # (k, 3, 4)
    # (omega x t)^T w = omega^T (t x w), for every tangent column t
    rot1 = np.einsum("ki,kji->kj", omega1, _cross3(np.swapaxes(T1, 1, 2), w[:, None, :]))
    rot2 = np.einsum("ki,kji->kj", omega2, _cross3(np.swapaxes(T2, 1, 2), w[:, None, :]))
    b = -np.einsum("kij,ki->kj", G, u) - np.concatenate([rot1, rot2], axis=1)
    M = np.einsum("kij,kil->kjl", G, G)
    tau = np.einsum("kjl,kl->kj", np.linalg.pinv(M, rcond=1e-10), b)
    w_dot = u + np.einsum("kij,kj->ki", G, tau)
    slide1 = np.einsum("kij,kj->ki", T1, tau[:, :2])  # = -T1 sigma1
    slide2 = np.einsum("kij,kj->ki", T2, tau[:, 2:])  # = T2 sigma2
    P_wdot = w_dot - np.sum(n * w_dot, axis=1, keepdims=True) * n
    safe = np.abs(D) > d_min
    n_dot = np.where(safe[:, None], P_wdot / np.where(safe, D, 1.0)[:, None], 0.0)
    n_dot = np.where(face2[:, None], _cross3(omega2, n), n_dot)
    n_dot = np.where(face1[:, None], _cross3(omega1, n), n_dot)
    kappa = np.sum(n_dot * u, axis=1) + np.sum(n * (_cross3(omega2, slide2) + _cross3(omega1, slide1)), axis=1)
    return np.where(known, kappa, 0.0), np.where(known[:, None], n_dot, 0.0)
