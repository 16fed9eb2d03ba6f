"""The QP's equality elimination: for E u = f, the least-squares minimum-norm solution u_p = E⁺ f and an orthonormal
basis Z of ker E (u = u_p + Z w), by one compiled Householder QR with column pivoting of Eᵀ instead of a full SVD.

The engine's QP (:mod:`wbcvfi.engine.qp`) eliminates its equalities (the contact rows of (4.58)–(4.61), the CDTS
relative pose (CD.5)) with it; tests/test_contacts_kernels.py holds it against numpy's SVD and pinv (full rank,
rank deficient, inconsistent f).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from wbcvfi.control.active_set import spd_solve
from wbcvfi.errors import NonFiniteError

__all__ = ["equality_null_space"]

_JIT = {"cache": True, "nogil": True, "fastmath": False}


@numba.njit(**_JIT)
def _reflect(v, beta, j, X):  # noqa: ANN001, ANN202
    """X[t] ← (I − β v vᵀ) X[t] for every row t of X, v zero before index j (the products of all rows at once:
    independent sums, no chain of dependent additions)."""
    k, n = X.shape
    w = np.zeros(k)
    for i in range(j, n):
        vi = v[i]
        for t in range(k):
            w[t] += vi * X[t, i]
    for t in range(k):
        w[t] *= beta
    for i in range(j, n):
        vi = v[i]
        for t in range(k):
            X[t, i] -= w[t] * vi


@numba.njit(**_JIT)
def _null_space_kernel(E, f, tol, up, Zt):  # noqa: ANN001, ANN201
    """Householder QR with column pivoting of Eᵀ (n, m): Eᵀ P = Q R; returns the rank r (pivots |R_jj| above
    ``tol`` max(1, |R_00|)); Zt[:n − r] (rows) the orthonormal basis Q[:, r:] of ker E, up = Q_r y the least-squares
    minimum-norm solution of E u = f (y from R_rᵀ y = P ᵀf: a triangular solve at full rank, else the normal
    equations of the rank-r rows)."""
    m, n = E.shape
    A = E.copy()  # row c: column c of Eᵀ (the columns of the QR kept as contiguous rows)
    perm = np.arange(m)
    k = min(m, n)
    V = np.zeros((k, n))
    beta = np.zeros(k)
    r = 0
    thr = 0.0
    for j in range(k):
        best, bc = -1.0, j
        for c in range(j, m):
            s = 0.0
            for i in range(j, n):
                s += A[c, i] * A[c, i]
            if s > best:
                best, bc = s, c
        nb = np.sqrt(best)
        if j == 0:
            thr = tol * max(1.0, nb)
        if nb <= thr:
            break
        if bc != j:
            for i in range(n):
                A[j, i], A[bc, i] = A[bc, i], A[j, i]
            perm[j], perm[bc] = perm[bc], perm[j]
        alpha = -nb if A[j, j] >= 0.0 else nb
        vv = 0.0
        for i in range(j, n):
            V[j, i] = A[j, i]
        V[j, j] -= alpha
        for i in range(j, n):
            vv += V[j, i] * V[j, i]
        beta[j] = 2.0 / vv if vv > 0.0 else 0.0
        _reflect(V[j], beta[j], j, A[j + 1:])
        A[j, j] = alpha
        for i in range(j + 1, n):
            A[j, i] = 0.0
        r += 1
    # Zt[t] = Q e_{r+t} = H_0 (H_1 (… H_{r−1} e_{r+t}))
    Z = Zt[: n - r]
    Z[:, :] = 0.0
    for t in range(n - r):
        Z[t, r + t] = 1.0
    for j in range(r - 1, -1, -1):
        _reflect(V[j], beta[j], j, Z)
    # y (r,): R_rᵀ y = g, g = f[perm] (R_r (r, m) upper trapezoidal, stored transposed: R[a, c] = A[c, a])
    y = np.zeros(n)
    if r == m:
        for a in range(r):
            s = f[perm[a]]
            for c in range(a):
                s -= A[a, c] * y[c]
            y[a] = s / A[a, a]
    elif r > 0:
        G, h = np.zeros((r, r)), np.zeros(r)  # (R_r R_rᵀ) y = R_r g
        for a in range(r):
            for c in range(m):
                h[a] += A[c, a] * f[perm[c]]
            for b in range(r):
                for c in range(m):
                    G[a, b] += A[c, a] * A[c, b]
        spd_solve(G, h)
        for a in range(r):
            y[a] = h[a]
    for j in range(r - 1, -1, -1):  # up = Q [y; 0]
        w = 0.0
        for i in range(j, n):
            w += V[j, i] * y[i]
        w *= beta[j]
        for i in range(j, n):
            y[i] -= w * V[j, i]
    for i in range(n):
        up[i] = y[i]
    return r


def equality_null_space(E: np.ndarray, f: np.ndarray, tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """(u_p (n,), Z (n, n − r)) of the equalities E u = f (m, n): the least-squares minimum-norm solution E⁺ f and
    an orthonormal basis of ker E, for the null-space elimination of the QP's equalities (the contact rows of
    (4.58)–(4.61)); rank r by pivots above ``tol`` max(1, the largest), one compiled Householder QR of Eᵀ
    (:func:`_null_space_kernel`) instead of a full SVD (~50–100 µs for 12 × 34)."""
    E, f = np.ascontiguousarray(E, dtype=float), np.ascontiguousarray(f, dtype=float)
    if not math.isfinite(np.vdot(E, E) + np.vdot(f, f)):
        raise NonFiniteError("equality rows E u = f contain NaN or inf")
    n = E.shape[1]
    up, Zt = np.empty(n), np.empty((n, n))
    r = _null_space_kernel(E, f, float(tol), up, Zt)
    return up, np.ascontiguousarray(Zt[: n - r].T)
