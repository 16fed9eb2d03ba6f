"""The control engine (wbcvfi.engine) against independent references.

- Controller steps vs the numpy oracle path (Kinematics + distance_terms / tilt_cone / joint_limit_cones /
  position_task + first_/second_order_rows + the ProxQP controllers), row by row the same formulas (4.1),
  (4.6), (3.1), (3.3), (3.7) implemented apart, on UR5 and Talos' torso + arm, moving obstacle, use_residual
  on and off;
- JetQP vs quadprog and numpy KKT on random QPs with box bounds, general rows and equalities;
- joint limits held by default (closed loops against Pinocchio's limits), no NaN out, relaxed rows named.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import quadprog

from wbcvfi.control.controllers import AccelerationController, PinocchioDynamics, TorqueController, VelocityController
from wbcvfi.control.slack import SlackOptions
from wbcvfi.control.tasks import distance_task, position_task
from wbcvfi.engine import (
    Controller,
    DistanceConstraint,
    DistanceTask,
    ExternalConstraint,
    JetQP,
    JointLimitCones,
    JointLimits,
    Monitor,
    PositionTask,
    RowParameters,
    TiltCone,
)
from wbcvfi.errors import NonFiniteError, ShapeError
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.sim import TorquePlant, VelocityPlant
from wbcvfi.vfi import (
    DistancePair,
    RobotPrimitive,
    SafeDistance,
    SinusoidalLinearObstacle,
    StaticObstacle,
    concatenate,
    distance_terms,
    plane_state,
)
from wbcvfi.vfi.angle import tilt_cone
from wbcvfi.vfi.joint_limits import joint_cone_sites, joint_limit_cones
from wbcvfi.vfi.rows import first_order_rows, second_order_rows

HAND = "gripper_left_base_link"


ROOT = Path(__file__).resolve().parents[1]


def _ball() -> SinusoidalLinearObstacle:
    return SinusoidalLinearObstacle([0.23, 0.24, 0.8], a=0.1, b=0.2, omega=0.6, axis=[0.0, 0.6, 0.8])


@pytest.mark.parametrize("use_residual", [True, False])
def test_torque_step_matches_the_numpy_oracle_ur5(use_residual: bool) -> None:
    ur5 = load_robot("ur5")
    pair = [DistancePair("ee_ball", RobotPrimitive("point", "tool0"), _ball())]
    target = np.array([0.12, 0.33, 0.45])
    ctrl = Controller(ur5, mode="torque", task=PositionTask("tool0", target), kp=16.0, kd=8.0, limits="none",
                      constraints=[DistanceConstraint("ee_ball", pair, d_safe=0.22, eta_d=8.0, eta_p=4.0,
                                                      use_residual=use_residual)])
    kin = Kinematics(ur5.model)
    oracle = TorqueController(AccelerationController(6, kp=16.0, kd=8.0), PinocchioDynamics(ur5.model))
    rng = np.random.default_rng(1)
    active = 0
    for _ in range(40):
        q, v, t = ur5.q0 + rng.normal(0, 0.5, 6), rng.normal(0, 1.0, 6), rng.uniform(0, 3)
        kin.update(q, v)
        terms = distance_terms(kin, pair, t=t, second_order=True)
        rows = second_order_rows(terms, v, eta_d=8.0, eta_p=4.0, d_safe=SafeDistance(0.22).squared(),
                                 use_residual=use_residual)
        task = position_task(kin, "tool0", target, second_order=True)
        tau0 = oracle.step(task, q, v, rows=[rows])
        tau = ctrl.step(q, v, t)
        active += bool(np.abs(oracle.inner.last_result.z).max() > 1e-9)
        assert np.allclose(tau, tau0, rtol=1e-6, atol=1e-6 * (1 + np.abs(tau0).max()))
        assert np.allclose(ctrl.last_task_error, task.e, atol=1e-12)
    assert active >= 5  # the row binds in part of the samples: the comparison covers the constraint


def _talos_scene(kin: Kinematics) -> tuple[list, list]:
    hand = RobotPrimitive("point", HAND, [-0.12, 0.0, 0.0])
    table = StaticObstacle("plane", plane_state([0, 0, 0.75], [0, 0, 1]).value)
    pairs = [
        DistancePair("plane_x", hand, StaticObstacle("plane", plane_state([0.3, 0, 0], [1, 0, 0]).value)),
        DistancePair("torso_arm", RobotPrimitive("point", HAND), RobotPrimitive("line", "torso_2_link", axis="z")),
    ]
    return [DistancePair("task", hand, table)], pairs


def test_velocity_step_matches_the_numpy_oracle_talos() -> None:
    robot = load_robot("talos_upper_body")
    m = robot.model
    kin = Kinematics(m)
    task_pair, pairs = _talos_scene(kin)
    cones = joint_cone_sites(m)
    cons = [TiltCone("tilt", HAND, phi_safe=0.1, axis="x", reference=(0, 0, 1), eta=1.0),
            DistanceConstraint("plane_x", pairs[:1], d_safe=0.01, eta=1.0),
            DistanceConstraint("torso_arm", pairs[1:], d_safe=0.07, eta=1.0),
            JointLimitCones("joint_limit", cones, m, eta=1.0)]
    ctrl = Controller(robot, mode="velocity", task=DistanceTask(task_pair[0], 0.0), constraints=cons, eta=0.36,
                      damping=0.01, limits="none")
    oracle = VelocityController(m.nv, eta=0.36, damping=0.01)
    rng = np.random.default_rng(3)
    for _ in range(25):
        q = robot.q0 + rng.normal(0, 0.3, m.nq)
        kin.update(q)
        dist = distance_terms(kin, pairs, second_order=False)
        tilt = tilt_cone(kin, HAND, phi_safe=0.1, axis="x", reference=(0, 0, 1), name="tilt")
        cone = joint_limit_cones(kin, cones=cones)
        terms = concatenate([tilt, dist, cone])
        ds = np.r_[0.0, 0.01, 0.07 ** 2, np.zeros(cone.k)]
        rows = first_order_rows(terms, eta=1.0, d_safe=ds)
        task = distance_task(distance_terms(kin, task_pair), 0.0)
        u0 = oracle.step(task, rows=[rows])
        u = ctrl.step(q)
        assert np.allclose(u, u0, atol=1e-6 * (1 + np.abs(u0).max()))
        mons = {mo.names[0]: mo for mo in ctrl.last_monitors}
        assert np.isclose(mons["torso_arm"].value[0], np.sqrt(dist.d[1]), atol=1e-12)


def _random_qp(rng: np.random.Generator, n: int, k: int) -> tuple:
    Jt = rng.normal(size=(4, 3 + n))
    jets = np.vstack([Jt, rng.normal(size=(k, 3 + n))])
    rp = RowParameters(np.full(k, 1.0), np.zeros(k), np.zeros((3, k)), np.ones(k), np.ones(k, bool),
                       [f"r{i}" for i in range(k)])
    return jets, rp


def test_jet_qp_matches_quadprog_with_box_rows_and_equalities() -> None:
    rng = np.random.default_rng(5)
    n, k = 7, 6
    solved = 0
    for trial in range(200):
        jets, rp = _random_qp(rng, n, k)
        qp = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.1)
        lo, hi = -rng.uniform(0.5, 2, n), rng.uniform(0.5, 2, n)
        C, c = rng.normal(size=(2, n)), rng.uniform(0.0, 1.0, 2)
        E, f = (rng.normal(size=(1, n)), rng.normal(size=1) * 0.1) if trial % 2 else (None, None)
        x = qp.solve(jets, 4, np.zeros(4), rp, lower=lo, upper=hi, C=C, c=c, c_names=["c0", "c1"], E=E, f=f)
        assert np.all(np.isfinite(x))
        if qp.last_braking:  # the rows cannot all hold: quadprog must agree that the QP is infeasible
            with pytest.raises(ValueError):
                _quadprog(qp.problem())
            continue
        ref = _quadprog(qp.problem())
        assert np.allclose(x, ref, atol=1e-7)
        solved += qp.last_backend == "active_set"
    assert solved > 150


def _quadprog(p) -> np.ndarray:
    """quadprog on a QPProblem (equalities first), independent of JetQP's row layout."""
    n = p.n
    rows, rhs = [], []
    fin = np.isfinite(p.u)
    rows.append(-p.C[fin])
    rhs.append(-p.u[fin])
    for sgn, b in ((1.0, p.lb), (-1.0, p.ub)):
        i = np.flatnonzero(np.isfinite(b))
        E = np.zeros((i.size, n))
        E[np.arange(i.size), i] = sgn
        rows.append(E)
        rhs.append(sgn * b[i])
    meq = p.A.shape[0]
    Cm = np.vstack([p.A] + rows) if meq else np.vstack(rows)
    bm = np.concatenate([p.b] + rhs) if meq else np.concatenate(rhs)
    return quadprog.solve_qp(p.H, -p.g, Cm.T, bm, meq)[0]


