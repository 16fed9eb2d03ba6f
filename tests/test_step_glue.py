"""The step glue's caches (session 11): the CDTS block reusing the model's shared forward pass
(wbcvfi.engine.cdts_rows.CooperativeStep, only when that pass holds the block's state), and the controller's
per-step caches (a changed enforced set, target, gain or set of equalities between steps takes effect; values
handed out by a step never change after later steps). The oracles: the block computed with the step's own pass,
the numpy matrix formulas of wbcvfi.engine.cdts, a controller built afresh for the later state."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.dq import algebra as dqa
from wbcvfi.engine import cdts, cdts_rows
from wbcvfi.kinematics import Kinematics
from wbcvfi.kinematics.cdts import CooperativeFrames
from wbcvfi.robots import load_robot
from wbcvfi.vfi.compiled import PointKinematics, RowProgram

FLIP = dqa.from_axis_angle(np.array([0.0, 0.0, 1.0]), np.pi, np.zeros(3))
OFFSET = np.array([-0.12, 0.03, 0.05])


@pytest.fixture(scope="module")
def bimanual():
    return load_robot("talos_bimanual")


def _coop(robot):  # noqa: ANN001, ANN202
    kin = Kinematics(robot.model)
    coop = CooperativeFrames(kin, ["gripper_left_base_link", kin.site("gripper_right_base_link", FLIP)])
    items = dict(position=cdts.AbsolutePositionTask(coop, OFFSET, [0.4, 0.1, 0.9]),
                 tilt=cdts.AbsoluteTiltCone("tilt", coop, axis="x", reference=[0.1, 0.0, 1.0], phi_safe=0.3),
                 hold=cdts.RelativePoseHold(coop, "hold", gain=2.0, second_order=True))
    program = RowProgram(kin).add_point_coordinates("gripper_left_base_link")  # (a user of the shared pass)
    return kin, coop, items, program


@pytest.mark.parametrize("second", [False, True])
def test_the_cdts_block_reuses_the_shared_pass_only_at_its_state(bimanual, second):
    """The block read from the shared forward pass when it holds the block's (q, v) equals the block of the step's
    own pass, bit for bit; when the shared pass holds another state (another user ran it since), the block is
    still that of the kinematics' state (the own pass runs), and the shared pass is left as it was."""
    kin, coop, items, program = _coop(bimanual)
    step = items["position"].row.step
    assert step._shared is PointKinematics.shared(bimanual.model)._cs  # (the tables match: the pass is shared)
    rng = np.random.default_rng(3)
    q1, q2 = bimanual.random_configuration(rng), bimanual.random_configuration(rng)
    v1 = rng.normal(size=bimanual.model.nv) if second else None
    kin.update(q1, v1)
    program.jets(q1, v1)  # the shared pass at the block's state
    shared = step.block(0.3).copy()
    step._key = None
    saved, step._shared = step._shared, None  # (forced: the own pass)
    own = step.block(0.3).copy()
    step._shared = saved
    np.testing.assert_array_equal(shared, own)
    program.jets(q2, v1)  # the shared pass moves to another state; the kinematics stays at q1
    key = saved.key
    X = saved.X.copy()
    step._key = None
    np.testing.assert_array_equal(step.block(0.3), own)
    assert saved.key == key and np.array_equal(saved.X, X)  # (the shared pass untouched)
    kin.update(q2, v1)  # at q2 (the shared pass's state) the block is q2's, not q1's
    at2 = step.block(0.3)
    assert not np.array_equal(at2, own)
    P = cdts.absolute_point(coop, OFFSET, second)  # the numpy matrix oracle of the position rows
    np.testing.assert_allclose(items["position"].jets(kin, 0.3, v1)[:, 0], P[0][1:] - [0.4, 0.1, 0.9], atol=1e-12)
    np.testing.assert_allclose(items["position"].jets(kin, 0.3, v1)[:, 3:], P[1][1:], atol=1e-10)


