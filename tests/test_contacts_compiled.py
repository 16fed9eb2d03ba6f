"""The compiled multi-contact items (wbcvfi.engine.contacts on wbcvfi.engine.contacts_compiled) on Talos's full
body (free-flyer, 34 DOF) against the numpy oracle (wbcvfi.engine.contacts_numpy, DQ pose Jacobians), Pinocchio's
centre of mass and central finite differences along q(t) = integrate(q, v t) (J q̇ and J̇ q̇), at seeded random
states (numpy's generator)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.dq import algebra as dqa
from wbcvfi.dq.primitives import plane_from_point_normal
from wbcvfi.engine import contacts
from wbcvfi.engine.contacts_compiled import ContactKinematics, numpy_path, pose_error_compiled
from wbcvfi.engine.contacts_numpy import pose_error
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot

HAND, FEET = "gripper_left_fingertip_1_link", ["left_sole_link", "right_sole_link"]
FRAMES = ["left_sole_link", "gripper_left_base_link", "arm_right_7_link"]
SEEDS = [0, 1, 2]
H = 1e-5


@pytest.fixture(scope="module")
def robot():
    return load_robot("talos")


def _state(robot, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A random state near half-sitting: base pose and joints perturbed, a random velocity (numpy's rng)."""
    rng = np.random.default_rng(seed)
    q = robot.reference_configurations["half_sitting"].copy()
    q[:3] += rng.uniform(-0.2, 0.2, 3)
    quat = np.r_[rng.normal(0.0, 0.15, 3), 1.0]
    q[3:7] = quat / np.linalg.norm(quat)
    q[7:] += rng.uniform(-0.2, 0.2, robot.model.nq - 7)
    return q, rng.normal(0.0, 0.5, robot.model.nv)


def _kin(robot, q, v=None) -> Kinematics:
    return Kinematics(robot.model).update(q, v)


def _polygon(robot, q0) -> contacts.SupportPolygon:
    sp = contacts.SupportPolygon(_kin(robot, q0), FEET, [0.2, 0.12], {"hand": HAND})
    sp.vertices()  # the sole corners from the numpy kinematics at q0
    sp.activate(["hand"])
    return sp


def _along(robot, q, v, t):
    return pin.integrate(robot.model, q, v * t)


def _fd(robot, q, v, fn):
    """(central first derivative, central second derivative) of fn along q(t) = integrate(q, v t) at t = 0."""
    fp, f0, fm = (np.asarray(fn(_along(robot, q, v, t)), float) for t in (H, 0.0, -H))
    return (fp - fm) / (2 * H), (fp - 2 * f0 + fm) / H ** 2


def _fd_rate(robot, q, v, fn):
    """d/dt of fn(q(t)) at t = 0, central differences with step 1e-6 (for J̇ q̇ = d/dt (J(q(t)) q̇))."""
    h = 1e-6
    return (np.asarray(fn(_along(robot, q, v, h)), float) - np.asarray(fn(_along(robot, q, v, -h)), float)) / (2 * h)


# ------------------------------------------------------------------------------------------ building blocks
@pytest.mark.parametrize("seed", SEEDS)
def test_com_jet_against_pinocchio(robot, seed):
    q, v = _state(robot, seed)
    m, d = robot.model, robot.model.createData()
    com = ContactKinematics(m).at(q, v).com()
    assert np.allclose(com[:, 0], pin.centerOfMass(m, d, q), atol=1e-12)
    assert np.allclose(com[:, 3:], pin.jacobianCenterOfMass(m, d, q), atol=1e-12)
    pin.centerOfMass(m, d, q, v, np.zeros(m.nv))
    assert np.allclose(com[:, 1], d.vcom[0], atol=1e-12)
    assert np.allclose(com[:, 2], d.acom[0], atol=1e-10)


@pytest.mark.parametrize("seed", SEEDS)
def test_pose_error_against_the_numpy_oracle(seed):
    rng = np.random.default_rng(seed)
    for _ in range(20):
        def pose():
            r = rng.normal(size=4)
            return dqa.mul(dqa.from_translation(rng.normal(size=3)), dqa.from_rotation(r / np.linalg.norm(r)))
        x, ref = pose(), pose()
        assert np.allclose(pose_error_compiled(x, ref), pose_error(x, ref), atol=1e-12)
        assert np.allclose(pose_error_compiled(-x, ref), pose_error(x, ref), atol=1e-12)  # the DQ sign


