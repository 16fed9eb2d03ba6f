"""Session 16's glue around the control step, each checked against the calls or numpy functions it replaces:

- :meth:`CoalConstraint.rows_step <wbcvfi.engine.items.CoalConstraint.rows_step>` (the controller's one call per coal
  constraint) gives what ``jets``, ``qp_names``, ``off_rows`` and ``monitor_state`` give one by one, and its off rows
  are those of the numpy rule (:meth:`Constraint.off_rows <wbcvfi.engine.items.Constraint.off_rows>`: past d_safe +
  influence, or unused);
- the plant's finiteness test (``wbcvfi.sim.plant._finite``) decides as ``numpy.all(numpy.isfinite(x))``, overflowing
  squares included;
- the runner's task-error norm (``wbcvfi.runner.loop._norm``) is ``float(numpy.linalg.norm(e))`` bit for bit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wbcvfi.engine.items import CoalConstraint, Constraint
from wbcvfi.errors import NonFiniteError, ShapeError
from wbcvfi.runner.loop import _norm
from wbcvfi.sim.plant import _finite

from cases import first_phase

SOVFI = str(Path(__file__).resolve().parents[1] / "experiments" / "sovfi_dynamic_obstacle.yaml")


def test_rows_step_is_the_separate_calls_along_a_run():
    """Along 120 closed-loop SOVFI steps (the arm passes the ball: rows switch on and off), each coal constraint's
    rows_step at the step's state gives the jets of ``jets`` at that state, bit for bit, a fresh copy of their d, the
    names of ``qp_names``, the off rows of ``off_rows`` and of the numpy rule, and the state of ``monitor_state``."""
    cfg, scene, ctrl, mode, plant = first_phase(SOVFI, "sovfi")
    coal = [c for c in scene.constraints if isinstance(c, CoalConstraint)]
    assert len(coal) == 2
    dt, t = cfg["time"]["dt"], 0.0
    switched = 0
    for k in range(120):
        s = plant.state
        u = ctrl.step(s.q, s.v, t)
        if k % 4 == 0:
            for c in coal:
                jets, d, names, off, state = c.rows_step(ctrl.kin, t, s.v)
                again = c.jets(ctrl.kin, t, s.v)
                assert np.array_equal(jets, again, equal_nan=True)
                assert np.array_equal(d, jets[:, 0]) and d.base is None  # a copy, its own
                assert names == c.qp_names(jets.shape[0], None) == list(c.pairs.names)
                assert np.array_equal(off, c.off_rows(again[:, 0]))
                rule = Constraint.off_rows(c, again[:, 0])  # numpy: margin past influence, or unused
                assert np.array_equal(off, rule)
                ex = c.monitor_state()
                assert (state is None and ex is None) or np.array_equal(state, ex)
                switched += int(off.sum())
        plant.step(u)
        t += dt
    assert 0 < switched  # (far rows were switched off along the way)


@pytest.mark.parametrize("x", [
    np.zeros(0), np.zeros(6), np.arange(6.0), np.full(4, 1e200), np.array([1e160, -1e160]),
    np.array([np.nan, 1.0]), np.array([1.0, np.inf]), np.array([-np.inf]), np.array([1e200, np.nan]),
    np.array([np.finfo(float).max, np.finfo(float).max]), np.array([5e-324, -0.0])])
def test_plant_finiteness_is_numpy_isfinite_all(x):
    assert _finite(x) is bool(np.all(np.isfinite(x)))


def test_plant_still_refuses_non_finite_commands_and_keeps_huge_finite_ones():
    cfg, scene, ctrl, mode, plant = first_phase(SOVFI, "sovfi")
    n = plant.model.nv
    with pytest.raises(NonFiniteError, match="torque command contains NaN or inf"):
        plant.step(np.r_[np.nan, np.zeros(n - 1)])
    with pytest.raises(ShapeError):
        plant.step(np.zeros(n + 1))
    s = plant.step(np.full(n, 1e160))  # (τᵀτ and aᵀa overflow; every entry finite: a step, not an error)
    assert np.all(np.isfinite(s.a)) and np.abs(s.a).max() > 1e150 and not np.isfinite(s.a.dot(s.a))


@pytest.mark.parametrize("seed", range(5))
def test_task_error_norm_is_numpy_norm_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    for n in (0, 1, 3, 6, 17):
        e = rng.normal(size=n) * 10.0 ** rng.integers(-8, 8)
        assert _norm(e) == float(np.linalg.norm(e)) and type(_norm(e)) is float
    for e in (np.array([1e200, 1e200]), np.array([np.nan, 0.0]), np.array([np.inf]), np.arange(6.0)[::2],
              np.arange(4, dtype=np.float32), np.ones((2, 2))):
        a, b = _norm(e), float(np.linalg.norm(e))
        assert a == b or (np.isnan(a) and np.isnan(b))
