"""The equality null space's Householder sums (wbcvfi.control.null_space: _reflect, _column_norms), written four
columns at a time, against the plain loops they replace (each column's sum from 0.0 in the order i = j … hi, one
column after another, in pure Python floats: IEEE double arithmetic, the same operations): bit for bit, on random
blocks with exact zeros, any first column c0, any count of columns (the remainder loop) and any row range; and the
whole kernel against numpy (the reflection (I − β v vᵀ) X, the null space against the SVD)."""

from __future__ import annotations

import numpy as np

from wbcvfi.control.null_space import _column_norms, _null_space_kernel, _reflect


def _reflect_plain(v: np.ndarray, beta: float, j: int, hi: int, X: np.ndarray, c0: int, k: int) -> np.ndarray:
    X = X.copy()
    w = {}
    for t in range(c0, k):
        s = 0.0
        for i in range(j, hi + 1):
            s = s + float(v[i]) * float(X[i, t])
        w[t] = s * beta
    for i in range(j, hi + 1):
        for t in range(c0, k):
            X[i, t] = float(X[i, t]) - w[t] * float(v[i])
    return X


def test_reflect_and_column_norms_are_the_plain_loops_bit_for_bit() -> None:
    rng = np.random.default_rng(13)
    for trial in range(400):
        n, k = int(rng.integers(1, 20)), int(rng.integers(1, 15))
        X = rng.normal(size=(n, k)) * rng.choice([1e-3, 1.0, 1e3])
        X[rng.random(X.shape) < 0.2] = 0.0
        v = rng.normal(size=n)
        v[rng.random(n) < 0.2] = 0.0
        j = int(rng.integers(0, n))
        hi = int(rng.integers(j, n))
        c0 = int(rng.integers(0, k + 1))
        beta = float(rng.uniform(0.1, 2.0))
        got = X.copy()
        _reflect(v, beta, j, hi, got, c0, k, np.empty(k))
        assert np.array_equal(got, _reflect_plain(v, beta, j, hi, X, c0, k)), trial
        norms = np.full(k, np.nan)
        _column_norms(X, j, hi, k, norms)
        plain = [sum((float(X[i, c]) * float(X[i, c]) for i in range(j, hi + 1)), 0.0) for c in range(j, k)]
        assert np.array_equal(norms[j:], np.array(plain)) and np.all(np.isnan(norms[:j])), trial


def test_reflection_and_null_space_against_numpy() -> None:
    rng = np.random.default_rng(2)
    for trial in range(100):
        n, k = int(rng.integers(2, 12)), int(rng.integers(1, 9))
        X, v = rng.normal(size=(n, k)), rng.normal(size=n)
        beta = 2.0 / (v @ v)
        got = X.copy()
        _reflect(v, beta, 0, n - 1, got, 0, k, np.empty(k))
        assert np.allclose(got, (np.eye(n) - beta * np.outer(v, v)) @ X, atol=1e-12)
        m, n = int(rng.integers(1, 13)), int(rng.integers(2, 35))
        E, f = rng.normal(size=(m, n)), rng.normal(size=m)
        if trial % 4 == 0 and m > 1:
            E[-1] = 3.0 * E[0]  # rank deficient
        up, Zt, Z = np.empty(n), np.empty((n, n)), np.empty((n, n))
        r = _null_space_kernel(E, f, 1e-10, up, Zt, Z)
        assert r == np.linalg.matrix_rank(E)
        Zr = Z[:, : n - r]
        assert np.allclose(E @ Zr, 0.0, atol=1e-10) and np.allclose(Zr.T @ Zr, np.eye(n - r), atol=1e-10)
        assert np.allclose(up, np.linalg.pinv(E) @ f, atol=1e-9)
