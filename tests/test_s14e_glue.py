"""The control step's glue made cheaper (session 14, helper E) against independent references:

- ``Kinematics.set_state(q, v, placed)``: Pinocchio's placements at q (forwardKinematics on a fresh Data), also
  after the caller changed its q array in place, with or without ``placed`` (the controller's own copy);
- the deferred monitors of enforced coal constraints (``deferred.RowsMonitor`` slots, the step's values in
  ``Controller.rows_values``): read after the caller's arrays and the kinematics moved on, they hold coal's
  exact distances at the step's state (the pairs' numpy path) where they are flagged exact, are bit for bit the
  monitors of a fresh controller stepped once at that state, and reading them does not change any command;
- the step's fast input test (``_assemble``): q and v of other dtypes give bit for bit the command of their
  float64 values; NaN/inf and wrong shapes raise ShapeError as before.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.errors import ShapeError
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from cases import first_phase

EXP = "experiments/sovfi_dynamic_obstacle.yaml"


def _sovfi(case: str = "static_assumption"):  # noqa: ANN202
    """The sovfi experiment's controller, scene and plant (UR5 torque control, two coal constraints)."""
    _, scene, ctrl, mode, plant = first_phase(EXP, case)
    assert mode == "torque"
    return ctrl, scene, plant


def _placements(model, q):  # noqa: ANN001, ANN202
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    return [data.oMi[i].homogeneous.copy() for i in range(model.njoints)]


@pytest.mark.parametrize("own_copy", [False, True])
def test_set_state_places_the_joints_at_the_given_q(own_copy):
    """After ``set_state(q, v[, placed])`` Kinematics.data holds Pinocchio's placements at q (a fresh Data's
    forwardKinematics), even when the caller's q array changed in place before data is read; q, v are the
    caller's objects, the DQ poses are not current."""
    robot = load_robot("ur5")
    m = robot.model
    kin = Kinematics(m)
    rng = np.random.default_rng(4)
    for _ in range(3):
        q = robot.q0 + rng.normal(0, 0.4, m.nq)
        v = rng.normal(0, 0.5, m.nv)
        q0 = q.copy()
        kin.set_state(q, v, q.copy() if own_copy else None)
        assert kin.q is q and kin.v is v and not kin.poses_current
        q[:] = robot.q0 - 0.3  # (the caller's buffer moves on before the placements are read)
        want = _placements(m, q0)
        got = [kin.data.oMi[i].homogeneous for i in range(m.njoints)]
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)


def test_coal_monitors_read_later_are_the_steps_and_change_no_command():
    """sovfi (static_assumption), 40 steps: controller A reads ``last_monitors`` only after its caller's q and v
    buffers and its kinematics moved on, B never reads them: their commands are equal bit for bit at every
    step; A's monitors are bit for bit those of a fresh controller stepped once at that state, and the coal
    monitors' exact entries are the pairs' own exact distances (numpy path, coal) at that state."""
    a, scene, plant = _sovfi()
    b, _, _ = _sovfi()
    coal = [i for i, c in enumerate(a.constraints) if c.kind == "coal"]
    assert len(coal) == 2 and all(c.monitor_from_rows for c in a.constraints if c.kind == "coal")
    model = scene.robot.model
    qbuf, vbuf = np.zeros(model.nq), np.zeros(model.nv)
    checked = 0
    for k in range(40):
        s = plant.state
        q, v, t = s.q.copy(), s.v.copy(), s.t
        qbuf[:], vbuf[:] = q, v
        ua = a.step(qbuf, vbuf, t)
        ub = b.step(q.copy(), v.copy(), t)
        np.testing.assert_array_equal(ua, ub)
        qbuf[:], vbuf[:] = q + 0.2, -v  # (the caller's buffers and the kinematics move on)
        a.kin.update(qbuf, vbuf)
        if k % 8 == 3:
            mons = a.last_monitors
            fresh, _, _ = _sovfi()
            fresh.step(q.copy(), v.copy(), t)
            for ma, mf in zip(mons, fresh.last_monitors):
                assert ma.names == mf.names
                np.testing.assert_array_equal(ma.value, mf.value)
                np.testing.assert_array_equal(ma.violation, mf.violation)
                assert (ma.exact is None) == (mf.exact is None)
                if ma.exact is not None:
                    np.testing.assert_array_equal(ma.exact, mf.exact)
            ref_kin = Kinematics(model).update(q, v)
            for i in coal:
                c, mon = a.constraints[i], mons[i]
                exact = np.ones(len(mon.value), bool) if mon.exact is None else np.asarray(mon.exact, bool)
                d = np.asarray(c.pairs.distances(ref_kin, t))[: len(mon.value)]
                assert exact.any()
                np.testing.assert_allclose(mon.value[exact], d[exact], atol=1e-9)
                assert np.all(mon.value[~exact] <= d[~exact] + 1e-12)  # (a broad-phase bound: below the distance)
                np.testing.assert_allclose(mon.violation, np.maximum(0.0, c.d_safe - mon.value), atol=0)
                checked += 1
        plant.step(ua)
    assert checked == 10


