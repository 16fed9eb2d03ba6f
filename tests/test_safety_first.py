"""Issue 9 §1b: safety rows are not relaxed for the task. On the scene where the SOVFI case used to
self-collide after its self-collision rows had been relaxed (the flagship's rows, 2 s), the run either
touches nothing, or every step where the rows could not all hold is reported (safety_braking_steps, the
rows named in relaxed_steps) - never a silent relaxation."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from wbcvfi.runner import expand_cases, load_experiment, run_case

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_issue_scene_no_silent_relaxation(tmp_path):
    cfg = yaml.safe_load((ROOT / "experiments" / "sovfi_dynamic_obstacle.yaml").read_text())
    axis = np.array([-0.448, 0.410, 0.795])
    cfg["time"]["duration"] = 2.0
    cfg["task"]["target"] = [-0.130, 0.386, 0.136]
    cfg["obstacles"]["ball"]["motion"].update(start=[0.084, 0.363, 0.557], a=0.648, b=0.191, omega=1.90,
                                              axis=(axis / np.linalg.norm(axis)).tolist())
    cfg["obstacles"]["ball"]["shape"]["radius"] = 0.067
    cfg["constraints"]["ee_ball"].update(d_safe=0.187, eta_d=14.19, eta_p=22.34)
    cfg["controller"].update(kp=8.60, kd=6.50)
    assert "safety" not in cfg["controller"]["relax"]  # the flagship does not allow relaxing safety rows
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(cfg))
    m = run_case(expand_cases(load_experiment(path))["sovfi"], progress=None).metrics
    if m["collided"]:  # only where the rows could not all hold, and then reported with the rows named
        assert m["safety_braking_steps"] > 0 and m["relaxed_steps"], m
    else:
        assert max(m["max_violation"].values()) < 5e-3 or m["safety_braking_steps"] > 0, m["max_violation"]
    assert m["steps"] == 1000
