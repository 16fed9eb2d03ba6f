"""The hull walk (:mod:`wbcvfi.vfi.hull_walk`) against a brute-force scan of every point.

The compiled coal rows take their support sets (``_support``: first index of the maximum, the points within
tol + ntol·lever of it) and contact-row candidates (``_select``: the points with gap ≤ margin, in ascending
index) from :func:`~wbcvfi.vfi.hull_walk.band`. The oracle here is the scan they replaced, in numpy (the same
floating-point expressions, so the same bits): on every hull of Talos's and UR5's collision models, boxes and a
cylinder's rim points (rotated, and along their face normals: ties and coplanar support sets), point clouds
with interior, coplanar and duplicate points (off the edge graph) and flat clouds (no hull: the full scan), at
random directions, facet normals and edge directions, the walk's results must equal the scan's exactly.
"""

from __future__ import annotations

import warnings

import coal
import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial import ConvexHull, QhullError

from wbcvfi.robots import load_robot
from wbcvfi.vfi import geometry as geo
from wbcvfi.vfi.geometry_compiled import _support
from wbcvfi.vfi.geometry_features import DEFAULT_FEATURE_TOL, DEFAULT_NORMAL_TOL, _box_corners
from wbcvfi.vfi.geometry_rows import contact_vertices
from wbcvfi.vfi.hull_walk import band, graph_block

_TOLS = ((DEFAULT_FEATURE_TOL, DEFAULT_NORMAL_TOL), (1e-4, 1e-3))  # the engine's, and a band 1000x wider


def _local(R, s):
    """R^T s with the kernels' expression (Python floats: the same IEEE operations)."""
    return tuple(R[0, a] * s[0] + R[1, a] * s[1] + R[2, a] * s[2] for a in range(3))


def _scan_h(V, sl):
    return V[:, 0] * sl[0] + V[:, 1] * sl[1] + V[:, 2] * sl[2]


def _support_scan(V, R, s, tol, ntol, reach):
    """The oracle: (top, near indices ascending, hmax) of a scan of every point (the former ``_support``)."""
    h = _scan_h(V, _local(R, s))
    top = int(np.argmax(h))  # (the first index of the maximum)
    hmax = h[top]
    floor = hmax - tol
    loose = floor - ntol * reach
    e = V - V[top]
    lever = np.sqrt(e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1] + e[:, 2] * e[:, 2])
    near = ~(h < loose) & (h >= floor - ntol * lever)
    return top, np.flatnonzero(near), hmax


def _reach(V):
    return 2.0 * np.sqrt(np.max(np.sum((V - V.mean(axis=0)) ** 2, axis=1))) * (1.0 + 1e-9) + 1e-12


class _Scratch:
    def __init__(self, n):
        self.h, self.mark = np.empty(n), np.zeros(n, np.int8)
        self.seen, self.out = np.empty(n, np.int64), np.empty(n, np.int64)


def _check(V, G, o, R, s, margins=(0.0, 2e-3, 0.02)):
    """The walk's support sets and candidate sets equal the scan's for one body, rotation and direction: the
    engine's ``_support`` (walking or scanning by size), and :func:`band` itself walking and scanning (its
    superset, ascending, with the scan's top, maximum and h values)."""
    V = np.ascontiguousarray(V, dtype=float)
    reach = _reach(V)
    sc = _Scratch(len(V))
    sl = _local(R, s)
    h_all = _scan_h(V, sl)
    for tol, ntol in _TOLS:
        t_ref, near_ref, h_ref = _support_scan(V, R, s, tol, ntol, reach)
        top, count, hmax = _support(V, R, s, tol, ntol, reach, G, o, sc.out, sc.h, sc.mark, sc.seen)
        assert not sc.mark.any()  # (the marks are left zero)
        assert (top, hmax) == (t_ref, h_ref)
        np.testing.assert_array_equal(sc.out[:count], near_ref)
        for walk in (True, False):
            m, top, hmax = band(V, G, o, *sl, -np.inf, tol + ntol * reach, reach, walk, sc.h, sc.mark, sc.seen, sc.out)
            assert not sc.mark.any()
            got = sc.out[:m]
            assert (top, hmax) == (t_ref, h_ref)
            assert np.all(np.diff(got) > 0) and np.array_equal(sc.h[got], h_all[got])
            assert np.isin(near_ref, got).all()
    for margin in margins:  # _select's candidates: gap = base − h ≤ margin, ascending
        for base in (h_all.max() + 0.3 * margin, h_all.max() - 1e-3, h_all.max() + 2.0 * margin + 1e-3):
            ref = np.flatnonzero(~(base - h_all > margin))
            for walk in (True, False):
                m, _, _ = band(V, G, o, *sl, base - margin, np.inf, reach, walk, sc.h, sc.mark, sc.seen, sc.out)
                assert not sc.mark.any()
                got = sc.out[:m]
                assert np.all(np.diff(got) > 0)  # ascending, distinct
                assert np.array_equal(sc.h[got], h_all[got])
                np.testing.assert_array_equal(got[~(base - sc.h[got] > margin)], ref)


