"""The compiled CDTS jets (wbcvfi.kinematics.cdts_jets) against the numpy matrix formulas (CD.1)-(CD.5) of
wbcvfi.engine.cdts (the oracle), the library's distance and angle functions, and central finite differences
along q(t) = q ⊕ t q̇ (on which q̈ = 0: the rate of J q̇ is J̇ q̇)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.dq import algebra as dqa
from wbcvfi.dq.primitives import AXES, line_from_pose
from wbcvfi.engine import cdts
from wbcvfi.engine.contacts_numpy import pose_error
from wbcvfi.kinematics import Kinematics
from wbcvfi.kinematics.cdts import CooperativeFrames
from wbcvfi.kinematics.cdts_jets import frame_axis_jet, frame_point_jet, twist_jet
from wbcvfi.kinematics.jacobians import (
    line_jacobian, line_jacobian_derivative, twist_jacobian, twist_jacobian_derivative,
)
from wbcvfi.robots import load_robot
from wbcvfi.vfi import TrajectoryObstacle, plane_state
from wbcvfi.vfi.angle import cone_bound, line_angle_terms, upper_margin
from wbcvfi.vfi.distances import point_to_plane_distance_terms

FLIP = dqa.from_axis_angle(np.array([0.0, 0.0, 1.0]), np.pi, np.zeros(3))
OFFSET = np.array([-0.12, 0.03, 0.05])


@pytest.fixture(scope="module")
def bimanual():
    return load_robot("talos_bimanual")


def _state(robot, seed):
    m = robot.model
    rng = np.random.default_rng(seed)
    kin = Kinematics(m)
    coop = CooperativeFrames(kin, ["gripper_left_base_link", kin.site("gripper_right_base_link", FLIP)])
    return kin, coop, robot.random_configuration(rng), rng.normal(size=m.nv)


@pytest.mark.parametrize("seed", range(4))
def test_jets_equal_the_matrix_formulas(bimanual, seed):
    """x, J, J q̇ and J̇ q̇ of x_rel and x_abs; the point, axis and twist jets."""
    kin, coop, q, v = _state(bimanual, seed)
    kin.update(q, v)
    r = cdts.cooperative_rates(coop)  # (CD.1)-(CD.4), matrix by matrix
    XR, XA = cdts.absolute_jets(coop)
    for X, x, J, Jd in ((XR, r.x_rel, r.J_rel, r.J_rel_dot), (XA, r.x_abs, r.J_abs, r.J_abs_dot)):
        assert np.abs(X[:, 0] - x).max() < 1e-14
        assert np.abs(X[:, 3:] - J).max() < 1e-13
        assert np.abs(X[:, 1] - J @ v).max() < 1e-13
        assert np.abs(Jd @ v).max() > 0.1  # a state with a real drift acceleration
        assert np.abs(X[:, 2] - Jd @ v).max() < 1e-12
    p, J_p, J_p_dot = cdts.absolute_point(coop, OFFSET, second_order=True)
    P = frame_point_jet(XA, dqa.from_translation(OFFSET))
    assert np.abs(P[:, 0] - p).max() < 1e-14 and np.abs(P[:, 3:] - J_p).max() < 1e-13
    assert np.abs(P[:, 2] - J_p_dot @ v).max() < 1e-12
    for axis in "xyz":
        L = frame_axis_jet(XA, AXES[axis])
        assert np.abs(L[:, 0] - line_from_pose(r.x_abs, axis)[:4]).max() < 1e-14
        assert np.abs(L[:, 3:] - line_jacobian(r.x_abs, r.J_abs, axis)[:4]).max() < 1e-13
        Ld = line_jacobian_derivative(r.x_abs, r.J_abs, r.J_abs @ v, r.J_abs_dot, axis)[:4]
        assert np.abs(L[:, 2] - Ld @ v).max() < 1e-12
    J_xi, acc = twist_jet(XR)
    assert np.abs(J_xi - twist_jacobian(r.x_rel, r.J_rel)).max() < 1e-13
    Jxd = twist_jacobian_derivative(r.x_rel, r.J_rel, r.J_rel @ v, r.J_rel_dot)
    assert np.abs(acc - Jxd @ v).max() < 1e-12


def test_velocity_level_jets_have_no_rates_and_the_first_order_frames(bimanual):
    kin, coop, q, _ = _state(bimanual, 7)
    kin.update(q)
    coop.update()  # the compiled first-order frames (log/exp half pose)
    XR, XA = cdts.absolute_jets(coop)
    assert np.array_equal(XA[:, 1:3], np.zeros((8, 2)))
    assert np.abs(XA[:, 0] - coop.x_abs).max() < 1e-14 and np.abs(XA[:, 3:] - coop.J_abs).max() < 1e-13
    assert np.abs(XR[:, 3:] - coop.J_rel).max() < 1e-13


def test_site_jet_rates_are_finite_differences_of_the_frames(bimanual):
    """The jets' ẋ and ẍ₀ of x_abs, independently: central differences of Kinematics poses along q ⊕ t q̇."""
    kin, coop, q, v = _state(bimanual, 11)
    m = bimanual.model

    def x_abs(h):
        kin.update(pin.integrate(m, q, h * v))
        coop.update()
        return coop.x_abs.copy()

    h = 1e-4
    rate = (x_abs(h) - x_abs(-h)) / (2 * h)
    second = (x_abs(h) - 2 * x_abs(0.0) + x_abs(-h)) / h ** 2
    kin.update(q, v)
    XA = cdts.absolute_jets(coop)[1]
    assert np.allclose(XA[:, 1], rate, atol=1e-7)
    assert np.abs(second).max() > 0.1
    assert np.allclose(XA[:, 2], second, atol=1e-5)


