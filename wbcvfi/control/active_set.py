"""A small dense QP solver in compiled code: the dual active-set method of Goldfarb and Idnani (1983).

    minimize ½ xᵀHx + gᵀx   subject to   Cqᵀ x ≥ bq        (H positive definite, n ≤ a few dozen)

the same problem class and method as quadprog (which costs ~20 µs per call through Python here, most
of it call overhead), written for the control step of :mod:`wbcvfi.control.compiled`:

1. start at the unconstrained minimum x = −H⁻¹g with an empty active set A (dual feasible);
2. pick a violated constraint p (s_p = n_pᵀx − b_p < 0): a row of the last answer's active set if one is
   violated (a warm start: any violated row is a valid choice), else the most violated; if none, x is optimal;
3. with N the active normals and B = H⁻¹: dual direction r = (NᵀBN)⁻¹ NᵀB n_p, primal direction
   z = B n_p − BN r; full step t₂ = −s_p / zᵀn_p (∞ if z = 0: n_p depends on the active normals),
   partial step t₁ = min over active j with r_j > 0 of u_j / r_j (keeps the multipliers u ≥ 0);
4. t = min(t₁, t₂): t = ∞ means the QP is infeasible; else x += t z, u_A −= t r, u_p += t, and p joins
   A (t = t₂, back to 2) or the blocking constraint leaves A (t = t₁, back to 3).

The active-set matrices are rebuilt at each iteration (NᵀBN is at most n × n; a Cholesky per iteration
is cheaper here than the Givens updates of the original paper at these sizes). The caller verifies the
KKT conditions of every answer (:func:`wbcvfi.control.compiled.kkt_residual`); the tests compare the
solver with quadprog and the KKT conditions on thousands of random control-like QPs.

:func:`dual_active_set` (steps 2–4) also runs in the variables w of u = u_p + Z w when equalities were
eliminated (:func:`wbcvfi.control.null_space.solve_qp`): the rows stay in the full space (their violations at
u), and a row's reduced normal Zᵀn_p is formed only when it joins the active set. The sweeps over all rows
(:func:`row_activities`) and the inverse of the reduced Hessian (:func:`spd_inverse`) are written as independent
contiguous updates (no chain of dependent additions: at n ~ 34 and k ~ 200 rows those chains, not the flops,
set the time).

Status codes: 0 solved, 1 infeasible, 2 H not positive definite, 3 iteration limit.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from wbcvfi.address_table import JIT_NO_REFCOUNT

__all__ = ["SOLVED", "INFEASIBLE", "NOT_CONVEX", "MAX_ITER", "solve_dense_qp", "dense_qp_swept", "dense_qp_into",
           "QPWorkspace"]

SOLVED, INFEASIBLE, NOT_CONVEX, MAX_ITER = 0, 1, 2, 3
_JIT = {"cache": True, "nogil": True}
_JIT_NO_RC = JIT_NO_REFCOUNT  # kernels that allocate nothing: no reference counting (wbcvfi.address_table)


@numba.njit(**_JIT_NO_RC)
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


@numba.njit(**_JIT_NO_RC)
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


# rows of a QPWorkspace's ``work`` (n columns): n × n blocks (leading dimension n; the reduced solve uses their
# top-left nz × nz) and vectors
_L, _B, _BN, _M, _LM, _NA, _T, _HR, _ZT, _Z = range(10)  # block b: rows b n … (b + 1) n
_Y, _ZV, _R, _RHS, _U, _NP, _RHS2, _Y2, _W, _UP, _GR, _S, _PA = range(13)  # vector v: row 10 n + v
_BLOCKS, _VECTORS = 10, 13


@numba.njit(**_JIT_NO_RC)
def _push(active, u, BN, NA, q, p, up, y, npv, nz):  # noqa: ANN001, ANN202 - constraint p joins the active set (slot q)
    active[q] = p
    u[q] = up
    for i in range(nz):
        BN[i, q] = y[i]
        NA[i, q] = npv[i]
    return q + 1


@numba.njit(**_JIT_NO_RC)
def inverse_hessian(H, n, L, B, rhs, y):  # noqa: ANN001, ANN201
    """B[:n, :n] = H[:n, :n]⁻¹ column by column from the Cholesky factor L of H; False if H is not positive
    definite (``rhs``, ``y``: scratch vectors)."""
    if not _cholesky(H, n, L):
        return False
    for c in range(n):
        for i in range(n):
            rhs[i] = 1.0 if i == c else 0.0
        _cho_solve(L, n, rhs, y)
        for i in range(n):
            B[i, c] = y[i]
    return True


@numba.njit(**_JIT_NO_RC)
def spd_inverse(A, n, L, B):  # noqa: ANN001, ANN201
    """B[:n, :n] = A[:n, :n]⁻¹ (exactly symmetric) for a symmetric positive definite A: a right-looking Cholesky
    A = L Lᵀ (the lower triangle of A read), W = L⁻¹ by rows and B = Wᵀ W, every inner loop a contiguous
    update of independent entries (no chain of dependent additions); False if A is not positive definite (the
    test of :func:`_cholesky`). L (n, n) ends up holding W in its lower triangle."""
    for i in range(n):
        for j in range(i + 1):
            L[i, j] = A[i, j]
    col = B[n - 1]  # (scratch: B's last row is written last)
    for j in range(n):
        s = L[j, j]
        if not s > 1e-14 * (1.0 + abs(A[j, j])):
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            L[i, j] /= d
            col[i] = L[i, j]
        for i in range(j + 1, n):
            lij = col[i]
            for c in range(j + 1, i + 1):
                L[i, c] -= lij * col[c]
    for i in range(n):  # W = L⁻¹ row by row, in place (row i of W needs rows < i of W and row i of L)
        d = L[i, i]
        for c in range(i + 1):
            col[c] = 0.0
        for k in range(i):
            lik = L[i, k]
            for c in range(k + 1):
                col[c] -= lik * L[k, c]
        for c in range(i):
            L[i, c] = col[c] / d
        L[i, i] = 1.0 / d
    for a in range(n):
        for b in range(n):
            B[a, b] = 0.0
    for c in range(n):  # B = Wᵀ W: B[a, b] = Σ_c W[c, a] W[c, b], the same products in the same order for (b, a)
        for a in range(c + 1):
            wca = L[c, a]
            for b in range(c + 1):
                B[a, b] += wca * L[c, b]
    return True


@numba.njit(**_JIT_NO_RC)
def row_activities(Cq, bq, x, act, size):  # noqa: ANN001, ANN201
    """act = Cqᵀx − bq and size = |bq| + Σ_i |Cq_ic x_i| (k,) for every row c at once: the rows of Cq (n, k) are
    swept in order (each row's sum in the order i = 0 … n − 1, as a row-by-row loop would add it), the k sums
    independent of one another (no chain of dependent additions)."""
    n, k = Cq.shape
    for c in range(k):
        act[c] = -bq[c]
        size[c] = abs(bq[c])
    for i in range(n):
        xi = x[i]
        for c in range(k):
            t = Cq[i, c] * xi
            act[c] += t
            size[c] += abs(t)


@numba.njit(**_JIT_NO_RC)
def _to_full(w, nz, Zt, up, reduced, x):  # noqa: ANN001, ANN202 - x = u_p + Z w[:nz] (reduced) or x = w
    if not reduced:
        for i in range(x.shape[0]):
            x[i] = w[i]
        return
    for i in range(x.shape[0]):
        x[i] = up[i]
    for a in range(nz):
        wa = w[a]
        for i in range(x.shape[0]):
            x[i] += wa * Zt[a, i]


@numba.njit(**_JIT_NO_RC)
def dual_active_set(nz, reduced, Cq, bq, x, lam, work, max_iter, act, size, active):  # noqa: ANN001, ANN201
    """Steps 2–4 of the module docstring from the unconstrained minimum w (``work``'s vector W) and B = H⁻¹
    (block B, nz × nz), in the variables w of u = u_p + Z w when ``reduced`` (blocks ZT: the rows Zᵀ (nz, n), vector
    UP: u_p; the equalities eliminated, :func:`wbcvfi.control.null_space.solve_qp`), else u = w (nz = n). The rows
    Cqᵀu ≥ bq stay in the full space: a violation is taken at u, and the reduced normal Zᵀn_p is formed only for a
    row that joins the active set. Writes x = u (n,) and lam (k,); returns (status, iterations).

    Step 2 takes any violated row (the dual step is valid for each, and the answer of the strictly convex QP is
    unique): first the rows of the last SOLVED call's active set (``work``'s vector PA, kept there), in their
    order, each tested alone, then the most violated by a sweep of all rows; SOLVED only after a sweep finds none,
    so a warm start changes the order in which rows join (rounding), not the answer nor its check. ``act``, ``size``
    (k,): scratch of the sweeps (:func:`row_activities`); on SOLVED they hold the sweep at the answer x (x is not
    changed after it), which the KKT check reads instead of sweeping the rows again. ``active`` (≥ nz,) int64:
    scratch of the active rows' indices (the caller's: this kernel allocates nothing)."""
    n, k = Cq.shape
    B, BN, M, LM, NA, Zt = (work[_B * n:(_B + 1) * n], work[_BN * n:(_BN + 1) * n], work[_M * n:(_M + 1) * n],
                            work[_LM * n:(_LM + 1) * n], work[_NA * n:(_NA + 1) * n], work[_ZT * n:(_ZT + 1) * n])
    v0 = _BLOCKS * n
    y, z, r, rhs, u, npv = work[v0 + _Y], work[v0 + _ZV], work[v0 + _R], work[v0 + _RHS], work[v0 + _U], work[v0 + _NP]
    w, up = work[v0 + _W], work[v0 + _UP]
    for c in range(k):
        lam[c] = 0.0
    _to_full(w, nz, Zt, up, reduced, x)
    q = np.int64(0)  # (not a literal 0: numba would compile the helpers once more for Literal[int](0))
    it = 0
    warm = work[v0 + _PA]  # the last SOLVED call's active rows + 1 in their order (0 ends the list)
    wi = 0
    while True:
        p, worst, sp = np.int64(-1), 0.0, 0.0
        while p < 0 and wi < nz and warm[wi] > 0.0:  # a violated row of the last answer's active set, if any
            c = np.int64(warm[wi]) - 1
            wi += 1
            already = c >= k
            for j in range(q):
                if active[j] == c:
                    already = True
            if not already:
                a, sz = -bq[c], abs(bq[c])  # (row_activities' sums for one row)
                for i in range(n):
                    t = Cq[i, c] * x[i]
                    a += t
                    sz += abs(t)
                if -a / (1.0 + sz) > 1e-13:
                    p, sp = c, a
        if p < 0:  # most violated constraint (scaled by the size of its terms)
            row_activities(Cq, bq, x, act, size)
            for c in range(k):
                a = act[c]
                viol = -a / (1.0 + size[c])
                if viol > 1e-13 and viol > worst:
                    already = False
                    for j in range(q):
                        if active[j] == c:
                            already = True
                    if not already:
                        p, worst, sp = c, viol, a
        if p < 0:
            for a in range(nz):  # (the next call tries these rows first)
                warm[a] = active[a] + 1.0 if a < q else 0.0
            return SOLVED, it
        if reduced:  # n_p = Zᵀ Cq[:, p]
            for a in range(nz):
                acc = 0.0
                for i in range(n):
                    acc += Zt[a, i] * Cq[i, p]
                npv[a] = acc
        else:
            for i in range(n):
                npv[i] = Cq[i, p]
        up_ = 0.0
        while True:
            it += 1
            if it > max_iter:
                return MAX_ITER, it
            for i in range(nz):  # y = B n_p
                acc = 0.0
                for j in range(nz):
                    acc += B[i, j] * npv[j]
                y[i] = acc
            if q > 0:
                for a in range(q):
                    for b in range(a, q):
                        acc = 0.0
                        for i in range(nz):
                            acc += NA[i, a] * BN[i, b]
                        M[a, b] = acc
                        M[b, a] = acc
                    acc = 0.0
                    for i in range(nz):
                        acc += NA[i, a] * y[i]
                    rhs[a] = acc
                if not _cholesky(M, q, LM):
                    return MAX_ITER, it  # dependent active normals: should not happen; the caller falls back
                _cho_solve(LM, q, rhs, r)
            for i in range(nz):
                acc = y[i]
                for a in range(q):
                    acc -= BN[i, a] * r[a]
                z[i] = acc
            zn, znorm, ynorm = 0.0, 0.0, 0.0
            for i in range(nz):
                zn += z[i] * npv[i]
                znorm += abs(z[i])
                ynorm += abs(y[i])
            t1, blocking = math.inf, -1
            for a in range(q):
                if r[a] > 1e-14:
                    ratio = u[a] / r[a]
                    if ratio < t1:
                        t1, blocking = ratio, a
            full = q < nz and znorm > 1e-12 * (1.0 + ynorm) and zn > 0.0
            t2 = -sp / zn if full else math.inf
            t = min(t1, t2)
            if t == math.inf:
                return INFEASIBLE, it
            if full:
                for i in range(nz):
                    w[i] += t * z[i]
            for a in range(q):
                u[a] -= t * r[a]
            up_ += t
            if full and t2 <= t1:  # p joins the active set
                q = _push(active, u, BN, NA, q, p, up_, y, npv, nz)
                break
            # the blocking constraint leaves the active set (shift the later ones down)
            for a in range(blocking, q - 1):
                active[a] = active[a + 1]
                u[a] = u[a + 1]
                for i in range(nz):
                    BN[i, a] = BN[i, a + 1]
                    NA[i, a] = NA[i, a + 1]
            q -= 1
            _to_full(w, nz, Zt, up, reduced, x)
            sp = -bq[p]
            for i in range(n):
                sp += Cq[i, p] * x[i]
            if sp >= 0.0:  # satisfied after a partial step (rounding at a tie): keep it active if it carries force
                if up_ > 0.0 and q < nz:
                    q = _push(active, u, BN, NA, q, p, up_, y, npv, nz)
                break
        _to_full(w, nz, Zt, up, reduced, x)
        for c in range(k):
            lam[c] = 0.0
        for a in range(q):
            lam[active[a]] = u[a]


@numba.njit(**_JIT_NO_RC)
def unconstrained(H, g, nz, fast, work):  # noqa: ANN001, ANN201
    """B = H⁻¹ (block B) and the unconstrained minimum w = −B g (vector W) of H (nz × nz), g (nz,); False if H is
    not positive definite. ``fast``: by :func:`spd_inverse`, else by :func:`inverse_hessian` (n triangular solves)."""
    n = work.shape[1]
    v0 = _BLOCKS * n
    L, B, w = work[_L * n:(_L + 1) * n], work[_B * n:(_B + 1) * n], work[v0 + _W]
    if not (spd_inverse(H, nz, L, B) if fast else inverse_hessian(H, nz, L, B, work[v0 + _RHS2], work[v0 + _Y2])):
        return False
    for i in range(nz):
        acc = 0.0
        for j in range(nz):
            acc -= B[i, j] * g[j]
        w[i] = acc
    return True


@numba.njit(**_JIT)
def solve_dense_qp(H, g, Cq, bq, x, lam, work, max_iter):  # noqa: ANN001, ANN201
    """Solve min ½xᵀHx + gᵀx s.t. Cqᵀx ≥ bq; writes x (n,) and multipliers lam (k,) (Hx + g = Cq lam).

    ``work`` is a :class:`QPWorkspace` array (see there). Returns (status, iterations).
    """
    k = Cq.shape[1]
    return dense_qp_swept(H, g, Cq, bq, x, lam, work, max_iter, np.empty(k), np.empty(k))


@numba.njit(**_JIT)
def dense_qp_swept(H, g, Cq, bq, x, lam, work, max_iter, act, size):  # noqa: ANN001, ANN201
    """:func:`solve_dense_qp` with the sweeps' scratch ``act``, ``size`` (k,) given: on SOLVED they hold the rows'
    activities at x (:func:`dual_active_set`)."""
    return dense_qp_into(H, g, Cq, bq, x, lam, work, max_iter, act, size, np.empty(Cq.shape[0], dtype=np.int64))


@numba.njit(**_JIT_NO_RC)
def dense_qp_into(H, g, Cq, bq, x, lam, work, max_iter, act, size, active):  # noqa: ANN001, ANN201
    """:func:`dense_qp_swept` with the active rows' scratch ``active`` (≥ n,) int64 given too: allocates nothing."""
    n = Cq.shape[0]
    if not unconstrained(H, g, n, n < 0, work):
        return NOT_CONVEX, 0
    return dual_active_set(n, n < 0, Cq, bq, x, lam, work, max_iter, act, size, active)


