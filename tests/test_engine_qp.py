"""JetQP's one-call step path (engine/qp_kernel.py ``step_kernel``) against independent references.

- the multipliers of switched-off rows are 0 and the live rows' multipliers satisfy stationarity
  H u + g = Σ λ_i σ_i J_i (+ box multipliers) with H, g rebuilt in numpy from (3.1), and quadprog's command;
- every failure of the fused kernel is reported as before: NaN jets name the row, a crossed box names the
  variables, a non-finite bound raises, a wrong ``off``/parameter shape raises (never an out-of-bounds read);
- ``solve=False`` assembles without checking the bounds (``problem`` gives the rows quadprog solves).
"""

from __future__ import annotations

import numpy as np
import pytest
import quadprog

from wbcvfi.engine import JetQP, RowParameters
from wbcvfi.errors import NonFiniteError, ShapeError


def _scene(rng: np.random.Generator, n: int, m: int, k: int) -> tuple[np.ndarray, RowParameters]:
    jets = rng.normal(size=(m + k, 3 + n))
    rp = RowParameters(rng.uniform(0.5, 2.0, k), np.zeros(k), np.zeros((3, k)), rng.choice([-1.0, 1.0], k),
                       np.ones(k, bool), [f"r{i}" for i in range(k)])
    return jets, rp


def _numpy_qp(jets: np.ndarray, m: int, rp: RowParameters, eta: float, lam: float) -> tuple:
    """(3.1) and (4.1) in numpy: H = 2(JᵀJ + λ²I), g = 2Jᵀ(ζ + η e); rows σ J_d u ≥ −σ (η_i d̃ + ζ_i)."""
    J, e, zeta = jets[:m, 3:], jets[:m, 0], jets[:m, 1]
    n = J.shape[1]
    H = 2.0 * (J.T @ J + lam**2 * np.eye(n))
    g = 2.0 * J.T @ (zeta + eta * e)
    N = rp.sign[:, None] * jets[m:, 3:]  # row normals (k, n)
    b = -rp.sign * (rp.gain1 * (jets[m:, 0] - rp.ds[0]) + jets[m:, 1] - rp.ds[1])
    return H, g, N, b


def test_multipliers_of_live_and_switched_off_rows_against_numpy_kkt_and_quadprog() -> None:
    rng = np.random.default_rng(11)
    n, m, k = 6, 3, 8
    checked = 0
    for trial in range(120):
        jets, rp = _scene(rng, n, m, k)
        off = rng.random(k) < 0.3
        qp = JetQP(n, order=1, task_gains=(0.7, 0.0), damping=0.05, fallback=False)
        x = qp.solve(jets, m, np.zeros(m), rp, off=off)
        assert np.all(np.isfinite(x))
        if qp.last_backend != "active_set":
            continue
        H, g, N, b = _numpy_qp(jets, m, rp, 0.7, 0.05)
        live = ~off
        lam = qp.last_multipliers
        assert lam.shape == (k,) and np.all(lam[off] == 0.0) and np.all(lam >= 0.0)
        assert np.allclose(H @ x + g, N[live].T @ lam[live], atol=1e-8 * (1 + np.abs(g).max()))
        ref = quadprog.solve_qp(H, -g, N[live].T, b[live], 0)[0]
        assert np.allclose(x, ref, atol=1e-7 * (1 + np.abs(ref).max()))
        assert np.all(N[live] @ x - b[live] >= -1e-9)
        checked += 1
    assert checked > 80


def test_all_false_off_equals_no_off() -> None:
    """An ``off`` with nothing switched off gives the same answer as no ``off`` (and quadprog's)."""
    rng = np.random.default_rng(2)
    n, m, k = 5, 2, 6
    for _ in range(40):
        jets, rp = _scene(rng, n, m, k)
        lo, hi = -rng.uniform(0.5, 2, n), rng.uniform(0.5, 2, n)
        a = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.1)
        b = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.1)
        xa = a.solve(jets, m, np.zeros(m), rp, lower=lo, upper=hi)
        xb = b.solve(jets, m, np.zeros(m), rp, lower=lo, upper=hi, off=np.zeros(k, bool))
        assert np.array_equal(xa, xb) and np.array_equal(a.last_multipliers, b.last_multipliers)
        if a.last_backend == "active_set":
            H, g, N, bb = _numpy_qp(jets, m, rp, 1.0, 0.1)
            Cm = np.vstack([N, np.eye(n), -np.eye(n)])
            ref = quadprog.solve_qp(H, -g, Cm.T, np.concatenate([bb, lo, -hi]), 0)[0]
            assert np.allclose(xa, ref, atol=1e-7 * (1 + np.abs(ref).max()))