def test_infeasible_rows_are_relaxed_and_named() -> None:
    n = 3
    jets = np.zeros((1 + 2, 3 + n))
    jets[0, 3:] = [1.0, 0.0, 0.0]
    jets[0, 0] = 1.0
    jets[1, 3:] = [1.0, 0.0, 0.0]  # d1 = 0 + q1 dt: q̇1 >= 1 (eta d̃ = -1)
    jets[1, 0] = -1.0
    jets[2, 3:] = [-1.0, 0.0, 0.0]  # q̇1 <= -1: contradicts the row above
    jets[2, 0] = -1.0
    rp = RowParameters(np.ones(2), np.zeros(2), np.zeros((3, 2)), np.ones(2), np.zeros(2, bool), ["up", "down"])
    qp = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.01, relax=SlackOptions(weight=1e3))
    x = qp.solve(jets, 1, np.zeros(1), rp)
    assert np.all(np.isfinite(x)) and not qp.last_braking  # relaxed in compiled code, the task kept
    assert set(qp.last_relaxed) & {"up", "down"}
    from wbcvfi.control.qp import QPSolver

    ref = QPSolver(n, relax=SlackOptions(weight=1e3)).solve(qp.problem())  # ProxQP's slack relaxation
    assert np.allclose(x, ref.x, atol=1e-5) and set(ref.relaxed) == set(qp.last_relaxed)


def test_joint_limits_held_by_default_velocity_and_torque() -> None:
    ur5 = load_robot("ur5")
    m = ur5.model
    far = PositionTask("tool0", [2.0, 0.0, 0.3])  # out of reach: the arm runs into its limits
    q0 = ur5.q0.copy()
    q0[0] = m.upperPositionLimit[0] - 0.2
    for mode in ("velocity", "torque"):
        ctrl = Controller(ur5, mode=mode, task=far, eta=5.0, kp=50.0, kd=15.0)
        plant = VelocityPlant(ur5, q0, dt=0.01) if mode == "velocity" else TorquePlant(ur5, q0, dt=0.002)
        vmax = np.asarray(m.velocityLimit)
        worst_q = worst_v = 0.0
        for _ in range(300):
            s = plant.state
            u = ctrl.step(s.q, s.v if mode == "torque" else None, s.t)
            assert np.all(np.isfinite(u))
            plant.step(u)
            q, v = plant.state.q, plant.state.v
            worst_q = max(worst_q, float(np.max(np.maximum(q - m.upperPositionLimit, m.lowerPositionLimit - q))))
            worst_v = max(worst_v, float(np.max(np.abs(v) - vmax)))
        assert worst_q <= 1e-6, (mode, worst_q)
        assert worst_v <= 1e-6, (mode, worst_v)
    # limits: none lets the same task drive the joints past them (so the checks above can fail)
    ctrl = Controller(ur5, mode="velocity", task=far, eta=5.0, limits="none")
    plant = VelocityPlant(ur5, q0, dt=0.01)
    worst = 0.0
    for _ in range(300):
        plant.step(ctrl.step(plant.state.q))
        q = plant.state.q
        worst = max(worst, float(np.max(np.maximum(q - m.upperPositionLimit, m.lowerPositionLimit - q))),
                    float(np.max(np.abs(plant.state.v) - np.asarray(m.velocityLimit))))
    assert worst > 1e-3


