"""The compiled control step against independent references.

- site jets (wbcvfi.kinematics.compiled) vs Pinocchio's frame placements, LOCAL_WORLD_ALIGNED Jacobians,
  frame velocities and classical accelerations, and central finite differences;
- RowProgram rows vs the numpy path (distance_terms / tilt_cone / joint_limit_cones, a separate
  implementation on other kinematics) and vs finite differences in q and along a moving trajectory;
- the dual active-set QP vs quadprog and the KKT conditions (written here in numpy) on random QPs;
- CompiledController vs the ProxQP controllers in closed loop; fallback on infeasible QPs; bad input.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import quadprog

from wbcvfi.control.active_set import INFEASIBLE, SOLVED, QPWorkspace, solve_dense_qp
from wbcvfi.control.compiled import CompiledController, CompiledTorqueController
from wbcvfi.control.controllers import AccelerationController, PinocchioDynamics, VelocityController
from wbcvfi.control.qp import QPSolver
from wbcvfi.control.slack import SlackOptions
from wbcvfi.control.tasks import distance_task
from wbcvfi.errors import InfeasibleQPError, NonFiniteError, ShapeError, WbcvfiError
from wbcvfi.kinematics import Kinematics
from wbcvfi.kinematics.compiled import CompiledSites
from wbcvfi.robots import load_robot
from wbcvfi.sim import TorquePlant, VelocityPlant
from wbcvfi.vfi import DistancePair, RobotPrimitive, SafeDistance, StaticObstacle, concatenate, distance_terms, plane_state
from wbcvfi.vfi.angle import tilt_cone
from wbcvfi.vfi.compiled import RowProgram
from wbcvfi.vfi.joint_limits import joint_cone_sites, joint_limit_cones
from wbcvfi.vfi.obstacles import SinusoidalLinearObstacle
from wbcvfi.vfi.rows import first_order_rows, second_order_rows

LWA = pin.LOCAL_WORLD_ALIGNED
FRAMES = {"ur5": ["tool0", "forearm_link"], "talos_bimanual": ["gripper_left_base_link", "gripper_right_base_link"],
          "mobile_holonomic_ur5": ["tool0", "base_link"]}


@pytest.mark.parametrize("name", sorted(FRAMES))
def test_site_jets_match_pinocchio(name: str) -> None:
    robot = load_robot(name)
    m = robot.model
    d = m.createData()
    kin = Kinematics(m)
    rng = np.random.default_rng(7)
    off = np.array([0.05, -0.03, 0.1])
    sites, kinds, axes = [], [], []
    for f in FRAMES[name]:
        sites += [kin.site(f), kin.site(f, off), kin.site(f), kin.site(f)]
        kinds += ["point", "point", "direction", "direction"]
        axes += [None, None, [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    cs = CompiledSites(m, sites, kinds, axes)
    for _ in range(3):
        q = pin.randomConfiguration(m, np.maximum(m.lowerPositionLimit, -2), np.minimum(m.upperPositionLimit, 2))
        v = rng.uniform(-1.0, 1.0, m.nv)
        jets = cs(q, v).copy()
        pin.forwardKinematics(m, d, q, v, np.zeros(m.nv))
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        for i, f in enumerate(FRAMES[name]):
            fid = m.getFrameId(f)
            M = d.oMf[fid]
            Jf = pin.getFrameJacobian(m, d, fid, LWA)
            vel = pin.getFrameVelocity(m, d, fid, LWA)
            acc = pin.getFrameClassicalAcceleration(m, d, fid, LWA)  # q_dd = 0: the J_dot q_d part
            w, alpha = vel.angular, acc.angular
            for j, r in ((4 * i, np.zeros(3)), (4 * i + 1, M.rotation @ off)):  # frame origin, offset point
                jet = jets[j]
                assert np.allclose(jet[:, 0], M.translation + r, atol=1e-12)
                assert np.allclose(jet[:, 3:], Jf[:3] - np.cross(r, Jf[3:].T).T, atol=1e-12)
                assert np.allclose(jet[:, 1], vel.linear + np.cross(w, r), atol=1e-12)
                p_ddot = acc.linear + np.cross(alpha, r) + np.cross(w, np.cross(w, r))
                assert np.allclose(jet[:, 2], p_ddot, atol=1e-11)
            for j, c in ((4 * i + 2, 0), (4 * i + 3, 2)):
                jet, lv = jets[j], M.rotation[:, c]
                assert np.allclose(jet[:, 0], lv, atol=1e-12)
                assert np.allclose(jet[:, 3:], np.cross(Jf[3:].T, lv).T, atol=1e-12)
                assert np.allclose(jet[:, 1], np.cross(w, lv), atol=1e-12)
                assert np.allclose(jet[:, 2], np.cross(alpha, lv) + np.cross(w, np.cross(w, lv)), atol=1e-11)
        # rates and second derivatives along q(t) = q + v t by central differences (independent of Pinocchio)
        h = 1e-4
        val = lambda qq: cs(qq)[:, :, 0].copy()  # noqa: E731
        vp, v0, vm = val(pin.integrate(m, q, h * v)), val(q), val(pin.integrate(m, q, -h * v))
        assert np.allclose(jets[:, :, 1], (vp - vm) / (2 * h), atol=1e-7)
        assert np.allclose(jets[:, :, 2], (vp - 2 * v0 + vm) / h**2, atol=2e-5)


def test_compiled_sites_reject_unsupported_models() -> None:
    zyx = pin.Model()  # free-flyer and multi-DOF joints are supported (tests/test_compiled_kinematics_joints.py)
    zyx.addJoint(0, pin.JointModelSphericalZYX(), pin.SE3.Identity(), "zyx")
    with pytest.raises(WbcvfiError, match="SphericalZYX, which is not supported"):
        CompiledSites(zyx, [], [])
    ur5 = load_robot("ur5")
    kin = Kinematics(ur5.model)
    with pytest.raises(ShapeError, match="valid choices: direction, point"):
        CompiledSites(ur5.model, [kin.site("tool0")], ["line"])
    with pytest.raises(ShapeError, match="unit axis"):
        CompiledSites(ur5.model, [kin.site("tool0")], ["direction"], [[1.0, 1.0, 0.0]])
    cs = CompiledSites(ur5.model, [kin.site("tool0")], ["point"])
    with pytest.raises(ShapeError, match=r"q must have shape \(6,\)"):
        cs(np.zeros(5))


# ------------------------------------------------------------------------------------------ rows
HAND, TABLE = "gripper_left_base_link", 0.75


def _scene(kin: Kinematics, cones: list) -> tuple[list, RowProgram]:
    hand = RobotPrimitive("point", HAND, [-0.12, 0.0, 0.0])
    ball = SinusoidalLinearObstacle([0.4, 0.3, 0.9], a=0.1, b=0.2, omega=0.8, axis=[0.2, -0.3, 1.0])
    pairs = [
        DistancePair("task", hand, StaticObstacle("plane", plane_state([0, 0, TABLE], [0, 0, 1]).value)),
        DistancePair("plane_x", hand, StaticObstacle("plane", plane_state([0.3, 0, 0], [1, 0, 0]).value)),
        DistancePair("torso_arm", RobotPrimitive("point", HAND), RobotPrimitive("line", "torso_2_link", axis="z")),
        DistancePair("ball", RobotPrimitive("point", "arm_left_4_link"), ball),
        DistancePair("elbow_plane", RobotPrimitive("plane", "arm_left_3_link", axis="y"), ball),  # plane-point (swap)
        DistancePair("wrist_post", RobotPrimitive("point", "arm_left_6_link"),
                     StaticObstacle("line", np.r_[0.0, 0.0, 0.0, 1.0, 0.0, -0.3, 0.5, 0.0])),  # l = z through (0.5, 0.3, .)
    ]
    prog = RowProgram(kin).add_pairs(pairs[:1]).add_tilt_cone(HAND, phi_safe=0.1, axis="x", name="tilt")
    prog.add_pairs(pairs[1:]).add_joint_cones(cones)
    return pairs, prog


def _numpy_terms(kin: Kinematics, pairs: list, cones: list, t: float, second: bool):
    dist = distance_terms(kin, pairs, t=t, second_order=second)
    tilt = tilt_cone(kin, HAND, phi_safe=0.1, axis="x", second_order=second, name="tilt")
    return concatenate([dist.select([0]), tilt, dist.select(range(1, len(pairs))),
                        joint_limit_cones(kin, cones=cones, second_order=second)])


def test_row_program_matches_numpy_path_and_finite_differences() -> None:
    robot = load_robot("talos_upper_body")
    m = robot.model
    kin = Kinematics(m)
    cones = joint_cone_sites(m)
    pairs, prog = _scene(kin, cones)
    assert prog.names[:2] == ["task", "tilt"] and prog.names[-1] == "joint_limit_arm_left_7_joint"
    rng = np.random.default_rng(3)
    for trial in range(4):
        q = robot.q0 + rng.uniform(-0.4, 0.4, m.nq)
        v = rng.uniform(-0.8, 0.8, m.nv)
        t = 0.37 * trial
        ref = _numpy_terms(kin.update(q, v), pairs, cones, t, True)
        got = prog.terms(q, v, t)
        assert got.names == ref.names
        assert np.allclose(got.d, ref.d, atol=1e-12)
        assert np.allclose(got.J, ref.J, atol=1e-12)
        assert np.allclose(got.zeta, ref.zeta, atol=1e-12)
        assert np.allclose(got.Jdot_qdot + got.zeta_dot, ref.Jdot_qdot + ref.zeta_dot, atol=1e-11)
        first = prog.terms(q, None, t)
        ref1 = _numpy_terms(kin.update(q), pairs, cones, t, False)
        assert np.allclose(first.d, ref1.d, atol=1e-12) and np.allclose(first.zeta, ref1.zeta, atol=1e-12)
        # finite differences: J in q, the rate and the second derivative along (q + v s, t + s)
        h = 1e-6
        for i in range(m.nv):
            e = np.zeros(m.nv)
            e[i] = h
            col = (prog.terms(q + e, None, t).d - prog.terms(q - e, None, t).d) / (2 * h)
            assert np.allclose(got.J[:, i], col, atol=1e-7)
        h = 1e-4
        dp, d0, dm = (prog.terms(q + s * v, None, t + s).d for s in (h, 0.0, -h))
        assert np.allclose(got.J @ v + got.zeta, (dp - dm) / (2 * h), atol=1e-7)
        assert np.allclose(got.Jdot_qdot + got.zeta_dot, (dp - 2 * d0 + dm) / h**2, atol=1e-4)


def test_row_program_errors() -> None:
    robot = load_robot("talos_upper_body")
    kin = Kinematics(robot.model)
    line = RobotPrimitive("line", HAND, axis="x")
    with pytest.raises(WbcvfiError, match="line-line distances are not compiled; valid choices"):
        RowProgram(kin).add_pairs([DistancePair("ll", line, RobotPrimitive("line", "torso_2_link"))])
    with pytest.raises(ShapeError, match="unit 3-vector"):
        RowProgram(kin).add_tilt_cone(HAND, phi_safe=0.1, reference=(0.0, 0.0, 2.0))
    with pytest.raises(ShapeError, match="no rows"):
        RowProgram(kin).terms(robot.q0)
    prog = RowProgram(kin).add_tilt_cone(HAND, phi_safe=0.1)
    with pytest.raises(ShapeError, match="finite array"):
        prog.terms(np.full(robot.model.nq, np.nan))


# ------------------------------------------------------------------------------------------ QP
def _kkt(H, g, Cq, bq, x, lam) -> float:
    """Largest KKT violation (numpy, scaled like the solver's own check)."""
    s = Cq.T @ x - bq
    scale = 1.0 + np.abs(H).sum() * (1 + np.abs(x).max()) + np.abs(g).max() + np.abs(Cq).sum() * (1 + np.abs(lam).max())
    return max(np.abs(H @ x + g - Cq @ lam).max(), -s.min(initial=0.0), -lam.min(initial=0.0),
               np.abs(lam * s).max(initial=0.0)) / scale


def test_active_set_qp_matches_quadprog_and_kkt() -> None:
    """2,000 random control-like QPs (damped least-squares costs, 1-25 rows, some infeasible, some with
    duplicated rows): the status agrees with quadprog, x agrees, the KKT conditions hold. (The solver
    starts cold every time, so there is no warm-start sequence to test.)"""
    rng = np.random.default_rng(11)
    counts = {"solved": 0, "infeasible": 0}
    worst = 0.0
    for trial in range(2000):
        n, k = int(rng.integers(2, 13)), int(rng.integers(1, 26))
        J = rng.normal(size=(int(rng.integers(1, n + 1)), n))
        H = 2.0 * (J.T @ J + rng.choice([1e-4, 1e-2, 1.0]) * np.eye(n))
        g = rng.normal(size=n) * rng.choice([0.01, 1.0, 10.0])
        Cq = rng.normal(size=(n, k))
        bq = rng.normal(size=k) * rng.choice([0.1, 1.0])
        if trial % 3 == 0:
            bq = -np.abs(bq)  # feasible (u = 0)
        if trial % 50 == 1 and k > 1:
            Cq[:, 1], bq[1] = Cq[:, 0], bq[0]  # duplicated row (degenerate)
        ws = QPWorkspace(n, k)
        status, _ = solve_dense_qp(H, g, Cq, bq, ws.x, ws.lam, ws.work, 500)
        try:
            ref = quadprog.solve_qp(H, -g, Cq, bq, 0)[0]
        except ValueError:
            ref = None
        if ref is None:
            assert status == INFEASIBLE, f"trial {trial}: quadprog says infeasible, we say {status}"
            counts["infeasible"] += 1
            continue
        assert status == SOLVED, f"trial {trial}: status {status}"
        counts["solved"] += 1
        worst = max(worst, np.abs(ws.x - ref).max() / (1.0 + np.abs(ref).max()))
        assert _kkt(H, g, Cq, bq, ws.x, ws.lam) < 1e-9, f"trial {trial}"
    assert worst < 1e-6
    assert counts["solved"] > 1000 and counts["infeasible"] > 100


# ------------------------------------------------------------------------------------------ controllers
@pytest.fixture(scope="module")
def cup_scene():
    robot = load_robot("talos_upper_body")
    kin = Kinematics(robot.model)
    cones = joint_cone_sites(robot.model)
    hand = RobotPrimitive("point", HAND, [-0.12, 0.0, 0.0])
    pairs = [DistancePair("task", hand, StaticObstacle("plane", plane_state([0, 0, TABLE], [0, 0, 1]).value)),
             DistancePair("plane_x_min", hand, StaticObstacle("plane", plane_state([0.3, 0, 0], [1, 0, 0]).value)),
             DistancePair("torso_arm", RobotPrimitive("point", HAND), RobotPrimitive("line", "torso_2_link", axis="z"))]
    prog = RowProgram(kin).add_pairs(pairs[:1]).add_tilt_cone(HAND, phi_safe=0.1, axis="x", name="tilt")
    prog.add_pairs(pairs[1:]).add_joint_cones(cones)
    k = prog.k - 1
    val, dot = np.zeros(k), np.zeros(k)
    val[1], val[2] = 0.01, 0.07**2
    return robot, kin, cones, pairs, prog, SafeDistance(val, dot, dot)


def _reference_terms(kin, pairs, cones, second):
    dist = distance_terms(kin, pairs, second_order=second)
    task = distance_task(dist.select([0]), 0.0, name="task")
    tilt = tilt_cone(kin, HAND, phi_safe=0.1, axis="x", second_order=second, name="tilt")
    return task, concatenate([tilt, dist.select([1, 2]), joint_limit_cones(kin, cones=cones, second_order=second)])


@pytest.mark.parametrize("solver", ["active_set", "quadprog"])
def test_compiled_controllers_match_qp_controllers_in_closed_loop(cup_scene, solver: str) -> None:
    robot, kin, cones, pairs, prog, sd = cup_scene
    n = robot.model.nv
    q_init = np.array([0.0, 0.0, -0.292, 0.534, -0.26, -1.186, 0.454, -0.25, -0.477])  # §6.1 start
    fast_v = CompiledController.velocity(prog, eta=0.36, row_eta=1.0, d_safe=sd, solver=solver)
    fast_a = CompiledTorqueController(CompiledController.acceleration(prog, kp=0.3, kd=1.5, eta_d=1.5, eta_p=0.3,
                                                                      d_safe=sd, solver=solver),
                                      PinocchioDynamics(robot.model))
    ref_v, ref_a = VelocityController(n, eta=0.36), AccelerationController(n, kp=0.3, kd=1.5)
    dyn = PinocchioDynamics(robot.model)
    for mode in ("velocity", "torque"):
        plant = VelocityPlant(robot, q_init, dt=0.01) if mode == "velocity" else TorquePlant(robot, q_init, dt=0.01)
        worst, active = 0.0, 0
        for _ in range(150):
            q, v = plant.state.q, plant.state.v
            if mode == "velocity":
                task, terms = _reference_terms(kin.update(q), pairs, cones, False)
                u_ref = ref_v.step(task, rows=[first_order_rows(terms, eta=1.0, d_safe=sd)])
                u = fast_v.step(q)
                active += int(np.count_nonzero(fast_v.last_multipliers > 1e-12))
            else:
                task, terms = _reference_terms(kin.update(q, v), pairs, cones, True)
                a_ref = ref_a.step(task, v, rows=[second_order_rows(terms, v, eta_d=1.5, eta_p=0.3, d_safe=sd)])
                M, nle = dyn.mass_and_bias(q, v)
                u_ref, u = nle + M @ a_ref, fast_a.step(q, v)
                active += int(np.count_nonzero(fast_a.inner.last_multipliers > 1e-12))
            worst = max(worst, np.abs(u - u_ref).max() / (1.0 + np.abs(u_ref).max()))
            plant.step(u)
        assert worst < 1e-6, f"{mode}: compiled vs ProxQP controller differ by {worst:.2e}"
        assert active > 0, f"{mode}: no row was ever active (the comparison would be weak)"
    assert fast_v.fallback_count == 0 and fast_a.inner.fallback_count == 0


def test_compiled_controller_fallback_and_errors(cup_scene) -> None:
    robot, kin, cones, pairs, prog, sd = cup_scene
    q = robot.q0.copy()
    # a hand-table distance that must grow faster than the joints allow: contradicting rows
    low, high = (DistancePair(nm, pairs[0].robot, pairs[0].other) for nm in ("low", "high"))
    with pytest.raises(ShapeError, match="used twice"):
        RowProgram(kin).add_pairs([pairs[0], pairs[0]])
    two = RowProgram(kin).add_pairs([pairs[0], low, high])
    bad = CompiledController.velocity(two, eta=1.0, row_eta=1.0, d_safe=[5.0, -5.0], side=["outside", "inside"],
                                      safety=False, fallback=QPSolver(robot.model.nv, relax=SlackOptions(weight=1e3)))
    u = bad.step(q)
    assert np.all(np.isfinite(u)) and bad.fallback_count == 1 and "fallback" in bad.last_backend
    strict = CompiledController.velocity(two, eta=1.0, row_eta=1.0, d_safe=[5.0, -5.0], side=["outside", "inside"])
    with pytest.raises(InfeasibleQPError):
        strict.step(q)
    ok = CompiledController.velocity(prog, eta=0.36, row_eta=1.0, d_safe=sd)
    problem = ok.build(q)
    assert problem.names == prog.names[1:] and problem.C.shape == (prog.k - 1, robot.model.nv)
    with pytest.raises(ShapeError, match="q must be a finite array"):
        ok.step(np.zeros(3))
    with pytest.raises(ShapeError, match="finite"):
        ok.step(np.full(robot.model.nq, np.inf))
    with pytest.raises(ShapeError, match="valid choices: active_set, quadprog"):
        CompiledController.velocity(prog, eta=1.0, row_eta=1.0, solver="osqp")
    with pytest.raises(ShapeError, match="task_rows"):
        CompiledController.velocity(prog, eta=1.0, row_eta=1.0, task_rows=prog.k)
    with pytest.raises(ShapeError, match="side"):
        CompiledController.velocity(prog, eta=1.0, row_eta=1.0, side="above")
    acc = CompiledController.acceleration(prog, kp=0.3, kd=1.5, eta_d=1.5, eta_p=0.3, d_safe=sd)
    with pytest.raises(ShapeError, match="needs the joint velocities"):
        acc.step(q)
    with pytest.raises(ShapeError, match="order=2"):
        CompiledTorqueController(ok, PinocchioDynamics(robot.model))
    with pytest.raises(NonFiniteError, match="nan"):
        weird = RowProgram(kin).add_pairs([pairs[0], DistancePair("nan", RobotPrimitive("point", HAND), _NaNPoint())])
        CompiledController.velocity(weird, eta=1.0, row_eta=1.0).step(q)


class _NaNPoint:
    """An obstacle whose sensor reports NaN (PrimitiveState itself refuses NaN, an Obstacle need not)."""

    kind = "point"

    def state(self, t: float):  # noqa: ANN201, ARG002
        class S:
            kind, value, dot, ddot = "point", np.array([0.0, np.nan, 0.0, 0.0]), np.zeros(4), np.zeros(4)
        return S()


def test_control_benchmark_runs_and_writes_json(tmp_path) -> None:
    """`wbcvfi bench control` on a few steps: JSON with the contract's keys; answers checked (no timing asserted)."""
    import json

    from wbcvfi.benchmarks import control as bench
    out = tmp_path / "control.json"
    bench.run(out, steps=12, warmup=4, quiet=True)
    data = json.loads(out.read_text())
    assert set(data["controllers"]) >= {"velocity/compiled", "torque/compiled", "velocity/proxqp", "torque/proxqp"}
    assert {"velocity/engine", "torque/engine", "velocity/engine+limits", "torque/engine+limits"} <= set(data["controllers"])
    for name, c in data["controllers"].items():
        assert c["step_time_us"]["median"] > 0 and c["step_time_us"]["p90"] >= c["step_time_us"]["median"]
        if "/engine" not in name:  # the engine is timed as a whole step
            assert {"kinematics", "rows", "qp"} <= set(c["split_us"])
        if "max_abs_du_vs_quadprog" in c:
            assert c["max_abs_du_vs_quadprog"] < 1e-6, name
    fast = data["controllers"]["torque/compiled"]
    assert fast["fallbacks"] == 0 and fast["max_kkt_residual"] < 1e-8 and "dynamics" in fast["split_us"]
    assert data["target_us"] == 90
