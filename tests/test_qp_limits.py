"""JetQP.solve with the joint limits formed in its compiled call (``limits=JointLimits.tables(model)``) against
independent references.

- the box it holds equals the numpy formulas (4.1) / (4.6) + the velocity rows of
  :meth:`JointLimits.velocity_box` / :meth:`JointLimits.acceleration_box` with :func:`merge_box` (user bounds,
  a_max, crossing sides), bit for bit; the effort rows equal |M q̈ + n| ≤ τ_max written out in closed form;
- its command equals quadprog's on the QP rebuilt in numpy ((3.1)/(3.3), (4.1)/(4.6) rows, that box, those rows),
  and satisfies every row; infeasible steps brake with the rows named, never NaN;
- wrong shapes are named (q, v, M, tables of another model, C given beside effort rows to form);
- a changed JointLimits field and an in-place change of a RowParameters array reach the next step.
"""

from __future__ import annotations

import numpy as np
import pytest
import quadprog

from wbcvfi.engine import JetQP, RowParameters
from wbcvfi.engine.limits import JointLimits, merge_box
from wbcvfi.errors import ShapeError
from wbcvfi.robots import load_robot


def _rows(rng: np.random.Generator, k: int) -> RowParameters:
    return RowParameters(rng.uniform(0.5, 2.0, k), rng.uniform(0.5, 2.0, k), rng.uniform(-0.1, 0.1, (3, k)),
                         rng.choice([-1.0, 1.0], k), np.ones(k, bool), [f"r{i}" for i in range(k)])


def _numpy_qp(jets: np.ndarray, m: int, rp: RowParameters, order: int, gains: tuple[float, float],
              lam: float) -> tuple:
    """H = 2(JᵀJ + λ²I), g = 2Jᵀr with r = ζ + η e (3.1) or d̈₀ + k_d ḋ + k_p e (3.3); the VFI rows
    σ J_d u ≥ −σ β with β = η d̃ + ḋ − ḋ_s (4.1) or η_d (ḋ − ḋ_s) + d̈₀ − d̈_s + η_p d̃ (4.6)."""
    J, e = jets[:m, 3:], jets[:m, 0]
    n = J.shape[1]
    r = jets[:m, 1] + gains[0] * e if order == 1 else jets[:m, 2] + gains[1] * jets[:m, 1] + gains[0] * e
    H, g = 2.0 * (J.T @ J + lam**2 * np.eye(n)), 2.0 * J.T @ r
    row = jets[m:]
    dt = row[:, 0] - rp.ds[0]
    beta = (rp.gain1 * dt + row[:, 1] - rp.ds[1] if order == 1
            else rp.gain1 * (row[:, 1] - rp.ds[1]) + row[:, 2] - rp.ds[2] + rp.gain2 * dt)
    return H, g, rp.sign[:, None] * row[:, 3:], -rp.sign * beta


def _state(rng: np.random.Generator, model: object, past: bool) -> tuple[np.ndarray, np.ndarray]:
    lo_q = np.where(np.abs(model.lowerPositionLimit) < 1e10, model.lowerPositionLimit, -1.0)
    hi_q = np.where(np.abs(model.upperPositionLimit) < 1e10, model.upperPositionLimit, 1.0)
    q = rng.uniform(lo_q, hi_q) + (rng.normal(scale=0.3, size=model.nq) if past else 0.0)
    return q, rng.normal(scale=2.0, size=model.nv)


