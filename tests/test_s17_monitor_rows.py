"""The monitors' rows written straight into the run's row log (:meth:`RowLog.append_from
<wbcvfi.runner.rowlog.RowLog.append_from>`, :meth:`Controller.monitor_into
<wbcvfi.engine.controller.Controller.monitor_into>`), checked against the :class:`~wbcvfi.engine.items.Monitor`
objects they replace between steps and against numpy's formulas for the rows:

- along a closed-loop SOVFI run (the arm passes the ball: coal rows switch between exact distances and bounds) the
  log written by ``append_from`` holds the signals, units, bounds and groups of the log written from the built
  monitors by ``append``, bit for bit, and the exactness flags it returns are the monitors' ``exact``;
- the coal rows are the step's distances d and max(0, σ (d_safe − d)) (numpy), the point-ball row the distance
  from tool0 to the ball's centre (Pinocchio's placement, the obstacle's position) and its violation;
- a subclass with a monitor of its own, a row block of another shape and a monitor built already are not written:
  the log then holds the built monitor's values.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from wbcvfi.engine.deferred import Pending
from wbcvfi.engine.items import CoalConstraint, DistanceConstraint, Monitor
from wbcvfi.runner.rowlog import RowLog

from cases import first_phase

SOVFI = str(Path(__file__).resolve().parents[1] / "experiments" / "sovfi_dynamic_obstacle.yaml")


def _run(case: str, steps: int, before=None):  # noqa: ANN001, ANN202
    """(scene, ctrl, the two logs, the exactness flags per step: append_from's and the monitors') of ``steps``
    closed-loop steps; ``before(ctrl, k)`` runs before the logs are written (e.g. reads the monitors)."""
    cfg, scene, ctrl, mode, plant = first_phase(SOVFI, case)
    fast, built = RowLog(scene.constraints), RowLog(scene.constraints)
    dt, t = cfg["time"]["dt"], 0.0
    flags = []
    for k in range(steps):
        s = plant.state
        u = ctrl.step(s.q, s.v, t)
        if before is not None:
            before(ctrl, k)
        ex = list(fast.append_from(ctrl, ctrl.enforced))
        mons = ctrl.last_monitors
        built.append(mons, ctrl.enforced)
        flags.append((ex, [m.exact for m in mons]))
        plant.step(u)
        t += dt
    return scene, ctrl, fast, built, flags


def _same_logs(fast: RowLog, built: RowLog) -> None:
    a, b = fast.signals(), built.signals()
    assert list(a) == list(b)
    for key in a:
        assert a[key].tobytes() == b[key].tobytes(), key
    assert fast.units_bounds() == built.units_bounds()
    assert fast.groups() == built.groups() and fast.row_names() == built.row_names()


def test_append_from_is_append_of_the_built_monitors_along_a_run() -> None:
    """1,000 steps of SOVFI case II (the ball hits the arm from step ~700: coal and point-ball rows violated): the
    two logs are equal bit for bit and the flags are the monitors' (arrays equal, or both None); the coal rows hold
    exact distances and broad-phase bounds (both kinds of flags logged)."""
    scene, ctrl, fast, built, flags = _run("static_assumption", 1000)
    sig = fast.signals()
    assert sig["viol:coal:forearm_link_0|ball"].max() > 0.01 and sig["viol:ee_ball"].max() > 0.01
    _same_logs(fast, built)
    coal = [i for i, c in enumerate(scene.constraints) if isinstance(c, CoalConstraint)]
    assert len(coal) == 2
    kinds = set()
    for ex, ref in flags:
        for i in range(len(ref)):
            assert (ex[i] is None) == (ref[i] is None)
            if ref[i] is not None:
                assert np.array_equal(ex[i], ref[i])
        for i in coal:
            kinds |= {True} if ref[i] is None else set(ref[i].tolist())
    assert kinds == {True, False}


def test_the_rows_written_are_numpys_distances_and_violations() -> None:
    """At each of 1,000 steps of SOVFI case II, before any monitor is built: the coal rows' value and distance are
    the d of the constraint's jets, their violation max(0, σ (d_safe − d)); the ee_ball row's value is
    |p_tool0 − p_ball| from Pinocchio's placement and the ball's position at t, its violation max(0, d_safe − that);
    violations of both kinds are met."""
    cfg, scene, ctrl, mode, plant = first_phase(SOVFI, "static_assumption")
    log = RowLog(scene.constraints)
    model, data = scene.robot.model, scene.robot.model.createData()
    tool = model.getFrameId("tool0")
    ball = next(o for n, (o, spec) in scene.obstacles.items() if n == "ball")
    dt, t = cfg["time"]["dt"], 0.0
    names = [c.name for c in scene.constraints]
    violated = set()
    for k in range(1000):
        s = plant.state
        u = ctrl.step(s.q, s.v, t)
        log.append_from(ctrl, ctrl.enforced)
        if k:  # (from the second step on the rows are written, not built)
            assert all(isinstance(m, Pending) for m in ctrl._monitors)
            for i, c in enumerate(scene.constraints):
                row = log.logged(k, i)
                if isinstance(c, CoalConstraint):
                    d = c._last_jets[: c.k_pairs, 0]
                    assert np.array_equal(row[0], d) and np.array_equal(row[1], d)
                    assert np.array_equal(row[2], np.maximum(0.0, c.sign * (c.d_safe - d)))
                    if row[2].max() > 0:
                        violated.add(c.name)
                else:
                    assert names[i] == "ee_ball"
                    pin.framesForwardKinematics(model, data, s.q)
                    dist = np.linalg.norm(data.oMf[tool].translation - np.asarray(ball.position(t)[0]))
                    assert abs(row[0, 0] - dist) < 1e-12 and row[1, 0] == row[0, 0]
                    assert abs(row[2, 0] - max(0.0, 0.22 - dist)) < 1e-12
                    if row[2, 0] > 0:
                        violated.add(c.name)
        plant.step(u)
        t += dt
    assert violated == {"ee_ball", "arm_ball"}


class _OwnMonitor(DistanceConstraint):
    """A point-ball constraint whose monitor reports the squared distance (a monitor of its own)."""

    def monitor(self, d: np.ndarray, q: np.ndarray) -> Monitor:
        return Monitor([self.name], d[:1].copy(), np.array([self.d_safe]), np.zeros(1), "m²")


def test_what_is_not_offered_is_built() -> None:
    """A subclass with its own monitor writes nothing (monitor_into gives (False, None)); nor does a row block of
    another shape; after ``before`` reads the monitors (built: not Pending), append_from logs the built ones;
    both logs equal the built monitors' log."""
    c = DistanceConstraint.__new__(_OwnMonitor)
    c.name, c.d_safe, c.side, c.squared, c.d_safe_m = "own", 0.04, "outside", True, 0.2
    out = np.full((3, 1), 7.0)
    assert c.monitor_into(np.array([0.01]), np.zeros(6), None, out) == (False, None)
    assert np.all(out == 7.0)
    plain = DistanceConstraint.__new__(DistanceConstraint)
    plain.name, plain.d_safe, plain.side, plain.squared, plain.d_safe_m = "plain", 0.04, "outside", True, 0.2
    assert plain.monitor_into(np.array([0.01]), np.zeros(6), None, np.zeros((3, 2))) == (False, None)
    assert plain.monitor_into(np.array([0.01]), np.zeros(6), None, out) == (True, None)
    assert np.allclose(out[:, 0], [0.1, 0.1, 0.1], atol=1e-15)  # √0.01 and 0.2 − 0.1
    _, ctrl, fast, built, _ = _run("static_assumption", 60, before=lambda ctrl, k: ctrl.last_monitors)
    _same_logs(fast, built)
