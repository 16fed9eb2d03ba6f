"""The compiled support scan's candidate list (:func:`wbcvfi.vfi.geometry_compiled._support` with ``collect``).

With ``collect`` the first pass also lists the contact candidates of :func:`~wbcvfi.vfi.geometry_compiled._select`
(the vertices with not (base − h_j > margin)), and when margin > 0, |base| ≤ 1e12 margin and the support set's
pre-filter bound ``loose`` ≥ base − margin/4, the support set is looked for in that list only. Both must equal the
brute force: the candidates a numpy scan of every vertex finds (the same float expression), and the support set of
the scan without the list (``collect`` False: every vertex), also in the boundary cases where the bound decides
(``base`` just inside and just outside loose + margin/4, vertices at exactly the margin) and for a support set of
several vertices (a face, an edge) and a single vertex.
"""

from __future__ import annotations

import numpy as np
import pytest

from wbcvfi.vfi.geometry_compiled_select import _support


def _rotation(rng: np.random.Generator) -> np.ndarray:
    Q, Rr = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(Rr))
    return Q if np.linalg.det(Q) > 0 else -Q


def _hull_with_face(rng: np.random.Generator, n: int, face: int) -> np.ndarray:
    """Random points in a ball of radius 0.1 m plus ``face`` points on the plane z = 0.1 (a flat top)."""
    V = rng.normal(size=(n, 3))
    V *= 0.1 * rng.uniform(0.2, 1.0, size=(n, 1)) / np.linalg.norm(V, axis=1, keepdims=True)
    V[:, 2] = np.minimum(V[:, 2], 0.099)
    top = np.column_stack([rng.uniform(-0.03, 0.03, size=(face, 2)), np.full(face, 0.1)])
    return np.ascontiguousarray(np.vstack([V, top]))


def _h(V: np.ndarray, R: np.ndarray, s: np.ndarray) -> np.ndarray:
    """h_j = V_j · Rᵀs, with _support's float expression (per vertex, the same order of operations)."""
    sl = [R[0, a] * s[0] + R[1, a] * s[1] + R[2, a] * s[2] for a in range(3)]
    return V[:, 0] * sl[0] + V[:, 1] * sl[1] + V[:, 2] * sl[2]


def _scan(V, R, s, tol, ntol, reach, collect, base, margin):
    N = len(V)
    near, cand, h = np.full(N, -7, np.int64), np.full(N, -7, np.int64), np.empty(N)
    top, count, hmax, ncand = _support(V, R, s, tol, ntol, near, h, reach, collect, base, margin, cand)
    return top, near[:count].copy(), hmax, cand[:ncand].copy(), h


@pytest.mark.parametrize("seed", range(6))
def test_candidate_list_and_support_set_equal_brute_force(seed):
    rng = np.random.default_rng(seed)
    tol, ntol, margin = 1e-7, 2e-6, 5e-3
    for trial in range(40):
        face = (0, 1, 2, 5, 12)[trial % 5]
        V = _hull_with_face(rng, int(rng.integers(8, 300)), face)
        reach = 2.0 * float(np.max(np.linalg.norm(V - V.mean(axis=0), axis=1))) * (1 + 1e-9) + 1e-12
        R = _rotation(rng)
        s = R @ np.array([0.0, 0.0, 1.0]) if trial % 3 else rng.normal(size=3)  # the face's normal, or any
        s = s / np.linalg.norm(s)
        top0, near0, hmax0, _, h = _scan(V, R, s, tol, ntol, reach, False, 0.0, margin)
        np.testing.assert_array_equal(h, _h(V, R, s))
        assert top0 == int(np.argmax(h)) and hmax0 == h.max()
        loose = (hmax0 - tol) - ntol * reach
        # bases around the switch loose ≥ base − margin/4 (both sides of it, to the last bits), at the witness,
        # and away from it (the full scan)
        edge = loose + 0.25 * margin
        bases = [hmax0, hmax0 + 1e-4, hmax0 - 1e-3, edge, np.nextafter(edge, np.inf), np.nextafter(edge, -np.inf),
                 edge + 1e-9, edge - 1e-9, hmax0 + margin, hmax0 + 0.3] + [hmax0 + f * margin for f in (0.3, 0.75, 0.9, 1.5)]
        for base in bases:
            top, near, hmax, cand, _ = _scan(V, R, s, tol, ntol, reach, True, base, margin)
            assert top == top0 and hmax == hmax0
            np.testing.assert_array_equal(near, near0)
            np.testing.assert_array_equal(cand, np.flatnonzero(~(base - h > margin)))
        # a vertex exactly at the margin is a candidate (gap == margin is kept, as _select keeps it)
        j = int(rng.integers(len(V)))
        base = h[j] + margin
        if base - h[j] == margin:
            _, near, _, cand, _ = _scan(V, R, s, tol, ntol, reach, True, base, margin)
            assert j in cand
            np.testing.assert_array_equal(near, near0)


def test_list_mode_is_off_outside_its_bound():
    """margin ≤ 0, a NaN base or a |base| beyond 1e12 margin: the full scan (the same support set all the same)."""
    rng = np.random.default_rng(11)
    V = _hull_with_face(rng, 60, 6)
    R, s = np.eye(3), np.array([0.0, 0.0, 1.0])
    reach = 1.0
    _, near0, hmax0, _, h = _scan(V, R, s, 1e-7, 2e-6, reach, False, 0.0, 5e-3)
    for base, margin in [(hmax0, 0.0), (hmax0, -1e-3), (np.nan, 5e-3), (1e12, 5e-3), (-1e12, 5e-3)]:
        _, near, _, cand, _ = _scan(V, R, s, 1e-7, 2e-6, reach, True, base, margin)
        np.testing.assert_array_equal(near, near0)
        np.testing.assert_array_equal(cand, np.flatnonzero(~(base - h > margin)))
    assert len(near0) >= 3  # the flat top: a face