@pytest.mark.parametrize("order", [1, 2])
def test_formed_box_and_effort_rows_equal_the_numpy_formulas_and_the_command_quadprogs(order: int) -> None:
    model = load_robot("ur5").model
    n, m, k = model.nv, 2, 5
    rng = np.random.default_rng(20 + order)
    limits = JointLimits()
    tables = limits.tables(model)
    tmax = np.asarray(model.effortLimit, float)
    gains = (1.5, 0.0) if order == 1 else (20.0, 8.0)
    qp = JetQP(n, order=order, task_gains=gains, damping=0.1, fallback=False)
    compared = crossed = 0
    for trial in range(80):
        q, v = _state(rng, model, past=trial % 3 == 0)
        a_max = (None, 3.0, 40.0)[trial % 3]
        lu = rng.normal(size=n) - 0.5 if trial % 4 == 0 else None
        hu = rng.normal(size=n) + 1.5 if trial % 6 == 0 else None
        jets = rng.normal(size=(m + k, 3 + n))
        rp = _rows(rng, k)
        jets[m:, 0] = rp.sign * (np.abs(jets[m:, 0]) + 0.5)  # rows inside their safe sets, moving away: u = 0 holds
        jets[m:, 1:3] = rp.sign[:, None] * np.abs(jets[m:, 1:3])
        M = rng.normal(size=(n, n))
        M = M @ M.T + n * np.eye(n)
        nle = rng.normal(scale=5.0, size=n)
        torque = order == 2
        x = qp.solve(jets, m, np.zeros(m), rp, lower=lu, upper=hu, limits=tables, q=q,
                     v=v if order == 2 else None, a_max=a_max, M=M if torque else None, nle=nle if torque else None)
        assert np.all(np.isfinite(x))
        lo, hi, C, c, names = qp.last_bounds
        box = limits.velocity_box(model, q) if order == 1 else limits.acceleration_box(model, q, v)
        ref_lo, ref_hi = merge_box(lu, hu, box[0], box[1], a_max)
        np.testing.assert_array_equal(lo, ref_lo)
        np.testing.assert_array_equal(hi, ref_hi)
        crossed += int(np.any(box[0] > box[1]) or (lu is not None and np.any(lu > box[1])))  # (midpoint branch)
        if torque:  # M_i q̈ + n_i ≤ τ_max,i and −(M_i q̈ + n_i) ≤ τ_max,i for every coordinate with a limit
            idx = np.flatnonzero(np.isfinite(tmax) & (tmax > 0) & (tmax < 1e10))
            np.testing.assert_array_equal(C, np.vstack([M[idx], -M[idx]]))
            np.testing.assert_array_equal(c, np.concatenate([tmax[idx] - nle[idx], tmax[idx] + nle[idx]]))
            assert names == [f"effort_upper:{i}" for i in idx] + [f"effort_lower:{i}" for i in idx]
        else:
            assert C is None
        if qp.last_backend != "active_set":
            assert qp.last_braking and np.all(x >= lo - 1e-9) and np.all(x <= hi + 1e-9)
            continue
        H, g, N, b = _numpy_qp(jets, m, rp, order, gains, 0.1)
        fin_lo, fin_hi = np.isfinite(ref_lo), np.isfinite(ref_hi)
        A = np.vstack([N, np.eye(n)[fin_lo], -np.eye(n)[fin_hi]] + ([-C] if torque else []))
        bb = np.concatenate([b, ref_lo[fin_lo], -ref_hi[fin_hi]] + ([-c] if torque else []))
        try:
            ref = quadprog.solve_qp(H, -g, A.T, bb, 0)[0]
        except ValueError:  # quadprog: infeasible where the active set found an answer within its tolerance
            continue
        assert np.allclose(x, ref, atol=1e-7 * (1 + np.abs(ref).max()))
        assert np.all(A @ x - bb >= -1e-8 * (1 + np.abs(bb)))
        compared += 1
    assert compared > 40 and crossed > 0  # (the others: infeasible steps, braking within the box)


def test_infeasible_formed_box_brakes_with_the_rows_named() -> None:
    """A row asking for more than the joint-limit box allows: the step brakes (u → the braking command within
    the box), names the row, and returns a finite command inside the box."""
    model = load_robot("ur5").model
    n, m = model.nv, 1
    rng = np.random.default_rng(5)
    q, v = _state(rng, model, past=False)
    tables = JointLimits().tables(model)
    jets = np.zeros((m + 1, 3 + n))
    jets[0, 3:] = rng.normal(size=n)
    jets[1, 0], jets[1, 3] = -50.0, 1.0  # d̃ = −50: u_0 ≥ 50 η, far past the velocity limit
    rp = RowParameters(np.ones(1), np.ones(1), np.zeros((3, 1)), np.ones(1), np.ones(1, bool), ["wall"])
    qp = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.1, fallback=False)
    x = qp.solve(jets, m, np.zeros(m), rp, limits=tables, q=q)
    lo, hi = qp.last_bounds[:2]
    assert qp.last_braking and "wall" in qp.last_relaxed and np.all(np.isfinite(x))
    assert np.all(x >= lo - 1e-9) and np.all(x <= hi + 1e-9) and x[0] == pytest.approx(hi[0], abs=1e-7)


