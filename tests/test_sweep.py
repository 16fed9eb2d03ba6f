"""wbcvfi sweep: sweep files, a real Dask LocalCluster (2 worker processes), the results store, resume,
errors, a killed worker, the report.

Scenes run the §4.1 experiment shortened to 0.06-0.6 s (30-300 steps), so each case takes well under a second.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from wbcvfi.cli import main
from wbcvfi.errors import ConfigError
from wbcvfi.runner import run_case
from wbcvfi.sweep import load_sweep, local_cluster, run, wilson_interval
from wbcvfi.sweep.engine import preflight
from wbcvfi.sweep.store import read_rows

pytestmark = pytest.mark.xdist_group("sweep")  # one cluster, tests one after the other

ROOT = Path(__file__).resolve().parent.parent
BASE = ROOT / "experiments" / "sovfi_dynamic_obstacle.yaml"


def sweep_file(tmp: Path, name: str = "s.yaml", **over: object) -> Path:
    """A small random sweep of the §4.1 scene (0.2 s runs, cases no_vfi and sovfi)."""
    spec: dict = {
        "sweep": "test_sweep", "base": str(BASE), "cases": ["no_vfi", "sovfi"], "samples": 20, "seed": 11,
        "set": {"time.duration": 0.06},
        "vars": {"ratio": {"dist": "uniform", "low": 1.1, "high": 1.6}},
        "parameters": {
            "constraints.ee_ball.d_safe": {"dist": "uniform", "low": 0.15, "high": 0.3},
            "constraints.ee_ball.eta_p": {"dist": "log_uniform", "low": 2.0, "high": 30.0},
            "constraints.ee_ball.eta_d": {"dist": "derived", "expr": "ratio * 2 * sqrt(constraints.ee_ball.eta_p)"},
            "obstacles.ball.motion.a": {"dist": "normal", "mean": 0.5, "std": 0.3, "low": 0.0, "high": 1.0},
            "obstacles.ball.motion.axis": {"dist": "choice", "values": [[0, 0, 1], [0, 1, 0]], "weights": [3, 1]},
        },
        "report": {"tolerance": 0.001, "margin": ["ee_ball", "arm_ball"], "speed_of": "ball",
                   "gains": ["constraints.ee_ball.eta_p", "constraints.ee_ball.eta_d"]},
    }
    for k, v in over.items():
        if v is None:
            spec.pop(k, None)
        else:
            spec[k] = v
    path = tmp / name
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def client():
    from distributed import Client

    cluster = local_cluster(2, dashboard_address=":0")
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


# ------------------------------------------------------------------------- sweep files, no cluster
def test_samples_follow_their_distributions_and_are_reproducible(tmp_path):
    spec = load_sweep(sweep_file(tmp_path))
    samples = [spec.resolve(i) for i in range(spec.total)]
    again = load_sweep(sweep_file(tmp_path, "again.yaml")).resolve(7)
    assert again.values == samples[7].values and again.seed == samples[7].seed  # from the file and the index
    assert len({s.seed for s in samples}) == spec.total
    for s in samples:
        v = s.values
        assert 0.15 <= v["constraints.ee_ball.d_safe"] <= 0.3 and 2.0 <= v["constraints.ee_ball.eta_p"] <= 30.0
        assert 0.0 <= v["obstacles.ball.motion.a"] <= 1.0
        ed, ep = v["constraints.ee_ball.eta_d"], v["constraints.ee_ball.eta_p"]
        assert ed == pytest.approx(v["ratio"] * 2.0 * np.sqrt(ep), rel=1e-12)
        assert ed * ed > 4.0 * ep  # Lemma 4.1's gain condition, by construction
        for case, cfg in s.configs.items():  # the values reached the validated configuration of each case
            assert cfg["constraints"]["ee_ball"]["eta_d"] == ed and cfg["obstacles"]["ball"]["motion"]["a"] == v["obstacles.ball.motion.a"]
        assert s.configs["no_vfi"]["enforced"] == [] and "ee_ball" in s.configs["sovfi"]["enforced"]
    axes = [tuple(s.values["obstacles.ball.motion.axis"]) for s in samples]
    assert set(axes) == {(0, 0, 1), (0, 1, 0)}


def test_draws_match_numpy_with_the_sample_seed(tmp_path):
    """Sample i draws from default_rng(SeedSequence([seed, i])) in file order: vars, then parameters."""
    spec = load_sweep(sweep_file(tmp_path))
    s = spec.resolve(3)
    seed = int(np.random.SeedSequence([11, 3]).generate_state(1)[0])
    rng = np.random.default_rng(seed)
    assert s.seed == seed
    assert s.values["ratio"] == rng.uniform(1.1, 1.6)
    assert s.values["constraints.ee_ball.d_safe"] == rng.uniform(0.15, 0.3)
    assert s.values["constraints.ee_ball.eta_p"] == pytest.approx(np.exp(rng.uniform(np.log(2.0), np.log(30.0))), rel=1e-15)


def test_grid_covers_the_product_first(tmp_path):
    params = {"constraints.ee_ball.eta_p": {"dist": "grid", "low": 1.0, "high": 16.0, "num": 3, "log": True},
              "constraints.ee_ball.eta_d": {"dist": "grid", "values": [2.0, 8.0]},
              "constraints.ee_ball.d_safe": {"dist": "uniform", "low": 0.2, "high": 0.25}}
    spec = load_sweep(sweep_file(tmp_path, parameters=params, samples=2, vars=None))
    assert spec.total == 12
    cells = [(s.values["constraints.ee_ball.eta_p"], s.values["constraints.ee_ball.eta_d"])
             for s in (spec.resolve(i) for i in range(12))]
    assert cells[:6] == [(1.0, 2.0), (1.0, 8.0), (4.0, 2.0), (4.0, 8.0), (16.0, 2.0), (16.0, 8.0)]
    assert cells[6:] == cells[:6]


def test_wilson_interval_matches_scipy():
    from scipy.stats import binomtest

    for k, n in [(0, 10), (3, 10), (10, 10), (17, 1000), (500, 1000)]:
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        assert wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


BAD = [  # (change, words the message must contain)
    ({"parameters": {"x.y": {"dist": "gaussian"}}}, ["parameters.x.y.dist", "unknown dist 'gaussian'", "log_uniform", "unit_vector"]),
    ({"parameters": {"constraints.ee_ball.d_saf": {"dist": "uniform", "low": 0.1, "high": 0.2}}},
     ["parameters", "constraints.ee_ball.d_saf", "unknown key 'd_saf'", "d_safe", "eta_p"]),
    ({"sample": 3}, ["sample: unknown key", "samples", "parameters"]),
    ({"samples": None}, ["samples: missing required key"]),
    ({"cases": ["sovfi", "fast"]}, ["cases", "'fast'", "no_vfi, static_assumption, sovfi"]),
    ({"parameters": {"constraints.ee_ball.d_safe": {"dist": "uniform", "low": 0.3, "high": 0.1}}},
     ["parameters.constraints.ee_ball.d_safe", "low must be <= high"]),
    ({"parameters": {"constraints.ee_ball.d_safe": {"dist": "uniform", "low": -0.5, "high": -0.1}}},
     ["sample 0", "constraints.ee_ball.d_safe", "must be >= 0"]),
    ({"parameters": {"constraints.ee_ball.eta_d": {"dist": "derived", "expr": "2 * sqrt(eta_pp)"}}},
     ["parameters.constraints.ee_ball.eta_d", "'eta_pp'", "not a var, a parameter or a key"]),
    ({"parameters": {"constraints.ee_ball.eta_d": {"dist": "derived", "expr": "__import__('os')"}}},
     ["parameters.constraints.ee_ball.eta_d", "unknown function '__import__'", "sqrt"]),
    ({"parameters": {"constraints.ee_ball.eta_d": {"dist": "log_uniform", "low": 0.0, "high": 2.0}}},
     ["parameters.constraints.ee_ball.eta_d.low", "low > 0"]),
    ({"report": {"heatmap": {"x": "constraints.ee_ball.eta_p", "y": "constraints.ee_ball.eta_d", "case": "sovfi"}}},
     ["report.heatmap.x", "not a grid parameter"]),
    ({"report": {"speed_of": "cube"}}, ["report.speed_of", "'cube'", "ball"]),
    ({"parameters": {"task.frame": {"dist": "choice", "values": ["tool_0"]}}},  # found when the scene is built
     ["sample 0 (case no_vfi)", "task: unknown frame 'tool_0'", "tool0"]),
]


@pytest.mark.parametrize("change,words", BAD, ids=[f"bad{i}" for i in range(len(BAD))])
def test_bad_sweep_files_name_the_key(tmp_path, capsys, change, words):
    path = sweep_file(tmp_path, **({"report": None, "vars": None} if "parameters" in change else {}), **change)
    with pytest.raises(ConfigError) as err:
        spec = load_sweep(path)
        preflight(spec, spec.resolve(0))
    for w in words:
        assert w in str(err.value), (w, str(err.value))
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out)]) == 2  # exit code 2, nothing run or written
    assert "wbcvfi: error:" in capsys.readouterr().err
    assert not out.exists()


def test_bad_expression_cycle(tmp_path):
    params = {"constraints.ee_ball.eta_d": {"dist": "derived", "expr": "constraints.ee_ball.eta_p * 2"},
              "constraints.ee_ball.eta_p": {"dist": "derived", "expr": "constraints.ee_ball.eta_d / 2"}}
    with pytest.raises(ConfigError, match="cycle"):
        load_sweep(sweep_file(tmp_path, parameters=params, vars=None, report=None)).resolve(0)


# ------------------------------------------------------------------------------- on the cluster
@pytest.mark.slow  # ~36 s on 2 cores, the longest test of the quick loop (-m "not slow" stays < 2 min)
def test_sweep_of_20_samples_on_2_workers(client, tmp_path):
    out = tmp_path / "run"
    df = run(sweep_file(tmp_path), client, out=out, progress=None)
    assert len(df) == 40 and set(zip(df["sample"], df["case"])) == {(i, c) for i in range(20) for c in ("no_vfi", "sovfi")}
    assert (df["status"] == "ok").all(), df.loc[df["status"] != "ok", "error"].tolist()
    assert df["pid"].nunique() == 2  # both workers ran samples
    assert len(read_rows(out / "results.jsonl")) == 40
    import pandas as pd

    assert len(pd.read_parquet(out / "results.parquet")) == 40
    for f in ("report.md", "report.json", "margin_hist.png", "margin_vs_speed.png", "margin_vs_gains.png", "step_times.png"):
        assert (out / f).is_file(), f
    # a row is that sample's run: rerun one case here and compare the metrics
    spec = load_sweep(sweep_file(tmp_path))
    cfg = spec.resolve(5).configs["sovfi"]
    res = run_case(cfg, progress=None)
    row = df[(df["sample"] == 5) & (df["case"] == "sovfi")].iloc[0]
    assert row["p:constraints.ee_ball.d_safe"] == cfg["constraints"]["ee_ball"]["d_safe"]
    assert row["margin:ee_ball"] == pytest.approx(res.metrics["min_distance"]["ee_ball"] - cfg["constraints"]["ee_ball"]["d_safe"], abs=1e-9)
    assert row["steps"] == res.metrics["steps"] == 30
    # peak speed of the ball: |a + b w sin(2 w t)| over the time grid, in closed form
    m = cfg["obstacles"]["ball"]["motion"]
    t = np.arange(0.0, 0.06 + 1e-3, 0.002)
    assert row["speed:ball"] == pytest.approx(np.abs(m["a"] + m["b"] * m["omega"] * np.sin(2 * m["omega"] * t)).max(), rel=1e-9)
    rep = json.loads((out / "report.json").read_text())
    c = rep["cases"]["sovfi"]
    ran = df[(df["case"] == "sovfi") & (df["status"] == "ok")]
    k, n = int(ran["collided"].sum()), len(ran)
    assert c["ran"] == n and c["collision"]["k"] == k and c["collision"]["ci95"] == pytest.approx(list(wilson_interval(k, n)))
    assert f"| sovfi | {n} |" in (out / "report.md").read_text()


def test_sample_that_raises_is_recorded_with_its_error(client, tmp_path):
    # eta_p = 1e300 is a finite, valid gain, but eta_p * d_tilde overflows: the controller refuses the
    # non-finite row bound (no NaN/inf leaves a controller) and run_case raises on the worker
    params = {"constraints.ee_ball.eta_p": {"dist": "grid", "values": [4.0, 1.0e300]}}
    path = sweep_file(tmp_path, parameters=params, vars=None, report=None, cases=["sovfi"], samples=1)
    df = run(path, client, out=tmp_path / "run", progress=None)
    assert df["status"].tolist() == ["ok", "error"]
    assert df.loc[1, "error"].startswith("NonFiniteError") and "NaN or inf" in df.loc[1, "error"]
    assert "NonFiniteError" in (tmp_path / "run" / "report.md").read_text()


def test_existing_scheduler_by_address(client, tmp_path, capsys):
    import io

    stream = io.StringIO()
    df = run(sweep_file(tmp_path, samples=2), scheduler=client.scheduler.address, out=tmp_path / "run", progress=stream)
    assert len(df) == 4 and (df["status"] == "ok").all()
    assert set(df["pid"]) <= set(client.run(os.getpid).values())  # ran on that cluster's workers
    text = stream.getvalue()
    assert "dashboard: http" in text and "2/2 done (0 failed)" in text


def test_unreachable_scheduler_fails_fast_and_writes_nothing(tmp_path, capsys):
    import socket

    from wbcvfi.sweep.engine import CONNECT_TIMEOUT

    with socket.socket() as s:  # a local port nobody listens on (connection refused until the timeout)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "out"
    tic = time.monotonic()
    code = main(["sweep", str(sweep_file(tmp_path, samples=2)), "--scheduler", f"tcp://127.0.0.1:{port}", "--out", str(out)])
    took = time.monotonic() - tic
    err = capsys.readouterr().err
    assert code == 2 and f"--scheduler tcp://127.0.0.1:{port}: no Dask scheduler there" in err, err
    assert CONNECT_TIMEOUT <= took < CONNECT_TIMEOUT + 8.0, took  # the connect timeout, not distributed's 30 s
    assert not out.exists()  # nothing written: no sweep.json, no results
    assert main(["sweep", str(sweep_file(tmp_path, samples=2)), "--scheduler", "tcp://127.0.0.1", "--out", str(out)]) == 2
    assert "missing port number" in capsys.readouterr().err and not out.exists()


def test_grid_sweep_heat_map(client, tmp_path):
    params = {"constraints.ee_ball.eta_p": {"dist": "grid", "values": [4.0, 16.0]},
              "constraints.ee_ball.eta_d": {"dist": "grid", "values": [2.0, 10.0]}}
    report = {"tolerance": 0.001, "heatmap": {"x": "constraints.ee_ball.eta_p", "y": "constraints.ee_ball.eta_d",
                                             "case": "sovfi", "boundary": "lemma_4_1"}}
    path = sweep_file(tmp_path, parameters=params, vars=None, report=report, cases=["sovfi"], samples=1)
    df = run(path, client, out=tmp_path / "run", progress=None)
    assert len(df) == 4 and (df["status"] == "ok").all()
    # Lemma 4.1's gain condition as the runner saw it at t = 0 (eta_d^2 > 4 eta_p; the initial state is safe here)
    inside = df["p:constraints.ee_ball.eta_d"] ** 2 > 4 * df["p:constraints.ee_ball.eta_p"]
    assert (df["lemma_ok"] == inside).all()
    h = json.loads((tmp_path / "run" / "report.json").read_text())["heatmap"]
    assert h["samples"] == [[1, 1], [1, 1]]
    for i, ed in enumerate(h["y_values"]):
        for j, ep in enumerate(h["x_values"]):
            cell = df[(df["p:constraints.ee_ball.eta_p"] == ep) & (df["p:constraints.ee_ball.eta_d"] == ed)]
            assert h["violation_rate"][i][j] == float(cell["violation"].iloc[0] > 0.001)
    assert (tmp_path / "run" / "violation_heatmap.png").is_file()


@pytest.mark.slow
def test_resume_after_ctrl_c_runs_only_the_missing_samples(client, tmp_path):
    out = tmp_path / "run"
    path = sweep_file(tmp_path, samples=8)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "wbcvfi.cli", "sweep", str(path), "--out", str(out), "--workers", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len({r["sample"] for r in read_rows(out / "results.jsonl")}) < 2:
            time.sleep(0.2)
        os.kill(proc.pid, signal.SIGINT)  # Ctrl-C
        text = proc.communicate(timeout=30)[0].decode()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    assert proc.returncode == 130, text
    before = read_rows(out / "results.jsonl")
    k = len({r["sample"] for r in before})
    assert 2 <= k < 8 and "--resume" in text
    with (out / "results.jsonl").open("a") as fh:  # a torn last line, as a crash in mid-write leaves it
        fh.write(json.dumps(before[0])[:40])
    assert main(["sweep", str(path), "--out", str(out)]) == 2  # results there: refused without --resume
    df = run(path, client, out=out, resume=True, progress=None)
    assert len(df) == 16 and not df.duplicated(["sample", "case"]).any() and sorted(set(df["sample"])) == list(range(8))
    after = read_rows(out / "results.jsonl")
    assert len(after) == 16
    old = {(r["sample"], r["case"]): r["wall_s"] for r in before}  # recorded samples were not run again
    assert all(r["wall_s"] == old[(r["sample"], r["case"])] for r in after if (r["sample"], r["case"]) in old)
    other = sweep_file(tmp_path, "other.yaml", seed=12)
    with pytest.raises(ConfigError, match="another sweep"):
        run(other, client, out=out, resume=True, progress=None)


def _killer(client, key_prefix: str, kills: int, log: list, stop: threading.Event) -> None:
    """SIGKILL the worker process running the task of ``key_prefix`` (``kills`` times)."""
    while len(log) < kills and not stop.is_set():
        pids = client.run(os.getpid)
        for addr, keys in client.processing().items():
            hit = [k for k in keys if str(k).startswith(key_prefix)]
            if hit and addr in pids:
                time.sleep(0.3)  # let it start
                log.append((pids[addr], sorted(str(k) for k in keys)))
                os.kill(pids[addr], signal.SIGKILL)
                deadline = time.monotonic() + 30
                while addr in client.scheduler_info()["workers"] and time.monotonic() < deadline:
                    time.sleep(0.05)  # until the scheduler has noticed
                break
        time.sleep(0.05)


@pytest.mark.slow
def test_killed_worker_samples_are_retried_once_then_failed(client, tmp_path):
    path = sweep_file(tmp_path, samples=4, cases=["sovfi"], set={"time.duration": 0.6})
    log: list = []
    stop = threading.Event()
    th = threading.Thread(target=_killer, args=(client, "wbcvfi-sample-0-", 2, log, stop), daemon=True)
    th.start()
    try:
        df = run(path, client, out=tmp_path / "run", progress=None)
    finally:
        stop.set()
        th.join(timeout=10)
    assert len(log) == 2, log
    assert len(df) == 4 and not df.duplicated(["sample"]).any()
    row0 = df[df["sample"] == 0].iloc[0]
    assert row0["status"] == "failed" and "KilledWorker" in row0["error"]  # its worker died twice
    killed = {pid for pid, _ in log}
    once = {int(k.split("-")[2]) for _, keys in log[:1] for k in keys} - {int(k.split("-")[2]) for _, keys in log[1:] for k in keys}
    for i in once:  # on the first killed worker only: retried on another worker, and ran
        r = df[df["sample"] == i].iloc[0]
        assert r["status"] == "ok" and r["pid"] not in killed
    assert (df["status"] == "ok").sum() >= 4 - len({k for _, keys in log[1:] for k in keys})


# ------------------------------------------------ known findings of the shipped sweep (40-sample run)
SHIPPED = ROOT / "experiments" / "sweeps" / "sovfi_random_obstacles.yaml"
TOL = 0.001  # [m], the sweep's report.tolerance


def _sovfi(index: int, acceleration_limit: float | None = None) -> dict:
    """Sample ``index`` of the shipped sweep, case sovfi: the row the sweep records for it."""
    from wbcvfi.sweep.worker import case_row

    cfg = load_sweep(SHIPPED).resolve(index).configs["sovfi"]
    if acceleration_limit is not None:
        cfg["controller"]["acceleration_limit"] = acceleration_limit
    return case_row(run_case(cfg, progress=None), cfg)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="finding (sample 12): the ball sweeps past the shoulder, 0.11 m high; the "
                   "upper_arm_link|ball row cannot hold for 74 steps (safety braking) and its 3 cm margin is broken "
                   "by 23.8 mm (no collision); the same with |q_ddot| <= 300 rad/s^2, so not the torque capacity")
def test_shipped_sample_12_keeps_the_margin():
    row = _sovfi(12)
    assert not row["collided"] and row["max_violation:arm_ball"] <= TOL and row["max_violation:ee_ball"] <= TOL


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="finding (sample 37): |q_ddot| <= 30 rad/s^2 cannot hold the rows (108 "
                   "safety-braking steps); the arm's 3 cm margin is broken by 4.6 mm (no collision)")
def test_shipped_sample_37_keeps_the_margin():
    row = _sovfi(37)
    assert not row["collided"] and row["max_violation:arm_ball"] <= TOL


@pytest.mark.slow
def test_shipped_sample_37_is_torque_limited():
    """The cause of sample 37: with ten times the acceleration capacity the SOVFI keeps every margin."""
    row = _sovfi(37, acceleration_limit=300.0)
    assert not row["collided"]
    assert max(v for k, v in row.items() if k.startswith("max_violation:")) <= TOL


def test_engine_regression_sample_8(tmp_path):
    """Found by this sweep: the engine of 5912d68 raised QPError (ProxQP MAX_ITER_REACHED, also with every
    row relaxed) on sample 8, case sovfi, at the first steps (fixed in 7738ae5)."""
    cfg = load_sweep(sweep_file(tmp_path)).resolve(8).configs["sovfi"]
    assert run_case(cfg, progress=None).metrics["steps"] == 30
