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

from sigint import default_sigint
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
    ({"accept": {"lemma_4_1": "fast"}}, ["accept.lemma_4_1", "'fast'", "no_vfi, sovfi"]),
    ({"accept": {"lemma_4_1": "sovfi", "max_draws": 0}}, ["accept.max_draws", ">= 1"]),
    ({"accept": {"lemma_4_1": "sovfi", "tries": 3}}, ["accept.tries: unknown key", "lemma_4_1, max_draws"]),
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
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, start_new_session=True,
                            preexec_fn=default_sigint)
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
    """SIGKILL the worker process running the task of ``key_prefix`` (``kills`` times). Only the worker that runs
    it is asked for its pid (a cluster-wide ``client.run`` waits for a worker being restarted, or fails, and the
    retried task could finish meanwhile)."""
    while len(log) < kills and not stop.is_set():
        try:
            processing = client.processing()
        except Exception:  # noqa: BLE001 - the scheduler is busy with a dead worker: poll again
            time.sleep(0.05)
            continue
        for addr, keys in processing.items():
            hit = [k for k in keys if str(k).startswith(key_prefix)]
            if not hit:
                continue
            try:
                pid = client.run(os.getpid, workers=[addr])[addr]
            except Exception:  # noqa: BLE001 - that worker is going away: poll again
                break
            time.sleep(0.3)  # let it start
            log.append((pid, sorted(str(k) for k in keys)))
            os.kill(pid, signal.SIGKILL)
            deadline = time.monotonic() + 30
            while addr in client.scheduler_info()["workers"] and time.monotonic() < deadline:
                time.sleep(0.05)  # until the scheduler has noticed
            break
        time.sleep(0.05)


@pytest.mark.slow
def test_killed_worker_samples_are_retried_once_then_failed(client, tmp_path):
    # 6 s of simulated time (~3 s of wall time a sample on the engine): long enough that the killer sees
    # sample 0 running on its retry too (at 0.6 s the retry could finish before the poll found it: 2 of ~7 runs)
    path = sweep_file(tmp_path, samples=4, cases=["sovfi"], set={"time.duration": 6.0})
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


# ------------------------------------------------------ findings of the shipped sweeps, as frozen scenes
SHIPPED = ROOT / "experiments" / "sweeps" / "sovfi_random_obstacles.yaml"
TOL = 0.001  # [m], the sweep's report.tolerance
S = np.array([0.0, 0.0, 0.089159])  # the shoulder centre: shoulder_pan_joint's origin, on the base axis [m]
KEEP_OUT = 0.212 + 0.15 + 0.03  # [m] housing radius about S + ball radius + the arm's d_safe (the sweep's description)
ARM_PAIRS = [["upper_arm_link", "ball"], ["forearm_link", "ball"], ["wrist_1_link", "ball"], ["wrist_2_link", "ball"],
             ["wrist_3_link", "ball"]]
# Scenes drawn by earlier versions of the sweep files (85ccfff changed the generator), as they resolved then.
OLD_RANDOM_12 = {  # sovfi_random_obstacles, sample 12: the ball aimed within 0.30 m of S
    "task.target": [0.3031404199268476, 0.16312641865032382, 0.17620704146185792],
    "obstacles.ball.motion.axis": [-0.30138839445335797, 0.8759512688768416, 0.37666219645974297],
    "obstacles.ball.motion.start": [0.01217934587855185, 0.886013866336546, 0.4804052359760498],
    "obstacles.ball.motion.a": 0.6401066965197498, "obstacles.ball.motion.b": 0.15115370272203416,
    "obstacles.ball.motion.omega": 1.013759460004207, "constraints.ee_ball.d_safe": 0.16432643299937963,
    "constraints.ee_ball.eta_p": 3.708600540498688, "constraints.ee_ball.eta_d": 7.393143212958335,
    "constraints.arm_ball.eta_p": 3.708600540498688, "constraints.arm_ball.eta_d": 7.393143212958335}
