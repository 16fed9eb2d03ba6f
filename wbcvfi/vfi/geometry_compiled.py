"""Compiled (numba) rows of :class:`~wbcvfi.vfi.geometry_pairs.CollisionPairs`: features and contact rows.

The engine's coal path. coal gives the signed distances, witness points and normals of the pairs
(``pinocchio.computeDistances``); everything after that runs in two compiled calls per query:

1. :func:`_classify` — the local feature of both witness points of every pair (core point, sweep
   radius ρ, tangent basis, face flag; the table of :mod:`wbcvfi.vfi.geometry_features`) and the
   near-parallel contact rows (vertex-vs-plane rows of :mod:`wbcvfi.vfi.geometry_rows`: candidate
   vertices within the support-gap window whose projection lies in the other body's face, one per
   ``spacing`` cell, chosen by farthest-point sampling from the witness: the support scans and the selection
   in :mod:`wbcvfi.vfi.geometry_compiled_select`).
2. :func:`~wbcvfi.vfi.geometry_compiled_rows._assemble` (in :mod:`wbcvfi.vfi.geometry_compiled_rows`) — the jets of the body-fixed row points (:func:`~wbcvfi.vfi.compiled.world_point_jets`),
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

import math
from typing import Any

import coal
import numba
import numpy as np

from wbcvfi.address_table import JIT_NO_REFCOUNT, cview
from wbcvfi.vfi.geometry_compiled_select import _farthest, _plane_basis, _select, _support
from wbcvfi.vfi.geometry_features import _ANGLE_TOL, _CORE_TOL, _box_corners

__all__ = ["KIND_NAMES"]

_JIT = {"cache": True, "nogil": True}
_JIT_NO_RC = JIT_NO_REFCOUNT  # (no reference counting: kernels that allocate nothing; wbcvfi.address_table)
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


# ------------------------------------------------------------------------------------------ features
@numba.njit(**_JIT_NO_RC)
def _polytope_feature(V, R, t, P, S, tol, ntol, core, T, near, h, reach):  # noqa: ANN001, ANN202
    """Vertex / edge / face feature of a polytope side (PolytopeBatch.features); returns (kind, face, known)."""
    top, count, _, _ = _support(V, R, S, tol, ntol, near, h, reach, False, 0.0, 0.0, near)
    T[:, :] = 0.0
    if count <= 1:  # a vertex: it must coincide with coal's witness point
        for a in range(3):
            core[a] = R[a, 0] * V[top, 0] + R[a, 1] * V[top, 1] + R[a, 2] * V[top, 2] + t[a]
        dd = (core[0] - P[0]) ** 2 + (core[1] - P[1]) ** 2 + (core[2] - P[2]) ** 2
        if dd > _CORE_TOL**2:
            for a in range(3):
                core[a] = P[a]
            return _K_UNKNOWN, False, False
        return _K_VERTEX, False, True
    for a in range(3):
        core[a] = P[a]
    f = near[0]
    sqmax, longest = _farthest(V, near, count)
    scale = math.sqrt(max(sqmax, 1e-300))
    e0, e1, e2 = ((V[longest, 0] - V[f, 0]) / scale, (V[longest, 1] - V[f, 1]) / scale,
                  (V[longest, 2] - V[f, 2]) / scale)
    off = -np.inf
    for c in range(count):
        j = near[c]
        E0, E1, E2 = V[j, 0] - V[f, 0], V[j, 1] - V[f, 1], V[j, 2] - V[f, 2]
        pr = E0 * e0 + E1 * e1 + E2 * e2
        off = max(off, E0 * E0 + E1 * E1 + E2 * E2 - pr * pr)
    band = tol + ntol * math.sqrt(sqmax)
    if off < band * band:  # an edge: its line must pass through coal's witness point
        for a in range(3):
            T[a, 0] = R[a, 0] * e0 + R[a, 1] * e1 + R[a, 2] * e2
        w0 = P[0] - (R[0, 0] * V[f, 0] + R[0, 1] * V[f, 1] + R[0, 2] * V[f, 2] + t[0])
        w1 = P[1] - (R[1, 0] * V[f, 0] + R[1, 1] * V[f, 1] + R[1, 2] * V[f, 2] + t[1])
        w2 = P[2] - (R[2, 0] * V[f, 0] + R[2, 1] * V[f, 1] + R[2, 2] * V[f, 2] + t[2])
        along = w0 * T[0, 0] + w1 * T[1, 0] + w2 * T[2, 0]
        perp = (w0 - along * T[0, 0]) ** 2
        perp += (w1 - along * T[1, 0]) ** 2
        perp += (w2 - along * T[2, 0]) ** 2
        if perp > (_CORE_TOL + band) ** 2:
            T[:, :] = 0.0
            return _K_UNKNOWN, False, False
        return _K_EDGE, False, True
    _plane_basis(S[0], S[1], S[2], T)
    return _K_FACE, True, True


@numba.njit(**_JIT_NO_RC)
def _side_feature(gk, rad, hl, V, R, t, P, S, tol, ntol, core, T):  # noqa: ANN001, ANN202
    """Feature of one witness point P on a geometry of kind gk, extreme along S; returns (kind, ρ, face, known)."""
    T[:, :] = 0.0
    if gk == _G_SPHERE:
        for a in range(3):
            core[a] = t[a]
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
        for a in range(3):
            core[a] = P[a]
        if abs(s_ax) > 1.0 - 0.5 * _ANGLE_TOL**2:
            _plane_basis(S[0], S[1], S[2], T)
            return _K_FACE, 0.0, True, True
        return _K_UNKNOWN, 0.0, False, False
    if gk == _G_FLAT:
        for a in range(3):
            core[a] = P[a]
        _plane_basis(S[0], S[1], S[2], T)
        return _K_PLANE, 0.0, True, True
    for a in range(3):
        core[a] = P[a]
    return _K_UNKNOWN, 0.0, False, False


@numba.njit(inline="always", **_JIT)
def _scratch_columns(gk, fv_count, cv_count, extra):  # noqa: ANN001, ANN202
    """The columns m of :func:`_classify`'s scratch: ≥ any side's vertex count, ≥ two sides' contact vertices,
    ≥ extra, ≥ 1."""
    m = max(1, extra)
    for g in range(gk.shape[0]):
        m = max(m, fv_count[g], 2 * cv_count[g])
    return m


@numba.njit(**_JIT_NO_RC)
def _classify(pg, gk, grad, ghl, FV, fv_start, fv_count, fv_reach, CV, cv_start, cv_count, cv_reach, flat, eligible, slot,
              R, pos, d, p1, n, active, features, contact_limit, tol, ntol, margin, spacing, extra,
              P, D, T1, T2, face, known, kinds, d_row, plane_side, ok, gaps, unused_offset, fs, ks):  # noqa: ANN001, ANN201
    """Features of both sides of every pair (if ``features``) and the contact rows: row points P (rows, 2, 3),
    core distances D (k,), tangent bases T1, T2 (k, 3, 2), face flags (k, 2), known (k,), kinds (k, 2), row
    distances d_row (rows,), the plane side of each contact row (−1: none), ok (rows,) and the contact gaps.
    fs (float64), ks (int64): the caller's scratch, 1-d, C-contiguous, of at least 42 + 8 m + 4 max(extra, 1) and
    10 m entries (m: :func:`_scratch_columns`; ``CompiledPairRows.scratch_sizes``), overwritten. Compiled without numba's reference counting (``_nrt=False``; nor do its callees count): it
    allocates nothing, and the atomic increments and decrements of the scratch's views were most of its fixed
    cost."""
    k = pg.shape[0]
    m = _scratch_columns(gk, fv_count, cv_count, extra)
    me = max(extra, 1)
    vec = cview(fs, 0, (12, 3))  # (views of the caller's scratch: no allocation)
    core, S, Pw, p2, v3, sf = vec[0], vec[1], vec[2], vec[3], vec[4:8], vec[8:12, 0:2]
    Fs = cview(fs, 36, (8, m))
    hh, G, X, L = Fs[0:2], Fs[2], Fs[3:6], Fs[6:8]
    h = hh[0]
    iscr = cview(ks, 0, (8, m))
    SD, near, out_side = iscr[5], iscr[6], iscr[7]
    cand = cview(ks, 8 * m, (2, m))
    at = 36 + 8 * m
    out = cview(fs, at, (4, me))
    out_x, out_gap = out[0:3], out[3]
    B = cview(fs, at + 4 * me, (3, 2))
    for i in range(k):  # (an array-to-array slice assignment needs numba's reference counting: loops)
        ok[i] = active[i]
        D[i] = d[i]
        d_row[i] = d[i]
    ok[k:] = False  # (whole-array fills: element loops over 2-d and 3-d arrays do not vectorize)
    if not features:  # (with features the pair loop writes every pair's known, face, kinds, T1, T2)
        known[:] = False
        face[:, :] = False
        kinds[:, :] = _K_UNKNOWN
        T1[:, :, :] = 0.0
        T2[:, :, :] = 0.0
    plane_side[:] = -1
    P[k:] = 0.0
    gaps[k:] = 0.0
    for i in range(k):
        for a in range(3):
            P[i, 0, a] = p1[i, a]
            P[i, 1, a] = p1[i, a] + d[i] * n[i, a]
        if not features:
            continue
        kn = True
        for side in range(2):
            g = pg[i, side]
            sgn = 1.0 if side == 0 else -1.0
            for a in range(3):
                S[a] = sgn * n[i, a]
            Tm = T1[i] if side == 0 else T2[i]
            for a in range(3):
                Pw[a] = P[i, side, a]
            if not active[i] and (gk[g] == _G_POLY or math.isnan(n[i, 0])):  # (skipped pairs: no polytope
                # features; none at all without witnesses)
                kind, rho, fc, kk = _K_UNKNOWN, 0.0, False, False
                for a in range(3):
                    core[a] = Pw[a]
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
            for a in range(3):
                P[i, side, a] = core[a]
        known[i] = kn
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
                    extra, tol, ntol, out_x, out_side, out_gap, X, L, G, SD, near, hh, B, v3, iscr, h, cand, sf)
        for j in range(c):
            r = first + j
            for a in range(3):
                P[r, 0, a] = out_x[a, j]
                P[r, 1, a] = out_x[a, j]
            d_row[r] = d[i] + out_gap[j]
            plane_side[r] = 1 - out_side[j]
            ok[r] = True
            gaps[r] = out_gap[j]
