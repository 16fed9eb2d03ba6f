"""The compiled QP with equalities (wbcvfi.control.null_space.solve_qp) and its kernels against independent
references: quadprog (equalities as its first ``meq`` rows), numpy's inverse, SVD and least squares, and the KKT
conditions of the full problem written here in numpy.

- solve_qp: status and u against quadprog on random control-like QPs with equality rows (full rank, rank
  deficient with a consistent f, infeasible rows), inconsistent f against quadprog on the SVD row basis with
  f projected onto the range of E, equalities that fix u, no equalities (the plain active set), the multipliers
  by the full KKT conditions (H u + g − Cq λ in the row space of E), the iteration cap and non-finite input;
- spd_inverse against numpy.linalg.inv (and its refusal of indefinite matrices); row_activities against numpy;
- the reduced KKT residual of the kernel against the same formula in numpy.
"""

from __future__ import annotations

import numpy as np
import pytest
import quadprog

from wbcvfi.control.active_set import INFEASIBLE, MAX_ITER, NOT_CONVEX, SOLVED, QPWorkspace, row_activities, spd_inverse
from wbcvfi.control.null_space import _reduced_kkt, equality_null_space, solve_qp
from wbcvfi.errors import NonFiniteError


def _random_qp(rng: np.random.Generator, n: int, k: int) -> tuple[np.ndarray, ...]:
    """A damped least-squares cost (rank-deficient J plus λ² I) and k random rows Cqᵀu ≥ bq."""
    J = rng.normal(size=(int(rng.integers(1, n + 1)), n))
    H = 2.0 * (J.T @ J + rng.choice([1e-4, 1e-2, 1.0]) * np.eye(n))
    g = rng.normal(size=n) * rng.choice([0.01, 1.0, 10.0])
    Cq = rng.normal(size=(n, k))
    bq = rng.normal(size=k) * rng.choice([0.1, 1.0])
    return H, g, Cq, bq


def _full_kkt(H, g, Cq, bq, E, f, u, lam) -> float:
    """Largest violation of the full problem's KKT conditions: E u = f, Cqᵀu ≥ bq, λ ≥ 0, λ (Cqᵀu − bq) = 0 and
    stationarity H u + g − Cq λ = Eᵀ μ (μ by least squares), relative to the terms' sizes."""
    r = H @ u + g - Cq @ lam
    mu = np.linalg.lstsq(E.T, r, rcond=None)[0]
    s = Cq.T @ u - bq
    scale = 1.0 + np.abs(H @ u).max() + np.abs(g).max() + np.abs(Cq @ lam).max(initial=0.0)
    return max(np.abs(r - E.T @ mu).max() / scale, np.abs(E @ u - f).max() / (1.0 + np.abs(f).max()),
               -s.min(initial=0.0) / (1.0 + np.abs(bq).max()), -lam.min(initial=0.0),
               np.abs(lam * s).max(initial=0.0) / scale)


@pytest.mark.parametrize("rank_deficient, zero_columns", [(False, False), (True, False), (False, True)])
def test_solve_qp_with_equalities_matches_quadprog(rank_deficient: bool, zero_columns: bool) -> None:
    """1,500 random QPs with m equality rows (rank r ≤ m; quadprog is given r independent rows of the same
    equalities, from numpy's SVD): the status agrees (infeasible ones included), u agrees, the full KKT
    conditions hold. ``zero_columns``: E zero on some variables (as the feet rows on the upper body: part of
    ker E is unit vectors, the reflections leave those rows alone)."""
    rng = np.random.default_rng(21 + rank_deficient + 2 * zero_columns)
    counts = {SOLVED: 0, INFEASIBLE: 0}
    worst = 0.0
    for trial in range(1500):
        n, k = int(rng.integers(2, 14)), int(rng.integers(1, 30))
        H, g, Cq, bq = _random_qp(rng, n, k)
        m = int(rng.integers(1, n))
        r = int(rng.integers(1, m + 1)) if rank_deficient else m
        E = rng.normal(size=(m, r)) @ rng.normal(size=(r, n))
        if zero_columns:
            E[:, rng.random(n) < 0.5] = 0.0
            r = np.linalg.matrix_rank(E)
            if r == 0:
                continue
        f = E @ rng.normal(size=n) * 0.1  # consistent
        if trial % 3 == 0:
            bq = np.minimum(bq, Cq.T @ np.linalg.pinv(E) @ f - 0.1)  # feasible at u = E⁺ f
        ws = QPWorkspace(n, k)
        status, it, kkt = solve_qp(H, g, Cq, bq, E, f, ws, 500)
        _, s, Vt = np.linalg.svd(E)
        rows = Vt[:r]  # an independent basis of E's row space, and the same equalities on it
        rhs = rows @ np.linalg.pinv(E) @ f
        try:
            ref = quadprog.solve_qp(H, -g, np.hstack([rows.T, Cq]), np.concatenate([rhs, bq]), r)[0]
        except ValueError:
            ref = None
        if ref is None:
            assert status == INFEASIBLE, f"trial {trial}: quadprog says infeasible, solve_qp says {status}"
            counts[INFEASIBLE] += 1
            continue
        assert status == SOLVED and it <= 500 and kkt <= 1e-8, f"trial {trial}: {status}, {it}, {kkt}"
        counts[SOLVED] += 1
        worst = max(worst, np.abs(ws.x - ref).max() / (1.0 + np.abs(ref).max()))
        assert _full_kkt(H, g, Cq, bq, E, f, ws.x, ws.lam) < 1e-8, f"trial {trial}"
    assert worst < 1e-6
    assert counts[SOLVED] > 500 and counts[INFEASIBLE] > 100