OLD_RANDOM_37 = {  # sovfi_random_obstacles, sample 37: clear of the keep-out (0.41 m from S)
    "task.target": [-0.18621492894850866, 0.3063290945796437, 0.29659710446194587],
    "obstacles.ball.motion.axis": [0.8778135640321248, 0.4455388894386352, 0.17589327673053984],
    "obstacles.ball.motion.start": [0.3635317669397347, 0.5978838290896236, 0.3854801954835022],
    "obstacles.ball.motion.a": 0.3973937516520372, "obstacles.ball.motion.b": 0.28988819767496216,
    "obstacles.ball.motion.omega": 0.6536621719366527, "constraints.ee_ball.d_safe": 0.27151462346575095,
    "constraints.ee_ball.eta_p": 2.198084418508818, "constraints.ee_ball.eta_d": 5.373648372213392,
    "constraints.arm_ball.eta_p": 2.198084418508818, "constraints.arm_ball.eta_d": 5.373648372213392}
OLD_GAIN_MAP_28 = {  # sovfi_gain_map, sample 28: the cell eta_p = eta_d = 16
    "task.target": [0.32268664547474607, -0.08410801811366155, 0.36693965174677856],
    "obstacles.ball.motion.axis": [0.3984065927776116, 0.9073500645288737, 0.13411952591171533],
    "obstacles.ball.motion.start": [0.5275996336338579, 0.49585553874789645, 0.4371714743291685],
    "obstacles.ball.motion.a": 0.7403837461647154, "obstacles.ball.motion.b": 0.07846953990916981,
    "obstacles.ball.motion.omega": 0.675706712414401, "constraints.ee_ball.d_safe": 0.2637609621747064,
    "constraints.ee_ball.eta_p": 16.0, "constraints.ee_ball.eta_d": 16.0,
    "constraints.arm_ball.eta_p": 16.0, "constraints.arm_ball.eta_d": 16.0}


def _frozen(tmp: Path, values: dict, acceleration_limit: float | None = None) -> dict:
    """Case sovfi of a frozen scene: the base experiment with the shipped sweeps' fixed overrides and ``values``,
    resolved and validated as a sweep sample."""
    spec = {"sweep": "frozen", "base": str(BASE), "cases": ["sovfi"], "samples": 1, "seed": 0,
            "set": {"time.duration": 2.0, "constraints.arm_ball.environment_pairs": ARM_PAIRS},
            "parameters": {k: {"dist": "choice", "values": [v]} for k, v in values.items()}}
    path = tmp / "frozen.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    cfg = load_sweep(path).resolve(0).configs["sovfi"]
    if acceleration_limit is not None:
        cfg["controller"]["acceleration_limit"] = acceleration_limit
    return cfg


def _row(cfg: dict) -> dict:
    """The row the sweep records for a case configuration."""
    from wbcvfi.sweep.worker import case_row

    return case_row(run_case(cfg, progress=None), cfg)


def _clearance(motion: dict, duration: float = 2.0) -> float:
    """min over t in [0, duration] of |p_ball(t) − S| [m]: the ball moves forwards along its axis (ṡ > 0), so its
    path is the segment from p(0) to p(duration) (read from the obstacle model), whose nearest point to S is
    in closed form."""
    from wbcvfi.vfi.obstacles import SinusoidalLinearObstacle

    obs = SinusoidalLinearObstacle(motion["start"], a=motion["a"], b=motion["b"], omega=motion["omega"], axis=motion["axis"])
    p0, p1 = obs.position(0.0)[0], obs.position(duration)[0]
    seg = p1 - p0
    lam = float(np.clip((S - p0) @ seg / (seg @ seg), 0.0, 1.0))
    return float(np.linalg.norm(p0 + lam * seg - S))


def test_shoulder_keep_out_radius_from_the_robot_geometry():
    """The keep-out's 0.212 m: base_link, shoulder_link and the upper arm's joint housing (its hull's vertices
    within 0.1 m of the shoulder_lift joint) lie within 0.212 m of S at any joint angles (Pinocchio placements,
    coal's convex hulls), and the housing reaches 0.21 m (so 0.212 m is tight). Only shoulder_pan moves them, about
    the base axis: they cannot get out of a ball's way, they can only rotate round ahead of it."""
    import pinocchio as pin

    from wbcvfi.robots import load_robot
    from wbcvfi.vfi.geometry_rows import polytope_vertices
    from wbcvfi.vfi.geometry_shapes import convex_hull

    robot = load_robot("ur5")
    model, geom = robot.model, robot.collision_model
    data, gdata = model.createData(), geom.createData()
    rng = np.random.default_rng(3)
    reach = {}
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, model.nq)
        pin.forwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, geom, gdata)
        for name in ("base_link_0", "shoulder_link_0", "upper_arm_link_0"):
            i = geom.getGeometryId(name)
            V = polytope_vertices(convex_hull(geom.geometryObjects[i].geometry))
            W = V @ gdata.oMg[i].rotation.T + gdata.oMg[i].translation
            if name == "upper_arm_link_0":
                W = W[np.linalg.norm(W - data.oMi[geom.geometryObjects[i].parentJoint].translation, axis=1) < 0.1]
            reach[name] = max(reach.get(name, 0.0), float(np.linalg.norm(W - S, axis=1).max()))
    assert max(reach.values()) <= 0.212 and reach["upper_arm_link_0"] >= 0.21, reach


