"""Line-to-line angle distance, tilt cone and joint limits (wbcvfi.vfi.angle, wbcvfi.vfi.joint_limits).

References are independent of the code under test: values from Pinocchio frame placements,
derivatives by 5-point central finite differences of those values along q(t) = q0 ⊕ (v t + ½ a t²)
(so q̇(0) = v, q̈(0) = a, also for a free-flyer), and closed forms.
The FD helpers here are shared with tests/test_vfi_support.py.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.errors import ShapeError, UnknownNameError
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi.angle import angle_distance, cone_bound, line_angle, tilt_cone
from wbcvfi.vfi.joint_limits import (
    acceleration_bounds,
    joint_cone_sites,
    joint_limit_cones,
    position_acceleration_bounds,
    velocity_bounds,
)

RTOL = 1e-6
H = 1e-3  # FD step [s]; 5-point stencils: truncation O(H^4)
CASES = [  # robot, frame whose z-axis is the robot line
    ("ur5", "tool0"),
    ("panda", "panda_hand_tcp"),
    ("talos_upper_body", "gripper_left_base_link"),
    ("talos", "gripper_left_base_link"),
]


# --------------------------------------------------------------------------- shared FD helpers
_ROBOTS: dict[str, object] = {}


def robot(name: str):
    """Catalogue robot, loaded once per session."""
    if name not in _ROBOTS:
        _ROBOTS[name] = load_robot(name)
    return _ROBOTS[name]


def trajectory(rob, seed: int, *, speed: float = 1.0):
    """Random (q0, v, a) within the limits and q(t) = q0 ⊕ (v t + ½ a t²)."""
    rng = np.random.default_rng(seed)
    q0 = rob.random_configuration(rng)
    v = speed * rng.normal(size=rob.nv)
    a = rng.normal(size=rob.nv)
    return q0, v, a, lambda t: pin.integrate(rob.model, q0, v * t + 0.5 * a * t * t)


def fd_derivatives(fun: Callable[[float], np.ndarray], h: float = H) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value, first and second time derivatives of ``fun`` at t = 0 (5-point central stencils)."""
    f = [np.asarray(fun(k * h), dtype=float) for k in (-2, -1, 0, 1, 2)]
    d1 = (f[0] - 8 * f[1] + 8 * f[3] - f[4]) / (12 * h)
    d2 = (-f[0] + 16 * f[1] - 30 * f[2] + 16 * f[3] - f[4]) / (12 * h * h)
    return f[2], d1, d2


def rel_err(got: np.ndarray, ref: np.ndarray, floor: float = 1e-3) -> float:
    """max |got - ref| / max(max |ref|, floor)."""
    got, ref = np.atleast_1d(got), np.atleast_1d(ref)
    return float(np.max(np.abs(got - ref)) / max(float(np.max(np.abs(ref))), floor))


def check_terms(terms, value_fun, q0, v, a, rob, *, floor: float = 1e-3, second_order: bool = True) -> dict:
    """Compare d, ḋ = J v + ζ and d̈ = J a + J̇ v + ζ̇ of ``terms`` with FD of ``value_fun(t)``; returns errors."""
    d, d1, d2 = fd_derivatives(value_fun)
    errs = {"d": rel_err(terms.d, d, floor), "d_dot": rel_err(terms.J @ v + terms.zeta, d1, floor)}
    if second_order:
        errs["d_ddot"] = rel_err(terms.J @ a + terms.Jdot_qdot + terms.zeta_dot, d2, floor)
    for key, e in errs.items():
        assert np.all(np.isfinite(terms.J)), key
        assert e < RTOL, (key, e, errs)
    return errs


def frame_placement(rob, data, q: np.ndarray, frame: str) -> pin.SE3:
    pin.framesForwardKinematics(rob.model, data, q)
    return data.oMf[rob.model.getFrameId(frame)]


# --------------------------------------------------------------------------------- line angle
def _moving_reference(b0: np.ndarray, w: np.ndarray):
    """l(t) = exp(ŵ t) b0 with its first and second derivatives at t = 0."""
    W = pin.skew(w)
    return (lambda t: pin.exp3(w * t) @ b0), W @ b0, W @ W @ b0


