"""Tests of the command line (wbcvfi.cli.main)."""

from __future__ import annotations

from wbcvfi.cli import main
from wbcvfi.robots import catalogue


def test_robots_lists_catalogue_with_dof(capsys):
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    for name, entry in catalogue().items():
        line = next(line for line in out.splitlines() if line.split()[:1] == [name])
        assert line.split()[1:5] == [str(entry.nq), str(entry.nv), str(entry.n_constraints), str(entry.dof)]


def test_info_ur5_prints_joints_limits_frames_and_pairs(capsys):
    assert main(["info", "ur5"]) == 0
    out = capsys.readouterr().out
    elbow = next(line for line in out.splitlines() if line.strip().startswith("elbow_joint"))
    assert elbow.split()[1:] == ["RY", "2", "2", "-3.142", "3.142", "3.15", "150"]
    assert "tool0" in out and "shoulder_link_0" in out and "BVHModelOBBRSS" in out
    assert "Active collision pairs: 17" in out


def test_info_with_options_and_pair_listing(capsys):
    assert main(["info", "chain", "-o", "n=3", "--pairs"]) == 0
    out = capsys.readouterr().out
    assert "nq = 3, nv = 3" in out and "Active collision pairs: 1" in out
    assert "link_1_capsule  link_3_capsule" in out


def test_info_diffdrive_reports_constraint(capsys):
    assert main(["info", "mobile_diffdrive_ur5"]) == 0
    out = capsys.readouterr().out
    assert "velocity constraints = 1, DOF = 8" in out and "unbounded" in out


def test_unknown_robot_exits_2_with_names_and_no_traceback(capsys):
    assert main(["info", "r2d2"]) == 2
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err and "r2d2" in captured.err
    for name in catalogue():
        assert name in captured.err


def test_unknown_option_and_usage_errors(capsys):
    assert main(["info", "chain", "-o", "links=3"]) == 2
    assert "seed" in capsys.readouterr().err
    assert main(["info", "chain", "-o", "n"]) == 2  # not KEY=VALUE: argparse usage error
    assert main([]) == 2
    assert main(["nonsense"]) == 2
    assert main(["--help"]) == 0


def test_later_subcommands_name_bad_input(tmp_path, capsys):
    from wbcvfi.cli import main

    assert main(["bench", "nope"]) == 2
    assert "valid choices: control, dynamics, geometry, qp" in capsys.readouterr().err
    assert main(["view", str(tmp_path / "missing")]) == 2
    assert "timeseries.npz" in capsys.readouterr().err
    assert main(["run", str(tmp_path / "missing.yaml")]) == 2
    assert "not found" in capsys.readouterr().err


def test_accuracy_subcommand_writes_its_report(tmp_path, capsys):
    import json

    from wbcvfi.cli import main

    assert main(["accuracy", "--robot", "ur5", "--samples", "40", "--out", str(tmp_path)]) == 0
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["robot"] == "ur5" and rep["samples"] == 40 and len(rep["joints"]) == 6
    assert all(j["max_abs_error"] < 1e-9 for j in rep["joints"])  # DQGP vs RNEA