def _ee_lemma_at_start(cfg: dict) -> bool:
    """Lemma 4.1's sufficient conditions for the ee_ball row (squared distance D = |p − b|², thesis §4.1) at t = 0,
    by hand: p = tool0 at q0 from Pinocchio's forward kinematics, the ball's p_s(0) and ṗ_s(0) = −a·axis from the
    motion law p_s(t) = p_s(0) − (b sin²(ωt) + a t)·axis; the arm at rest. D̃ = D − d_safe², Ḋ̃ = −2 (p − p_s)·ṗ_s."""
    import pinocchio as pin

    from wbcvfi.robots import load_robot

    assert cfg["initial"] is None  # the robot's reference configuration q0
    robot = load_robot("ur5")
    model, q0 = robot.model, robot.q0
    data = model.createData()
    pin.forwardKinematics(model, data, q0)
    pin.updateFramePlacements(model, data)
    p = data.oMf[model.getFrameId(cfg["constraints"]["ee_ball"]["robot"]["frame"])].translation
    m = cfg["obstacles"]["ball"]["motion"]
    r = p - np.asarray(m["start"], float)
    D = r @ r - cfg["constraints"]["ee_ball"]["d_safe"] ** 2
    Dd = 2.0 * m["a"] * (r @ np.asarray(m["axis"], float))
    eta_d, eta_p = cfg["constraints"]["ee_ball"]["eta_d"], cfg["constraints"]["ee_ball"]["eta_p"]
    return bool(D > 0 and eta_d ** 2 > 4 * eta_p and eta_d > 2 * abs(min(Dd, 0.0)) / D)


def test_accept_redraws_the_samples_that_start_outside_lemma_4_1():
    """The shipped sweep's accept: lemma_4_1: samples 979, 619, 849 and 285 of its first draws start with the ball at
    the end-effector (the failures of the 1,000-sample run that start outside Lemma 4.1); they are redrawn from
    SeedSequence([seed, i, 1]), reproducibly, and the accepted draws meet the lemma (checked by hand above); a sample
    whose first draw meets it is unchanged by accept."""
    spec = load_sweep(SHIPPED)
    for i in (979, 619, 849, 285):
        first = spec.resolve(i, accept=False)
        assert not _ee_lemma_at_start(first.configs["sovfi"]), i
        s = spec.resolve(i)
        assert s.draw >= 1 and s.seed == int(np.random.SeedSequence([spec.seed, i, s.draw]).generate_state(1)[0])
        assert _ee_lemma_at_start(s.configs["sovfi"]), i
        assert spec.resolve(i).values == s.values  # reproducible
    for i in range(0, 40):
        plain = spec.resolve(i, accept=False)
        if _ee_lemma_at_start(plain.configs["sovfi"]):
            s = spec.resolve(i)
            assert s.values == plain.values or s.draw > 0  # a coal row can reject a draw the ee row accepts
            if s.draw == 0:
                assert s.seed == spec.sample_seed(i)


def test_accept_that_no_draw_meets_is_a_config_error(tmp_path):
    """A d_safe larger than the end-effector's start distance to any ball start: every draw fails; ConfigError,
    exit code 2 from the CLI, nothing written."""
    params = {"constraints.ee_ball.d_safe": {"dist": "uniform", "low": 5.0, "high": 6.0}}
    path = sweep_file(tmp_path, parameters=params, vars=None, report=None,
                      accept={"lemma_4_1": "sovfi", "max_draws": 3})
    with pytest.raises(ConfigError, match=r"sample 0: no draw of 3 meets accept.lemma_4_1 \(case sovfi\).*ee_ball"):
        load_sweep(path).resolve(0)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out)]) == 2 and not out.exists()