# ------------------------------------------------------------------------------------------ CoM support, area
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("second_order", [False, True])
def test_com_rows_against_the_numpy_oracle(robot, seed, second_order):
    q, v = _state(robot, seed)
    sp = _polygon(robot, robot.reference_configurations["half_sitting"])
    kin = _kin(robot, q, v if second_order else None)
    got = sp.com_terms(0.02, "com", second_order, kin)
    with numpy_path():
        ref = sp.com_terms(0.02, "com", second_order, kin)
    assert got.names == ref.names and len(got.names) >= 4
    assert np.allclose(got.d, ref.d, atol=1e-12)
    assert np.allclose(got.J, ref.J, atol=1e-11)
    if second_order:
        assert np.allclose(got.Jdot_qdot, ref.Jdot_qdot, atol=1e-10)
    else:
        assert got.Jdot_qdot is None


@pytest.mark.parametrize("seed", SEEDS)
def test_com_rows_against_finite_differences(robot, seed):
    q, v = _state(robot, seed)
    sp = _polygon(robot, robot.reference_configurations["half_sitting"])
    kin = _kin(robot, q, v)
    terms = sp.com_terms(0.02, "com", True, kin)
    d_rate, d_acc = _fd(robot, q, v, lambda qq: sp.com_terms(0.02, "com", False, _kin(robot, qq)).d)
    assert np.allclose(terms.J @ v, d_rate, atol=1e-8)
    assert np.allclose(terms.Jdot_qdot, d_acc, atol=2e-4)
    Jv_rate = _fd_rate(robot, q, v, lambda qq: sp.com_terms(0.02, "com", False, _kin(robot, qq)).J @ v)
    assert np.allclose(terms.Jdot_qdot, Jv_rate, atol=1e-7)


@pytest.mark.parametrize("seed", SEEDS)
def test_area_task_against_the_oracle_and_finite_differences(robot, seed):
    q, v = _state(robot, seed)
    sp = _polygon(robot, robot.reference_configurations["half_sitting"])
    kin = _kin(robot, q, v)
    got = sp.area_task(kin=kin, second_order=True)
    with numpy_path():
        ref = sp.area_task(kin=kin, second_order=True)
    assert np.allclose(got.e, ref.e, atol=1e-13) and np.allclose(got.J, ref.J, atol=1e-12)
    assert np.allclose(got.Jdot_qdot, ref.Jdot_qdot, atol=1e-11)
    rate, acc = _fd(robot, q, v, lambda qq: sp.area_task(kin=_kin(robot, qq)).e)
    assert np.allclose(got.J @ v, rate, atol=1e-9)
    assert np.allclose(got.Jdot_qdot, acc, atol=1e-4)


# ------------------------------------------------------------------------------------------ plane task, equalities
PLANE = plane_from_point_normal([0.45, 0.4, 0.65], [0.0, 0.0, 1.0])


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("frame", FRAMES)
def test_plane_task_against_the_oracle_and_finite_differences(robot, seed, frame):
    q, v = _state(robot, seed)
    kin = _kin(robot, q, v)
    site = kin.site(frame, [0.0, 0.0, -0.16])
    got = contacts.plane_task_terms(kin, site, "z", PLANE, second_order=True)
    with numpy_path():
        ref = contacts.plane_task_terms(kin, site, "z", PLANE, second_order=True)
    assert np.allclose(got.e, ref.e, atol=1e-13) and np.allclose(got.J, ref.J, atol=1e-12)
    assert np.allclose(got.Jdot_qdot, ref.Jdot_qdot, atol=1e-11)
    rate, acc = _fd(robot, q, v, lambda qq: contacts.plane_task_terms(_kin(robot, qq), site, "z", PLANE).e)
    assert np.allclose(got.J @ v, rate, atol=1e-8)
    assert np.allclose(got.Jdot_qdot, acc, atol=1e-4)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("frame", FRAMES)
