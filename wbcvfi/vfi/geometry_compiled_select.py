"""Compiled (numba) support scans and contact-row selection of :mod:`wbcvfi.vfi.geometry_compiled` (stage 1).

:func:`_support` (the support set of a polytope along a direction, optionally listing the vertices below a gap
bound), :func:`_face` (the face of a support set: centre and radius; ContactRows._face) and :func:`_select` (the
near-parallel contact rows of one pair: ContactRows.select, vertex-vs-plane rows of :mod:`wbcvfi.vfi.geometry_rows`,
one per ``spacing`` cell, chosen by farthest-point sampling from the witness). The numpy modules are the test
oracle (``tests/test_coal_compiled.py``; the candidate list of :func:`_support`: ``tests/test_s12a_support.py``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from wbcvfi.address_table import JIT_NO_REFCOUNT
from wbcvfi.vfi.geometry_rows import _GAP_WEIGHT

_JIT = {"cache": True, "nogil": True}
_JIT_NO_RC = JIT_NO_REFCOUNT  # (no reference counting: kernels that allocate nothing; wbcvfi.address_table)


@numba.njit(inline="always", **_JIT)
def _farthest(V, near, count):  # noqa: ANN001, ANN202
    """(squared distance [m²], index) of the support vertex V[near[i]], i < count, farthest from V[near[0]] (the
    first of equal distances): the edge direction of a support set."""
    f = near[0]
    sqmax, longest = -1.0, -1
    for i in range(count):
        j = near[i]
        sq = (V[j, 0] - V[f, 0]) ** 2 + (V[j, 1] - V[f, 1]) ** 2 + (V[j, 2] - V[f, 2]) ** 2
        if sq > sqmax:
            sqmax, longest = sq, j
    return sqmax, longest


@numba.njit(inline="always", **_JIT)
def _plane_basis(n0, n1, n2, T):  # noqa: ANN001, ANN202 - T (3, 2) = [n × a / |n × a|, n × t1], a = e_x or e_y
    if abs(n0) < 0.9:
        a0, a1, a2 = 0.0, n2, -n1
    else:
        a0, a1, a2 = -n2, 0.0, n0
    s = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    a0, a1, a2 = a0 / s, a1 / s, a2 / s
    T[0, 0], T[1, 0], T[2, 0] = a0, a1, a2
    T[0, 1] = n1 * a2 - n2 * a1
    T[1, 1] = n2 * a0 - n0 * a2
    T[2, 1] = n0 * a1 - n1 * a0


@numba.njit(**_JIT_NO_RC)
def _support(V, R, s, tol, ntol, near, h, reach, collect, base, margin, cand):  # noqa: ANN001, ANN202
    """Support set of vertices V (N, 3) (local) of a body at rotation R along the world direction s: the
    vertices j with h_j ≥ max h − tol − ntol·|V_j − V_top|, ascending, in near[:count] (int64, ≥ N; ``reach`` ≥
    the largest vertex-to-vertex distance [m]), h_j = V_j · Rᵀs [m] in h (≥ N,); if ``collect``, also the
    vertices with not (base − h_j > margin) [m], ascending, in cand[:ncand] (int64, ≥ N: the contact candidates
    of :func:`_select`, whose gap is base − h_j). Returns (top, count, hmax, ncand).

    With the list, the support set is looked for in it only when margin > 0, |base| ≤ 1e12 margin and
    loose ≥ base − margin/4 (loose: the pre-filter bound below): a vertex off the list has fl(base − h_j) > margin,
    so base − h_j > margin/(1 + 2⁻⁵³) > 0.99 margin, while fl(base − margin/4) ≥ base − 0.2502 margin (the bound
    on |base|), so h_j < loose and the full scan skips it too: the same set (``tests/test_s12a_support.py``)."""
    s0 = R[0, 0] * s[0] + R[1, 0] * s[1] + R[2, 0] * s[2]
    s1 = R[0, 1] * s[0] + R[1, 1] * s[1] + R[2, 1] * s[2]
    s2 = R[0, 2] * s[0] + R[1, 2] * s[1] + R[2, 2] * s[2]
    N = V.shape[0]
    top, hmax, ncand = 0, -np.inf, 0
    for j in range(N):
        h[j] = V[j, 0] * s0 + V[j, 1] * s1 + V[j, 2] * s2
        if h[j] > hmax:
            hmax, top = h[j], j
        if collect and not (base - h[j] > margin):
            cand[ncand] = j
            ncand += 1
    count = 0
    floor = hmax - tol
    loose = floor - ntol * reach  # a superset: the lever |V_j − V_top| is at most ``reach``
    listed = collect and margin > 0.0 and abs(base) <= 1e12 * margin and loose >= base - 0.25 * margin
    for q in range(ncand if listed else N):
        j = cand[q] if listed else q
        if h[j] < loose:
            continue
        e0, e1, e2 = V[j, 0] - V[top, 0], V[j, 1] - V[top, 1], V[j, 2] - V[top, 2]
        if h[j] >= floor - ntol * math.sqrt(e0 * e0 + e1 * e1 + e2 * e2):
            near[count] = j
            count += 1
    return top, count, hmax, ncand


@numba.njit(**_JIT_NO_RC)
def _face(V, R, t, s, tol, ntol, centre, near, h, reach, base, margin, cand):  # noqa: ANN001, ANN202
    """(radius [m], ncand) of the face of vertices V (local) extreme along s, its world centre in ``centre``;
    radius −1 if the support set is not a face (fewer than 3 vertices, or collinear; ContactRows._face). h, cand,
    ncand: :func:`_support`'s with ``collect`` (the candidates below ``base`` + ``margin``)."""
    top, count, _, ncand = _support(V, R, s, tol, ntol, near, h, reach, True, base, margin, cand)
    if count < 3:
        return -1.0, ncand
    f = near[0]
    sqmax, longest = _farthest(V, near, count)
    r = math.sqrt(sqmax)
    e0, e1, e2 = (V[longest, 0] - V[f, 0]) / r, (V[longest, 1] - V[f, 1]) / r, (V[longest, 2] - V[f, 2]) / r
    off = -np.inf
    c0, c1, c2 = 0.0, 0.0, 0.0
    for i in range(count):
        j = near[i]
        E0, E1, E2 = V[j, 0] - V[f, 0], V[j, 1] - V[f, 1], V[j, 2] - V[f, 2]
        pr = E0 * e0 + E1 * e1 + E2 * e2
        off = max(off, E0 * E0 + E1 * E1 + E2 * E2 - pr * pr)
        c0 += V[j, 0]
        c1 += V[j, 1]
        c2 += V[j, 2]
    if off <= (tol + ntol * r) ** 2:  # collinear: an edge
        return -1.0, ncand
    c0, c1, c2 = c0 / count, c1 / count, c2 / count
    sl0 = R[0, 0] * s[0] + R[1, 0] * s[1] + R[2, 0] * s[2]
    sl1 = R[0, 1] * s[0] + R[1, 1] * s[1] + R[2, 1] * s[2]
    sl2 = R[0, 2] * s[0] + R[1, 2] * s[1] + R[2, 2] * s[2]
    rad2 = 0.0
    for i in range(count):
        j = near[i]
        C0, C1, C2 = V[j, 0] - c0, V[j, 1] - c1, V[j, 2] - c2
        pr = C0 * sl0 + C1 * sl1 + C2 * sl2
        rad2 = max(rad2, (C0 - pr * sl0) ** 2 + (C1 - pr * sl1) ** 2 + (C2 - pr * sl2) ** 2)
    for a in range(3):
        centre[a] = R[a, 0] * c0 + R[a, 1] * c1 + R[a, 2] * c2 + t[a]
    return math.sqrt(rad2), ncand


