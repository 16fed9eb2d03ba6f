"""``wbcvfi check``: validation and the initial-state report, checked against Pinocchio, the obstacle's
closed-form motion, finite differences in time and coal; nothing is run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from wbcvfi.cli import main
from wbcvfi.robots import load_robot
from wbcvfi.runner.check import check_experiment, format_report, problems

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"
SOVFI = EXPERIMENTS / "sovfi_dynamic_obstacle.yaml"


def _tool0_at_q0() -> np.ndarray:
    ur5 = load_robot("ur5")
    data = ur5.model.createData()
    pin.framesForwardKinematics(ur5.model, data, ur5.q0)
    return data.oMf[ur5.model.getFrameId("tool0")].translation.copy()


def _ball(t: float, m: dict) -> np.ndarray:
    """§4.1: p_s(t) = p_s(0) - (b sin^2(w t) + a t) axis, from the YAML's numbers."""
    axis = np.asarray(m["axis"], float) / np.linalg.norm(m["axis"])
    return np.asarray(m["start"], float) - (m["b"] * np.sin(m["omega"] * t) ** 2 + m["a"] * t) * axis


@pytest.fixture(scope="module")
def sovfi() -> dict:
    return check_experiment(SOVFI)


def _row(case: dict, name: str) -> dict:
    return next(r for r in case["rows"] if r["row"] == name)


def test_rows_per_case_follow_the_cases_constraints(sovfi) -> None:
    spec = yaml.safe_load(SOVFI.read_text())
    assert list(sovfi["cases"]) == list(spec["cases"])
    n_pairs = len(spec["constraints"]["arm_ball"]["environment_pairs"])
    for name, case in sovfi["cases"].items():
        groups = {r["constraint"] for r in case["rows"]}
        assert groups == set(spec["constraints"])  # every constraint is monitored in every case
        assert {(r["constraint"], r["type"]) for r in case["rows"]} == {
            (n, c["type"]) for n, c in spec["constraints"].items()}  # the types as written in the file
        assert sum(r["constraint"] == "arm_ball" for r in case["rows"]) == n_pairs
        enforced = {r["constraint"] for r in case["rows"] if r["enforced"]}
        assert enforced == (set() if spec["cases"][name].get("constraints") == "none" else set(spec["constraints"]))
    assert sovfi["cases"]["static_assumption"]["overrides"] == {
        "constraints.ee_ball.use_residual": False, "constraints.arm_ball.use_residual": False}
    assert sovfi["cases"]["sovfi"]["overrides"] == {}
    assert sovfi["config"]["controller"]["kp"] == spec["controller"]["kp"]  # the resolved config
    assert sovfi["config"]["controller"]["vfi_eta_d"] is not None  # with the schema's defaults filled in


def test_initial_distance_and_lemma_terms_match_pinocchio_and_the_ball_motion(sovfi) -> None:
    spec = yaml.safe_load(SOVFI.read_text())
    motion, d_safe = spec["obstacles"]["ball"]["motion"], spec["constraints"]["ee_ball"]["d_safe"]
    p = _tool0_at_q0()
    d = np.linalg.norm(p - _ball(0.0, motion))
    row = _row(sovfi["cases"]["sovfi"], "ee_ball")
    assert row["value"] == pytest.approx(d, rel=1e-12) and row["bound"] == d_safe and row["violation"] == 0.0
    lem = row["lemma_4_1"]
    # squared point-point distance: d_tilde = d^2 - d_safe^2; at rest only the ball moves: central FD in time
    h = 1e-5
    sq = lambda t: float(np.sum((p - _ball(t, motion)) ** 2))  # noqa: E731
    assert lem["d_tilde0"] == pytest.approx(d**2 - d_safe**2, rel=1e-12)
    assert lem["d_tilde_dot0"] == pytest.approx((sq(h) - sq(-h)) / (2 * h), rel=1e-7)
    assert lem["eta_d_min"] == pytest.approx(2 * abs(lem["d_tilde_dot0"]) / lem["d_tilde0"], rel=1e-12)
    assert lem["ok"] == (lem["eta_d"] > lem["eta_d_min"]) and lem["eta_d"] == 8.0 and lem["eta_p"] == 4.0
    static = _row(sovfi["cases"]["static_assumption"], "ee_ball")["lemma_4_1"]
    assert static["d_tilde_dot0"] == 0.0  # obstacle assumed static: the residual is dropped, the robot is at rest
    assert _row(sovfi["cases"]["no_vfi"], "ee_ball")["lemma_4_1"] is None  # not enforced: no VFI row
    assert sovfi["cases"]["sovfi"]["collisions_at_q0"] == [] and problems(sovfi) == []


