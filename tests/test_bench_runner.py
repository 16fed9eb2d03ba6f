"""``wbcvfi bench runner`` smoke run: JSON contract, the engine's commands equal the numpy oracle's on the
run's states (no timing is asserted: speed is measured by the benchmark, not by tests)."""

from __future__ import annotations

import json

from wbcvfi.cli import main


def test_bench_runner_writes_json_and_matches_the_oracle(tmp_path):
    out = tmp_path / "runner.json"
    rc = main(["bench", "runner", "--experiments", "cup_on_table_velocity", "sovfi_dynamic_obstacle",
               "--duration", "0.1", "--stride", "5", "--out", str(out)])
    assert rc in (0, None)
    data = json.loads(out.read_text())
    cup = data["experiments"]["cup_on_table_velocity"]
    assert set(cup["cases"]) == {"qp", "cqp"} and cup["target_us"] == 100.0
    for exp in data["experiments"].values():
        for case in exp["cases"].values():
            assert set(case["step_time_us"]) == {"median", "p90", "p99", "max"}
            assert case["oracle_samples"] >= 2
            assert case["max_rel_du_vs_oracle"] < 1e-5
    assert data["experiments"]["sovfi_dynamic_obstacle"]["worst_case"] in ("no_vfi", "static_assumption", "sovfi")
    for when in ("before", "after"):  # the machine's yardstick around the run (wbcvfi.benchmarks.reference)
        ref = data["machine"][when]["reference_us"]
        assert set(ref) == {"python", "numpy", "numba", "pinocchio", "coal", "total"} and ref["total"] > 0


def test_bench_runner_rejects_bad_options(capsys):
    assert main(["bench", "runner", "--duration", "nan"]) == 2
    assert "--duration must be a finite number > 0" in capsys.readouterr().err
    assert main(["bench", "runner", "--experiments", "no_such_experiment"]) == 2
    assert "no_such_experiment" in capsys.readouterr().err


def test_bench_scenes_writes_json_and_matches_the_oracle(tmp_path):
    out = tmp_path / "scenes.json"
    assert main(["bench", "scenes", "--steps", "12", "--warmup", "2", "--stride", "4", "--out", str(out)]) in (0, None)
    data = json.loads(out.read_text())
    assert set(data["scenes"]) == {"talos_upper_body_coal48", "talos_feet_hand_com"}
    assert data["scenes"]["talos_feet_hand_com"]["nv"] == 34
    for s in data["scenes"].values():
        assert s["max_rel_du_vs_oracle"] < 1e-5 and set(s["step_time_us"]) == {"median", "p90", "p99", "max"}
