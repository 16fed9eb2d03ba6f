"""The reference experiments give the outcomes the thesis reports (full runs, no figures or replay).

The tests of one experiment share a module fixture and an ``xdist_group``, so that pytest-xdist
(``-n 2 --dist loadgroup`` in pyproject.toml) runs each experiment once, in one worker.

§4.1: without a VFI the falling ball hits the arm; with the full SOVFI the safe sphere holds and nothing
collides. §6.1: both QP and CQP bring the cup to the table; only CQP keeps every constraint; QP
tilts the cup past phi_safe; in torque control the CQP joints stop when the task is done. §6.1.3: with
the hands' relative pose held (CDTS), both bring the held object down, only CQP keeps its tilt cone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from frames import FramePlacements

import pinocchio as pin

from wbcvfi.robots import load_robot
from wbcvfi.runner import run_experiment

ROOT = Path(__file__).resolve().parents[1]
TOL = 1e-3  # discretisation tolerance on a violation (m or rad)
pytestmark = pytest.mark.slow  # whole experiments: the quick loop (-m "not slow") skips them


def _run(name: str, tmp_path_factory, cases: list[str] | None = None) -> dict:
    out = tmp_path_factory.mktemp(name)
    metrics = run_experiment(ROOT / "experiments" / f"{name}.yaml", out=out, figures=False, replay=False,
                             progress=None, **({"cases": cases} if cases else {}))
    metrics["_out"] = out
    return metrics


@pytest.fixture(scope="module")
def sovfi(tmp_path_factory):
    return _run("sovfi_dynamic_obstacle", tmp_path_factory)


@pytest.fixture(scope="module")
def cup_velocity(tmp_path_factory):
    return _run("cup_on_table_velocity", tmp_path_factory)


@pytest.fixture(scope="module")
def cup_torque(tmp_path_factory):
    return _run("cup_on_table_torque", tmp_path_factory)


@pytest.mark.xdist_group("sovfi")  # the tests of one experiment run in one worker
def test_sovfi_moving_obstacle_outcomes(sovfi):
    cases = sovfi["cases"]
    assert list(cases) == ["no_vfi", "static_assumption", "sovfi"]
    assert cases["no_vfi"]["collided"]
    assert cases["no_vfi"]["min_distance"]["ee_ball"] < 0.22
    full = cases["sovfi"]
    assert not full["collided"]
    assert full["min_distance"]["ee_ball"] >= 0.22 - TOL
    assert max(full["max_violation"].values()) <= TOL
    # the static assumption lets the safe sphere be entered (the thesis found a collision, here too)
    assert cases["static_assumption"]["max_violation"]["ee_ball"] > TOL


def _cup_outcomes(m: dict) -> None:
    qp, cqp = m["cases"]["qp"], m["cases"]["cqp"]
    assert qp["task_error_final"] < 5e-3 and cqp["task_error_final"] < 5e-3  # both reach the table
    assert max(cqp["max_violation"].values()) <= TOL  # CQP keeps every row
    assert not cqp["collided"]
    assert qp["max_violation"]["tilt"] > 0.1  # QP tilts the cup past phi_safe = 0.1 rad
    assert cqp["control_effort"] > qp["control_effort"]  # Table 6.1: constraints cost effort


@pytest.mark.xdist_group("cup_velocity")
def test_cup_on_table_velocity_outcomes(cup_velocity):
    _cup_outcomes(cup_velocity)


@pytest.mark.xdist_group("cup_torque")
def test_cup_on_table_torque_outcomes(cup_torque):
    _cup_outcomes(cup_torque)


@pytest.mark.xdist_group("cup_torque")
def test_cup_torque_joints_stop_with_the_task(cup_torque):
    z = np.load(cup_torque["_out"] / "timeseries.npz")
    v_cqp, v_qp = z["cqp/v"][-1], z["qp/v"][-1]
    # (3.4) with g = ||e||: once the bounds bind, each |q_dot_i| <= g(e) = ||e||, which goes to zero with the task
    g_final = np.linalg.norm(z["cqp/e"][-1])
    assert np.all(np.abs(v_cqp) <= 2.0 * g_final + 1e-6), (np.abs(v_cqp).max(), g_final)
    # without them the joints keep moving in the task's null space after the hand has stopped
    assert np.linalg.norm(v_qp) > 3.0 * np.linalg.norm(v_cqp)


@pytest.fixture(scope="module")
def bimanual(tmp_path_factory):
    return _run("bimanual_cdts", tmp_path_factory)


def _relative_pose_drift(robot_name: str, q_start: np.ndarray, q_end: np.ndarray) -> np.ndarray:
    """log6 of the change of the hands' relative pose between two configurations, from Pinocchio's placements
    (the right-gripper site of the configs is turned by pi about its z axis)."""
    robot = load_robot(robot_name)
    m, d = robot.model, robot.model.createData()
    flip = pin.SE3(pin.exp3(np.array([0.0, 0.0, np.pi])), np.zeros(3))

    def relative(q):
        pin.framesForwardKinematics(m, d, q)
        left = d.oMf[m.getFrameId("gripper_left_base_link")]
        right = d.oMf[m.getFrameId("gripper_right_base_link")] * flip
        return right.inverse() * left

    return pin.log6(relative(q_start).inverse() * relative(q_end)).vector


@pytest.mark.xdist_group("bimanual")  # the tests of one experiment run in one worker
def test_bimanual_cdts_outcomes(bimanual):
    """§6.1.3: both cases bring the held object to the table with the relative pose held; only CQP keeps
    the tilt cone of the absolute frame. The relative pose is checked with Pinocchio's placements."""
    qp, cqp = bimanual["cases"]["qp"], bimanual["cases"]["cqp"]
    assert qp["task_error_final"] < 5e-3 and cqp["task_error_final"] < 5e-3
    assert max(cqp["max_violation"].values()) <= TOL and not cqp["collided"]
    assert qp["max_violation"]["tilt"] > 0.05  # QP tilts the object past phi_safe = 0.3 rad
    z = np.load(bimanual["_out"] / "timeseries.npz")
    for case in ("qp", "cqp"):
        q = z[f"{case}/q"]
        assert np.linalg.norm(q[-1] - q[0]) > 0.1  # the arms did move
        drift = _relative_pose_drift("talos_bimanual", q[0], q[-1])
        assert np.abs(drift).max() < 1e-4, (case, drift)  # the hands kept their relative pose
        assert bimanual["cases"][case]["cdts_relative_drift"]["translation_m"] < 1e-4
        assert bimanual["cases"][case]["equality_residual"]["hold_grasp"] < 1e-8


