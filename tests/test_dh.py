"""Tests of the DH builder: Pinocchio FK vs a direct numpy DH product; inertias in link frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.errors import ShapeError
from wbcvfi.robots import load_robot, robot_from_dh, robot_from_dh_file

MODELS = Path(__file__).resolve().parents[1] / "models"


def rot(axis: str, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    t = np.eye(4)
    i, j = {"x": (1, 2), "z": (0, 1)}[axis]
    t[i, i], t[i, j], t[j, i], t[j, j] = c, -s, s, c
    return t


def trans(axis: str, length: float) -> np.ndarray:
    t = np.eye(4)
    t[{"x": 0, "z": 2}[axis], 3] = length
    return t


def dh_frames(rows, types, q, convention, base, tool):
    """World poses (4x4) of DH frames 1..n and of the tool, computed directly."""
    poses, t = [], base.copy()
    for (theta, d, a, alpha), kind, qi in zip(rows, types, q):
        theta, d = (theta + qi, d) if kind == "R" else (theta, d + qi)
        if convention == "standard":
            t = t @ rot("z", theta) @ trans("z", d) @ trans("x", a) @ rot("x", alpha)
        else:
            t = t @ rot("x", alpha) @ trans("x", a) @ rot("z", theta) @ trans("z", d)
        poses.append(t)
    return poses, t @ tool


def random_pose(rng) -> np.ndarray:
    return pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(scale=0.3, size=3)).homogeneous


def random_problem(rng, n):
    rows = np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.5, 0.5, n),
                            rng.uniform(-0.5, 0.5, n), rng.uniform(-np.pi, np.pi, n)])
    types = "".join(rng.choice(["R", "P"], n))
    return rows, types


def random_inertia(rng):
    mass = rng.uniform(0.5, 3.0)
    com = rng.normal(scale=0.2, size=3)
    a, b, c = rng.uniform(0.05, 0.4, 3)
    principal = mass / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    r = pin.exp3(rng.normal(size=3))
    return mass, com, r @ principal @ r.T


@pytest.mark.parametrize("convention", ["standard", "modified"])
@pytest.mark.parametrize("seed", range(6))
def test_forward_kinematics_matches_dh_product(convention, seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 8))
    rows, types = random_problem(rng, n)
    if seed == 0:
        types = "R" * n
    elif seed == 1:
        types = "P" * n
    base, tool = random_pose(rng), random_pose(rng)
    robot = robot_from_dh(rows, convention=convention, joint_types=types, base=base, tool=tool)
    assert robot.nq == n and robot.joint_names == [f"joint{i}" for i in range(1, n + 1)]
    data = robot.data()
    for _ in range(5):
        q = robot.random_configuration(rng)
        pin.framesForwardKinematics(robot.model, data, q)
        links, tool_pose = dh_frames(rows, types, q, convention, base, tool)
        for i, expected in enumerate(links, start=1):
            assert np.allclose(data.oMf[robot.frame_id(f"link{i}")].homogeneous, expected, atol=1e-10)
        assert np.allclose(data.oMf[robot.frame_id("tool")].homogeneous, tool_pose, atol=1e-10)
        assert np.allclose(data.oMf[robot.frame_id("base")].homogeneous, base, atol=1e-12)


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_link_frame_inertias_give_world_com_and_centroidal_inertia(convention):
    rng = np.random.default_rng(11)
    rows, types = random_problem(rng, 5)
    inertias = [random_inertia(rng) for _ in range(5)]
    base = random_pose(rng)
    robot = robot_from_dh(rows, convention=convention, joint_types=types, inertias=inertias, base=base)
    data = robot.data()
    for _ in range(4):
        q = robot.random_configuration(rng)
        links, _ = dh_frames(rows, types, q, convention, base, np.eye(4))
        masses = np.array([m for m, _, _ in inertias])
        coms = np.array([(t @ np.append(c, 1.0))[:3] for t, (_, c, _) in zip(links, inertias)])
        com = masses @ coms / masses.sum()
        assert np.allclose(pin.centerOfMass(robot.model, data, q), com, atol=1e-10)
        pin.ccrba(robot.model, data, q, np.zeros(robot.nv))
        ig = sum(t[:3, :3] @ inertia @ t[:3, :3].T + m * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
                 for t, (m, _, inertia), r in zip(links, inertias, coms - com))
        assert np.allclose(data.Ig.inertia, ig, atol=1e-10)
        assert data.Ig.mass == pytest.approx(masses.sum())


def test_ur5_dh_file_matches_urdf_tool0():
    dh = robot_from_dh_file(MODELS / "ur5_dh.yaml")
    ur5 = load_robot("ur5")
    assert dh.name == "ur5_dh" and dh.nq == 6
    assert np.allclose(dh.velocity_limit, ur5.velocity_limit) and np.allclose(dh.upper, ur5.upper)
    d_dh, d_urdf = dh.data(), ur5.data()
    rng = np.random.default_rng(5)
    for _ in range(10):
        q = ur5.random_configuration(rng)
        pin.framesForwardKinematics(dh.model, d_dh, q)
        pin.framesForwardKinematics(ur5.model, d_urdf, q)
        in_base = d_urdf.oMf[ur5.frame_id("base")].inverse() * d_urdf.oMf[ur5.frame_id("tool0")]
        assert np.allclose(d_dh.oMf[dh.frame_id("tool")].homogeneous, in_base.homogeneous, atol=1e-9)


def test_dh_geometry_and_collision_pairs():
    robot = robot_from_dh_file(MODELS / "ur5_dh.yaml")
    assert robot.collision_model.ngeoms == 6
    names = {frozenset(p) for p in robot.collision_pair_names()}
    assert frozenset(("link1_capsule", "link2_capsule")) not in names
    data, gdata = robot.data(), robot.collision_data()
    pin.updateGeometryPlacements(robot.model, data, robot.collision_model, gdata, robot.q0)
    pin.computeDistances(robot.collision_model, gdata)
    assert all(r.min_distance > 0 for r in gdata.distanceResults)


def test_dh_input_validation():
    with pytest.raises(ShapeError):
        robot_from_dh([[0.0, 0.1, 0.2]])
    with pytest.raises(ValueError):
        robot_from_dh([[0.0, 0.1, 0.2, 0.0]], joint_types="X")
    with pytest.raises(ValueError):
        robot_from_dh([[0.0, 0.1, 0.2, 0.0]], convention="craig")
    with pytest.raises(ValueError):  # principal moments 1, 1, 3 violate the triangle inequality
        robot_from_dh([[0.0, 0.1, 0.2, 0.0]], inertias=[(1.0, np.zeros(3), np.diag([1.0, 1.0, 3.0]))])
    with pytest.raises(ShapeError):
        robot_from_dh([[0.0, 0.1, 0.2, 0.0]], inertias=[None, None])
