"""Compiled (numba) rows of :class:`~wbcvfi.vfi.geometry_pairs.CollisionPairs`: features, contact rows, jets.

The engine's coal path. coal gives the signed distances, witness points and normals of the pairs
(``pinocchio.computeDistances``); everything after that runs in two compiled calls per query:

1. :func:`_classify` — the local feature of both witness points of every pair (core point, sweep
   radius ρ, tangent basis, face flag; the table of :mod:`wbcvfi.vfi.geometry_features`) and the
   near-parallel contact rows (vertex-vs-plane rows of :mod:`wbcvfi.vfi.geometry_rows`: candidate
   vertices within the support-gap window whose projection lies in the other body's face, one per
   ``spacing`` cell, chosen by farthest-point sampling from the witness).
2. :func:`_assemble` — the jets of the body-fixed row points (:func:`~wbcvfi.vfi.compiled.world_point_jets`),
   then per row ḋ = nᵀ(J_c2 − J_c1) q̇ + ζ, ζ = nᵀ(v_env2 − v_env1), and at second order
   J̇q̇ = nᵀ(A2 − A1) + κ (the normal-rate/sliding term, solved by the minimum-norm
   GᵀG τ = −Gᵀu − rot system), ζ̇ = nᵀ(a_env2 − a_env1) + κ_env, and for a contact row
   d̈_v = nᵀ(A2 − A1) + 2 (ω_B × n)ᵀ(V2 − V1).

The formulas, tolerances and tie-breaking (first index of a maximum, stable ordering of the
candidates by gap then by cell) are those of the numpy modules, which stay as the test oracle
(``CollisionPairs(..., compiled=False)``); ``tests/test_coal_compiled.py`` checks both give the same rows,
features and contact vertices on random states of real robots and every shape kind. The numpy
modules' docstrings derive the formulas.
"""

from __future__ import annotations

from typing import Any

import coal
import numba
import numpy as np

from wbcvfi.vfi.compiled import world_point_jets
from wbcvfi.vfi.geometry_features import _ANGLE_TOL, _CORE_TOL, DEFAULT_NORMAL_TOL, _box_corners
from wbcvfi.vfi.geometry_rows import _GAP_WEIGHT, contact_vertices

__all__ = ["CompiledPairRows", "KIND_NAMES"]

_JIT = {"cache": True, "nogil": True}
# geometry kinds
_G_SPHERE, _G_CAPSULE, _G_CYLINDER, _G_POLY, _G_FLAT, _G_OTHER = 0, 1, 2, 3, 4, 5
# feature kinds (index into KIND_NAMES)
KIND_NAMES = ("centre", "line", "end", "vertex", "edge", "face", "plane", "unknown")
_K_CENTRE, _K_LINE, _K_END, _K_VERTEX, _K_EDGE, _K_FACE, _K_PLANE, _K_UNKNOWN = range(8)


def _geometry_kind(g: Any) -> tuple[int, float, float, np.ndarray | None]:
    """(kind, radius, half length, feature vertices) of a coal geometry (the cases of ``local_shape``)."""
    if isinstance(g, coal.Sphere):
        return _G_SPHERE, float(g.radius), 0.0, None
    if isinstance(g, coal.Capsule):
        return _G_CAPSULE, float(g.radius), float(g.halfLength), None
    if isinstance(g, coal.Cylinder):
        return _G_CYLINDER, float(g.radius), float(g.halfLength), None
    if isinstance(g, coal.Box):
        return _G_POLY, 0.0, 0.0, _box_corners(np.asarray(g.halfSide, dtype=float))
    if isinstance(g, coal.ConvexBase):
        return _G_POLY, 0.0, 0.0, np.asarray(g.points(), dtype=float)
    if isinstance(g, (coal.Halfspace, coal.Plane)):
        return _G_FLAT, 0.0, 0.0, None
    return _G_OTHER, 0.0, 0.0, None


