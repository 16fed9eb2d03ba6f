"""The KKT check of the compiled QP reads the active set's last sweep of the rows (session 12): that sweep must be
the rows' activities at the answer x, exactly (it is what :func:`~wbcvfi.control.compiled.kkt_residual` would
compute again). Checked here against a fresh :func:`~wbcvfi.control.active_set.row_activities` at the returned x
(bit for bit) and against numpy (to rounding), and the residual from the sweep against kkt_residual's own.
"""

from __future__ import annotations

import numpy as np

from wbcvfi.control.active_set import SOLVED, QPWorkspace, dense_qp_swept, row_activities
from wbcvfi.control.compiled import kkt_residual, kkt_residual_swept


def _random_qp(rng: np.random.Generator, n: int, k: int) -> tuple[np.ndarray, ...]:
    """A damped least-squares cost and k random rows Cqᵀu ≥ bq (about half of them active at the optimum)."""
    J = rng.normal(size=(int(rng.integers(1, n + 1)), n))
    H = 2.0 * (J.T @ J + rng.choice([1e-4, 1e-2, 1.0]) * np.eye(n))
    g = rng.normal(size=n) * rng.choice([0.01, 1.0, 10.0])
    return H, g, rng.normal(size=(n, k)), rng.normal(size=k) * rng.choice([0.1, 1.0])


def test_the_last_sweep_is_the_rows_at_the_answer() -> None:
    """500 random QPs: on SOLVED, act/size equal row_activities at the returned x exactly, act equals Cqᵀx − bq
    (numpy) to rounding, and the residual from the sweep is kkt_residual's (the same number)."""
    rng = np.random.default_rng(1212)
    solved = 0
    for _ in range(500):
        n, k = int(rng.integers(2, 16)), int(rng.integers(1, 40))
        H, g, Cq, bq = _random_qp(rng, n, k)
        ws = QPWorkspace(n, k)
        act, size = np.full(k, np.nan), np.full(k, np.nan)
        status, _ = dense_qp_swept(H, g, Cq, bq, ws.x, ws.lam, ws.work, 500, act, size)
        if status != SOLVED:
            continue
        solved += 1
        ref_a, ref_s = np.empty(k), np.empty(k)
        row_activities(Cq, bq, ws.x, ref_a, ref_s)
        assert np.array_equal(act, ref_a) and np.array_equal(size, ref_s)
        np.testing.assert_allclose(act, Cq.T @ ws.x - bq, rtol=0, atol=1e-9 * (1 + np.abs(size).max()))
        assert kkt_residual_swept(H, g, Cq, ws.x, ws.lam, act, size) == kkt_residual(H, g, Cq, bq, ws.x, ws.lam)
        assert kkt_residual(H, g, Cq, bq, ws.x, ws.lam) < 1e-9
    assert solved > 150  # (the others are infeasible)


def test_warm_start_from_the_last_answer_gives_the_same_answer() -> None:
    """One workspace reused over sequences of nearby QPs (the warm start: the last answer's active rows tried first)
    and over unrelated ones (its rows stale, or out of range when k shrinks), against a fresh workspace per QP
    (a cold start) and quadprog: the same status, x to 1e-9, and the KKT conditions to 1e-9."""
    import quadprog

    rng = np.random.default_rng(77)
    n = 9
    warm_ws = QPWorkspace(n, 60)
    pa = warm_ws.work[10 * n + 12]  # (the vector of the last answer's active rows + 1)
    used = 0
    for seq in range(60):
        k = int(rng.integers(1, 60))
        H, g, Cq, bq = _random_qp(rng, n, k)
        for step in range(6):  # a drifting problem: the active set mostly carries over
            g = g + 0.05 * rng.normal(size=n)
            bq = bq + 0.02 * rng.normal(size=k)
            used += pa[0] > 0
            cold = QPWorkspace(n, k)
            a, s = np.empty(k), np.empty(k)
            st_c, _ = dense_qp_swept(H, g, Cq, bq, cold.x, cold.lam, cold.work, 500, a, s)
            st_w, _ = dense_qp_swept(H, g, Cq, bq, warm_ws.x, warm_ws.lam[:k], warm_ws.work, 500, a, s)
            assert st_w == st_c
            try:
                ref = quadprog.solve_qp(H, -g, Cq, bq, 0)[0]
            except ValueError:
                ref = None
            if st_c != SOLVED:
                assert ref is None
                continue
            np.testing.assert_allclose(warm_ws.x, cold.x, rtol=0, atol=1e-9 * (1 + np.abs(cold.x).max()))
            np.testing.assert_allclose(warm_ws.x, ref, rtol=0, atol=1e-7 * (1 + np.abs(ref).max()))
            assert kkt_residual(H, g, Cq, bq, warm_ws.x, warm_ws.lam[:k]) < 1e-9
    assert used > 100  # (the warm list was there for most solves)


