"""The shared CDTS step (wbcvfi.engine.cdts_rows.CooperativeStep): the task, the tilt cone, the position task and
the held relative pose of one CooperativeFrames read one block computed by one compiled call per state
(q, q̇, t). Its rows against the numpy matrix oracle of wbcvfi.engine.cdts (cooperative_rates, absolute_point,
absolute_plane_terms, absolute_tilt_terms) and the library's twist Jacobian; tests/test_cdts_jets.py checks the
same rows one item at a time and against central differences."""

from __future__ import annotations

import numpy as np
import pytest

from wbcvfi.dq import algebra as dqa
from wbcvfi.engine import cdts, cdts_rows
from wbcvfi.engine.contacts_numpy import pose_error
from wbcvfi.kinematics import Kinematics
from wbcvfi.kinematics.cdts import CooperativeFrames
from wbcvfi.kinematics.cdts_jets import cdts_jets, site_jets
from wbcvfi.kinematics.jacobians import twist_jacobian, twist_jacobian_derivative
from wbcvfi.robots import load_robot
from wbcvfi.vfi import TrajectoryObstacle, plane_state

FLIP = dqa.from_axis_angle(np.array([0.0, 0.0, 1.0]), np.pi, np.zeros(3))
OFFSET = np.array([-0.12, 0.03, 0.05])
TARGET = np.array([0.4, 0.1, 0.9])


@pytest.fixture(scope="module")
def bimanual():
    return load_robot("talos_bimanual")


def _rising_plane():
    def fn(t):  # δ̇, δ̈ non-zero, the normal fixed
        return plane_state([0.5, 0.0, 0.75 + 0.1 * t ** 2], [0.0, 0.0, 1.0], [0.0, 0.0, 0.2 * t], [0.0, 0.0, 0.2],
                           [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])

    return TrajectoryObstacle("plane", fn)


def _items(robot, second=True):
    kin = Kinematics(robot.model)
    coop = CooperativeFrames(kin, ["gripper_left_base_link", kin.site("gripper_right_base_link", FLIP)])
    plane = _rising_plane()
    items = dict(plane=cdts.AbsolutePlaneTask(coop, OFFSET, plane, 0.02),
                 tilt=cdts.AbsoluteTiltCone("tilt", coop, axis="x", reference=[0.1, 0.0, 1.0], phi_safe=0.3),
                 position=cdts.AbsolutePositionTask(coop, OFFSET, TARGET),
                 hold=cdts.RelativePoseHold(coop, "hold", gain=2.0, second_order=second))
    return kin, coop, plane, items


