"""Torque level where the thesis stayed at velocity level (issue 11, part 3): the CDTS absolute frame's J̇
(CD.1)-(CD.4), second-order CoM-support rows (4.62'), contact equalities at acceleration level and the
unactuated free-flyer base, against central finite differences of the Jacobians along a trajectory
q(t) = q ⊕ t q̇ (on which q̈ = 0, so (J(q+εq̇) − J(q−εq̇))/2ε · q̇ = J̇ q̇ and the second difference of d is
J̇ q̇), Pinocchio's frame accelerations and Pinocchio's own contact dynamics (constraintDynamics).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from frames import FramePlacements

from wbcvfi.dq import algebra as dqa
from wbcvfi.engine import cdts
from wbcvfi.engine.contacts import (
    ContactSet, HeldFrame, SlidingPlane, SupportPolygon, fixed_frame_equality, sliding_plane_equality,
    unactuated_base_map,
)
from wbcvfi.kinematics import Kinematics
from wbcvfi.kinematics.cdts import CooperativeFrames, absolute_pose_jacobian
from wbcvfi.robots import load_robot
from wbcvfi.sim.held_contacts import HeldContacts
from wbcvfi.vfi import StaticObstacle, plane_state

EPS = 1e-6
ROOT = Path(__file__).resolve().parents[1]
TOL = 1e-3  # discretisation tolerance on a violation (m or rad)
FLIP = dqa.from_axis_angle(np.array([0.0, 0.0, 1.0]), np.pi, np.zeros(3))


@pytest.fixture(scope="module")
def bimanual():
    return load_robot("talos_bimanual")


@pytest.fixture(scope="module")
def talos():
    return load_robot("talos")


def _along(model, q, v, h):
    return pin.integrate(model, q, h * v)


def _fd_rate(fn, model, q, v, h=EPS):
    """(f(q ⊕ h v) − f(q ⊕ −h v)) / 2h: the rate of f along the trajectory."""
    return (fn(_along(model, q, v, h)) - fn(_along(model, q, v, -h))) / (2 * h)


def _fd_second(fn, model, q, v, h=1e-4):
    """(f(q ⊕ h v) − 2 f(q) + f(q ⊕ −h v)) / h²: f̈ on the trajectory (q̈ = 0), i.e. J̇ q̇ of f."""
    return (fn(_along(model, q, v, h)) - 2 * fn(q) + fn(_along(model, q, v, -h))) / h ** 2


def _coop(robot, second=("gripper_right_base_link", FLIP)):
    kin = Kinematics(robot.model)
    return kin, CooperativeFrames(kin, ["gripper_left_base_link", kin.site(*second)])


# ------------------------------------------------------------------------------------------ CDTS (CD.1)-(CD.5)
@pytest.mark.parametrize("seed", range(3))
def test_cdts_jacobian_derivatives_against_central_differences(bimanual, seed):
    m = bimanual.model
    rng = np.random.default_rng(seed)
    q, v = bimanual.random_configuration(rng), rng.normal(size=m.nv)
    kin, coop = _coop(bimanual)

    def jacobians(qq):
        kin.update(qq)
        coop.update()
        return np.stack([coop.J_abs, coop.J_rel])

    fd = _fd_rate(jacobians, m, q, v)
    kin.update(q, v)
    r = cdts.cooperative_rates(coop)
    scale = np.abs(fd).max()
    assert scale > 0.1
    assert np.abs(r.J_abs_dot - fd[0]).max() < 1e-7 * max(1.0, scale)  # (CD.4), the whole matrix
    assert np.abs(r.J_rel_dot - fd[1]).max() < 1e-7 * max(1.0, scale)  # (CD.1)
    # the half pose (CD.2)-(CD.3) by normalisation is the log/exp one of the library (Def. A.23)
    xh, J_h, _ = cdts.half_pose_rates(r.x_rel, r.J_rel, r.J_rel_dot, v)
    assert np.allclose(xh, dqa.pow(r.x_rel, 0.5), atol=1e-12)
    x, J = kin.pose_jacobians(coop.sites)
    assert np.allclose(dqa.haminus8(xh) @ J[1] + dqa.hamiplus8(x[1]) @ J_h,
                       absolute_pose_jacobian(x[0], J[0], x[1], J[1]), atol=1e-12)


@pytest.mark.parametrize("seed", range(2))
def test_cdts_absolute_terms_second_order_against_second_differences(bimanual, seed):
    """The task, plane distance and tilt-cone terms of the absolute frame: J̇ q̇ is the second difference of
    their values along q ⊕ t q̇, and the relative twist's J̇ q̇ the rate of J_ξ,rel q̇."""
    m = bimanual.model
    rng = np.random.default_rng(10 + seed)
    q, v = bimanual.random_configuration(rng), rng.normal(size=m.nv)
    kin, coop = _coop(bimanual)
    table = StaticObstacle("plane", plane_state([0.5, 0.0, 0.75], np.array([0.2, 0.1, 1.0]) / np.linalg.norm([0.2, 0.1, 1.0])).value)
    off, target = [-0.12, 0.0, 0.0], np.array([0.4, 0.1, 0.9])

    def values(qq, second=False):
        kin.update(qq, v if second else None)
        return [cdts.absolute_plane_terms(coop, off, table, 0.0, second, "plane"),
                cdts.absolute_position_task(coop, off, target, second),
                cdts.absolute_tilt_terms(coop, "x", [0, 0, 1], 0.3, second, "tilt")]

    second = values(q, True)
    fd = _fd_second(lambda qq: np.concatenate([t.d if hasattr(t, "d") else t.e for t in values(qq)]), m, q, v)
    got = np.concatenate([second[0].Jdot_qdot, second[1].Jdot_qdot, second[2].Jdot_qdot])
    assert np.abs(got).max() > 0.05
    assert np.allclose(got, fd, atol=2e-5 * max(1.0, np.abs(fd).max()))
    first = values(q)
    for a, b in zip(first, second):  # the first-order parts are unchanged by second_order
        assert np.array_equal(a.J, b.J)

    hold = cdts.RelativePoseHold(coop, "hold", gain=0.0, second_order=True)
    kin.update(q, v)
    eq = hold(kin)

    def twist(qq):
        kin.update(qq)
        coop.update()
        return coop.relative_twist_jacobian() @ v

    assert np.allclose(eq.b, -_fd_rate(twist, m, q, v), atol=1e-6)  # (CD.5) with g = 0: J q̈ = −J̇ q̇


