"""Upper level sets of a linear function over a convex polytope's points, by walking the hull's edge graph.

The compiled coal rows (:mod:`wbcvfi.vfi.geometry_compiled`) need, per pair and step, sets of the form
{j : h_j ≥ c} with h_j = s·V_j (s a direction in the body's frame, V the body's points): the support set
along the contact normal (``_support``: the points within tol + ntol·lever of the maximum) and the contact-row
candidates (``_select``: the points within ``margin`` of the witness plane). Scanning all N points (37–953 on
Talos's leg hulls) several times per pair was most of that kernel's time; :func:`band` finds the same sets by
a climb to the maximum and a walk over the set, evaluating only the points on the way, in the set and their
neighbours (on Talos's hulls ~16 of ~260 points for a support set). Its accesses are scattered where a scan's
are sequential: for a wide band (the candidates) on a small body the scan is faster, and the callers choose
by size (:data:`WALK_MIN_SUPPORT`, :data:`WALK_MIN_BAND`, measured on the multicontact_table replay).

Why a walk finds every point of the set (the points of a convex polytope, h linear):

- every vertex v that does not maximise h has an edge to a vertex u with h(u) > h(v) (the cone of v's edges
  contains the polytope), so a steepest ascent from any vertex ends at a maximiser, and every vertex of
  {h ≥ c} has an ascending path to the maximisers' face;
- hence {vertices with h ≥ c} is connected in the edge graph (through the maximisers' face, itself connected),
  and a breadth-first walk from one maximiser over the vertices with h ≥ c visits all of them. The graph used
  here, the edges of qhull's triangulated facets, contains every polytope edge (extra diagonals only add edges).

Rounding: qhull's hull is convex to a few units of rounding (~1e-16·|x| m; a point that qhull leaves out of
the vertices is handled below), and h is rounded too, so an ascent may stop at a vertex whose h is below the
maximum by that much, and an ascending path may dip by that much per edge. The walk therefore uses the
threshold max(lo, h_climb − width) − slack with slack = 1e-9·reach + 1e-12 m (reach ≥ the points' diameter;
a path of 1000 edges on a body within 10 m of its frame's origin dips by less than 1e-12 m) and returns a
SUPERSET of the set, with the exact h of its points. Since h_climb ≤ max h, it holds every point with
h ≥ max(lo, max h − width), in particular every maximiser, so the first index of the maximum over it is the
scan's; the callers apply their exact tests to it, so their results (first index of the maximum, the support
set, the candidates in ascending index) are those of a scan of all points, bit for bit
(``tests/test_hull_walk.py`` checks that against a brute-force scan on real hulls, boxes, face-normal and
edge directions with ties, clouds with interior, coplanar and duplicate points).

Points that are not vertices of the hull as qhull computes it (interior or coplanar points, duplicates) are
not on the graph: they are listed per body and tested on every call. Bodies with at most :data:`SMALL`
points or whose hull qhull cannot build (flat or collinear points), calls on small bodies (the callers'
choice, :data:`WALK_MIN_SUPPORT`, :data:`WALK_MIN_BAND`) and any call with a non-finite direction or bound
are scanned (the same superset from every point, NaN values listed so that the callers' tests reject them
as the scan did).

Table layout (one int64 array for all bodies, :func:`graph_table`): entries [0, n_tables·g) hold each table's
bodies' block offsets (−1: no points); a block is [N, mode (0 walk, 1 full scan), n_ext, K, the climb's
start table (6·K² vertices: the best at the centre direction of each cube-map cell, :func:`_start`), ptr
(N + 1 offsets, relative to the block, of each point's neighbours), the neighbours (local indices), the
extra points (local indices)]; a full-scan block is [N, 1, 0].
"""

from __future__ import annotations

import hashlib
import math

import numba
import numpy as np
from scipy.spatial import ConvexHull, QhullError

__all__ = ["SMALL", "WALK_MIN_BAND", "WALK_MIN_SUPPORT", "band", "graph_block", "graph_table"]