def test_failures_are_named_and_shapes_checked() -> None:
    rng = np.random.default_rng(4)
    n, m, k = 4, 2, 3
    jets, rp = _scene(rng, n, m, k)
    qp = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.1)
    bad = jets.copy()
    bad[m + 1, 4] = np.nan
    with pytest.raises(NonFiniteError, match="r1"):
        qp.solve(bad, m, np.zeros(m), rp)
    off = np.array([False, True, False])
    qp.solve(bad, m, np.zeros(m), rp, off=off)  # a switched-off row is not read
    assert qp.last_multipliers[1] == 0.0
    lo, hi = -np.ones(n), np.ones(n)
    lo[2] = 2.0
    with pytest.raises(ShapeError, match=r"\[2\]"):
        qp.solve(jets, m, np.zeros(m), rp, lower=lo, upper=hi)
    with pytest.raises(NonFiniteError, match="row bound"):
        qp.solve(jets, m, np.zeros(m), rp, C=np.ones((1, n)), c=np.array([np.nan]), c_names=["c"])
    qp.solve(jets, m, np.zeros(m), rp, C=np.ones((1, n)), c=np.array([np.nan]), c_names=["c"], solve=False)
    with pytest.raises(ShapeError, match="off"):
        qp.solve(jets, m, np.zeros(m), rp, off=np.zeros(k + 1, bool))
    with pytest.raises(ShapeError, match="lower"):
        qp.solve(jets, m, np.zeros(m), rp, lower=-np.ones(n + 1))
    with pytest.raises(ShapeError, match="off"):
        qp.solve(jets, m, np.zeros(m), rp, off=np.zeros((k, 1), bool))
    with pytest.raises(ShapeError, match="general rows"):
        qp.solve(jets, m, np.zeros(m), rp, C=np.ones((2, n)), c=np.zeros(1), c_names=["a", "b"])
    with pytest.raises(ShapeError, match="general rows"):
        qp.solve(jets, m, np.zeros(m), rp, C=np.ones(n), c=np.zeros(1), c_names=["a"])
    with pytest.raises(ShapeError, match="jets"):
        qp.solve(jets[:, :-1], m, np.zeros(m), rp)
    short = RowParameters(rp.gain1[:2], rp.gain2, rp.ds, rp.sign, rp.safety, rp.names)
    with pytest.raises(ShapeError, match="row parameters"):
        qp.solve(jets, m, np.zeros(m), short)
    flat = RowParameters(rp.gain1[:, None], rp.gain2, rp.ds, rp.sign, rp.safety, rp.names)
    with pytest.raises(ShapeError, match="row parameters"):
        qp.solve(jets, m, np.zeros(m), flat)
    x = qp.solve(jets, m, np.zeros(m), rp)  # and the next well-shaped step is solved
    assert np.all(np.isfinite(x))


def test_assembled_problem_is_the_numpy_qp() -> None:
    """``solve=False`` then ``problem()``: H, g and the live rows equal (3.1)/(4.1) built in numpy."""
    rng = np.random.default_rng(8)
    n, m, k = 5, 3, 7
    jets, rp = _scene(rng, n, m, k)
    off = np.zeros(k, bool)
    off[[1, 4]] = True
    qp = JetQP(n, order=1, task_gains=(0.5, 0.0), damping=0.2)
    assert qp.solve(jets, m, np.zeros(m), rp, off=off, solve=False) is None
    p = qp.problem()
    H, g, N, b = _numpy_qp(jets, m, rp, 0.5, 0.2)
    assert np.allclose(p.H, H, atol=1e-12) and np.allclose(p.g, g, atol=1e-12)
    live = ~off
    assert np.allclose(p.C[live], -N[live], atol=1e-12) and np.allclose(p.u[live], -b[live], atol=1e-12)
    assert np.all(p.C[off] == 0.0) and np.all(p.u[off] == np.inf)