def test_cdts_absolute_frame_on_one_body_against_pinocchio_frame_acceleration(bimanual):
    """Both CDTS sites on the left gripper: the absolute frame is a rigid frame of that body, so its point
    drift acceleration J̇_p q̇ and its axis's l̈ are Pinocchio's classical frame acceleration at q̈ = 0."""
    m = bimanual.model.copy()
    rng = np.random.default_rng(3)
    q, v = bimanual.random_configuration(rng), rng.normal(size=m.nv)
    offset = dqa.from_axis_angle(np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]), 0.9,
                                 np.array([0.05, -0.1, 0.2]))
    kin = Kinematics(m)
    coop = CooperativeFrames(kin, ["gripper_left_base_link", kin.site("gripper_left_base_link", offset)])
    kin.update(q, v)
    coop.update()
    p, J_p, J_p_dot = cdts.absolute_point(coop, [-0.12, 0.0, 0.0], second_order=True)
    r = cdts.cooperative_rates(coop)
    fid = m.getFrameId("gripper_left_base_link")
    d = m.createData()
    pin.framesForwardKinematics(m, d, q)
    rel = d.oMf[fid].inverse() * dqa.to_se3(dqa.mul(r.x_abs, dqa.from_translation(np.array([-0.12, 0.0, 0.0]))))
    new = m.addFrame(pin.Frame("abs", m.frames[fid].parentJoint, m.frames[fid].parentFrame,
                               m.frames[fid].placement * rel, pin.FrameType.OP_FRAME))
    d = m.createData()
    pin.forwardKinematics(m, d, q, v, np.zeros(m.nv))
    pin.updateFramePlacements(m, d)
    assert np.allclose(d.oMf[new].translation, p[1:], atol=1e-12)
    acc = pin.getFrameClassicalAcceleration(m, d, new, pin.LOCAL_WORLD_ALIGNED)
    assert np.abs(acc.linear).max() > 0.1
    assert np.allclose((J_p_dot @ v)[1:], acc.linear, atol=1e-10)
    # the absolute x axis: l = R e_x, l̈ = α × l + ω × (ω × l)
    from wbcvfi.kinematics.jacobians import line_jacobian_derivative

    l = d.oMf[new].rotation[:, 0]
    w = pin.getFrameVelocity(m, d, new, pin.LOCAL_WORLD_ALIGNED).angular
    l_dd = np.cross(acc.angular, l) + np.cross(w, np.cross(w, l))
    got = (line_jacobian_derivative(r.x_abs, r.J_abs, r.x_abs_dot, r.J_abs_dot, "x") @ v)[1:4]
    assert np.allclose(got, l_dd, atol=1e-10)


