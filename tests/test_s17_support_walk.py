"""The support sets found by walking a hull's edges (:func:`~wbcvfi.vfi.geometry_walk.support_walk`) against the scan
of every vertex (:func:`~wbcvfi.vfi.geometry_compiled_select._support`, itself checked against the numpy features in
``tests/test_coal_compiled.py`` and ``tests/test_s12a_support.py``): the same top vertex, maximum, support set,
candidate list and h values at them, bit for bit, on

- every polytope of the shipped SOVFI (UR5) and cup (Talos upper body) scenes, at random rotations and directions,
  directions along the hulls' own face normals (ties), with and without the candidate list;
- hulls with large coplanar faces, at directions exactly and nearly (1e-15) along the face normal;
- points that are not all hull vertices (an interior point, a point on a face, a flat set): no graph, so the scan;
- a direction that is not finite: the scan's answer.

The walk must also really walk (most h values left unwritten), from any start vertex and whatever its scratch held.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from wbcvfi.engine.items import CoalConstraint
from wbcvfi.vfi.geometry_compiled_select import _support
from wbcvfi.vfi.geometry_walk import adjacency_table, hull_adjacency, support_walk

from cases import first_phase

EXP = Path(__file__).resolve().parents[1] / "experiments"


def _scene_hulls() -> list[tuple[np.ndarray, float]]:
    """(V (N, 3), reach) of every feature polytope of the SOVFI and cup scenes' coal constraints."""
    out = []
    for exp, case in (("sovfi_dynamic_obstacle", "sovfi"), ("cup_on_table_velocity", "cqp")):
        scene = first_phase(str(EXP / f"{exp}.yaml"), case)[1]
        for c in scene.constraints:
            if isinstance(c, CoalConstraint):
                cp = c.pairs._compiled
                for g in range(len(cp.fv_start)):
                    if cp.fv_count[g] > 0:
                        out.append((cp.FV[cp.fv_start[g]:cp.fv_start[g] + cp.fv_count[g]].copy(), float(cp.fv_reach[g])))
    return out