def test_shipped_scenes_clear_the_shoulder_and_reach_2_m_per_s():
    """Every scene of the shipped sweep keeps the ball's centre >= KEEP_OUT from S on its whole path (old
    sample 12 did not: 0.30 m), starts it >= 0.45 m from the point it passes, and its peak speeds span
    0.5-2 m/s (the sweep's speed column, from the obstacle model)."""
    from wbcvfi.sweep.worker import _peak_speeds
    from wbcvfi.vfi.obstacles import SinusoidalLinearObstacle

    spec = load_sweep(SHIPPED)
    assert spec.total == 1000
    speeds = []
    for i in range(0, 1000, 10):  # 100 of the 1000 scenes
        s = spec.resolve(i)
        cfg = s.configs["sovfi"]
        motion = cfg["obstacles"]["ball"]["motion"]
        assert _clearance(motion) >= KEEP_OUT, i
        assert s.values["approach"] >= 0.45 and 0.9 <= s.values["t_cross"] <= 1.5, i
        passing = np.asarray(motion["start"]) - s.values["approach"] * np.asarray(motion["axis"])  # p(t_cross)
        assert np.abs(passing - np.asarray(cfg["task"]["target"])).max() <= 0.05 + 1e-12, i  # through the target
        speeds.append(_peak_speeds(cfg)["speed:ball"])
        assert speeds[-1] == pytest.approx(s.values["speed"], rel=1e-3), i  # the drawn peak a + b w is reached
    assert 0.5 <= min(speeds) < 0.65 and 1.85 < max(speeds) <= 2.0
    old = _clearance({"start": OLD_RANDOM_12["obstacles.ball.motion.start"], "a": OLD_RANDOM_12["obstacles.ball.motion.a"],
                      "b": OLD_RANDOM_12["obstacles.ball.motion.b"], "omega": OLD_RANDOM_12["obstacles.ball.motion.omega"],
                      "axis": OLD_RANDOM_12["obstacles.ball.motion.axis"]})
    assert old < 0.31 < KEEP_OUT
    for i in range(0, 1000, 100):  # the closed-form minimum is the minimum over the run's time grid
        m = spec.resolve(i).configs["sovfi"]["obstacles"]["ball"]["motion"]
        obs = SinusoidalLinearObstacle(m["start"], a=m["a"], b=m["b"], omega=m["omega"], axis=m["axis"])
        grid = min(np.linalg.norm(obs.position(float(t))[0] - S) for t in np.arange(0.0, 2.0005, 0.002))
        assert _clearance(m) == pytest.approx(grid, abs=2e-3)


def _without_velocity_limits(monkeypatch) -> None:
    """The runner's controllers hold the joint position and effort limits but not the velocity limits."""
    import functools

    import wbcvfi.engine as engine

    monkeypatch.setattr(engine, "JointLimits", functools.partial(engine.JointLimits, velocity=False))


@pytest.mark.slow
def test_old_sample_12_keeps_the_margin_without_the_velocity_limits(tmp_path, monkeypatch):
    """Old sample 12's cause: the joint velocity limits. Lifted (|q_ddot| <= 30 rad/s^2 kept), the SOVFI keeps every
    margin; held, it cannot (next test): the pan joint saturates at its limit."""
    _without_velocity_limits(monkeypatch)
    row = _row(_frozen(tmp_path, OLD_RANDOM_12))
    assert not row["collided"]
    assert max(v for k, v in row.items() if k.startswith("max_violation:")) <= TOL


class MarginBroken(Exception):
    """A safety margin broken by more than TOL: the expected failure of the findings below."""


@pytest.mark.slow
@pytest.mark.xfail(strict=True, raises=MarginBroken, reason="old sample 12 is infeasible under the joint velocity limits: the ball passes "
                   "0.30 m from the shoulder centre (keep-out 0.39 m); the shoulder housing can only flee round the base "
                   "axis ahead of it, shoulder_pan reaches its velocity limit (pi rad/s), the upper_arm_link|ball row "
                   "cannot hold (~90 safety-braking steps) and its 3 cm margin is broken by ~22 mm (no collision); the "
                   "shipped generator no longer draws such scenes")