# ------------------------------------------------------------------------------------------ CoM rows (4.62')
def test_com_support_second_order_rows_with_a_moving_edge(talos):
    m = talos.model
    rng = np.random.default_rng(1)
    kin = Kinematics(m)
    q0 = talos.reference_configurations["half_sitting"]
    sp = SupportPolygon(kin, ["left_sole_link", "right_sole_link"], [0.2, 0.12],
                        {"hand": "gripper_left_fingertip_1_link"})
    kin.update(q0)
    sp.vertices()  # the sole corners: fixed at the first call
    sp.activate(["hand"])
    q = pin.integrate(m, q0, 0.3 * np.r_[np.zeros(6), rng.normal(size=m.nv - 6)])
    v = rng.normal(size=m.nv)

    def rows(qq, second=False):
        kin.update(qq, v if second else None)
        return sp.com_terms(0.02, "com", second)

    t = rows(q, True)
    kin.update(q)
    verts = sp.vertices()
    assert any(hasattr(x, "placement") for x in verts)  # the hand is a hull vertex: two edges move with q
    assert all(rows(_along(m, q, v, s * EPS)).k == t.k for s in (-1, 1))  # the same hull along the difference
    fd_J = _fd_rate(lambda qq: rows(qq).J, m, q, v)
    assert np.abs(t.Jdot_qdot).max() > 0.1
    assert np.allclose(t.Jdot_qdot, fd_J @ v, atol=1e-7 * max(1.0, np.abs(fd_J @ v).max()))
    assert np.allclose(t.Jdot_qdot, _fd_second(lambda qq: rows(qq).d, m, q, v), atol=1e-5)
    assert np.array_equal(t.J, rows(q).J) and np.array_equal(t.zeta_dot, np.zeros(t.k))


