"""Bad input (issue 9 §5), one row per input: each runs the real CLI in-process and must give exit code 2,
one clear error line naming the key path (and the valid choices where there is a finite set), no
traceback, nothing run and nothing written (the working directory is the test's tmp folder).

Ctrl-C (exit 130) is the last test: it needs a real SIGINT to a running ``wbcvfi run``.
"""

from __future__ import annotations

import copy
import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
import yaml

from sigint import default_sigint
from wbcvfi.cli import main

ROOT = Path(__file__).resolve().parents[1]
SOVFI = yaml.safe_load((ROOT / "experiments" / "sovfi_dynamic_obstacle.yaml").read_text())
CUP = yaml.safe_load((ROOT / "experiments" / "cup_on_table_velocity.yaml").read_text())
TABLE = yaml.safe_load((ROOT / "experiments" / "multicontact_table.yaml").read_text())
CDTS = yaml.safe_load((ROOT / "experiments" / "bimanual_cdts.yaml").read_text())


def _dump(cfg: dict) -> str:
    return yaml.safe_dump(cfg, sort_keys=False)


def _edit(base: dict, change: Callable[[dict], None]) -> str:
    cfg = copy.deepcopy(base)
    cfg["time"]["duration"] = min(cfg["time"]["duration"], 0.02)
    change(cfg)
    return _dump(cfg)


def _set(path: str, value: object, base: dict = SOVFI) -> str:
    """The base file with the dotted key path set to value (created where missing)."""
    def change(cfg: dict) -> None:
        keys = path.split(".")
        node = cfg
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        node[keys[-1]] = value
    return _edit(base, change)


def _without(cfg: dict, *keys: str) -> dict:
    return {k: v for k, v in cfg.items() if k not in keys}


def _dup_case() -> str:  # a second sovfi case that enforces nothing must not replace the first silently
    return _dump(_without(SOVFI, "cases")) + "cases:\n  no_vfi: {constraints: none}\n  sovfi: {}\n  sovfi: {constraints: none}\n"


def _dup_constraint() -> str:
    head = _dump(_without(SOVFI, "constraints", "cases"))
    row = json.dumps(SOVFI["constraints"]["ee_ball"])
    return head + f"constraints:\n  ee_ball: {row}\n  ee_ball: {row}\ncases:\n  sovfi: {{}}\n"


def _dup_top() -> str:
    return _dump(SOVFI) + "robot: ur5\n"


def _dup_deep() -> str:  # a flow mapping, three levels down
    return _dump(_without(SOVFI, "obstacles")) + (
        "obstacles:\n  ball:\n    motion: {type: sinusoidal_linear, start: [0.23, 0.24, 0.8], a: 0.1, a: 0.5, b: 0.2, "
        "omega: 0.6}\n")


#: UR5 pose where the 3-row position task makes H = 2 JᵀJ (damping 0) numerically singular; there quadprog's own
#: Cholesky test passes and it answered |x| ~ 2e16 rad/s (see test_quadprog_singular_H_never_answers_absurdly).
SINGULAR_Q = [0.281, -0.78, 0.635, -2.9, -2.01, 0.239]
SINGULAR = {"experiment": "singular", "robot": "ur5", "initial": {"q": SINGULAR_Q}, "time": {"dt": 0.01, "duration": 0.02},
            "controller": {"type": "velocity", "eta": 1.0, "damping": 0.0, "backend": "quadprog", "fallback": False},
            "task": {"type": "position", "frame": "tool0", "target": [0.4, 0.3, 0.3]}, "cases": {"c": {}}}


def _conflicting_planes() -> str:
    """The hand must be at x >= 0.61 m (plane_1) and at x <= 0.29 m (plane_2): the first QP is infeasible."""
    cfg = copy.deepcopy(CUP)
    cfg["time"]["duration"] = 0.02
    cfg["controller"].pop("relax", None)
    cfg["constraints"] = {
        "plane_1": {"type": "point_plane", "robot": {"frame": "gripper_left_base_link"},
                    "plane": {"point": [0.6, 0, 0], "normal": [1, 0, 0]}, "d_safe": 0.01},
        "plane_2": {"type": "point_plane", "robot": {"frame": "gripper_left_base_link"},
                    "plane": {"point": [0.3, 0, 0], "normal": [-1, 0, 0]}, "d_safe": 0.01}}
    cfg["cases"] = {"cqp": {}}
    return _dump(cfg)