def test_warm_braking_leaves_the_results_and_the_next_braking_answer_unchanged() -> None:
    """``warm_braking`` (called by ``Controller.warm_up``) runs the braking path once and restores every counter
    and ``last_*`` result; a later braking step gives the answer of a JetQP that was never warmed, bit for bit,
    and that answer minimises ||u − u_b||² plus the rows' weighted violations (checked against quadprog on the
    same slack QP)."""
    rng = np.random.default_rng(7)
    n, m, k = 5, 2, 6
    jets, rp = _scene(rng, n, m, k)
    qp_a = JetQP(n, order=1, task_gains=(0.7, 0.0), damping=0.05, fallback=False)
    qp_b = JetQP(n, order=1, task_gains=(0.7, 0.0), damping=0.05, fallback=False)
    for qp in (qp_a, qp_b):
        qp.solve(jets, m, np.zeros(m), rp)
    before = (qp_a.braking_count, qp_a.last_braking, dict(qp_a.last_relaxed), qp_a.last_backend,
              qp_a.last_iterations, qp_a.last_kkt)
    qp_a.warm_braking()
    assert (qp_a.braking_count, qp_a.last_braking, dict(qp_a.last_relaxed), qp_a.last_backend,
            qp_a.last_iterations, qp_a.last_kkt) == before
    # two contradicting rows on u_0 (u_0 >= 1 and -u_0 >= 1): infeasible, so the step brakes
    bad = np.zeros((2, 3 + n))
    bad[:, 3] = [1.0, -1.0]
    jets2 = np.vstack([jets[:m], bad])
    rp2 = RowParameters(np.ones(2), np.zeros(2), np.array([[1.0, 1.0], [0.0, 0.0], [0.0, 0.0]]), np.ones(2),
                        np.ones(2, bool), ["a", "b"])
    xa = qp_a.solve(jets2, m, np.zeros(m), rp2)
    xb = qp_b.solve(jets2, m, np.zeros(m), rp2)
    assert qp_a.last_braking and qp_b.last_braking and qp_a.braking_count == qp_b.braking_count == 1
    assert np.array_equal(xa, xb) and qp_a.last_relaxed == qp_b.last_relaxed
    assert set(qp_a.last_relaxed) <= {"a", "b"} and qp_a.last_relaxed
    # the braking QP (u_b = 0 at first order): min ||u||² + Σ w s + ½ Σ s², rows u_0 + s_a >= 1, -u_0 + s_b >= 1
    w = 1e4
    Hs = np.diag([2.0] * n + [1.0, 1.0]) + 1e-12 * np.eye(n + 2)
    gs = np.concatenate([np.zeros(n), [w, w]])
    A = np.zeros((n + 2, 4))
    A[0, 0], A[n, 0] = 1.0, 1.0
    A[0, 1], A[n + 1, 1] = -1.0, 1.0
    A[n, 2], A[n + 1, 3] = 1.0, 1.0
    ref = quadprog.solve_qp(Hs, -gs, A, np.array([1.0, 1.0, 0.0, 0.0]), 0)[0]
    assert np.allclose(xa, ref[:n], atol=1e-7)