# ------------------------------------------------------------------------------------------ contacts
def test_contact_equalities_at_acceleration_level_against_pinocchio(talos):
    """fixed_frame at g = 0: b = −J̇_ξ q̇ = −(the frame's LOCAL spatial acceleration at q̈ = 0) [ω̇; v̇]; the plant's
    rows (HeldContacts) give the same drift; a sliding plane: any q̈ with V q̈ = b keeps J_π q̈ + J̇_π q̇ = 0."""
    m = talos.model
    rng = np.random.default_rng(5)
    q = pin.integrate(m, talos.reference_configurations["half_sitting"], 0.2 * rng.normal(size=m.nv))
    v = rng.normal(size=m.nv)
    kin = Kinematics(m).update(q, v)
    d = m.createData()
    pin.forwardKinematics(m, d, q, v, np.zeros(m.nv))
    for frame in ("left_sole_link", "gripper_left_base_link"):
        a = pin.getFrameAcceleration(m, d, m.getFrameId(frame), pin.LOCAL)
        eq = fixed_frame_equality(kin, frame, "f", second_order=True)
        assert np.allclose(eq.b, -np.r_[a.angular, a.linear], atol=1e-9)
        held = ContactSet()
        held.mark(HeldFrame(frame, "f"), q)
        plant = HeldContacts(m, held)
        assert np.allclose(plant.matrix_dot(q, v) @ v, np.r_[a.linear, a.angular], atol=1e-9)
        assert np.allclose(plant.matrix(q), np.r_[eq.A[3:], eq.A[:3]], atol=1e-12)  # [v; ω] against [ω; v]
    # sliding: on the plane's null space of J_π (the hand on its plane), q̈ solving V q̈ = b gives π̈ = 0
    frame = "gripper_left_base_link"
    eq1 = sliding_plane_equality(kin.update(q), frame, "z", "s")
    v0 = v - np.linalg.pinv(eq1.A) @ (eq1.A @ v)  # J_π v0 = 0
    kin.update(q, v0)
    eq = sliding_plane_equality(kin, frame, "z", "s", second_order=True)
    acc = np.linalg.pinv(eq.A) @ eq.b
    from wbcvfi.vfi.plane_task import plane_task
    from wbcvfi.dq.primitives import plane_from_pose

    def plane(qq):
        kin.update(qq)
        return plane_task(kin, frame, plane_from_pose(kin.poses(frame), "z")).J @ v0

    Jdv = _fd_rate(plane, m, q, v0)
    kin.update(q)
    J = plane_task(kin, frame, plane_from_pose(kin.poses(frame), "z")).J
    assert np.abs(Jdv).max() > 0.01
    assert np.allclose(J @ acc + Jdv, 0.0, atol=1e-6)
    held = ContactSet()
    held.mark(SlidingPlane(frame, "s"), q)
    A = HeldContacts(m, held).matrix(q)
    assert np.linalg.matrix_rank(np.vstack([A, eq.A]), tol=1e-8) == 3  # the plant's rows span the same space


def test_unactuated_base_torques_on_pinocchio_contact_dynamics(talos):
    """τ = P (M q̈ + n) has no base entries, and on Pinocchio's rigid-contact dynamics (constraintDynamics, two
    6-D foot contacts) it produces the very q̈ that satisfies the contact rows J q̈ = −J̇ q̇."""
    m = talos.model
    rng = np.random.default_rng(7)
    q = pin.integrate(m, talos.reference_configurations["half_sitting"], 0.1 * rng.normal(size=m.nv))
    kin = Kinematics(m).update(q)
    feet = ("left_sole_link", "right_sole_link")
    E = np.vstack([fixed_frame_equality(kin, f, f).A for f in feet])
    v = rng.normal(size=m.nv)
    v -= np.linalg.pinv(E) @ (E @ v)  # feet at rest
    kin.update(q, v)
    eqs = [fixed_frame_equality(kin, f, f, second_order=True) for f in feet]
    E, b = np.vstack([e.A for e in eqs]), np.concatenate([e.b for e in eqs])
    qdd = np.linalg.pinv(E) @ b + (np.eye(m.nv) - np.linalg.pinv(E) @ E) @ rng.normal(size=m.nv)
    d = m.createData()
    M = pin.crba(m, d, q)
    M = np.triu(M) + np.triu(M, 1).T
    nle = pin.rnea(m, d, q, v, np.zeros(m.nv))
    P, F = unactuated_base_map(E, 6)
    tau = P @ (M @ qdd + nle)
    assert np.abs(tau[:6]).max() < 1e-8 * np.abs(tau).max()
    assert np.allclose(M @ qdd + nle, tau + E.T @ (F @ (M @ qdd + nle)), atol=1e-8)
    a = _contact_dynamics(m, q, v, tau, feet)
    assert np.allclose(a, qdd, atol=1e-6 * max(1.0, np.abs(qdd).max()))
    with pytest.raises(Exception, match="cannot hold the unactuated floating base"):
        unactuated_base_map(E[:3], 6)
    # weighted: the forces needing the least torque relative to 1/τ_max, against an independent least squares
    # over λ = λ_p + N z (N a basis of the base rows' null space); the torques still carry no base wrench
    from scipy.linalg import null_space

    w = 1.0 / m.effortLimit[6:]
    h = M @ qdd + nle
    Pw, Fw = unactuated_base_map(E, 6, w)
    lam_p = np.linalg.lstsq(E[:, :6].T, h[:6], rcond=None)[0]
    N = null_space(E[:, :6].T)
    z = np.linalg.lstsq((w[:, None] * E[:, 6:].T) @ N, w * (h[6:] - E[:, 6:].T @ lam_p), rcond=None)[0]
    assert np.allclose(Fw @ h, lam_p + N @ z, atol=1e-5 * np.abs(lam_p).max())
    assert np.abs((Pw @ h)[:6]).max() < 1e-8 * np.abs(h).max()
    cost = lambda tau: np.linalg.norm(w * tau[6:])  # noqa: E731
    assert cost(Pw @ h) < cost(P @ h)