def _ur5_problem(seed: int) -> tuple:
    """(model, n, m, q, v, tables, jets, rows) of a UR5 step: one task row, two VFI rows, random state."""
    model = load_robot("ur5").model
    n, m, k = model.nv, 1, 2
    rng = np.random.default_rng(seed)
    q, v = _state(rng, model, past=False)
    jets, rp = rng.normal(size=(m + k, 3 + n)), _rows(rng, k)
    return model, n, m, q, v, JointLimits().tables(model), jets, rp


def test_wrong_shapes_are_named() -> None:
    model, n, m, q, v, tables, jets, rp = _ur5_problem(1)
    M = np.eye(n)
    qp = JetQP(n, order=2, task_gains=(10.0, 5.0), damping=0.1)
    with pytest.raises(ShapeError, match="q must be"):
        qp.solve(jets, m, np.zeros(m), rp, limits=tables, q=q[:2], v=v)
    with pytest.raises(ShapeError, match="v must"):
        qp.solve(jets, m, np.zeros(m), rp, limits=tables, q=q, v=v[:3])
    with pytest.raises(ShapeError, match="M must"):
        qp.solve(jets, m, np.zeros(m), rp, limits=tables, q=q, v=v, M=M[:3], nle=np.zeros(n))
    with pytest.raises(ShapeError, match="give one of them"):
        qp.solve(jets, m, np.zeros(m), rp, limits=tables, q=q, v=v, M=M, nle=np.zeros(n), C=np.ones((1, n)),
                 c=np.ones(1))
    other = JointLimits().tables(load_robot("talos_upper_body").model)
    with pytest.raises(ShapeError, match="limit tables"):
        qp.solve(jets, m, np.zeros(m), rp, limits=other, q=q, v=v)
    x = qp.solve(jets, m, np.zeros(m), rp, limits=tables, q=q, v=v, M=M, nle=np.zeros(n))  # and the next step
    assert np.all(np.isfinite(x))


def test_changed_limits_and_row_parameters_reach_the_next_step() -> None:
    model = load_robot("ur5").model
    n, m, k = model.nv, 1, 3
    rng = np.random.default_rng(9)
    q, _ = _state(rng, model, past=False)
    limits = JointLimits(velocity=False)
    jets, rp = rng.normal(size=(m + k, 3 + n)), _rows(rng, k)
    qp = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.1)
    qp.solve(jets, m, np.zeros(m), rp, limits=limits.tables(model), q=q)
    np.testing.assert_array_equal(qp.last_bounds[0], 5.0 * (model.lowerPositionLimit - q))
    limits.gain = 2.0
    qp.solve(jets, m, np.zeros(m), rp, limits=limits.tables(model), q=q)
    np.testing.assert_array_equal(qp.last_bounds[0], 2.0 * (model.lowerPositionLimit - q))
    # in place (the packed block's views) and replaced: both reach the QP as a freshly built RowParameters does
    for change in ("in place", "replaced"):
        if change == "in place":
            rp.gain1 *= 3.0
        else:
            rp.sign = -rp.sign
        fresh = RowParameters(rp.gain1.copy(), rp.gain2.copy(), rp.ds.copy(), rp.sign.copy(), rp.safety, rp.names)
        x = qp.solve(jets, m, np.zeros(m), rp)
        ref = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.1).solve(jets, m, np.zeros(m), fresh)
        assert np.array_equal(x, ref)


