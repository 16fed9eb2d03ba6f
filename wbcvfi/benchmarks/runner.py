"""Benchmark of the experiment runner's control loop: every shipped experiment, every case, on the engine.

For each experiment of ``experiments/`` (the packaged copies when run from a wheel) and each case, the
case's control loop runs as ``wbcvfi run`` runs it (:func:`wbcvfi.runner.loop.run_case`, no figures or
replay) and the engine's step time is recorded at every step: median, p90, p99 and max [µs]. Beside it,
in the same process, the numpy oracle path (:class:`~wbcvfi.engine.oracle.NumpyOracle`: the numpy row
functions and the ProxQP controllers) is timed on states of the same run (every ``stride``-th step, in
the phase the run was in), and its command is compared with the engine's at that state (largest relative
|Δu|). The issue's targets (median) are reported next to each experiment's worst case.

    wbcvfi bench runner [--out runs/bench/runner.json] [--experiments NAME ...] [--duration S] [--stride K]

The machine's state is recorded before and after the run (:func:`~wbcvfi.benchmarks.reference.machine_state`:
the load average and the times of a fixed reference workload, a yardstick for setting runs of different hours or
days side by side; not a correction of the figures).

JSON: ``{"machine": {"cpus", "python", "platform", "before", "after"}, "experiments": {NAME: {"target_us",
"worst_case", "meets_target", "cases": {CASE: {"steps", "step_time_us": {"median", "p90", "p99", "max"},
"oracle_step_time_us": {...}, "speedup_median", "max_rel_du_vs_oracle", "fallback_steps", "relaxed_steps"}}}}}``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from wbcvfi.reports._common import save_report, single_threaded_blas

__all__ = ["run", "main", "TARGETS_US"]

DEFAULT_OUT = Path("runs") / "bench" / "runner.json"
#: median step-time targets [µs] of the engine issue (worst case of each file)
TARGETS_US = {"sovfi_dynamic_obstacle": 100.0, "cup_on_table_velocity": 100.0, "cup_on_table_torque": 150.0,
              "bimanual_cdts": 150.0, "multicontact_table": 400.0}


def experiments_dir() -> Path:
    """The shipped experiments: the checkout's ``experiments/`` or the package's copy."""
    here = Path(__file__).resolve()
    for cand in (here.parents[2] / "experiments", here.parents[1] / "experiments"):
        if cand.is_dir():
            return cand
    raise FileNotFoundError("no experiments/ folder next to the package")


def _pct(t: np.ndarray) -> dict[str, float]:
    return {"median": float(np.median(t)), "p90": float(np.percentile(t, 90)), "p99": float(np.percentile(t, 99)),
            "max": float(np.max(t))}


def _oracle_times(cfg: dict[str, Any], sig: dict[str, np.ndarray], stride: int) -> tuple[np.ndarray, float]:
    """Time the numpy oracle at every ``stride``-th state of a finished run; the engine's command there too."""
    from wbcvfi.engine.oracle import NumpyOracle
    from wbcvfi.runner.loop import _controller
    from wbcvfi.runner.phases import Schedule
    from wbcvfi.runner.scene import build_scene

    scene = build_scene(cfg)
    ctrl, mode = _controller(cfg, scene)
    schedule = Schedule(cfg, scene)
    schedule.begin(scene, ctrl)
    oracle = NumpyOracle(ctrl)
    times, worst = [], 0.0
    steps = sig["q"].shape[0]
    for k in range(0, steps, stride):
        idx = int(sig["phase"][k])
        if idx != schedule.index:  # the run's phase at that step (gains, task, constraints)
            schedule.index = idx
            schedule.begin(scene, ctrl)
        phase = schedule.phase
        ctrl.set_task(phase.task)
        ctrl.enforced, ctrl.active_equalities = phase.enforced, phase.equalities
        q, t = sig["q"][k], float(sig["t"][k])
        v = sig["v"][k] if mode == "torque" else None
        try:
            u = ctrl.step(q, v, t)
            tic = time.perf_counter()
            u0 = oracle.step(q, v, t)
            times.append((time.perf_counter() - tic) * 1e6)
        except Exception:  # noqa: BLE001 - an oracle that cannot solve a step is skipped (counted by its absence)
            continue
        worst = max(worst, float(np.abs(u - u0).max() / (1.0 + np.abs(u0).max())))
    return np.asarray(times), worst