def _graph(V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    nb_start, nb = adjacency_table(V, np.array([0]), np.array([len(V)]))
    return nb_start, nb


def _compare(V, graph, reach, R, s, collect, base, margin, tol=1e-6, ntol=2e-3, hint=0):  # noqa: ANN001, ANN202
    """Both answers equal (returns, lists, h at the lists); returns how many h values the walk wrote."""
    N = len(V)
    near, h, cand = np.zeros(N, np.int64), np.zeros(N), np.zeros(N, np.int64)
    a = _support(V, R, s, tol, ntol, near, h, reach, collect, base, margin, cand)
    near2, h2, cand2 = np.full(N, -7, np.int64), np.full(N, np.nan), np.full(N, -7, np.int64)
    rng = np.random.default_rng(hint + 1000)
    mark, seen = rng.integers(-3, N + 3, N), rng.integers(-3, N + 3, N)  # (the scratch as a last call left it)
    start = np.array([hint], np.int64)
    b = support_walk(V, graph[0], graph[1], R, s, tol, ntol, near2, h2, reach, collect, base, margin,
                     cand2 if collect else near2, mark, seen, start)
    assert a[0] == b[0] and a[1] == b[1] and a[3] == b[3]
    assert a[2] == b[2] or (np.isnan(a[2]) and np.isnan(b[2]))
    assert np.array_equal(near[:a[1]], near2[:b[1]])
    assert np.array_equal(h[near[:a[1]]], h2[near2[:b[1]]], equal_nan=True)
    if collect:
        assert np.array_equal(cand[:a[3]], cand2[:b[3]])
        assert np.array_equal(h[cand[:a[3]]], h2[cand2[:b[3]]], equal_nan=True)
    return int(np.count_nonzero(~np.isnan(h2)))


def _rotation(rng: np.random.Generator) -> np.ndarray:
    Q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    return Q * np.sign(np.diag(r))


def test_the_scenes_hulls_walk_to_the_scans_answers() -> None:
    """Every UR5 and Talos polytope (all of them have a graph: their points are hull vertices), 300 random states
    each plus each hull's own face normals; the walk writes fewer than half the h values on average for the
    features' scan (no candidate list)."""
    rng = np.random.default_rng(17)
    hulls = _scene_hulls()
    assert len(hulls) >= 12
    written, scanned = 0, 0
    for V, reach in hulls:
        graph = _graph(V)
        assert graph[0][-1] > 0, "a scene hull without its graph"
        normals = ConvexHull(V).equations[:, :3]
        for trial in range(300):
            R = _rotation(rng)
            if trial % 3 == 0:  # along one of the hull's face normals: many vertices tie at the top
                s = R @ normals[rng.integers(len(normals))]
            else:
                s = rng.normal(size=3)
                s /= np.linalg.norm(s)
            top = float(np.max(V @ (R.T @ s)))
            collect = trial % 2 == 1
            base = top + rng.choice([-0.01, 0.0, 0.004, 0.03])
            margin = float(rng.choice([0.0, 0.002, 0.01]))
            n = _compare(V, graph, reach, R, s, collect, base, margin, ntol=float(rng.choice([0.0, 1e-3, 1e-2])),
                         hint=int(rng.integers(-2, len(V) + 2)))
            if not collect and len(V) >= 32:
                written, scanned = written + n, scanned + len(V)
    assert written < 0.5 * scanned


def _hull_with_face(rng: np.random.Generator, n: int, face: int) -> np.ndarray:
    """Points on a sphere of 5 cm plus ``face`` points on the plane z = 0.04 inside it (a coplanar top face)."""
    P = rng.normal(size=(n, 3))
    P = 0.05 * P / np.linalg.norm(P, axis=1)[:, None]
    P = P[P[:, 2] < 0.035]
    a = np.linspace(0, 2 * np.pi, face, endpoint=False)
    top = np.stack([0.02 * np.cos(a), 0.02 * np.sin(a), np.full(face, 0.04)], axis=1)
    return np.ascontiguousarray(np.concatenate([P, top]))


@pytest.mark.parametrize("face", [3, 8, 24])
def test_coplanar_faces_exact_and_nearly_exact_directions(face: int) -> None:
    """A hull whose top face has ``face`` coplanar vertices, at s = +z exactly and within 1e-15 of it, identity and
    random rotations carried with s: ties and ties broken by rounding give the scan's answers."""
    rng = np.random.default_rng(face)
    V = _hull_with_face(rng, 240, face)
    graph = _graph(V)
    assert graph[0][-1] > 0
    reach = 0.1
    for trial in range(200):
        R = np.eye(3) if trial < 20 else _rotation(rng)
        s = R @ (np.array([0.0, 0.0, 1.0]) + (0.0 if trial % 2 == 0 else 1e-15) * rng.normal(size=3))
        for collect in (False, True):
            _compare(V, graph, reach, R, s, collect, 0.04 + 0.001 * (trial % 3), 0.005, tol=0.0 if trial % 4 else 1e-6,
                     ntol=0.0 if trial % 3 else 1e-3, hint=trial)


def test_point_sets_without_a_graph_are_scanned() -> None:
    """An interior point, a point in a face and a flat set have no graph (hull_adjacency None: the starts all
    equal); the walk then gives the scan's answer (its h values all written: it scanned)."""
    rng = np.random.default_rng(5)
    cube = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * 0.03
    ball = _hull_with_face(rng, 200, 6)
    for V in (np.vstack([ball, [[0.0, 0.0, 0.0]]]),  # an interior point
              np.vstack([ball, [[0.0, 0.0, 0.04]]]),  # a point inside the coplanar top face
              np.vstack([cube, 0.5 * cube]),  # the inner cube's corners are interior
              np.c_[rng.normal(size=(50, 2)), np.zeros(50)]):  # flat
        assert hull_adjacency(V) is None
        graph = _graph(V)
        assert graph[0][-1] == graph[0][0]
        R, s = _rotation(rng), np.array([0.3, -0.2, 0.93])
        assert _compare(V, graph, 0.2, R, s / np.linalg.norm(s), True, 0.0, 0.01) == len(V)
    assert hull_adjacency(ball) is not None


def test_a_direction_that_is_not_finite_is_the_scans_answer() -> None:
    rng = np.random.default_rng(2)
    V = _hull_with_face(rng, 200, 5)
    graph = _graph(V)
    for s in (np.array([np.nan, 0.0, 1.0]), np.array([np.inf, 0.0, 0.0])):
        for collect in (False, True):
            _compare(V, graph, 0.1, np.eye(3), s, collect, 0.04, 0.01)
    _compare(V, graph, 0.1, np.eye(3), np.array([0.0, 0.0, 1.0]), True, np.nan, 0.01)


def test_adjacency_table_of_a_flat_vertex_table() -> None:
    """Geometry g's graph sits at rows start[g] + g of the table, with local indices; a geometry without vertices
    (count −1) or without a graph has no edges; each graph is symmetric and holds qhull's hull edges."""
    rng = np.random.default_rng(9)
    A, B = _hull_with_face(rng, 120, 4), np.c_[rng.normal(size=(10, 2)), np.zeros(10)]
    V = np.concatenate([A, B, A[:40] * 2.0])
    start = np.array([0, len(A), 0, len(A) + len(B)])
    count = np.array([len(A), len(B), -1, 40])
    nb_start, nb = adjacency_table(V, start, count)
    assert nb_start.shape == (len(V) + 4,)
    b0 = start[1] + 1
    assert np.all(nb_start[b0:b0 + len(B) + 1] == nb_start[b0])  # flat: no edges
    for g in (0, 3):
        S = nb_start[start[g] + g:start[g] + g + count[g] + 1]
        W = V[start[g]:start[g] + count[g]]
        edges = {(i, int(j)) for i in range(count[g]) for j in nb[S[i]:S[i + 1]]}
        assert all((j, i) in edges for i, j in edges)
        hull = ConvexHull(W)
        for a, b, c in hull.simplices:
            assert {(a, b), (b, c), (a, c)} <= edges