def test_last_box_given_back_as_the_users_bounds() -> None:
    """The box of the last step passed back as the user's bounds (views of the QP's workspace) gives the answer
    of a copy of it (the kernel writes the new box while it reads the user's)."""
    model, n, m, q, v, tables, jets, rp = _ur5_problem(3)
    a, b = (JetQP(n, order=2, task_gains=(10.0, 5.0), damping=0.1) for _ in range(2))
    for qp in (a, b):
        qp.solve(jets, m, np.zeros(m), rp, limits=tables, q=q, v=v)
    q2, v2 = q, v + 0.5  # the new box 6 lower than the last (η_d = 12): the last one binds on both sides
    lo, hi = a.last_bounds[:2]
    lo_last, hi_last = lo.copy(), hi.copy()
    xa = a.solve(jets, m, np.zeros(m), rp, lower=lo, upper=hi, limits=tables, q=q2, v=v2)
    xb = b.solve(jets, m, np.zeros(m), rp, lower=lo.copy(), upper=hi.copy(), limits=tables, q=q2, v=v2)
    assert np.array_equal(xa, xb) and np.array_equal(a.last_bounds[0], b.last_bounds[0])
    ref = merge_box(lo_last, hi_last, *JointLimits().acceleration_box(model, q2, v2))
    assert np.array_equal(a.last_bounds[0], ref[0]) and np.array_equal(a.last_bounds[1], ref[1])


def test_the_step_layout_follows_row_counts_limits_gains_and_iteration_limit() -> None:
    """JetQP packs its per-layout constants (gains, λ², the limit tables, the row and multiplier capacity,
    max_iter) into one float and one integer array, rebuilt only when one of them changes: a stepped QP whose
    layout grows, whose limits change or go away, whose gains are written in place (as ``Controller.eta`` does)
    or replaced, whose λ² and max_iter are set, gives at every step the command of a JetQP built afresh with
    those settings (bit for bit), the numpy H, g of (3.1) and the numpy box (4.1) of those limits. (Without the
    warm start, which carries the last step's active rows: tests/test_s12b_qp_sweeps.py compares that one.)"""
    model = load_robot("ur5").model
    n, m = model.nv, 2
    rng = np.random.default_rng(31)
    limits = JointLimits()
    qp = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.1, warm_start=False)
    gains, lam, max_iter, tables = [1.0, 0.0], 0.1, 500, limits.tables(model)
    for step, (k, change, rows_C) in enumerate([(2, None, 0), (6, None, 0), (3, "eta in place", 0), (3, "lam2", 0),
                                                 (4, "gains replaced", 0), (3, "limits", 0), (6, "no limits", 4),
                                                 (7, "no limits", 5), (1, "limits", 2), (4, "max_iter", 0)]):
        if change == "eta in place":
            qp.task_gains[0] = gains[0] = 2.5  # (Controller.eta's write)
        elif change == "lam2":
            lam = 0.3
            qp.lam2 = lam**2
        elif change == "gains replaced":
            gains = [0.6, 0.0]
            qp.task_gains = np.array(gains)
        elif change == "limits":
            limits.gain = 2.0 + step
            tables = limits.tables(model)
        elif change == "no limits":
            tables = None
        elif change == "max_iter":
            max_iter = qp.max_iter = 1
        q, _ = _state(rng, model, past=False)
        jets, rp = rng.normal(size=(m + k, 3 + n)), _rows(rng, k)
        C, c = (rng.normal(size=(rows_C, n)), rng.uniform(1.0, 2.0, rows_C)) if rows_C else (None, None)
        q_arg = None if tables is None else q
        before = qp.fallback_count
        x = qp.solve(jets, m, np.zeros(m), rp, C=C, c=c, limits=tables, q=q_arg)
        fresh = JetQP(n, order=1, task_gains=tuple(gains), damping=lam, max_iter=max_iter)
        ref = fresh.solve(jets, m, np.zeros(m), rp, C=C, c=c, limits=tables, q=q_arg)
        assert np.array_equal(x, ref), (step, change)
        assert (qp.last_backend, qp.last_braking, qp.last_iterations) == (fresh.last_backend, fresh.last_braking,
                                                                          fresh.last_iterations), (step, change)
        assert qp.fallback_count - before == fresh.fallback_count, (step, change)
        H, g, _, _ = _numpy_qp(jets, m, rp, 1, gains, lam)
        assert np.allclose(qp.H, H, rtol=1e-13, atol=1e-13) and np.allclose(qp.g, g, rtol=1e-13, atol=1e-13)
        lo, hi, C_held = qp.last_bounds[:3]
        if tables is None:
            assert lo is None and hi is None and np.array_equal(C_held, C)
        else:
            box = limits.velocity_box(model, q)
            np.testing.assert_array_equal(lo, box[0])
            np.testing.assert_array_equal(hi, box[1])
    assert fresh.fallback_count == 1  # (max_iter = 1: the last step fell back, on the stepped QP too)
