"""Cooperative dual task-space Jacobians against central finite differences on talos_bimanual,
and the log/exp Jacobians near their small-angle series branch."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import wbcvfi.dq as dq
from wbcvfi.kinematics import Kinematics
from wbcvfi.kinematics.cdts import (
    absolute_pose,
    absolute_pose_jacobian,
    quaternion_exp_jacobian,
    quaternion_log_jacobian,
    relative_pose,
    relative_pose_jacobian,
)
from wbcvfi.robots import load_robot

FR = ["gripper_left_base_link", "gripper_right_base_link"]


@pytest.fixture(scope="module")
def bimanual():
    return load_robot("talos_bimanual")


def _fd(fn, q, model, h=1e-6):
    cols = []
    for k in range(model.nv):
        e = np.zeros(model.nv)
        e[k] = h
        cols.append((fn(pin.integrate(model, q, e)) - fn(pin.integrate(model, q, -e))) / (2 * h))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("seed", range(4))
def test_relative_and_absolute_jacobians(bimanual, seed):
    m = bimanual.model
    kin = Kinematics(m)
    q = bimanual.random_configuration(np.random.default_rng(seed))

    def poses(qq):
        kin.update(qq)
        return kin.pose_jacobians(FR)

    x, J = poses(q)
    Jr = relative_pose_jacobian(x[0], J[0], x[1], J[1])
    Ja = absolute_pose_jacobian(x[0], J[0], x[1], J[1])
    fr = _fd(lambda qq: relative_pose(*poses(qq)[0]), q, m)
    fa = _fd(lambda qq: absolute_pose(*poses(qq)[0]), q, m)
    assert np.abs(Jr - fr).max() < 1e-7
    assert np.abs(Ja - fa).max() < 1e-7
    xa = absolute_pose(x[0], x[1])
    assert dq.is_unit(xa)
    # the absolute frame's origin is the midpoint of the two end-effectors
    mid = 0.5 * (dq.translation(x[0]) + dq.translation(x[1]))
    assert np.allclose(dq.translation(xa), mid, atol=1e-12)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-7, 1e-3, 1.0, 3.0])
def test_log_exp_jacobians_against_fd(angle):
    axis = np.array([0.2, -0.7, 0.4])
    axis /= np.linalg.norm(axis)
    r = dq.quat_from_axis_angle(axis, angle)
    h = 1e-7
    # log: differentiate along tangent directions of the unit sphere, r(t) = r exp(t w)
    for w in np.eye(3):
        rt = lambda t: dq.qmul(r, dq.qexp_pure(np.r_[0.0, t * w]))  # noqa: E731
        rdot = (rt(h) - rt(-h)) / (2 * h)
        fd = (dq.qlog_unit(rt(h)) - dq.qlog_unit(rt(-h))) / (2 * h)
        assert np.allclose(quaternion_log_jacobian(r) @ rdot, fd, atol=1e-6)
    g = np.r_[0.0, 0.5 * angle * axis]
    for w in np.eye(3):
        e = np.r_[0.0, w]
        fd = (dq.qexp_pure(g + h * e) - dq.qexp_pure(g - h * e)) / (2 * h)
        assert np.allclose(quaternion_exp_jacobian(g) @ e, fd, atol=1e-6)


@pytest.mark.parametrize("seed", range(3))
def test_compiled_frames_against_numpy_and_fd(bimanual, seed):
    """CooperativeFrames (the compiled kernel of wbcvfi.kinematics.cdts_compiled) against the numpy formulas and
    central differences of the poses, at random configurations and with the two grippers' rotations nearly equal
    (the log's small-angle branch)."""
    from wbcvfi.kinematics.cdts import CooperativeFrames
    from wbcvfi.kinematics.cdts_compiled import cdts_frames

    m = bimanual.model
    kin = Kinematics(m)
    coop = CooperativeFrames(kin, FR)
    q = bimanual.random_configuration(np.random.default_rng(10 + seed))
    kin.update(q)
    coop.update()
    x, J = kin.pose_jacobians(FR)
    np.testing.assert_allclose(coop.x_rel, relative_pose(x[0], x[1]), atol=1e-14)
    np.testing.assert_allclose(coop.J_rel, relative_pose_jacobian(x[0], J[0], x[1], J[1]), atol=1e-13)
    np.testing.assert_allclose(coop.x_abs, absolute_pose(x[0], x[1]), atol=1e-14)
    np.testing.assert_allclose(coop.J_abs, absolute_pose_jacobian(x[0], J[0], x[1], J[1]), atol=1e-13)
    J_abs = coop.J_abs.copy()
    fa = _fd(lambda qq: (kin.update(qq), coop.update().x_abs.copy())[1], q, m)
    assert np.abs(J_abs - fa).max() < 1e-7
    # nearly equal rotations: frame 2 = frame 1 turned by 1e-8 rad and moved
    x2 = dq.mul(x[0], dq.from_rt(dq.quat_from_axis_angle([0.3, -0.2, 0.9], 1e-8), [0.1, 0.2, -0.05]))
    out = [np.empty(8), np.empty((8, m.nv)), np.empty(8), np.empty((8, m.nv))]
    cdts_frames(x[0], J[0], x2, J[1], *out)
    np.testing.assert_allclose(out[2], absolute_pose(x[0], x2), atol=1e-14)
    np.testing.assert_allclose(out[3], absolute_pose_jacobian(x[0], J[0], x2, J[1]), atol=1e-12)
