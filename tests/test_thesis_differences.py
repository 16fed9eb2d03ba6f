"""Where the reproductions differ from the thesis (issue 11 part 2): the checks behind the README's explanations.

- Table 6.1: ``control_effort_without_gravity`` = ∫‖τ − g(q)‖dt, checked against Pinocchio's RNEA at zero
  velocity and acceleration (an independent route to g(q)) and against a robot holding still (τ = g(q)).
- Multi-contact: a case run alone equals the same case in the run of every case (no order-dependent state),
  on a shortened multicontact_table, each run in a fresh process as ``wbcvfi run`` does it.
- Multi-contact: task_only's chattering is a limit cycle of the discrete loop (the engine's answers equal
  quadprog's; the step map's eigenvalue is below -1 with the CoM rows, not without constraints).
- multicontact_wall: the outcomes hold with the ball or the wall moved ±5 mm (slow).
- §4.1 case II (the obstacle assumed static): the forearm is the first link the ball hits, then the wrist.
"""

from __future__ import annotations

import copy
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from wbcvfi.robots import load_robot
from wbcvfi.runner import run_experiment
from wbcvfi.runner.config import load_cases
from wbcvfi.runner.loop import run_case
from wbcvfi.runner.scene import build_scene

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "experiments"


def _short_copy(name: str, duration: float, tmp_path: Path) -> Path:
    """The experiment file ``name`` with ``time.duration`` and every phase's ``max_duration`` cut to ``duration``
    [s], written to ``tmp_path``."""
    spec = yaml.safe_load((EXPERIMENTS / f"{name}.yaml").read_text())
    spec["time"]["duration"] = duration
    for phase in (spec.get("phases") or {}).values():
        phase["max_duration"] = duration
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


# ------------------------------------------------------------------------------ Table 6.1: effort without gravity
def test_effort_without_gravity_against_rnea_on_the_cup_torque_run(tmp_path):
    """cup_on_table_torque, 0.5 s, both cases: the metric equals ∫‖τ − RNEA(q, 0, 0)‖dt from the logged τ and q
    (RNEA with q̇ = q̈ = 0 is g(q) by another algorithm), is reported in summary.md, and is smaller than ∫‖τ‖dt
    (gravity dominates the torques of this slow task)."""
    path = _short_copy("cup_on_table_torque", 0.5, tmp_path)
    metrics = run_experiment(path, out=tmp_path / "out", figures=False, replay=False, progress=None)
    z = np.load(tmp_path / "out" / "timeseries.npz")
    robot = load_robot("talos_upper_body")
    model, data = robot.model, robot.model.createData()
    zero = np.zeros(model.nv)
    summary = (tmp_path / "out" / "summary.md").read_text()
    assert "∫‖τ − g(q)‖dt" in summary
    for case, m in metrics["cases"].items():
        q, tau, t = z[f"{case}/q"], z[f"{case}/u"], z[f"{case}/t"]
        dt = float(t[1] - t[0])
        g = np.array([pin.rnea(model, data, qk, zero, zero) for qk in q])
        expected = float(np.linalg.norm(tau - g, axis=1).sum() * dt)
        assert m["control_effort_without_gravity"] == pytest.approx(expected, rel=1e-12, abs=1e-12), case
        assert 0.0 < m["control_effort_without_gravity"] < 0.1 * m["control_effort"], case
        assert f"| {case} | {m['control_effort_without_gravity']:.4g} |" in summary


def test_effort_without_gravity_vanishes_for_a_robot_holding_still():
    """UR5 under torque control with its target where the tool already is and no constraints: q̈ = 0 and
    τ = g(q0), so ∫‖τ − g‖dt = 0 while ∫‖τ‖dt = T ‖g(q0)‖ (g from RNEA)."""
    _, cases = load_cases(EXPERIMENTS / "sovfi_dynamic_obstacle.yaml", ["no_vfi"])
    cfg = copy.deepcopy(cases["no_vfi"])
    robot = load_robot("ur5")
    model, data = robot.model, robot.model.createData()
    q0 = build_scene(cfg).q0  # the case's initial configuration, as the runner resolves it
    pin.framesForwardKinematics(model, data, q0)
    cfg["task"]["target"] = [float(x) for x in data.oMf[model.getFrameId(cfg["task"]["frame"])].translation]
    cfg["time"]["duration"] = 0.1
    result = run_case(cfg, progress=None)
    m = result.metrics
    g0 = pin.rnea(model, data, q0, np.zeros(model.nv), np.zeros(model.nv))
    dt = cfg["time"]["dt"]
    assert m["control_effort"] == pytest.approx(m["steps"] * dt * np.linalg.norm(g0), rel=1e-9)
    assert m["control_effort_without_gravity"] < 1e-9 * m["control_effort"]


