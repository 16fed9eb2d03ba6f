"""The engine's coal step on its fast paths, against independent references:

- no pair queried (every pair beyond the broad phase's threshold): the fused call reads nothing through the
  bindings (``PairModel.read`` is not called) and gives the general path's jets bit for bit; the results view is
  still checked against the bindings at the first real query;
- :meth:`CoalConstraint.off_rows` (computed in the compiled call) against the numpy formula
  ``(margin(d) > influence) | unused()``, and a monitor built later (``monitor_from`` with the step's
  ``monitor_state``) against ``numpy.maximum(0, sign (d_safe − d))`` and the step's ``monitor(d, q)``.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.engine import CoalConstraint
from wbcvfi.engine.items import row_jets
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi import geometry as geo
from wbcvfi.vfi.obstacles import SinusoidalLinearObstacle


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def _approaching_ball():
    """A ball at x = 2.5 − t [m] (y = 0, z = 0.4): beyond any UR5 link until t ≈ 1.4 s."""
    return SinusoidalLinearObstacle([2.5, 0.0, 0.4], a=1.0, b=0.0, omega=0.0, axis=[1.0, 0.0, 0.0])


def _pairs(robot, environment, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", geo.PairExcludedWarning)
        return geo.CollisionPairs(robot, environment=environment, environment_pairs="all", **kw)


def test_no_pair_queried_reads_nothing_through_the_bindings(ur5, monkeypatch):
    """While the broad phase skips every pair, step_jets takes the fused path (no PairModel.read), with the general
    path's jets; the first step with a real query checks the results view (one read), the next ones use it. (The
    step's temporal bound off: the general path's sphere-only broad phase.)"""
    from wbcvfi.vfi.geometry_step import CoalStep

    monkeypatch.setattr(CoalStep, "temporal_bound", False)
    fast = _pairs(ur5, [geo.sphere("ball", 0.1, _approaching_ball())])
    slow = _pairs(ur5, [geo.sphere("ball", 0.1, _approaching_ball())])
    m = fast._model
    reads = []
    bindings = m.read

    def counted(*args, **kw):
        reads.append(args)
        return bindings(*args, **kw)

    m.read = counted
    kin = Kinematics(ur5.model)
    rng = np.random.default_rng(4)
    q = ur5.q0 + rng.uniform(-0.3, 0.3, ur5.nq)
    for t, near in ((0.0, False), (0.05, False), (0.1, False), (2.0, True), (2.02, True), (2.04, True)):
        v = rng.uniform(-1.0, 1.0, ur5.nv)
        for vv in (v, None):
            kin.update(q, vv, poses=False)
            got = fast.step_jets(kin, t, vv, 0.2, True, True)
            want = row_jets(*slow.terms_arrays(kin, t, vv is not None, 0.2, cut=True), vv, True)
            assert got is not None and got.tobytes() == want.tobytes()
            np.testing.assert_array_equal(fast.last_active, slow.last_active)
            np.testing.assert_array_equal(fast.last.d, slow.last.d)
            assert fast._step._active.any() == near  # (the broad phase's verdict: no pair queried before t = 2)
        assert len(reads) == (1 if near else 0)  # (the bindings only once: the view's check at the first query)
    assert m._raw_res_checked


def _coal_constraint(robot, environment, influence):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", geo.PairExcludedWarning)
        pairs = geo.CollisionPairs(robot, self_pairs="all", environment=environment, environment_pairs="all")
    return CoalConstraint("coal", pairs, d_safe=0.02, influence=influence)


def _spinning(t):
    return pin.SE3(pin.rpy.rpyToMatrix(0.2 * t, 0.1, 1.3 * t), np.array([0.45, -0.2, 0.35 + 0.05 * np.sin(2 * t)]))


@pytest.mark.parametrize("shape", ["translating", "pose_function"])
@pytest.mark.parametrize("influence", [0.1, None])
def test_off_rows_and_captured_monitors(ur5, shape, influence):
    """off_rows(d) equals (margin(d) > influence) | unused() of the same jets (the fused call, and the general path
    for a shape moving by a pose function); a monitor built after later steps from the step's rows and
    monitor_state equals monitor(d, q) of its step, with violation = numpy.maximum(0, sign (d_safe − d))."""
    ball = _approaching_ball() if shape == "translating" else _spinning
    c = _coal_constraint(ur5, [geo.sphere("ball", 0.12, ball)], influence)
    kin = Kinematics(ur5.model)
    rng = np.random.default_rng(9)
    captured, switched = [], 0
    for s in range(10):
        q, v = ur5.q0 + rng.uniform(-1.2, 1.2, ur5.nq), rng.uniform(-1.0, 1.0, ur5.nv)
        t = 1.4 + 0.1 * s
        kin.update(q, v, poses=False)
        jets = c.jets(kin, t, v)
        d = jets[:, 0]
        far = c.margin(d) > c.influence if c.influence is not None else np.zeros(len(d), bool)
        off = c.off_rows(d)
        np.testing.assert_array_equal(off, far | c.unused())
        switched += int((~off).sum())
        mon = c.monitor(d, q)
        k = c.k_pairs
        np.testing.assert_array_equal(mon.violation, np.maximum(0.0, c.sign * (c.d_safe - d[:k])))
        captured.append((d.copy(), q.copy(), c.monitor_state(), mon))
    assert (c.pairs._step is not None and c.pairs._step.off is not None) == (shape == "translating")
    assert switched > 0
    assert c.monitor_from_rows
    for d, q, state, mon in captured:
        got = c.monitor_from(d, q, state)
        assert got.names == mon.names and got.unit == mon.unit
        for f in ("value", "bound", "violation"):
            np.testing.assert_array_equal(getattr(got, f), getattr(mon, f))
        assert (got.exact is None) == (mon.exact is None)
        if mon.exact is not None:
            np.testing.assert_array_equal(got.exact, mon.exact)