@pytest.mark.parametrize("name,frame", CASES)
def test_line_angle_moving_reference_matches_fd(name, frame):
    rob = robot(name)
    data, kin = rob.model.createData(), Kinematics(rob.model)
    q0, v, a, q_at = trajectory(rob, seed=len(name))
    b0 = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    ref, ref_dot, ref_ddot = _moving_reference(b0, np.array([0.4, -0.3, 0.7]))

    def f_ref(t):
        z = frame_placement(rob, data, q_at(t), frame).rotation[:, 2]
        return np.sum((z - ref(t)) ** 2)

    kin.update(q0, v)
    T = line_angle(kin, frame, ref(0.0), reference_dot=ref_dot, reference_ddot=ref_ddot, second_order=True)
    check_terms(T, f_ref, q0, v, a, rob)
    # (4.29): f = 2 - 2 cos(phi) with phi from Pinocchio's rotation
    z = frame_placement(rob, data, q0, frame).rotation[:, 2]
    assert T.d[0] == pytest.approx(2 - 2 * np.cos(np.arccos(np.clip(z @ b0, -1, 1))), abs=1e-12)
    assert T.names == [f"line_angle_{frame}"]


def _rotated(z: np.ndarray, angle: float) -> np.ndarray:
    """z rotated by ``angle`` about an axis perpendicular to it."""
    perp = np.cross(z, [0.3, 0.9, 0.1])
    return pin.exp3(perp / np.linalg.norm(perp) * angle) @ z


@pytest.mark.parametrize("name,frame", CASES[1:3])
@pytest.mark.parametrize("sign", [1.0, -1.0], ids=["phi~0", "phi~pi"])
@pytest.mark.parametrize("delta", [0.0, 1e-7, 1e-4])
def test_line_angle_near_zero_and_pi(name, frame, sign, delta):
    """At and near phi = 0 and phi = pi, f and all derivatives stay finite and match FD."""
    rob = robot(name)
    data, kin = rob.model.createData(), Kinematics(rob.model)
    q0, v, a, q_at = trajectory(rob, seed=7)
    z0 = frame_placement(rob, data, q0, frame).rotation[:, 2]
    b = _rotated(sign * z0, delta)
    phi = np.arccos(np.clip(z0 @ b, -1, 1)) if delta else (0.0 if sign > 0 else np.pi)

    def f_ref(t):
        return np.sum((frame_placement(rob, data, q_at(t), frame).rotation[:, 2] - b) ** 2)

    kin.update(q0, v)
    T = line_angle(kin, frame, b, second_order=True)
    # floor 1: at phi = 0 or pi the first derivative vanishes, compare it absolutely
    check_terms(T, f_ref, q0, v, a, rob, floor=1.0)
    assert T.d[0] == pytest.approx(4 * np.sin(phi / 2) ** 2, abs=1e-14)
    if delta == 0.0:
        np.testing.assert_allclose(T.J, 0.0, atol=1e-12)
    _, _, d2 = fd_derivatives(f_ref)
    assert abs(d2) > 1e-2  # the second-order term is the informative one here


def test_line_angle_between_two_robot_lines():
    """Reference line on the robot (torso z-axis vs gripper x-axis) on the 9-DOF Talos upper body."""
    rob = robot("talos_upper_body")
    data, kin = rob.model.createData(), Kinematics(rob.model)
    q0, v, a, q_at = trajectory(rob, seed=3)

    def f_ref(t):
        q = q_at(t)
        g = frame_placement(rob, data, q, "gripper_left_base_link").rotation[:, 0]
        return np.sum((g - frame_placement(rob, data, q, "torso_2_link").rotation[:, 2]) ** 2)

    kin.update(q0, v)
    T = line_angle(kin, "gripper_left_base_link", "torso_2_link", axis="x", second_order=True)
    check_terms(T, f_ref, q0, v, a, rob)


def test_angle_distance_and_cone_bound_closed_forms():
    phi = np.linspace(0, np.pi, 7)
    np.testing.assert_allclose(cone_bound(phi), 2 - 2 * np.cos(phi), atol=1e-15)
    l_b = np.stack([np.cos(phi), np.sin(phi), 0 * phi], axis=-1)
    np.testing.assert_allclose(angle_distance(np.array([1.0, 0, 0]), l_b), 2 - 2 * np.cos(phi), atol=1e-14)
    with pytest.raises(ShapeError):
        cone_bound(3.5)
    with pytest.raises(ShapeError):
        angle_distance(np.array([1.0, 1, 0]), np.array([1.0, 0, 0]))  # not unit