def test_joint_limit_gains_are_validated() -> None:
    with pytest.raises(ShapeError, match="JointLimits.gain"):
        JointLimits(gain=float("nan"))
    with pytest.raises(ShapeError, match="valid choices: velocity, acceleration, hierarchical, torque"):
        Controller(load_robot("ur5"), mode="speed", task=PositionTask("tool0", [0.3, 0.3, 0.3]))


def test_bad_state_raises_and_never_returns_nan() -> None:
    ur5 = load_robot("ur5")
    ctrl = Controller(ur5, mode="torque", task=PositionTask("tool0", [0.3, 0.3, 0.3]))
    with pytest.raises(ShapeError, match="NaN"):
        ctrl.step(np.full(6, np.nan), np.zeros(6))
    with pytest.raises(ShapeError, match="needs the joint velocities"):
        ctrl.step(ur5.q0)
    with pytest.raises(ShapeError, match=r"shape \(6,\)"):
        ctrl.step(np.zeros(5), np.zeros(6))
    p = ctrl.build(ur5.q0, np.zeros(6))
    assert p.n == 6 and np.all(np.isfinite(p.lb)) and np.all(np.isfinite(p.ub))


def test_closed_loop_matches_the_oracle_path() -> None:
    """Same closed loop (torque, moving ball, limits off) on the engine and on the numpy oracle: the two
    trajectories agree (both integrate the same ABA plant)."""
    ur5 = load_robot("ur5")
    pair = [DistancePair("ee_ball", RobotPrimitive("point", "tool0"), _ball())]
    target = np.array([0.12, 0.33, 0.45])
    ctrl = Controller(ur5, mode="torque", task=PositionTask("tool0", target), kp=16.0, kd=8.0, limits="none",
                      constraints=[DistanceConstraint("ee_ball", pair, d_safe=0.22, eta_d=8.0, eta_p=4.0)])
    kin = Kinematics(ur5.model)
    oracle = TorqueController(AccelerationController(6, kp=16.0, kd=8.0), PinocchioDynamics(ur5.model))
    p1, p2 = TorquePlant(ur5, ur5.q0, dt=0.002), TorquePlant(ur5, ur5.q0, dt=0.002)
    for _ in range(500):
        s = p2.state
        kin.update(s.q, s.v)
        rows = second_order_rows(distance_terms(kin, pair, t=s.t, second_order=True), s.v, eta_d=8.0, eta_p=4.0,
                                 d_safe=SafeDistance(0.22).squared())
        p2.step(oracle.step(position_task(kin, "tool0", target, second_order=True), s.q, s.v, rows=[rows]))
        p1.step(ctrl.step(p1.state.q, p1.state.v, p1.state.t))
    assert np.allclose(p1.state.q, p2.state.q, atol=1e-6)


def test_non_finite_rows_are_named() -> None:
    ur5 = load_robot("ur5")

    bad = DistanceConstraint("bad_ball", [DistancePair("bad_ball", RobotPrimitive("point", "tool0"),
                                                       SinusoidalLinearObstacle([np.nan, 0, 0]))], d_safe=0.1)
    ctrl = Controller(ur5, mode="velocity", task=PositionTask("tool0", [0.3, 0.3, 0.3]), constraints=[bad])
    with pytest.raises((NonFiniteError, ShapeError), match="bad_ball|NaN"):
        ctrl.step(ur5.q0)


@pytest.mark.parametrize("experiment, case, steps", [("cup_on_table_velocity", "cqp", 60),
                                                     ("sovfi_dynamic_obstacle", "sovfi", 40),
                                                     ("cup_on_table_torque", "cqp", 40),
                                                     ("bimanual_cdts", "cqp", 30)])
def test_shipped_experiments_engine_matches_the_numpy_oracle(experiment: str, case: str, steps: int) -> None:
    """Along the engine's own closed loop, every command equals the numpy oracle's at the same state
    (compiled rows vs the numpy row functions, compiled QP assembly and active set vs ProxQP)."""
    from pathlib import Path

    from wbcvfi.engine.oracle import NumpyOracle
    from wbcvfi.runner.config import expand_cases, load_experiment
    from wbcvfi.runner.loop import _controller
    from wbcvfi.runner.scene import build_scene

    path = Path(__file__).resolve().parents[1] / "experiments" / f"{experiment}.yaml"
    cfg = expand_cases(load_experiment(path), file=str(path))[case]
    scene = build_scene(cfg)
    ctrl, mode = _controller(cfg, scene)
    oracle = NumpyOracle(ctrl)
    dt = cfg["time"]["dt"]
    plant = VelocityPlant(scene.robot, scene.q0, dt=dt) if mode == "velocity" else TorquePlant(scene.robot, scene.q0, dt=dt)
    worst = 0.0
    for _ in range(steps):
        s = plant.state
        v = s.v if mode == "torque" else None
        u = ctrl.step(s.q, v, s.t)
        u0 = oracle.step(s.q, v, s.t)
        worst = max(worst, float(np.abs(u - u0).max() / (1.0 + np.abs(u0).max())))
        plant.step(u)
    assert worst < 1e-6, worst