def _moving_plane():
    n0 = np.array([0.2, 0.1, 1.0]) / np.linalg.norm([0.2, 0.1, 1.0])

    def fn(t):  # a tilting, rising plane: ṅ, n̈, δ̇, δ̈ all non-zero
        a = 0.4 * np.sin(1.3 * t)
        c, s = np.cos(a), np.sin(a)
        ad, add = 0.4 * 1.3 * np.cos(1.3 * t), -0.4 * 1.3 ** 2 * np.sin(1.3 * t)
        R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        Rd = ad * np.array([[-s, 0, c], [0, 0, 0], [-c, 0, -s]])
        Rdd = add * np.array([[-s, 0, c], [0, 0, 0], [-c, 0, -s]]) + ad ** 2 * np.array([[-c, 0, -s], [0, 0, 0], [s, 0, -c]])
        p = np.array([0.5, 0.0, 0.75 + 0.1 * t ** 2])
        return plane_state(p, R @ n0, [0, 0, 0.2 * t], [0, 0, 0.2], Rd @ n0, Rdd @ n0)

    return TrajectoryObstacle("plane", fn)


def _expected_jet(ref, v):
    """The jet [d, ḋ, d̈₀, J] of library terms: ḋ = J q̇ + ζ, d̈₀ = J̇ q̇ + ζ̇ (v None: ḋ = ζ, d̈₀ = 0)."""
    if v is None:
        return np.r_[ref.d[0], ref.zeta[0], 0.0, ref.J[0]]
    return np.r_[ref.d[0], ref.J[0] @ v + ref.zeta[0], ref.Jdot_qdot[0] + ref.zeta_dot[0], ref.J[0]]