def test_no_non_finite_command_leaves_any_path() -> None:
    """The command check lives in JetQP (the controller no longer tests u·u): a solved x whose uᵀu overflows
    raises in the compiled call (X_NOT_FINITE), and a relaxed, braking or fallback answer with NaN raises too.

    Reference (closed form): no rows, J = I, λ = 0.1, e = (1e200, 0): x = −ηe / (1 + λ²) ≈ −9.9e199, finite,
    with xᵀx ≈ 1e400 (inf), the overflow the former ``float(u @ u)`` check refused."""
    n, m = 2, 2
    jets = np.zeros((m, 3 + n))
    jets[:, 3:] = np.eye(n)
    jets[0, 0] = 1e200
    none = RowParameters(np.zeros(0), np.zeros(0), np.zeros((3, 0)), np.zeros(0), np.zeros(0, bool), [])
    qp = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.1)
    with pytest.raises(NonFiniteError, match="non-finite command"):
        qp.solve(jets, m, np.zeros(m), none)
    jets[0, 0] = 1e100  # x ≈ −9.9e99: xᵀx ≈ 1e200 is finite, and the answer is the closed form's
    x = qp.solve(jets, m, np.zeros(m), none)
    assert qp.last_backend == "active_set" and np.allclose(x, [-1e100 / 1.01, 0.0], rtol=1e-12, atol=0.0)
    # the Python paths: a failed KKT check goes to the fallback, an infeasible step to braking
    rng = np.random.default_rng(3)
    jets2, rp = _scene(rng, 4, 2, 3)
    nan = np.full(4, np.nan)
    fb = JetQP(4, order=1, task_gains=(1.0, 0.0), damping=0.1)
    fb.kkt_tol = -1.0  # (no KKT residual passes: every step falls back)
    assert np.all(np.isfinite(fb.solve(jets2, 2, np.zeros(2), rp))) and fb.fallback_count == 1
    fb._fallback = lambda: nan  # type: ignore[method-assign]
    with pytest.raises(NonFiniteError, match="non-finite command"):
        fb.solve(jets2, 2, np.zeros(2), rp)
    bad = np.zeros((2, 3 + 4))
    bad[:, 3] = [1.0, -1.0]  # u_0 >= 1 and -u_0 >= 1: infeasible
    rp2 = RowParameters(np.ones(2), np.zeros(2), np.array([[1.0, 1.0], [0.0, 0.0], [0.0, 0.0]]), np.ones(2),
                        np.ones(2, bool), ["a", "b"])
    br = JetQP(4, order=1, task_gains=(1.0, 0.0), damping=0.1)
    br._relaxed = lambda *a: nan  # type: ignore[method-assign]
    with pytest.raises(NonFiniteError, match="non-finite command"):
        br.solve(np.vstack([jets2[:2], bad]), 2, np.zeros(2), rp2)


def test_braking_command_given_as_gain_and_velocity() -> None:
    """``brake_at(k, v)`` (the controller's per-step call) brakes towards u_b = −k v, formed only when the step
    brakes: the answer is quadprog's on min ||u − u_b||² + Σ w s + ½ Σ s² with rows u_0 + s_a ≥ 1, −u_0 + s_b ≥ 1
    (w = 1e4, the safety rows' weight); ``brake = x`` then sets u_b directly again."""
    n, m, k_gain = 4, 2, 10.0
    rng = np.random.default_rng(5)
    jets, _ = _scene(rng, n, m, 0)
    bad = np.zeros((2, 3 + n))
    bad[:, 3] = [1.0, -1.0]
    rp = RowParameters(np.ones(2), np.zeros(2), np.array([[1.0, 1.0], [0.0, 0.0], [0.0, 0.0]]), np.ones(2),
                       np.ones(2, bool), ["a", "b"])
    v = np.array([0.03, -0.02, 0.05, 0.01])
    qp = JetQP(n, order=1, task_gains=(0.7, 0.0), damping=0.05, fallback=False)
    qp.brake_at(k_gain, v)
    assert np.array_equal(qp.brake, -k_gain * v)
    x = qp.solve(np.vstack([jets[:m], bad]), m, np.zeros(m), rp)
    assert qp.last_braking
    ub = -k_gain * v
    w = 1e4
    Hs = np.diag([2.0] * n + [1.0, 1.0]) + 1e-12 * np.eye(n + 2)
    gs = np.concatenate([-2.0 * ub, [w, w]])
    A = np.zeros((n + 2, 4))
    A[0, 0], A[n, 0] = 1.0, 1.0
    A[0, 1], A[n + 1, 1] = -1.0, 1.0
    A[n, 2], A[n + 1, 3] = 1.0, 1.0
    ref = quadprog.solve_qp(Hs, -gs, A, np.array([1.0, 1.0, 0.0, 0.0]), 0)[0]
    assert np.allclose(x, ref[:n], atol=1e-7) and not np.allclose(x, 0.0, atol=1e-3)
    qp.brake = None
    assert qp.brake is None