@pytest.mark.parametrize("second", [False, True])
def test_the_held_pose_error_follows_a_changed_reference_and_gain(bimanual, second):
    """The held relative pose's right-hand side, computed with the CDTS block: b = −g e_rel at first order, (CD.5)
    at second, against the numpy oracle (contacts_numpy.pose_error, J_ξ,rel of the block); a reference changed in
    place or replaced, or another gain, between two calls at one state takes effect, and the equality an earlier
    call returned does not change."""
    from wbcvfi.engine.contacts_numpy import pose_error

    kin, coop, items, _ = _coop(bimanual)
    hold = cdts.RelativePoseHold(coop, "hold2", gain=2.0, second_order=second)
    rng = np.random.default_rng(5)
    q = bimanual.random_configuration(rng)
    v = rng.normal(size=bimanual.model.nv)
    kin.update(q, v)
    eq0 = hold(kin)  # (the reference taken now: e_rel = 0)
    b0 = eq0.b.copy()
    x_rel = cdts.absolute_jets(coop)[0][:, 0]
    np.testing.assert_array_equal(hold.reference, x_rel)

    def oracle(ref, g):
        e = pose_error(x_rel, ref)
        if not second:
            return -g * e
        J, acc = eq0.A, items["position"].row.step.block(None)[cdts_rows.FRAMES:cdts_rows.TWIST, 2]
        return -acc - 2.0 * g * (J @ v) - g ** 2 * e

    np.testing.assert_allclose(b0, oracle(hold.reference, 2.0), atol=1e-12)
    other = dqa.mul(x_rel, dqa.from_axis_angle(np.array([0.0, 1.0, 0.0]), 0.2, np.array([0.01, -0.02, 0.03])))
    hold.reference[:] = other  # in place
    b1 = hold(kin).b
    np.testing.assert_allclose(b1, oracle(other, 2.0), atol=1e-12)
    assert np.abs(b1 - b0).max() > 1e-3
    hold.gain = 5.0
    np.testing.assert_allclose(hold(kin).b, oracle(other, 5.0), atol=1e-12)
    hold.reference = x_rel.copy()  # replaced
    np.testing.assert_allclose(hold(kin).b, oracle(x_rel, 5.0), atol=1e-12)
    hold.gain = 0.0
    np.testing.assert_allclose(hold(kin).b, oracle(x_rel, 0.0), atol=1e-12)
    np.testing.assert_array_equal(eq0.b, b0)  # the first call's equality kept its rows


# ------------------------------------------------------------------------------ the controller's per-step caches
def _ur5_controller(robot, tasks, **options):  # noqa: ANN001, ANN202
    from wbcvfi.engine import Controller, DistanceConstraint
    from wbcvfi.vfi import DistancePair, RobotPrimitive, StaticObstacle, plane_state

    def plane(name, frame, point, normal):  # noqa: ANN001, ANN202
        return DistancePair(name, RobotPrimitive("point", frame), StaticObstacle("plane", plane_state(point, normal).value))

    cons = [DistanceConstraint("floor", [plane("floor", "tool0", [0, 0, 0.05], [0, 0, 1]),
                                         plane("floor_w", "wrist_3_link", [0, 0, 0.05], [0, 0, 1])], d_safe=0.02, eta=1.0),
            DistanceConstraint("wall", [plane("wall", "tool0", [0.7, 0, 0], [-1, 0, 0])], d_safe=0.02, eta=1.0)]
    return Controller(robot, mode="velocity", tasks=tasks, constraints=cons, eta=0.5, damping=0.01,
                      kinematics=Kinematics(robot.model), **options)


def _oracle_u(robot, q, frame, target, **box):  # noqa: ANN001, ANN202
    """The numpy oracle's command: position task, the enforced rows (both constraints, closest floor point)."""
    from wbcvfi.control.controllers import VelocityController
    from wbcvfi.control.tasks import position_task
    from wbcvfi.vfi import DistancePair, RobotPrimitive, StaticObstacle, distance_terms, plane_state
    from wbcvfi.vfi.rows import first_order_rows

    kin = Kinematics(robot.model).update(q)

    def terms(pairs):  # noqa: ANN001, ANN202
        return distance_terms(kin, [DistancePair(n, RobotPrimitive("point", f), StaticObstacle("plane", plane_state(p, nn).value))
                                    for n, f, p, nn in pairs])

    floor = terms([("floor", "tool0", [0, 0, 0.05], [0, 0, 1]), ("floor_w", "wrist_3_link", [0, 0, 0.05], [0, 0, 1])])
    i = int(np.argmin(floor.d))
    floor = type(floor)(floor.d[i:i + 1], floor.J[i:i + 1], floor.zeta[i:i + 1], names=[floor.names[i]])
    wall = terms([("wall", "tool0", [0.7, 0, 0], [-1, 0, 0])])
    rows = [first_order_rows(t, eta=1.0, d_safe=0.02) for t in (floor, wall)]
    ctrl = VelocityController(robot.model.nv, eta=0.5, damping=0.01)
    return ctrl.step(position_task(kin, frame, target), rows=rows, **box)


