"""Run folders that cannot mislead (issue 9 §4): written atomically, "complete": true, no stale files from an
earlier run, an interrupted or killed run leaves the earlier run as it was, and violations present at t = 0
are reported apart from those the run caused (checked against Pinocchio's placement of the tool)."""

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

import numpy as np
import pinocchio as pin
import pytest
import yaml

from wbcvfi.cli import main
from wbcvfi.errors import WbcvfiError
from wbcvfi.robots import load_robot
from wbcvfi.runner import run_experiment
from wbcvfi.runner.outputs import OutputStaging, check_run_dir, split_violations

ROOT = Path(__file__).resolve().parents[1]
SOVFI = yaml.safe_load((ROOT / "experiments" / "sovfi_dynamic_obstacle.yaml").read_text())


def _exp(d: Path, duration: float = 0.02, **constraint: float) -> Path:
    cfg = copy.deepcopy(SOVFI)
    cfg["time"]["duration"] = duration
    cfg["constraints"]["ee_ball"].update(constraint)
    p = d / "exp.yaml"
    p.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return p


def _snapshot(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


def test_run_folder_is_complete_and_lists_what_it_holds(tmp_path):
    metrics = run_experiment(_exp(tmp_path), out=tmp_path / "run", progress=None)
    written = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert written == json.loads(json.dumps(metrics))
    assert written["complete"] is True
    assert written["files"] == sorted(os.listdir(tmp_path / "run"))
    assert {"metrics.json", "timeseries.npz", "summary.md", "replay.html", "distances.png"} <= set(written["files"])
    assert sorted(os.listdir(tmp_path)) == ["exp.yaml", "run"]  # no partial or old folder left beside it
    assert check_run_dir(tmp_path / "run")["complete"] is True


def test_rerun_without_figures_and_replay_leaves_no_stale_files(tmp_path, capsys):
    exp = _exp(tmp_path)
    out = tmp_path / "run"
    assert main(["run", str(exp), "--out", str(out)]) == 0
    assert (out / "replay.html").is_file() and list(out.glob("*.png"))
    capsys.readouterr()
    assert main(["run", str(exp), "--out", str(out), "--no-figures", "--no-replay"]) == 0
    stdout = capsys.readouterr().out
    assert sorted(os.listdir(out)) == ["metrics.json", "summary.md", "timeseries.npz"]
    assert json.loads((out / "metrics.json").read_text())["files"] == ["metrics.json", "summary.md", "timeseries.npz"]
    listed = next(line for line in stdout.splitlines() if line.startswith("outputs in"))
    assert listed.endswith("(metrics.json, summary.md, timeseries.npz)"), listed
    assert sorted(os.listdir(tmp_path)) == ["exp.yaml", "run"]


class _InterruptAfterFirstCase:
    """A progress stream that raises KeyboardInterrupt (as Ctrl-C does) when the first case reports done."""

    def write(self, text: str) -> None:
        if "done" in text:
            raise KeyboardInterrupt

    def flush(self) -> None:
        pass


def test_interrupted_rerun_keeps_the_earlier_run_untouched(tmp_path):
    exp = _exp(tmp_path)
    out = tmp_path / "run"
    run_experiment(exp, out=out, replay=False, progress=None)  # with figures: they must not be mixed or lost
    before = _snapshot(out)
    assert any(name.endswith(".png") for name in before)
    with pytest.raises(KeyboardInterrupt):
        run_experiment(exp, out=out, figures=False, replay=False, progress=_InterruptAfterFirstCase())
    assert _snapshot(out) == before  # neither mixed nor removed
    assert sorted(os.listdir(tmp_path)) == ["exp.yaml", "run"]


def test_interrupted_first_run_writes_nothing(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        run_experiment(_exp(tmp_path), out=tmp_path / "a" / "b" / "run", progress=_InterruptAfterFirstCase())
    assert sorted(os.listdir(tmp_path)) == ["exp.yaml"]


def test_staging_discards_a_partial_write_and_the_folders_it_made(tmp_path):
    old = tmp_path / "old"
    old.mkdir()
    (old / "metrics.json").write_text('{"complete": true}')
    with pytest.raises(RuntimeError):
        with OutputStaging(old) as staging:
            (staging.path / "metrics.json").write_text('{"complete": false}')
            raise RuntimeError("failed while writing")
    assert _snapshot(old) == {"metrics.json": b'{"complete": true}'}
    with pytest.raises(RuntimeError):
        with OutputStaging(tmp_path / "new" / "deeper" / "run") as staging:
            assert staging.path.parent == tmp_path / "new" / "deeper"
            raise RuntimeError("failed")
    assert sorted(os.listdir(tmp_path)) == ["old"]
    with OutputStaging(old) as staging:  # a commit replaces the old run as a whole
        (staging.path / "timeseries.npz").write_bytes(b"new")
        staging.commit()
    assert _snapshot(old) == {"timeseries.npz": b"new"}
    assert sorted(os.listdir(tmp_path)) == ["old"]
    with pytest.raises(WbcvfiError, match="did not complete"):
        (old / "metrics.json").write_text('{"complete": false}')
        np.savez(old / "timeseries.npz", t=np.zeros(1))
        check_run_dir(old)


def test_kill_during_a_rerun_leaves_the_earlier_run(tmp_path):
    """SIGKILL (no cleanup possible) while a rerun simulates: the earlier run is intact and the only
    complete-looking folder."""
    out = tmp_path / "run"
    run_experiment(_exp(tmp_path), out=out, figures=False, replay=False, progress=None)
    before = _snapshot(out)
    _exp(tmp_path, duration=30.0)
    p = subprocess.Popen([sys.executable, "-m", "wbcvfi.cli", "run", "exp.yaml", "--out", "run"], cwd=tmp_path,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                         env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        deadline, seen = time.monotonic() + 120.0, ""
        while "step" not in seen:
            assert time.monotonic() < deadline and p.poll() is None, seen
            if select.select([p.stderr], [], [], 1.0)[0]:
                seen += p.stderr.readline()
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(timeout=10)
    assert _snapshot(out) == before
    assert sorted(os.listdir(tmp_path)) == ["exp.yaml", "run"]


def test_split_violations_closed_form():
    """Inherited violation 0.5 at t = 0: growth to 0.6 is caused (0.1); after clearing, 0.3 counts whole."""
    sig = {"viol:a": np.array([0.5, 0.6, 0.2, 0.0, 0.3]), "viol:b": np.array([0.5, 0.4, 0.1, 0.05, 0.0]),
           "viol:c": np.array([0.0, 0.0, 0.02, 0.0, 0.0])}
    sig.update({"von:a": np.array([0.0, 0.6, 0.2, 0.0, 0.0]), "von:b": sig["viol:b"], "von:c": sig["viol:c"]})
    s = split_violations(sig, ["a", "b", "c"])
    assert s["initial"] == {"a": 0.5, "b": 0.5, "c": 0.0}
    assert s["caused"] == pytest.approx({"a": 0.3, "b": 0.0, "c": 0.02}, abs=1e-15)
    enforced = split_violations(sig, ["a"], key="von")  # only while enforced: 0.6 - 0.5, the 0.3 was not enforced
    assert enforced["caused"]["a"] == pytest.approx(0.1, abs=1e-15)


def test_violation_at_t0_is_reported_apart(tmp_path, capsys):
    """d_safe 1.5 m puts the tool inside the ball's safe sphere from the start: that violation is the initial
    state's; initial_violation is d_safe minus the distance Pinocchio gives at q0."""
    exp = _exp(tmp_path, d_safe=1.5)
    assert main(["run", str(exp), "--out", str(tmp_path / "run"), "--no-figures", "--no-replay", "--case", "no_vfi"]) == 0
    stdout = capsys.readouterr().out
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())["cases"]["no_vfi"]
    ur5 = load_robot("ur5")
    data = ur5.model.createData()
    pin.framesForwardKinematics(ur5.model, data, ur5.q0)
    d0 = np.linalg.norm(data.oMf[ur5.model.getFrameId("tool0")].translation - np.array(SOVFI["obstacles"]["ball"]["motion"]["start"]))
    assert d0 < 1.5
    assert m["initial_violation"]["ee_ball"] == pytest.approx(1.5 - d0, abs=1e-9)
    assert 0.0 <= m["caused_violation"]["ee_ball"] <= m["max_violation"]["ee_ball"]
    assert m["max_violation"]["ee_ball"] >= m["initial_violation"]["ee_ball"]
    assert m["initial_violation"]["coal:forearm_link_0|ball"] == 0.0
    summary = (tmp_path / "run" / "summary.md").read_text()
    row = next(line for line in summary.splitlines() if line.startswith("| ee_ball |"))
    assert f"(t = 0: {1.5 - d0:.3g})" in row
    assert "not the controller" in summary
    assert f"violated at t = 0 (initial state): ee_ball: {1.5 - d0:.3g}" in stdout


def test_leftovers_of_killed_runs_are_removed_once_stale(tmp_path):
    """A run killed while writing leaves a hidden .NAME.partial-* folder; the next committed run of NAME removes
    it once older than STALE_AFTER_S (a younger one may belong to a run still writing) and never touches others."""
    from wbcvfi.runner.outputs import STALE_AFTER_S

    old_partial, young_partial, other = tmp_path / ".run.partial-old", tmp_path / ".run.partial-young", tmp_path / ".x.partial-1"
    for d in (old_partial, young_partial, other):
        d.mkdir()
        (d / "metrics.json").write_text('{"complete": false}')
    past = time.time() - STALE_AFTER_S - 60.0
    os.utime(old_partial, (past, past))
    os.utime(other, (past, past))
    with OutputStaging(tmp_path / "run") as staging:
        (staging.path / "metrics.json").write_text('{"complete": true}')
        staging.commit()
    assert sorted(os.listdir(tmp_path)) == [".run.partial-young", ".x.partial-1", "run"]
