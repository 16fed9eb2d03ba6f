"""Dynamics reports (accuracy, validate-sim, cost), the cost model of Tables 5.2-5.4, the CMC,
and the dynamics benchmark, on small settings."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from wbcvfi.dynamics.cost import dqgp_cost, link_costs, table_5_2, table_5_3, table_5_4
from wbcvfi.reports._common import cmc
from wbcvfi.reports.accuracy import run_accuracy
from wbcvfi.reports.cost import run_cost
from wbcvfi.reports.validate_sim import run_validate_sim

ROOT = Path(__file__).resolve().parent.parent


def test_accuracy_report_small(tmp_path):
    res = run_accuracy(robot="panda", samples=40, seed=1, out=tmp_path, timing_samples=10, verbose=False)
    saved = json.loads((tmp_path / "report.json").read_text())
    assert saved["robot"] == "panda" and saved["samples"] == 40
    assert [j["name"] for j in saved["joints"]] == [f"panda_joint{k}" for k in range(1, 8)]
    for j in saved["joints"]:
        assert {"name", "mean_pct_error", "std_pct_error", "max_abs_error", "near_zero_samples"} <= set(j)
        assert j["max_abs_error"] < 1e-9
    assert set(saved["time_us"]["dqgp"]) >= {"mean", "std"} and set(saved["time_us"]["rnea"]) >= {"mean", "std"}
    assert res["max_abs_error"] < 1e-9
    for f in ("report.md", "fig6_20_error.png", "fig6_21_time.png"):
        assert (tmp_path / f).stat().st_size > 0


def test_validate_sim_report_small(tmp_path):
    # the simulator is MuJoCo now (issue 11): DQGP matches its qacc to round-off on the rigid holonomic
    # model, and the FD comparison of the thesis stays close to 1 (tests/test_validate_sim_mujoco.py has more)
    res = run_validate_sim(out=tmp_path, duration=0.3, models=("mobile_holonomic_ur5",), verbose=False)
    saved = json.loads((tmp_path / "report.json").read_text())
    r = saved["models"]["mobile_holonomic_ur5"]
    assert saved["simulator"] == "MuJoCo" and r["nv"] == 9 and not r["constrained"]
    assert set(r["cmc"]["DQGP"]["qacc"]) == {"min", "mean", "std", "max"}
    assert r["cmc"]["DQGP"]["qacc"]["min"] > 0.999999 and r["cmc"]["DQGP"]["fd"]["min"] > 0.99
    assert 0.0 < r["max_abs_qdd_difference"]["DQGP"]["qacc"] < 1e-8 * max(1.0, r["max_abs_qacc"])
    assert res["models"]["mobile_holonomic_ur5"]["samples"] == 300
    assert (tmp_path / saved["figures"]["mobile_holonomic_ur5"]).stat().st_size > 0


def test_cost_report_small(tmp_path):
    res = run_cost(out=tmp_path, sizes=(2, 4, 8), calls=5, batch=4, fit_from=2, verbose=False)
    assert [r["n"] for r in res["timings_us"]] == [2, 4, 8]
    assert all(np.isfinite(v) for v in res["growth_exponents"].values())
    assert abs(res["op_count_exponents"]["Classic Newton-Euler (Balafoutis 1994)"] - 1.0) < 0.2
    assert (tmp_path / "cost_scaling.png").stat().st_size > 0 and (tmp_path / "report.md").exists()


def test_cost_tables_match_the_legible_thesis_entries():
    for n in (1, 2, 5, 7, 12, 50):
        # Table 5.2 totals are the sums of the per-link rows (5.63)-(5.64)
        for key in ("J_xi", "J_xi_dot"):
            per_link = [link_costs(i)[key] for i in range(1, n + 1)]
            total = table_5_2(n)[key]
            assert np.isclose(total.mult, sum(c.mult for c in per_link)) and np.isclose(total.add, sum(c.add for c in per_link))
        t3 = table_5_3(n)
        assert np.isclose(t3["M_GP"].mult, 2 * n**3 + 21 * n**2 + 19 * n)
        assert np.isclose(t3["C_GP"].mult, 2 * n**3 + 39 * n**2 + 55 * n)
        assert np.isclose(t3["g_GP"].mult, 1.5 * n**2 + 36.5 * n)
        c = dqgp_cost(n)
        assert np.isclose(c.mult, 4 * n**3 + 386 * n**2 + 401 * n)  # Table 5.4
        assert np.isclose(c.add, 16 / 3 * n**3 + 326 * n**2 + 908 / 3 * n)
        t4 = table_5_4(n)
        assert t4["Classic Newton-Euler (Balafoutis 1994)"].mult == 150 * n - 48


def test_cmc_against_its_expanded_two_waveform_form():
    rng = np.random.default_rng(0)
    a = np.sin(np.linspace(0, 6, 200))
    b = a + 0.05 * rng.normal(size=200)
    F = len(a)
    y = np.concatenate([a, b])
    expected = np.sqrt(1 - (np.sum((a - b) ** 2) / (2 * F)) / (np.sum((y - y.mean()) ** 2) / (2 * F - 1)))
    assert np.isclose(cmc(a, b), expected)
    assert cmc(a, a) == 1.0
    assert cmc(a, -a) == 0.0  # less alike than their own spread: defined as 0


def test_benchmark_runs_and_writes_json(tmp_path):
    from wbcvfi.benchmarks import dynamics as mod

    res = mod.run(out=tmp_path / "b.json", calls=20, batch=64, repeats=2, report=False)
    saved = json.loads((tmp_path / "b.json").read_text())
    assert saved["dqgp_single_us"]["median"] > 0 and saved["dqgp_batched_per_sample_us"]["p90"] > 0
    assert set(saved["pinocchio_us"]) == {"rnea", "crba", "coriolis_matrix", "aba"}
    assert set(res["targets"]) == {"dqgp_single_median_us", "dqgp_batched_per_sample_median_us"}


def test_random_states_vectorised_draws_equal_the_per_sample_draws():
    """The accuracy report's vectorised sampling consumes the generator exactly like the loop."""
    from wbcvfi.reports.accuracy import _uniform_configurations, random_states
    from wbcvfi.robots import load_robot

    for name, expect in (("panda", True), ("mobile_diffdrive_ur5", None)):
        robot = load_robot(name)
        q, v, a = random_states(robot, 50, 3, 10.0)
        rng = np.random.default_rng(3)
        q_ref = np.stack([robot.random_configuration(rng) for _ in range(50)])
        vmax = np.where(np.isfinite(robot.velocity_limit) & (robot.velocity_limit > 0), robot.velocity_limit, 1.0)
        v_ref = rng.uniform(-vmax, vmax, size=(50, robot.nv))
        a_ref = rng.uniform(-10.0, 10.0, size=(50, robot.nv))
        assert np.array_equal(q, q_ref) and np.array_equal(v, v_ref) and np.array_equal(a, a_ref), name
        if expect is not None:
            assert _uniform_configurations(robot) is expect
