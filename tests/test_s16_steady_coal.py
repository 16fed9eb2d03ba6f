"""The coal step's steady path (:meth:`CoalStep.steady <wbcvfi.vfi.geometry_step.CoalStep.steady>`, taken by
:meth:`CoalConstraint.rows_step <wbcvfi.engine.items.CoalConstraint.rows_step>` once a :meth:`run` has met its
conditions) against the full :meth:`run` it skips the checks of: the same jets (bit for bit), off rows, names and
pairs' state (``last``, ``last_active``, ``last_exact``, ``last_failed``, contacts, features) on states where coal's
query fails (talos_upper_body's ``COAL_FAILS_Q``) and where it does not, across a change of settings; and the cases
where it must step aside (the other order than the last run's, another kinematics model's state, a change of d_safe)
go through ``run``; first and second order alike;
the §4.1 ball placed inside the step's compiled call as ``_move`` places it, and left to ``run`` where its state is
not finite."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from wbcvfi.engine import CoalConstraint
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi import geometry as geo
from wbcvfi.vfi.geometry_step import CoalStep

from cases import first_phase
from test_coal_compiled import COAL_FAILS_PAIR, COAL_FAILS_Q
from test_coal_step import _same_state

SOVFI = str(Path(__file__).resolve().parents[1] / "experiments" / "sovfi_dynamic_obstacle.yaml")
PAIRS = [COAL_FAILS_PAIR, ("base_link_0", "arm_left_5_link_0"), ("leg_left_1_link_0", "arm_left_5_link_0"),
         ("leg_left_2_link_0", "arm_left_6_link_0"), ("leg_left_2_link_0", "arm_left_7_link_0")]


def _constraint(robot):
    return CoalConstraint("self", geo.CollisionPairs(robot, self_pairs=PAIRS), d_safe=0.01, influence=0.05)


@pytest.fixture(scope="module")
def robot():
    return load_robot("talos_upper_body")


@pytest.mark.parametrize("second", [True, False], ids=["second_order", "first_order"])
def test_steady_path_is_run_bit_for_bit(robot, monkeypatch, second):
    fast, slow = _constraint(robot), _constraint(robot)
    kin_f, kin_s = Kinematics(robot.model), Kinematics(robot.model)
    used = [0]
    steady = CoalStep.steady

    def spy(self, kin, t, v):
        if self._pairs is slow.pairs:
            return None  # (the reference: every step through run)
        got = steady(self, kin, t, v)
        used[0] += got is not None
        return got

    monkeypatch.setattr(CoalStep, "steady", spy)
    rng = np.random.default_rng(7)
    q_fail = np.array(COAL_FAILS_Q)
    failed = 0
    for k in range(40):
        q = q_fail if k % 5 == 3 else q_fail + rng.normal(scale=0.15, size=robot.nq)
        v = rng.normal(scale=0.8, size=robot.nv) if second else None
        if k == 20:  # a change of settings: bound again through run, then steady again
            fast.d_safe = slow.d_safe = 0.02
        t = 0.01 * k
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", geo.CoalQueryWarning)
            a = fast.rows_step(kin_f.update(q, v), t, v)
            b = slow.rows_step(kin_s.update(q, v), t, v)
        assert a[0].tobytes() == b[0].tobytes()  # jets [d, ḋ, d̈₀, J]
        assert a[1].tobytes() == b[1].tobytes() and a[2] == b[2] and np.array_equal(a[3], b[3])
        assert (a[4] is None) == (b[4] is None) and (a[4] is None or np.array_equal(a[4], b[4]))
        np.testing.assert_array_equal(a[3], fast.off_rows(a[0][:, 0]))
        assert fast.pairs.last_failed == slow.pairs.last_failed
        failed += bool(fast.pairs.last_failed)
        _same_state(fast.pairs, slow.pairs)
    assert failed >= 6  # (coal's failed queries went through the steady path's failure branch)
    assert used[0] >= 35  # (steady after the first step and after the change of settings)


def test_steady_path_steps_aside(robot):
    c = _constraint(robot)
    kin = Kinematics(robot.model)
    q, v = np.array(COAL_FAILS_Q) + 0.1, np.full(robot.nv, 0.3)
    c.rows_step(kin.update(q, v), 0.0, v)
    step = c.pairs._step
    assert step._steady is not None and step.steady(kin, 0.0, v) is not None
    assert step.steady(kin, 0.0, None) is None  # (the other order: run's branches)
    c.rows_step(kin.update(q, None), 0.0, None)
    assert step._steady[4] is False and step.steady(kin, 0.0, v) is None  # (a first-order run: a first-order path)
    assert step.steady(kin, 0.0, None) is not None
    c.rows_step(kin.update(q, v), 0.0, v)
    assert step._steady[4] is True
    c.d_safe = 0.03  # (rows_step binds the new settings: the table is made again by run)
    table = step._args
    c.rows_step(kin, 0.0, v)
    assert step._args is not table and step._steady[0] is step._args
    other = Kinematics(load_robot("talos_upper_body").model).update(q, v)  # (another model object)
    assert step.steady(other, 0.0, v) is None



def test_point_placed_in_the_compiled_call_as_by_move(monkeypatch):
    """The §4.1 ball placed by the coal step's compiled call (``_place_broad`` with the table's point) against the
    same controller whose ball is placed by ``_move`` (place_sinusoid from Python): torques bit for bit along a
    closed loop, and the ball's object placement, local row and motion the same at every step."""
    from wbcvfi.vfi.geometry_step_args import StepSetup

    runs = [first_phase(SOVFI, "static_assumption") for _ in range(2)]
    reference = runs[1][1].constraints[1].pairs  # (arm_ball: the ball's pairs)
    own = StepSetup._point_entries
    monkeypatch.setattr(StepSetup, "_point_entries",
                        lambda self, keep: [0] * 5 if self._pairs is reference else own(self, keep))
    for cfg, scene, ctrl, mode, plant in runs:
        ctrl.warm_up(plant.state.q, plant.state.v, 0.0)
    for k in range(150):
        taus, t = [], runs[0][4].state.t
        for cfg, scene, ctrl, mode, plant in runs:
            s = plant.state
            taus.append(ctrl.step(s.q, s.v, s.t))
        assert taus[0].tobytes() == taus[1].tobytes()
        a, b = (r[1].constraints[1].pairs._step for r in runs)
        if k == 0:
            assert a._steady[3] and not b._steady[3]  # (placed in the call / by _move)
        gid = a._points[0][1]
        assert a._m.local[gid].tobytes() == b._m.local[gid].tobytes()
        assert a._points[0][3].tobytes() == b._points[0][3].tobytes()  # (the GeometryModel's object placement)
        assert a._env_u.tobytes() == b._env_u.tobytes() and a._m._placed_t == b._m._placed_t == t
        for (cfg, scene, ctrl, mode, plant), tau in zip(runs, taus):
            plant.step(tau)


def test_point_not_finite_leaves_the_step_to_run():
    """t not finite: the compiled call places nothing and does nothing else ((False, -1)); steady gives None with
    the shared pass's state as it was (run then places the point from its state, as before)."""
    from wbcvfi.vfi.geometry_step import _place_broad

    cfg, scene, ctrl, mode, plant = first_phase(SOVFI, "sovfi")
    ctrl.warm_up(plant.state.q, plant.state.v, 0.0)
    step = scene.constraints[1].pairs._step
    P = step._args[0]
    assert P[29] == 1
    before = (step._m.local.copy(), step._env_u.copy(), step._cs.key)
    q, v = plant.state.q, plant.state.v
    assert _place_broad(True, q, v, np.inf, P) == (False, -1)
    assert step.steady(ctrl.kin, np.inf, v) is None
    assert np.array_equal(step._m.local, before[0]) and np.array_equal(step._env_u, before[1])
    assert step._cs.key == before[2]
