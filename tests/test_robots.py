"""Tests of the robot catalogue (wbcvfi.robots)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.errors import UnknownNameError
from wbcvfi.robots import catalogue, erd_file, load_robot, robot_names

EXPECTED_SIZES = {  # name: (nq, nv, constraint rows)
    "ur5": (6, 6, 0),
    "panda": (7, 7, 0),
    "talos_upper_body": (9, 9, 0),
    "talos_bimanual": (16, 16, 0),
    "talos": (35, 34, 0),
    "mobile_holonomic_ur5": (9, 9, 0),
    "mobile_diffdrive_ur5": (9, 9, 1),
    "mobile_diffdrive_talos_bimanual": (19, 19, 1),
    "chain": (50, 50, 0),
}
SRDF = {
    "ur5": "ur_description/srdf/ur5.srdf",
    "mobile_holonomic_ur5": "ur_description/srdf/ur5.srdf",
    "panda": "panda_description/srdf/panda.srdf",
    "talos_upper_body": "talos_data/srdf/talos.srdf",
    "talos_bimanual": "talos_data/srdf/talos.srdf",
    "talos": "talos_data/srdf/talos.srdf",
    "mobile_diffdrive_talos_bimanual": "talos_data/srdf/talos.srdf",
}
TALOS_ARM = {side: [f"arm_{side}_{i}_joint" for i in range(1, 8)] for side in ("left", "right")}


@pytest.fixture(scope="module")
def robots():
    return {name: load_robot(name) for name in robot_names()}


def _pair_links(robot):
    """Active collision pairs as frozensets of parent link names."""
    objs, frames = robot.collision_model.geometryObjects, robot.model.frames
    return {frozenset((frames[objs[p.first].parentFrame].name, frames[objs[p.second].parentFrame].name))
            for p in robot.collision_model.collisionPairs}


def test_catalogue_lists_every_robot_with_sizes():
    entries = catalogue()
    assert list(entries) == list(EXPECTED_SIZES)
    for name, (nq, nv, m) in EXPECTED_SIZES.items():
        assert (entries[name].nq, entries[name].nv, entries[name].n_constraints) == (nq, nv, m)
        assert entries[name].dof == nv - m and entries[name].description


@pytest.mark.parametrize("name", list(EXPECTED_SIZES))
def test_robot_loads_with_sizes_limits_and_geometry(robots, name):
    robot = robots[name]
    nq, nv, m = EXPECTED_SIZES[name]
    assert (robot.nq, robot.nv, robot.n_constraints) == (nq, nv, m)
    assert robot.q0.shape == (nq,) and robot.within_limits(robot.q0)
    assert robot.lower.shape == robot.upper.shape == (nq,)
    assert robot.velocity_limit.shape == robot.effort_limit.shape == (nv,)
    assert np.all(robot.velocity_limit > 0) and np.all(robot.effort_limit > 0)
    assert robot.collision_model.ngeoms > 0 and robot.visual_model.ngeoms > 0
    assert len(robot.collision_model.collisionPairs) > 0
    assert robot.constraint_matrix(robot.q0).shape == (m, nv)
    assert robot.constraint_matrix_dot(robot.q0, np.ones(nv)).shape == (m, nv)
    for frame in robot.key_frames.values():
        robot.frame_id(frame)
    assert isinstance(robot.data(), pin.Data)


@pytest.mark.parametrize("name", list(EXPECTED_SIZES))
def test_q0_is_free_of_self_collision(robots, name):
    robot = robots[name]
    data, gdata = robot.data(), robot.collision_data()
    pin.updateGeometryPlacements(robot.model, data, robot.collision_model, gdata, robot.q0)
    pin.computeDistances(robot.collision_model, gdata)
    closest = min(r.min_distance for r in gdata.distanceResults)
    assert closest > 0.0


@pytest.mark.parametrize("name", list(SRDF))
def test_srdf_disabled_pairs_are_removed(robots, name):
    robot = robots[name]
    root = ET.parse(erd_file(SRDF[name])).getroot()
    disabled = {frozenset((e.get("link1"), e.get("link2"))) for e in root.iter("disable_collisions")}
    active = _pair_links(robot)
    assert not (active & disabled)
    everything = robot.collision_model.copy()
    everything.removeAllCollisionPairs()
    everything.addAllCollisionPairs()
    assert len(everything.collisionPairs) > len(robot.collision_model.collisionPairs)


def test_ur5_specific_pairs(robots):
    active = _pair_links(robots["ur5"])
    assert frozenset(("forearm_link", "wrist_1_link")) not in active  # disabled in ur5.srdf
    assert frozenset(("base_link", "forearm_link")) in active


@pytest.mark.parametrize("name", list(EXPECTED_SIZES))
def test_random_configuration_within_limits(robots, name):
    robot = robots[name]
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = robot.random_configuration(rng)
        assert q.shape == (robot.nq,) and robot.within_limits(q)
        assert np.all(np.isfinite(q))
    assert np.array_equal(robot.random_configuration(7), robot.random_configuration(7))


def test_talos_full_has_free_flyer_and_half_sitting(robots):
    talos = robots["talos"]
    assert talos.model.joints[1].shortname() == "JointModelFreeFlyer"
    assert talos.model.names[1] == "root_joint"
    assert talos.q0[2] == pytest.approx(1.01927) and np.linalg.norm(talos.q0[3:7]) == pytest.approx(1.0)
    for locked in ("head_1_joint", "head_2_joint", "gripper_left_joint", "gripper_right_joint"):
        assert locked not in talos.joint_names
    assert "half_sitting" in talos.reference_configurations
    q = talos.random_configuration(0)
    assert np.linalg.norm(q[3:7]) == pytest.approx(1.0)


def test_talos_upper_body_and_bimanual_joints(robots):
    assert robots["talos_upper_body"].joint_names == ["torso_1_joint", "torso_2_joint", *TALOS_ARM["left"]]
    assert robots["talos_bimanual"].joint_names == ["torso_1_joint", "torso_2_joint", *TALOS_ARM["left"],
                                                    *TALOS_ARM["right"]]


@pytest.mark.parametrize("name", ["talos_upper_body", "talos_bimanual"])
def test_talos_fixed_base_stands_at_half_sitting(robots, name):
    robot = robots[name]
    assert all(j.shortname() != "JointModelFreeFlyer" for j in robot.model.joints)
    data = robot.data()
    pin.framesForwardKinematics(robot.model, data, robot.q0)
    for sole in ("left_sole_link", "right_sole_link"):
        assert abs(data.oMf[robot.frame_id(sole)].translation[2]) < 1e-3
    assert data.oMf[robot.frame_id("base_link")].translation[2] == pytest.approx(1.01927)


def test_panda_fingers_locked_and_geometry_reduced(robots):
    panda = robots["panda"]
    assert panda.joint_names == [f"panda_joint{i}" for i in range(1, 8)]
    fingers = [g for g in panda.collision_model.geometryObjects if "finger" in g.name]
    assert fingers and all(g.parentJoint == panda.joint_id("panda_joint7") for g in fingers)
    assert np.allclose(panda.q0, [0, -0.785398, 0, -2.35619, 0, 1.5707, 0.785398])


def test_mobile_base_structure(robots):
    for name in ("mobile_holonomic_ur5", "mobile_diffdrive_ur5", "mobile_diffdrive_talos_bimanual"):
        robot = robots[name]
        assert robot.joint_names[:3] == ["base_x_joint", "base_y_joint", "base_yaw_joint"]
        kinds = [robot.model.joints[i].shortname() for i in (1, 2, 3)]
        assert kinds == ["JointModelPX", "JointModelPY", "JointModelRZ"]
        chassis = robot.model.inertias[robot.joint_id("base_yaw_joint")]
        assert chassis.mass > 10.0 and np.all(np.linalg.eigvalsh(chassis.inertia) > 0)
        assert any(type(g.geometry).__name__ == "Box" and g.name.startswith("mobile_base")
                   for g in robot.collision_model.geometryObjects)
    assert robots["mobile_holonomic_ur5"].constraint_matrix(np.zeros(9)).shape == (0, 9)


def test_mobile_talos_stands_on_the_chassis(robots):
    robot = robots["mobile_diffdrive_talos_bimanual"]
    m, d = robot.model, robot.model.createData()
    assert robot.joint_names[3:] == robot.joint_names[3:5] + TALOS_ARM["left"] + TALOS_ARM["right"]
    pin.framesForwardKinematics(m, d, robot.q0)
    top = 0.25 + 0.15  # chassis centre height + half its height (m)
    for side in ("left", "right"):  # the soles (ankle frames 0.107 m above them) on the chassis top
        ankle = d.oMf[m.getFrameId(f"leg_{side}_6_link")].translation
        assert ankle[2] == pytest.approx(top + 0.107, abs=2e-3)
        assert abs(ankle[0]) < 0.35 and abs(ankle[1]) < 0.25  # inside the 0.7 x 0.5 m footprint
    links = _pair_links(robot)
    assert frozenset(("mobile_base_link", "arm_left_7_link")) in links  # the hands can hit the base
    assert not any("mobile_base_link" in p and any(n.startswith("leg_") for n in p) for p in links)
    gd = pin.GeometryData(robot.collision_model)
    assert not pin.computeCollisions(m, d, robot.collision_model, gd, robot.q0, True)


def test_diffdrive_rolling_constraint():
    robot = load_robot("mobile_diffdrive_ur5")
    rng = np.random.default_rng(0)
    for _ in range(10):
        q = robot.random_configuration(rng)
        yaw = q[2]
        speed, turn, arm = rng.normal(), rng.normal(), rng.normal(size=6)
        rolling = np.concatenate([[speed * np.cos(yaw), speed * np.sin(yaw), turn], arm])
        sideways = np.concatenate([[-np.sin(yaw), np.cos(yaw), 0.0], arm])
        a = robot.constraint_matrix(q)
        assert a.shape == (1, 9)
        assert np.allclose(a @ rolling, 0.0, atol=1e-12)
        assert abs((a @ sideways)[0]) == pytest.approx(1.0)
        # Ȧ against central finite differences of A along v
        v = rng.normal(size=9)
        h = 1e-6
        fd = (robot.constraint_matrix(pin.integrate(robot.model, q, h * v))
              - robot.constraint_matrix(pin.integrate(robot.model, q, -h * v))) / (2 * h)
        assert np.allclose(robot.constraint_matrix_dot(q, v), fd, atol=1e-8)


def test_chain_options_axes_and_inertias():
    small = load_robot("chain", n=5)
    assert (small.nq, small.nv) == (5, 5)
    assert [small.model.joints[i].shortname() for i in range(1, 6)] == [
        "JointModelRZ", "JointModelRY", "JointModelRZ", "JointModelRY", "JointModelRZ"]
    for inertia in small.model.inertias[1:]:
        moments = np.linalg.eigvalsh(inertia.inertia)
        assert inertia.mass > 0 and moments[0] > 0 and moments[2] <= moments[0] + moments[1]
        assert np.count_nonzero(np.abs(inertia.inertia - np.diag(np.diag(inertia.inertia))) > 1e-9) == 6
        assert abs(inertia.lever[1]) > 0 and abs(inertia.lever[2]) > 0  # off-axis CoM
    assert small.collision_model.ngeoms == 5
    same = load_robot("chain", n=5, seed=0)
    other = load_robot("chain", n=5, seed=1)
    assert np.allclose(same.model.inertias[3].inertia, small.model.inertias[3].inertia)
    assert not np.allclose(other.model.inertias[3].inertia, small.model.inertias[3].inertia)
    with pytest.raises(ValueError):
        load_robot("chain", n=0)


def test_loaded_robots_are_independent_copies():
    first = load_robot("ur5")
    first.q0[0] = 42.0
    first.model.lowerPositionLimit[0] = -1.0
    first.key_frames["tool"] = "nope"
    first.collision_model.removeAllCollisionPairs()
    second = load_robot("ur5")
    assert second.q0[0] == 0.0 and second.model.lowerPositionLimit[0] == pytest.approx(-2 * np.pi)
    assert second.key_frames["tool"] == "tool0" and len(second.collision_model.collisionPairs) == 17
    clone = second.copy()
    clone.q0[1] = 1.0
    assert second.q0[1] != 1.0


def test_unknown_names_raise_with_choices(robots):
    with pytest.raises(UnknownNameError) as info:
        load_robot("ur6")
    assert info.value.choices == sorted(EXPECTED_SIZES) and "talos_upper_body" in str(info.value)
    with pytest.raises(UnknownNameError) as info:
        load_robot("chain", nn=3)
    assert "n" in info.value.choices and "seed" in info.value.choices and "nn" in str(info.value)
    with pytest.raises(UnknownNameError):
        load_robot("ur5", n=3)
    ur5 = robots["ur5"]
    with pytest.raises(UnknownNameError) as info:
        ur5.frame_id("tool1")
    assert "tool0" in info.value.choices
    with pytest.raises(UnknownNameError) as info:
        ur5.joint_id("universe")
    assert info.value.choices == sorted(ur5.joint_names)
    assert ur5.joint_id("elbow_joint") == 3 and ur5.frame_id("tool0") == ur5.model.getFrameId("tool0")