@pytest.mark.parametrize("second", [False, True])
def test_absolute_plane_tilt_task_and_hold_equal_the_library_functions(bimanual, second):
    """The engine's CDTS rows (AbsoluteRow: the compiled row formulas on the point's / axis's jet; the task and
    the tilt cone of the runner) against the library's functions on the oracle's matrices; the numpy terms
    (absolute_plane_terms, absolute_tilt_terms) are those library functions."""
    kin, coop, q, v = _state(bimanual, 3)
    kin.update(q, v if second else None)
    vv = v if second else None
    plane, t = _moving_plane(), 0.7
    p, J_p, J_p_dot = cdts.absolute_point(coop, OFFSET, second_order=second)
    s = plane.state(t)
    extra = dict(J_r_dot=J_p_dot, q_dot=v) if second else {}
    ref = point_to_plane_distance_terms(p, J_p, s.value, s.dot, s.ddot, names=["plane"], **extra)
    assert abs(ref.zeta[0]) > 0.01
    got = cdts.AbsoluteRow(coop, "plane", offset=OFFSET, plane=plane).jets(t, vv)
    assert got.shape == (1, 3 + bimanual.model.nv)
    assert np.abs(got[0] - _expected_jet(ref, vv)).max() < 1e-12
    if second:
        assert abs(ref.zeta_dot[0]) > 0.01
    task = cdts.AbsolutePlaneTask(coop, OFFSET, plane, 0.02)
    assert np.array_equal(task.jets(kin, t, vv), got - np.r_[0.02, np.zeros(got.shape[1] - 1)])
    terms = cdts.absolute_plane_terms(coop, OFFSET, plane, t, second, "plane")
    assert np.array_equal(terms.d, ref.d) and np.array_equal(terms.J, ref.J) and (terms.Jdot_qdot is None) != second
    # tilt margin (4.28)
    x, J = coop.update().x_abs, coop.J_abs
    ref_l = dict(qdot=v, J_l_dot=line_jacobian_derivative(x, J, J @ v, cdts.cooperative_rates(coop).J_abs_dot, "x")[:4]) \
        if second else {}
    ref = upper_margin(line_angle_terms(line_from_pose(x, "x")[:4], line_jacobian(x, J, "x")[:4],
                                        np.r_[0.0, np.array([0.1, 0, 1]) / np.linalg.norm([0.1, 0, 1])], **ref_l),
                       cone_bound(0.3))
    cone = cdts.AbsoluteTiltCone("tilt", coop, axis="x", reference=[0.1, 0, 1], phi_safe=0.3)
    got = cone.jets(kin, t, vv)
    assert np.abs(got[0] - _expected_jet(ref, vv)).max() < 1e-12
    tilt = cone.evaluate(kin, t, second)
    assert np.abs(tilt.d - ref.d).max() < 1e-14 and np.abs(tilt.J - ref.J).max() < 1e-13
    assert cone.monitor(got[:, 0], q).value[0] == pytest.approx(np.arccos(1.0 - (cone_bound(0.3) - got[0, 0]) / 2.0))
    # position task and the relative-pose hold (CD.5) with a gain
    task = cdts.absolute_position_task(coop, OFFSET, np.array([0.4, 0.1, 0.9]), second)
    assert np.abs(task.e - (p[1:] - [0.4, 0.1, 0.9])).max() < 1e-14 and np.abs(task.J - J_p[1:]).max() < 1e-13
    pj = cdts.AbsolutePositionTask(coop, OFFSET, [0.4, 0.1, 0.9]).jets(kin, t, vv)  # the engine's task jets
    assert pj.shape == (3, 3 + bimanual.model.nv)
    assert np.abs(pj[:, 0] - (p[1:] - [0.4, 0.1, 0.9])).max() < 1e-14 and np.abs(pj[:, 3:] - J_p[1:]).max() < 1e-13
    if second:
        assert np.abs(pj[:, 1] - J_p[1:] @ v).max() < 1e-13 and np.abs(pj[:, 2] - (J_p_dot @ v)[1:]).max() < 1e-12
    else:
        assert np.array_equal(pj[:, 1:3], np.zeros((3, 2)))
    hold = cdts.RelativePoseHold(coop, "hold", gain=2.0, second_order=second)
    hold.reference = dqa.mul(coop.x_rel, dqa.from_axis_angle(np.array([1.0, 0, 0]), 0.05, np.array([0.01, 0, 0])))
    eq = hold(kin)
    J_xi = twist_jacobian(coop.x_rel, coop.J_rel)
    e = pose_error(coop.x_rel, hold.reference)  # the numpy oracle
    assert np.abs(eq.A - J_xi).max() < 1e-13
    if second:
        r = cdts.cooperative_rates(coop)
        Jxd = twist_jacobian_derivative(r.x_rel, r.J_rel, r.J_rel @ v, r.J_rel_dot)
        want = -Jxd @ v - 4.0 * (J_xi @ v) - 4.0 * e
        assert np.abs(task.need_second_order() - (J_p_dot @ v)[1:]).max() < 1e-12
    else:
        want = -2.0 * e
    assert np.abs(e).max() > 0.01
    assert np.abs(eq.b - want).max() < 1e-12


