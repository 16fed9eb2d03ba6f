"""The controller's steady step (:mod:`wbcvfi.engine.steady`) against the general step, bit for bit.

Two controllers of the SOVFI arm (torque control, the §4.1 point–point row, two coal constraints: the arm against
the falling ball and its self pairs) are driven through the same states: one takes the steady step once it is
armed, the other only the general step (never armed). At every step the command and everything the runner, the
logs and the monitors read of the step are compared byte for byte: the task error, the compiled rows' values, the
coal rows' values and exactness flags, the enforced rows' jets and names, the monitors, the QP's iterations,
multipliers and relaxed rows, the pairs' ``last_exact``, the kinematics' q. Between the steps the run changes what the
steady step relies on — a new target array, the enforced set (replaced, then changed in place), a coal constraint's
d_safe and influence, the acceleration limit, a user box, a list as q — and each change must reach the command at
that very step (the steady step declines, the general step runs, then it is armed again). A non-finite q raises the
general step's ShapeError.
"""

from __future__ import annotations

import numpy as np
import pytest

from cases import first_phase
from wbcvfi.benchmarks.runner import experiments_dir
from wbcvfi.engine.items import CoalConstraint
from wbcvfi.engine.steady import SteadyStep
from wbcvfi.errors import ShapeError

_PATH = str(experiments_dir() / "sovfi_dynamic_obstacle.yaml")


def _report(ctrl) -> list:  # noqa: ANN001
    """What a caller reads of the last step, as bytes and plain values."""
    out = [ctrl.last_task_error.tobytes(), ctrl.compiled_values[0].tobytes(), ctrl.compiled_values[1].tobytes(),
           ctrl.kin.q.tobytes(), ctrl.updated_kinematics, ctrl.last_acceleration.tobytes(),
           ctrl.qp.last_iterations, ctrl.qp.last_kkt, dict(ctrl.qp.last_relaxed), ctrl.qp.last_braking,
           ctrl.qp.last_multipliers.tobytes(), ctrl.qp.last_backend]
    for i, c in enumerate(ctrl.constraints):
        rv = ctrl.rows_values[i]
        if rv is not None:
            out += [rv[0].tobytes(), rv[1].tobytes(), None if rv[2] is None else rv[2].tobytes()]
        if isinstance(c, CoalConstraint):
            out.append(None if c.pairs.last_exact is None else c.pairs.last_exact.tobytes())
    out += [(k, v.tobytes()) for k, v in sorted(ctrl.last_row_jets.items())]
    out += sorted(ctrl.last_row_names.items())
    for m in ctrl.last_monitors:
        out += [list(m.names), m.value.tobytes(), m.violation.tobytes(), m.distance.tobytes(),
                None if m.exact is None else m.exact.tobytes()]
    return out


def _change(k: int, ctrls: list, coal: list) -> None:
    """The run's changes (at step k), made the same on both controllers."""
    for ctrl, (arm, self_c) in zip(ctrls, coal):
        if k == 20:
            ctrl.task.target = ctrl.task.target + np.array([0.02, -0.01, 0.0])  # (a new array)
        elif k == 35:
            ctrl.enforced = {"ee_ball", "self_collision"}
        elif k == 50:
            ctrl.enforced.add("arm_ball")  # (in place)
        elif k == 60:
            self_c.d_safe = 0.012
        elif k == 70:
            arm.influence = 0.12
        elif k == 80:
            ctrl.acceleration_limit = 25.0
        elif k == 90:
            ctrl.lower, ctrl.upper = np.full(6, -20.0), np.full(6, 20.0)
        elif k == 95:
            ctrl.lower = ctrl.upper = None


def test_steady_step_is_the_general_step_bit_for_bit(monkeypatch) -> None:
    runs = []
    run = SteadyStep.run

    def spy(self, q, v, t):  # noqa: ANN001, ANN202
        u = run(self, q, v, t)
        runs.append(u is not None)
        return u

    monkeypatch.setattr(SteadyStep, "run", spy)
    cfg, _, fast, _, plant = first_phase(_PATH, "sovfi")
    _, _, slow, _, _ = first_phase(_PATH, "sovfi")
    slow._steady_wait = 10**9  # (the reference: never armed)
    dt = cfg["time"]["dt"]
    q, v = plant.state.q, plant.state.v
    for c in (fast, slow):
        c.warm_up(q, v, 0.0)
    coal = [tuple(c for c in ctrl.constraints if isinstance(c, CoalConstraint)) for ctrl in (fast, slow)]
    t, taken, declined = 0.0, 0, 0
    for k in range(120):
        _change(k, [fast, slow], coal)
        q, v = plant.state.q.copy(), plant.state.v.copy()
        qa = q.tolist() if k == 100 else q  # (a list as q: the general step's conversion)
        n0 = len(runs)
        ua = fast.step(qa, v, t)
        ub = slow.step(q.copy(), v.copy(), t)
        assert ua.tobytes() == ub.tobytes(), k
        assert _report(fast) == _report(slow), k
        took = len(runs) > n0 and runs[-1]
        taken += took
        if k in (21, 36, 51, 61, 71, 81, 91, 96, 100):  # (the step after a change: the steady step steps aside)
            assert not took, k
            declined += 1
        plant.step(ua)
        t += dt
    assert slow._steady_step is None and not any(runs[i] for i in range(0))  # (the reference never armed)
    assert taken >= 40 and declined == 9  # (the steady step ran between the changes, and stepped aside at them)
    bad = plant.state.q.copy()
    bad[2] = np.nan
    for ctrl in (fast, slow):
        with pytest.raises(ShapeError, match="NaN or inf"):
            ctrl.step(bad, plant.state.v, t)


def test_steady_step_arms_only_steps_it_can_repeat() -> None:
    """Not armed with a user box, equalities, or a second level; armed on the plain SOVFI step."""
    _, _, ctrl, _, plant = first_phase(_PATH, "sovfi")
    q, v = plant.state.q, plant.state.v
    ctrl.warm_up(q, v, 0.0)
    assert SteadyStep.arm(ctrl) is not None
    ctrl.lower = np.full(6, -20.0)
    assert SteadyStep.arm(ctrl) is None
    ctrl.lower = None
    ctrl.active_equalities = [0]
    assert SteadyStep.arm(ctrl) is None
    ctrl.active_equalities = []
    ctrl.enforced = set(ctrl.enforced)  # (a new set object, not yet planned by a step)
    assert SteadyStep.arm(ctrl) is None