@numba.njit(**_JIT_NO_RC)
def _sort_by_key_gap(keys, gap, m, order, tmp):  # noqa: ANN001, ANN202
    """order[:m] = indices 0..m−1 sorted by (keys, gap, index) ascending: a bottom-up stable merge sort, the
    same order as numpy's two stable argsorts (by gap, then by key) for gaps that are not NaN (a hand-written
    sort: numba's own argsort/sort implementations take seconds to compile)."""
    for j in range(m):
        order[j] = j
    width = 1
    while width < m:
        lo = 0
        while lo < m:
            mid, hi = min(lo + width, m), min(lo + 2 * width, m)
            i, j, o = lo, mid, lo
            while i < mid and j < hi:
                a, b = order[i], order[j]
                if keys[b] < keys[a] or (keys[b] == keys[a] and gap[b] < gap[a]):
                    tmp[o] = b
                    j += 1
                else:
                    tmp[o] = a
                    i += 1
                o += 1
            while i < mid:
                tmp[o] = order[i]
                i += 1
                o += 1
            while j < hi:
                tmp[o] = order[j]
                j += 1
                o += 1
            lo = hi
        for j in range(m):
            order[j] = tmp[j]
        width *= 2


@numba.njit(**_JIT_NO_RC)
def _select(i, pg, CV, cv_start, cv_count, cv_reach, flat, R, pos, p1, p2, n, margin, spacing, extra, tol, ntol,
            out_x, out_side, out_gap, X, L, G, SD, near, hh, B, v3, iscr, dist, cand, sf):  # noqa: ANN001, ANN202
    """Up to ``extra`` contact rows of pair i (ContactRows.select): vertices out_x (3, ≥ extra; by columns), sides
    and gaps; returns their count. X (3, m), L (2, m) (by columns), G, SD, near (int64), dist (m,), hh (2, m),
    cand (2, m) int64: scratch arrays (m ≥ the two sides' vertex counts), B (3, 2), v3 (4, 3), sf (4, 2), iscr (5,
    ≥ m and ≥ extra) int64: the caller's (no allocation per pair; dist may be hh[0], written after the candidates).

    B's faces come first: without one a side has no rows (ContactRows.select) and its A is not scanned. The scan
    of B's vertices for side s's face is the scan of side 1 − s's A along its direction (B of one side is A of the
    other, and s_b = −s_a of the other): it lists that side's candidates (hh[1 − s], cand[1 − s]), the same
    vertices and gaps as a scan of A's vertices (the same expressions: bit-identical)."""
    _plane_basis(n[0], n[1], n[2], B)
    mid, centre, s_a, s_b = v3[0], v3[1], v3[2], v3[3]
    for a in range(3):
        mid[a] = 0.5 * (p1[a] + p2[a])
    for side in range(2):  # sf[:, side]: B's face (radius, c0, c1; −1: none, inf: a flat B), the base of A's gaps
        ga = pg[i, side]
        w = p1 if side == 0 else p2
        sgn = 1.0 if side == 0 else -1.0
        for a in range(3):
            s_a[a] = sgn * n[a]
        ta = pos[ga]
        sf[3, side] = s_a[0] * (w[0] - ta[0]) + s_a[1] * (w[1] - ta[1]) + s_a[2] * (w[2] - ta[2])
    ncand0, ncand1 = np.int64(-1), np.int64(-1)  # (−1: side's A not listed by a face scan)
    for side in range(2):
        ga, gb = pg[i, side], pg[i, 1 - side]
        sf[0, side], sf[1, side], sf[2, side] = np.inf, 0.0, 0.0
        if cv_count[ga] < 0 or not (flat[gb] or cv_count[gb] >= 0) or flat[gb]:
            continue
        sgn = 1.0 if side == 0 else -1.0
        for a in range(3):
            s_a[a] = sgn * n[a]
            s_b[a] = -s_a[a]
        radius, nc = _face(CV[cv_start[gb]:cv_start[gb] + cv_count[gb]], R[gb], pos[gb], s_b, tol, ntol, centre,
                           near, hh[1 - side], cv_reach[gb], sf[3, 1 - side], margin, cand[1 - side])
        if side == 0:
            ncand1 = nc
        else:
            ncand0 = nc
        sf[0, side] = radius
        if radius >= 0.0:
            sf[1, side] = ((centre[0] - mid[0]) * B[0, 0] + (centre[1] - mid[1]) * B[1, 0]
                           + (centre[2] - mid[2]) * B[2, 0])
            sf[2, side] = ((centre[0] - mid[0]) * B[0, 1] + (centre[1] - mid[1]) * B[1, 1]
                           + (centre[2] - mid[2]) * B[2, 1])
    m = np.int64(0)  # (not a literal 0: numba would compile _sort_by_key_gap once more for Literal[int](0))
    for side in range(2):
        ga, gb = pg[i, side], pg[i, 1 - side]
        if cv_count[ga] < 0 or not (flat[gb] or cv_count[gb] >= 0):
            continue
        radius, c0, c1, base = sf[0, side], sf[1, side], sf[2, side], sf[3, side]
        if radius < 0.0:
            continue
        V = CV[cv_start[ga]:cv_start[ga] + cv_count[ga]]
        sgn = 1.0 if side == 0 else -1.0
        for a in range(3):
            s_a[a] = sgn * n[a]
        Ra, ta = R[ga], pos[ga]
        sl0 = Ra[0, 0] * s_a[0] + Ra[1, 0] * s_a[1] + Ra[2, 0] * s_a[2]
        sl1 = Ra[0, 1] * s_a[0] + Ra[1, 1] * s_a[1] + Ra[2, 1] * s_a[2]
        sl2 = Ra[0, 2] * s_a[0] + Ra[1, 2] * s_a[1] + Ra[2, 2] * s_a[2]
        listed = ncand0 if side == 0 else ncand1
        hs, cs = hh[side], cand[side]
        for q in range(listed if listed >= 0 else V.shape[0]):
            if listed >= 0:  # (A's vertices scanned for the other side's face: h_j kept)
                j = cs[q]
                gap = base - hs[j]
            else:
                j = q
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
            if math.isfinite(radius):
                if (l0 - c0) ** 2 + (l1 - c1) ** 2 > (radius + margin) ** 2:
                    continue
            X[0, m], X[1, m], X[2, m] = x0, x1, x2
            L[0, m], L[1, m] = l0, l1
            G[m] = max(gap, 0.0)
            SD[m] = side
            m += 1
    if m == 0:
        return 0
    # of candidates in the same spacing cell, keep the lowest (by gap, then by index); cells in key order
    keys, order, keep, chosen = iscr[0], iscr[1], iscr[3], iscr[4]
    for j in range(m):
        keys[j] = np.int64(np.floor(L[0, j] / spacing)) * (1 << 31) + np.int64(np.floor(L[1, j] / spacing))
    _sort_by_key_gap(keys, G, m, order, iscr[2])
    nk = 0
    for r in range(m):
        if r == 0 or keys[order[r]] != keys[order[r - 1]]:
            keep[nk] = order[r]
            nk += 1
    for r in range(nk):
        j = keep[r]
        dist[r] = math.sqrt(L[0, j] ** 2 + L[1, j] ** 2)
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
            dist[r] = min(dist[r], math.sqrt((L[0, lr] - L[0, lj]) ** 2 + (L[1, lr] - L[1, lj]) ** 2))
    for c in range(1, nc):  # ascending (insertion sort: nc ≤ extra, distinct)
        x, b = chosen[c], c
        while b > 0 and chosen[b - 1] > x:
            chosen[b] = chosen[b - 1]
            b -= 1
        chosen[b] = x
    for c in range(nc):
        j = keep[chosen[c]]
        for a in range(3):
            out_x[a, c] = X[a, j]
        out_side[c] = SD[j]
        out_gap[c] = G[j]
    return nc
