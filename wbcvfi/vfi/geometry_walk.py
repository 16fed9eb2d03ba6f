"""Support sets of a convex polytope found by walking its edges instead of scanning every vertex.

:func:`~wbcvfi.vfi.geometry_compiled_select._support` scans all N vertices of a hull (~0.35 µs for N = 200; the
features of the SOVFI arm's queried coal pairs take ~7.3 such scans a step). :func:`support_walk` gives the same
result — the same top vertex, maximum, support set and candidate list, each list ascending — by visiting only the
vertices near the support plane (a median 5.5 % of them for those features, ~0.1 µs a hull):

1. from a start vertex c (the last walk's top on that hull: ``hint``; any vertex gives the same result) it climbs to
   a vertex whose neighbours are no higher (h_j = V_j · Rᵀs, the scan's expression, so the same floats);
2. it visits, breadth first along the hull's edges, every vertex with h ≥ T = min(h_c − tol − ntol·reach, and
   collecting base − margin) − ε, evaluating h there and at their neighbours;
3. it takes the top (the first of the highest, as the scan), then the support set and the candidates from the
   visited vertices with the scan's own tests, in ascending order.

Why nothing is missed: on the graph of a convex polytope whose points are all vertices (checked when the table is
built: :func:`hull_adjacency`), every superlevel set {F ≥ c} of a linear function F is connected (the property the
simplex method rests on). With f the computed h and |f − F| ≤ δ per vertex (ε ≥ 2δ, below), U = {F ≥ T + δ} is
connected, holds c (F_c ≥ f_c − δ ≥ T + δ), and every vertex of U has f ≥ T: the walk visits all of U. The scan's
thresholds are relative to the global maximum hmax ≥ f_c, so every vertex the scan keeps (f ≥ hmax − tol −
ntol·reach ≥ T + ε, or base − f ≤ margin) has F ≥ T + δ: it is in U, visited, and tested as the scan tests it.
δ ≤ γ₃ Σ_a |V_ja s_a| ≤ 3.4e-16 |V_j|₁ Σ_a |s_a|; the walk takes ε = 1e-9 (1 + B) Σ_a |s_a| + 1e-12 (1 + |h_c| + tol +
ntol·reach, + |base| + |margin| when collecting), with B = |V_c|₁ + √3·reach ≥ |V_j|₁ for every j (reach bounds
every vertex-to-vertex distance): far above δ and the rounding of the thresholds themselves. A direction or bound
that is not finite, a hull without a graph or of fewer than 32 vertices, and a visit that passes a quarter of the
vertices (the scan is then the cheaper) are scanned.

The features' support sets (:func:`~wbcvfi.vfi.geometry_compiled._polytope_feature`) are walked; the contact rows'
face scans are not: their candidates within the contact margin of the top are many on the arm's hulls (a walk
visited ~65 % of the vertices there, so the scan is the faster).
"""

from __future__ import annotations

import numpy as np

from wbcvfi.vfi.geometry_compiled_select import support_walk  # (compiled there, beside the scan it stands for)

__all__ = ["hull_adjacency", "adjacency_table", "support_walk"]


def hull_adjacency(V: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The edge graph (start (N + 1,), neighbours (E,), CSR, int64, ascending per vertex) of the convex hull of the
    points V (N, 3) [m] from qhull's triangulated facets (their edges: the hull's edges and facet diagonals), or
    None when a point of V is not a vertex of the hull (interior or on a facet), the hull is flat or qhull fails:
    the walk needs every point to be a vertex."""
    from scipy.spatial import ConvexHull, QhullError

    V = np.ascontiguousarray(V, dtype=float).reshape(-1, 3)
    if V.shape[0] < 4 or not np.all(np.isfinite(V)):
        return None
    try:
        hull = ConvexHull(V)
    except (QhullError, ValueError):
        return None
    if len(hull.vertices) != V.shape[0] or len(getattr(hull, "coplanar", ())):
        return None
    pairs = set()
    for a, b, c in hull.simplices:
        for i, j in ((a, b), (b, c), (a, c)):
            pairs.add((int(i), int(j)))
            pairs.add((int(j), int(i)))
    edges = np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)
    start = np.searchsorted(edges[:, 0], np.arange(V.shape[0] + 1)).astype(np.int64)
    if np.any(np.diff(start) == 0):  # (a vertex without an edge: not a hull vertex)
        return None
    return start, np.ascontiguousarray(edges[:, 1])


def adjacency_table(V: np.ndarray, start: np.ndarray, count: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The walk's tables of a flat vertex table (V (n, 3), each geometry's rows ``start[g]:start[g] + count[g]``,
    count −1: none): ``nb_start`` (n + g,) — geometry g's CSR starts (count[g] + 1 of them, into ``nb``) at rows
    start[g] + g — and ``nb`` (E,), its neighbours' local indices. A geometry without a graph
    (:func:`hull_adjacency` None) gets starts that are all equal: no edges, so the walk scans it."""
    n_geom = len(start)
    nb_start = np.zeros(V.shape[0] + n_geom, np.int64)
    lists, at = [], 0
    for g in range(n_geom):
        c = int(count[g])
        if c <= 0:
            continue
        adj = hull_adjacency(V[start[g]:start[g] + c])
        row = int(start[g]) + g
        if adj is None:
            nb_start[row:row + c + 1] = at
            continue
        nb_start[row:row + c + 1] = adj[0] + at
        lists.append(adj[1])
        at += len(adj[1])
    return nb_start, (np.concatenate(lists) if lists else np.zeros(0, np.int64))