@pytest.fixture(scope="module")
def mobile(tmp_path_factory):
    return _run("mobile_bimanual", tmp_path_factory)


@pytest.mark.xdist_group("mobile")  # the tests of one experiment run in one worker
def test_mobile_bimanual_outcomes(mobile):
    """§6.1.3, nonholonomic base: both cases bring the absolute frame to the target zone by driving and turning
    the base without lateral slip (checked from the recorded base trajectory) and with the ball held; only CQP
    keeps every row."""
    qp, cqp = mobile["cases"]["qp"], mobile["cases"]["cqp"]
    assert qp["task_error_final"] < 5e-3 and cqp["task_error_final"] < 5e-3
    assert max(cqp["max_violation"].values()) <= TOL and not cqp["collided"]
    assert qp["max_violation"]["tilt"] > 0.05
    z = np.load(mobile["_out"] / "timeseries.npz")
    for case in ("qp", "cqp"):
        q, t = z[f"{case}/q"], z[f"{case}/t"]
        base_rate = np.diff(q[:, :3], axis=0) / np.diff(t)[:, None]  # the plant integrates q_dot: exact rates
        yaw = q[:-1, 2]
        lateral = -np.sin(yaw) * base_rate[:, 0] + np.cos(yaw) * base_rate[:, 1]
        forward = np.cos(yaw) * base_rate[:, 0] + np.sin(yaw) * base_rate[:, 1]
        assert np.abs(lateral).max() < 1e-8 and np.abs(forward).max() > 0.2  # drives, never slips sideways
        assert q[-1, 0] > 1.0 and abs(q[-1, 2]) > 0.2  # went forward and turned
        assert np.abs(_relative_pose_drift("mobile_diffdrive_talos_bimanual", q[0], q[-1])).max() < 5e-4


@pytest.fixture(scope="module")
def multicontact(tmp_path_factory):
    return _run("multicontact_table", tmp_path_factory)