def test_joint_limit_report_against_hand_computed_violations() -> None:
    from wbcvfi.engine.limits import joint_limit_report

    ur5 = load_robot("ur5")
    m = ur5.model
    T = 5
    q = np.zeros((T, 6))
    v = np.zeros((T, 6))
    tau = np.zeros((T, 6))
    q[2, 0] = m.upperPositionLimit[0] + 0.3
    v[3, 1] = -(m.velocityLimit[1] + 0.5)
    tau[4, 4] = m.effortLimit[4] + 2.0
    rep = joint_limit_report(m, q, v, tau)
    names = [m.names[j] for j in range(1, m.njoints)]
    assert list(rep) == names
    assert np.isclose(rep[names[0]]["position"], 0.3) and rep[names[1]]["position"] == 0.0
    assert np.isclose(rep[names[1]]["velocity"], 0.5) and np.isclose(rep[names[4]]["effort"], 2.0)
    assert joint_limit_report(m, q, v)[names[4]]["effort"] is None


@pytest.mark.parametrize("name, frame", [("ur5", "tool0"), ("talos", "gripper_left_base_link")])
def test_world_point_jets_match_pinocchio(name: str, frame: str) -> None:
    """RowProgram.point_jets (coal's witness points as body-fixed points) vs Pinocchio's joint Jacobian,
    velocity and classical acceleration (free-flyer included)."""
    import pinocchio as pin

    from wbcvfi.vfi import point_state
    from wbcvfi.vfi.compiled import RowProgram

    robot = load_robot(name)
    m = robot.model
    d = m.createData()
    prog = RowProgram(Kinematics(m)).add_pairs([DistancePair("x", RobotPrimitive("point", frame),
                                                             StaticObstacle("point", point_state([0.1, 0.2, 0.3]).value))])
    rng = np.random.default_rng(2)
    for _ in range(3):
        q = pin.randomConfiguration(m, np.maximum(m.lowerPositionLimit, -2), np.minimum(m.upperPositionLimit, 2))
        v = rng.normal(size=m.nv)
        prog.jets(q, v)
        pin.forwardKinematics(m, d, q, v, np.zeros(m.nv))
        pin.computeJointJacobians(m, d, q)
        joints = np.array([m.frames[m.getFrameId(frame)].parentJoint, 1, m.njoints - 1])
        pts = np.array([d.oMi[int(j)].translation + d.oMi[int(j)].rotation @ rng.normal(0, 0.1, 3) for j in joints])
        jets = prog.point_jets(pts, joints)
        for s, j in enumerate(joints):
            r = pts[s] - d.oMi[int(j)].translation
            Jj = pin.getJointJacobian(m, d, int(j), pin.LOCAL_WORLD_ALIGNED)
            vel = pin.getVelocity(m, d, int(j), pin.LOCAL_WORLD_ALIGNED)
            acc = pin.getClassicalAcceleration(m, d, int(j), pin.LOCAL_WORLD_ALIGNED)
            assert np.allclose(jets[s, :, 3:], Jj[:3] - np.cross(r, Jj[3:].T).T, atol=1e-12)
            assert np.allclose(jets[s, :, 1], vel.linear + np.cross(vel.angular, r), atol=1e-12)
            pdd = acc.linear + np.cross(acc.angular, r) + np.cross(vel.angular, np.cross(vel.angular, r))
            assert np.allclose(jets[s, :, 2], pdd, atol=1e-11)


def test_hierarchical_matches_the_numpy_two_level_controller() -> None:
    """mode='hierarchical' (3.5)-(3.6) vs HierarchicalController (numpy, ProxQP) with a VFI row binding."""
    from wbcvfi.control.controllers import HierarchicalController

    ur5 = load_robot("ur5")
    pair = [DistancePair("ee_ball", RobotPrimitive("point", "tool0"), _ball())]
    target = np.array([0.12, 0.33, 0.45])
    ctrl = Controller(ur5, mode="hierarchical", task=PositionTask("tool0", target), kp=16.0, kd=8.0,
                      limits="none", hierarchy_alpha=2.0,
                      constraints=[DistanceConstraint("ee_ball", pair, d_safe=0.22, eta_d=8.0, eta_p=4.0)])
    oracle = HierarchicalController(6, kp=16.0, kd=8.0, alpha=2.0)
    kin = Kinematics(ur5.model)
    rng = np.random.default_rng(4)
    for _ in range(20):
        q, v, t = ur5.q0 + rng.normal(0, 0.5, 6), rng.normal(0, 1.0, 6), rng.uniform(0, 3)
        kin.update(q, v)
        rows = second_order_rows(distance_terms(kin, pair, t=t, second_order=True), v, eta_d=8.0, eta_p=4.0,
                                 d_safe=SafeDistance(0.22).squared())
        a0 = oracle.step(position_task(kin, "tool0", target, second_order=True), v, rows=[rows])
        a = ctrl.step(q, v, t)
        assert np.allclose(a, a0, atol=1e-6 * (1 + np.abs(a0).max()))
    with pytest.raises(ShapeError, match="acceleration-level"):
        Controller(ur5, mode="velocity", task=PositionTask("tool0", target), hierarchy_alpha=1.0)


