"""Every script of examples/ runs (short settings, bounded) and its claims are checked independently."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def run(script: str, *args: str, timeout: float = 300) -> dict:  # generous: a cold numba cache compiles
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    proc = subprocess.run([sys.executable, str(EXAMPLES / script), *args, "--json"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_every_example_has_a_test() -> None:
    tested = {"ur5_dodge_ball.py", "own_urdf_reach.py", "dqgp_vs_pinocchio.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_ur5_dodges_the_ball_only_with_the_vfi() -> None:
    out = run("ur5_dodge_ball.py", "--duration", "2.0", "--dt", "0.004")
    assert out["duration_s"] == 2.0
    safe = out["d_safe_m"]
    assert out["with_vfi"]["min_distance_m"] >= safe and out["with_vfi"]["relaxed_steps"] == 0
    assert out["without_vfi"]["min_distance_m"] < safe  # the ball comes inside the safe sphere without the rows
    assert out["without_vfi"]["task_error_m"] < 0.01  # ... because the arm goes straight to its target


def test_own_urdf_reach_is_self_collision_safe() -> None:
    out = run("own_urdf_reach.py", "--duration", "5.0")
    assert out["robot"] == "reacher4" and out["nv"] == 4
    safe, vfi = out["d_safe_m"], out["with_vfi"]
    assert vfi["collided_steps"] == 0 and vfi["min_self_distance_m"] >= safe - 1e-3
    assert out["without_vfi"]["collided_steps"] > 0  # the same reach without the rows folds through itself
    # the final configuration, checked with Pinocchio and coal directly
    model, collision, _ = pin.buildModelsFromUrdf(str(ROOT / "models" / "reacher4.urdf"))
    collision.addAllCollisionPairs()
    data, gdata = model.createData(), pin.GeometryData(collision)
    q = np.array(vfi["q_final"])
    pin.framesForwardKinematics(model, data, q)
    tip = data.oMf[model.getFrameId("tip")].translation
    assert np.linalg.norm(tip - np.array([0.10, -0.10, 0.10])) == pytest.approx(vfi["task_error_m"], abs=1e-9)
    assert vfi["task_error_m"] < 0.01  # and it gets there
    pin.updateGeometryPlacements(model, data, collision, gdata, q)
    pin.computeDistances(collision, gdata)
    names = [g.name for g in collision.geometryObjects]
    for pair, res in zip(collision.collisionPairs, gdata.distanceResults):
        a, b = names[pair.first], names[pair.second]
        links = sorted(int(n[4]) if n.startswith("link") else 0 for n in (a, b))
        if links[1] - links[0] >= 2:  # non-neighbouring bodies (neighbours touch at their joint)
            assert res.min_distance >= safe - 1e-3, (a, b, res.min_distance)


def test_dqgp_matches_pinocchio() -> None:
    out = run("dqgp_vs_pinocchio.py", "--samples", "40")
    assert out["samples"] == 40 and out["nv"] == 7
    for name, err in out["max_abs_error"].items():
        assert err < 1e-9, name
    assert all(t > 0 for t in out["timing"].values())