def _directions(V, rng, n_random):
    """Random unit directions, the hull's facet normals and the mean normals of adjacent facets (an edge's
    normal cone: the edge is the support set, to rounding), and the axes."""
    d = rng.standard_normal((n_random, 3))
    out = list(d)
    try:
        hull = ConvexHull(V)
    except QhullError:  # (flat clouds: random directions and the axes)
        hull = None
    if hull is not None:
        nrm = hull.equations[:, :3]
        pick = rng.choice(len(nrm), min(30, len(nrm)), replace=False)
        out += list(nrm[pick])
        out += [nrm[i] + nrm[hull.neighbors[i, 0]] for i in pick[:15]]
    out += list(np.eye(3)) + list(-np.eye(3))
    return [np.asarray(x, float) / np.linalg.norm(x) for x in out]


def _rotation(rng):
    return pin.rpy.rpyToMatrix(*rng.uniform(-np.pi, np.pi, 3))


@pytest.fixture(scope="module")
def robot_tables():
    out = []
    for name in ("talos", "ur5"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pairs = geo.CollisionPairs(load_robot(name), self_pairs="all", compiled=True)
        out.append(pairs._compiled)
    return out


def test_real_hulls_random_and_facet_directions(robot_tables):
    """Every body of Talos's and UR5's tables (both vertex tables, their blocks in the packed GR)."""
    rng = np.random.default_rng(7)
    bodies = 0
    for cp in robot_tables:
        g = len(cp.gk)
        for t, (V, start, count) in enumerate(((cp.FV, cp.fv_start, cp.fv_count), (cp.CV, cp.cv_start, cp.cv_count))):
            for b in range(g):
                if count[b] < 0:
                    continue
                W = V[start[b]:start[b] + count[b]]
                o = cp.GR[t * g + b]
                assert cp.GR[o] == len(W)
                bodies += 1
                for k, s in enumerate(_directions(W, rng, 12)):
                    R = np.eye(3) if k % 2 else _rotation(rng)
                    _check(W, cp.GR, o, R, s if k % 2 else R @ s)
    assert bodies > 100
    assert sum(cp.GR[cp.GR[b] + 1] == 0 for cp in robot_tables for b in range(len(cp.gk)) if cp.GR[b] >= 0) > 50


def test_boxes_and_cylinder_rims_on_the_walk():
    """Boxes (8 corners) and a cylinder's rim points walked (small=0): ties along face normals and edges."""
    rng = np.random.default_rng(3)
    shapes = [_box_corners(np.array([0.1, 0.2, 0.05])), _box_corners(np.array([0.3, 0.3, 0.3])),
              contact_vertices(coal.Cylinder(0.05, 0.2))]
    for V in shapes:
        G = graph_block(V, small=0)
        assert G[1] == 0 and G[2] == 0  # a graph, every point a vertex
        dirs = [np.array(x, float) for x in np.eye(3)] + [-np.array(x, float) for x in np.eye(3)]
        dirs += [np.array([1.0, 1.0, 0.0]) / np.sqrt(2), np.array([0.0, -1.0, 1.0]) / np.sqrt(2)]
        for s in dirs + _directions(V, rng, 20):
            _check(V, G, 0, np.eye(3), s)  # exact ties
            R = _rotation(rng)
            _check(V, G, 0, R, R @ s)  # ties to rounding
        assert len(np.flatnonzero(_support_scan(V, np.eye(3), dirs[2], 1e-7, 2e-6, 1.0)[1])) >= 4  # a face


def test_points_off_the_graph_and_flat_clouds():
    """Interior points, points on faces and edges (coplanar, not vertices) and duplicates: tested on every call;
    a flat cloud (no hull): the full scan."""
    rng = np.random.default_rng(5)
    u = np.linspace(-0.1, 0.1, 5)
    grid = np.array([[x, y, z] for x in u for y in u for z in u])
    surface = grid[np.any(np.abs(grid) == 0.1, axis=1)]  # a cube's surface grid: 8 vertices, 90 coplanar points
    sphere = rng.standard_normal((60, 3))
    sphere = 0.2 * sphere / np.linalg.norm(sphere, axis=1, keepdims=True)
    cloud = np.concatenate([sphere, 0.05 * rng.uniform(-1, 1, (30, 3)), sphere[:10]])  # interior + duplicates
    flat = np.concatenate([rng.uniform(-0.2, 0.2, (40, 2)), np.zeros((40, 1))], axis=1)
    for V, mode, n_ext in ((surface, 0, len(surface) - 8), (cloud, 0, 40), (flat, 1, 0)):
        V = V[rng.permutation(len(V))]
        G = graph_block(V)
        assert (G[1], G[2]) == (mode, n_ext)
        for k, s in enumerate(_directions(V, rng, 30)):
            R = np.eye(3) if k % 2 else _rotation(rng)
            _check(V, G, 0, R, s if k % 2 else R @ s)


def test_non_finite_direction_is_the_full_scan():
    """A NaN direction: every point listed (the callers' tests then fail as the scan's did: no support set)."""
    V = contact_vertices(coal.Cylinder(0.05, 0.2))
    G = graph_block(V)
    sc = _Scratch(len(V))
    m, top, hmax = band(V, G, 0, np.nan, 0.0, 1.0, -np.inf, 1e-6, 1.0, True, sc.h, sc.mark, sc.seen, sc.out)
    assert (m, top, hmax) == (len(V), 0, -np.inf)
    top, count, _ = _support(V, np.eye(3), np.array([np.nan, 0.0, 1.0]), 1e-7, 2e-6, 1.0, G, 0, sc.out, sc.h,
                             sc.mark, sc.seen)
    assert (top, count) == (0, 0)