def test_old_sample_12_keeps_the_margin(tmp_path):
    res = run_case(_frozen(tmp_path, OLD_RANDOM_12), progress=None)
    # the premises of the reason (a plain failure if they stop holding, not the expected one)
    assert np.abs(res.signals["v"][:, 0]).max() >= 0.99 * 3.15  # shoulder_pan at its velocity limit [rad/s]
    assert res.metrics["relaxed_steps"].get("coal:upper_arm_link_0|ball", 0) > 0 and not res.metrics["collided"]
    if res.metrics["max_violation"]["coal:upper_arm_link_0|ball"] > TOL:
        raise MarginBroken(res.metrics["max_violation"]["coal:upper_arm_link_0|ball"])


@pytest.mark.slow
@pytest.mark.xfail(strict=True, raises=MarginBroken, reason="old sample 37 (0.41 m from the shoulder centre): |q_ddot| <= 30 rad/s^2 cannot "
                   "hold the upper_arm_link|ball row (~105 safety-braking steps); its 3 cm margin is broken by ~2 mm "
                   "(no collision)")
def test_old_sample_37_keeps_the_margin(tmp_path):
    row = _row(_frozen(tmp_path, OLD_RANDOM_37))
    assert not row["collided"] and row["braking_steps"] > 0  # premises of the reason
    if row["max_violation:arm_ball"] > TOL:
        raise MarginBroken(row["max_violation:arm_ball"])


@pytest.mark.slow
def test_old_sample_37_is_acceleration_limited(tmp_path):
    """The cause of old sample 37: with ten times the acceleration capacity the SOVFI keeps every margin."""
    row = _row(_frozen(tmp_path, OLD_RANDOM_37, acceleration_limit=300.0))
    assert not row["collided"]
    assert max(v for k, v in row.items() if k.startswith("max_violation:")) <= TOL


@pytest.mark.slow
def test_gain_map_cell_16_16_regression(tmp_path):
    """Found by the gain map (sample 28, eta_p = eta_d = 16, on the engine of edc7b17): the upper arm collided with
    the ball after 232 safety-braking steps (94.7 mm past its margin). The braking slack QP of 7738ae5 (weights
    1e4/1e2 instead of 1e6/1e3, a rescaled retry instead of the ProxQP fallback) fixed it: every margin is kept."""
    row = _row(_frozen(tmp_path, OLD_GAIN_MAP_28))
    assert not row["collided"] and row["braking_steps"] > 0  # still a hard scene: the rows cannot always hold
    assert max(v for k, v in row.items() if k.startswith("max_violation:")) <= TOL


SAMPLE_128 = {  # sovfi_random_obstacles (85ccfff), sample 128
    "task.target": [-0.41502897160442515, -0.16085712536589475, 0.3778566701319961],
    "obstacles.ball.motion.axis": [0.5148876666607961, -0.806396167170174, 0.2908881439554621],
    "obstacles.ball.motion.start": [-0.09997718451781357, -0.7367324683644935, 0.5733880895213945],
    "obstacles.ball.motion.a": 0.7261519667559221, "obstacles.ball.motion.b": 0.006719296419515902,
    "obstacles.ball.motion.omega": 1.4983447636090867, "constraints.ee_ball.d_safe": 0.15196149892682548,
    "constraints.ee_ball.eta_p": 20.223216777871023, "constraints.ee_ball.eta_d": 13.876638399692139,
    "constraints.arm_ball.eta_p": 20.223216777871023, "constraints.arm_ball.eta_d": 13.876638399692139}


@pytest.mark.slow
def test_engine_regression_sample_128(tmp_path):
    """Found by the 400-sample run: at t = 0.538 s the rows are infeasible (the forearm_link|ball row asks more than
    the box and effort rows allow), the compiled active set returned an answer failing its KKT check instead of
    INFEASIBLE, ProxQP then hit MAX_ITER_REACHED (also with the rows relaxed) and JetQP raised QPError: the case
    stopped. JetQP now brakes when its fallback fails, as when it is infeasible; the run ends and keeps every margin."""
    res = run_case(_frozen(tmp_path, SAMPLE_128), progress=None)
    m = res.metrics
    assert m["steps"] == 1000 and m["qp"]["fallback_steps"] >= 1 and m["safety_braking_steps"] >= 1
    assert not m["collided"] and max(m["max_violation"].values()) <= TOL


