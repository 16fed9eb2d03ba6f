"""The CDTS frames do not depend on the signs of the sites' unit DQs (x and −x are one pose).

The sites' poses carry the sign of their joint frame's quaternion (non-negative real part), which flips where
that frame's world rotation angle passes π. Before the relative pose x_r = x2* x1 was fixed to a non-negative
real part (:func:`wbcvfi.kinematics.cdts.relative_sign`), such a flip turned the absolute frame x_a = x2 x_r^½
by a half turn. The reference here is independent of the DQ code: Pinocchio's frame placements and scipy's
rotation vectors give the frame half way along the shorter relative rotation, R_a = R2 exp(½ log(R2ᵀ R1)),
p_a = (p1 + p2) / 2.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from wbcvfi.dq import algebra as dqa
from wbcvfi.engine import cdts
from wbcvfi.kinematics import Kinematics
from wbcvfi.kinematics.cdts import CooperativeFrames, absolute_pose, relative_pose
from wbcvfi.robots import load_robot

FRAMES = ("gripper_left_base_link", "gripper_right_base_link")


@pytest.fixture(scope="module")
def robot():
    return load_robot("talos_bimanual")


def _pose(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), p (3,)) of a unit DQ (scipy's quaternion order is x, y, z, w)."""
    return Rotation.from_quat([x[1], x[2], x[3], x[0]]).as_matrix(), dqa.translation(x)[1:]


def _reference(model, data, q):
    """(R_a, p_a, relative rotation angle [rad]) from Pinocchio's frame placements and scipy's rotation log."""
    pin.framesForwardKinematics(model, data, q)
    (R1, p1), (R2, p2) = ((data.oMf[model.getFrameId(f)].rotation, data.oMf[model.getFrameId(f)].translation)
                          for f in FRAMES)
    rel = Rotation.from_matrix(R2.T @ R1).as_rotvec()  # principal log: angle in [0, π]
    return R2 @ Rotation.from_rotvec(0.5 * rel).as_matrix(), 0.5 * (p1 + p2), float(np.linalg.norm(rel))


def test_absolute_frame_is_half_way_along_the_shorter_relative_rotation(robot):
    m = robot.model
    data = m.createData()
    kin = Kinematics(m)
    coop = CooperativeFrames(kin, list(FRAMES))
    rng = np.random.default_rng(3)
    flipped = checked = 0
    for _ in range(60):
        q = robot.random_configuration(rng)
        v = rng.normal(size=m.nv)
        R_ref, p_ref, angle = _reference(m, data, q)
        if angle > np.pi - 0.05:  # "half way" has two answers at a half turn
            continue
        kin.update(q, v)
        x1, x2 = kin.poses(coop.sites)
        flipped += float(np.dot(x1[:4], x2[:4])) < 0.0  # the sites' own signs give x_r a negative real part
        coop.update()
        XR, XA = cdts.absolute_jets(coop)  # the engine's compiled jets
        for xa, xr in ((XA[:, 0], XR[:, 0]), (coop.x_abs, coop.x_rel), (absolute_pose(x1, x2), relative_pose(x1, x2))):
            R, p = _pose(xa)
            assert np.abs(R - R_ref).max() < 1e-12 and np.abs(p - p_ref).max() < 1e-12
            assert xr[0] >= 0.0
        checked += 1
    assert checked >= 50 and flipped >= 5  # the test can fail: many states start from x_r of negative real part


def test_absolute_frame_is_continuous_where_a_site_quaternion_changes_sign(robot):
    """Along a joint path on which the left site's unit DQ from the kinematics changes sign (its joint frame
    passes a half turn), the absolute frame and its jets move smoothly: samples 1e-3 apart along the path differ
    by O(1e-3) (as poses: up to the DQ's sign), and the jet's ẋ equals the central difference of x."""
    m = robot.model
    kin = Kinematics(m)
    coop = CooperativeFrames(kin, list(FRAMES))
    rng = np.random.default_rng(5)
    grid = np.linspace(-0.4, 0.4, 81)
    for _ in range(300):  # a state and a direction along which the left site's DQ jumps to -x
        q0, dq = robot.random_configuration(rng), rng.normal(size=m.nv)
        xs = []
        for s in grid:
            kin.update(pin.integrate(m, q0, s * dq))
            xs.append(kin.poses(coop.sites)[0])
        jumps = [i for i in range(len(xs) - 1) if np.dot(xs[i], xs[i + 1]) < 0.0]
        if jumps:
            break
    else:
        pytest.fail("no sign change of the site's DQ found")
    h = 1e-3
    s_flip = grid[jumps[0]]
    prev = None

    def aligned(x, ref):
        return -x if np.dot(x, ref) < 0.0 else x

    for s in np.arange(s_flip - 0.02, s_flip + 0.03, h):
        q = pin.integrate(m, q0, s * dq)
        kin.update(q, dq)
        XA = cdts.absolute_jets(coop)[1].copy()
        x = XA[:, 0]
        if prev is not None:
            assert np.abs(aligned(x, prev) - prev).max() < 20 * h * np.linalg.norm(dq), s
        prev = x
        kin.update(pin.integrate(m, q, h * dq))
        xp = aligned(cdts.absolute_jets(coop)[1][:, 0], x)
        kin.update(pin.integrate(m, q, -h * dq))
        xm = aligned(cdts.absolute_jets(coop)[1][:, 0], x)
        assert np.abs((xp - xm) / (2 * h) - XA[:, 1]).max() < 1e-4 * max(1.0, np.abs(XA[:, 1]).max()), s
