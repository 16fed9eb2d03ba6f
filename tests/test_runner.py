"""Experiment runner: configuration errors name file, key path and choices; a short run writes the
output contract of DESIGN.md; the physics of the outcomes is checked against independent
quantities (Pinocchio frame placements for the monitored distances, the obstacle's closed-form path)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from wbcvfi.cli import main
from wbcvfi.errors import ConfigError, UnknownNameError
from wbcvfi.robots import load_robot
from wbcvfi.runner import expand_cases, load_experiment, run_case, run_experiment

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = sorted((ROOT / "experiments").glob("*.yaml"))


def _write(tmp_path: Path, cfg: dict, name: str = "exp.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return p


def _short(path: Path, duration: float, tmp_path: Path) -> Path:
    cfg = yaml.safe_load(path.read_text())
    cfg["time"]["duration"] = duration
    return _write(tmp_path, cfg, path.name)


@pytest.mark.parametrize("path", EXPERIMENTS, ids=[p.stem for p in EXPERIMENTS])
def test_shipped_experiments_validate(path):
    cfg = load_experiment(path)
    cases = expand_cases(cfg, file=str(path))
    assert cases and all(c["enforced"] is not None for c in cases.values())


def test_config_errors_name_file_key_and_choices(tmp_path):
    base = yaml.safe_load((ROOT / "experiments" / "sovfi_dynamic_obstacle.yaml").read_text())
    bad = dict(base, controler={"type": "torque"})
    with pytest.raises(ConfigError) as err:
        load_experiment(_write(tmp_path, bad))
    assert "exp.yaml" in str(err.value) and "controler" in str(err.value) and "valid keys" in str(err.value)

    bad = json.loads(json.dumps(base))
    bad["controller"]["type"] = "magic"
    with pytest.raises(ConfigError, match=r"controller\.type.*valid choices: torque, velocity"):
        load_experiment(_write(tmp_path, bad))

    bad = json.loads(json.dumps(base))
    bad["constraints"]["ee_ball"]["d_safe"] = "far"
    with pytest.raises(ConfigError, match=r"constraints\.ee_ball\.d_safe: expected a number"):
        load_experiment(_write(tmp_path, bad))

    bad = json.loads(json.dumps(base))
    del bad["task"]["target"]
    with pytest.raises(ConfigError, match=r"task\.target: missing required key"):
        load_experiment(_write(tmp_path, bad))

    bad = json.loads(json.dumps(base))
    bad["cases"]["sovfi"] = {"set": {"constraints.ee_ball.gain": 3}}
    with pytest.raises(ConfigError, match=r"cases\.sovfi.*unknown key 'gain'"):
        expand_cases(load_experiment(_write(tmp_path, bad)))

    bad = json.loads(json.dumps(base))
    bad["cases"]["sovfi"] = {"constraints": ["ee_bal"]}
    with pytest.raises(ConfigError, match="ee_bal.*valid choices"):
        expand_cases(load_experiment(_write(tmp_path, bad)))


def test_cdts_config_errors(tmp_path):
    from wbcvfi.runner.scene import build_scene

    base = yaml.safe_load((ROOT / "experiments" / "bimanual_cdts.yaml").read_text())

    def scene_of(cfg):
        path = _write(tmp_path, cfg)
        return build_scene(next(iter(expand_cases(load_experiment(path), file=str(path)).values())))

    assert scene_of(base).cdts is not None and len(scene_of(base).equalities) == 1
    bad = json.loads(json.dumps(base))
    del bad["cdts"]
    with pytest.raises(ConfigError, match=r"exp\.yaml.*task\.frame: frame 'cdts_absolute' needs a top-level 'cdts"):
        scene_of(bad)
    torque = json.loads(json.dumps(base))  # the absolute frame at torque level (issue 11 part 3): J_abs_dot
    torque["controller"] = {"type": "torque", "kp": 1.0, "kd": 2.0}
    assert scene_of(torque).equalities[0].second_order
    bad = json.loads(json.dumps(base))
    bad["cdts"]["frames"] = ["gripper_left_base_link", "gripper_right_base_link", "torso_2_link"]
    with pytest.raises(ConfigError, match="exactly two frames"):
        scene_of(bad)
    bad = json.loads(json.dumps(base))
    bad["cdts"]["frames"][1]["frame"] = "gripper_rigth_base_link"
    with pytest.raises(ConfigError, match=r"cdts: unknown frame 'gripper_rigth_base_link'.*valid choices"):
        scene_of(bad)
    bad = json.loads(json.dumps(base))
    bad["equalities"]["hold_grasp"]["type"] = "hold"
    with pytest.raises(ConfigError, match=r"equalities\.hold_grasp\.type: unknown type 'hold'; valid choices: cdts_relative_pose"):
        load_experiment(_write(tmp_path, bad))


def test_phase_config_errors(tmp_path):
    from wbcvfi.runner.loop import run_case
    from wbcvfi.runner.scene import build_scene

    base = yaml.safe_load((ROOT / "experiments" / "multicontact_table.yaml").read_text())

    def cases_of(cfg):
        path = _write(tmp_path, cfg)
        return expand_cases(load_experiment(path), file=str(path))

    assert [c["phase_order"] for c in cases_of(base).values()][2] == ["contact", "maximize_area", "try_task"]
    bad = json.loads(json.dumps(base))
    bad["cases"]["task_only"]["phases"] = ["try_taks"]
    with pytest.raises(ConfigError, match=r"cases\.task_only\.phases: unknown phase.*try_taks.*valid choices: contact"):
        cases_of(bad)
    bad = json.loads(json.dumps(base))
    bad["task"] = {"type": "support_area"}
    with pytest.raises(ConfigError, match="either a task or phases"):
        cases_of(bad)
    bad = json.loads(json.dumps(base))
    del bad["support"]
    with pytest.raises(ConfigError, match="support_area task needs a top-level 'support"):
        build_scene(next(iter(cases_of(bad).values())))
    bad = json.loads(json.dumps(base))
    bad["phases"]["try_task_alone"]["equalities"] = ["left_foot", "left_hand"]
    with pytest.raises(ConfigError, match=r"phases\.try_task_alone\.equalities: unknown name.*left_hand.*valid choices"):
        run_case(next(iter(cases_of(bad).values())), progress=None)
    bad = json.loads(json.dumps(base))
    bad["phases"]["try_task"]["contacts"] = ["right_hand"]
    bad["cases"] = {"c": {"phases": ["try_task"]}}
    with pytest.raises(ConfigError, match=r"unknown support contact.*right_hand.*valid choices: left_hand"):
        run_case(next(iter(cases_of(bad).values())), progress=None)
    bad = json.loads(json.dumps(base))
    bad["controller"] = {"type": "torque", "kp": 1.0, "kd": 2.0}
    with pytest.raises(ConfigError, match=r"phases\.try_task_alone\.eta: a task gain eta is a velocity-controller"):
        run_case(next(iter(cases_of(bad).values())), progress=None)
    bad = json.loads(json.dumps(base))
    bad["equalities"]["left_foot"]["frame"] = "left_sol_link"
    with pytest.raises(ConfigError, match=r"equalities\.left_foot.*unknown frame 'left_sol_link'"):
        build_scene(next(iter(cases_of(bad).values())))


def test_unknown_frame_and_obstacle_are_named(tmp_path):
    base = yaml.safe_load((ROOT / "experiments" / "sovfi_dynamic_obstacle.yaml").read_text())
    bad = json.loads(json.dumps(base))
    bad["task"]["frame"] = "tool9"
    case = next(iter(expand_cases(load_experiment(_write(tmp_path, bad)), file="exp.yaml").values()))
    with pytest.raises(ConfigError, match=r"exp\.yaml: task: unknown frame 'tool9'.*tool0"):
        run_case(case, progress=None)
    bad = json.loads(json.dumps(base))
    bad["constraints"]["ee_ball"]["obstacle"] = "balloon"
    case = next(iter(expand_cases(load_experiment(_write(tmp_path, bad)), file="exp.yaml").values()))
    with pytest.raises(ConfigError, match=r"exp\.yaml: constraints\.ee_ball: unknown obstacle 'balloon'.*ball"):
        run_case(case, progress=None)


def test_cli_reports_config_errors_without_traceback(tmp_path, capsys):
    p = _write(tmp_path, {"experiment": "x"})
    assert main(["run", str(p)]) == 2
    err = capsys.readouterr().err
    assert "missing required key" in err and "Traceback" not in err


def test_short_run_writes_the_output_contract(tmp_path):
    path = _short(ROOT / "experiments" / "sovfi_dynamic_obstacle.yaml", 0.1, tmp_path)
    out = tmp_path / "run"
    metrics = run_experiment(path, out=out, progress=None)
    for f in ("metrics.json", "timeseries.npz", "replay.html", "distances.png", "task.png", "summary.md"):
        assert (out / f).is_file(), f
    m = json.loads((out / "metrics.json").read_text())
    assert m["experiment"] == "sovfi_dynamic_obstacle"
    assert list(m["cases"]) == ["no_vfi", "static_assumption", "sovfi"]
    for case in m["cases"].values():
        assert case["steps"] == 50
        assert isinstance(case["collided"], bool)
        assert set(case["min_distance"]) == set(case["max_violation"]) and "ee_ball" in case["min_distance"]
        assert all(v >= 0 for v in case["max_violation"].values())
        assert {"median", "p90"} <= set(case["step_time_us"])
        assert case["task_error_final"] >= 0 and case["control_effort"] > 0
        jl = case["joint_limits"]
        assert jl["enforced"] is True and set(jl["worst_violation"]) == {
            "shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"}
        assert all(w["velocity"] >= 0 and w["effort"] is not None for w in jl["worst_violation"].values())
    assert m == json.loads(json.dumps(metrics))  # what is returned is what is written
    assert "Joint limits (no_vfi: held" in (out / "summary.md").read_text()

    # the monitored distance is the real one: recompute it from Pinocchio placements and the path
    z = np.load(out / "timeseries.npz")
    ur5 = load_robot("ur5")
    d = ur5.model.createData()
    fid = ur5.model.getFrameId("tool0")
    t, q = z["sovfi/t"], z["sovfi/q"]
    for k in (0, len(t) // 2, len(t) - 1):
        pin.framesForwardKinematics(ur5.model, d, q[k])
        s = 0.2 * np.sin(0.6 * t[k]) ** 2 + 0.1 * t[k]
        ball = np.array([0.23, 0.24, 0.8 - s])
        assert np.isclose(z["sovfi/row:ee_ball"][k], np.linalg.norm(d.oMf[fid].translation - ball), atol=1e-9)
    # metrics agree with the logged time series
    assert np.isclose(m["cases"]["sovfi"]["min_distance"]["ee_ball"], z["sovfi/row:ee_ball"].min())
    effort = np.linalg.norm(z["sovfi/u"], axis=1).sum() * 0.002
    assert np.isclose(m["cases"]["sovfi"]["control_effort"], effort)


def test_velocity_run_case_selection(tmp_path):
    path = _short(ROOT / "experiments" / "cup_on_table_velocity.yaml", 0.2, tmp_path)
    metrics = run_experiment(path, out=tmp_path / "cup", cases=["cqp"], figures=False, replay=False, progress=None)
    assert list(metrics["cases"]) == ["cqp"]
    rows = metrics["cases"]["cqp"]["max_violation"]
    for name in ["tilt", "plane_1", "plane_2", "plane_3", "plane_4", "torso_arm"]:
        assert name in rows
    assert sum(k.startswith("joint_limit_") for k in rows) == 9
    with pytest.raises(UnknownNameError, match="cqp"):
        run_experiment(path, out=tmp_path / "cup", cases=["cpq"], progress=None)


def test_lemma_4_1_warns_naming_the_row(tmp_path):
    from wbcvfi.vfi.lemma import LemmaWarning

    cfg = yaml.safe_load((ROOT / "experiments" / "sovfi_dynamic_obstacle.yaml").read_text())
    cfg["time"]["duration"] = 0.01
    cfg["constraints"]["ee_ball"].update(eta_d=1.0, eta_p=4.0)  # eta_d^2 - 4 eta_p < 0
    case = expand_cases(load_experiment(_write(tmp_path, cfg)))["sovfi"]
    with pytest.warns(LemmaWarning, match="ee_ball"):
        res = run_case(case, progress=None)
    assert res.metrics["lemma_4_1_ok"]["ee_ball"] is False
    assert res.metrics["lemma_4_1_ok"]["coal:forearm_link_0|ball"] is True


def test_influence_distance_deactivates_far_rows_only(tmp_path):
    from wbcvfi.runner.loop import _controller
    from wbcvfi.runner.scene import build_scene

    cfg = yaml.safe_load((ROOT / "experiments" / "cup_on_table_velocity.yaml").read_text())
    cfg["constraints"]["plane_1"]["influence"] = 0.05  # the hand starts 0.10 m from plane_1 (0.09 past d_safe)
    cfg["constraints"]["plane_3"]["influence"] = 0.5
    case = expand_cases(load_experiment(_write(tmp_path, cfg)))["cqp"]
    scene = build_scene(case)
    ctrl, _ = _controller(case, scene)
    p = ctrl.build(scene.q0)
    mons = {m.names[0]: m for m in ctrl.last_monitors}
    assert np.isclose(mons["plane_1"].value[0], 0.10, atol=1e-3)
    i1, i3 = p.names.index("plane_1"), p.names.index("plane_3")
    assert np.isinf(p.u[i1]) and not np.any(p.C[i1])  # present, inactive
    assert np.isfinite(p.u[i3]) and np.any(p.C[i3])


def test_a_slow_first_step_says_the_kernels_are_compiling():
    """A first step (Controller.warm_up) slower than the threshold (a cold numba cache) is announced on the
    progress stream, with the cache folder; a fast one says nothing."""
    import io
    import time as _time

    from wbcvfi import numba_cache_dir
    from wbcvfi.runner.loop import _compile_notice

    slow, fast = io.StringIO(), io.StringIO()
    with _compile_notice(slow, after=0.1):
        _time.sleep(0.4)
    with _compile_notice(fast, after=0.3):
        pass
    _time.sleep(0.4)  # past the fast one's threshold: its timer was cancelled
    assert "compiling the control kernels" in slow.getvalue() and str(numba_cache_dir()) in slow.getvalue()
    assert fast.getvalue() == ""