def test_a_changed_target_or_task_between_steps_takes_effect() -> None:
    """The task's rows are a view of the row program's jets made once: a target changed in place or replaced, and
    another compiled task set between steps, give the oracle's command at each step (limits none); the task
    errors handed out earlier do not change."""
    from wbcvfi.engine import PositionTask

    robot = load_robot("ur5")
    a, b = PositionTask("tool0", [0.35, 0.25, 0.45]), PositionTask("wrist_3_link", [0.3, -0.2, 0.5])
    ctrl = _ur5_controller(robot, [a, b], limits="none")
    ctrl.set_task(a)
    rng = np.random.default_rng(11)
    kept = []
    for i, change in enumerate([None, "in place", None, "task b", "replaced", "task a", None]):
        if change == "in place":
            a.target[:] = [0.3, 0.3, 0.4]
        elif change == "replaced":
            b.target = np.array([0.25, -0.25, 0.55])
        elif change is not None:
            ctrl.set_task(a if change == "task a" else b)
        task = ctrl.task
        frame = "tool0" if task is a else "wrist_3_link"
        q = robot.q0 + rng.normal(0, 0.3, robot.model.nq)
        u = ctrl.step(q)
        np.testing.assert_allclose(u, _oracle_u(robot, q, frame, np.asarray(task.target)), atol=1e-6)
        data = robot.model.createData()  # (Pinocchio's frame position: the task error's oracle)
        pin.framesForwardKinematics(robot.model, data, q)
        pos = data.oMf[robot.model.getFrameId(frame)].translation
        np.testing.assert_allclose(ctrl.last_task_error, pos - task.target, atol=1e-12)
        kept.append((ctrl.last_task_error, ctrl.last_task_error.copy(), u, u.copy()))
    for e, e0, u, u0 in kept:
        np.testing.assert_array_equal(e, e0)
        np.testing.assert_array_equal(u, u0)


def test_active_equalities_changed_in_place_change_the_kinematics_pass() -> None:
    """The per-step answer of whether the DQ poses are needed is remembered with a copy of the active equalities'
    list: the same list changed in place between steps (an equality that reads the poses added, then removed)
    switches the kinematics' pass on and off (``updated_kinematics``, ``kin.poses_current``)."""
    from wbcvfi.control.controllers import Equality
    from wbcvfi.engine import ExternalConstraint, PositionTask
    from wbcvfi.vfi.types import DistanceTerms

    robot = load_robot("ur5")
    nv = robot.model.nv
    ext = ExternalConstraint("none", lambda k, t, so: DistanceTerms(np.zeros(0), np.zeros((0, nv)), np.zeros(0), names=[]))
    ext.needs_poses = False

    def hold_base(kin):  # noqa: ANN001, ANN202 - reads the DQ poses (needs_poses default True)
        return Equality(np.eye(nv)[:1], np.zeros(1), "hold")

    from wbcvfi.engine import Controller

    ctrl = Controller(robot, mode="velocity", task=PositionTask("tool0", [0.35, 0.25, 0.45]), constraints=[ext],
                      equalities=[hold_base], kinematics=Kinematics(robot.model), limits="none")
    active: list[int] = []
    ctrl.active_equalities = active
    rng = np.random.default_rng(2)
    for on in [False, False, True, True, False, True]:
        if on and not active:
            active.append(0)
        elif not on and active:
            active.clear()
        assert ctrl.active_equalities is active
        u = ctrl.step(robot.q0 + rng.normal(0, 0.3, robot.model.nq))
        assert ctrl.updated_kinematics is on and ctrl.kin.poses_current is on
        if on:  # (the equality held: u_0 = 0)
            assert abs(u[0]) < 1e-12


def test_a_bounds_callable_that_reuses_its_arrays() -> None:
    """A ``bounds`` callable returning the same arrays, changed in place at each call: each step holds the box of
    its call (the oracle: the box of that call given to the numpy oracle's QP), and the box a step held
    (``qp.last_bounds``) does not change when the callable's arrays do."""
    from wbcvfi.engine import PositionTask

    robot = load_robot("ur5")
    n = robot.model.nv
    lo, hi = np.full(n, -0.2), np.full(n, 0.2)
    calls = []

    def bounds(q, v, e):  # noqa: ANN001, ANN202
        lo[:], hi[:] = -0.05 * (len(calls) + 1), 0.05 * (len(calls) + 1)
        calls.append(1)
        return lo, hi

    ctrl = _ur5_controller(robot, [PositionTask("tool0", [0.35, 0.25, 0.45])], limits="none", bounds=bounds)
    rng = np.random.default_rng(4)
    held = []
    for i in range(4):
        q = robot.q0 + rng.normal(0, 0.3, robot.model.nq)
        u = ctrl.step(q)
        w = 0.05 * (i + 1)
        ref = _oracle_u(robot, q, "tool0", np.array([0.35, 0.25, 0.45]), lower=np.full(n, -w), upper=np.full(n, w))
        np.testing.assert_allclose(u, ref, atol=1e-6)
        lower, upper = ctrl.qp.last_bounds[:2]
        assert lower is not lo and upper is not hi
        held.append((lower, upper, w))
    for lower, upper, w in held:
        np.testing.assert_array_equal(lower, np.full(n, -w))
        np.testing.assert_array_equal(upper, np.full(n, w))