def _yaml_rows() -> list[tuple[str, str, list[str]]]:
    """(id, YAML text, substrings the error must contain)."""
    nan, inf = float("nan"), float("inf")
    return [
        ("duplicate case", _dup_case(), ["cases.sovfi", "duplicate key", "line"]),
        ("duplicate constraint", _dup_constraint(), ["constraints.ee_ball", "duplicate key", "line"]),
        ("duplicate top-level key", _dup_top(), ["robot", "duplicate key", "line"]),
        ("duplicate nested key", _dup_deep(), ["obstacles.ball.motion.a", "duplicate key"]),
        ("dt nan", _set("time.dt", nan), ["time.dt", "finite"]),
        ("dt inf", _set("time.dt", inf), ["time.dt", "finite"]),
        ("duration nan", _set("time.duration", nan), ["time.duration", "finite"]),
        ("duration inf", _set("time.duration", inf), ["time.duration", "finite"]),
        ("max_duration nan", _set("phases.contact.max_duration", nan, TABLE), ["phases.contact.max_duration", "finite"]),
        ("max_duration inf", _set("phases.contact.max_duration", inf, TABLE), ["phases.contact.max_duration", "finite"]),
        ("set time.dt nan", _set("cases.sovfi.set", {"time.dt": nan}), ["case sovfi", "time.dt", "finite"]),
        ("relax.weight nan", _set("controller.relax.weight", nan), ["controller.relax.weight", "finite"]),
        ("kp nan", _set("controller.kp", nan), ["controller.kp", "finite"]),
        ("kd inf", _set("controller.kd", inf), ["controller.kd", "finite"]),
        ("damping nan", _set("controller.damping", nan), ["controller.damping", "finite"]),
        ("acceleration_limit nan", _set("controller.acceleration_limit", nan), ["controller.acceleration_limit", "finite"]),
        ("omega nan", _set("obstacles.ball.motion.omega", nan), ["obstacles.ball.motion.omega", "finite"]),
        ("a inf", _set("obstacles.ball.motion.a", inf), ["obstacles.ball.motion.a", "finite"]),
        ("start nan", _set("obstacles.ball.motion.start", [0.2, nan, 0.8]), ["obstacles.ball.motion.start", "finite"]),
        ("target inf", _set("task.target", [0.4, 0.3, inf]), ["task.target", "finite"]),
        ("phi_safe nan", _set("constraints.tilt.phi_safe", nan, CUP), ["constraints.tilt.phi_safe", "finite"]),
        ("radius inf", _set("obstacles.ball.shape.radius", inf), ["obstacles.ball.shape.radius", "finite"]),
        ("influence nan", _set("constraints.ee_ball.influence", nan), ["constraints.ee_ball.influence", "finite"]),
        ("vfi_eta_p inf", _set("controller.vfi_eta_p", inf), ["controller.vfi_eta_p", "finite"]),
        ("dt > duration", _set("time", {"dt": 0.5, "duration": 0.1}), ["time", "no step"]),
        ("1e13 steps", _set("time", {"dt": 1e-7, "duration": 1e6}), ["time", "10,000,000"]),
        ("phases: too many steps", _set("phases.contact.max_duration", 1e9, TABLE), ["phases", "10,000,000"]),
        ("non-unit motion axis", _set("obstacles.ball.motion.axis", [0, 0, 2]),
         ["obstacles.ball.motion.axis", "unit vector", "norm 2"]),
        ("non-unit plane normal", _set("constraints.plane_1.plane", {"point": [0.3, 0, 0], "normal": [2, 0, 0]}, CUP),
         ["constraints.plane_1.plane.normal", "unit vector"]),
        ("non-unit tilt reference", _set("constraints.tilt.reference", [0, 0, 0.5], CUP),
         ["constraints.tilt.reference", "unit vector"]),
        ("non-unit CDTS rotation axis", _edit(CDTS, lambda c: c["cdts"]["frames"][1]["rotation"].update(axis=[0, 0, 2])),
         ["cdts.frames.1.rotation.axis", "unit vector"]),
        ("size: target of 2", _set("task.target", [0.4, 0.3]), ["task.target", "3 numbers", "2 items"]),
        ("size: box of 2", _set("obstacles.table_top.shape.size", [0.8, 1.2], CUP), ["obstacles.table_top.shape.size", "3 numbers"]),
        ("size: box edge 0", _set("obstacles.table_top.shape.size", [0.8, 0.0, 0.05], CUP), ["obstacles.table_top.shape.size", "> 0"]),
        ("initial joint past its limit", _set("initial", {"joints": {"elbow_joint": 10.0}}),
         ["initial.joints.elbow_joint", "limits", "[-3.142, 3.142] rad"]),
        ("initial.q past a limit", _set("initial", {"q": [0.0, 0.0, 10.0, 0.0, 0.0, 0.0]}),
         ["initial.q[2]", "elbow_joint", "[-3.142, 3.142] rad"]),
        ("initial joint unknown", _set("initial", {"joints": {"elbow": 1.0}}),
         ["initial.joints", "elbow", "valid choices", "elbow_joint", "shoulder_pan_joint"]),
        ("figures.joints unknown", _set("figures", {"joints": ["wrist_9_joint"]}),
         ["figures.joints", "wrist_9_joint", "valid choices", "wrist_3_joint"]),
        ("case constraints neither all, none nor a list", _set("cases.sovfi.constraints", "al"),
         ["cases.sovfi.constraints", "invalid value 'al'", "valid choices: all, none"]),
        ("initial.q with nan", _set("initial", {"q": [0.0, nan, 0.0, 0.0, 0.0, 0.0]}), ["initial.q.1", "finite"]),
        ("robot frame a number", _set("constraints.ee_ball.robot.frame", 5), ["constraints.ee_ball.robot.frame",
                                                                              "a string or a list"]),
        ("unknown controller type", _set("controller.type", "magic"), ["controller.type", "valid choices: torque, velocity"]),
        ("quadprog with damping 0 (singular H)", _dump(SINGULAR), ["quadprog", "positive definite", "damping"]),
    ]