def test_velocity_control_has_no_gravity_free_effort(tmp_path):
    """The metric is for torque control only (u = q̇ under velocity control has no gravity part)."""
    _, cases = load_cases(EXPERIMENTS / "cup_on_table_velocity.yaml", ["qp"])
    cfg = copy.deepcopy(cases["qp"])
    cfg["time"]["duration"] = 0.05
    m = run_case(cfg, progress=None).metrics
    assert "control_effort" in m and "control_effort_without_gravity" not in m


# ------------------------------------------------------------------------------ multi-contact: no order dependence
def _cli_run(path: Path, out: Path, *cases: str) -> dict[str, np.ndarray]:
    args = [sys.executable, "-m", "wbcvfi.cli", "run", str(path), "--out", str(out), "--no-figures", "--no-replay"]
    for c in cases:
        args += ["--case", c]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    done = subprocess.run(args, capture_output=True, text=True, timeout=600, env=env, cwd=str(ROOT))
    assert done.returncode == 0, done.stderr[-2000:]
    with np.load(out / "timeseries.npz") as z:
        return {k: z[k] for k in z.files}


def test_a_case_alone_equals_the_case_in_the_full_run(tmp_path):
    """multicontact_table with every phase cut to 0.6 s (the strategy: its first attempt, which times out, then
    the reset, 60 steps): ``wbcvfi run --case strategy`` gives bit for bit the strategy case of the run of all
    four cases (three cases before it in the same process), and task_only and the strategy's first phase (the
    same attempt from the same state) agree too. Before coal's GJK lost its warm start, a later case differed
    from step 1 on (1e-2 rad after 4 s; README)."""
    path = _short_copy("multicontact_table", 0.6, tmp_path)
    full = _cli_run(path, tmp_path / "full")
    alone = _cli_run(path, tmp_path / "alone", "strategy")
    keys = [k for k in full if k.startswith("strategy/") and not k.endswith("step_us")]
    assert keys and set(keys) <= set(alone)
    for k in keys:
        assert np.array_equal(full[k], alone[k], equal_nan=True), k
    assert full["strategy/q"].shape[0] == 60 and set(np.unique(full["strategy/phase"])) == {0.0, 1.0}
    n = full["task_only/q"].shape[0]
    assert n == 30
    for k in ("q", "u", "e"):
        assert np.array_equal(full[f"task_only/{k}"], full[f"strategy/{k}"][:n]), k


# ------------------------------------------------------------------------------ §4.1 case II: which link is hit
def test_static_assumption_hits_the_forearm_first():
    """sovfi_dynamic_obstacle, case static_assumption (β_res = 0): the first colliding pair is the forearm and
    the ball; the wrist is hit later (README)."""
    _, cases = load_cases(EXPERIMENTS / "sovfi_dynamic_obstacle.yaml", ["static_assumption"])
    cfg = copy.deepcopy(cases["static_assumption"])
    cfg["time"]["duration"] = 2.0
    result = run_case(cfg, progress=None)
    first: dict[str, float] = {}
    for t, g1, g2 in result.collisions:
        link = (g1 if g2 == "ball" else g2).rsplit("_", 1)[0]
        first.setdefault(link, t)
    assert first, "the ball hits the arm with the obstacle assumed static"
    assert min(first, key=first.get) == "forearm_link", first
    assert "wrist_1_link" in first and first["wrist_1_link"] > first["forearm_link"], first


# ------------------------------------------------------------------------------ multicontact_wall: ±5 mm
def _shifted(cfg: dict, obstacle: str, dx: float) -> dict:
    """``cfg`` with the ball, or the wall (its plane and its box), moved by ``dx`` [m] along x."""
    cfg = copy.deepcopy(cfg)
    for name in (["ball"] if obstacle == "ball" else ["wall", "wall_box"]):
        cfg["obstacles"][name]["motion"]["position"][0] += dx
    return cfg