SAMPLE_354 = {  # sovfi_random_obstacles (85ccfff), sample 354: a 0.97 m/s ball past the forearm
    "task.target": [-0.1877200964181761, -0.32538919549685297, 0.5463110759281522],
    "obstacles.ball.motion.axis": [0.8340173421175778, -0.5495840415367639, -0.048707846752321184],
    "obstacles.ball.motion.start": [0.59627140936456, -0.8660808568804237, 0.484238725080013],
    "obstacles.ball.motion.a": 0.9507115639339008, "obstacles.ball.motion.b": 0.014172897089075367,
    "obstacles.ball.motion.omega": 1.3455002006012933, "constraints.ee_ball.d_safe": 0.1669457667285552,
    "constraints.ee_ball.eta_p": 7.310296272656312, "constraints.ee_ball.eta_d": 9.567566136919618,
    "constraints.arm_ball.eta_p": 7.310296272656312, "constraints.arm_ball.eta_d": 9.567566136919618}


SAMPLE_974 = {  # sovfi_random_obstacles (c30feac), sample 974: the upper arm collides with a 1.24 m/s ball
    "task.target": [0.3140448212183549, 0.08075170113144987, 0.5651534564472355],
    "obstacles.ball.motion.axis": [-0.14303320255562765, 0.9870163144462786, -0.07307734247744559],
    "obstacles.ball.motion.start": [0.10033845076641998, 1.459079502399359, 0.48749638203915197],
    "obstacles.ball.motion.a": 0.8683344495862002, "obstacles.ball.motion.b": 0.2559734572902724,
    "obstacles.ball.motion.omega": 1.4435277733903964, "constraints.ee_ball.d_safe": 0.208860712252,
    "constraints.ee_ball.eta_p": 11.918770989128255, "constraints.ee_ball.eta_d": 8.291577696068973,
    "constraints.arm_ball.eta_p": 11.918770989128255, "constraints.arm_ball.eta_d": 8.291577696068973}
LATE_ROWS = {"354": SAMPLE_354, "974": SAMPLE_974}


def _late_rows(tmp: Path, sample: str, influence: float) -> dict:
    cfg = _frozen(tmp, LATE_ROWS[sample])
    cfg["constraints"]["arm_ball"]["influence"] = influence
    return _row(cfg)


@pytest.mark.slow
@pytest.mark.parametrize("sample", sorted(LATE_ROWS))
@pytest.mark.xfail(strict=True, raises=MarginBroken, reason="samples 354 and 974 (1,000-sample run): the arm_ball rows "
                   "become active 0.15 m from d_safe while the ball closes faster than Lemma 4.1's eta_d > "
                   "2|d_tilde_dot|/d_tilde allows there; an arm link's 3 cm margin is broken by ~18 mm (354, forearm) "
                   "and ~32 mm (974, the upper arm collides), also with |q_ddot| <= 300 rad/s^2")
def test_late_rows_keep_the_margin(tmp_path, sample):
    row = _late_rows(tmp_path, sample, 0.15)
    if row["max_violation:arm_ball"] > TOL:
        raise MarginBroken(row["max_violation:arm_ball"])


@pytest.mark.slow
@pytest.mark.parametrize("sample", sorted(LATE_ROWS))
def test_late_rows_keep_the_margin_when_active_earlier(tmp_path, sample):
    """Their cause: active from 0.3 m on, the same rows keep every margin."""
    row = _late_rows(tmp_path, sample, 0.3)
    assert not row["collided"] and max(v for k, v in row.items() if k.startswith("max_violation:")) <= TOL


#: Samples of the shipped sweep that broke a margin with the rows switched on only within their influence distance
#: (arm_ball 0.15 m, self_collision 0.05 m, as in the base experiment) or 0.3 m: the arm_ball rows for 728 and 197,
#: the self-collision rows for 218, 239 and 415 (the arm fleeing a 1.8-2 m/s ball into itself).
LATE_SHIPPED = {728: ("arm_ball", 0.3), 197: ("arm_ball", 0.3), 218: ("self_collision", 0.05),
                239: ("self_collision", 0.05), 415: ("self_collision", 0.05)}


