"""Multi-contact parts of the runner (wbcvfi.engine.contacts) against independent references: scipy's convex
hull, point-in-polygon by edge cross products, Pinocchio's placements and CoM, and central differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial import ConvexHull

from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.engine.contacts import HeldFrame, SupportPolygon, euclidean, sliding_plane_equality
from wbcvfi.vfi import DistancePair, RobotPrimitive, StaticObstacle, distance_terms, point_state

HAND = "gripper_left_fingertip_1_link"


@pytest.fixture(scope="module")
def talos():
    robot = load_robot("talos")
    rng = np.random.default_rng(4)
    q = robot.q0.copy()
    q[7:] += rng.uniform(-0.25, 0.25, robot.model.nq - 7)
    return robot, q


def _polygon(talos):
    robot, q = talos
    kin = Kinematics(robot.model).update(q)
    sp = SupportPolygon(kin, ["left_sole_link", "right_sole_link"], [0.2, 0.12], {"hand": HAND})
    sp.vertices()  # the sole corners are taken at the first call
    sp.activate(["hand"])
    return robot, q, kin, sp


def test_support_polygon_hull_area_and_com_distances(talos):
    robot, q, kin, sp = _polygon(talos)
    m, d = robot.model, robot.model.createData()
    pin.framesForwardKinematics(m, d, q)
    corners = []
    for sole in ("left_sole_link", "right_sole_link"):
        M = d.oMf[m.getFrameId(sole)]
        corners += [M.act(np.array([sx * 0.1, sy * 0.06, 0.0])) for sx in (1, -1) for sy in (1, -1)]
    pts = np.vstack([corners, d.oMf[m.getFrameId(HAND)].translation])[:, :2]
    hull = ConvexHull(pts)
    assert sp.area() == pytest.approx(hull.volume, rel=1e-12)  # 2-D "volume" is the area
    assert len(sp.vertices()) == len(hull.vertices)
    com = pin.centerOfMass(m, d, q)[:2]
    terms = sp.com_terms(0.0, "com")
    poly = pts[hull.vertices]  # counter-clockwise
    edges = np.roll(poly, -1, axis=0) - poly
    inside = np.min((edges[:, 0] * (com[1] - poly[:, 1]) - edges[:, 1] * (com[0] - poly[:, 0])) / np.linalg.norm(edges, axis=1))
    assert terms.d.min() == pytest.approx(inside, abs=1e-12)  # signed distance to the nearest edge line
    assert np.allclose(sp.com_terms(0.03, "com").d, terms.d - 0.03)


def test_com_rows_jacobian_includes_the_moving_edges(talos):
    robot, q, kin, sp = _polygon(talos)
    terms = sp.com_terms(0.02, "com")
    assert any(hasattr(v, "placement") for v in sp.vertices())  # the hand is a hull vertex: its edges move
    h = 1e-6
    for i in range(robot.model.nv):
        dv = np.zeros(robot.model.nv)
        dv[i] = h
        kin.update(pin.integrate(robot.model, q, dv))
        up = sp.com_terms(0.02, "com").d
        kin.update(pin.integrate(robot.model, q, -dv))
        down = sp.com_terms(0.02, "com").d
        assert np.allclose(terms.J[:, i], (up - down) / (2 * h), atol=1e-7), i
    kin.update(q)


def test_sliding_plane_keeps_the_plane_and_lets_the_hand_slide(talos):
    robot, q, kin, _ = _polygon(talos)
    m = robot.model
    eq = sliding_plane_equality(kin, "gripper_left_base_link", "z", "slide")
    assert eq.A.shape == (3, m.nv) and np.allclose(eq.A @ eq.A.T, np.eye(3), atol=1e-12)  # rank 3, orthonormal
    _, s, Vt = np.linalg.svd(eq.A)
    null = Vt[3:]  # motions that keep the plane
    d = m.createData()

    def hand(qq):
        pin.framesForwardKinematics(m, d, qq)
        M = d.oMf[m.getFrameId("gripper_left_base_link")]
        return M.rotation[:, 2].copy(), float(M.rotation[:, 2] @ M.translation), M.translation.copy()

    n0, d0, p0 = hand(q)
    rng = np.random.default_rng(0)
    moved = []
    for _ in range(5):
        v = null.T @ rng.normal(size=null.shape[0])
        n1, d1, p1 = hand(pin.integrate(m, q, 1e-4 * v))
        assert np.linalg.norm(n1 - n0) < 1e-7 and abs(d1 - d0) < 1e-7  # the plane stays (to O(h^2))
        moved.append(np.linalg.norm(p1 - p0))
    assert max(moved) > 1e-6  # ... while the hand moves within it


def test_held_frame_pulls_back_to_its_reference(talos):
    robot, q, kin, _ = _polygon(talos)
    m = robot.model
    held = HeldFrame("left_sole_link", "foot", gain=2.0)
    held(kin)  # takes the reference here
    dq = np.zeros(m.nv)
    dq[6 + 2] = 0.02  # a hip joint moves: the sole leaves its pose
    q1 = pin.integrate(m, q, dq)
    eq = held(kin.update(q1))
    v = np.linalg.lstsq(eq.A, eq.b, rcond=None)[0]  # a velocity meeting the equality exactly
    d = m.createData()

    def sole(qq):
        pin.framesForwardKinematics(m, d, qq)
        return d.oMf[m.getFrameId("left_sole_link")].copy()

    ref, now = sole(q), sole(q1)
    err = pin.log6(ref.inverse() * now).vector
    after = pin.log6(ref.inverse() * sole(pin.integrate(m, q1, 1e-3 * v))).vector
    assert np.linalg.norm(after) < np.linalg.norm(err) * (1 - 2.0 * 1e-3) + 1e-7  # decays at the gain's rate
    held.phase_started()
    assert held.reference is not None  # hold "initial" keeps its reference across phases
    per_phase = HeldFrame("left_sole_link", "foot", hold="phase")
    per_phase(kin)
    per_phase.phase_started()
    assert per_phase.reference is None


def test_euclidean_distance_terms_fd():
    robot = load_robot("ur5")
    kin = Kinematics(robot.model)
    ball = StaticObstacle("point", point_state([0.5, 0.1, 0.4]).value)
    pair = [DistancePair("d", RobotPrimitive("point", "tool0"), ball)]
    rng = np.random.default_rng(1)
    q, v = robot.q0 + rng.uniform(-0.3, 0.3, 6), rng.uniform(-1, 1, 6)
    t = euclidean(distance_terms(kin.update(q, v), pair, second_order=True), v)

    def dist(qq):
        pin.framesForwardKinematics(robot.model, d, qq)
        return np.linalg.norm(d.oMf[robot.model.getFrameId("tool0")].translation - [0.5, 0.1, 0.4])

    d = robot.model.createData()
    assert t.d[0] == pytest.approx(dist(q), abs=1e-12)
    h = 1e-6
    fd = [(dist(q + h * e) - dist(q - h * e)) / (2 * h) for e in np.eye(6)]
    assert np.allclose(t.J[0], fd, atol=1e-8)
    h = 1e-4
    acc = (dist(q + h * v) - 2 * dist(q) + dist(q - h * v)) / h**2  # q(s) = q + v s: q_dd = 0
    assert t.Jdot_qdot[0] + t.zeta_dot[0] == pytest.approx(acc, abs=1e-5)