def test_the_program_picks_the_closest_row_as_argmin() -> None:
    """RowProgram.add_closest: each call copies the row of least d of each range into ``closest_rows`` as numpy's
    argmin picks it (overlapping ranges; the first NaN when there is one: q with a NaN in the last joint, the
    tool's rows NaN, the forearm's finite); the rows themselves are those of the program without it."""
    from wbcvfi.vfi import DistancePair, RobotPrimitive, StaticObstacle, plane_state

    robot = load_robot("ur5")

    def plane(name, frame, z):  # noqa: ANN001, ANN202
        return DistancePair(name, RobotPrimitive("point", frame), StaticObstacle("plane", plane_state([0, 0, z], [0, 0, 1]).value))

    pairs = [plane("a", "forearm_link", 0.05), plane("b", "tool0", 0.05), plane("b2", "tool0", 0.05),
             plane("c", "wrist_1_link", 0.1), plane("d", "tool0", 0.2)]
    prog, ref = (RowProgram(Kinematics(robot.model)).add_pairs(pairs) for _ in range(2))
    assert prog.add_closest(0, 5) == 0 and prog.add_closest(1, 3) == 1 and prog.add_closest(3, 5) == 2
    rng = np.random.default_rng(8)
    for i in range(6):
        q = robot.q0 + rng.normal(0, 0.5, robot.model.nq)
        v = rng.normal(size=robot.model.nv) if i % 2 else None
        if i == 5:
            q[-1] = np.nan
        jets = prog.jets(q, v).copy()
        np.testing.assert_array_equal(jets, ref.jets(q, v))
        for g, (a, b) in enumerate([(0, 5), (1, 3), (3, 5)]):
            np.testing.assert_array_equal(prog.closest_rows[g], jets[a + int(np.argmin(jets[a:b, 0]))])
    assert np.isnan(prog.closest_rows[0, 0]) and np.isnan(jets[1, 0]) and not np.isnan(jets[0, 0])


def test_non_finite_q_or_v_found_in_the_row_programs_call() -> None:
    """The controller tests q, v for NaN/inf in the row program's call (``checked_jets``): a non-finite q or v raises
    the ShapeError naming it (q first, as a test before any evaluation would: with v missing or of a wrong shape
    too), and nothing of the last step's rows, shared pass or monitors is overwritten; a q, v whose squares'
    sum alone overflows is evaluated (``jets``)."""
    from wbcvfi.engine import Controller, PositionTask
    from wbcvfi.errors import ShapeError

    robot = load_robot("ur5")
    n = robot.model.nv
    ctrl = _ur5_controller(robot, [PositionTask("tool0", [0.35, 0.25, 0.45])], limits="none")
    acc = Controller(robot, mode="acceleration", task=PositionTask("tool0", [0.35, 0.25, 0.45]),
                     constraints=ctrl.constraints, kinematics=Kinematics(robot.model), limits="none", kp=4.0, kd=4.0)
    assert ctrl._finite_in_program and acc._finite_in_program
    rng = np.random.default_rng(6)
    q, v = robot.q0 + rng.normal(0, 0.3, robot.model.nq), rng.normal(size=n)
    for c, vv in ((ctrl, None), (acc, v)):
        u = c.step(q, vv)
        rows = {k: a.copy() for k, a in c.last_row_jets.items()}
        key, mons = c.program._pass.key, [m.value for m in c.last_monitors]
        bad_q = q.copy()
        bad_q[2] = np.nan
        cases = [(bad_q, vv, "q contains NaN or inf")]
        if vv is not None:
            bad_v = v.copy()
            bad_v[1] = np.inf
            cases += [(q, bad_v, "v must be a finite"), (bad_q, None, "q contains NaN"), (bad_q, v[:3], "q contains NaN"),
                      (q, None, "needs the joint velocities"), (q, v[:3], r"v must be a finite array of shape \(6,\)")]
        for qq, vb, msg in cases:
            with pytest.raises(ShapeError, match=msg):
                c.step(qq, vb)
            assert c.program._pass.key == key
            for k, a in c.last_row_jets.items():
                np.testing.assert_array_equal(a, rows[k])
            assert all(np.array_equal(m.value, m0) for m, m0 in zip(c.last_monitors, mons))
        np.testing.assert_array_equal(c.step(q, vv), u)
    big = np.full(robot.model.nq, 4e153)  # qᵀq, vᵀv finite (9.6e307), their sum not
    assert acc.program.checked_jets(big, np.full(n, 4e153)) is None
    np.testing.assert_array_equal(acc.program.checked_jets(q, v), acc.program.jets(q, v))
    acc._evaluate(big, np.full(n, 4e153), 0.0)  # (evaluated: no ShapeError)
    assert acc.program._state == (big.tobytes(), np.full(n, 4e153).tobytes())