@pytest.mark.xdist_group("multicontact_table")  # the tests of one experiment run in one worker
def test_multicontact_table_outcomes(multicontact):
    """§6.2, Fig. 6.15 and Fig. 4.13: the right hand reaches the ball only after the left hand's contact *and*
    the SP-area maximisation, also when the state machine finds that sequence by itself; the feet, the hand
    contact and the CoM are checked with Pinocchio's placements."""
    import yaml

    cases = multicontact["cases"]
    outcomes = {name: [p["outcome"] for p in m["phases"]] for name, m in cases.items()}
    # the attempt after the contact alone stops short and makes no progress: stalled (README: on the engine's
    # exact QP answers it stalls before its 15 s timeout; the old ProxQP path's chattering ran into the timeout)
    assert outcomes == {"task_only": ["stalled"], "contact_task": ["reached", "stalled"],
                        "contact_area_task": ["reached", "done", "reached"],
                        "strategy": ["stalled", "reached", "reached", "stalled", "done", "reached"]}
    assert [m["task_done"] for m in cases.values()] == [False, False, True, True]
    assert cases["task_only"]["task_error_final"] > 0.05 and cases["contact_task"]["task_error_final"] > 0.01
    for m in cases.values():
        assert not m["collided"], m["collision_pairs"]
        assert m["max_violation_enforced"]["com"] <= TOL  # the CoM projection stayed in the support polygon
    frames = FramePlacements(load_robot("talos").model)
    placement, change = frames.placement, frames.change
    z = np.load(multicontact["_out"] / "timeseries.npz")

    for case, m in cases.items():
        q, t = z[f"{case}/q"], z[f"{case}/t"]
        for sole in ("left_sole_link", "right_sole_link"):  # stationary feet (4.58)-(4.59)
            assert change(q[0], q[-1], sole) < 2e-3, (case, sole)
        for p in m["phases"]:
            steps = np.flatnonzero((t >= p["start"] - 1e-9) & (t < p["end"] - 1e-9))
            if p["name"] == "try_task":  # the hand contact is held fixed while the right hand reaches (4.60)
                assert change(q[steps[0]], q[steps[-1]], "gripper_left_base_link") < 2e-3, case
            if p["name"] == "contact":  # at the contact: inside the target region, on the table
                for row in ("region_1", "region_2", "region_3", "region_4", "hand_table"):
                    assert z[f"{case}/viol:{row}"][steps[-1]] <= TOL, (case, row)
    area = z["contact_area_task/support_area"]
    phase = z["contact_area_task/phase"]
    assert area[phase == 1][-1] > 1.3 * area[phase == 1][0]  # step II enlarged the polygon
    spec = yaml.safe_load((ROOT / "experiments" / "multicontact_table.yaml").read_text())
    ball = np.array(spec["obstacles"]["ball"]["motion"]["position"])
    for case in ("contact_area_task", "strategy"):
        reach = placement(z[f"{case}/q"][-1], "gripper_right_base_link").act(np.array([0.0, 0.0, -0.16]))
        assert np.linalg.norm(reach - ball) < 0.04 + 0.003  # the hand touches the ball (radius 0.04 m)


@pytest.fixture(scope="module")
def wall(tmp_path_factory):  # the state machine case is covered by the table experiment
    return _run("multicontact_wall", tmp_path_factory,
                ["task_only", "contact_task", "contact_area_task", "contact_area_sliding_task"])


@pytest.mark.xdist_group("multicontact_wall")  # the tests of one experiment run in one worker
def test_multicontact_wall_outcomes(wall):
    """§6.2, Fig. 6.17-6.18: with a wall contact the hand reaches the ball; maximising the SP area first makes
    it fail, and relaxing the contact to sliding (4.61) recovers."""
    cases = wall["cases"]
    done = {name: m["task_done"] for name, m in cases.items()}
    assert done == {"task_only": False, "contact_task": True, "contact_area_task": False,
                    "contact_area_sliding_task": True}
    assert cases["task_only"]["task_error_final"] > 0.004 and cases["contact_area_task"]["task_error_final"] > 0.004
    robot = load_robot("talos")
    model, data = robot.model, robot.model.createData()
    z = np.load(wall["_out"] / "timeseries.npz")
    for name, m in cases.items():
        assert not m["collided"], m["collision_pairs"]
        assert m["max_violation_enforced"]["com"] <= TOL
        q = z[f"{name}/q"]
        for sole in ("left_sole_link", "right_sole_link"):
            poses = []
            for qq in (q[0], q[-1]):
                pin.framesForwardKinematics(model, data, qq)
                poses.append(data.oMf[model.getFrameId(sole)].copy())
            assert np.abs(pin.log6(poses[0].inverse() * poses[1]).vector).max() < 2e-3, (name, sole)