@pytest.mark.parametrize("name,frame", CASES[2:])
def test_tilt_cone_margin_and_boundary(name, frame):
    """Margin f_safe - f >= 0 iff phi <= phi_safe; zero exactly on the cone; derivatives match FD."""
    rob = robot(name)
    data, kin = rob.model.createData(), Kinematics(rob.model)
    q0, v, a, q_at = trajectory(rob, seed=11)
    z0 = frame_placement(rob, data, q0, frame).rotation[:, 2]
    phi_safe = 0.1  # §6.1.1
    kin.update(q0, v)
    for angle, sign in ((phi_safe, 0), (phi_safe - 1e-3, 1), (phi_safe + 1e-3, -1)):
        T = tilt_cone(kin, frame, phi_safe=phi_safe, reference=_rotated(z0, angle), second_order=True)
        if sign == 0:
            assert abs(T.d[0]) < 1e-13
        else:
            assert np.sign(T.d[0]) == sign
    ref = _rotated(z0, 0.05)
    T = tilt_cone(kin, frame, phi_safe=phi_safe, reference=ref, second_order=True)
    f_safe = 2 - 2 * np.cos(phi_safe)
    check_terms(
        T, lambda t: f_safe - np.sum((frame_placement(rob, data, q_at(t), frame).rotation[:, 2] - ref) ** 2),
        q0, v, a, rob,
    )
    assert T.names == [f"tilt_cone_{frame}"]


def test_line_angle_rejects_bad_reference():
    rob = robot("panda")
    kin = Kinematics(rob.model).update(rob.q0)
    with pytest.raises(ShapeError):
        line_angle(kin, "panda_hand_tcp", np.array([0.0, 0, 2.0]))
    with pytest.raises(ShapeError):
        line_angle(kin, "panda_hand_tcp", "panda_link0", reference_dot=np.zeros(3))


# ------------------------------------------------------------------------------ joint-limit cones
def _cone_joints(model: pin.Model) -> list[str]:
    """Independent list: 1-DOF revolute joints with finite limits spanning less than 2 pi."""
    out = []
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nq != 1 or not jm.shortname().startswith("JointModelR"):
            continue
        lo, hi = model.lowerPositionLimit[jm.idx_q], model.upperPositionLimit[jm.idx_q]
        if hi - lo < 2 * np.pi - 1e-9:
            out.append(model.names[j])
    return out


@pytest.mark.parametrize("name,expected", [("ur5", 0), ("panda", 7), ("talos_upper_body", 9), ("talos", None)])
def test_joint_cones_cover_the_limited_revolute_joints(name, expected):
    rob = robot(name)
    names = [c.joint for c in joint_cone_sites(rob.model)]
    assert names == _cone_joints(rob.model)
    if expected is not None:
        assert len(names) == expected  # talos_upper_body: the 9 cones of §6.1.1
    with pytest.raises(UnknownNameError):
        joint_cone_sites(rob.model, joints=["no_such_joint"])


@pytest.mark.parametrize("name", ["panda", "talos_upper_body", "talos"])
def test_joint_cone_crosses_bound_exactly_at_the_limit(name):
    """Sweeping each joint through its limits: margin >= 0 exactly when lo <= q_i <= hi, 0 at the limits,
    J = -2 sin(q_i - q_mid) e_i (closed form)."""
    rob = robot(name)
    m = rob.model
    kin = Kinematics(m)
    rng = np.random.default_rng(5)
    cones = joint_cone_sites(m)
    base = rob.random_configuration(rng)
    for c in cones:
        lo, hi = m.lowerPositionLimit[c.idx_q], m.upperPositionLimit[c.idx_q]
        row = [r.joint for r in cones].index(c.joint)
        sweep = np.concatenate([np.linspace(lo - 0.3, hi + 0.3, 41), [lo, hi, lo - 1e-6, hi + 1e-6, lo + 1e-6, hi - 1e-6]])
        for qi in sweep:
            q = base.copy()
            q[c.idx_q] = qi
            T = joint_limit_cones(kin.update(q), cones=cones)
            margin = T.d[row]
            if qi in (lo, hi):
                assert abs(margin) < 1e-12, (c.joint, qi, margin)
            else:
                assert (margin > 0) == (lo < qi < hi), (c.joint, qi, lo, hi, margin)
            J_ref = np.zeros(m.nv)
            J_ref[c.idx_v] = -2 * np.sin(qi - 0.5 * (lo + hi))
            np.testing.assert_allclose(T.J[row], J_ref, atol=1e-12)
    assert T.names == [f"joint_limit_{c.joint}" for c in cones]