@numba.njit(**_JIT)
def spd_solve(G, y):  # noqa: ANN001, ANN201
    """y ← G⁻¹ y for a symmetric positive definite G (r, r) (:func:`_cholesky`, :func:`_cho_solve`); y becomes NaN
    if G is not positive definite."""
    r = y.shape[0]
    spd_solve_into(G, y, np.zeros((r, r)))


@numba.njit(**_JIT_NO_RC)
def spd_solve_into(G, y, L):  # noqa: ANN001, ANN201
    """:func:`spd_solve` with the factor's scratch L (≥ (r, r)) given: allocates nothing."""
    r = y.shape[0]
    if not _cholesky(G, r, L):
        for i in range(r):
            y[i] = np.nan
        return
    _cho_solve(L, r, y, y)


class QPWorkspace:
    """Scratch memory of :func:`solve_dense_qp` and :func:`wbcvfi.control.null_space.solve_qp` for n variables and
    k rows (allocated once): ``work`` (10 n + 13, n) holds, by rows, ten n × n blocks (L, B = H⁻¹, the active set's
    B n_j, NᵀBN and its factor, the active normals; for the equalities Zᵀ H, Zᵀ H Z, Zᵀ and Z) and 13 vectors (the
    last: the last answer's active rows, :func:`dual_active_set`'s warm start)."""

    def __init__(self, n: int, k: int) -> None:
        self.work = np.zeros((_BLOCKS * n + _VECTORS, n))
        self.x = np.zeros(n)
        self.lam = np.zeros(k)

    def forget(self) -> None:
        """Clear the last answer's active rows: the next solve starts cold (as in a new workspace)."""
        self.work[_BLOCKS * self.work.shape[1] + _PA] = 0.0