YAML_ROWS = _yaml_rows()


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def _expect_error(argv: list[str], must: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> str:
    """Run the CLI in tmp_path; exit 2, the substrings in stderr, no traceback, no progress, nothing written."""
    before = _files(tmp_path)
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and " step " not in err, err  # no traceback, nothing simulated
    for text in must:
        assert text in err, f"{text!r} not in {err!r}"
    assert _files(tmp_path) == before, "something was written"
    return err


@pytest.fixture()
def in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(tmp_path)  # default output folders (runs/...) would land here
    return tmp_path


@pytest.mark.parametrize("text,must", [r[1:] for r in YAML_ROWS], ids=[r[0] for r in YAML_ROWS])
def test_bad_experiment_file(text: str, must: list[str], in_tmp: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (in_tmp / "exp.yaml").write_text(text)
    err = _expect_error(["run", "exp.yaml"], ["exp.yaml", *must], in_tmp, capsys)
    assert err.startswith("wbcvfi: error: ")


def _binary(d: Path) -> list[str]:
    (d / "exp.yaml").write_bytes(bytes(range(256)) * 4)
    return ["run", "exp.yaml"]


def _corrupt_run(d: Path, metrics: str) -> list[str]:
    run = d / "run"
    run.mkdir()
    np.savez(run / "timeseries.npz", **{"c/t": np.zeros(3), "c/q": np.zeros((3, 6))})
    (run / "metrics.json").write_text(metrics)
    return ["view", "run"]


def _short_exp(d: Path) -> None:
    (d / "exp.yaml").write_text(_set("time.duration", 0.02))


def _out_onto_file(d: Path) -> list[str]:
    _short_exp(d)
    (d / "taken").write_text("a file")
    return ["run", "exp.yaml", "--out", "taken"]


def _out_under_file(d: Path) -> list[str]:
    _short_exp(d)
    (d / "taken").write_text("a file")
    return ["run", "exp.yaml", "--out", "taken/run"]


def _out_proc(d: Path) -> list[str]:
    _short_exp(d)
    return ["run", "exp.yaml", "--out", "/proc/wbcvfi_run"]


def _out_foreign_folder(d: Path) -> list[str]:
    _short_exp(d)
    (d / "notes").mkdir()
    (d / "notes" / "thesis.tex").write_text("not a run")
    return ["run", "exp.yaml", "--out", "notes"]


CLI_ROWS: list[tuple[str, Callable[[Path], list[str]], list[str]]] = [
    ("binary YAML file", _binary, ["exp.yaml", "not a text file"]),
    ("view: corrupt metrics.json", lambda d: _corrupt_run(d, '{"experiment": "x", "cases": {'),
     ["run", "metrics.json is corrupt"]),
    ("view: incomplete run", lambda d: _corrupt_run(d, '{"experiment": "x", "robot": "ur5", "complete": false}'),
     ["run", "did not complete"]),
    ("--out onto a file", _out_onto_file, ["--out", "taken", "is a file"]),
    ("--out under a file", _out_under_file, ["--out", "taken/run", "which is a file"]),
    ("--out into /proc", _out_proc, ["--out", "/proc/wbcvfi_run", "cannot create"]),
    ("--out onto a folder that is not a run", _out_foreign_folder, ["--out", "notes", "not a wbcvfi run folder"]),
    ("info chain -o n=-1", lambda d: ["info", "chain", "-o", "n=-1"], ["chain", "-o n=-1", "positive integer"]),
    ("accuracy --samples -5", lambda d: ["accuracy", "--samples", "-5"], ["--samples", "positive integer", "-5"]),
    ("accuracy --samples 0", lambda d: ["accuracy", "--samples", "0"], ["--samples", "positive integer", "0"]),
    ("accuracy --robot talos", lambda d: ["accuracy", "--robot", "talos", "--samples", "2"],
     ["--robot talos", "root_joint", "velocity limit", "fixed-base"]),
    ("accuracy --seed -1", lambda d: ["accuracy", "--seed", "-1"], ["--seed", "integer >= 0", "-1"]),
    ("accuracy --out into /proc", lambda d: ["accuracy", "--robot", "ur5", "--samples", "2", "--out", "/proc/wbcvfi_acc"],
     ["No such file or directory", "/proc/wbcvfi_acc"]),
    ("view --speed 0", lambda d: ["view", "run", "--speed", "0"], ["--speed", "number > 0"]),
    ("empty experiment file", lambda d: (d / "exp.yaml").write_text("") or ["run", "exp.yaml"],
     ["exp.yaml", "<top>", "expected a mapping"]),
    ("experiment path is a folder", lambda d: (d / "exp").mkdir() or ["run", "exp"], ["exp", "a directory"]),
]


@pytest.mark.parametrize("make,must", [r[1:] for r in CLI_ROWS], ids=[r[0] for r in CLI_ROWS])
def test_bad_command_line(make: Callable[[Path], list[str]], must: list[str], in_tmp: Path,
                          capsys: pytest.CaptureFixture[str]) -> None:
    argv = make(in_tmp)
    _expect_error(argv, must, in_tmp, capsys)


def test_every_error_is_one_line_for_a_single_problem(in_tmp: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A duplicate key is reported once, on one line, with both line numbers."""
    (in_tmp / "exp.yaml").write_text(_dup_case())
    err = _expect_error(["run", "exp.yaml"], [], in_tmp, capsys)
    assert len(err.strip().splitlines()) == 1
    lines = _dup_case().splitlines()
    first = lines.index("  sovfi: {}") + 1
    second = lines.index("  sovfi: {constraints: none}") + 1
    assert f"line {second}; first given on line {first}" in err


def test_ctrl_c_exits_130_with_one_line_and_writes_nothing(tmp_path: Path) -> None:
    """A real SIGINT to a running ``wbcvfi run``: exit code 130, one line, no output folder."""
    (tmp_path / "exp.yaml").write_text(_edit(SOVFI, lambda c: c["time"].update(duration=30.0)))
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-m", "wbcvfi.cli", "run", "exp.yaml", "--out", "out"], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, preexec_fn=default_sigint)
    try:
        deadline = time.monotonic() + 120.0
        seen = ""
        while "step" not in seen:  # the run is under way (the first progress line)
            assert time.monotonic() < deadline and p.poll() is None, seen
            ready, _, _ = select.select([p.stderr], [], [], 1.0)
            if ready:
                seen += p.stderr.readline()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(timeout=10)
    assert p.returncode == 130, err
    progress = ("step", "compiling the control kernels")  # progress lines (the second: a cold numba cache)
    lines = [line for line in err.splitlines() if line.strip() and not any(p in line for p in progress)]
    assert lines == ["wbcvfi: interrupted (Ctrl-C)"], err
    assert "Traceback" not in err
    assert sorted(os.listdir(tmp_path)) == ["exp.yaml"]  # no output folder, no partial one


def _singular_qp() -> "tuple[np.ndarray, np.ndarray]":
    import pinocchio as pin

    from wbcvfi.robots import load_robot

    ur5 = load_robot("ur5")
    data = ur5.model.createData()
    fid = ur5.model.getFrameId("tool0")
    q = np.array(SINGULAR_Q)
    J = pin.computeFrameJacobian(ur5.model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
    pin.framesForwardKinematics(ur5.model, data, q)
    e = data.oMf[fid].translation - np.array([0.4, 0.3, 0.3])
    return 2.0 * J.T @ J, 2.0 * J.T @ e


def test_quadprog_singular_H_never_answers_absurdly() -> None:
    """quadprog itself answers this rank-3 H with |x| > 1e10; QPSolver refuses it, and its fallback answers."""
    import quadprog

    from wbcvfi.control.qp import QPProblem, QPSolver
    from wbcvfi.errors import QPError

    H, g = _singular_qp()
    assert np.abs(quadprog.solve_qp(H, -g)[0]).max() > 1e10  # the raw library's absurd answer
    with pytest.raises(QPError, match="positive definite.*damping"):
        QPSolver(6, backend="quadprog").solve(QPProblem(H=H, g=g))
    res = QPSolver(6, backend="quadprog", fallback="proxqp").solve(QPProblem(H=H, g=g))
    assert res.backend.startswith("proxqp (fallback after quadprog")
    assert np.abs(H @ res.x + g).max() < 1e-8 and np.abs(res.x).max() < 10.0  # stationary and bounded
    damped = QPSolver(6, backend="quadprog").solve(QPProblem(H=H + 2e-4 * np.eye(6), g=g))  # damping 0.01
    np.testing.assert_allclose(damped.x, np.linalg.solve(H + 2e-4 * np.eye(6), -g), atol=1e-9)


@pytest.mark.parametrize("backend", ["proxqp", "quadprog"])
def test_relaxation_with_an_equality(backend: str) -> None:
    """x1 = 1 (equality) against the row x1 <= 0.5: the row is relaxed by 0.5 (closed form), x = (1, 0)."""
    from wbcvfi.control.qp import QPProblem, QPSolver
    from wbcvfi.control.slack import SlackOptions

    p = QPProblem(H=np.eye(2), g=np.zeros(2), A=np.array([[1.0, 0.0]]), b=np.array([1.0]),
                  C=np.array([[1.0, 0.0]]), u=np.array([0.5]), names=["q1_max"])
    res = QPSolver(2, backend=backend, relax=SlackOptions()).solve(p)
    np.testing.assert_allclose(res.x, [1.0, 0.0], atol=1e-8)
    assert list(res.relaxed) == ["q1_max"] and res.relaxed["q1_max"] == pytest.approx(0.5, abs=1e-8)


def test_anchors_merge_keys_and_yaml_1_2_floats_are_not_errors() -> None:
    """A key that overrides a merged one (<<: *anchor) is not a duplicate; 1e6 and 1.0e6 are numbers."""
    from wbcvfi.runner.yaml_loader import parse_yaml

    data = parse_yaml("base: &b {a: 1, b: 2}\nx:\n  <<: *b\n  a: 3\ny: [1e6, 1.0e6, -2E+2, .5e1]\n")
    assert data["x"] == {"a": 3, "b": 2} and data["y"] == [1e6, 1e6, -200.0, 5.0]


def test_infeasible_rows_are_named_and_the_robot_brakes(tmp_path, capsys):
    """Rows that cannot all hold (plane_1 wants x >= 0.61 m, plane_2 x <= 0.29 m) are not an error on the
    engine: each such step gives the task up and brakes (safety first), and the rows are named in the metrics
    (relaxed_steps), not given as row indices."""
    import json

    path = tmp_path / "conflict.yaml"
    path.write_text(_conflicting_planes())
    out = tmp_path / "run"
    assert main(["run", str(path), "--out", str(out), "--no-figures", "--no-replay"]) == 0
    m = json.loads((out / "metrics.json").read_text())["cases"]["cqp"]
    assert m["safety_braking_steps"] == m["steps"] == 2
    assert {"plane_1", "plane_2"} & set(m["relaxed_steps"])