def _flat_table(arrays: list[np.ndarray | None]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Concatenated (N, 3) rows, start (g,) and count (g,) (count −1: none)."""
    start = np.zeros(len(arrays), np.int64)
    count = np.full(len(arrays), -1, np.int64)
    rows, at = [], 0
    for i, a in enumerate(arrays):
        if a is None:
            continue
        a = np.ascontiguousarray(a, dtype=float).reshape(-1, 3)
        start[i], count[i] = at, len(a)
        rows.append(a)
        at += len(a)
    V = np.concatenate(rows) if rows else np.zeros((0, 3))
    return np.ascontiguousarray(V), start, count


def _reach(V: np.ndarray, start: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Per geometry, 2 × the largest distance of a vertex from the vertices' mean (≥ any vertex-to-vertex
    distance) [m], times 1 + 1e-9 against rounding; 0 without vertices."""
    out = np.zeros(len(start))
    for g, (a, c) in enumerate(zip(start, count)):
        if c > 0:
            W = V[a:a + c]
            out[g] = 2.0 * np.sqrt(np.max(np.sum((W - W.mean(axis=0)) ** 2, axis=1))) * (1.0 + 1e-9) + 1e-12
    return out


# ------------------------------------------------------------------------------------------ small kernels
@numba.njit(inline="always", **_JIT)
def _plane_basis(n0, n1, n2, T):  # noqa: ANN001, ANN202 - T (3, 2) = [n × a / |n × a|, n × t1], a = e_x or e_y
    if abs(n0) < 0.9:
        a0, a1, a2 = 0.0, n2, -n1
    else:
        a0, a1, a2 = -n2, 0.0, n0
    s = np.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    a0, a1, a2 = a0 / s, a1 / s, a2 / s
    T[0, 0], T[1, 0], T[2, 0] = a0, a1, a2
    T[0, 1] = n1 * a2 - n2 * a1
    T[1, 1] = n2 * a0 - n0 * a2
    T[2, 1] = n0 * a1 - n1 * a0


@numba.njit(**_JIT)
def _support(V, R, s, tol, ntol, near, h, reach):  # noqa: ANN001, ANN202
    """Support set of vertices V (N, 3) (local) of a body at rotation R along the world direction s:
    near[j] = h_j ≥ max h − tol − ntol·|V_j − V_top| (h: scratch (≥ N,); ``reach`` ≥ the largest
    vertex-to-vertex distance [m]); returns (top, count, hmax)."""
    s0 = R[0, 0] * s[0] + R[1, 0] * s[1] + R[2, 0] * s[2]
    s1 = R[0, 1] * s[0] + R[1, 1] * s[1] + R[2, 1] * s[2]
    s2 = R[0, 2] * s[0] + R[1, 2] * s[1] + R[2, 2] * s[2]
    N = V.shape[0]
    top, hmax = 0, -np.inf
    for j in range(N):
        h[j] = V[j, 0] * s0 + V[j, 1] * s1 + V[j, 2] * s2
        if h[j] > hmax:
            hmax, top = h[j], j
    count = 0
    floor = hmax - tol
    loose = floor - ntol * reach  # a superset: the lever |V_j − V_top| is at most ``reach``
    for j in range(N):
        near[j] = False
        if h[j] < loose:
            continue
        e0, e1, e2 = V[j, 0] - V[top, 0], V[j, 1] - V[top, 1], V[j, 2] - V[top, 2]
        near[j] = h[j] >= floor - ntol * np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        if near[j]:
            count += 1
    return top, count, hmax


@numba.njit(**_JIT)
def _polytope_feature(V, R, t, P, S, tol, ntol, core, T, near, h, reach):  # noqa: ANN001, ANN202
    """Vertex / edge / face feature of a polytope side (PolytopeBatch.features); returns (kind, face, known)."""
    top, count, _ = _support(V, R, S, tol, ntol, near, h, reach)
    T[:, :] = 0.0
    if count <= 1:  # a vertex: it must coincide with coal's witness point
        for a in range(3):
            core[a] = R[a, 0] * V[top, 0] + R[a, 1] * V[top, 1] + R[a, 2] * V[top, 2] + t[a]
        dd = (core[0] - P[0]) ** 2 + (core[1] - P[1]) ** 2 + (core[2] - P[2]) ** 2
        if dd > _CORE_TOL**2:
            core[:] = P
            return _K_UNKNOWN, False, False
        return _K_VERTEX, False, True
    core[:] = P
    f = -1
    for j in range(V.shape[0]):
        if near[j]:
            f = j
            break
    sqmax, longest = -1.0, -1
    for j in range(V.shape[0]):
        if near[j]:
            sq = (V[j, 0] - V[f, 0]) ** 2 + (V[j, 1] - V[f, 1]) ** 2 + (V[j, 2] - V[f, 2]) ** 2
            if sq > sqmax:
                sqmax, longest = sq, j
    scale = np.sqrt(max(sqmax, 1e-300))
    e0, e1, e2 = ((V[longest, 0] - V[f, 0]) / scale, (V[longest, 1] - V[f, 1]) / scale,
                  (V[longest, 2] - V[f, 2]) / scale)
    off = -np.inf
    for j in range(V.shape[0]):
        if near[j]:
            E0, E1, E2 = V[j, 0] - V[f, 0], V[j, 1] - V[f, 1], V[j, 2] - V[f, 2]
            pr = E0 * e0 + E1 * e1 + E2 * e2
            off = max(off, E0 * E0 + E1 * E1 + E2 * E2 - pr * pr)
    band = tol + ntol * np.sqrt(sqmax)
    if off < band * band:  # an edge: its line must pass through coal's witness point
        for a in range(3):
            T[a, 0] = R[a, 0] * e0 + R[a, 1] * e1 + R[a, 2] * e2
        w = np.empty(3)
        for a in range(3):
            w[a] = P[a] - (R[a, 0] * V[f, 0] + R[a, 1] * V[f, 1] + R[a, 2] * V[f, 2] + t[a])
        along = w[0] * T[0, 0] + w[1] * T[1, 0] + w[2] * T[2, 0]
        perp = 0.0
        for a in range(3):
            perp += (w[a] - along * T[a, 0]) ** 2
        if perp > (_CORE_TOL + band) ** 2:
            T[:, :] = 0.0
            return _K_UNKNOWN, False, False
        return _K_EDGE, False, True
    _plane_basis(S[0], S[1], S[2], T)
    return _K_FACE, True, True


@numba.njit(**_JIT)
def _side_feature(gk, rad, hl, V, R, t, P, S, tol, ntol, core, T):  # noqa: ANN001, ANN202
    """Feature of one witness point P on a geometry of kind gk, extreme along S; returns (kind, ρ, face, known)."""
    T[:, :] = 0.0
    if gk == _G_SPHERE:
        core[:] = t
        return _K_CENTRE, rad, False, True
    if gk == _G_CAPSULE:
        for a in range(3):
            core[a] = P[a] - rad * S[a]
        z = R[0, 2] * (core[0] - t[0]) + R[1, 2] * (core[1] - t[1]) + R[2, 2] * (core[2] - t[2])
        if abs(z) < hl - tol:
            T[0, 0], T[1, 0], T[2, 0] = R[0, 2], R[1, 2], R[2, 2]
            return _K_LINE, rad, False, True
        sg = hl if z >= 0.0 else -hl
        for a in range(3):
            core[a] = t[a] + sg * R[a, 2]
        return _K_END, rad, False, True
    if gk == _G_CYLINDER:
        s_ax = S[0] * R[0, 2] + S[1] * R[1, 2] + S[2] * R[2, 2]
        if abs(s_ax) < _ANGLE_TOL:
            for a in range(3):
                core[a] = P[a] - rad * S[a]
            T[0, 0], T[1, 0], T[2, 0] = R[0, 2], R[1, 2], R[2, 2]
            return _K_LINE, rad, False, True
        core[:] = P
        if abs(s_ax) > 1.0 - 0.5 * _ANGLE_TOL**2:
            _plane_basis(S[0], S[1], S[2], T)
            return _K_FACE, 0.0, True, True
        return _K_UNKNOWN, 0.0, False, False
    if gk == _G_FLAT:
        core[:] = P
        _plane_basis(S[0], S[1], S[2], T)
        return _K_PLANE, 0.0, True, True
    core[:] = P
    return _K_UNKNOWN, 0.0, False, False


@numba.njit(**_JIT)
def _face(V, R, t, s, tol, ntol, centre, near, h, reach):  # noqa: ANN001, ANN202
    """Radius [m] of the face of vertices V (local) extreme along s, its world centre in ``centre``;
    −1 if the support set is not a face (fewer than 3 vertices, or collinear; ContactRows._face)."""
    N = V.shape[0]
    top, count, _ = _support(V, R, s, tol, ntol, near, h, reach)
    if count < 3:
        return -1.0
    f = -1
    for j in range(N):
        if near[j]:
            f = j
            break
    sqmax, longest = -1.0, -1
    for j in range(N):
        if near[j]:
            sq = (V[j, 0] - V[f, 0]) ** 2 + (V[j, 1] - V[f, 1]) ** 2 + (V[j, 2] - V[f, 2]) ** 2
            if sq > sqmax:
                sqmax, longest = sq, j
    r = np.sqrt(sqmax)
    e0, e1, e2 = (V[longest, 0] - V[f, 0]) / r, (V[longest, 1] - V[f, 1]) / r, (V[longest, 2] - V[f, 2]) / r
    off = -np.inf
    c = np.zeros(3)
    for j in range(N):
        if near[j]:
            E0, E1, E2 = V[j, 0] - V[f, 0], V[j, 1] - V[f, 1], V[j, 2] - V[f, 2]
            pr = E0 * e0 + E1 * e1 + E2 * e2
            off = max(off, E0 * E0 + E1 * E1 + E2 * E2 - pr * pr)
            c[0] += V[j, 0]
            c[1] += V[j, 1]
            c[2] += V[j, 2]
    if off <= (tol + ntol * r) ** 2:  # collinear: an edge
        return -1.0
    c /= count
    sl = np.empty(3)
    for a in range(3):
        sl[a] = R[0, a] * s[0] + R[1, a] * s[1] + R[2, a] * s[2]
    rad2 = 0.0
    for j in range(N):
        if near[j]:
            C0, C1, C2 = V[j, 0] - c[0], V[j, 1] - c[1], V[j, 2] - c[2]
            pr = C0 * sl[0] + C1 * sl[1] + C2 * sl[2]
            rad2 = max(rad2, (C0 - pr * sl[0]) ** 2 + (C1 - pr * sl[1]) ** 2 + (C2 - pr * sl[2]) ** 2)
    for a in range(3):
        centre[a] = R[a, 0] * c[0] + R[a, 1] * c[1] + R[a, 2] * c[2] + t[a]
    return np.sqrt(rad2)


@numba.njit(**_JIT)
def _select(i, pg, CV, cv_start, cv_count, cv_reach, flat, R, pos, p1, p2, n, margin, spacing, extra, tol, ntol,
            out_x, out_side, out_gap, X, L, G, SD, near, h):  # noqa: ANN001, ANN202
    """Up to ``extra`` contact rows of pair i (ContactRows.select): vertices, sides and gaps; returns their count.
    X, L, G, SD, near, h: scratch arrays (≥ the two sides' vertex counts)."""
    B = np.empty((3, 2))
    _plane_basis(n[0], n[1], n[2], B)
    mid = np.empty(3)
    for a in range(3):
        mid[a] = 0.5 * (p1[a] + p2[a])
    m = 0
    centre = np.empty(3)
    s_a = np.empty(3)
    for side in range(2):
        ga, gb = pg[i, side], pg[i, 1 - side]
        if cv_count[ga] < 0 or not (flat[gb] or cv_count[gb] >= 0):
            continue
        V = CV[cv_start[ga]:cv_start[ga] + cv_count[ga]]
        sgn = 1.0 if side == 0 else -1.0
        for a in range(3):
            s_a[a] = sgn * n[a]
        w = p1 if side == 0 else p2
        Ra, ta = R[ga], pos[ga]
        sl0 = Ra[0, 0] * s_a[0] + Ra[1, 0] * s_a[1] + Ra[2, 0] * s_a[2]
        sl1 = Ra[0, 1] * s_a[0] + Ra[1, 1] * s_a[1] + Ra[2, 1] * s_a[2]
        sl2 = Ra[0, 2] * s_a[0] + Ra[1, 2] * s_a[1] + Ra[2, 2] * s_a[2]
        base = s_a[0] * (w[0] - ta[0]) + s_a[1] * (w[1] - ta[1]) + s_a[2] * (w[2] - ta[2])
        radius = -2.0  # B's face, computed on first need
        c0 = c1 = 0.0
        for j in range(V.shape[0]):
            gap = base - (V[j, 0] * sl0 + V[j, 1] * sl1 + V[j, 2] * sl2)
            if gap > margin:
                continue
            x0 = Ra[0, 0] * V[j, 0] + Ra[0, 1] * V[j, 1] + Ra[0, 2] * V[j, 2] + ta[0]
            x1 = Ra[1, 0] * V[j, 0] + Ra[1, 1] * V[j, 1] + Ra[1, 2] * V[j, 2] + ta[1]
            x2 = Ra[2, 0] * V[j, 0] + Ra[2, 1] * V[j, 1] + Ra[2, 2] * V[j, 2] + ta[2]
            l0 = (x0 - mid[0]) * B[0, 0] + (x1 - mid[1]) * B[1, 0] + (x2 - mid[2]) * B[2, 0]
            l1 = (x0 - mid[0]) * B[0, 1] + (x1 - mid[1]) * B[1, 1] + (x2 - mid[2]) * B[2, 1]
            if not (l0 * l0 + l1 * l1 > spacing * spacing):
                continue
            if radius == -2.0:
                if flat[gb]:
                    radius = np.inf
                else:
                    radius = _face(CV[cv_start[gb]:cv_start[gb] + cv_count[gb]], R[gb], pos[gb], -s_a, tol, ntol,
                                   centre, near, h, cv_reach[gb])
                    if radius >= 0.0:
                        c0 = (centre[0] - mid[0]) * B[0, 0] + (centre[1] - mid[1]) * B[1, 0] + (centre[2] - mid[2]) * B[2, 0]
                        c1 = (centre[0] - mid[0]) * B[0, 1] + (centre[1] - mid[1]) * B[1, 1] + (centre[2] - mid[2]) * B[2, 1]
            if radius < 0.0:
                break  # B shows no face on this side
            if np.isfinite(radius):
                if (l0 - c0) ** 2 + (l1 - c1) ** 2 > (radius + margin) ** 2:
                    continue
            X[m, 0], X[m, 1], X[m, 2] = x0, x1, x2
            L[m, 0], L[m, 1] = l0, l1
            G[m] = max(gap, 0.0)
            SD[m] = side
            m += 1
    if m == 0:
        return 0
    # of candidates in the same spacing cell, keep the lowest (stable by gap); then order by cell key
    order = np.argsort(G[:m], kind="mergesort")
    keys = np.empty(m, np.int64)
    for r in range(m):
        j = order[r]
        keys[r] = np.int64(np.floor(L[j, 0] / spacing)) * (1 << 31) + np.int64(np.floor(L[j, 1] / spacing))
    by_key = np.argsort(keys, kind="mergesort")
    keep = np.empty(m, np.int64)
    nk = 0
    for r in range(m):
        if r == 0 or keys[by_key[r]] != keys[by_key[r - 1]]:
            keep[nk] = order[by_key[r]]
            nk += 1
    dist = np.empty(nk)
    for r in range(nk):
        j = keep[r]
        dist[r] = np.sqrt(L[j, 0] ** 2 + L[j, 1] ** 2)
    chosen = np.empty(min(extra, nk), np.int64)
    nc = 0
    for _ in range(min(extra, nk)):
        best, jb = -np.inf, -1
        for r in range(nk):
            val = dist[r] - _GAP_WEIGHT * G[keep[r]]
            if val > best:
                best, jb = val, r
        if dist[jb] <= 1e-9:
            break
        chosen[nc] = jb
        nc += 1
        lj = keep[jb]
        for r in range(nk):
            lr = keep[r]
            dist[r] = min(dist[r], np.sqrt((L[lr, 0] - L[lj, 0]) ** 2 + (L[lr, 1] - L[lj, 1]) ** 2))
    chosen = np.sort(chosen[:nc])
    for c in range(nc):
        j = keep[chosen[c]]
        out_x[c] = X[j]
        out_side[c] = SD[j]
        out_gap[c] = G[j]
    return nc


@numba.njit(**_JIT)
def _classify(pg, gk, grad, ghl, FV, fv_start, fv_count, fv_reach, CV, cv_start, cv_count, cv_reach, flat, eligible, slot,
              R, pos, d, p1, n, active, features, contact_limit, tol, ntol, margin, spacing, extra,
              P, D, T1, T2, face, known, kinds, d_row, plane_side, ok, gaps, unused_offset):  # noqa: ANN001, ANN201
    """Features of both sides of every pair (if ``features``) and the contact rows: row points P (rows, 2, 3),
    core distances D (k,), tangent bases T1, T2 (k, 3, 2), face flags (k, 2), known (k,), kinds (k, 2), row
    distances d_row (rows,), the plane side of each contact row (−1: none), ok (rows,) and the contact gaps."""
    k = pg.shape[0]
    nr = P.shape[0]
    core = np.empty(3)
    S = np.empty(3)
    nmax = 1
    for g in range(gk.shape[0]):
        nmax = max(nmax, fv_count[g], 2 * cv_count[g])
    near = np.empty(2 * nmax, np.bool_)
    h = np.empty(2 * nmax)
    X = np.empty((2 * nmax, 3))
    L = np.empty((2 * nmax, 2))
    G = np.empty(2 * nmax)
    SD = np.empty(2 * nmax, np.int64)
    Pw = np.empty(3)
    p2 = np.empty(3)
    for i in range(k):
        ok[i] = active[i]
        D[i] = d[i]
        known[i] = False
        face[i, 0] = face[i, 1] = False
        kinds[i, 0] = kinds[i, 1] = _K_UNKNOWN
        T1[i] = 0.0
        T2[i] = 0.0
        P[i, 0] = p1[i]
        for a in range(3):
            P[i, 1, a] = p1[i, a] + d[i] * n[i, a]
        d_row[i] = d[i]
        plane_side[i] = -1
        if not features:
            continue
        kn = True
        for side in range(2):
            g = pg[i, side]
            sgn = 1.0 if side == 0 else -1.0
            for a in range(3):
                S[a] = sgn * n[i, a]
            Tm = T1[i] if side == 0 else T2[i]
            Pw[:] = P[i, side]
            if not active[i] and (gk[g] == _G_POLY or np.isnan(n[i, 0])):  # (skipped pairs: no polytope
                # features; none at all without witnesses)
                kind, rho, fc, kk = _K_UNKNOWN, 0.0, False, False
                core[:] = Pw
                Tm[:, :] = 0.0
            elif gk[g] == _G_POLY:
                kind, fc, kk = _polytope_feature(FV[fv_start[g]:fv_start[g] + fv_count[g]], R[g], pos[g], Pw, S,
                                                 tol, ntol, core, Tm, near, h, fv_reach[g])
                rho = 0.0
            else:
                kind, rho, fc, kk = _side_feature(gk[g], grad[g], ghl[g], FV, R[g], pos[g], Pw, S, tol, ntol,
                                                  core, Tm)
            kinds[i, side], face[i, side] = kind, fc
            kn = kn and kk
            D[i] += rho
            P[i, side] = core
        known[i] = kn
    for r in range(k, nr):
        ok[r] = False
        plane_side[r] = -1
        P[r] = 0.0
        gaps[r] = 0.0
    out_x = np.empty((max(extra, 1), 3))
    out_side = np.empty(max(extra, 1), np.int64)
    out_gap = np.empty(max(extra, 1))
    for i in range(k):
        first = slot[i]
        if first < 0:
            continue
        for j in range(extra):
            d_row[first + j] = d[i] + unused_offset
        if not (active[i] and d[i] < contact_limit and eligible[i]):
            continue
        for a in range(3):
            p2[a] = p1[i, a] + d[i] * n[i, a]
        c = _select(i, pg, CV, cv_start, cv_count, cv_reach, flat, R, pos, p1[i], p2, n[i], margin, spacing,
                    extra, tol, ntol, out_x, out_side, out_gap, X, L, G, SD, near, h)
        for j in range(c):
            r = first + j
            P[r, 0] = out_x[j]
            P[r, 1] = out_x[j]
            d_row[r] = d[i] + out_gap[j]
            plane_side[r] = 1 - out_side[j]
            ok[r] = True
            gaps[r] = out_gap[j]


@numba.njit(inline="always", **_JIT)
def _cross(a, b, out):  # noqa: ANN001, ANN202
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@numba.njit(inline="always", **_JIT)
def _dot3(a, b):  # noqa: ANN001, ANN202
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@numba.njit(**_JIT)
def _pinv_sym(M, rcond, out):  # noqa: ANN001, ANN202
    """Pseudo-inverse of a small symmetric positive semi-definite M (m, m) into ``out``: cyclic Jacobi
    eigen-decomposition M = V diag(λ) Vᵀ (for such M the eigenvalues are the singular values), then
    V diag(1/λ for λ > rcond · max λ, else 0) Vᵀ — numpy.linalg.pinv's cut-off, without a LAPACK call."""
    m = M.shape[0]
    A = M.copy()
    V = np.eye(m)
    for _ in range(60):
        off = 0.0
        for p in range(m):
            for q in range(p + 1, m):
                off += A[p, q] * A[p, q]
        scale = 0.0
        for p in range(m):
            scale += A[p, p] * A[p, p]
        if off <= 1e-32 * scale or off == 0.0:
            break
        for p in range(m):
            for q in range(p + 1, m):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
                c = 1.0 / np.sqrt(t * t + 1.0)
                sn = t * c
                for r in range(m):  # A ← Jᵀ A J
                    arp, arq = A[r, p], A[r, q]
                    A[r, p], A[r, q] = c * arp - sn * arq, sn * arp + c * arq
                for r in range(m):
                    apr, aqr = A[p, r], A[q, r]
                    A[p, r], A[q, r] = c * apr - sn * aqr, sn * apr + c * aqr
                for r in range(m):
                    vrp, vrq = V[r, p], V[r, q]
                    V[r, p], V[r, q] = c * vrp - sn * vrq, sn * vrp + c * vrq
    lmax = 0.0
    for p in range(m):
        lmax = max(lmax, abs(A[p, p]))
    out[:, :] = 0.0
    for p in range(m):
        lam = A[p, p]
        if lam > rcond * lmax and lam > 0.0:
            inv = 1.0 / lam
            for r in range(m):
                for c2 in range(m):
                    out[r, c2] += V[r, p] * inv * V[c2, p]


@numba.njit(**_JIT)
def _kappa(n, D, u, om1, om2, T1, T2, face1, face2):  # noqa: ANN001, ANN202
    """κ of one pair (geometry_features.curvature_terms): the minimum-norm sliding rates τ of
    GᵀG τ = −Gᵀu − [(ω1 × T1)ᵀw; (ω2 × T2)ᵀw], then κ = ṅᵀu + nᵀ(ω2 × T2σ2 − ω1 × T1σ1)."""
    G = np.zeros((3, 4))
    for a in range(3):
        G[a, 0], G[a, 1], G[a, 2], G[a, 3] = T1[a, 0], T1[a, 1], T2[a, 0], T2[a, 1]
    w = np.empty(3)
    for a in range(3):
        w[a] = D * n[a]
    b = np.zeros(4)
    cx = np.empty(3)
    col = np.empty(3)
    for c in range(4):
        for a in range(3):
            col[a] = G[a, c]
        _cross(col, w, cx)
        b[c] = -_dot3(col, u) - (_dot3(om1, cx) if c < 2 else _dot3(om2, cx))
    M = np.empty((4, 4))
    for r in range(4):
        for c in range(4):
            M[r, c] = G[0, r] * G[0, c] + G[1, r] * G[1, c] + G[2, r] * G[2, c]
    Mp = np.empty((4, 4))
    _pinv_sym(M, 1e-10, Mp)
    tau = np.zeros(4)
    for r in range(4):
        for c in range(4):
            tau[r] += Mp[r, c] * b[c]
    wd = np.empty(3)
    s1 = np.empty(3)
    s2 = np.empty(3)
    for a in range(3):
        s1[a] = G[a, 0] * tau[0] + G[a, 1] * tau[1]
        s2[a] = G[a, 2] * tau[2] + G[a, 3] * tau[3]
        wd[a] = u[a] + s1[a] + s2[a]
    nd = np.zeros(3)
    if face1:
        _cross(om1, n, nd)
    elif face2:
        _cross(om2, n, nd)
    elif abs(D) > 1e-9:
        nw = _dot3(n, wd)
        for a in range(3):
            nd[a] = (wd[a] - nw * n[a]) / D
    c1 = np.empty(3)
    c2 = np.empty(3)
    _cross(om2, s2, c2)
    _cross(om1, s1, c1)
    return _dot3(nd, u) + _dot3(n, c2) + _dot3(n, c1)


@numba.njit(**_JIT)
def _assemble(axes, Tw, Tdot, support, joints, pair, P, n, ok, plane_side, env_rows, env_v, env_a, env_om,
              second, curvature, moving_env, D, T1, T2, face, known, same_tol, d_row, d, unused_offset,
              Jd, zeta, acc, zeta_dot):  # noqa: ANN001, ANN201
    """Row Jacobians Jd (rows, nv), ζ, J̇q̇ and ζ̇ (rows,) from the row points P (rows, 2, 3) (module docstring);
    contact rows that move like their witness row are switched off (ok, d_row, plane_side updated)."""
    nr, nv = P.shape[0], axes.shape[0]
    k = D.shape[0]
    jet = np.empty((1, 3, 3 + nv))
    pt = np.empty((1, 3))
    jn = np.empty(1, np.int64)
    V = np.zeros((nr, 2, 3))
    A = np.zeros((nr, 2, 3))
    Om = np.zeros((nr, 2, 3))
    for r in range(nr):
        Jd[r] = 0.0
        if not ok[r]:
            continue
        i = pair[r]
        for side in range(2):
            j = joints[i, side]
            if j <= 0:
                continue
            pt[0] = P[r, side]
            jn[0] = j
            world_point_jets(axes, Tw, Tdot, support, jn, pt, jet)
            sg = 1.0 if side == 1 else -1.0
            for c in range(nv):
                Jd[r, c] += sg * (n[i, 0] * jet[0, 0, 3 + c] + n[i, 1] * jet[0, 1, 3 + c] + n[i, 2] * jet[0, 2, 3 + c])
            if second:
                for a in range(3):
                    V[r, side, a] = jet[0, a, 1]
                    A[r, side, a] = jet[0, a, 2]
                    Om[r, side, a] = Tw[j, a]
    for r in range(k, nr):  # a contact row moving like its witness row adds nothing (and degrades the QP)
        if ok[r]:
            dev = 0.0
            for c in range(nv):
                dev = max(dev, abs(Jd[r, c] - Jd[pair[r], c]))
            if dev <= same_tol:
                ok[r] = False
                Jd[r] = 0.0
                d_row[r] = d[pair[r]] + unused_offset
                plane_side[r] = -1
    cx = np.empty(3)
    u = np.empty(3)
    uf = np.empty(3)
    for r in range(nr):
        zeta[r] = 0.0
        acc[r] = 0.0
        zeta_dot[r] = 0.0
        if not ok[r]:
            continue
        i = pair[r]
        nn = n[i]
        env = env_rows[r] >= 0
        if env:
            zeta[r] = _dot3(nn, env_v[r])
        if not second:
            continue
        acc[r] = nn[0] * (A[r, 1, 0] - A[r, 0, 0]) + nn[1] * (A[r, 1, 1] - A[r, 0, 1]) + nn[2] * (A[r, 1, 2] - A[r, 0, 2])
        if env:
            zeta_dot[r] = _dot3(nn, env_a[r])
        for a in range(3):
            u[a] = V[r, 1, a] - V[r, 0, a]
            uf[a] = u[a] + (env_v[r, a] if env else 0.0)
        om1 = Om[r, 0]
        om2 = Om[r, 1]  # the environment side at rest
        om2_full = env_om[r] if env else Om[r, 1]
        if r < k:
            if curvature and known[r]:
                ks = _kappa(nn, D[r], u, om1, om2, T1[r], T2[r], face[r, 0], face[r, 1])
                acc[r] += ks
                if moving_env:
                    zeta_dot[r] += _kappa(nn, D[r], uf, om1, om2_full, T1[r], T2[r], face[r, 0], face[r, 1]) - ks
        elif plane_side[r] >= 0:
            _cross(om1 if plane_side[r] == 0 else om2, nn, cx)
            ks = 2.0 * _dot3(cx, u)
            acc[r] += ks
            if moving_env:
                _cross(om1 if plane_side[r] == 0 else om2_full, nn, cx)
                zeta_dot[r] += 2.0 * _dot3(cx, uf) - ks


@numba.njit(**_JIT)
def _lower_bounds(R, pos, centre, radius, pg, out):  # noqa: ANN001, ANN201
    """Bounding-sphere lower bounds |c1 − c2| − r1 − r2 (k,) of the pair distances (BroadPhase); −inf if unbounded."""
    for i in range(pg.shape[0]):
        a, b = pg[i, 0], pg[i, 1]
        rs = radius[a] + radius[b]
        if not np.isfinite(rs):
            out[i] = -np.inf
            continue
        dd = 0.0
        for x in range(3):
            ca = R[a, x, 0] * centre[a, 0] + R[a, x, 1] * centre[a, 1] + R[a, x, 2] * centre[a, 2] + pos[a, x]
            cb = R[b, x, 0] * centre[b, 0] + R[b, x, 1] * centre[b, 1] + R[b, x, 2] * centre[b, 2] + pos[b, x]
            dd += (ca - cb) ** 2
        out[i] = np.sqrt(dd) - rs


class CompiledPairRows:
    """The compiled tables of one :class:`~wbcvfi.vfi.geometry_pairs.CollisionPairs` (built once) and its query."""

    def __init__(self, shapes: list[Any], pair_geoms: np.ndarray, joints: np.ndarray, contact: Any,
                 slot_of: dict[int, int], n_rows: int, feature_tol: float, broad: Any) -> None:
        kinds = [_geometry_kind(g) for g in shapes]
        self.gk = np.array([c[0] for c in kinds], np.int64)
        self.grad = np.array([c[1] for c in kinds], float)
        self.ghl = np.array([c[2] for c in kinds], float)
        self.FV, self.fv_start, self.fv_count = _flat_table([c[3] for c in kinds])
        self.CV, self.cv_start, self.cv_count = _flat_table([contact_vertices(g) for g in shapes])
        self.fv_reach = _reach(self.FV, self.fv_start, self.fv_count)
        self.cv_reach = _reach(self.CV, self.cv_start, self.cv_count)
        self.flat = np.array([c[0] == _G_FLAT for c in kinds], np.bool_)
        self.pg = np.ascontiguousarray(pair_geoms, dtype=np.int64).reshape(-1, 2)
        self.joints = np.ascontiguousarray(joints, dtype=np.int64).reshape(-1, 2)
        k = len(self.pg)
        self.eligible = np.ascontiguousarray(contact.eligible, dtype=np.bool_).reshape(k)
        self.slot = np.full(k, -1, np.int64)
        for i, s in slot_of.items():
            self.slot[i] = s
        self.extra, self.margin, self.spacing = int(contact.extra), float(contact.margin), float(contact.spacing)
        self.tol, self.ntol = float(feature_tol), float(DEFAULT_NORMAL_TOL)
        self.n_rows = int(n_rows)
        self._centre = np.ascontiguousarray(broad.centre, dtype=float)
        self._radius = np.ascontiguousarray(broad.radius, dtype=float)

    def lower_bounds(self, R: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """The broad phase's lower bounds (k,) [m] (:meth:`~wbcvfi.vfi.geometry_rows.BroadPhase.lower_bounds`)."""
        out = np.empty(len(self.pg))
        _lower_bounds(np.ascontiguousarray(R), np.ascontiguousarray(pos), self._centre, self._radius, self.pg, out)
        return out

    def classify(self, R: np.ndarray, pos: np.ndarray, d: np.ndarray, p1: np.ndarray, n: np.ndarray,
                 active: np.ndarray, features: bool, contact_limit: float, unused_offset: float) -> dict[str, np.ndarray]:
        """Stage 1 (:func:`_classify`): row points, features and contact rows."""
        k, nr = len(self.pg), self.n_rows
        out = {"P": np.empty((nr, 2, 3)), "D": np.empty(k), "T1": np.empty((k, 3, 2)), "T2": np.empty((k, 3, 2)),
               "face": np.empty((k, 2), np.bool_), "known": np.empty(k, np.bool_), "kinds": np.empty((k, 2), np.int64),
               "d_row": np.empty(nr), "plane_side": np.empty(nr, np.int64), "ok": np.empty(nr, np.bool_),
               "gaps": np.zeros(nr)}
        _classify(self.pg, self.gk, self.grad, self.ghl, self.FV, self.fv_start, self.fv_count, self.fv_reach,
                  self.CV, self.cv_start, self.cv_count, self.cv_reach, self.flat, self.eligible, self.slot,
                  np.ascontiguousarray(R), np.ascontiguousarray(pos), d, p1, n, active, features,
                  float(contact_limit), self.tol, self.ntol, self.margin, self.spacing, self.extra,
                  out["P"], out["D"], out["T1"], out["T2"], out["face"], out["known"], out["kinds"], out["d_row"],
                  out["plane_side"], out["ok"], out["gaps"], float(unused_offset))
        return out

    def terms(self, pk: Any, q: np.ndarray, v: np.ndarray | None, t: float, R: np.ndarray, pos: np.ndarray,
              d: np.ndarray, p1: np.ndarray, n: np.ndarray, active: np.ndarray, *, features: bool,
              contact_limit: float, environment: list[Any], env_of_row: np.ndarray, row_pair: np.ndarray,
              unused_offset: float, same_tol: float) -> tuple[dict[str, np.ndarray], tuple]:
        """All rows from coal's results (d, p1, n) of the ``active`` pairs: stage 1, the environment's motion at
        the row points (Python: one call per moving shape), stage 2. ``pk``: the
        :class:`~wbcvfi.vfi.compiled.PointKinematics` of the robot. Returns (stage-1 arrays, (d_row, Jd, ζ, J̇q̇, ζ̇))."""
        second = v is not None
        st = self.classify(R, pos, d, p1, n, active, features and second, contact_limit, unused_offset)
        nr = self.n_rows
        ok = st["ok"]
        env_rows = np.where(ok, env_of_row, -1)
        env_v, env_a, env_om = np.zeros((nr, 3)), np.zeros((nr, 3)), np.zeros((nr, 3))
        moving = False
        for e, shape in enumerate(environment):
            if not shape.moving:
                continue
            rows = np.flatnonzero(env_rows == e)
            if rows.size:
                moving = True
                env_v[rows], env_a[rows], env_om[rows] = shape.motion(t, st["P"][rows, 1])
        cs = pk.forward(q, v)
        Jd = np.empty((nr, cs.axes.shape[0]))
        zeta, acc, zeta_dot = np.empty(nr), np.empty(nr), np.empty(nr)
        _assemble(cs.axes, cs.T, cs.Tdot, cs.support, self.joints, row_pair, st["P"], n, ok, st["plane_side"],
                  env_rows, env_v, env_a, env_om, second, features, moving, st["D"], st["T1"], st["T2"], st["face"],
                  st["known"], float(same_tol), st["d_row"], d, float(unused_offset), Jd, zeta, acc, zeta_dot)
        return st, (st["d_row"], Jd, zeta, acc if second else None, zeta_dot if second else None)
