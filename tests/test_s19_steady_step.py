"""The controller's steady step (:mod:`wbcvfi.engine.steady`) against the general step, bit for bit.

Two controllers of one scene (the SOVFI arm: torque control, the §4.1 point–point row, two coal constraints; the
cup on the table, velocity and torque: closest-point rows, cones, coal, and the (3.4) box) are driven through the
same states: one takes the steady step once it is
armed, the other only the general step (never armed). At every step the command and everything the runner, the
logs and the monitors read of the step are compared byte for byte: the task error, the compiled rows' values, the
coal rows' values and exactness flags, the enforced rows' jets and names, the monitors, the QP's iterations,
multipliers and relaxed rows, the pairs' ``last_exact``, the kinematics' q. Between the steps the run changes what the
steady step relies on — a new target array, the enforced set (replaced, then changed in place), a coal constraint's
d_safe and influence, the velocity or acceleration limit, a user box (taken by the steady step: the QP checks its
own plan), a list as q — and each change must reach the command at that very step (the steady step declines where
its guard is concerned, the general step runs, then it is armed again). A non-finite q raises the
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

_SCENES = {  # (experiment, case): the enforced coal constraint the run takes out and puts back
    ("sovfi_dynamic_obstacle", "sovfi"): "arm_ball",  # torque: the §4.1 point-point row and two coal constraints
    ("cup_on_table_velocity", "cqp"): "hand_table",  # velocity: closest-point rows (§4.3), cones, coal
    ("cup_on_table_torque", "cqp"): "hand_table",  # torque with the (3.4) box of the user's bounds
}


def _path(exp: str) -> str:
    return str(experiments_dir() / f"{exp}.yaml")


def _bytes(a) -> bytes | None:  # noqa: ANN001
    return None if a is None else a.tobytes()


def _report(ctrl) -> list:  # noqa: ANN001
    """What a caller reads of the last step, as bytes and plain values."""
    out = [ctrl.last_task_error.tobytes(), ctrl.compiled_values[0].tobytes(), ctrl.compiled_values[1].tobytes(),
           _bytes(ctrl.kin.q), ctrl.updated_kinematics, _bytes(ctrl.last_acceleration),
           ctrl.qp.last_iterations, ctrl.qp.last_kkt, dict(ctrl.qp.last_relaxed), ctrl.qp.last_braking,
           ctrl.qp.last_multipliers.tobytes(), ctrl.qp.last_backend, ctrl.last_equalities]
    for i, c in enumerate(ctrl.constraints):
        rv = ctrl.rows_values[i]
        if rv is not None:
            out += [rv[0].tobytes(), rv[1].tobytes(), _bytes(rv[2])]
        if isinstance(c, CoalConstraint):
            out.append(_bytes(c.pairs.last_exact))
    out += [(k, v.tobytes()) for k, v in sorted(ctrl.last_row_jets.items())]
    out += sorted(ctrl.last_row_names.items())
    for m in ctrl.last_monitors:
        out += [list(m.names), m.value.tobytes(), m.violation.tobytes(), m.distance.tobytes(), _bytes(m.exact)]
    return out


def _change(k: int, ctrl, name: str) -> None:  # noqa: ANN001
    """The run's changes at step k (made the same on both controllers)."""
    coal = next(c for c in ctrl.constraints if isinstance(c, CoalConstraint))
    if k == 20:
        ctrl.task.target = ctrl.task.target + 0.02  # (a new array)
    elif k == 35:
        ctrl.enforced = set(ctrl.enforced) - {name}
    elif k == 50:
        ctrl.enforced.add(name)  # (in place)
    elif k == 60:
        coal.d_safe = coal.d_safe + 0.002
    elif k == 70:
        coal.influence = 0.12
    elif k == 80:
        if ctrl.order == 2:
            ctrl.acceleration_limit = 25.0
        else:
            ctrl.velocity_limit = 2.0
    elif k == 90:  # (a box that binds: the command changes)
        ctrl.lower, ctrl.upper = np.full(ctrl.n, -1e-3), np.full(ctrl.n, 1e-3)
    elif k == 95:
        ctrl.lower = ctrl.upper = None
    elif k == 110:  # (the QP rows' gains: every controller's row parameters made again, items.ROW_EPOCH)
        coal.eta, coal.eta_p = 2.0, 60.0