@pytest.mark.parametrize("second", [False, True])
def test_all_items_of_one_step_equal_the_oracle(bimanual, second):
    """Every item registered on one CooperativeFrames: each one's rows from the shared block against the numpy
    matrix formulas (the plane and tilt rows, the position task, J_ξ and J̇_ξ q̇ of (5.2) and (CD.5))."""
    kin, coop, plane, it = _items(bimanual, second)
    rng = np.random.default_rng(21)
    q, v = bimanual.random_configuration(rng), rng.normal(size=bimanual.model.nv)
    vv = v if second else None
    t = 0.6
    kin.update(q, vv)
    hold = it["hold"]
    hold.reference = dqa.mul(cdts.absolute_jets(coop)[0][:, 0],
                             dqa.from_axis_angle(np.array([0.0, 1.0, 0.0]), 0.04, np.array([0.0, 0.02, 0.0])))
    got = {name: it[name].jets(kin, t, vv) for name in ("plane", "tilt", "position")}
    eq = hold(kin)
    for name in ("plane", "tilt"):
        terms = (cdts.absolute_plane_terms(coop, OFFSET, plane, t, second, "plane") if name == "plane" else
                 cdts.absolute_tilt_terms(coop, "x", [0.1, 0.0, 1.0], 0.3, second, "tilt"))
        want = np.r_[terms.d[0] - (0.02 if name == "plane" else 0.0), terms.zeta[0], 0.0, terms.J[0]]
        if second:
            want[1] += terms.J[0] @ v
            want[2] = terms.Jdot_qdot[0] + terms.zeta_dot[0]
        assert got[name].shape == (1, 3 + bimanual.model.nv)
        assert np.abs(got[name][0] - want).max() < 1e-12, name
    p, J_p, J_p_dot = cdts.absolute_point(coop, OFFSET, second_order=second)
    P = got["position"]
    assert np.abs(P[:, 0] - (p[1:] - TARGET)).max() < 1e-14 and np.abs(P[:, 3:] - J_p[1:]).max() < 1e-13
    if second:
        assert np.abs(P[:, 1] - J_p[1:] @ v).max() < 1e-13 and np.abs(P[:, 2] - (J_p_dot @ v)[1:]).max() < 1e-12
    else:
        assert np.array_equal(P[:, 1:3], np.zeros((3, 2)))
    r = cdts.cooperative_rates(coop) if second else None
    x_rel, J_rel = (r.x_rel, r.J_rel) if second else (coop.update().x_rel, coop.J_rel)
    J_xi = twist_jacobian(x_rel, J_rel)
    e = pose_error(x_rel, hold.reference)  # the numpy oracle
    assert np.abs(e).max() > 0.01 and np.abs(eq.A - J_xi).max() < 1e-13
    if second:
        Jxd = twist_jacobian_derivative(x_rel, J_rel, J_rel @ v, r.J_rel_dot)
        want = -Jxd @ v - 4.0 * (J_xi @ v) - 4.0 * e
    else:
        want = -2.0 * e
    assert np.abs(eq.b - want).max() < 1e-12


def test_one_compiled_call_per_state(bimanual, monkeypatch):
    """The items of one CooperativeFrames share one block: one kernel call per (q, q̇, t), a new one when q, q̇
    or t changes (the moving plane), none for the terms that do not depend on t (frames, the held pose)."""
    kin, coop, plane, it = _items(bimanual)
    calls = []
    kernel = cdts_rows._block
    monkeypatch.setattr(cdts_rows, "_block", lambda *a: (calls.append(1), kernel(*a))[1])
    rng = np.random.default_rng(3)
    q, v = bimanual.random_configuration(rng), rng.normal(size=bimanual.model.nv)

    def all_items(t):
        for name in ("plane", "tilt", "position"):
            it[name].jets(kin, t, v)
        it["hold"](kin)
        cdts.absolute_jets(coop)

    kin.update(q, v)
    all_items(0.1)
    assert len(calls) == 1
    it["hold"](kin)
    assert len(calls) == 1  # the held pose at any t: the block of this (q, v)
    all_items(0.2)
    assert len(calls) == 2  # the plane moved
    kin.update(q, 2.0 * v)
    all_items(0.2)
    assert len(calls) == 3
    q[0] += 1e-3  # in place: the same array, another state
    kin.update(q, 2.0 * v)
    all_items(0.2)
    assert len(calls) == 4


def test_blocks_of_earlier_states_are_kept_and_rows_added_later_are_computed(bimanual):
    """A later state makes a new block (the rows an item returned earlier keep their values); a row registered
    after the first block is in the next one, and a new target is used at once."""
    kin, coop, plane, it = _items(bimanual)
    rng = np.random.default_rng(8)
    q = bimanual.random_configuration(rng)
    kin.update(q)
    first = it["tilt"].jets(kin, 0.0, None)
    kept = first.copy()
    kin.update(bimanual.random_configuration(rng))
    second = it["tilt"].jets(kin, 0.0, None)
    assert np.array_equal(first, kept) and not np.array_equal(first, second)
    late = cdts.AbsolutePositionTask(coop, None, [0.0, 0.0, 1.0])
    p = cdts.absolute_point(coop, None)[0]
    assert np.abs(late.jets(kin, 0.0, None)[:, 0] - (p[1:] - [0.0, 0.0, 1.0])).max() < 1e-14
    late.target = [0.5, -0.2, 0.7]
    assert np.abs(late.jets(kin, 0.0, None)[:, 0] - (p[1:] - [0.5, -0.2, 0.7])).max() < 1e-14
    assert np.abs(late.evaluate(kin, 0.0, False).e - (p[1:] - [0.5, -0.2, 0.7])).max() < 1e-14


