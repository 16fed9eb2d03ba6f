"""Batched DQ kinematics (wbcvfi.kinematics.batch) against independent references: Pinocchio's
joint placements, the single-sample DQ Kinematics, and central finite differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import wbcvfi.dq as dq
from wbcvfi.errors import ShapeError, WbcvfiError
from wbcvfi.kinematics import Kinematics, twist_jacobian, twist_jacobian_derivative
from wbcvfi.kinematics.batch import BatchKinematics, com_sites
from wbcvfi.robots import load_robot

H = 1e-6
ROBOTS = ["ur5", "panda", "talos_bimanual", "mobile_holonomic_ur5", "chain12", "mixed"]


def mixed_model() -> pin.Model:
    """Prismatic (aligned and unaligned), unaligned revolute and unbounded revolute joints, in a tree."""
    m = pin.Model()
    rng = np.random.default_rng(3)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    specs = [
        (0, pin.JointModelPX()),
        (1, pin.JointModelRevoluteUnaligned(axis)),
        (2, pin.JointModelRUBZ()),
        (3, pin.JointModelPrismaticUnaligned(np.array([0.0, 0.6, 0.8]))),
        (2, pin.JointModelRY()),  # a branch: joint 5 hangs from joint 2
    ]
    for k, (parent, jm) in enumerate(specs, start=1):
        j = m.addJoint(parent, jm, pin.SE3.Random(), f"j{k}")
        m.appendBodyToJoint(j, pin.Inertia.Random(), pin.SE3.Identity())
        m.addJointFrame(j)
    m.lowerPositionLimit[:] = -1.0
    m.upperPositionLimit[:] = 1.0
    return m


def get_model(name: str) -> pin.Model:
    if name == "mixed":
        return mixed_model()
    if name.startswith("chain"):
        return load_robot("chain", n=int(name[5:])).model
    return load_robot(name).model


def random_state(model: pin.Model, count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = np.stack([pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq)) for _ in range(count)])
    return q, rng.normal(size=(count, model.nv))


def same_sign(x: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Sign per pose (x and -x are the same pose) aligning x with ref, shape (..., 1)."""
    return np.sign(np.sum(x * ref, axis=-1, keepdims=True))


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    m = get_model(request.param)
    return m, BatchKinematics(m)


@pytest.mark.parametrize("method", ["loop", "doubling"])
def test_joint_poses_match_pinocchio_placements(robot, method):
    m, bk = robot
    q, _ = random_state(m, 4)
    X = bk.joint_poses(q, method=method)
    d = m.createData()
    for k in range(len(q)):
        pin.forwardKinematics(m, d, q[k])
        ref = np.array([M.homogeneous for M in d.oMi])
        assert np.allclose(dq.to_matrix(X[k]), ref, atol=1e-12)
        assert np.allclose(dq.norm(X[k])[..., [0, 4]], [1.0, 0.0], atol=1e-12)


def test_pose_jacobians_match_single_sample_kinematics(robot):
    m, bk = robot
    q, v = random_state(m, 3, seed=1)
    sites = com_sites(m)
    x, J, xd, Jd = bk.pose_jacobian_derivatives(q, v, sites)
    K = Kinematics(m)
    for k in range(len(q)):
        K.update(q[k], v[k])
        ref = K.pose_jacobian_derivatives(sites)
        s = same_sign(x[k], ref[0])
        for got, want in zip((x[k], J[k], xd[k], Jd[k]), ref):
            sk = s if got.ndim == 2 else s[..., None]
            assert np.allclose(got * sk, want, atol=1e-12)


def test_pose_jacobian_and_derivative_match_finite_differences(robot):
    m, bk = robot
    q, v = random_state(m, 2, seed=2)
    sites = bk.sites([f.name for f in m.frames][1:])  # every frame but the universe
    x, J, xd, Jd = bk.pose_jacobian_derivatives(q, v, sites)
    qp, qm = pin.integrate(m, q[0], H * v[0]), pin.integrate(m, q[0], -H * v[0])
    xp, Jp = bk.pose_jacobians(qp, sites)
    xm, Jm = bk.pose_jacobians(qm, sites)
    assert np.allclose((xp - xm) / (2 * H), xd[0], atol=1e-7)
    assert np.allclose(np.einsum("kij,j->ki", J[0], v[0]), xd[0], atol=1e-12)
    assert np.allclose((Jp - Jm) / (2 * H), Jd[0], atol=1e-7)