_JIT = {"cache": True, "nogil": True}
#: bodies with at most this many points get no graph (always scanned)
SMALL = 8
#: the callers walk bodies with more points than these (support sets: a band of ~1e-6 m; the contact rows'
#: candidates: a band of ``margin``), and scan the others (measured faster there: the walk's accesses are
#: scattered, a scan's sequential)
WALK_MIN_SUPPORT, WALK_MIN_BAND = 64, 300
_K = 4  # the climb's start table: a cube map of 6·K² cells, the best vertex at each cell's centre direction
_HDR = 4 + 6 * _K * _K  # N, mode, n_ext, K, the start table
_SLACK_REL, _SLACK_ABS = 1e-9, 1e-12  # slack = rel·reach + abs [m] (see the module docstring)
_SORT_INSERTION = 32  # band sizes up to this: insertion sort; above, compaction by the marks
_BLOCKS: dict[bytes, np.ndarray] = {}  # graph blocks by the points' content (hulls shared between scenes)


def graph_block(V: np.ndarray, small: int = SMALL) -> np.ndarray:
    """The walk's block (int64, the module docstring's layout) of one body's points V (N, 3) [m]."""
    V = np.ascontiguousarray(V, dtype=float).reshape(-1, 3)
    N = len(V)
    full = np.array([N, 1, 0], np.int64)
    if N <= small or not np.all(np.isfinite(V)):
        return full
    try:
        hull = ConvexHull(V)  # (scipy's qhull: triangulated facets, option Qt)
    except (QhullError, ValueError):
        return full
    tri = np.asarray(hull.simplices, np.int64)
    e = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    e = np.concatenate([e, e[:, ::-1]])
    e = e[np.lexsort((e[:, 1], e[:, 0]))]
    deg = np.bincount(e[:, 0], minlength=N)
    verts = np.asarray(hull.vertices, np.int64)
    ext = np.setdiff1d(np.arange(N), verts)  # interior, coplanar or duplicate points: tested on every call
    c = -1.0 + (np.arange(_K) + 0.5) * 2.0 / _K
    cells = []
    for a in range(3):  # (the cell order of _start: face 2a + (s_a < 0), then u = s_(a+1), v = s_(a+2))
        for sg in (1.0, -1.0):
            for u in c:
                for v in c:
                    d = np.zeros(3)
                    d[a], d[(a + 1) % 3], d[(a + 2) % 3] = sg, u, v
                    cells.append(d)
    starts = verts[np.argmax(V[verts] @ np.array(cells).T, axis=0)]
    ptr = _HDR + N + 1 + np.concatenate([[0], np.cumsum(deg)])
    return np.concatenate([[N, 0, len(ext), _K], starts, ptr, e[:, 1], ext]).astype(np.int64)


def _cached_block(V: np.ndarray) -> np.ndarray:
    key = hashlib.sha1(np.ascontiguousarray(V, dtype=float).tobytes()).digest()
    blk = _BLOCKS.get(key)
    if blk is None:
        blk = _BLOCKS[key] = graph_block(V)
    return blk