@pytest.mark.parametrize("name", ["panda", "talos"])
def test_joint_cones_second_order_match_fd(name):
    rob = robot(name)
    m = rob.model
    kin = Kinematics(m)
    cones = joint_cone_sites(m)
    q0, v, a, q_at = trajectory(rob, seed=2)
    lo = np.array([m.lowerPositionLimit[c.idx_q] for c in cones])
    hi = np.array([m.upperPositionLimit[c.idx_q] for c in cones])
    iq = [c.idx_q for c in cones]

    def margins(t):
        qi = q_at(t)[iq]
        return (2 - 2 * np.cos((hi - lo) / 2)) - (2 - 2 * np.cos(qi - (hi + lo) / 2))

    T = joint_limit_cones(kin.update(q0, v), cones=cones, second_order=True)
    check_terms(T, margins, q0, v, a, rob)


# ------------------------------------------------------------------------------- plain bounds
def test_velocity_bounds_closed_form_and_clipping():
    m = robot("panda").model
    lo, hi, vmax = m.lowerPositionLimit, m.upperPositionLimit, m.velocityLimit
    q = 0.5 * (lo + hi) + 0.3 * (hi - lo) * np.linspace(-1, 1, m.nq)
    lower, upper = velocity_bounds(m, q, gain=2.0, use_velocity_limits=False)
    np.testing.assert_allclose(lower, 2.0 * (lo - q))
    np.testing.assert_allclose(upper, 2.0 * (hi - q))
    lower, upper = velocity_bounds(m, q, gain=50.0, margin=0.01)
    np.testing.assert_allclose(lower, np.clip(50.0 * (lo + 0.01 - q), -vmax, vmax))
    np.testing.assert_allclose(upper, np.clip(50.0 * (hi - 0.01 - q), -vmax, vmax))
    q_out = hi + 1.0  # beyond the upper limits: still a feasible box, pushing back
    lower, upper = velocity_bounds(m, q_out, gain=50.0)
    assert np.all(lower <= upper) and np.all(upper < 0)


def test_velocity_bounds_keep_joints_inside_their_limits():
    """Integrating q̇ = upper bound (first-order VFI, Euler steps with η dt < 1) never crosses q_hi."""
    m = robot("panda").model
    q, dt = m.lowerPositionLimit + 0.1, 0.01
    for _ in range(500):
        q = q + dt * velocity_bounds(m, q, gain=5.0)[1]
        assert np.all(q <= m.upperPositionLimit)
    np.testing.assert_allclose(q, m.upperPositionLimit, atol=1e-6)


def test_bounds_free_flyer_is_unbounded():
    m = robot("talos").model
    q = pin.neutral(m)
    lower, upper = velocity_bounds(m, q, gain=1.0)
    assert np.all(np.isinf(lower[:6])) and np.all(np.isinf(upper[:6]))
    assert np.all(np.isfinite(lower[6:])) and np.all(np.isfinite(upper[6:]))
    lo, hi = position_acceleration_bounds(m, q, np.zeros(m.nv), eta1=1.0, eta2=1.0)
    assert np.all(np.isinf(lo[:6])) and np.all(np.isfinite(hi[6:]))
    np.testing.assert_allclose(hi[6:], m.upperPositionLimit[7:] - q[7:])


def test_position_acceleration_bounds_closed_form():
    m = robot("panda").model
    rng = np.random.default_rng(0)
    q, qd = robot("panda").random_configuration(rng), rng.normal(size=m.nv)
    lo, hi = position_acceleration_bounds(m, q, qd, eta1=3.0, eta2=2.0, margin=0.02)
    np.testing.assert_allclose(lo, -3.0 * qd - 2.0 * (q - m.lowerPositionLimit - 0.02))
    np.testing.assert_allclose(hi, -3.0 * qd + 2.0 * (m.upperPositionLimit - 0.02 - q))


def test_acceleration_bounds_eq_3_4():
    qd = np.array([0.5, -1.0, 0.0])
    lo, hi = acceleration_bounds(qd, np.zeros(6), k=4.0)
    np.testing.assert_allclose(lo, -4.0 * qd)  # g = 0: q̈ = -k q̇ (Fig. 3.1)
    np.testing.assert_allclose(hi, -4.0 * qd)
    e = np.array([0.1, -0.2])
    lo, hi = acceleration_bounds(qd, e, k=2.0)
    np.testing.assert_allclose(lo, 2.0 * (-0.05 - qd))
    np.testing.assert_allclose(hi, 2.0 * (0.05 - qd))
    lo, hi = acceleration_bounds(qd, e, k=2.0, g=lambda x: float(np.linalg.norm(x)))
    np.testing.assert_allclose(hi - lo, 4.0 * np.linalg.norm(e))
    with pytest.raises(ShapeError):
        acceleration_bounds(qd, e, k=-1.0)