def test_solve_qp_with_inconsistent_equalities_takes_the_least_squares_solution() -> None:
    """Rank-deficient E with an f outside its range: u = u_p + Z w with u_p = E⁺ f, i.e. the QP on the equalities
    projected onto E's range (numpy SVD basis V_rᵀ u = V_rᵀ E⁺ f), solved by quadprog."""
    rng = np.random.default_rng(5)
    for trial in range(300):
        n, k = int(rng.integers(3, 14)), int(rng.integers(1, 20))
        H, g, Cq, bq = _random_qp(rng, n, k)
        m = int(rng.integers(2, n))
        r = int(rng.integers(1, m))
        E = rng.normal(size=(m, r)) @ rng.normal(size=(r, n))
        f = rng.normal(size=m)
        bq = np.minimum(bq, Cq.T @ np.linalg.pinv(E) @ f - 0.1)
        ws = QPWorkspace(n, k)
        status, _, kkt = solve_qp(H, g, Cq, bq, E, f, ws, 500)
        Vr = np.linalg.svd(E)[2][:r]
        ref = quadprog.solve_qp(H, -g, np.hstack([Vr.T, Cq]), np.concatenate([Vr @ np.linalg.pinv(E) @ f, bq]), r)[0]
        assert status == SOLVED and kkt <= 1e-8
        assert np.allclose(ws.x, ref, atol=1e-7 * (1.0 + np.abs(ref).max())), f"trial {trial}"


def test_solve_qp_when_the_equalities_fix_u() -> None:
    """Rank n equalities: u = E⁻¹ f; solved if every row holds there (no multipliers), else infeasible."""
    rng = np.random.default_rng(8)
    n, k = 6, 5
    H, g, Cq, _ = _random_qp(rng, n, k)
    E, f = rng.normal(size=(n + 2, n)), None
    u = rng.normal(size=n)
    f = E @ u
    ws = QPWorkspace(n, k)
    status, it, kkt = solve_qp(H, g, Cq, Cq.T @ u - 0.5, E, f, ws, 500)
    assert status == SOLVED and it == 0 and np.allclose(ws.x, u, atol=1e-12) and not ws.lam.any()
    bq = Cq.T @ u - 0.5
    bq[2] += 1.0  # row 2 violated at the only admissible u
    assert solve_qp(H, g, Cq, bq, E, f, ws, 500)[0] == INFEASIBLE


def test_solve_qp_without_equalities_is_the_plain_active_set() -> None:
    """E None or with no rows: the answer of quadprog on the rows alone."""
    rng = np.random.default_rng(9)
    for trial in range(200):
        n, k = int(rng.integers(2, 10)), int(rng.integers(1, 15))
        H, g, Cq, bq = _random_qp(rng, n, k)
        bq = -np.abs(bq)
        for E, f in ((None, None), (np.zeros((0, n)), np.zeros(0))):
            ws = QPWorkspace(n, k)
            status, _, kkt = solve_qp(H, g, Cq, bq, E, f, ws, 500)
            ref = quadprog.solve_qp(H, -g, Cq, bq, 0)[0]
            assert status == SOLVED and kkt <= 1e-8 and np.allclose(ws.x, ref, atol=1e-8 * (1 + np.abs(ref).max()))