def test_twist_jacobians_match_eq_5_2_and_finite_differences(robot):
    m, bk = robot
    q, v = random_state(m, 3, seed=4)
    x, Jxi, V, Jxi_dot = bk.twist_jacobian_derivatives(q, v)
    x2, J_x, xd, J_x_dot = bk.pose_jacobian_derivatives(q, v)
    # (5.2) and (5.61) through the 8x8 Hamilton operators
    assert np.allclose(Jxi, twist_jacobian(x2, J_x), atol=1e-12)
    assert np.allclose(Jxi_dot, twist_jacobian_derivative(x2, J_x, xd, J_x_dot), atol=1e-12)
    # body twist = vec6(2 x* x_dot) with x_dot from finite differences of the poses
    qp, qm = pin.integrate(m, q[0], H * v[0]), pin.integrate(m, q[0], -H * v[0])
    x_dot_fd = (bk.poses(qp) - bk.poses(qm)) / (2 * H)
    assert np.allclose(dq.vec6(2 * dq.mul(dq.conj(x[0]), x_dot_fd)), V[0], atol=1e-7)
    Jp = bk.twist_jacobians(qp)[1]
    Jm = bk.twist_jacobians(qm)[1]
    assert np.allclose((Jp - Jm) / (2 * H), Jxi_dot[0], atol=1e-7)


def test_twist_jacobian_matches_pinocchio_local_frame_jacobian():
    m = get_model("panda")
    bk = BatchKinematics(m)
    q, _ = random_state(m, 2, seed=5)
    d = m.createData()
    fid = m.getFrameId("panda_hand") if m.existFrame("panda_hand") else m.nframes - 1
    _, J = bk.twist_jacobians(q, [fid])
    for k in range(2):
        ref = pin.computeFrameJacobian(m, d, q[k], fid, pin.LOCAL)  # [v; omega]
        assert np.allclose(J[k, 0], np.vstack([ref[3:], ref[:3]]), atol=1e-12)


def test_floating_root_kinematics_are_relative_to_the_root():
    m = load_robot("talos").model
    bk = BatchKinematics(m, floating_root=True)
    assert (bk.nq, bk.nv) == (m.nq - 7, m.nv - 6)
    q, _ = random_state(m, 2, seed=6)
    X = bk.joint_poses(q[:, 7:])
    d = m.createData()
    for k in range(2):
        pin.forwardKinematics(m, d, q[k])
        ref = np.array([(d.oMi[1].inverse() * M).homogeneous for M in d.oMi[1:]])
        assert np.allclose(dq.to_matrix(X[k, 1:]), ref, atol=1e-12)


def test_single_sample_shapes_and_errors():
    m = get_model("ur5")
    bk = BatchKinematics(m)
    q, v = random_state(m, 1)
    x, J, V, Jd = bk.twist_jacobian_derivatives(q[0], v[0])
    nb = len(com_sites(m))
    assert x.shape == (nb, 8) and J.shape == (nb, 6, 6) and V.shape == (nb, 6) and Jd.shape == (nb, 6, 6)
    with pytest.raises(ShapeError):
        bk.joint_poses(np.zeros(5))
    with pytest.raises(ShapeError):
        bk.twist_jacobian_derivatives(q, v[:, :3])
    with pytest.raises(WbcvfiError, match="free-flyer"):
        BatchKinematics(load_robot("talos").model)
    with pytest.raises(WbcvfiError, match="JointModelFreeFlyer"):
        BatchKinematics(m, floating_root=True)
    sph = pin.Model()
    sph.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    with pytest.raises(WbcvfiError, match="ball"):
        BatchKinematics(sph)
    with pytest.raises(Exception, match="method"):
        bk.joint_poses(q, method="magic")