def test_safety_rows_win_over_the_task_when_the_rows_cannot_all_hold() -> None:
    """A safety row asking q̇1 >= 2 against the box q̇1 <= 1: without relaxation of safety rows the engine
    gives up the task, brakes within the box and reports the violated row by name."""
    n = 2
    jets = np.zeros((2 + 1, 3 + n))
    jets[0, 3:], jets[1, 3:] = [1.0, 0.0], [0.0, 1.0]
    jets[0, 0], jets[1, 0] = -5.0, 0.3  # the task pulls q̇1 down and q̇2 somewhere
    jets[2, 3:] = [1.0, 0.0]
    jets[2, 0] = -2.0  # d = -2, eta 1: q̇1 >= 2
    rp = RowParameters(np.ones(1), np.zeros(1), np.zeros((3, 1)), np.ones(1), np.ones(1, bool), ["wall"])
    qp = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.01, relax=SlackOptions(weight=1e3))
    x = qp.solve(jets, 2, np.zeros(2), rp, lower=np.full(2, -1.0), upper=np.full(2, 1.0))
    assert qp.last_braking and "wall" in qp.last_relaxed and qp.braking_count == 1
    assert np.isclose(x[0], 1.0, atol=1e-6)  # as close to the safety row as the box allows
    assert np.isclose(x[1], 0.0, atol=1e-6)  # the task is given up: no motion it asked for


@pytest.mark.parametrize("name", ["ur5", "talos_upper_body", "talos", "mobile_diffdrive_ur5"])
def test_joint_limit_boxes_equal_the_library_bounds(name: str) -> None:
    """JointLimits' cached boxes vs the library's velocity_bounds / position_acceleration_bounds (4.1), (4.6)."""
    import pinocchio as pin

    from wbcvfi.vfi.joint_limits import _velocity_limit, position_acceleration_bounds, velocity_bounds

    robot = load_robot(name)
    m = robot.model
    lim = JointLimits(gain=3.0, eta_d=9.0, eta_p=16.0, velocity_gain=40.0)
    rng = np.random.default_rng(6)
    for _ in range(5):
        q = pin.randomConfiguration(m, np.maximum(m.lowerPositionLimit, -3), np.minimum(m.upperPositionLimit, 3))
        v = rng.normal(size=m.nv)
        lo, hi = lim.velocity_box(m, q)
        l0, h0 = velocity_bounds(m, q, gain=3.0)
        assert np.array_equal(np.isfinite(lo), np.isfinite(l0)) and np.allclose(lo[np.isfinite(lo)], l0[np.isfinite(l0)])
        assert np.allclose(hi[np.isfinite(hi)], h0[np.isfinite(h0)])
        lo, hi = lim.acceleration_box(m, q, v)
        l0, h0 = position_acceleration_bounds(m, q, v, eta1=9.0, eta2=16.0)
        vmax = _velocity_limit(m)
        l0, h0 = np.maximum(l0, 40.0 * (-vmax - v)), np.minimum(h0, 40.0 * (vmax - v))
        fin = np.isfinite(l0)
        assert np.array_equal(np.isfinite(lo), fin) and np.allclose(lo[fin], l0[fin]) and np.allclose(hi[fin], h0[fin])


def test_warm_up_leaves_the_command_and_counters_unchanged():
    """Controller.warm_up (what the runner calls before its timed loop, to load the compiled kernels): a
    discarded step at the initial state; the next step's command is a cold controller's there, the QP's
    fallback/braking counters untouched."""
    from wbcvfi.runner.config import expand_cases, load_experiment
    from wbcvfi.runner.loop import _controller
    from wbcvfi.runner.scene import build_scene

    path = "experiments/cup_on_table_torque.yaml"
    cfg = expand_cases(load_experiment(path), file=path)["cqp"]
    scene = build_scene(cfg)
    cold, _ = _controller(cfg, scene)
    warm, _ = _controller(cfg, build_scene(cfg))
    q0, v0 = scene.q0, np.zeros(warm.n)
    for c in (cold, warm):
        c.enforced = {x.name for x in c.constraints}
    warm.warm_up(q0, v0, 0.0)
    assert warm.qp.braking_count == 0 and warm.qp.fallback_count == 0
    np.testing.assert_allclose(warm.step(q0, v0, 0.0), cold.step(q0, v0, 0.0), rtol=0, atol=1e-12)


def test_braking_with_slacks_on_the_rows_near_the_brake_equals_the_full_slack_qp() -> None:
    """When the rows cannot all hold, JetQP first gives slacks only to the rows that the braking command
    (nearly) violates; on infeasible QPs with many far rows its answer is quadprog's on the slack QP in
    which every row has a slack (cost ||u − u_b||² + Σ w s + ½ Σ s², w = 1e4 for safety rows)."""
    rng = np.random.default_rng(11)
    n, k, checked = 6, 40, 0
    for trial in range(60):
        jets = np.vstack([rng.normal(size=(3, 3 + n)), np.zeros((k, 3 + n))])
        J = rng.normal(size=(k, n))
        jets[3:, 3:] = J
        jets[3:, 0] = rng.uniform(0.5, 3.0, k)  # far rows: d̃ > 0, eta d̃ ≥ −J q̇ holds near q̇ = 0
        jets[3, 3:], jets[4, 3:] = np.eye(n)[0], -np.eye(n)[0]  # q̇1 ≥ 1 and q̇1 ≤ −1: contradictory
        jets[3, 0] = jets[4, 0] = -1.0
        rp = RowParameters(np.ones(k), np.zeros(k), np.zeros((3, k)), np.ones(k), np.ones(k, bool),
                           [f"r{i}" for i in range(k)])
        qp = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.1)
        ub = rng.normal(size=n) * 0.1
        qp.brake = ub
        lo, hi = np.full(n, -2.0), np.full(n, 2.0)
        x = qp.solve(jets, 3, np.zeros(3), rp, lower=lo, upper=hi)
        assert qp.last_braking and {"r0", "r1"} & set(qp.last_relaxed)
        # the full slack QP in (u, s), by quadprog
        C, b = jets[3:, 3:], -jets[3:, 0]  # rows J q̇ ≥ −eta d̃
        H = np.zeros((n + k, n + k))
        H[:n, :n], H[n:, n:] = 2.0 * np.eye(n), np.eye(k)
        g = np.concatenate([-2.0 * ub, np.full(k, 1e4)])
        A = np.vstack([np.hstack([C, np.eye(k)]), np.hstack([np.zeros((k, n)), np.eye(k)]),
                       np.hstack([np.eye(n), np.zeros((n, k))]), np.hstack([-np.eye(n), np.zeros((n, k))])])
        bb = np.concatenate([b, np.zeros(k), lo, -hi])
        ref = quadprog.solve_qp(H, -g, A.T, bb, 0)[0]
        assert np.abs(x - ref[:n]).max() < 1e-6
        checked += 1
    assert checked == 60


