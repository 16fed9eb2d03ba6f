"""The run's far-pair distances and collision checks, computed after the control loop (wbcvfi.runner.after_loop).

The logs must hold, at every step, coal's exact distance of every coal pair (never the step's broad-phase bound)
and the collisions of the real geometry at that step's state. References independent of the runner: a fresh
pinocchio GeometryData per pair (``pinocchio.computeDistance``) at the logged q and t, and a fresh
``CollisionChecker`` at the logged states.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.runner import expand_cases, load_experiment, run_case
from wbcvfi.runner.rowlog import RowLog
from wbcvfi.runner.scene import build_scene

PATH = "experiments/sovfi_dynamic_obstacle.yaml"


@pytest.fixture(scope="module")
def sovfi_run():
    cfg = expand_cases(load_experiment(PATH), file=PATH)["static_assumption"]
    cfg["time"]["duration"] = 2.2  # (the arm reaches the falling ball: far and near pairs, and collisions)
    return cfg, run_case(cfg, progress=None)


def _fresh_distance(pairs, i: int, q: np.ndarray, t: float) -> float:
    """coal's distance of pair i at (q, t) on a fresh GeometryData of the pairs' model (no state of the run's)."""
    m = pairs._model
    model = pairs.robot.model
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    m.place_moving(t)
    gd = pin.GeometryData(m.gm)
    for req, ref in zip(gd.distanceRequests, m.gd.distanceRequests):  # (the pairs' query settings, not the defaults)
        req.gjk_tolerance, req.epa_tolerance = ref.gjk_tolerance, ref.epa_tolerance
        req.epa_max_iterations, req.enable_signed_distance = ref.epa_max_iterations, ref.enable_signed_distance
    pin.updateGeometryPlacements(model, data, m.gm, gd)
    return float(pin.computeDistance(m.gm, gd, i).min_distance)


def test_logged_coal_distances_are_exact_at_every_step(sovfi_run):
    cfg, res = sovfi_run
    scene = build_scene(cfg)
    sig = res.signals
    steps = sig["t"].shape[0]
    far_seen = 0
    for c in scene.constraints:
        if not hasattr(c, "exact_monitor"):
            continue
        pairs = c.pairs
        within = c.d_safe + c.influence
        for k in range(0, steps, 37):  # (a sample of the steps: each pair's exact distance at the logged state)
            q, t = sig["q"][k], float(sig["t"][k])
            for i, nm in enumerate(c.names):
                d_log = sig[f"dist:{nm}"][k]
                d_ref = _fresh_distance(pairs, i, q, t)
                far_seen += d_ref > within + 0.01
                assert abs(d_log - d_ref) <= 1e-8, (c.name, nm, k, d_log, d_ref)
    assert far_seen > 0  # (pairs the step only bounded were logged: the test covers the replaced bounds)


def test_collisions_are_those_of_a_fresh_checker_at_the_logged_states(sovfi_run):
    from wbcvfi.vfi.geometry import CollisionChecker

    cfg, res = sovfi_run
    scene = build_scene(cfg)
    checker = CollisionChecker(scene.robot, scene.shapes, self_collision=True)
    sig = res.signals
    expected, hit_steps = [], []
    for k in range(sig["t"].shape[0]):
        t = float(sig["t"][k])
        hits = checker.check(sig["q"][k], t)
        expected.extend((t, h.geom1, h.geom2) for h in hits)
        hit_steps.append(bool(hits))
    assert any(hit_steps) and not all(hit_steps)  # (both kinds of steps in the run)
    np.testing.assert_array_equal(sig["collided"], np.array(hit_steps, float))
    assert res.collisions == expected
    assert res.metrics["collided"] is True
    assert res.metrics["first_collision_time"] == pytest.approx(float(sig["t"][hit_steps.index(True)]))


def test_row_log_replace_checks_the_rows():
    from wbcvfi.engine.items import Monitor

    class C:
        name = "c"

    log = RowLog([C()])
    a = Monitor(["r1", "r2"], np.array([1.0, 2.0]), np.array([0.5, 0.5]), np.zeros(2), "m")
    log.append([a], enforced=["c"])
    log.append([a], enforced=["c"])
    b = Monitor(["r1", "r2"], np.array([3.0, 4.0]), np.array([0.5, 0.5]), np.zeros(2), "m")
    log.replace(0, 0, b)
    sig = log.signals()
    np.testing.assert_array_equal(sig["row:r1"], [3.0, 1.0])
    np.testing.assert_array_equal(sig["row:r2"], [4.0, 2.0])
    with pytest.raises(KeyError, match="differ"):
        log.replace(1, 0, Monitor(["r1", "x"], np.zeros(2), np.zeros(2), np.zeros(2), "m"))


def test_logged_obstacle_positions_are_the_closed_form(sovfi_run):
    """§4.1's ball p(t) = p(0) − (b sin²(ωt) + a t) axis (the YAML's values), at every logged t."""
    cfg, res = sovfi_run
    motion = cfg["obstacles"]["ball"]["motion"]
    t = res.signals["t"]
    a, b, w = motion["a"], motion["b"], motion["omega"]
    axis = np.asarray(motion["axis"], float) / np.linalg.norm(motion["axis"])
    expected = np.asarray(motion["start"], float) - (b * np.sin(w * t) ** 2 + a * t)[:, None] * axis
    np.testing.assert_allclose(res.signals["obstacles/ball"], expected, rtol=0, atol=1e-15)
    keys = list(res.signals)
    assert keys.index("obstacles/ball") > max(i for i, k in enumerate(keys) if k.startswith("von:"))  # (after the rows)
