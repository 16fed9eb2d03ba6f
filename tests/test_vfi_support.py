"""Support polygon area, plane-plane task and CoM-plane distances
(wbcvfi.vfi.support_polygon, wbcvfi.vfi.plane_task, wbcvfi.vfi.com).

References: Pinocchio placements / centre of mass, 5-point FD along q(t) = q0 ⊕ (v t + ½ a t²),
Heron's formula and the thesis' own SPA Jacobian (4.45)-(4.52) for non-degenerate triangles.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from test_vfi_angle import check_terms, frame_placement, rel_err, robot, trajectory

from wbcvfi.dq.primitives import plane_from_point_normal
from wbcvfi.errors import ShapeError
from wbcvfi.kinematics import Kinematics
from wbcvfi.vfi.com import com_plane_distances, support_planes
from wbcvfi.vfi.plane_task import plane_task
from wbcvfi.vfi.support_polygon import (
    ccw_order,
    polygon_area,
    polygon_area_gradient,
    support_polygon_area,
    support_polygon_area_terms,
)

RTOL = 1e-6


def _cross_area(p: np.ndarray) -> float:
    """Signed area of a triangle (3, >=2) from the 2-D cross product (b - a) x (c - a) / 2."""
    u, w = p[1, :2] - p[0, :2], p[2, :2] - p[0, :2]
    return 0.5 * (u[0] * w[1] - u[1] * w[0])


# ----------------------------------------------------------------------------- polygon area
def test_polygon_area_closed_forms():
    square = np.array([[0, 0], [2, 0], [2, 1], [0, 1.0]])
    assert polygon_area(square) == pytest.approx(2.0)
    assert polygon_area(square[::-1]) == pytest.approx(-2.0)  # clockwise: negative
    rng = np.random.default_rng(0)
    tri = rng.normal(size=(3, 3))
    a, b, c = (np.linalg.norm(tri[i, :2] - tri[j, :2]) for i, j in ((0, 1), (1, 2), (2, 0)))
    s = (a + b + c) / 2
    assert abs(polygon_area(tri)) == pytest.approx(np.sqrt(s * (s - a) * (s - b) * (s - c)), rel=1e-12)
    shuffled = square[[2, 0, 3, 1]]
    assert polygon_area(shuffled[ccw_order(shuffled)]) == pytest.approx(2.0)
    with pytest.raises(ShapeError):
        polygon_area(np.zeros((2, 2)))


def _thesis_triangle_jacobian(p_b, p_c, p_d):
    """dA/dp_c of the triangle (p_b, p_c, p_d) by the thesis' route (4.43)-(4.52) (non-degenerate only).

    a = ||p_c - p_d||, b = ||p_c - p_b||, c = ||p_d - p_b||, A = ½ a b sin(phi_c),
    phi_c = arccos((a² + b² - c²) / (2ab)); chain rule written out as in the thesis.
    """
    a, b = np.linalg.norm(p_c - p_d), np.linalg.norm(p_c - p_b)
    c = np.linalg.norm(p_d - p_b)
    phi = np.arccos((a * a + b * b - c * c) / (2 * a * b))
    J_a, J_b = (p_c - p_d) / a, (p_c - p_b) / b  # (4.43), (4.44)
    J_u = (c * c + a * a - b * b) / (2 * a * a * b) * J_a + (c * c - a * a + b * b) / (2 * a * b * b) * J_b  # (4.49)
    J_phi = -J_u / np.sqrt(1 - np.cos(phi) ** 2)  # (4.47), (4.51)
    return 0.5 * (b * np.sin(phi) * J_a + a * np.sin(phi) * J_b) + 0.5 * a * b * np.cos(phi) * J_phi  # (4.45), (4.52)


def test_area_gradient_matches_thesis_jacobian():
    rng = np.random.default_rng(1)
    for _ in range(20):
        p_b, p_c, p_d = rng.normal(size=(3, 2))
        order = np.array([p_b, p_c, p_d])
        if polygon_area(order) < 0:
            order = order[::-1]
        G = polygon_area_gradient(order)
        g_c = G[1]  # the middle vertex is p_c in both orders
        np.testing.assert_allclose(g_c, _thesis_triangle_jacobian(p_b, p_c, p_d), rtol=1e-9, atol=1e-12)


def test_area_terms_exact_at_collinear_points():
    """Exactly collinear triangle: area 0, finite gradient equal to the FD of the cross-product area."""
    p = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [2.0, 2.0, 0.0]])
    J = np.zeros((3, 3, 3))
    J[1] = np.eye(3)  # the middle point moves freely
    T = support_polygon_area_terms(p, J, qdot=np.array([0.3, -0.2, 0.1]), J_points_dot=np.zeros((3, 3, 3)))
    assert T.d[0] == 0.0
    for k in range(2):
        e = np.zeros(3)
        e[k] = 1e-6
        fd = (_cross_area(p + np.outer([0, 1, 0], e)) - _cross_area(p - np.outer([0, 1, 0], e))) / 2e-6
        assert T.J[0, k] == pytest.approx(fd, rel=1e-9)
    assert np.isfinite(T.Jdot_qdot).all()


def _area_along(rob, q_at, vertices):
    """t -> signed area of the triangle of ``vertices`` (frame names or fixed points (3,)) from Pinocchio."""
    data = rob.model.createData()

    def area(t):
        q = q_at(t)
        return _cross_area(np.array([
            frame_placement(rob, data, q, v).translation if isinstance(v, str) else v for v in vertices
        ]))

    return area


@pytest.mark.parametrize("name,vertices", [
    ("talos", ["left_sole_link", "right_sole_link", "gripper_left_base_link"]),  # all on the robot (free-flyer)
    ("panda", ["panda_link4", np.array([0.6, -0.4, 0.0]), "panda_hand_tcp"]),
])
def test_support_polygon_area_matches_fd(name, vertices):
    rob = robot(name)
    q0, v, a, q_at = trajectory(rob, seed=4)
    T = support_polygon_area(Kinematics(rob.model).update(q0, v), vertices, second_order=True)
    check_terms(T, _area_along(rob, q_at, vertices), q0, v, a, rob, floor=1e-2)


@pytest.mark.parametrize("name,frame", [("ur5", "tool0"), ("panda", "panda_hand_tcp"), ("talos", "gripper_left_base_link")])
@pytest.mark.parametrize("offset", [1e-3, 1e-7, 0.0], ids=["thin", "nearly-collinear", "collinear"])
def test_support_polygon_area_near_degenerate_triangle(name, frame, offset):
    """Fixed a, b and the moving contact c(q0) (nearly) collinear: A ~ offset, J and J̇ q̇ still exact."""
    rob = robot(name)
    q0, v, a, q_at = trajectory(rob, seed=4)
    c0 = frame_placement(rob, rob.model.createData(), q0, frame).translation
    u, nrm = np.array([0.6, 0.8, 0.0]), np.array([-0.8, 0.6, 0.0])
    vertices = [c0 + 0.5 * u, c0 + 1.1 * u + offset * nrm, frame]
    T = support_polygon_area(Kinematics(rob.model).update(q0, v), vertices, second_order=True)
    assert abs(T.d[0]) <= 0.3 * offset + 1e-15  # degenerate indeed: A = ½ |ab| offset · (0.5/1.1)
    check_terms(T, _area_along(rob, q_at, vertices), q0, v, a, rob, floor=1e-2)


def test_support_polygon_quadrilateral_two_triangles():
    """(4.41): A = A1 + A2, the quadrilateral split along a diagonal, with fixed feet points."""
    rob = robot("talos")
    q0, v, a, q_at = trajectory(rob, seed=9)
    kin = Kinematics(rob.model).update(q0, v)
    hand = dict(zip(["x", "y"], frame_placement(rob, rob.model.createData(), q0, "gripper_left_base_link").translation))
    feet = [np.array([hand["x"] - 0.3, hand["y"] - 0.4, 0]), np.array([hand["x"] + 0.2, hand["y"] - 0.5, 0]),
            np.array([hand["x"] - 0.5, hand["y"] + 0.1, 0])]
    T = support_polygon_area(kin, [feet[0], feet[1], "gripper_left_base_link", feet[2]], second_order=True)
    p_c = np.array([hand["x"], hand["y"], 0])
    A1 = _cross_area(np.array([feet[0], feet[1], feet[2]]))
    A2 = _cross_area(np.array([feet[1], p_c, feet[2]]))
    assert T.d[0] == pytest.approx(A1 + A2, rel=1e-12)
    assert T.d[0] > 0


# ------------------------------------------------------------------------------ plane task
@pytest.mark.parametrize("name,frame", [("panda", "panda_hand_tcp"), ("talos", "gripper_left_base_link")])
def test_plane_task_matches_fd_with_moving_target(name, frame):
    rob = robot(name)
    data = rob.model.createData()
    q0, v, a, q_at = trajectory(rob, seed=6)
    w, p0, n0 = np.array([0.2, -0.5, 0.3]), np.array([0.4, 0.1, 0.7]), np.array([0.1, 0.2, 1.0]) / np.linalg.norm([0.1, 0.2, 1.0])
    pv = np.array([0.05, -0.1, 0.2])

    def target(t):
        return plane_from_point_normal(p0 + pv * t, pin.exp3(w * t) @ n0)

    def err(t):
        M = frame_placement(rob, data, q_at(t), frame)
        n = M.rotation[:, 2]
        return np.array([*n, M.translation @ n]) - target(t)[[1, 2, 3, 4]]

    # closed-form rates of the target plane: n(t) = exp(ŵ t) n0, d(t) = <p0 + pv t, n(t)>
    W = pin.skew(w)
    nd, ndd = W @ n0, W @ W @ n0
    target_dot = np.zeros(8)
    target_dot[1:4], target_dot[4] = nd, pv @ n0 + p0 @ nd
    target_ddot = np.zeros(8)
    target_ddot[1:4], target_ddot[4] = ndd, 2 * pv @ nd + p0 @ ndd
    kin = Kinematics(rob.model).update(q0, v)
    T = plane_task(kin, frame, target(0.0), target_dot=target_dot, target_ddot=target_ddot, second_order=True)
    assert T.names == ["plane_task.nx", "plane_task.ny", "plane_task.nz", "plane_task.d"]
    check_terms(T, err, q0, v, a, rob)
    T8 = plane_task(kin, frame, target(0.0), rows="vec8", name="contact")
    assert T8.k == 8 and np.allclose(T8.d[[0, 5, 6, 7]], 0) and np.allclose(T8.J[[0, 5, 6, 7]], 0)
    np.testing.assert_allclose(T8.d[1:5], T.d)


def test_plane_task_zero_for_any_point_of_the_hand_plane():
    rob = robot("panda")
    data = rob.model.createData()
    q0 = trajectory(rob, seed=1)[0]
    M = frame_placement(rob, data, q0, "panda_hand_tcp")
    kin = Kinematics(rob.model).update(q0)
    T = plane_task(kin, "panda_hand_tcp", plane_from_point_normal(M.translation + [0.3, -0.2, 0] @ M.rotation.T, M.rotation[:, 2]))
    np.testing.assert_allclose(T.d, 0.0, atol=1e-12)  # a point in the hand plane: same plane
    with pytest.raises(ShapeError):
        plane_task(kin, "panda_hand_tcp", np.ones(8))
    with pytest.raises(ShapeError):
        plane_task(kin, "panda_hand_tcp", plane_from_point_normal(M.translation, [0, 0, 1.0]), rows="bad")


# --------------------------------------------------------------------------------- CoM planes
def test_support_planes_closed_form():
    P = support_planes(np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]]), margin=0.1)
    np.testing.assert_allclose(P[:, 1:4], [[0, 1, 0], [-1, 0, 0], [0, -1, 0], [1, 0, 0]], atol=1e-15)
    np.testing.assert_allclose(P[:, 4], [0.1, -0.9, -0.9, 0.1])
    with pytest.raises(ShapeError):
        support_planes(np.array([[0, 0], [0, 1], [1, 1], [1, 0.0]]))  # clockwise


@pytest.mark.parametrize("name", ["talos", "talos_upper_body", "ur5"])
def test_com_plane_distances_match_pinocchio_fd(name):
    rob = robot(name)
    data = rob.model.createData()
    q0, v, a, q_at = trajectory(rob, seed=8)
    c0 = pin.centerOfMass(rob.model, data, q0)
    square = c0[:2] + np.array([[-0.1, -0.15], [0.12, -0.1], [0.1, 0.2], [-0.15, 0.1]])
    planes = support_planes(square)
    # one plane rotates about the vertical through its point and translates: a moving support region
    w, pv, p3 = np.array([0, 0, 0.7]), np.array([0.1, -0.05, 0]), np.array([*square[3], 0])
    n3 = planes[3, 1:4]

    def plane3(t):
        return plane_from_point_normal(p3 + pv * t, pin.exp3(w * t) @ n3)

    W = pin.skew(w)
    dots, ddots = np.zeros((4, 8)), np.zeros((4, 8))
    dots[3, 1:4], dots[3, 4] = W @ n3, pv @ n3 + p3 @ (W @ n3)
    ddots[3, 1:4], ddots[3, 4] = W @ W @ n3, 2 * pv @ (W @ n3) + p3 @ (W @ W @ n3)

    def dist(t):
        c = pin.centerOfMass(rob.model, data, q_at(t))
        pl = planes.copy()
        pl[3] = plane3(t)
        return pl[:, 1:3] @ c[:2] - pl[:, 4]

    kin = Kinematics(rob.model).update(q0, v)
    T = com_plane_distances(kin, planes, plane_dots=dots, plane_ddots=ddots, second_order=True)
    check_terms(T, dist, q0, v, a, rob)
    assert np.all(T.d > 0)  # the CoM projection is inside the region
    assert T.names == [f"com_plane_{i}" for i in range(4)]
    T_out = com_plane_distances(kin, support_planes(square + [0.5, 0]))
    assert T_out.d[3] < 0  # shifted region: the CoM is outside the 4th (left) plane


def test_com_projection_ignores_height_of_tilted_plane():
    """project=True measures the point (x, y, 0); project=False the CoM itself."""
    rob = robot("panda")
    kin = Kinematics(rob.model).update(rob.q0)
    c = pin.centerOfMass(rob.model, rob.model.createData(), rob.q0)
    n = np.array([0.6, 0.0, 0.8])
    pl = plane_from_point_normal(np.zeros(3), n)
    assert com_plane_distances(kin, pl).d[0] == pytest.approx(n[0] * c[0], abs=1e-12)
    assert com_plane_distances(kin, pl, project=False).d[0] == pytest.approx(n @ c, abs=1e-12)
    assert rel_err(com_plane_distances(kin, pl, project=False).J, n @ pin.jacobianCenterOfMass(rob.model, rob.model.createData(), rob.q0)) < 1e-9