def test_switched_off_rows_never_constrain_even_after_being_on() -> None:
    """Rows switched off (``off``) are skipped by the assembly; a row that was on (its column of Cq written) and is
    off the next step must not constrain it: the answer is quadprog's on the problem without those rows, and the
    inspected QP (problem()) shows them as zero rows without bound, also on the ProxQP fallback path."""
    rng = np.random.default_rng(21)
    n, k = 5, 8
    jets, rp = _random_qp(rng, n, k)
    jets[4:, 0] = -0.1  # every row asks J q̇ ≥ 0.1
    qp = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.1)
    lo, hi = np.full(n, -3.0), np.full(n, 3.0)
    qp.solve(jets, 4, np.zeros(4), rp, lower=lo, upper=hi)  # all on: every column written
    off = np.zeros(k, bool)
    off[::2] = True
    for backend in ("active_set", "proxqp"):
        qp.backend = backend
        x = qp.solve(jets, 4, np.zeros(4), rp, lower=lo, upper=hi, off=off)
        p = qp.problem()
        assert np.array_equal(p.C[:k][off], np.zeros((off.sum(), n))) and np.all(np.isinf(p.u[:k][off]))
        keep = np.r_[np.arange(4), 4 + np.flatnonzero(~off)]
        ref_qp = JetQP(n, order=1, task_gains=(1.0, 0.0), damping=0.1)
        ref_qp.solve(jets[keep], 4, np.zeros(4), rp.subset(~off), lower=lo, upper=hi, solve=False)
        ref = _quadprog(ref_qp.problem())
        assert np.abs(x - ref).max() < 1e-6, backend
        assert (jets[4:, 3:][off] @ x < 0.1 - 1e-3).any()  # the off rows would have constrained it


def test_monitors_of_constraints_not_enforced_are_those_of_the_step_state() -> None:
    """The monitors of external constraints not enforced are computed when read, outside the step: still at that
    step's (q, v, t), even after the kinematics moved on, and equal to coal's own distances there."""
    from wbcvfi.runner.config import expand_cases, load_experiment
    from wbcvfi.runner.loop import _controller
    from wbcvfi.runner.scene import build_scene

    path = ROOT / "experiments" / "sovfi_dynamic_obstacle.yaml"
    cfg = expand_cases(load_experiment(path), file=str(path))["no_vfi"]
    scene = build_scene(cfg)
    ctrl, _ = _controller(cfg, scene)
    ctrl.enforced = set()
    rng = np.random.default_rng(2)
    q1, v1, t1 = scene.q0 + rng.normal(0, 0.2, 6), rng.normal(0, 0.5, 6), 0.4
    ctrl.step(q1, v1, t1)
    scene.kin.update(scene.q0 + 0.5, np.zeros(6))  # the kinematics moves on before the monitors are read
    mons = {c.name: m for c, m in zip(scene.constraints, ctrl.last_monitors)}
    coal = [c for c in scene.constraints if c.kind == "coal"]
    assert coal
    scene.kin.update(q1, v1)
    for c in coal:
        exact = c.pairs.distances(scene.kin, t1)
        m = mons[c.name]
        flags = np.ones(len(exact), bool) if m.exact is None else m.exact
        assert flags.any()
        assert np.allclose(m.value[flags], exact[flags], atol=1e-12)
        assert np.all(m.value[~flags] <= exact[~flags] + 1e-12)  # broad-phase lower bounds where not exact


def test_compiled_monitors_read_after_the_step_are_those_of_the_step_state() -> None:
    """The compiled constraints' monitors are built when read (engine/deferred.py): after the row program was
    evaluated elsewhere and the caller's q array was overwritten, they are still the step's values: the numpy
    oracle's distances (distance_terms), tilt angle (tilt_cone) and the joints' clearances computed from q."""
    robot = load_robot("talos_upper_body")
    m = robot.model
    kin = Kinematics(m)
    _, pairs = _talos_scene(kin)
    cones = joint_cone_sites(m)
    cons = [TiltCone("tilt", HAND, phi_safe=0.1, axis="x", reference=(0, 0, 1)),
            DistanceConstraint("plane_x", pairs[:1], d_safe=0.01),
            DistanceConstraint("torso_arm", pairs[1:], d_safe=0.07),
            JointLimitCones("joint_limit", cones, m)]
    ctrl = Controller(robot, mode="velocity", task=PositionTask(HAND, [0.4, 0.3, 0.9]), constraints=cons,
                      limits="none")
    rng = np.random.default_rng(5)
    for enforced in ({"tilt", "plane_x", "torso_arm", "joint_limit"}, {"tilt"}, set()):
        ctrl.enforced = enforced
        q = robot.q0 + rng.normal(0, 0.3, m.nq)
        q1 = q.copy()
        ctrl.step(q)
        q[:] = robot.q0  # the caller reuses its array, the program is evaluated at another state
        ctrl.program.jets(robot.q0 + 0.4)
        mons = {mo.names[0]: mo for mo in ctrl.last_monitors}
        kin.update(q1)
        dist = distance_terms(kin, pairs, second_order=False)
        assert mons["plane_x"].value[0] == pytest.approx(dist.d[0], abs=1e-12)
        assert mons["torso_arm"].value[0] == pytest.approx(np.sqrt(dist.d[1:].min()), abs=1e-12)
        tilt = tilt_cone(kin, HAND, phi_safe=0.1, axis="x", reference=(0, 0, 1), name="tilt")
        f = (2.0 - 2.0 * np.cos(0.1)) - tilt.d[0]  # margin row f_safe - f, f = 2 - 2 cos(phi) (4.29)
        assert mons["tilt"].value[0] == pytest.approx(np.arccos(1.0 - f / 2.0), abs=1e-9)
        iq = [c.idx_q for c in cones]
        clear = np.minimum(q1[iq] - m.lowerPositionLimit[iq], m.upperPositionLimit[iq] - q1[iq])
        jl = [mo for mo in ctrl.last_monitors if mo.names[0].startswith("joint_limit_")][0]
        assert np.array_equal(jl.value, clear)
        if "torso_arm" in enforced:  # the closest robot point is one QP row, named after its constraint
            assert ctrl.last_row_names["torso_arm"] == ["torso_arm"] and ctrl.last_row_jets["torso_arm"].shape[0] == 1
            assert ctrl.last_row_names["joint_limit"] == jl.names


