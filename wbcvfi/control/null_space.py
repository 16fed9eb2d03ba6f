"""The QP's equality elimination: for E u = f, the least-squares minimum-norm solution u_p = E⁺ f and an orthonormal
basis Z of ker E (u = u_p + Z w), by one compiled Householder QR with column pivoting of Eᵀ instead of a full SVD.

The engine's QP (:mod:`wbcvfi.engine.qp`) eliminates its equalities (the contact rows of (4.58)–(4.61), the CDTS
relative pose (CD.5)) with it, in one compiled call with the solve (:func:`solve_qp`: QR, the reduced Hessian
ZᵀHZ and gradient, the dual active set on the reduced variables, the KKT check); tests/test_contacts_kernels.py
holds the null space against numpy's SVD and pinv (full rank, rank deficient, inconsistent f), tests/test_active_set.py
solve_qp against quadprog and the full problem's KKT conditions.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from wbcvfi.address_table import JIT_NO_REFCOUNT, cview
from wbcvfi.control.active_set import (
    _BLOCKS, _GR, _HR, _S, _T, _UP, _W, _Z, _ZT, INFEASIBLE, NOT_CONVEX, SOLVED, QPWorkspace, dense_qp_into,
    dual_active_set, spd_solve_into, unconstrained,
)
from wbcvfi.control.compiled import kkt_residual_into
from wbcvfi.errors import NonFiniteError

__all__ = ["equality_null_space", "solve_qp", "null_space_scratch"]

_JIT = {"cache": True, "nogil": True, "fastmath": False}
_JIT_NO_RC = {**JIT_NO_REFCOUNT, "fastmath": False}  # kernels that allocate nothing (wbcvfi.address_table)


@numba.njit(**_JIT)
def _reflect(v, beta, j, hi, X, c0, k, w):  # noqa: ANN001, ANN202
    """X[:, t] ← (I − β v vᵀ) X[:, t] for the columns c0 ≤ t < k of X (n, ·), v zero outside j … hi (``w``:
    scratch (k,)). Each column's vᵀX[:, t] is summed in the order i = j … hi from 0.0, four columns at a time in
    independent scalar sums (the columns are few, ≤ 12: short vector loops cost more than they save), then the
    columns are updated row by row (contiguous, independent entries)."""
    t = c0
    while t + 4 <= k:
        s0, s1, s2, s3 = 0.0, 0.0, 0.0, 0.0
        for i in range(j, hi + 1):
            vi = v[i]
            s0 += vi * X[i, t]
            s1 += vi * X[i, t + 1]
            s2 += vi * X[i, t + 2]
            s3 += vi * X[i, t + 3]
        w[t], w[t + 1], w[t + 2], w[t + 3] = s0 * beta, s1 * beta, s2 * beta, s3 * beta
        t += 4
    while t < k:
        s0 = 0.0
        for i in range(j, hi + 1):
            s0 += v[i] * X[i, t]
        w[t] = s0 * beta
        t += 1
    for i in range(j, hi + 1):
        vi = v[i]
        for t in range(c0, k):
            X[i, t] -= w[t] * vi


@numba.njit(**_JIT)
def _column_norms(A, j, last, m, norms):  # noqa: ANN001, ANN202
    """norms[c] = Σ_{i = j … last} A[i, c]² for j ≤ c < m, each summed in that order from 0.0 (four columns at a
    time in independent scalar sums, as :func:`_reflect`)."""
    c = j
    while c + 4 <= m:
        s0, s1, s2, s3 = 0.0, 0.0, 0.0, 0.0
        for i in range(j, last + 1):
            s0 += A[i, c] * A[i, c]
            s1 += A[i, c + 1] * A[i, c + 1]
            s2 += A[i, c + 2] * A[i, c + 2]
            s3 += A[i, c + 3] * A[i, c + 3]
        norms[c], norms[c + 1], norms[c + 2], norms[c + 3] = s0, s1, s2, s3
        c += 4
    while c < m:
        s0 = 0.0
        for i in range(j, last + 1):
            s0 += A[i, c] * A[i, c]
        norms[c] = s0
        c += 1


@numba.njit(**_JIT)
def _null_space_kernel(E, f, tol, up, Zt, Z):  # noqa: ANN001, ANN201
    """Householder QR with column pivoting of Eᵀ (n, m): Eᵀ P = Q R; returns the rank r (pivots |R_jj| above
    ``tol`` max(1, |R_00|)); Z[:, :n − r] the orthonormal basis Q[:, r:] of ker E and Zt[:n − r] its rows (Zᵀ),
    up = Q_r y the least-squares minimum-norm solution of E u = f (y from R_rᵀ y = P ᵀf: a triangular solve at full
    rank, else the normal equations of the rank-r rows). Eᵀ, R and Z are stored by columns of the QR (the
    reflections sum four columns at a time and update them row by row: :func:`_reflect`). (:func:`_null_space_into`
    with new scratch.)"""
    m, n = E.shape
    nf, ni = null_space_scratch(m, n)
    return _null_space_into(E, f, tol, up, Zt, Z, np.empty(nf), np.empty(ni, dtype=np.int64))


@numba.njit(**_JIT_NO_RC)
def null_space_scratch(m, n):  # noqa: ANN001, ANN201
    """(floats, int64s): the scratch :func:`_null_space_into` needs for m equalities in n variables."""
    k = min(m, n)
    return n * m + k * n + k + max(m, n) + m + n + 2 * k * k + k, m + k


@numba.njit(**_JIT_NO_RC)
def _null_space_into(E, f, tol, up, Zt, Z, fs, ks):  # noqa: ANN001, ANN201
    """:func:`_null_space_kernel` with its scratch given: fs (float64) and ks (int64), 1-d, C-contiguous, at least
    :func:`null_space_scratch` long, overwritten (what is read is written first). Allocates nothing."""
    m, n = E.shape
    k = min(m, n)
    A = cview(fs, 0, (n, m))  # Eᵀ, reduced to R in place
    o = n * m
    V = cview(fs, o, (k, n))
    beta = cview(fs, o + k * n, (k,))
    o += k * n + k
    w = cview(fs, o, (max(m, n),))
    o += max(m, n)
    norms = cview(fs, o, (m,))
    y = cview(fs, o + m, (n,))
    o += m + n  # then G, its factor (r, r) and h (r,): r ≤ k
    perm, vhi = cview(ks, 0, (m,)), cview(ks, m, (k,))
    for j in range(k):
        beta[j] = 0.0
        vhi[j] = 0
        for i in range(n):
            V[j, i] = 0.0
    for c in range(m):
        perm[c] = c
    last = -1  # the last variable any row touches: the reflections never reach past it (exact zeros there)
    for c in range(m):
        for i in range(n):
            A[i, c] = E[c, i]
            if E[c, i] != 0.0 and i > last:
                last = i
    r = 0
    thr = 0.0
    for j in range(k):
        _column_norms(A, j, last, m, norms)  # the remaining columns' squared norms over i = j … last
        best, bc = -1.0, j
        for c in range(j, m):
            if norms[c] > best:
                best, bc = norms[c], c
        nb = np.sqrt(best)
        if j == 0:
            thr = tol * max(1.0, nb)
        if nb <= thr:
            break
        if bc != j:
            for i in range(n):
                A[i, j], A[i, bc] = A[i, bc], A[i, j]
            perm[j], perm[bc] = perm[bc], perm[j]
        alpha = -nb if A[j, j] >= 0.0 else nb
        vv = 0.0
        for i in range(j, last + 1):
            V[j, i] = A[i, j]
        V[j, j] -= alpha
        for i in range(j, last + 1):
            vv += V[j, i] * V[j, i]
        beta[j] = 2.0 / vv if vv > 0.0 else 0.0
        hi = last  # v's last non-zero entry (the rows no equality touches stay out of the reflections)
        while hi > j and V[j, hi] == 0.0:
            hi -= 1
        vhi[j] = hi
        _reflect(V[j], beta[j], j, hi, A, j + 1, m, w)
        A[j, j] = alpha
        for i in range(j + 1, n):
            A[i, j] = 0.0
        r += 1
    # Z[:, t] = Q e_{r+t} = H_0 (H_1 (… H_{r−1} e_{r+t}))
    nz = n - r
    for i in range(n):
        for t in range(nz):
            Z[i, t] = 0.0
    for t in range(nz):
        Z[r + t, t] = 1.0
    nt = max(0, min(nz, last + 1 - r))  # Q e_{r+t} = e_{r+t} past ``last``: no reflection reaches those rows
    for j in range(r - 1, -1, -1):
        _reflect(V[j], beta[j], j, vhi[j], Z, 0, nt, w)
    for t in range(nz):
        for i in range(n):
            Zt[t, i] = Z[i, t]
    # y (r,): R_rᵀ y = g, g = f[perm] (R_r (r, m) upper trapezoidal: R[a, c] = A[a, c])
    for i in range(n):
        y[i] = 0.0
    if r == m:
        for a in range(r):
            s = f[perm[a]]
            for c in range(a):
                s -= A[c, a] * y[c]
            y[a] = s / A[a, a]
    elif r > 0:
        G, L, h = cview(fs, o, (r, r)), cview(fs, o + r * r, (r, r)), cview(fs, o + 2 * r * r, (r,))
        for a in range(r):  # (R_r R_rᵀ) y = R_r g
            h[a] = 0.0
            for b in range(r):
                G[a, b] = 0.0
                L[a, b] = 0.0
        for a in range(r):
            for c in range(m):
                h[a] += A[a, c] * f[perm[c]]
            for b in range(r):
                for c in range(m):
                    G[a, b] += A[a, c] * A[b, c]
        spd_solve_into(G, h, L)
        for a in range(r):
            y[a] = h[a]
    for j in range(r - 1, -1, -1):  # up = Q [y; 0]
        s = 0.0
        for i in range(j, n):
            s += V[j, i] * y[i]
        s *= beta[j]
        for i in range(j, n):
            y[i] -= s * V[j, i]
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
    up, Zt, Z = np.empty(n), np.empty((n, n)), np.empty((n, n))
    r = _null_space_kernel(E, f, float(tol), up, Zt, Z)
    return up, np.ascontiguousarray(Z[:, : n - r])


@numba.njit(**_JIT_NO_RC)
def _reduced_kkt(Hr, gr, w, nz, Zt, Cq, lam, s, act, size):  # noqa: ANN001, ANN201
    """Largest violation of the KKT conditions of the QP with its equalities eliminated (u = u_p + Z w), each
    scaled by (1 + the size of its terms): reduced stationarity Zᵀ(H u + g − Cq lam) = Hr w + gr − Zᵀ Cq lam
    (``s``: scratch (n,); the rows with lam = 0 add nothing), primal Cqᵀu − bq ≥ 0, dual lam ≥ 0 and
    complementarity (as :func:`~wbcvfi.control.compiled.kkt_residual` on the full rows) from the rows' activities
    ``act`` = Cqᵀu − bq and sizes ``size`` (k,) at the answer u (:func:`~wbcvfi.control.active_set.row_activities`:
    the active set's last sweep)."""
    n, k = Cq.shape
    for i in range(n):
        s[i] = 0.0
    for c in range(k):
        lc = lam[c]
        if lc != 0.0:
            for i in range(n):
                s[i] += Cq[i, c] * lc
    worst = 0.0
    for a in range(nz):
        res, sz = gr[a], abs(gr[a])
        for b in range(nz):
            res += Hr[a, b] * w[b]
            sz += abs(Hr[a, b] * w[b])
        for i in range(n):
            res -= Zt[a, i] * s[i]
            sz += abs(Zt[a, i] * s[i])
        worst = max(worst, abs(res) / (1.0 + sz))
    for c in range(k):
        a, lc = act[c], lam[c]
        worst = max(worst, -a / (1.0 + size[c]), -lc, abs(lc * a) / (1.0 + size[c] * (1.0 + abs(lc))))
    return worst


@numba.njit(**_JIT)
def _equality_qp(H, g, Cq, bq, E, f, tol, x, lam, work, max_iter):  # noqa: ANN001, ANN201
    """:func:`solve_qp`'s kernel: (status, iterations, KKT residual) (residual inf unless solved)."""
    n, k = Cq.shape
    nf, ni = null_space_scratch(E.shape[0], n)
    return _equality_qp_into(H, g, Cq, bq, E, f, tol, x, lam, work, max_iter, np.empty(k), np.empty(k),
                             np.empty(k + 3 * n, dtype=np.int64), np.empty(nf), np.empty(ni, dtype=np.int64))


@numba.njit(**_JIT_NO_RC)
def dense_qp_kkt(H, g, Cq, bq, x, lam, work, max_iter, act, size, iscr):  # noqa: ANN001, ANN201
    """:func:`_equality_qp_into` without equalities (the dense QP and its KKT check): allocates nothing."""
    k = Cq.shape[1]
    status, it = dense_qp_into(H, g, Cq, bq, x, lam, work, max_iter, act, size, iscr[k:k + Cq.shape[0]])
    return status, it, (kkt_residual_into(H, g, Cq, x, lam, act, size, iscr[:k]) if status == SOLVED else math.inf)


@numba.njit(**_JIT_NO_RC)
def _equality_qp_into(H, g, Cq, bq, E, f, tol, x, lam, work, max_iter, act, size, iscr, fs,
                      ks):  # noqa: ANN001, ANN201
    """:func:`_equality_qp` with its scratch given: ``act``, ``size`` (≥ k,) (the active set's sweeps: at SOLVED,
    the rows at the answer x), ``iscr`` (≥ k + 3n,) int64 (the KKT check's rows, the active rows, Zᵀ's rows'
    spans) and the null space's ``fs``, ``ks`` (:func:`null_space_scratch`; unread without equalities: then
    :func:`dense_qp_kkt`). Allocates nothing."""
    n, k = Cq.shape
    m = E.shape[0]
    if m == 0:
        return dense_qp_kkt(H, g, Cq, bq, x, lam, work, max_iter, act, size, iscr)
    active, lo, hi = iscr[k:k + n], iscr[k + n:k + 2 * n], iscr[k + 2 * n:k + 3 * n]
    T, Hr, Zt, Z = (work[_T * n:(_T + 1) * n], work[_HR * n:(_HR + 1) * n], work[_ZT * n:(_ZT + 1) * n],
                    work[_Z * n:(_Z + 1) * n])
    v0 = _BLOCKS * n
    up, gr, s = work[v0 + _UP], work[v0 + _GR], work[v0 + _S]
    r = _null_space_into(E, f, tol, up, Zt, Z, fs, ks)
    nz = n - r
    for c in range(k):
        lam[c] = 0.0
    if nz == 0:  # the equalities fix u = u_p: solved if it meets every row
        ok = True
        for c in range(k):
            a = -bq[c]
            for i in range(n):
                a += Cq[i, c] * up[i]
            ok = ok and a >= -1e-9 * (1.0 + abs(bq[c]))
        for i in range(n):
            x[i] = up[i]
        return (SOLVED if ok else INFEASIBLE), 0, 0.0
    for a in range(nz):  # Zᵀ's rows' non-zero spans lo, hi
        lo[a], hi[a] = n, -1
        for i in range(n):
            if Zt[a, i] != 0.0:
                lo[a] = min(lo[a], i)
                hi[a] = i
    for a in range(nz):  # T = Zᵀ H (rows: contiguous axpys; Z's exact zeros add nothing)
        for j in range(n):
            T[a, j] = 0.0
        for i in range(lo[a], hi[a] + 1):
            zai = Zt[a, i]
            if zai != 0.0:
                for j in range(n):
                    T[a, j] += zai * H[i, j]
    for a in range(nz):  # Hr = T Z over each column's span (upper triangle, mirrored), gr = T u_p + Zᵀ g
        for b in range(a, nz):
            acc = 0.0
            for j in range(lo[b], hi[b] + 1):
                acc += T[a, j] * Zt[b, j]
            Hr[a, b] = acc
        for b in range(a):
            Hr[a, b] = Hr[b, a]
        acc = 0.0
        for j in range(n):
            acc += T[a, j] * up[j] + Zt[a, j] * g[j]
        gr[a] = acc
    if not unconstrained(Hr, gr, nz, m > 0, work):
        return NOT_CONVEX, 0, math.inf
    status, it = dual_active_set(nz, m > 0, Cq, bq, x, lam, work, max_iter, act, size, active)
    if status != SOLVED:
        return status, it, math.inf
    return status, it, _reduced_kkt(Hr, gr, work[v0 + _W], nz, Zt, Cq, lam, s, act, size)


def solve_qp(H: np.ndarray, g: np.ndarray, Cq: np.ndarray, bq: np.ndarray, E: np.ndarray | None,
             f: np.ndarray | None, ws: QPWorkspace, max_iter: int, tol: float = 1e-10) -> tuple[int, int, float]:
    """min ½uᵀHu + gᵀu s.t. Cqᵀu ≥ bq (n, k) and E u = f (m, n; None: none) in one compiled call: the equalities
    eliminated (u = u_p + Z w, :func:`_null_space_kernel`: u_p = E⁺ f, Z an orthonormal basis of ker E, rank by
    pivots above ``tol``), the reduced QP min ½wᵀ(ZᵀHZ)w + (Zᵀ(H u_p + g))ᵀw solved by the dual active set
    (:func:`~wbcvfi.control.active_set.dual_active_set`: the rows are projected only when they join the active
    set; a violation is taken at u), its KKT conditions checked (:func:`_reduced_kkt`; without equalities
    :func:`~wbcvfi.control.active_set.solve_dense_qp` and :func:`~wbcvfi.control.compiled.kkt_residual`).

    Writes u into ``ws.x`` and the rows' multipliers into ``ws.lam`` (a :class:`QPWorkspace` of at least (n, k));
    returns (status, iterations, KKT residual: inf unless solved; 0 when the equalities fix u = u_p, which is
    solved if it meets every row to 1e-9). NaN or inf in E, f: :class:`~wbcvfi.errors.NonFiniteError`."""
    n = H.shape[0]
    if E is None or E.shape[0] == 0:
        E = _NO_ROWS.get(n)
        if E is None:
            E = _NO_ROWS[n] = np.zeros((0, n))
        f = _EMPTY
    else:
        E, f = np.ascontiguousarray(E, dtype=float), np.ascontiguousarray(f, dtype=float)
        if not math.isfinite(np.vdot(E, E) + np.vdot(f, f)):
            raise NonFiniteError("equality rows E u = f contain NaN or inf")
    return _equality_qp(H, g, Cq, bq, E, f, float(tol), ws.x, ws.lam, ws.work, int(max_iter))


_EMPTY = np.zeros(0)
_NO_ROWS: dict[int, np.ndarray] = {}
