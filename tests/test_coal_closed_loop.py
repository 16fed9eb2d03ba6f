"""Closed loops against nearly parallel faces (issue 9 §2): coal rows hold d_safe without chattering.

Scenes: a velocity-level loop (dt 0.01 s, VFI η 2 1/s, task η 3 1/s, joint velocity limits as box
bounds, :class:`~wbcvfi.control.controllers.VelocityController` on a :class:`~wbcvfi.sim.plant.VelocityPlant`)
pushes a robot body into a box whose face is tilted by a small angle from the body's own flat
face: the UR5 flange (wrist_3 hull, with UR5's 17 self pairs and 5 arm-vs-box pairs) over a table,
and talos_upper_body's hand (gripper, wrist force-torque cylinders, arm_left_7 hulls) on a wall
facing one of three axes of gripper_left_base_link.

Each step the *true* clearance is coal's distance at the plant's new configuration (not the
controller's rows). Pass criteria:

- d ≥ d_safe − 0.5 mm at every step. The first-order VFI row (4.1) makes d − d_safe decay at most
  like (1 − η dt) per step up to the second-order term of one step: with |q̇| ≤ 3.2 rad/s and link
  levers ≤ 0.2 m it is ≤ ½ |ω|² r dt² ≈ 1e-4 m; 0.5 mm is this discretisation tolerance with margin.
- no command chattering: at most 5 sign flips per joint between consecutive commands that both
  exceed 0.2 rad/s in magnitude (the failure alternated ±3.2 rad/s on every step).

A slow variant runs the UR5 scene at acceleration level (3.3) with second-order rows (4.6): dt
0.002 s, η_d 20 1/s, η_p 100 1/s², |q̈| ≤ 50 rad/s², a double integrator.

The single-witness-row scheme (``contact_rows=0``) is run on one UR5 and one Talos scene too and
must fail one of the criteria there, so the scenes do exercise the failure.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.control.controllers import AccelerationController, VelocityController
from wbcvfi.control.tasks import position_task
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.sim.plant import VelocityPlant
from wbcvfi.vfi import geometry as geo
from wbcvfi.vfi.geometry_rows import contact_vertices
from wbcvfi.vfi.rows import first_order_rows, second_order_rows

D_SAFE = 0.01  # m
DISCRETISATION_TOL = 5e-4  # m, see the module docstring
MAX_FLIPS = 5
UR5_Q0 = np.array([0.3, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])


def _tilted_box(robot, q, geoms: list[str], axis: np.ndarray, tilt_deg: tuple[float, float], gap: float, name: str):
    """A 0.8 × 0.8 × 0.1 m box whose large face is normal to ``axis`` (world, unit) tilted by
    ``tilt_deg`` (about two perpendicular axes) and lies ``gap`` m beyond the hulls of ``geoms``."""
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    X = []
    for geom in geoms:
        obj = robot.collision_model.geometryObjects[robot.collision_model.getGeometryId(geom)]
        M = data.oMi[obj.parentJoint] * obj.placement
        X.append(contact_vertices(geo.convex_hull(obj.geometry)) @ M.rotation.T + M.translation)
    X = np.concatenate(X)
    tilt = pin.rpy.rpyToMatrix(np.radians(tilt_deg[0]), np.radians(tilt_deg[1]), 0.0)
    a = tilt @ axis
    z = -a  # the face's outward normal points back at the robot
    x = np.cross(z, [0.0, 0.0, 1.0] if abs(z[2]) < 0.9 else [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z], axis=1)
    face_point = X[np.argmax(X @ a)] + gap * a  # on the face: the box's top (local +z = −a) is 0.05 m off
    centre = face_point + 0.05 * a
    return geo.box(name, [0.8, 0.8, 0.1], pin.SE3(R, centre))


def _closed_loop(robot, q0, pairs, frame, target, steps=300, dt=0.01):
    """Run the loop; returns (true env-pair clearance per step (steps,), commands (steps, nv))."""
    kin = Kinematics(robot.model)
    ctrl = VelocityController(robot.nv, eta=3.0, damping=0.01)
    plant = VelocityPlant(robot, q0, dt=dt)
    vmax = robot.model.velocityLimit.copy()
    env = np.array([b not in pairs._robot_geoms for _, b in pairs.pairs])
    clearance, commands = [], []
    for _ in range(steps):
        kin.update(plant.state.q)
        rows = first_order_rows(pairs.distance_terms(kin), eta=2.0, d_safe=D_SAFE)
        u = ctrl.step(position_task(kin, frame, target), rows=[rows], lower=-vmax, upper=vmax)
        plant.step(u)
        clearance.append(pairs.distances(plant.state.q)[env].min())
        commands.append(u)
    return np.array(clearance), np.array(commands)


def _flips(u: np.ndarray, big: float = 0.2) -> np.ndarray:
    """Sign flips per joint between consecutive commands both larger than ``big`` (rad/s)."""
    return np.sum((u[1:] * u[:-1] < 0) & (np.abs(u[1:]) > big) & (np.abs(u[:-1]) > big), axis=0)


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def _ur5_scene(ur5, tilt, **options):
    data = ur5.model.createData()
    pin.framesForwardKinematics(ur5.model, data, UR5_Q0)
    tool = data.oMf[ur5.frame_id("tool0")]
    axis = tool.rotation[:, 2]  # the flange faces along tool0's z (straight down here)
    table = _tilted_box(ur5, UR5_Q0, ["wrist_3_link_0", "ee_link_0"], axis, tilt, 0.03, "table")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", geo.PairExcludedWarning)
        pairs = geo.CollisionPairs(ur5, self_pairs="all", environment=[table], environment_pairs=[
            (["forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link", "ee_link"], ["table"])], **options)
    target = tool.translation + 0.2 * axis + np.array([0.15, -0.1, 0.0])  # into the table, and sideways
    return pairs, target


@pytest.mark.parametrize("tilt", [(1.0, 0.5), (0.5, 0.0), (1.8, -0.6)])
def test_ur5_flange_over_table_holds_d_safe(ur5, tilt):
    pairs, target = _ur5_scene(ur5, tilt)
    assert len(pairs) == 22 and pairs.n_self == 17
    d, u = _closed_loop(ur5, UR5_Q0, pairs, "tool0", target)
    assert d.min() >= D_SAFE - DISCRETISATION_TOL, (d.min(), int(np.argmin(d)))
    assert _flips(u).max() <= MAX_FLIPS, _flips(u)
    assert d[-1] < D_SAFE + 2e-3  # the task did push the flange down onto the table


def test_ur5_single_witness_row_fails_there(ur5):
    """The scene reproduces the issue with one row per pair: d below d_safe and/or chattering."""
    pairs, target = _ur5_scene(ur5, (1.0, 0.5), contact_rows=0)
    assert pairs.n_rows == len(pairs)
    d, u = _closed_loop(ur5, UR5_Q0, pairs, "tool0", target)
    assert d.min() < D_SAFE - DISCRETISATION_TOL or _flips(u).max() > MAX_FLIPS


TALOS_HAND = ["arm_left_7_link_0", "wrist_left_ft_link_0", "wrist_left_ft_tool_link_0", "gripper_left_base_link_0",
              "gripper_left_inner_double_link_0", "gripper_left_fingertip_1_link_0", "gripper_left_fingertip_2_link_0",
              "gripper_left_inner_single_link_0", "gripper_left_fingertip_3_link_0",
              "gripper_left_motor_double_link_0", "gripper_left_motor_single_link_0"]


def _talos_scene(talos, axis_index, **options):
    q0 = talos.q0.copy()
    data = talos.model.createData()
    pin.framesForwardKinematics(talos.model, data, q0)
    palm = data.oMf[talos.frame_id("gripper_left_base_link")]
    axis = palm.rotation[:, abs(axis_index) - 1] * np.sign(axis_index)
    wall = _tilted_box(talos, q0, TALOS_HAND, axis, (1.2, 0.4), 0.03, "wall")
    pairs = geo.CollisionPairs(talos, environment=[wall], environment_pairs=[(TALOS_HAND, ["wall"])], **options)
    side = np.cross(axis, [0.0, 0.0, 1.0])
    return pairs, q0, palm.translation + 0.2 * axis + 0.1 * side / np.linalg.norm(side)


@pytest.fixture(scope="module")
def talos():
    return load_robot("talos_upper_body")


@pytest.mark.parametrize("palm_axis", [2, -2, 3])
def test_talos_palm_on_wall_holds_d_safe(talos, palm_axis):
    pairs, q0, target = _talos_scene(talos, palm_axis)
    d, u = _closed_loop(talos, q0, pairs, "gripper_left_base_link", target, steps=250)
    assert d.min() >= D_SAFE - DISCRETISATION_TOL, (d.min(), int(np.argmin(d)))
    assert _flips(u).max() <= MAX_FLIPS, _flips(u)
    assert d[-1] < D_SAFE + 5e-3


def test_talos_single_witness_row_fails_there(talos):
    pairs, q0, target = _talos_scene(talos, -2, contact_rows=0)
    d, u = _closed_loop(talos, q0, pairs, "gripper_left_base_link", target, steps=250)
    assert d.min() < D_SAFE - DISCRETISATION_TOL or _flips(u).max() > MAX_FLIPS


def _acceleration_loop(robot, q0, pairs, frame, target, steps=1000, dt=0.002):
    """Acceleration level (3.3) with second-order rows (4.6) on a double integrator (semi-implicit
    Euler); returns (true env-pair clearance per step, commanded accelerations)."""
    kin = Kinematics(robot.model)
    ctrl = AccelerationController(robot.nv, kp=25.0, kd=10.0, damping=0.01)
    q, v = q0.copy(), np.zeros(robot.nv)
    env = np.array([b not in pairs._robot_geoms for _, b in pairs.pairs])
    clearance, commands = [], []
    for _ in range(steps):
        kin.update(q, v)
        rows = second_order_rows(pairs.distance_terms(kin, second_order=True), v, eta_d=20.0, eta_p=100.0,
                                 d_safe=D_SAFE)
        a = ctrl.step(position_task(kin, frame, target, second_order=True), v, rows=[rows], lower=-50.0, upper=50.0)
        v = v + a * dt
        q = q + v * dt
        clearance.append(pairs.distances(q)[env].min())
        commands.append(a)
    return np.array(clearance), np.array(commands)


@pytest.mark.slow
def test_ur5_flange_over_table_acceleration_level(ur5):
    """Second-order rows (torque/acceleration mode): the contact rows hold d_safe there too (the single
    witness row lets d fall to ~0.7 mm in this scene); same tolerance, flips counted above 5 rad/s²."""
    pairs, target = _ur5_scene(ur5, (1.0, 0.5))
    d, a = _acceleration_loop(ur5, UR5_Q0, pairs, "tool0", target)
    assert d.min() >= D_SAFE - DISCRETISATION_TOL, (d.min(), int(np.argmin(d)))
    assert _flips(a, 5.0).max() <= MAX_FLIPS, _flips(a, 5.0)
    assert d[-1] < D_SAFE + 2e-3