def test_unactuated_base_bad_input(tmp_path, bimanual):
    """floating_base: unactuated on a fixed-base robot names the key; the engine refuses it outside torque mode."""
    import yaml

    from wbcvfi.engine import Controller
    from wbcvfi.errors import ConfigError, ShapeError
    from wbcvfi.runner.config import expand_cases, load_experiment
    from wbcvfi.runner.scene import build_scene

    cfg = yaml.safe_load((ROOT / "experiments" / "bimanual_cdts_torque.yaml").read_text())
    cfg["controller"]["floating_base"] = "unactuated"
    path = tmp_path / "exp.yaml"
    path.write_text(yaml.safe_dump(cfg))
    with pytest.raises(ConfigError, match=r"exp\.yaml: controller\.floating_base: unactuated needs a free-flyer"):
        build_scene(next(iter(expand_cases(load_experiment(path), file=str(path)).values())))
    cfg["controller"]["floating_base"] = "floating"
    path.write_text(yaml.safe_dump(cfg))
    with pytest.raises(ConfigError, match=r"floating_base.*valid choices: actuated, unactuated"):
        load_experiment(path)
    with pytest.raises(ShapeError, match="only torque control"):
        Controller(load_robot("talos"), mode="acceleration", unactuated_base=True)
    with pytest.raises(ShapeError, match="not a free-flyer"):
        Controller(bimanual, mode="torque", unactuated_base=True)


# ------------------------------------------------------------------------------------------ experiments


def _run(name, tmp_path_factory, cases=None):
    from wbcvfi.runner import run_experiment

    out = tmp_path_factory.mktemp(name)
    metrics = run_experiment(ROOT / "experiments" / f"{name}.yaml", out=out, figures=False, replay=False,
                             progress=None, **({"cases": cases} if cases else {}))
    metrics["_out"] = out
    return metrics


@pytest.mark.slow
def test_bimanual_cdts_torque_outcomes(tmp_path_factory):
    """§6.1.3 at torque level on the ABA plant: both cases bring the held object's bottom to the table with the
    relative pose held at acceleration level (checked with Pinocchio's placements); only CQP keeps the
    absolute frame's tilt cone (second-order row with J̇_abs), the joint limits and the table clearance."""
    res = _run("bimanual_cdts_torque", tmp_path_factory)
    qp, cqp = res["cases"]["qp"], res["cases"]["cqp"]
    assert qp["task_error_final"] < 2e-3 and cqp["task_error_final"] < 2e-3
    assert qp["max_violation"]["tilt"] > 0.05  # the unconstrained descent tilts the object past 0.3 rad
    assert max(cqp["max_violation"].values()) <= TOL and not cqp["collided"]
    assert all(cqp["lemma_4_1_ok"].values())
    m = load_robot("talos_bimanual").model
    d = m.createData()
    flip = pin.SE3(pin.exp3(np.array([0.0, 0.0, np.pi])), np.zeros(3))

    def relative(q):
        pin.framesForwardKinematics(m, d, q)
        return (d.oMf[m.getFrameId("gripper_right_base_link")] * flip).inverse() * d.oMf[m.getFrameId("gripper_left_base_link")]

    z = np.load(res["_out"] / "timeseries.npz")
    for case in ("qp", "cqp"):
        q = z[f"{case}/q"]
        assert np.linalg.norm(q[-1] - q[0]) > 0.1
        drift = max(np.abs(pin.log6(relative(q[0]).inverse() * relative(qk)).vector).max() for qk in q[::20])
        assert drift < 1e-5, (case, drift)  # (CD.5) held the grasp all along