@pytest.mark.slow
@pytest.mark.parametrize("obstacle, dx, cases", [
    ("ball", -0.005, ("task_only", "contact_area_task")),           # closer: the misses must stay misses
    ("ball", 0.005, ("contact_task", "contact_area_sliding_task")),  # farther: the reaches must still reach
    ("wall", -0.005, ("contact_task", "contact_area_task")),         # the wall contact both ways
    ("wall", 0.005, ("contact_task", "contact_area_task"))])
def test_wall_outcomes_hold_when_the_ball_or_the_wall_moves_5_mm(obstacle, dx, cases):
    """multicontact_wall: the ball or the wall moved by ±5 mm along x (the reach and the wall's normal), each
    perturbation run on the cases it could flip: task done as in the unperturbed run (the contact alone and
    the sliding contact reach the ball; trying alone and maximising the area first miss it by more than the
    2 mm tolerance), nothing collides, the CoM stays in the support polygon."""
    _, expanded = load_cases(EXPERIMENTS / "multicontact_wall.yaml", list(cases))
    expected = {"task_only": False, "contact_task": True, "contact_area_task": False, "contact_area_sliding_task": True}
    for case in cases:
        m = run_case(_shifted(expanded[case], obstacle, dx), progress=None).metrics
        assert m["task_done"] is expected[case], (case, m["task_error_final"])
        if not expected[case]:
            assert m["task_error_final"] > 0.002, case
        assert not m["collided"], (case, m["collision_pairs"])
        assert m["max_violation_enforced"]["com"] <= 1e-3, case


# ------------------------------------------------------------------------------ multicontact_table: the chattering
def test_task_only_chatters_as_a_limit_cycle_of_the_discrete_loop():
    """multicontact_table task_only: while it stalls the command changes sign at nearly every step; the engine's
    answers there equal quadprog's (not a solver fault), and the step map q -> q + dt u(q) has an eigenvalue
    below -1 from the CoM rows (central differences of u), none without constraints (README)."""
    from wbcvfi.control.qp import QPSolver
    from wbcvfi.runner.loop import _controller
    from wbcvfi.runner.phases import Schedule

    _, expanded = load_cases(EXPERIMENTS / "multicontact_table.yaml", ["task_only"])
    cfg = expanded["task_only"]
    result = run_case(cfg, progress=None)
    u_log, q_log, t_log = result.signals["u"], result.signals["q"], result.signals["t"]
    last = u_log[-200:]
    flips = ((np.sign(last[1:]) != np.sign(last[:-1])) & (np.abs(last[1:]) > 1e-6)).sum(axis=0).max()
    assert flips >= 190 and np.linalg.norm(last, axis=1).mean() > 0.3
    scene = build_scene(cfg)
    schedule = Schedule(cfg, scene)
    ctrl, _ = _controller(cfg, scene)
    schedule.begin(scene, ctrl)
    ctrl.set_task(schedule.phase.task)
    ctrl.active_equalities = schedule.phase.equalities
    ctrl.enforced = schedule.phase.enforced
    ctrl.step(q_log[0], None, 0.0)  # the feet held where they started
    model, dt, k = scene.robot.model, cfg["time"]["dt"], len(q_log) - 30
    u = ctrl.step(q_log[k], None, t_log[k])
    reference = QPSolver(model.nv, backend="quadprog").solve(ctrl.qp.problem())
    assert np.abs(np.asarray(reference.x) - u).max() < 1e-9

    def step_map_eigenvalue(enforced: set[str]) -> float:
        ctrl.enforced = enforced
        h, jac = 1e-6, np.zeros((model.nv, model.nv))
        for i in range(model.nv):
            dq = np.zeros(model.nv)
            dq[i] = h
            up = ctrl.step(pin.integrate(model, q_log[k], dq), None, t_log[k])
            um = ctrl.step(pin.integrate(model, q_log[k], -dq), None, t_log[k])
            jac[:, i] = (up - um) / (2 * h)
        return float(np.linalg.eigvals(np.eye(model.nv) + dt * jac).real.min())

    assert step_map_eigenvalue({"com"}) < -1.5
    assert step_map_eigenvalue(set()) > -1.0
