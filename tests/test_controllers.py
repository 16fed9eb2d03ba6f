"""Controllers of §3.1 against independent references: closed-form damped least squares,
quadprog on the same cost, closed-loop exponential error decay, and Pinocchio's ABA plant."""

from __future__ import annotations

import numpy as np
import pytest
import quadprog

from wbcvfi.control.controllers import (
    AccelerationController,
    Equality,
    HierarchicalController,
    PinocchioDynamics,
    TorqueController,
    VelocityController,
)
from wbcvfi.control.tasks import position_task
from wbcvfi.errors import NonFiniteError, ShapeError
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi.rows import VFIRows as Rows
from wbcvfi.sim import TorquePlant, VelocityPlant


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def test_velocity_qp_unconstrained_is_damped_least_squares(ur5):
    kin = Kinematics(ur5.model).update(ur5.q0)
    task = position_task(kin, "tool0", [0.3, 0.2, 0.5])
    ctrl = VelocityController(6, eta=2.0, damping=0.05)
    u = ctrl.step(task)
    J, e = task.J, task.e
    ref = -np.linalg.solve(J.T @ J + 0.05**2 * np.eye(6), J.T @ (2.0 * e))
    assert np.allclose(u, ref, atol=1e-7)


def test_velocity_qp_with_rows_matches_quadprog(ur5):
    kin = Kinematics(ur5.model).update(ur5.q0)
    task = position_task(kin, "tool0", [0.3, 0.2, 0.5])
    rng = np.random.default_rng(0)
    W = rng.standard_normal((4, 6))
    w = -0.05 * np.ones(4)
    ctrl = VelocityController(6, eta=2.0, damping=0.05)
    prob = ctrl.build(task, rows=[Rows(W, w, ["a", "b", "c", "d"], np.ones(4, bool))], lower=-np.ones(6), upper=np.ones(6))
    u = ctrl.solve(prob)
    G = 2 * (task.J.T @ task.J + 0.05**2 * np.eye(6))
    a = -2 * task.J.T @ (2.0 * task.e)
    C = np.hstack([-W.T, np.eye(6), -np.eye(6)])
    bb = np.concatenate([-w, -np.ones(6), -np.ones(6)])
    ref = quadprog.solve_qp(G, a, C, bb, 0)[0]
    assert np.allclose(u, ref, atol=1e-6)
    assert np.all(W @ u <= w + 1e-8)


def test_velocity_closed_loop_decays_exponentially(ur5):
    plant = VelocityPlant(ur5, ur5.q0, dt=1e-3)
    kin = Kinematics(ur5.model)
    ctrl = VelocityController(6, eta=2.0, damping=1e-4)
    kin.update(plant.state.q)
    target = position_task(kin, "tool0", np.zeros(3)).e + np.array([0.05, -0.04, 0.03])  # 7 cm away
    e0 = None
    for _ in range(1000):
        kin.update(plant.state.q)
        task = position_task(kin, "tool0", target)
        e0 = task.e.copy() if e0 is None else e0
        plant.step(ctrl.step(task))
    kin.update(plant.state.q)
    e1 = position_task(kin, "tool0", target).e
    # e(t) = e0 exp(-eta t) for J u = -eta e; Euler discretisation: (1 - eta dt)^N
    assert np.allclose(e1, e0 * (1 - 2e-3) ** 1000, atol=2e-5)


def test_torque_control_realises_commanded_acceleration_and_error_dynamics(ur5):
    plant = TorquePlant(ur5, ur5.q0, dt=1e-3)
    kin = Kinematics(ur5.model)
    kp, kd = 16.0, 10.0  # kd^2 > 4 kp: non-oscillatory
    ctrl = TorqueController(AccelerationController(6, kp=kp, kd=kd, damping=1e-4), PinocchioDynamics(ur5.model))
    kin.update(plant.state.q, plant.state.v)
    target = position_task(kin, "tool0", np.zeros(3)).e + np.array([0.04, 0.03, -0.02])
    es = []
    for _ in range(800):
        s = plant.state
        kin.update(s.q, s.v)
        task = position_task(kin, "tool0", target, second_order=True)
        es.append(task.e.copy())
        tau = ctrl.step(task, s.q, s.v)
        plant.step(tau)
        assert np.allclose(plant.state.a, ctrl.last_acceleration, atol=1e-8)
    # closed form of e'' = -kd e' - kp e with e(0) = e0, e'(0) = 0: roots -2 and -8
    t = 0.8
    r1, r2 = -2.0, -8.0
    e0 = es[0]
    c1, c2 = e0 * r2 / (r2 - r1), -e0 * r1 / (r2 - r1)
    ref = c1 * np.exp(r1 * t) + c2 * np.exp(r2 * t)
    assert np.allclose(es[-1], ref, atol=3e-4)