def test_fixed_frame_equality_against_the_oracle_and_finite_differences(robot, seed, frame):
    q, v = _state(robot, seed)
    kin = _kin(robot, q, v)
    ref_pose = ContactKinematics.of(_kin(robot, robot.reference_configurations["half_sitting"])).pose(kin.site(frame))
    for so in (False, True):
        got = contacts.fixed_frame_equality(kin, frame, "f", ref_pose, 2.0, so)
        with numpy_path():
            ref = contacts.fixed_frame_equality(kin, frame, "f", ref_pose, 2.0, so)
        assert np.allclose(got.A, ref.A, atol=1e-12)
        assert np.allclose(got.b, ref.b, atol=1e-10)
    # J_ξ q̇ is the body twist: the rate of the pose error against the pose at t = 0
    x0 = ContactKinematics(robot.model).at(q, None).pose(kin.site(frame))
    rate, _ = _fd(robot, q, v, lambda qq: pose_error(ContactKinematics(robot.model).at(qq, None).pose(kin.site(frame)), x0))
    J = contacts.fixed_frame_equality(kin, frame, "f").A
    assert np.allclose(J @ v, rate, atol=1e-8)
    # J̇_ξ q̇ (b = −J̇ q̇ at g = 0) against d/dt (J_ξ(q(t)) q̇)
    b = contacts.fixed_frame_equality(kin, frame, "f", second_order=True).b
    Jv_rate = _fd_rate(robot, q, v, lambda qq: contacts.fixed_frame_equality(_kin(robot, qq), frame, "f").A @ v)
    assert np.allclose(-b, Jv_rate, atol=1e-7)


def _affine(eq):
    """(projector Vᵀ V, least-norm solution Vᵀ b) of rows V u = b with orthonormal V: sign-free."""
    return eq.A.T @ eq.A, eq.A.T @ eq.b


@pytest.mark.parametrize("seed", SEEDS)
def test_sliding_plane_equality_against_the_oracle(robot, seed):
    q, v = _state(robot, seed)
    frame = "gripper_left_base_link"
    kin = _kin(robot, q, v)
    reference = plane_from_point_normal([0.4, 0.3, 0.7], [0.1, 0.0, 1.0] / np.linalg.norm([0.1, 0.0, 1.0]))
    for so in (False, True):
        for refp, g in ((None, 0.0), (reference, 1.5)):
            got = contacts.sliding_plane_equality(kin, frame, "z", "s", refp, g, so)
            with numpy_path():
                ref = contacts.sliding_plane_equality(kin, frame, "z", "s", refp, g, so)
            assert got.A.shape == ref.A.shape == (3, robot.model.nv)
            for a, b in zip(_affine(got), _affine(ref)):
                assert np.allclose(a, b, atol=1e-10)


@pytest.mark.parametrize("seed", SEEDS)
def test_held_items_record_the_same_references(robot, seed):
    """HeldFrame / SlidingPlane record their reference at the first call: the compiled pose (up to the DQ sign)
    and plane equal the numpy kinematics'."""
    q, _ = _state(robot, seed)
    kin = _kin(robot, q)
    hf, sl = contacts.HeldFrame("left_sole_link", "lf"), contacts.SlidingPlane("gripper_left_base_link", "s", gain=1.0)
    hf(kin), sl(kin)
    xr = kin.poses("left_sole_link")
    assert np.allclose(hf.reference * np.sign(hf.reference[0]), xr * np.sign(xr[0]), atol=1e-12)
    assert np.allclose(sl.reference, contacts.plane_from_pose(kin.poses("gripper_left_base_link"), "z"), atol=1e-12)
    assert np.allclose(hf(kin).b, 0.0, atol=1e-12) and np.allclose(sl(kin).b, 0.0, atol=1e-12)


def test_second_order_needs_velocities(robot):
    q, _ = _state(robot, 0)
    kin = _kin(robot, q)
    with pytest.raises(Exception, match="velocit"):
        contacts.fixed_frame_equality(kin, "left_sole_link", "f", second_order=True)
    with pytest.raises(Exception, match="velocit"):
        _polygon(robot, q).com_terms(0.0, "com", True, kin)


@pytest.mark.parametrize("seed", SEEDS)
def test_compiled_hull_against_scipy(seed):
    from scipy.spatial import ConvexHull

    from wbcvfi.engine.contacts_compiled import convex_hull

    rng = np.random.default_rng(seed)
    for k in (3, 5, 9, 20):
        pts = rng.uniform(-1.0, 1.0, (k, 2))
        idx = convex_hull(pts)
        ref = ConvexHull(pts).vertices  # counter-clockwise
        assert sorted(idx) == sorted(ref)
        start = list(ref).index(idx[0])
        assert list(idx) == list(np.roll(ref, -start))  # the same counter-clockwise cycle
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0], [0.5, 0.5]], float)  # collinear and inner points
    assert sorted(convex_hull(square)) == [0, 1, 2, 3]