def graph_table(*tables: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
    """One int64 array of the walk's blocks of every body of each vertex table (V (n, 3), start (g,), count
    (g,), count −1: none; :func:`wbcvfi.vfi.geometry_compiled._flat_table`): [offsets (len(tables)·g) | blocks]."""
    g = len(tables[0][1])
    head = np.full(len(tables) * g, -1, np.int64)
    blocks, at = [], len(head)
    for t, (V, start, count) in enumerate(tables):
        for b in range(g):
            if count[b] < 0:
                continue
            blk = _cached_block(V[start[b]:start[b] + count[b]])
            head[t * g + b] = at
            blocks.append(blk)
            at += len(blk)
    return np.concatenate([head, *blocks]).astype(np.int64)


@numba.njit(inline="always", **_JIT)
def _h(V, j, s0, s1, s2):  # noqa: ANN001, ANN202 - the support value (the scans' expression, the same rounding)
    return V[j, 0] * s0 + V[j, 1] * s1 + V[j, 2] * s2


@numba.njit(inline="always", **_JIT)
def _start(G, o, s0, s1, s2):  # noqa: ANN001, ANN202
    """The climb's start: the block's vertex of largest h at the centre of the cube-map cell of s."""
    a0, a1, a2 = abs(s0), abs(s1), abs(s2)
    if a0 >= a1 and a0 >= a2:
        f, big, u, v = (0 if s0 >= 0.0 else 1), a0, s1, s2
    elif a1 >= a2:
        f, big, u, v = (2 if s1 >= 0.0 else 3), a1, s2, s0
    else:
        f, big, u, v = (4 if s2 >= 0.0 else 5), a2, s0, s1
    K = G[o + 3]
    if not big > 0.0:
        return G[o + 4]
    iu = max(0, min(K - 1, int((u / big + 1.0) * 0.5 * K)))
    iv = max(0, min(K - 1, int((v / big + 1.0) * 0.5 * K)))
    return G[o + 4 + (f * K + iu) * K + iv]


@numba.njit(**_JIT)
def band(V, G, o, s0, s1, s2, lo, width, reach, walk, h, mark, seen, out):  # noqa: ANN001, ANN201, PLR0912
    """Points of V (N, 3) (local) with h_j = V_j·s ≥ max(lo, max h − width), s = (s0, s1, s2) (local): returns
    (m, top, hmax) with out[:m] (ascending indices) a superset of them (every point with h_j ≥ max(lo, h_climb −
    width) − slack, the module docstring), h[j] = h_j for every j in out[:m], top the first index of the maximum
    and hmax the maximum over all points (the full scan's values; −1, −inf when m = 0). G, o: the table and
    the body's block offset (:func:`graph_table`); ``walk``: walk the graph (if the block has one) rather than
    scan (the caller's choice by size: both give the same sets); reach [m] ≥ the points' diameter; mark (≥ N,)
    int8, all zero (left zero), seen (≥ N,) int64: scratch."""
    N = V.shape[0]
    slack = _SLACK_REL * reach + _SLACK_ABS
    if not walk or G[o + 1] != 0 or not (math.isfinite(s0 + s1 + s2) and not math.isnan(lo)
                                         and not math.isnan(width)):
        top, hmax = 0, -np.inf  # a scan of every point (NaN: every point listed, the callers' tests reject them)
        for j in range(N):
            h[j] = _h(V, j, s0, s1, s2)
            if h[j] > hmax:
                hmax, top = h[j], j
        thr = max(lo, hmax - width) - slack
        m = 0
        for j in range(N):
            if not h[j] < thr:
                out[m] = j
                m += 1
        return m, (top if m > 0 else -1), (hmax if m > 0 else -np.inf)
    ns = 0
    cur = _start(G, o, s0, s1, s2)
    h[cur] = hc = _h(V, cur, s0, s1, s2)
    mark[cur] = 1
    seen[0] = cur
    ns = 1
    while True:  # steepest ascent to a (rounding-level) local maximum
        best, hb = cur, hc
        for e in range(o + G[o + _HDR + cur], o + G[o + _HDR + cur + 1]):
            w = G[e]
            if mark[w] == 0:
                h[w] = _h(V, w, s0, s1, s2)
                mark[w] = 1
                seen[ns] = w
                ns += 1
            if h[w] > hb:
                best, hb = w, h[w]
        if best == cur:
            break
        cur, hc = best, hb
    thr = max(lo, hc - width) - slack
    m = 0
    if hc >= thr:  # breadth-first over the band {h ≥ thr} (out is the queue)
        mark[cur] = 2
        out[0] = cur
        m, q = 1, 0
        while q < m:
            u = out[q]
            q += 1
            for e in range(o + G[o + _HDR + u], o + G[o + _HDR + u + 1]):
                w = G[e]
                if mark[w] == 0:
                    h[w] = _h(V, w, s0, s1, s2)
                    mark[w] = 1
                    seen[ns] = w
                    ns += 1
                if mark[w] == 1 and h[w] >= thr:
                    mark[w] = 2
                    out[m] = w
                    m += 1
    x0 = o + G[o + _HDR + N]
    for e in range(x0, x0 + G[o + 2]):  # the points off the graph
        j = G[e]
        h[j] = _h(V, j, s0, s1, s2)
        if h[j] >= thr:
            mark[j] = 2
            seen[ns] = j
            ns += 1
            out[m] = j
            m += 1
    if m <= _SORT_INSERTION:
        for c in range(1, m):
            x, b = out[c], c
            while b > 0 and out[b - 1] > x:
                out[b] = out[b - 1]
                b -= 1
            out[b] = x
    else:  # (the marks, in index order)
        jlo, jhi = N, -1
        for c in range(m):
            jlo, jhi = min(jlo, out[c]), max(jhi, out[c])
        c = 0
        for j in range(jlo, jhi + 1):
            if mark[j] == 2:
                out[c] = j
                c += 1
    for c in range(ns):
        mark[seen[c]] = 0
    top, hmax = -1, -np.inf  # (ascending: the first index of the maximum)
    for c in range(m):
        j = out[c]
        if h[j] > hmax:
            top, hmax = j, h[j]
    return m, top, hmax