def run(out: str | Path | None = None, *, experiments: list[str] | None = None, duration: float | None = None,
        stride: int = 25) -> dict[str, Any]:
    """Run the benchmark (see the module docstring) and write its JSON."""
    # (imported here, not with this module: its compiled scan makes numba's cache folder at import, and
    # experiments_dir's callers, e.g. ``wbcvfi compile``, must not)
    from wbcvfi.benchmarks.reference import machine_state
    from wbcvfi.runner.config import expand_cases, load_experiment
    from wbcvfi.runner.loop import run_case

    folder = experiments_dir()
    available = sorted(p.stem for p in folder.glob("*.yaml"))
    names = experiments or available
    for name in names:
        if name not in available:
            from wbcvfi.errors import UnknownNameError

            raise UnknownNameError("experiment", name, available, where="wbcvfi bench runner --experiments")
    report: dict[str, Any] = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                                          "platform": platform.platform()}, "experiments": {}}
    with single_threaded_blas():
        report["machine"]["before"] = machine_state()  # (the machine's speed now: a yardstick, reference.py)
        _print_state("before", report["machine"]["before"])
        for name in names:
            path = folder / f"{name}.yaml"
            expanded = expand_cases(load_experiment(path), file=str(path))
            cases: dict[str, Any] = {}
            for case, cfg in expanded.items():
                if duration is not None:
                    cfg["time"]["duration"] = min(cfg["time"]["duration"], duration)
                    for p in (cfg.get("phases") or {}).values():
                        p["max_duration"] = min(p["max_duration"], duration)
                res = run_case(cfg, progress=None)
                st = np.asarray(res.signals["step_us"])
                ot, worst = _oracle_times(cfg, res.signals, max(1, stride))
                cases[case] = {"steps": int(st.size), "step_time_us": _pct(st),
                               "oracle_step_time_us": _pct(ot) if ot.size else None,
                               "speedup_median": float(np.median(ot) / np.median(st)) if ot.size else None,
                               "max_rel_du_vs_oracle": worst, "oracle_samples": int(ot.size),
                               "fallback_steps": res.metrics["qp"]["fallback_steps"],
                               "relaxed_steps": res.metrics["relaxed_steps"]}
                print(f"{name:26s} {case:20s} engine median {np.median(st):8.1f} us  p99 {np.percentile(st, 99):8.1f}"
                      f"  max {st.max():8.1f}  | oracle median {np.median(ot) if ot.size else float('nan'):8.1f} us"
                      f"  | max rel du {worst:.1e}", flush=True)
            worst_case = max(cases, key=lambda c: cases[c]["step_time_us"]["median"])
            target = TARGETS_US.get(name)
            report["experiments"][name] = {
                "target_us": target, "worst_case": worst_case, "cases": cases,
                "meets_target": None if target is None else cases[worst_case]["step_time_us"]["median"] <= target}
        report["machine"]["after"] = machine_state()
        _print_state("after", report["machine"]["after"])
    save_report(report, out, DEFAULT_OUT)
    return report


def _print_state(when: str, state: dict[str, Any]) -> None:
    ref, load = state["reference_us"], state["load_average"]
    parts = "  ".join(f"{k} {x:.2f}" for k, x in ref.items() if k != "total")
    print(f"machine {when}: reference {ref['total']:.2f} us ({parts})"
          + (f"  load {load[0]:.2f}" if load else ""), flush=True)


def main(argv: list[str] | None = None, prog: str | None = None) -> None:
    """Command line: ``--out FILE``, ``--experiments``, ``--duration``, ``--stride``."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="JSON output path (default %(default)s)")
    parser.add_argument("--experiments", nargs="+", default=None, help="experiment names (default: all shipped)")
    parser.add_argument("--duration", type=float, default=None, help="cap each case's (and phase's) duration [s]")
    parser.add_argument("--stride", type=int, default=25, help="time the oracle every K-th step (default %(default)s)")
    args = parser.parse_args(argv)
    if args.duration is not None and not (np.isfinite(args.duration) and args.duration > 0):
        parser.error("--duration must be a finite number > 0")
    if args.stride < 1:
        parser.error("--stride must be >= 1")
    run(args.out, experiments=args.experiments, duration=args.duration, stride=args.stride)


if __name__ == "__main__":
    main()