@pytest.mark.parametrize("second", [False, True])
def test_kinematics_route_gives_the_same_block(bimanual, second):
    """The sites' pose jets from the Kinematics' poses (the route for joints the compiled forward pass does not
    cover) give the block of the compiled route."""
    kin, coop, plane, it = _items(bimanual)
    rng = np.random.default_rng(5)
    q, v = bimanual.random_configuration(rng), rng.normal(size=bimanual.model.nv)
    kin.update(q, v if second else None)
    step = cdts.cooperative_step(coop)
    assert step.tables is not None and not step.needs_poses
    block = step.block(0.3)
    other = cdts.CooperativeStep(coop, compiled=False)
    assert other.needs_poses
    other._specs, other.k = step._specs, step.k
    other._moving = step._moving
    other._tables()
    assert np.abs(other.block(0.3) - block).max() < 1e-12
    if second:  # the kinematics-level API on the same site jets
        (x1, x2), (J1, J2), _, (Jd1, Jd2) = kin.pose_jacobian_derivatives(coop.sites)
        XR, XA = cdts_jets(site_jets(x1, J1, v, Jd1), site_jets(x2, J2, v, Jd2))
        assert np.abs(XR - block[:8]).max() < 1e-12 and np.abs(XA - block[8:16]).max() < 1e-12


def test_tilt_monitor_built_when_read_is_the_angle_of_the_oracle():
    """bimanual_cdts cqp on the engine: the tilt cone's monitor (monitor_from_rows: built when last_monitors is
    read, after the step) is cone_monitor of that step's row value, and its angle is that of the numpy oracle
    absolute_tilt_terms at the step's state (φ from f = 2 − 2 cos φ (4.29))."""
    from pathlib import Path

    from wbcvfi.engine.items import Monitor, cone_monitor
    from wbcvfi.runner.config import expand_cases, load_experiment
    from wbcvfi.runner.loop import _controller
    from wbcvfi.runner.scene import build_scene

    path = Path(__file__).resolve().parents[1] / "experiments" / "bimanual_cdts.yaml"
    cfg = expand_cases(load_experiment(str(path)), file=str(path))["cqp"]
    scene = build_scene(cfg)
    ctrl, _ = _controller(cfg, scene)
    i = [c.name for c in scene.constraints].index("tilt")
    tilt = scene.constraints[i]
    assert tilt.monitor_from_rows
    q, dt = scene.q0.copy(), cfg["time"]["dt"]
    for _ in range(3):
        u = ctrl.step(q, None, 0.0)
        d = ctrl.last_row_jets["tilt"][:, 0].copy()
        mon, want = ctrl.last_monitors[i], cone_monitor("tilt", 0.3, d)
        assert isinstance(mon, Monitor) and mon.names == ["tilt"] and mon.unit == "rad"
        for f in ("value", "bound", "violation", "distance"):
            assert np.array_equal(getattr(mon, f), getattr(want, f)), f
        scene.kin.update(q)
        ref = cdts.absolute_tilt_terms(scene.cdts, "x", [0.0, 0.0, 1.0], 0.3, False, "tilt").d[0]
        phi = np.arccos(np.clip(1.0 - (2.0 - 2.0 * np.cos(0.3) - ref) / 2.0, -1.0, 1.0))
        assert mon.value[0] == pytest.approx(phi, abs=1e-12)
        q = q + dt * u
