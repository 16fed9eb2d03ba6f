"""The reference experiments give the outcomes the thesis reports (full runs, no figures or replay).

§4.1: without a VFI the falling ball hits the arm; with the full SOVFI the safe sphere holds and nothing
collides. §6.1: both QP and CQP bring the cup to the table; only CQP keeps every constraint; QP
tilts the cup past phi_safe; in torque control the CQP joints stop when the task is done.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wbcvfi.runner import run_experiment

ROOT = Path(__file__).resolve().parents[1]
TOL = 1e-3  # discretisation tolerance on a violation (m or rad)


def _run(name: str, tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp(name)
    metrics = run_experiment(ROOT / "experiments" / f"{name}.yaml", out=out, figures=False, replay=False,
                             progress=None)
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


@pytest.mark.parametrize("fixture", ["cup_velocity", "cup_torque"])
def test_cup_on_table_outcomes(fixture, request):
    m = request.getfixturevalue(fixture)
    qp, cqp = m["cases"]["qp"], m["cases"]["cqp"]
    assert qp["task_error_final"] < 5e-3 and cqp["task_error_final"] < 5e-3  # both reach the table
    assert max(cqp["max_violation"].values()) <= TOL  # CQP keeps every row
    assert not cqp["collided"]
    assert qp["max_violation"]["tilt"] > 0.1  # QP tilts the cup past phi_safe = 0.1 rad
    assert cqp["control_effort"] > qp["control_effort"]  # Table 6.1: constraints cost effort


def test_cup_torque_joints_stop_with_the_task(cup_torque):
    z = np.load(cup_torque["_out"] / "timeseries.npz")
    v_cqp, v_qp = z["cqp/v"][-1], z["qp/v"][-1]
    # (3.4) with g = ||e||: once the bounds bind, each |q_dot_i| <= g(e) = ||e||, which goes to zero with the task
    g_final = np.linalg.norm(z["cqp/e"][-1])
    assert np.all(np.abs(v_cqp) <= 2.0 * g_final + 1e-6), (np.abs(v_cqp).max(), g_final)
    # without them the joints keep moving in the task's null space after the hand has stopped
    assert np.linalg.norm(v_qp) > 3.0 * np.linalg.norm(v_cqp)