@pytest.mark.slow
@pytest.mark.parametrize("sample", sorted(LATE_SHIPPED))
def test_shipped_rows_active_from_the_start_keep_every_margin(sample):
    """The shipped file enforces every arm_ball and self_collision row from t = 0: these five samples keep every
    margin (with joint limits, |q_ddot| <= 30 rad/s^2) and none of them is redrawn by accept."""
    s = load_sweep(SHIPPED).resolve(sample)
    cfg = s.configs["sovfi"]
    assert s.draw == 0 and cfg["constraints"]["arm_ball"]["influence"] is None
    assert cfg["constraints"]["self_collision"]["influence"] is None
    row = _row(cfg)
    assert row["steps"] == 1000 and not row["collided"] and row["lemma_ok"]
    assert max(v for k, v in row.items() if k.startswith("max_violation:")) <= TOL, row


@pytest.mark.slow
@pytest.mark.parametrize("sample", [218])
@pytest.mark.xfail(strict=True, raises=MarginBroken, reason="with the row switched on only within an influence distance "
                   "(218: self_collision at 0.05 m, the base experiment's) it starts with a closing speed above Lemma "
                   "4.1's eta_d d_tilde / 2 there and its margin is broken (the arm hits itself, 11 mm past its 1 cm "
                   "margin)")
def test_shipped_rows_switched_on_late_break_a_margin(sample):
    constraint, influence = LATE_SHIPPED[sample]
    cfg = load_sweep(SHIPPED).resolve(sample).configs["sovfi"]
    cfg["constraints"][constraint]["influence"] = influence
    row = _row(cfg)
    if row[f"max_violation:{constraint}"] > TOL:
        raise MarginBroken(row[f"max_violation:{constraint}"])


@pytest.mark.slow
def test_sample_728_keeps_its_margin_with_the_row_switched_on_late_since_braking_holds_the_far_rows():
    """Sample 728 with arm_ball switched on at 0.3 m broke an arm link's margin (4.7 mm at a115bf7, 12.5 mm at
    b2e3723) while every VFI row was softened in the braking QP; braking now keeps hard the rows the braking
    command does not violate (e9ae199), and the margin holds (a strict xfail until then)."""
    constraint, influence = LATE_SHIPPED[728]
    cfg = load_sweep(SHIPPED).resolve(728).configs["sovfi"]
    cfg["constraints"][constraint]["influence"] = influence
    row = _row(cfg)
    assert row["steps"] == 1000 and not row["collided"]
    assert max(v for k, v in row.items() if k.startswith("max_violation:")) <= TOL, row


GAIN_MAP = ROOT / "experiments" / "sweeps" / "sovfi_gain_map.yaml"


def _gain_map_cell_2_4(influence: float) -> dict:
    """Sample 8 of the shipped gain map (eta_p = 2, eta_d = 4, inside Lemma 4.1's gain condition; a 1.06 m/s ball),
    with the arm_ball rows active within ``influence`` [m] of their d_safe."""
    cfg = load_sweep(GAIN_MAP).resolve(8).configs["sovfi"]
    assert (cfg["constraints"]["arm_ball"]["eta_p"], cfg["constraints"]["arm_ball"]["eta_d"]) == (2.0, 4.0)
    cfg["constraints"]["arm_ball"]["influence"] = influence
    return _row(cfg)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, raises=MarginBroken, reason="gain map cell eta_p = 2, eta_d = 4: the arm_ball rows "
                   "become active 0.15 m from d_safe while the ball closes at ~1 m/s; Lemma 4.1's initial condition "
                   "eta_d > 2|d_tilde_dot|/d_tilde allows 0.3 m/s there, so the margin is broken (~7 mm, no collision)")
def test_gain_map_cell_2_4_keeps_the_margin():
    row = _gain_map_cell_2_4(0.15)
    assert not row["collided"]
    if row["max_violation:arm_ball"] > TOL:
        raise MarginBroken(row["max_violation:arm_ball"])


@pytest.mark.slow
def test_gain_map_cell_2_4_keeps_the_margin_with_rows_active_earlier():
    """Its cause: active from 0.3 m on, the same rows keep every margin."""
    row = _gain_map_cell_2_4(0.3)
    assert not row["collided"] and max(v for k, v in row.items() if k.startswith("max_violation:")) <= TOL


def test_engine_regression_sample_8(tmp_path):
    """Found by this sweep: the engine of 5912d68 raised QPError (ProxQP MAX_ITER_REACHED, also with every
    row relaxed) on sample 8, case sovfi, at the first steps (fixed in 7738ae5)."""
    cfg = load_sweep(sweep_file(tmp_path)).resolve(8).configs["sovfi"]
    assert run_case(cfg, progress=None).metrics["steps"] == 30