def test_enforced_external_monitors_built_when_read_are_those_of_the_step() -> None:
    """An enforced external constraint with the default monitor (``monitor_from_rows``) gets its monitor when
    ``last_monitors`` is read (deferred.RowsMonitor): after the caller's q array and the kinematics moved on it
    is still the step's, the numpy oracle's distances at the step's q; its QP rows carry the monitor's names;
    with its own ``monitor`` function the monitor is built in the step (that function may read anything)."""
    robot = load_robot("talos_upper_body")
    m = robot.model
    kin = Kinematics(m)
    _, pairs = _talos_scene(kin)
    terms = lambda k, t, so: distance_terms(k, pairs[1:], second_order=so)  # noqa: E731
    ext = ExternalConstraint("arm_ext", terms, d_safe=0.07)
    ext.names = [p.name for p in pairs[1:]]
    calls = []
    own = ExternalConstraint("arm_own", terms, d_safe=0.07, monitor=lambda d, q: calls.append(1) or Monitor(
        ["arm_own"], d[:1].copy(), np.zeros(1), np.zeros(1), "m2"))
    assert ext.monitor_from_rows and not own.monitor_from_rows
    ctrl = Controller(robot, mode="velocity", task=PositionTask(HAND, [0.4, 0.3, 0.9]), constraints=[ext, own],
                      limits="none", kinematics=kin)
    rng = np.random.default_rng(11)
    q = robot.q0 + rng.normal(0, 0.3, m.nq)
    q1 = q.copy()
    ctrl.step(q)
    assert calls == [1]  # (built in the step)
    q[:] = robot.q0
    kin.update(robot.q0 + 0.4)
    assert type(ctrl._monitors[0]).__name__ == "RowsMonitor"  # (not built yet)
    mon = ctrl.last_monitors[0]
    ref = distance_terms(Kinematics(m).update(q1), pairs[1:], second_order=False)
    assert np.allclose(mon.value, ref.d, atol=1e-12) and mon.names == ext.names
    assert np.allclose(mon.violation, np.maximum(0.0, 0.07 - ref.d), atol=1e-12)
    assert ctrl.last_row_names["arm_ext"] == ext.names


def test_enforced_subsets_give_the_numpy_oracle_rows_in_constraint_order() -> None:
    """Enforced subsets with gaps (the engine's row blocks, engine/plan.py): the QP rows are those of the enforced
    constraints in the constraints' order, each constraint's row jets are the numpy oracle's (distance_terms,
    tilt_cone, joint_limit_cones: d and J; the closest torso-arm point) and the command is the oracle's."""
    robot = load_robot("talos_upper_body")
    m = robot.model
    kin = Kinematics(m)
    task_pair, pairs = _talos_scene(kin)
    wall = DistancePair("plane_y", RobotPrimitive("point", HAND), StaticObstacle("plane", plane_state(
        [0, 0.42, 0], [0, -1, 0]).value))
    arm = [DistancePair("torso_arm", RobotPrimitive("point", f), RobotPrimitive("line", "torso_2_link", axis="z"))
           for f in ("arm_left_4_link", HAND)]
    cones = joint_cone_sites(m)
    cons = [TiltCone("tilt", HAND, phi_safe=0.1, axis="x", reference=(0, 0, 1), eta=1.0),
            DistanceConstraint("plane_x", pairs[:1], d_safe=0.01, eta=1.0),
            DistanceConstraint("plane_y", [wall], d_safe=0.01, eta=1.0),
            DistanceConstraint("torso_arm", arm, d_safe=0.07, eta=1.0),
            JointLimitCones("joint_limit", cones, m, eta=1.0)]
    ctrl = Controller(robot, mode="velocity", task=DistanceTask(task_pair[0], 0.0), constraints=cons, eta=0.36,
                      damping=0.01, limits="none")
    oracle = VelocityController(m.nv, eta=0.36, damping=0.01)
    rng = np.random.default_rng(8)
    subsets = [{"tilt", "plane_y", "joint_limit"}, {"plane_x", "plane_y", "torso_arm"}, {"joint_limit"},
               {"tilt", "plane_x", "plane_y", "torso_arm", "joint_limit"}, set()]
    for i in range(15):
        enforced = subsets[i % len(subsets)]
        ctrl.enforced = enforced
        q = robot.q0 + rng.normal(0, 0.3, m.nq)
        kin.update(q)
        d_arm = distance_terms(kin, arm)
        terms = {"tilt": tilt_cone(kin, HAND, phi_safe=0.1, axis="x", reference=(0, 0, 1), name="tilt"),
                 "plane_x": distance_terms(kin, pairs[:1]), "plane_y": distance_terms(kin, [wall]),
                 "torso_arm": d_arm.select([int(np.argmin(d_arm.d))]),
                 "joint_limit": joint_limit_cones(kin, cones=cones)}
        safe = {"tilt": 0.0, "plane_x": 0.01, "plane_y": 0.01, "torso_arm": 0.07 ** 2, "joint_limit": 0.0}
        order = [c.name for c in cons if c.name in enforced]
        rows = [first_order_rows(terms[nm], eta=1.0, d_safe=safe[nm]) for nm in order]
        u0 = oracle.step(distance_task(distance_terms(kin, task_pair), 0.0), rows=rows)
        u = ctrl.step(q)
        assert np.allclose(u, u0, atol=1e-6 * (1 + np.abs(u0).max()))
        jets = ctrl.last_row_jets
        assert list(jets) == order and list(ctrl.last_row_names) == order
        for nm in order:
            assert np.allclose(jets[nm][:, 0], terms[nm].d, atol=1e-12)
            assert np.allclose(jets[nm][:, 3:], terms[nm].J, atol=1e-10)
        names = ctrl.build(q).names or []
        assert names == [x for nm in order for x in ctrl.last_row_names[nm]]
        assert len(names) == sum(terms[nm].k for nm in order)