@pytest.mark.parametrize("robot_name", ["talos_bimanual", "talos"])
def test_compiled_forward_pass_and_kinematics_routes_agree(robot_name):
    """The sites' pose jets from the compiled forward pass (the engine's route) and from the Kinematics' poses
    (the fallback for joints that pass does not cover) give the same CDTS jets, on a fixed base and on the
    free-flyer Talos, and the compiled route matches the matrix oracle there too."""
    robot = load_robot(robot_name)
    kin, coop, q, v = _state(robot, 5)
    kin.update(q, v)
    assert cdts.cooperative_step(coop).tables is not None and not cdts.needs_poses(coop)
    XR, XA = cdts.absolute_jets(coop)
    coop._step = cdts.CooperativeStep(coop, compiled=False)  # the Kinematics route
    XR0, XA0 = cdts.absolute_jets(coop)
    assert cdts.needs_poses(coop)
    assert np.abs(XA - XA0).max() < 1e-12 and np.abs(XR - XR0).max() < 1e-12
    r = cdts.cooperative_rates(coop)
    assert np.abs(XA[:, 2] - r.J_abs_dot @ v).max() < 1e-12 and np.abs(XA[:, 3:] - r.J_abs).max() < 1e-13


@pytest.mark.parametrize("kind", ["plane", "tilt"])
def test_absolute_rows_against_central_differences(bimanual, kind):
    """AbsoluteRow's jet, independently: J w is the central difference of d along q ⊕ h w, ḋ and d̈₀ the first
    and second central differences of d(q ⊕ h q̇, t + h) (q̈ = 0; the moving plane's ζ, ζ̇ included)."""
    m = bimanual.model
    kin, coop, q, v = _state(bimanual, 13)
    plane = _moving_plane()
    row = (cdts.AbsoluteRow(coop, "plane", offset=OFFSET, plane=plane) if kind == "plane" else
           cdts.AbsoluteRow(coop, "tilt", axis="z", reference=[0.2, -0.1, 1.0], phi_safe=0.4))
    t0 = 0.4

    def d(qq, t):
        kin.update(qq)
        return float(row.jets(t, None)[0, 0])

    kin.update(q, v)
    jet = row.jets(t0, v)[0]
    h = 1e-4
    w = np.random.default_rng(1).normal(size=m.nv)
    Jw = (d(pin.integrate(m, q, h * w), t0) - d(pin.integrate(m, q, -h * w), t0)) / (2 * h)
    assert np.isclose(jet[3:] @ w, Jw, atol=1e-7 * max(1.0, abs(Jw)))
    dp, d0, dm = d(pin.integrate(m, q, h * v), t0 + h), d(q, t0), d(pin.integrate(m, q, -h * v), t0 - h)
    rate, second = (dp - dm) / (2 * h), (dp - 2 * d0 + dm) / h ** 2
    assert abs(rate) > 0.05 and abs(second) > 0.05
    assert np.isclose(jet[1], rate, atol=1e-7 * max(1.0, abs(rate)))
    assert np.isclose(jet[2], second, atol=1e-5 * max(1.0, abs(second)))
    kin.update(q)
    first = row.jets(t0, None)[0]  # first order: ḋ = ζ (the plane's motion alone), d̈₀ = 0
    zeta = (d(q, t0 + h) - d(q, t0 - h)) / (2 * h)
    assert first[2] == 0.0 and np.isclose(first[1], zeta, atol=1e-8)
    assert (abs(zeta) > 0.01) == (kind == "plane")
