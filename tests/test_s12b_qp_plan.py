"""JetQP.solve_at's repeated-step path (session 12): a step like the last one reuses that step's decisions (the
kernel, its mode, an address table of the layout's arrays). Every change between steps must reach the QP: a stepped
JetQP (warm start off, so that the answers are comparable bit for bit) gives at every step the command, backend,
box and multipliers of a JetQP built afresh for that one step, whatever changed since the last step; the errors of a
bad step are those of a fresh JetQP.
"""

from __future__ import annotations

import numpy as np
import pytest

from wbcvfi.engine import JetQP, RowParameters
from wbcvfi.engine.limits import JointLimits
from wbcvfi.errors import NonFiniteError, ShapeError
from wbcvfi.robots import load_robot


def _rows(rng: np.random.Generator, k: int) -> RowParameters:
    return RowParameters(rng.uniform(0.5, 2.0, k), rng.uniform(0.5, 2.0, k), rng.uniform(-0.1, 0.1, (3, k)),
                         rng.choice([-1.0, 1.0], k), np.ones(k, bool), [f"r{i}" for i in range(k)])


@pytest.mark.parametrize("order", [1, 2])
def test_the_repeated_step_follows_every_change(order: int) -> None:
    model = load_robot("ur5").model
    n, m, k = model.nv, 2, 6
    rng = np.random.default_rng(40 + order)
    limits = JointLimits()
    tables = limits.tables(model)
    gains = (1.0, 0.0) if order == 1 else (4.0, 2.0)
    qp = JetQP(n, order=order, task_gains=gains, damping=0.1, warm_start=False)
    rp, target, a_max = _rows(rng, k), np.zeros(m), 3.0
    lo = hi = E = f = off = M = nle = None
    changes = [None, None, "rows", None, "gain replaced", "gain in place", "target", "target values", "a_max", None,
               "box", None, "no box", "E", None, "no E", "off", None, "no off", "no limits", None, "limits",
               "build", None]
    if order == 2:
        changes += ["effort", None, "no effort"]
    changes += ["max_iter", None]  # (the fallback's ProxQP from here: its answers depend on its own past calls)
    for step, change in enumerate(changes):
        if change == "rows":
            rp = _rows(rng, k)
        elif change == "gain replaced":
            rp.gain1 = rng.uniform(0.5, 2.0, k)
        elif change == "gain in place":
            rp.gain1[:] = 0.7
        elif change == "target":
            target = rng.normal(scale=0.01, size=m)
        elif change == "target values":
            target[:] = 0.02
        elif change == "a_max":
            a_max = 1.5
        elif change == "box":
            lo, hi = -rng.uniform(0.5, 1.0, n), rng.uniform(0.5, 1.0, n)
        elif change == "no box":
            lo = hi = None
        elif change == "E":
            E, f = rng.normal(size=(2, n)), rng.normal(scale=0.1, size=2)
        elif change == "no E":
            E = f = None
        elif change == "off":
            off = np.zeros(k, bool)
            off[1] = True
        elif change == "no off":
            off = None
        elif change == "no limits":
            tables = None
        elif change == "limits":
            tables = limits.tables(model)
        elif change == "max_iter":
            qp.max_iter = 1
        elif change == "effort":
            M, nle = np.eye(n) + 0.1 * np.ones((n, n)), rng.normal(size=n)
        elif change == "no effort":
            M = nle = None
        q, v = rng.uniform(-1.0, 1.0, model.nq), rng.normal(scale=0.5, size=n)
        vv = v if order == 2 else None
        if box_changes := (change == "box" and step % 2):
            lo, hi = lo.copy(), hi.copy()  # (new arrays, same values)
        jets = rng.normal(size=(m + k, 3 + n))
        args = (jets, m, target, rp, lo, hi, None, None, None, E, f, off)
        tail = (tables, q if tables is not None else None, vv, a_max if tables is not None else None, M, nle)
        if change == "build":
            assert qp.solve_at(*args, False, *tail) is None
        x = qp.solve_at(*args, True, *tail)
        fresh = JetQP(n, order=order, task_gains=gains, damping=0.1, max_iter=qp.max_iter)
        ref = fresh.solve_at(*args, True, *tail)
        if qp.last_backend == "active_set":
            assert np.array_equal(x, ref), (step, change, box_changes)
        else:
            np.testing.assert_allclose(x, ref, rtol=0, atol=1e-6, err_msg=f"{step} {change}")
        assert (qp.last_backend, qp.last_braking) == (fresh.last_backend, fresh.last_braking), (step, change)
        if qp.last_backend == "active_set":
            assert qp.last_iterations == fresh.last_iterations, (step, change)
        if qp.last_backend == "active_set":  # (a braking step keeps the multipliers it had: JetQP's convention)
            assert np.array_equal(qp.last_multipliers, fresh.last_multipliers), (step, change)
        for a, b in zip(qp.last_bounds, fresh.last_bounds):
            assert (a is None and b is None) or np.array_equal(a, b), (step, change)
        assert np.array_equal(qp.problem().H, fresh.problem().H)
        assert qp._plan is not None  # (the next step like this one takes the repeated path)


def test_a_bad_step_after_good_ones_raises_as_a_fresh_qp() -> None:
    """After steps that made the repeated path, a step with a NaN row, a wrong q, a wrong off or v, or jets of the
    wrong width raises the error a fresh JetQP raises (the same type and message)."""
    model = load_robot("ur5").model
    n, m, k = model.nv, 2, 4
    rng = np.random.default_rng(9)
    tables = JointLimits().tables(model)
    rp, target = _rows(rng, k), np.zeros(m)

    def step(qp: JetQP, jets: np.ndarray, q: object, off: object = None) -> np.ndarray | None:
        return qp.solve_at(jets, m, target, rp, None, None, None, None, None, None, None, off, True, tables, q, None,
                           None, None, None)

    q0 = rng.uniform(-1.0, 1.0, model.nq)
    good = rng.normal(size=(m + k, 3 + n))
    nan = good.copy()
    nan[m + 2, 4] = np.nan
    for bad_jets, bad_q, bad_off in [(nan, q0, None), (good, q0[None, :], None), (good, q0[:2], None),
                                     (good[:, :-1], q0, None), (good, q0, np.zeros(k + 1, bool)),
                                     (good, q0, np.zeros((k, 1), bool))]:
        qp = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.1)
        for _ in range(3):
            step(qp, good, q0)
        fresh = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.1)
        with pytest.raises((ShapeError, NonFiniteError)) as want:
            step(fresh, bad_jets, bad_q, bad_off)
        with pytest.raises(want.type, match=None) as got:
            step(qp, bad_jets, bad_q, bad_off)
        assert str(got.value) == str(want.value)
        assert np.array_equal(step(qp, good, q0), step(fresh, good, q0))  # (and the next good step is right)
