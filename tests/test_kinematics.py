"""DQ kinematics against independent references: central finite differences of the poses, and
Pinocchio's own frame Jacobians / centre of mass (which the DQ code never calls)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import wbcvfi.dq as dq
from wbcvfi.errors import UnknownNameError, WbcvfiError
from wbcvfi.kinematics import (
    Kinematics,
    line_jacobian,
    line_jacobian_derivative,
    plane_jacobian,
    plane_jacobian_derivative,
    rotation_jacobian,
    translation_jacobian,
    translation_jacobian_derivative,
    twist_jacobian,
    twist_jacobian_derivative,
)

H = 1e-6


def _erd_robots() -> Path:
    import pinocchio

    base = Path(pinocchio.__file__).resolve()
    for parent in base.parents:
        cand = parent / "share" / "example-robot-data" / "robots"
        if cand.is_dir():
            return cand
    raise RuntimeError("example-robot-data not found")


def _mixed_joint_model() -> pin.Model:
    """A model with a planar root, a prismatic, an unaligned revolute and a spherical joint."""
    m = pin.Model()
    j = m.addJoint(0, pin.JointModelPlanar(), pin.SE3.Identity(), "planar")
    m.appendBodyToJoint(j, pin.Inertia.Random(), pin.SE3.Identity())
    j = m.addJoint(j, pin.JointModelPY(), pin.SE3(np.eye(3), np.array([0.1, 0.0, 0.3])), "slide")
    m.appendBodyToJoint(j, pin.Inertia.Random(), pin.SE3.Identity())
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    j = m.addJoint(j, pin.JointModelRevoluteUnaligned(axis), pin.SE3.Random(), "tilted")
    m.appendBodyToJoint(j, pin.Inertia.Random(), pin.SE3.Identity())
    j = m.addJoint(j, pin.JointModelSpherical(), pin.SE3.Random(), "ball")
    m.appendBodyToJoint(j, pin.Inertia.Random(), pin.SE3.Identity())
    for jid in range(1, m.njoints):
        m.addJointFrame(jid)
    m.addFrame(pin.Frame("tool", j, 0, pin.SE3.Random(), pin.FrameType.OP_FRAME))
    m.lowerPositionLimit[:] = -1.0
    m.upperPositionLimit[:] = 1.0
    return m


@pytest.fixture(scope="module", params=["ur5", "talos", "mixed"])
def robot(request):
    np.random.seed(11)
    if request.param == "ur5":
        m = pin.buildModelFromUrdf(str(_erd_robots() / "ur_description/urdf/ur5_robot.urdf"))
        frames = ["tool0", "wrist_2_link", "shoulder_link"]
    elif request.param == "talos":
        m = pin.buildModelFromUrdf(str(_erd_robots() / "talos_data/robots/talos_reduced.urdf"), pin.JointModelFreeFlyer())
        frames = ["gripper_left_base_link", "left_sole_link", "torso_2_link", "arm_right_7_link"]
    else:
        m = _mixed_joint_model()
        frames = ["tool", "slide"]
    return m, frames


def _random_state(m: pin.Model, seed: int):
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(m.lowerPositionLimit), m.lowerPositionLimit, -np.pi)
    hi = np.where(np.isfinite(m.upperPositionLimit), m.upperPositionLimit, np.pi)
    lo, hi = np.maximum(lo, -3.0), np.minimum(hi, 3.0)
    q = pin.randomConfiguration(m, lo, hi)
    return q, rng.standard_normal(m.nv), rng.standard_normal(m.nv)


def _fd_along(m, kin, q, v, fn):
    """Central difference of fn(kin updated at q) along the tangent direction v."""
    kin.update(pin.integrate(m, q, H * v))
    fp = fn()
    kin.update(pin.integrate(m, q, -H * v))
    fm = fn()
    return (fp - fm) / (2 * H)


def _rel(a, b):
    return np.abs(a - b).max() / max(1.0, np.abs(b).max())


def _curve(m, q, v, a, t):
    """q(t) = q (+) (v t + a t^2 / 2) on the configuration manifold."""
    return pin.integrate(m, q, v * t + 0.5 * a * t * t)


def test_pose_jacobian_matches_finite_differences(robot):
    m, frames = robot
    kin = Kinematics(m)
    for seed in range(3):
        q, _, _ = _random_state(m, seed)
        kin.update(q)
        _, J = kin.pose_jacobians(frames)
        for k in range(m.nv):
            e = np.zeros(m.nv)
            e[k] = 1.0
            fd = _fd_along(m, kin, q, e, lambda: kin.poses(frames))
            assert _rel(J[:, :, k], fd) < 1e-6, (frames, k)


def test_pose_jacobian_derivative_matches_finite_differences(robot):
    m, frames = robot
    kin = Kinematics(m)
    for seed in range(3):
        q, v, _ = _random_state(m, seed)
        kin.update(q, v)
        x, J, xd, Jd = kin.pose_jacobian_derivatives(frames)
        assert np.allclose(xd, np.einsum("kij,j->ki", J, v), atol=1e-12)
        # along q(t) = q (+) v t the derivative of J is J_dot (only valid where v is the true velocity)
        fd = _fd_along(m, kin, q, v, lambda: kin.pose_jacobians(frames)[1])
        assert _rel(Jd, fd) < 1e-6


def test_translation_and_rotation_parts_match_pinocchio(robot):
    m, frames = robot
    kin = Kinematics(m)
    d = m.createData()
    for seed in range(3):
        q, _, _ = _random_state(m, seed)
        kin.update(q)
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        x, J = kin.pose_jacobians(frames)
        Jt = translation_jacobian(x, J)
        Jr = rotation_jacobian(J)
        for i, f in enumerate(frames):
            fid = m.getFrameId(f)
            Jp = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
            assert np.allclose(Jt[i, 1:], Jp[:3], atol=1e-10)
            assert np.allclose(Jt[i, 0], 0.0, atol=1e-12)
            # r_dot = 1/2 omega r  =>  J_r = 1/2 H-4(r) [0; J_omega]   (A.13)
            Jw = np.vstack([np.zeros((1, m.nv)), Jp[3:]])
            assert np.allclose(Jr[i], 0.5 * dq.haminus4(x[i, :4]) @ Jw, atol=1e-10)
            assert np.allclose(dq.to_matrix(x[i]), d.oMf[fid].homogeneous, atol=1e-10)


def test_twist_jacobian_matches_pinocchio_local(robot):
    m, frames = robot
    kin = Kinematics(m)
    d = m.createData()
    q, v, a = _random_state(m, 5)
    kin.update(q, v)
    pin.computeJointJacobians(m, d, q)
    pin.updateFramePlacements(m, d)
    x, J, xd, Jd = kin.pose_jacobian_derivatives(frames)
    Jxi = twist_jacobian(x, J)
    pin.computeJointJacobiansTimeVariation(m, d, q, v)
    for i, f in enumerate(frames):
        fid = m.getFrameId(f)
        Jl = pin.getFrameJacobian(m, d, fid, pin.LOCAL)
        assert np.allclose(Jxi[i], np.vstack([Jl[3:], Jl[:3]]), atol=1e-10)  # [omega; v]
        Jld = pin.getFrameJacobianTimeVariation(m, d, fid, pin.LOCAL)
        Jxid = twist_jacobian_derivative(x[i], J[i], xd[i], Jd[i])
        assert np.allclose(Jxid, np.vstack([Jld[3:], Jld[:3]]), atol=1e-9)


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_line_plane_translation_jacobians_and_derivatives(robot, axis):
    m, frames = robot
    kin = Kinematics(m)
    q, v, a = _random_state(m, 3)
    f = frames[0]

    def prims():
        x, J = kin.pose_jacobians(f)
        return np.concatenate([dq.line_from_pose(x, axis), dq.plane_from_pose(x, axis), dq.translation(x)])

    def jacs():
        x, J = kin.pose_jacobians(f)
        return np.concatenate([line_jacobian(x, J, axis), plane_jacobian(x, J, axis), translation_jacobian(x, J)])

    kin.update(q, v)
    x, J, xd, Jd = kin.pose_jacobian_derivatives(f)
    Jall = jacs()
    Jall_dot = np.concatenate(
        [
            line_jacobian_derivative(x, J, xd, Jd, axis),
            plane_jacobian_derivative(x, J, xd, Jd, axis),
            translation_jacobian_derivative(x, J, xd, Jd),
        ]
    )
    fd_val = _fd_along(m, kin, q, v, prims)
    assert _rel(Jall @ v, fd_val) < 1e-6
    assert _rel(Jall_dot, _fd_along(m, kin, q, v, jacs)) < 1e-6
    # second order along a curve with acceleration: d2/dt2 prim = J a + J_dot v
    t = 1e-4
    vals = []
    for s in (-t, 0.0, t):
        kin.update(_curve(m, q, v, a, s))
        vals.append(prims())
    dd = (vals[0] - 2 * vals[1] + vals[2]) / t**2
    assert _rel(Jall @ a + Jall_dot @ v, dd) < 1e-4  # second difference: O(t^2) + roundoff / t^2


def test_com_and_jacobian_match_pinocchio(robot):
    m, _ = robot
    kin = Kinematics(m)
    d = m.createData()
    q, v, _ = _random_state(m, 2)
    kin.update(q, v)
    c, Jc = kin.com_jacobian()
    assert np.allclose(c, pin.centerOfMass(m, d, q), atol=1e-10)
    assert np.allclose(Jc, pin.jacobianCenterOfMass(m, d, q), atol=1e-10)
    assert np.allclose(kin.com(), c)
    fd = _fd_along(m, kin, q, v, lambda: kin.com_jacobian()[1])
    kin.update(q, v)
    assert _rel(kin.com_jacobian_derivative(), fd) < 1e-6


def test_offsets_and_batches(robot):
    m, frames = robot
    kin = Kinematics(m)
    q, _, _ = _random_state(m, 4)
    kin.update(q)
    off = pin.SE3.Random()
    x_off = kin.poses(kin.site(frames[0], off))
    d = m.createData()
    pin.framesForwardKinematics(m, d, q)
    assert np.allclose(dq.to_matrix(x_off), (d.oMf[m.getFrameId(frames[0])] * off).homogeneous, atol=1e-10)
    xp = kin.poses(kin.site(frames[0], [0.0, 0.0, 0.1]))
    assert np.allclose(dq.translation(xp)[1:], d.oMf[m.getFrameId(frames[0])].act(np.array([0, 0, 0.1])), atol=1e-10)
    xs = kin.poses(frames)
    assert xs.shape == (len(frames), 8)
    for i, f in enumerate(frames):
        assert np.allclose(xs[i], kin.poses(f))


def test_one_forward_pass_per_update(monkeypatch):
    m = _mixed_joint_model()
    kin = Kinematics(m)
    calls = []
    real = pin.forwardKinematics
    monkeypatch.setattr(pin, "forwardKinematics", lambda *a: (calls.append(1), real(*a))[1])
    q, v, _ = _random_state(m, 0)
    kin.update(q, v)
    for _ in range(5):
        kin.pose_jacobian_derivatives(["tool", "slide", "tool"])
        kin.com_jacobian()
    assert len(calls) == 1


def test_errors_name_the_culprit():
    m = _mixed_joint_model()
    kin = Kinematics(m)
    with pytest.raises(UnknownNameError, match="tool"):  # the valid choices are listed
        kin.site("no_such_frame")
    with pytest.raises(WbcvfiError, match="q must have shape"):
        kin.update(np.zeros(m.nq + 1))
    kin.update(pin.neutral(m))
    with pytest.raises(WbcvfiError, match="velocities"):
        kin.pose_jacobian_derivatives("tool")