def test_effort_rows_and_mass_matrix_against_pinocchio() -> None:
    """JointLimits.effort_rows: C q̈ ≤ c holds exactly where |M q̈ + n| ≤ τ_max holds (both sides, each limited
    coordinate, named), with (M, n) of PinocchioDynamics equal to Pinocchio's symmetric CRBA matrix and RNEA bias
    (checked against pinocchio.computeAllTerms, which fills M's upper triangle, and the full RNEA)."""
    import pinocchio as pin

    from wbcvfi.engine.limits import JointLimits

    talos = load_robot("talos_upper_body")
    m = talos.model
    dyn, data = PinocchioDynamics(m), m.createData()
    rng = np.random.default_rng(4)
    tmax = np.asarray(m.effortLimit)
    lim = np.flatnonzero(np.isfinite(tmax) & (tmax > 0) & (tmax < 1e10))
    assert lim.size == m.nv
    for _ in range(20):
        q, v = pin.randomConfiguration(m), rng.normal(size=m.nv)
        M, nle = dyn.mass_and_bias(q, v)
        pin.computeAllTerms(m, data, q, v)
        Mu = np.triu(data.M)
        assert np.array_equal(M, M.T) and np.allclose(M, Mu + np.triu(Mu, 1).T, rtol=0, atol=1e-12)
        assert np.allclose(nle, data.nle, rtol=0, atol=1e-10)
        a = rng.normal(size=m.nv) * 20.0
        assert np.allclose(M @ a + nle, pin.rnea(m, data, q, v, a), atol=1e-9)
        C, c, names = JointLimits().effort_rows(m, M, nle)
        assert names == [f"effort_upper:{i}" for i in lim] + [f"effort_lower:{i}" for i in lim]
        tau = M @ a + nle
        assert np.array_equal(C @ a <= c, np.r_[tau[lim] <= tmax[lim], -tau[lim] <= tmax[lim]])
        assert np.allclose(c - C @ a, np.r_[tmax[lim] - tau[lim], tmax[lim] + tau[lim]], atol=1e-9)


@pytest.mark.parametrize("mode", ["velocity", "torque"])
def test_the_step_holds_the_box_and_effort_rows_of_the_library(mode: str) -> None:
    """The box and effort rows that the step forms inside the QP's compiled call (JetQP.solve(limits=...)) are the
    library's: Controller.box (the user's bounds, JointLimits' (4.1)/(4.6) boxes, the velocity or acceleration
    limit) and JointLimits.effort_rows with Pinocchio's M and n; the command holds them."""
    import pinocchio as pin

    talos = load_robot("talos_upper_body")
    m = talos.model
    lower = lambda q, v, e: np.full(m.nv, -0.8)  # noqa: E731 (a callable user bound)
    kw = dict(kp=16.0, kd=8.0, acceleration_limit=25.0) if mode == "torque" else dict(velocity_limit=0.9)
    ctrl = Controller(talos, mode=mode, task=PositionTask(HAND, [0.6, 0.5, 1.3]), lower=lower, **kw)
    rng = np.random.default_rng(8)
    held = broken = 0
    for _ in range(40 if mode == "torque" else 4):
        q = rng.uniform(np.maximum(m.lowerPositionLimit, -2), np.minimum(m.upperPositionLimit, 2))  # (seeded)
        v = rng.normal(size=m.nv) if mode == "torque" else None
        u = ctrl.step(q, v)
        u = ctrl.last_acceleration if mode == "torque" else u  # (the QP's variable: q̈, not τ)
        lo, hi, C, c, names = ctrl.qp.last_bounds
        lo0, hi0 = ctrl.box(q, v, ctrl.last_task_error)
        assert np.array_equal(lo, lo0) and np.array_equal(hi, hi0)
        assert np.all(u >= lo0 - 1e-9) and np.all(u <= hi0 + 1e-9)
        if mode == "torque":
            M, nle = PinocchioDynamics(m).mass_and_bias(q, v)
            C0, c0, names0 = JointLimits().effort_rows(m, M, nle)
            assert np.array_equal(C, C0) and np.array_equal(c, c0) and names == names0
            gap = C0 @ u - c0
            if ctrl.qp.last_backend == "braking command (no QP answer)":  # (box and effort rows cannot both hold
                # at this state: the box is held, every effort row the command breaks is reported by name)
                assert {names0[i] for i in np.flatnonzero(gap > 1e-7)} <= set(ctrl.qp.last_relaxed)
                broken += int((gap > 1e-7).any())
            else:
                assert np.all(gap <= 1e-7)
                held += 1
        else:
            assert C is None or C.shape[0] == 0
    if mode == "torque":
        assert held >= 30 and broken >= 1  # (these draws include states where box and effort rows conflict)
