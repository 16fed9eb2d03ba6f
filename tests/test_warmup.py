"""``wbcvfi compile`` (:mod:`wbcvfi.warmup`): bad input is refused before anything runs; a run compiles every
phase of every case and writes nothing but numba's cache."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

from wbcvfi.cli import main
from wbcvfi.warmup import _short_cases, compile_kernels, shipped_experiments

ROOT = Path(__file__).resolve().parents[1]


def test_the_shipped_experiments_are_found() -> None:
    names = {p.stem for p in shipped_experiments()}
    assert names == {p.stem for p in (ROOT / "experiments").glob("*.yaml")} and "sovfi_dynamic_obstacle" in names


@pytest.mark.parametrize("argv, words", [
    (["compile", "missing.yaml"], ["missing.yaml"]),
    (["compile", "--jobs", "0"], ["jobs", ">= 1"]),
    (["compile", "--steps", "0"], ["steps", ">= 1"]),
    (["compile", "bad.yaml"], ["bad.yaml", "controller.kp"]),
])
def test_bad_input_exits_2_names_it_and_runs_nothing(argv, words, tmp_path, monkeypatch, capsys) -> None:
    cfg = yaml.safe_load((ROOT / "experiments" / "sovfi_dynamic_obstacle.yaml").read_text())
    cfg["controller"]["kp"] = "fast"  # not a number
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(cfg))
    monkeypatch.chdir(tmp_path)
    ran = []
    monkeypatch.setattr("wbcvfi.runner.loop.run_case", lambda *a, **k: ran.append(a))
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err
    assert "Traceback" not in err and not ran
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"]  # nothing written


def test_every_phase_runs_its_steps() -> None:
    path = ROOT / "experiments" / "multicontact_table.yaml"
    cases = _short_cases(path, 3)
    strategy = cases["strategy"]
    assert len(strategy["phases"]) >= 5
    for p in strategy["phases"].values():  # each phase runs 3 steps, none ends early on its error or a stall
        assert p["max_duration"] == pytest.approx(3 * strategy["time"]["dt"])
        assert p.get("stall") is None
    from wbcvfi.runner.loop import run_case

    order = yaml.safe_load(path.read_text())["cases"]["strategy"]["phases"]  # (the file's list, read directly)
    assert strategy["phase_order"] == order and len(order) == 7
    res = run_case(copy.deepcopy(strategy), progress=None)
    assert res.metrics["steps"] == 3 * len(order)  # Fig. 4.13's state machine goes through all seven


def test_compile_runs_the_cases_and_writes_nothing_else(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    path = ROOT / "experiments" / "cup_on_table_velocity.yaml"
    seconds = compile_kernels([path], steps=1, stream=None)
    assert list(seconds) == [str(path)] and seconds[str(path)] > 0
    assert main(["compile", str(path), "--steps", "1"]) == 0
    out = capsys.readouterr().out
    assert "cup_on_table_velocity.yaml: 2 case(s)" in out and "compiled the kernels of 1 experiment file(s)" in out
    assert list(tmp_path.iterdir()) == []
