"""A small dense QP solver in compiled code: the dual active-set method of Goldfarb and Idnani (1983).

    minimize ½ xᵀHx + gᵀx   subject to   Cqᵀ x ≥ bq        (H positive definite, n ≤ a few dozen)

the same problem class and method as quadprog (which costs ~20 µs per call through Python here, most
of it call overhead), written for the control step of :mod:`wbcvfi.control.compiled`:

1. start at the unconstrained minimum x = −H⁻¹g with an empty active set A (dual feasible);
2. pick the most violated constraint p (s_p = n_pᵀx − b_p < 0); if none, x is optimal;
3. with N the active normals and B = H⁻¹: dual direction r = (NᵀBN)⁻¹ NᵀB n_p, primal direction
   z = B n_p − BN r; full step t₂ = −s_p / zᵀn_p (∞ if z = 0: n_p depends on the active normals),
   partial step t₁ = min over active j with r_j > 0 of u_j / r_j (keeps the multipliers u ≥ 0);
4. t = min(t₁, t₂): t = ∞ means the QP is infeasible; else x += t z, u_A −= t r, u_p += t, and p joins
   A (t = t₂, back to 2) or the blocking constraint leaves A (t = t₁, back to 3).

The active-set matrices are rebuilt at each iteration (NᵀBN is at most n × n; a Cholesky per iteration
is cheaper here than the Givens updates of the original paper at these sizes). The caller verifies the
KKT conditions of every answer (:func:`wbcvfi.control.compiled.kkt_residual`); the tests compare the
solver with quadprog and the KKT conditions on thousands of random control-like QPs.

Status codes: 0 solved, 1 infeasible, 2 H not positive definite, 3 iteration limit.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["SOLVED", "INFEASIBLE", "NOT_CONVEX", "MAX_ITER", "solve_dense_qp", "QPWorkspace"]

SOLVED, INFEASIBLE, NOT_CONVEX, MAX_ITER = 0, 1, 2, 3
_JIT = {"cache": True, "nogil": True}


@numba.njit(**_JIT)
def _cholesky(A, n, L):  # noqa: ANN001, ANN202 - L Lᵀ = A[:n, :n]; False if not positive definite
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 1e-14 * (1.0 + abs(A[j, j])):
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@numba.njit(**_JIT)
def _cho_solve(L, n, b, out):  # noqa: ANN001, ANN202 - out = (L Lᵀ)⁻¹ b
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * out[k]
        out[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, n):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]


@numba.njit(**_JIT)
def _push(active, u, BN, q, p, up, y):  # noqa: ANN001, ANN202 - constraint p joins the active set (slot q)
    active[q] = p
    u[q] = up
    for i in range(y.shape[0]):
        BN[i, q] = y[i]
    return q + 1


@numba.njit(**_JIT)
def solve_dense_qp(H, g, Cq, bq, x, lam, work, max_iter):  # noqa: ANN001, ANN201
    """Solve min ½xᵀHx + gᵀx s.t. Cqᵀx ≥ bq; writes x (n,) and multipliers lam (k,) (Hx + g = Cq lam).

    ``work`` is a :class:`QPWorkspace` array (see there). Returns (status, iterations).
    """
    n, k = Cq.shape
    L = work[:n, :n]
    Binv = work[n:2 * n, :n]  # B = H^-1
    BN = work[2 * n:3 * n, :n]  # columns B n_j of the active normals
    M = work[3 * n:4 * n, :n]
    LM = work[4 * n:5 * n, :n]
    vec = work[5 * n:5 * n + 5, :n]
    y, z, r, rhs, u = vec[0], vec[1], vec[2], vec[3], vec[4]
    active = np.empty(n, dtype=np.int64)
    if not _cholesky(H[:n, :n], n, L):  # (the 'A' layout of the other call: one specialization)
        return NOT_CONVEX, 0
    for c in range(n):  # B = H^-1 column by column
        for i in range(n):
            rhs[i] = 1.0 if i == c else 0.0
        _cho_solve(L, n, rhs, y)
        for i in range(n):
            Binv[i, c] = y[i]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc -= Binv[i, j] * g[j]
        x[i] = acc
    for c in range(k):
        lam[c] = 0.0
    q = np.int64(0)  # (not a literal 0: numba would compile the helpers once more for Literal[int](0))
    it = 0
    while True:
        # most violated constraint (scaled by the size of its terms)
        p, worst, sp = np.int64(-1), 0.0, 0.0
        for c in range(k):
            a, size = -bq[c], abs(bq[c])
            for i in range(n):
                a += Cq[i, c] * x[i]
                size += abs(Cq[i, c] * x[i])
            viol = -a / (1.0 + size)
            if viol > 1e-13 and viol > worst:
                already = False
                for j in range(q):
                    if active[j] == c:
                        already = True
                if not already:
                    p, worst, sp = c, viol, a
        if p < 0:
            return SOLVED, it
        up = 0.0
        while True:
            it += 1
            if it > max_iter:
                return MAX_ITER, it
            for i in range(n):  # y = B n_p
                acc = 0.0
                for j in range(n):
                    acc += Binv[i, j] * Cq[j, p]
                y[i] = acc
            if q > 0:
                for a in range(q):
                    for b in range(a, q):
                        acc = 0.0
                        for i in range(n):
                            acc += Cq[i, active[a]] * BN[i, b]
                        M[a, b] = acc
                        M[b, a] = acc
                    acc = 0.0
                    for i in range(n):
                        acc += Cq[i, active[a]] * y[i]
                    rhs[a] = acc
                if not _cholesky(M, q, LM):
                    return MAX_ITER, it  # dependent active normals: should not happen; the caller falls back
                _cho_solve(LM, q, rhs, r)
            for i in range(n):
                acc = y[i]
                for a in range(q):
                    acc -= BN[i, a] * r[a]
                z[i] = acc
            zn, znorm, ynorm = 0.0, 0.0, 0.0
            for i in range(n):
                zn += z[i] * Cq[i, p]
                znorm += abs(z[i])
                ynorm += abs(y[i])
            t1, blocking = math.inf, -1
            for a in range(q):
                if r[a] > 1e-14:
                    ratio = u[a] / r[a]
                    if ratio < t1:
                        t1, blocking = ratio, a
            full = q < n and znorm > 1e-12 * (1.0 + ynorm) and zn > 0.0
            t2 = -sp / zn if full else math.inf
            t = min(t1, t2)
            if t == math.inf:
                return INFEASIBLE, it
            if full:
                for i in range(n):
                    x[i] += t * z[i]
            for a in range(q):
                u[a] -= t * r[a]
            up += t
            if full and t2 <= t1:  # p joins the active set
                q = _push(active, u, BN, q, p, up, y)
                break
            # the blocking constraint leaves the active set (shift the later ones down)
            for a in range(blocking, q - 1):
                active[a] = active[a + 1]
                u[a] = u[a + 1]
                for i in range(n):
                    BN[i, a] = BN[i, a + 1]
            q -= 1
            sp = -bq[p]
            for i in range(n):
                sp += Cq[i, p] * x[i]
            if sp >= 0.0:  # satisfied after a partial step (rounding at a tie): keep it active if it carries force
                if up > 0.0 and q < n:
                    q = _push(active, u, BN, q, p, up, y)
                break
        for c in range(k):
            lam[c] = 0.0
        for a in range(q):
            lam[active[a]] = u[a]


@numba.njit(**_JIT)
def spd_solve(G, y):  # noqa: ANN001, ANN201
    """y ← G⁻¹ y for a symmetric positive definite G (r, r) (:func:`_cholesky`, :func:`_cho_solve`); y becomes NaN
    if G is not positive definite."""
    r = y.shape[0]
    L = np.zeros((r, r))
    if not _cholesky(G, r, L):
        for i in range(r):
            y[i] = np.nan
        return
    _cho_solve(L, r, y, y)


class QPWorkspace:
    """Scratch memory of :func:`solve_dense_qp` for n variables and k rows (allocated once)."""

    def __init__(self, n: int, k: int) -> None:
        self.work = np.zeros((5 * n + 5, n))
        self.x = np.zeros(n)
        self.lam = np.zeros(k)
