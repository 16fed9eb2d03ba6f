"""Benchmark of the DQGP dynamics on the Panda (7 DOF) next to Pinocchio, timed in the same run.

Measures (wall time, after warm-up, numpy's BLAS on one thread):

- DQGP single-shot on the default route (``DQGP(model)``, the compiled kernels of
  :mod:`wbcvfi.dynamics.gauss_compiled`): M, C, g and tau of one state per call through the public
  API (median, p90 over ``calls`` calls);
- DQGP batched on the default route: the same for ``batch`` states in one call, per sample (median,
  p90 over ``repeats``);
- the same two on the numpy route (``DQGP(model, route="numpy")``), the previous default, for a
  before/after comparison in the same run;
- Pinocchio through Python: rnea, crba, computeCoriolisMatrix, aba (median, p90);
- the 10,000-sample accuracy report (DQGP batched + RNEA baseline + single-shot timing + figures),
  total wall time, and the part before the figures;
- with ``reference=True``: the direct form the numpy routes replaced (``DQGP._reference_terms``, the
  first implementation), single-shot and batched.

The first call of each route (the kernels' compilation, or their loading from numba's cache) is made
before any timing and reported as ``first_call_s``. The single-shot and Pinocchio timings are taken
in ``rounds`` interleaved blocks (DQGP, DQGP numpy, rnea, crba, ... , DQGP, DQGP numpy, rnea, ...),
and the batched calls of the two routes alternate, so that a change of machine load affects all of
them alike; the statistics pool the blocks. Targets of the issue on this 2-core machine: single-shot
<= 50 us, batched <= 5 us per sample, accuracy report <= 5 s. The JSON records the targets, whether each was met, and the
load average before and after.

Usage: ``wbcvfi bench dynamics [--out FILE] [--calls N] [--batch N] [--no-report]`` or
``python -m wbcvfi.benchmarks.dynamics [...]``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from wbcvfi.dynamics import DQGP
from wbcvfi.reports._common import save_report, single_threaded_blas, time_calls
from wbcvfi.reports.accuracy import random_states, run_accuracy
from wbcvfi.robots import load_robot

TARGETS_US = {"dqgp_single_median": 50.0, "dqgp_batched_per_sample_median": 5.0}
TARGET_REPORT_S = 5.0
DEFAULT_OUT = Path("runs/bench/dynamics.json")


def _summary(t: np.ndarray) -> dict[str, float]:
    return {"median": float(np.median(t)), "p90": float(np.percentile(t, 90))}


def _load() -> float | None:
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else None


def _batched(fns: dict, q, v, a, repeats: int) -> dict[str, np.ndarray]:
    """Per-sample time [us] of ``repeats`` batched calls of each function, the functions alternating
    (after one warm-up call each on 512 states)."""
    for fn in fns.values():
        fn(q[:512], v[:512], a[:512])
    out: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn(q, v, a)
            out[name].append((time.perf_counter() - t0) / len(q) * 1e6)
    return {name: np.array(t) for name, t in out.items()}


def run(out: str | os.PathLike | None = None, *, calls: int = 2000, batch: int = 10000, repeats: int = 7,
        report: bool = True, rounds: int = 5, reference: bool = True) -> dict:
    """Run the benchmark, print a summary, write JSON to ``out`` (if given) and return the dict."""
    robot = load_robot("panda")
    m, d = robot.model, robot.model.createData()
    q, v, a = random_states(robot, batch, seed=0, acc_range=10.0)
    res: dict = {"robot": "panda", "nv": m.nv, "calls": calls, "batch": batch, "repeats": repeats,
                 "rounds": rounds, "load_average": _load()}
    with single_threaded_blas() as single:
        dyn, dyn_np = DQGP(m), DQGP(m, route="numpy")
        res["route"] = dyn.route
        res["first_call_s"] = {}
        first = {"single": lambda: dyn.terms(q[0], v[0], a[0]), "batched": lambda: dyn.terms(q[:4], v[:4], a[:4])}
        for name, fn in first.items():
            t0 = time.perf_counter()  # compilation, or loading the kernels from numba's cache
            fn()
            res["first_call_s"][name] = time.perf_counter() - t0
        k, k_np = iter(range(10**9)), iter(range(10**9))
        q0, v0, a0 = q[0], v[0], a[0]
        timed = {
            "dqgp": lambda: dyn.terms(*(x[next(k) % batch] for x in (q, v, a))),
            "dqgp_numpy": lambda: dyn_np.terms(*(x[next(k_np) % batch] for x in (q, v, a))),
            "rnea": lambda: pin.rnea(m, d, q0, v0, a0),
            "crba": lambda: pin.crba(m, d, q0),
            "coriolis_matrix": lambda: pin.computeCoriolisMatrix(m, d, q0, v0),
            "aba": lambda: pin.aba(m, d, q0, v0, a0),
        }
        samples: dict[str, list[np.ndarray]] = {name: [] for name in timed}
        per_round = max(1, calls // rounds)
        for fn in timed.values():  # warm-up of every timed call
            time_calls(fn, 1, warmup=200)
        for _ in range(rounds):
            for name, fn in timed.items():
                samples[name].append(time_calls(fn, per_round, warmup=5))
        res["dqgp_single_us"] = _summary(np.concatenate(samples["dqgp"]))
        batched = _batched({"dqgp": dyn.terms, "dqgp_numpy": dyn_np.terms}, q, v, a, repeats)
        res["dqgp_batched_per_sample_us"] = _summary(batched["dqgp"])
        res["numpy_route_us"] = {
            "single": _summary(np.concatenate(samples["dqgp_numpy"])),
            "batched_per_sample": _summary(batched["dqgp_numpy"]),
            "note": 'DQGP(model, route="numpy"): gauss_single / gauss_batched, the default before the compiled route',
        }
        res["pinocchio_us"] = {name: _summary(np.concatenate(samples[name])) for name in timed
                               if not name.startswith("dqgp")}
        if reference:
            k2 = iter(range(10**9))
            ref_single = time_calls(lambda: dyn._reference_terms(*(x[next(k2) % batch] for x in (q, v, a))),
                                    max(50, calls // 4), warmup=20)
            res["reference_us"] = {
                "single": _summary(ref_single),
                "batched_per_sample": _summary(_batched({"ref": dyn._reference_terms}, q, v, a,
                                                        max(2, repeats // 2))["ref"]),
                "note": "DQGP._reference_terms: the direct form (stacked per-body arrays) used before the numpy routes",
            }
    res["blas_single_threaded"] = bool(single)
    if report:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            acc = run_accuracy(robot="panda", samples=10000, seed=0, out=tmp, verbose=False)
            res["accuracy_report_s"] = time.perf_counter() - t0
            res["accuracy_report_compute_s"] = acc.get("compute_s")
            res["accuracy_report_max_abs_error"] = acc["max_abs_error"]
    res["load_average_after"] = _load()
    single_med = res["dqgp_single_us"]["median"]
    batch_med = res["dqgp_batched_per_sample_us"]["median"]
    rnea_med = res["pinocchio_us"]["rnea"]["median"]
    nr = res["numpy_route_us"]
    res["ratios"] = {"dqgp_single_over_rnea": single_med / rnea_med, "dqgp_batched_over_rnea": batch_med / rnea_med,
                     "numpy_over_compiled_single": nr["single"]["median"] / single_med,
                     "numpy_over_compiled_batched": nr["batched_per_sample"]["median"] / batch_med}
    res["targets"] = {
        "dqgp_single_median_us": {"target": TARGETS_US["dqgp_single_median"], "measured": single_med,
                                  "met": single_med <= TARGETS_US["dqgp_single_median"]},
        "dqgp_batched_per_sample_median_us": {"target": TARGETS_US["dqgp_batched_per_sample_median"],
                                              "measured": batch_med,
                                              "met": batch_med <= TARGETS_US["dqgp_batched_per_sample_median"]},
    }
    if report:
        res["targets"]["accuracy_report_s"] = {"target": TARGET_REPORT_S, "measured": res["accuracy_report_s"],
                                               "met": res["accuracy_report_s"] <= TARGET_REPORT_S}
    lines = [
        f"DQGP panda, {res['route']} route (load average {res['load_average']} -> {res['load_average_after']}, "
        f"BLAS single-threaded: {res['blas_single_threaded']}; first calls {res['first_call_s']['single']:.2f} s, "
        f"{res['first_call_s']['batched']:.2f} s)",
        f"  single-shot M,C,g,tau : median {single_med:8.1f} us  p90 {res['dqgp_single_us']['p90']:8.1f} us",
        f"  batched, per sample   : median {batch_med:8.2f} us  p90 {res['dqgp_batched_per_sample_us']['p90']:8.2f} us",
        f"  numpy route (before)  : single {nr['single']['median']:8.1f} us (p90 {nr['single']['p90']:.1f}), "
        f"batched {nr['batched_per_sample']['median']:6.2f} us/sample (p90 {nr['batched_per_sample']['p90']:.2f})",
    ] + [f"  pinocchio {k:16s}: median {s['median']:8.2f} us  p90 {s['p90']:8.2f} us" for k, s in res["pinocchio_us"].items()]
    if reference:
        r = res["reference_us"]
        lines.append(f"  reference direct form: single {r['single']['median']:8.1f} us, "
                     f"batched {r['batched_per_sample']['median']:6.2f} us/sample")
    if report:
        lines.append(f"  accuracy report (10,000 samples): {res['accuracy_report_s']:.2f} s "
                     f"({res['accuracy_report_compute_s']:.2f} s before the figures)")
    lines += [f"  target {k}: {t['measured']:.2f} vs {t['target']} -> {'met' if t['met'] else 'MISSED'}"
              for k, t in res["targets"].items()]
    print("\n".join(lines))
    if out is not None:
        save_report(res, out, DEFAULT_OUT)
    return res


def main(argv: list[str] | None = None, prog: str | None = None) -> None:
    """Command line: ``--out FILE`` (default runs/bench/dynamics.json) and the settings of :func:`run`."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="JSON output path (default %(default)s)")
    parser.add_argument("--calls", type=int, default=2000, help="single-shot calls per function (default %(default)s)")
    parser.add_argument("--batch", type=int, default=10000, help="states per batched call (default %(default)s)")
    parser.add_argument("--repeats", type=int, default=7, help="batched calls per route (default %(default)s)")
    parser.add_argument("--no-report", action="store_true", help="skip the timed 10,000-sample accuracy report")
    parser.add_argument("--no-reference", action="store_true", help="skip the direct-form reference timings")
    args = parser.parse_args(argv)
    run(args.out, calls=args.calls, batch=args.batch, repeats=args.repeats, report=not args.no_report,
        reference=not args.no_reference)


if __name__ == "__main__":
    main()