# ------------------------------------------------------------------------------------------ point-point task
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("moving", [False, True])
def test_point_distance_task_against_the_oracle_and_finite_differences(robot, seed, moving):
    from wbcvfi.vfi import DistancePair, RobotPrimitive, SinusoidalLinearObstacle, StaticObstacle, point_state

    q, v = _state(robot, seed)
    ball = (SinusoidalLinearObstacle([1.2, -0.1, 0.9], a=0.2, b=0.1, omega=1.3, axis=[0.0, 1.0, 0.0]) if moving
            else StaticObstacle("point", point_state([1.49, -0.1, 0.9]).value))
    task = contacts.PointDistanceTask(DistancePair("t", RobotPrimitive("point", "gripper_right_base_link",
                                                                       [0.0, 0.0, -0.16]), ball), 0.04)
    t0 = 0.7
    for so in (False, True):
        kin = _kin(robot, q, v if so else None)
        got = task.evaluate(kin, t0, so)
        with numpy_path():
            ref = task.evaluate(kin, t0, so)
        assert np.allclose(got.e, ref.e, atol=1e-13) and np.allclose(got.J, ref.J, atol=1e-12)
        assert np.allclose(got.rho, ref.rho, atol=1e-12)
        if so:
            assert np.allclose(got.need_second_order() + got.rho_dot, ref.need_second_order() + ref.rho_dot, atol=1e-10)
    # total rate and drift along (q(t), t0 + t): ė = J q̇ + ρ, ë₀ = J̇ q̇ + ρ̇
    kin = _kin(robot, q, v)
    got = task.evaluate(kin, t0, True)
    fn = lambda t: task.evaluate(_kin(robot, _along(robot, q, v, t)), t0 + t, False).e  # noqa: E731
    rate = (fn(H) - fn(-H)) / (2 * H)
    acc = (fn(H) - 2 * fn(0.0) + fn(-H)) / H ** 2
    assert np.allclose(got.J @ v + got.rho, rate, atol=1e-8)
    assert np.allclose(got.Jdot_qdot + got.rho_dot, acc, atol=1e-4)


# ------------------------------------------------------------------------------------------ closed loop
@pytest.mark.parametrize("experiment, case, steps", [("multicontact_table", "strategy", 6),
                                                     ("multicontact_table_torque", "contact_task", 6)])
def test_multicontact_engine_matches_the_numpy_oracle_in_every_phase(experiment, case, steps):
    """Each phase of the case from the initial state, on the engine's closed loop: the engine's command (compiled
    contact items, no numpy DQ poses) equals the numpy oracle's (contacts_numpy on the numpy Kinematics, ProxQP)."""
    from pathlib import Path

    from wbcvfi.engine.oracle import NumpyOracle
    from wbcvfi.runner.config import expand_cases, load_experiment
    from wbcvfi.runner.loop import _controller
    from wbcvfi.runner.phases import Schedule
    from wbcvfi.runner.scene import build_scene
    from wbcvfi.sim import TorquePlant, VelocityPlant

    path = Path(__file__).resolve().parents[1] / "experiments" / f"{experiment}.yaml"
    cfg = expand_cases(load_experiment(path), file=str(path))[case]
    scene = build_scene(cfg)
    ctrl, mode = _controller(cfg, scene)
    schedule = Schedule(cfg, scene)
    oracle = NumpyOracle(ctrl)
    dt = cfg["time"]["dt"]
    plant = VelocityPlant(scene.robot, scene.q0, dt=dt) if mode == "velocity" else TorquePlant(scene.robot, scene.q0, dt=dt)
    worst, skipped = 0.0, 0
    for idx in range(len(schedule.phases)):
        schedule.index = idx
        schedule.begin(scene, ctrl)
        phase = schedule.phase
        ctrl.set_task(phase.task)
        ctrl.enforced, ctrl.active_equalities = phase.enforced, phase.equalities
        for _ in range(steps):
            s = plant.state
            v = s.v if mode == "torque" else None
            u = ctrl.step(s.q, v, s.t)
            assert not ctrl.updated_kinematics  # every item of these phases ran compiled
            u0 = oracle.step(s.q, v, s.t)
            worst = max(worst, float(np.abs(u - u0).max() / (1.0 + np.abs(u0).max())))
            plant.step(u)
    assert worst < 1e-6, worst
