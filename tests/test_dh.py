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
    robot = robot_from_dh(rows, convention=convention, joint_types=types, base=base, tool=tool, layout="rows")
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
    robot = robot_from_dh(rows, convention=convention, joint_types=types, inertias=inertias, base=base,
                          layout="rows")  # 5 x 4: 5 joints as rows (it could also be dqrobotics' 4 columns)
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


def _tool_poses(robot, qs):
    data = robot.data()
    out = []
    for q in qs:
        pin.framesForwardKinematics(robot.model, data, q)
        out.append(data.oMf[robot.frame_id("tool")].homogeneous.copy())
    return out


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_dqrobotics_matrix_and_integer_joint_types(convention):
    """dqrobotics' 5 x n matrix (one column per joint, type row 0/1) and joint_types=[0, 1, ...] give the
    robot of the DH product with those parameters."""
    rng = np.random.default_rng(21)
    rows, _ = random_problem(rng, 4)
    ints = [0, 1, 0, 0]
    letters = "".join("RP"[k] for k in ints)
    dq_matrix = np.vstack([rows.T, ints])  # 5 x 4: exactly the ambiguous shape, read as dqrobotics'
    qs = [rng.uniform(-1, 1, 4) for _ in range(4)]
    expected = [dh_frames(rows, letters, q, convention, np.eye(4), np.eye(4))[1] for q in qs]
    from_matrix = robot_from_dh(dq_matrix, layout="dqrobotics", convention=convention)
    from_ints = robot_from_dh(rows, joint_types=ints, layout="rows", convention=convention)
    from_4xn = robot_from_dh(rows.T, joint_types=np.array(ints, float), layout="dqrobotics", convention=convention)
    for robot in (from_matrix, from_ints, from_4xn):
        assert robot.description.endswith(f"({letters})")
        for got, want in zip(_tool_poses(robot, qs), expected):
            assert np.allclose(got, want, atol=1e-10)


def test_dh_layout_must_be_explicit_when_ambiguous():
    square = np.random.default_rng(0).uniform(-1, 1, (4, 4))
    with pytest.raises(ShapeError, match=r"4x4 DH matrix reads two ways.*layout='rows' or layout='dqrobotics'"):
        robot_from_dh(square)
    with pytest.raises(ShapeError, match="5x4"):
        robot_from_dh(np.vstack([square, np.zeros((1, 4))]))
    with pytest.raises(ShapeError, match=r"\(4, 6\) has dqrobotics' layout.*layout='dqrobotics'"):
        robot_from_dh(np.zeros((4, 6)))
    with pytest.raises(ShapeError, match=r"layout='dqrobotics' must have shape \(4, n\) or \(5, n\)"):
        robot_from_dh(np.zeros((6, 4)), layout="dqrobotics")
    with pytest.raises(ShapeError, match=r"layout='rows' must have shape \(n, 4\)"):
        robot_from_dh(np.zeros((4, 6)), layout="rows")
    with pytest.raises(ValueError, match="layout must be one of rows, dqrobotics"):
        robot_from_dh(np.zeros((2, 4)), layout="columns")
    # the two readings of the square matrix are different robots: neither is silently chosen
    rows_robot = robot_from_dh(square, layout="rows")
    dq_robot = robot_from_dh(square, layout="dqrobotics")
    q = np.full(4, 0.3)
    assert not np.allclose(_tool_poses(rows_robot, [q])[0], _tool_poses(dq_robot, [q])[0])


def test_dh_joint_type_errors_name_the_joint():
    rows = [[0.0, 0.1, 0.2, 0.0]] * 3
    with pytest.raises(ValueError, match=r"joint_types\[1\] = 2: dqrobotics' SPHERICAL joint has no DH row"):
        robot_from_dh(rows, joint_types=[0, 2, 0])
    with pytest.raises(ValueError, match=r"joint_types\[2\] = 'X'"):
        robot_from_dh(rows, joint_types=["R", "P", "X"])
    with pytest.raises(ValueError, match="one type per joint \\(3\\), got 2"):
        robot_from_dh(rows, joint_types=[0, 1])
    with pytest.raises(ValueError, match=r"joint_types RRR disagree with the DH matrix's type row RPR"):
        robot_from_dh(np.vstack([np.array(rows).T, [0, 1, 0]]), layout="dqrobotics", joint_types="RRR")