def test_text_report_prints_the_resolved_config_and_every_row(sovfi, capsys) -> None:
    text = format_report(sovfi)
    block = text.split("cases' overrides below):\n\n", 1)[1].split("\n\ncase ", 1)[0]
    assert yaml.safe_load(block) == sovfi["config"]  # the printed YAML is the resolved configuration
    full = format_report(sovfi, max_rows=10**9)
    for case in sovfi["cases"].values():
        for r in case["rows"]:
            assert r["row"] in full
    # the 17 self-collision rows are one line naming the row closest to its bound
    rows = [r for r in sovfi["cases"]["sovfi"]["rows"] if r["constraint"] == "self_collision"]
    closest = min(rows, key=lambda r: r["value"] - r["bound"])
    assert len(rows) > 12 and f"self_collision ({len(rows)} rows; closest {closest['row']})" in text
    assert main(["check", str(SOVFI), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["cases"].keys() == sovfi["cases"].keys()


def _variant(tmp_path: Path, edit) -> Path:
    spec = yaml.safe_load(SOVFI.read_text())
    edit(spec)
    path = tmp_path / "exp.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def test_violations_lemma_failures_and_collisions_at_the_start(tmp_path, capsys) -> None:
    p = _tool0_at_q0()

    def edit(spec: dict) -> None:
        spec["constraints"]["ee_ball"]["d_safe"] = 0.9  # the ball starts 0.68 m away: inside the safe sphere
        spec["constraints"]["ee_ball"]["eta_d"] = 3.0  # eta_d^2 - 4 eta_p = -7 < 0: Lemma 4.1 gains fail
        spec["obstacles"]["ball"]["motion"]["start"] = [float(p[0]), float(p[1]), float(p[2]) + 0.1]

    path = _variant(tmp_path, edit)
    rep = check_experiment(path, cases=["sovfi"])
    assert list(rep["cases"]) == ["sovfi"]
    row = _row(rep["cases"]["sovfi"], "ee_ball")
    assert row["value"] == pytest.approx(0.1, abs=1e-12)  # the ball 0.1 m above the tool
    assert row["violation"] == pytest.approx(0.9 - 0.1, abs=1e-12)
    lem = row["lemma_4_1"]
    assert not lem["ok"] and not lem["exact_ok"] and "eta_d^2 - 4 eta_p = -7" in lem["reason"]
    hits = rep["cases"]["sovfi"]["collisions_at_q0"]
    assert any("ball" in pair for pair in hits)  # a 0.15 m sphere 0.1 m from the tool overlaps the wrist
    assert main(["check", str(path), "--case", "sovfi", "--no-config"]) == 0  # a report, not an error
    out = capsys.readouterr().out
    assert "VIOLATED by 0.8 m" in out and "FAILS" in out and "problem(s) at the start" in out
    assert main(["check", str(path), "--case", "sovfi", "--strict"]) == 1
    assert main(["check", str(path), "--case", "no_vfi", "--strict"]) == 1  # the collision at q0


@pytest.mark.parametrize("edit, needle", [
    (lambda s: s["constraints"]["ee_ball"]["robot"].update(frame="tool00"), "constraints.ee_ball"),
    (lambda s: s["constraints"]["ee_ball"]["robot"].update(frame="tool00"), "did you mean 'tool0'"),
    (lambda s: s["constraints"]["ee_ball"].update(d_saf=0.2), "d_saf"),
    (lambda s: s["cases"]["sovfi"].update(constraints=["ee_bal"]), "ee_bal"),
    (lambda s: s.update(robot="ur55"), "ur55"),
])
def test_bad_input_exits_2_naming_the_key(tmp_path, capsys, edit, needle) -> None:
    assert main(["check", str(_variant(tmp_path, edit))]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_missing_file_and_unknown_case_exit_2(tmp_path, capsys) -> None:
    assert main(["check", str(tmp_path / "nope.yaml")]) == 2
    assert "not found" in capsys.readouterr().err
    assert main(["check", str(SOVFI), "--case", "sovfii"]) == 2
    assert "valid choices" in capsys.readouterr().err


def test_phases_enforce_rows_per_phase_and_only_the_first_counts_at_the_start() -> None:
    path = EXPERIMENTS / "multicontact_table.yaml"
    spec = yaml.safe_load(path.read_text())
    rep = check_experiment(path, cases=["strategy"])
    case = rep["cases"]["strategy"]
    assert [p["name"] for p in case["phases"]] == spec["cases"]["strategy"]["phases"]
    first = spec["phases"][spec["cases"]["strategy"]["phases"][0]]
    region = _row(case, "region_1")
    assert "region_1" not in first["constraints"] and not region["enforced_at_start"] and region["enforced"]
    assert "contact" in region["enforced_in"]
    # the left-hand target point starts outside region_1 (x >= 0.35): the violation is reported, not a problem
    ur = load_robot("talos")
    data = ur.model.createData()
    q0 = np.asarray(case["q0"])
    pin.framesForwardKinematics(ur.model, data, q0)
    pose = data.oMf[ur.model.getFrameId("gripper_left_base_link")]
    offset = spec["constraints"]["region_1"]["robot"]["offset"]
    x = (pose.translation + pose.rotation @ np.asarray(offset, float))[0]
    assert region["value"] == pytest.approx(x - 0.35, abs=1e-12)
    assert region["violation"] == pytest.approx(max(0.0, 0.35 - x), abs=1e-12)
    assert not any("region_1" in p for p in problems(rep))