def test_solve_qp_reports_the_iteration_cap_a_non_convex_cost_and_non_finite_rows() -> None:
    rng = np.random.default_rng(10)
    n, k = 8, 12
    H, g, Cq, bq = _random_qp(rng, n, k)
    E, f = rng.normal(size=(2, n)), rng.normal(size=2)
    ws = QPWorkspace(n, k)
    status, it, _ = solve_qp(H, g, Cq, np.abs(bq) + 1.0, E, f, ws, 500)
    assert status in (SOLVED, INFEASIBLE) and it >= 2
    status, it, kkt = solve_qp(H, g, Cq, np.abs(bq) + 1.0, E, f, ws, 1)  # the cap holds
    assert status == MAX_ITER and it == 2 and kkt == np.inf
    Z = np.linalg.svd(E)[2][2:].T
    Hneg = H - 2.0 * np.abs(np.linalg.eigvalsh(Z.T @ H @ Z)).max() * (Z @ Z.T)  # indefinite on ker E
    assert solve_qp(Hneg, g, Cq, bq, E, f, ws, 500)[0] == NOT_CONVEX
    E[1, 3] = np.inf
    with pytest.raises(NonFiniteError):
        solve_qp(H, g, Cq, bq, E, f, ws, 500)


def test_spd_inverse_against_numpy() -> None:
    """B = A⁻¹ (numpy.linalg.inv) on random SPD matrices in a larger buffer, exactly symmetric; an indefinite A
    is refused."""
    rng = np.random.default_rng(12)
    for trial in range(200):
        n = int(rng.integers(1, 30))
        X = rng.normal(size=(n, n))
        A = X @ X.T + rng.choice([1e-6, 1e-2, 1.0]) * np.eye(n)
        buf = np.full((n + 3, n + 3), np.nan)
        buf[:n, :n] = A
        L, B = np.zeros((n + 3, n + 3)), np.zeros((n + 3, n + 3))
        assert spd_inverse(buf, n, L, B)
        ref = np.linalg.inv(A)
        assert np.allclose(B[:n, :n], ref, atol=1e-11 * np.linalg.cond(A) * np.abs(ref).max())
        assert np.array_equal(B[:n, :n], B[:n, :n].T)
    A = np.diag([1.0, -1.0, 2.0])
    assert not spd_inverse(A, 3, np.zeros((3, 3)), np.zeros((3, 3)))


def test_row_activities_against_numpy() -> None:
    rng = np.random.default_rng(13)
    for n, k in ((1, 1), (5, 0), (34, 140), (7, 3)):
        Cq, bq, x = rng.normal(size=(n, k)), rng.normal(size=k), rng.normal(size=n)
        act, size = np.empty(k), np.empty(k)
        row_activities(Cq, bq, x, act, size)
        assert np.allclose(act, Cq.T @ x - bq, atol=1e-13)
        assert np.allclose(size, np.abs(bq) + np.abs(Cq * x[:, None]).sum(axis=0), atol=1e-13)


def test_reduced_kkt_residual_against_numpy() -> None:
    """The kernel's residual (reduced stationarity Zᵀ(H u + g − Cq λ) with u = u_p + Z w, primal, dual,
    complementarity, each over (1 + the size of its terms)) against the same formula written in numpy, at
    random (w, λ): a residual that is not zero is measured, not only the optimum's."""
    rng = np.random.default_rng(14)
    for trial in range(100):
        n, k, m = int(rng.integers(3, 12)), int(rng.integers(1, 12)), 2
        H, g, Cq, bq = _random_qp(rng, n, k)
        E, f = rng.normal(size=(m, n)), rng.normal(size=m)
        up, Z = equality_null_space(E, f)
        nz = Z.shape[1]
        w = rng.normal(size=nz)
        lam = np.where(rng.random(k) < 0.5, rng.normal(size=k), 0.0)
        u = up + Z @ w
        Hr, gr = Z.T @ H @ Z, Z.T @ (H @ up + g)
        s = Cq @ lam
        res = Hr @ w + gr - Z.T @ s
        size = np.abs(gr) + np.abs(Hr * w).sum(axis=1) + np.abs(Z.T * s).sum(axis=1)
        a = Cq.T @ u - bq
        sz = np.abs(bq) + np.abs(Cq * u[:, None]).sum(axis=0)
        ref = max((np.abs(res) / (1 + size)).max(), (-a / (1 + sz)).max(), (-lam).max(),
                  (np.abs(lam * a) / (1 + sz * (1 + np.abs(lam)))).max(), 0.0)
        act, sz_k = np.empty(k), np.empty(k)
        row_activities(Cq, bq, u, act, sz_k)  # (the rows at u, as the active set's last sweep leaves them)
        got = _reduced_kkt(np.ascontiguousarray(Hr), gr, w, nz, np.ascontiguousarray(Z.T), Cq, lam, np.empty(n),
                           act, sz_k)
        assert got == pytest.approx(ref, rel=1e-9, abs=1e-14)