def test_q_and_v_of_other_dtypes_and_bad_q_v():
    """q, v as float32, big-endian float64 or lists: bit for bit the command of their float64 values (fresh
    controllers); NaN/inf in q or v, a missing v and wrong shapes raise ShapeError, nothing is returned."""
    a, scene, plant = _sovfi()
    s = plant.state
    q, v, t = s.q.astype(np.float32).astype(float), (s.v + 0.1).astype(np.float32).astype(float), s.t
    want = a.step(q, v, t)
    for qq, vv in ((q.astype(np.float32), v.astype(np.float32)), (q.astype(">f8"), v.astype(">f8")),
                   (list(q), list(v)), (q, v.astype(np.float32))):
        c, _, _ = _sovfi()
        np.testing.assert_array_equal(c.step(qq, vv, t), want)
    c, _, _ = _sovfi()
    for qq, vv in ((np.full_like(q, np.nan), v), (q, np.where(np.arange(v.size) == 2, np.inf, v)),
                   (q[:-1], v), (q, v[:-1]), (q, None), (q.reshape(1, -1), v), (q, np.full_like(v, 1e200))):
        with pytest.raises(ShapeError):
            c.step(qq, vv, t)
    np.testing.assert_array_equal(c.step(q, v, t), want)  # (the controller still steps as a fresh one)


@pytest.mark.parametrize("case", ["static_assumption", "sovfi"])
def test_sovfi_commands_are_the_numpy_oracles(case):
    """sovfi along the engine's closed loop (30 steps; coal rows, effort rows, the acceleration limit): every
    command is the numpy oracle's at that state (ProxQP on the numpy rows), and ``build`` gives the QP of the
    step (its rows' count and names those of ``last_row_names``)."""
    from wbcvfi.engine.oracle import NumpyOracle

    ctrl, _, plant = _sovfi(case)
    oracle = NumpyOracle(ctrl)
    worst = 0.0
    for _ in range(30):
        s = plant.state
        u = ctrl.step(s.q, s.v, s.t)
        u0 = oracle.step(s.q, s.v, s.t)
        worst = max(worst, float(np.abs(u - u0).max() / (1.0 + np.abs(u0).max())))
        plant.step(u)
    assert worst < 1e-6, worst
    s = plant.state
    ctrl.step(s.q, s.v, s.t)
    names = [nm for part in ctrl.last_row_names.values() for nm in part]
    p = ctrl.build(s.q, s.v, s.t)
    assert p.names[: len(names)] == names


@pytest.mark.parametrize("mode", ["velocity", "acceleration", "torque"])
def test_modes_with_a_user_box_are_the_numpy_oracles(mode):
    """UR5 with a compiled distance row and a ``bounds`` callable (one call a step) in velocity, acceleration and
    torque mode: the command is the numpy oracle's at each of 5 random states. (The oracle has no second level:
    hierarchical mode's is tested against HierarchicalController in test_engine.py.)"""
    from wbcvfi.engine import Controller, DistanceConstraint, PositionTask
    from wbcvfi.engine.oracle import NumpyOracle
    from wbcvfi.vfi import DistancePair, RobotPrimitive, StaticObstacle, plane_state

    robot = load_robot("ur5")
    pair = DistancePair("floor", RobotPrimitive("point", "tool0"), StaticObstacle("plane", plane_state(
        [0, 0, -0.2], [0, 0, 1]).value))
    calls = []
    b = 2.0 if mode == "velocity" else 40.0  # [rad/s], [rad/s²]
    bounds = lambda q, v, e: calls.append(1) or (-np.full(6, b), np.full(6, b))  # noqa: E731
    ctrl = Controller(robot, mode=mode, task=PositionTask("tool0", [0.3, 0.3, 0.2]),
                      constraints=[DistanceConstraint("floor", [pair], d_safe=0.05)], kp=16.0, kd=8.0, eta=1.0,
                      bounds=bounds)
    oracle = NumpyOracle(ctrl)
    rng = np.random.default_rng(7)
    for k in range(5):
        q = robot.q0 + rng.normal(0, 0.3, 6)
        v = None if mode == "velocity" else rng.normal(0, 0.3, 6)
        n0 = len(calls)
        u = ctrl.step(q, v, 0.01 * k)
        assert len(calls) == n0 + 1  # (the oracle calls it too)
        u0 = oracle.step(q, v, 0.01 * k)
        assert np.abs(u - u0).max() <= 1e-6 * (1.0 + np.abs(u0).max())


def test_torque_is_pinocchios_n_plus_m_times_the_acceleration_bit_for_bit():
    """sovfi, 10 steps: τ is bit for bit ``n + M q̈`` in numpy with q̈ = ``last_acceleration`` and (M, n) from
    Pinocchio's CRBA (upper triangle mirrored) and RNEA(q, v, 0) on a fresh Data; τ is a fresh array each step."""
    ctrl, scene, plant = _sovfi()
    model = scene.robot.model
    data = model.createData()
    last = None
    for _ in range(10):
        s = plant.state
        tau = ctrl.step(s.q, s.v, s.t)
        M = pin.crba(model, data, s.q).copy()
        M = np.triu(M) + np.triu(M, 1).T
        n = pin.rnea(model, data, s.q, s.v, np.zeros(model.nv)).copy()
        np.testing.assert_array_equal(tau, n + M.dot(ctrl.last_acceleration))
        assert tau is not last and tau is not ctrl.last_acceleration and tau.flags.owndata
        last = tau
        plant.step(tau)