def test_jetqp_warm_start_against_a_fresh_jetqp_and_quadprog() -> None:
    """A stepped JetQP (warm start on, the default) on a drifting sequence of velocity QPs with joint limits (ur5):
    every step's command equals a fresh JetQP's (cold start) to 1e-10 and quadprog's on the same problem to 1e-7, with
    the same backend (no fallback); with warm_start=False the stepped JetQP's command is the fresh one bit for bit;
    the warm list is cleared when warm_start is switched off between steps."""
    import quadprog

    from wbcvfi.engine.limits import JointLimits
    from wbcvfi.engine.qp import JetQP, RowParameters
    from wbcvfi.robots import load_robot

    model = load_robot("ur5").model
    n, m, k = model.nv, 3, 12
    rng = np.random.default_rng(5)
    tables = JointLimits().tables(model)
    warm = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.05)
    cold = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.05, warm_start=False)
    jets = rng.normal(size=(m + k, 3 + n))
    jets[m:, 0] = rng.uniform(0.0, 0.3, k)  # (distances above d_safe: feasible, some rows active)
    q = 0.5 * (model.lowerPositionLimit + model.upperPositionLimit)
    rp = RowParameters(np.ones(k), np.zeros(k), np.zeros((3, k)), np.ones(k), np.ones(k, bool), [f"r{i}" for i in range(k)])
    active_seen = 0
    for step in range(40):
        jets[:, :2] += 0.02 * rng.normal(size=(m + k, 2))
        jets[:, 3:] += 0.01 * rng.normal(size=(m + k, n))
        q = q + 0.01 * rng.normal(size=n)
        if step == 30:
            warm.warm_start = False  # (from here on: cold, bit for bit)
        x = warm.solve(jets, m, np.zeros(m), rp, limits=tables, q=q)
        fresh = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.05)
        ref = fresh.solve(jets, m, np.zeros(m), rp, limits=tables, q=q)
        xc = cold.solve(jets, m, np.zeros(m), rp, limits=tables, q=q)
        assert np.array_equal(xc, ref)
        assert warm.last_backend == fresh.last_backend == "active_set"
        if step >= 30:
            assert np.array_equal(x, ref), step
        np.testing.assert_allclose(x, ref, rtol=0, atol=1e-10)
        p = warm.problem()
        lb, ub = p.lb, p.ub
        keep = np.isfinite(lb), np.isfinite(ub)
        Cq = np.hstack([-p.C.T, np.eye(n)[:, keep[0]], -np.eye(n)[:, keep[1]]])
        bq = np.concatenate([-p.u, lb[keep[0]], -ub[keep[1]]])
        xq = quadprog.solve_qp(p.H, -p.g, Cq, bq, 0)[0]
        np.testing.assert_allclose(x, xq, rtol=0, atol=1e-7)
        active_seen += int((warm.last_multipliers > 0).any())
    assert active_seen > 10  # (the VFI rows were active at many steps: the warm start had rows to try)