def test_hierarchical_second_level_keeps_task_and_damps(ur5):
    kin = Kinematics(ur5.model)
    v = np.random.default_rng(2).standard_normal(6) * 0.3
    kin.update(ur5.q0, v)
    task = position_task(kin, "tool0", [0.3, 0.2, 0.5], second_order=True)
    flat = AccelerationController(6, kp=4.0, kd=4.0, damping=1e-3)
    hier = HierarchicalController(6, kp=4.0, kd=4.0, alpha=2.0, damping=1e-3)
    u1 = flat.step(task, v)
    u2 = hier.step(task, v)
    assert np.allclose(task.J @ u2, task.J @ u1, atol=1e-6)
    assert np.linalg.norm(u2 + 2.0 * v) <= np.linalg.norm(u1 + 2.0 * v) + 1e-9


def test_equality_contact_rows_are_kept(ur5):
    kin = Kinematics(ur5.model).update(ur5.q0)
    task = position_task(kin, "tool0", [0.3, 0.2, 0.5])
    x, J = kin.pose_jacobians("wrist_1_link")
    ctrl = VelocityController(6, eta=1.0)
    u = ctrl.step(task, equalities=[Equality(J[:4], np.zeros(4), "keep wrist orientation")])
    assert np.allclose(J[:4] @ u, 0.0, atol=1e-7)


def test_bad_inputs(ur5):
    kin = Kinematics(ur5.model).update(ur5.q0)
    task = position_task(kin, "tool0", [0.3, 0.2, 0.5])
    ctrl = VelocityController(6, eta=1.0)
    with pytest.raises(NonFiniteError, match="bad"):
        ctrl.build(task, rows=[Rows(np.full((1, 6), np.nan), np.zeros(1), ["bad"], np.ones(1, bool))])
    with pytest.raises(ShapeError):
        ctrl.build(task, rows=[Rows(np.zeros((1, 5)), np.zeros(1), ["short"], np.ones(1, bool))])
    with pytest.raises(ShapeError):
        VelocityController(6, eta=0.0)
    with pytest.raises(ShapeError, match="NaN"):
        position_task(kin, "tool0", [np.nan, 0, 0])


def test_dqgp_dynamics_adapter_matches_pinocchio(ur5):
    from wbcvfi.control.controllers import DQGPDynamics

    rng = np.random.default_rng(4)
    q, v = ur5.random_configuration(rng), rng.standard_normal(6)
    M1, n1 = DQGPDynamics(ur5.model).mass_and_bias(q, v)
    M2, n2 = PinocchioDynamics(ur5.model).mass_and_bias(q, v)
    assert np.allclose(M1, M2, atol=1e-10) and np.allclose(n1, n2, atol=1e-10)


def test_cdts_relative_pose_held_as_equality_while_absolute_frame_moves():
    """Velocity QP on talos_bimanual: move the CDTS absolute frame, keep J_rel q_dot = 0 (§6.1.3)."""
    import wbcvfi.dq as dq
    from wbcvfi.control.tasks import TaskTerms
    from wbcvfi.kinematics import translation_jacobian
    from wbcvfi.kinematics.cdts import absolute_pose, absolute_pose_jacobian, relative_pose, relative_pose_jacobian

    robot = load_robot("talos_bimanual")
    frames = ["gripper_left_base_link", "gripper_right_base_link"]
    kin = Kinematics(robot.model)
    plant = VelocityPlant(robot, robot.q0, dt=1e-3)
    ctrl = VelocityController(robot.nv, eta=2.0, damping=1e-3)
    kin.update(robot.q0)
    x, _ = kin.pose_jacobians(frames)
    xr0 = relative_pose(x[0], x[1])
    target = dq.translation(absolute_pose(x[0], x[1]))[1:] + np.array([0.05, 0.0, 0.03])
    for _ in range(1000):  # 1 s at eta = 2: 86 % of the way (e^-2 left)
        kin.update(plant.state.q)
        x, J = kin.pose_jacobians(frames)
        xa = absolute_pose(x[0], x[1])
        Ja = absolute_pose_jacobian(x[0], J[0], x[1], J[1])
        task = TaskTerms(dq.translation(xa)[1:] - target, translation_jacobian(xa, Ja)[1:], name="absolute position")
        Jr = relative_pose_jacobian(x[0], J[0], x[1], J[1])
        plant.step(ctrl.step(task, equalities=[Equality(Jr, np.zeros(8), "relative pose")]))
    kin.update(plant.state.q)
    x, _ = kin.pose_jacobians(frames)
    moved = np.linalg.norm(dq.translation(absolute_pose(x[0], x[1]))[1:] - (target - [0.05, 0.0, 0.03]))
    assert moved > 0.045  # the absolute frame went most of the way to the target (0.058 m away)
    drift = min(np.abs(relative_pose(x[0], x[1]) - xr0).max(), np.abs(relative_pose(x[0], x[1]) + xr0).max())
    assert drift < 1e-4  # the relative pose is held (Euler integration drift only, O(dt) per step squared)