@pytest.mark.parametrize("scene", sorted(_SCENES))
def test_steady_step_is_the_general_step_bit_for_bit(monkeypatch, scene) -> None:  # noqa: ANN001
    runs = []
    run = SteadyStep.run

    def spy(self, q, v, t):  # noqa: ANN001, ANN202
        u = run(self, q, v, t)
        runs.append(u is not None)
        return u

    monkeypatch.setattr(SteadyStep, "run", spy)
    cfg, _, fast, mode, plant = first_phase(_path(scene[0]), scene[1])
    _, _, slow, _, _ = first_phase(_path(scene[0]), scene[1])
    slow._steady_wait = 10**9  # (the reference: never armed)
    dt, torque = cfg["time"]["dt"], mode == "torque"
    for c in (fast, slow):
        c.warm_up(plant.state.q, plant.state.v if torque else None, 0.0)
    t, taken, declined = 0.0, 0, 0
    for k in range(120):
        for c in (fast, slow):
            _change(k, c, _SCENES[scene])
        q = plant.state.q.copy()
        v = plant.state.v.copy() if torque else None
        n0, armed = len(runs), fast._steady_step
        ua = fast.step(q.tolist() if k == 100 else q, v, t)  # (a list as q: the general step's conversion)
        ub = slow.step(q.copy(), None if v is None else v.copy(), t)
        assert ua.tobytes() == ub.tobytes(), k
        assert _report(fast) == _report(slow), k
        took = len(runs) > n0 and runs[-1]
        taken += took
        guarded = k in (20, 35, 50, 80, 100, 110) or (k in (60, 70) and armed is not None and armed.coal)
        if guarded and armed is not None:  # (a change its guard sees (a coal constraint's settings: where the steady
            # step runs its steady path; else its rows_step sees them), armed before it: it steps aside, is dropped)
            assert not took and fast._steady_step is not armed, k
            declined += 1
        plant.step(ua)
        t += dt
    assert slow._steady_step is None  # (the reference never armed)
    assert taken >= 40 and declined >= 4  # (the steady step ran between the changes, and stepped aside at them)
    bad = plant.state.q.copy()
    bad[2] = np.nan
    for ctrl in (fast, slow):
        with pytest.raises(ShapeError, match="NaN or inf"):
            ctrl.step(bad, plant.state.v.copy() if torque else None, t)


def test_steady_step_arms_only_steps_it_can_repeat() -> None:
    """Not armed with equalities, a second level or a set not yet planned; armed on the SOVFI step (also with a
    user box: the QP's own checks take it)."""
    _, _, ctrl, _, plant = first_phase(_path("sovfi_dynamic_obstacle"), "sovfi")
    q, v = plant.state.q, plant.state.v
    ctrl.warm_up(q, v, 0.0)
    assert SteadyStep.arm(ctrl) is not None
    ctrl.lower = np.full(6, -20.0)
    assert SteadyStep.arm(ctrl) is not None
    ctrl.lower = None
    ctrl.active_equalities = [0]
    assert SteadyStep.arm(ctrl) is None
    ctrl.active_equalities = []
    ctrl.enforced = set(ctrl.enforced)  # (a new set object, not yet planned by a step)
    assert SteadyStep.arm(ctrl) is None


def test_row_parameters_follow_the_constraints_settings() -> None:
    """d_safe, gains and side set between steps reach the QP's rows at the next step (general and steady step)."""
    _, _, ctrl, _, plant = first_phase(_path("sovfi_dynamic_obstacle"), "sovfi")
    q, v = plant.state.q, plant.state.v
    ctrl.warm_up(q, v, 0.0)
    for i in range(12):
        plant.step(ctrl.step(plant.state.q, plant.state.v, 0.002 * i))
    assert ctrl._steady_step is not None  # (armed: the change must reach it too)
    by = {c.name: c for c in ctrl.constraints}
    by["self_collision"].eta_p = 80.0
    by["arm_ball"].d_safe = 0.05
    by["ee_ball"].eta_d = 9.0
    ctrl.step(plant.state.q, plant.state.v, 0.03)
    rp = ctrl._layout.rows
    names = rp.names
    self_rows = [i for i, nm in enumerate(names) if nm.startswith("coal:") and "ball" not in nm]
    ball_rows = [i for i, nm in enumerate(names) if nm.startswith("coal:") and nm.endswith("|ball")]
    ee = names.index("ee_ball")
    assert self_rows and ball_rows
    np.testing.assert_array_equal(rp.gain2[self_rows], 80.0)
    np.testing.assert_array_equal(rp.ds[0, ball_rows], 0.05)
    assert rp.gain1[ee] == 9.0 and rp.gain2[ee] == 4.0