def _contact_dynamics(model, q, v, tau, frames):
    """q̈ of Pinocchio's rigid-contact dynamics (constraintDynamics) with 6-D contacts on ``frames``."""
    models, datas = pin.StdVec_RigidConstraintModel(), pin.StdVec_RigidConstraintData()
    for f in frames:
        frame = model.frames[model.getFrameId(f)]
        models.append(pin.RigidConstraintModel(pin.ContactType.CONTACT_6D, model, frame.parentJoint, frame.placement,
                                               pin.LOCAL))
        datas.append(models[-1].createData())
    d = model.createData()
    pin.initConstraintDynamics(model, d, models, datas)
    return pin.constraintDynamics(model, d, q, v, tau, models, datas, pin.ProximalSettings(1e-12, 1e-12, 10)).copy()


@pytest.mark.slow
def test_multicontact_table_torque_outcomes(tmp_path_factory):
    """§6.2 at torque level on the ABA plant with the contacts held (free-flyer base unactuated): the base gets no
    torque, the plant (Pinocchio's constrained dynamics) realises the QP's accelerations, the feet and the hand
    contact stay put (Pinocchio placements), the CoM rows hold, nothing collides; the left hand reaches the
    table, and the right hand stalls short of the ball in both cases, much closer after the contact."""
    res = _run("multicontact_table_torque", tmp_path_factory)
    cases = res["cases"]
    outcomes = {name: [p["outcome"] for p in m["phases"]] for name, m in cases.items()}
    assert outcomes["task_only"] == ["stalled"] and outcomes["contact_task"][0] == "reached"
    assert outcomes["contact_task"][1] in ("stalled", "failed") and not any(m["task_done"] for m in cases.values())
    assert cases["contact_task"]["task_error_final"] < 0.5 * cases["task_only"]["task_error_final"]
    frames = FramePlacements(load_robot("talos").model)
    placement, change = frames.placement, frames.change
    z = np.load(res["_out"] / "timeseries.npz")

    for case, m in cases.items():
        assert not m["collided"], m["collision_pairs"]
        assert m["max_violation_enforced"]["com"] <= TOL
        assert max(m["equality_residual"].values()) < 1e-9  # the QP's q̈ holds the contact rows
        q, v, u, a, t = (z[f"{case}/{k}"] for k in ("q", "v", "u", "a", "t"))
        assert np.all(u[:, :6] == 0.0)  # no base wrench: the contact forces carry the robot
        hand = np.zeros(t.shape[0], bool)
        for p in m["phases"]:
            if p["name"] == "try_task":
                hand |= (t >= p["start"] - 1e-9) & (t < p["end"] - 1e-9)
        for k in range(0, t.shape[0], 25):  # Pinocchio's contact dynamics at the logged state and torque: the QP's q̈
            held = ["left_sole_link", "right_sole_link"] + (["gripper_left_base_link"] if hand[k] else [])
            qdd = _contact_dynamics(frames.model, q[k], v[k], u[k], held)
            assert np.allclose(qdd, a[k], atol=1e-6 * (1.0 + np.abs(a[k]).max())), (case, k)
        for sole in ("left_sole_link", "right_sole_link"):
            assert change(q[0], q[-1], sole) < 2e-3, (case, sole)
        for p in m["phases"]:
            if p["name"] == "try_task":
                steps = np.flatnonzero((t >= p["start"] - 1e-9) & (t < p["end"] - 1e-9))
                assert change(q[steps[0]], q[steps[-1]], "gripper_left_base_link") < 2e-3
