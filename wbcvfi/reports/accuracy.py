"""Accuracy report of the DQGP torques against Pinocchio's RNEA (thesis §6.3.1, Fig. 6.20-6.21).

Random states within the joint limits: q uniform in the position limits, q_d uniform in the
velocity limits, q_dd uniform in [-acc_range, acc_range] (rad/s^2 or m/s^2; the thesis does not
give its ranges). The DQGP torques of all samples come from one batched call; RNEA runs per sample.

Per joint: the mean and s.d. of the percentage relative error (6.5),
e = 100 |tau_DQGP - tau_RNEA| / |tau_RNEA|, and the maximum absolute error [N m]. The relative error
explodes where the RNEA torque is near zero, so the report also counts the samples with
|tau_RNEA| < ``near_zero`` N m, gives the mean over the other samples, the median over all and the
error relative to the joint's RMS torque — nothing is dropped from the (6.5) statistics themselves.

Timing per sample [us]: DQGP single-shot (M, C, g and tau of one state per call; on the first
``timing_samples`` states), DQGP batched (total time of the batched call / samples) and RNEA.

Wall time: ``wall_s`` covers the whole report (robot loading, sampling, all computations, figures,
files); ``compute_s`` the part before the figures (matplotlib is imported only then).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from wbcvfi.dynamics import DQGP
from wbcvfi.reports._common import Status, prepare_out, pyplot, single_threaded_blas, stats, time_calls, write_json
from wbcvfi.robots import load_robot

__all__ = ["run_accuracy", "random_states"]


_MANIFOLD_JOINTS = ("JointModelFreeFlyer", "JointModelSpherical", "JointModelPlanar")


def _uniform_configurations(robot) -> bool:
    """True when ``robot.random_configuration(rng)`` is exactly one ``rng.uniform(lower, upper)`` draw:
    every joint is a plain 1-DOF joint (no quaternion / unit-complex coordinates to re-draw) and every
    position limit is finite (no unbounded-range substitution)."""
    for joint in robot.model.joints[1:]:
        kind = joint.shortname()
        if kind in _MANIFOLD_JOINTS or kind.startswith("JointModelRUB"):
            return False
    lo, hi = np.asarray(robot.lower), np.asarray(robot.upper)
    return bool(np.all(np.abs(lo) < 1e300) and np.all(np.abs(hi) < 1e300))


def random_states(robot, samples: int, seed: int, acc_range: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, q_d, q_dd) arrays (samples, n) within the robot's position and velocity limits.

    The configurations are those of ``samples`` successive ``robot.random_configuration(rng)`` calls;
    when each call is a single uniform draw (see :func:`_uniform_configurations`) they are drawn in
    one vectorised call, which consumes the generator identically (same numbers, same order)."""
    rng = np.random.default_rng(seed)
    if _uniform_configurations(robot):
        q = rng.uniform(robot.lower, robot.upper, size=(samples, robot.nq))
    else:
        q = np.stack([robot.random_configuration(rng) for _ in range(samples)])
    vmax = np.where(np.isfinite(robot.velocity_limit) & (robot.velocity_limit > 0), robot.velocity_limit, 1.0)
    v = rng.uniform(-vmax, vmax, size=(samples, robot.nv))
    a = rng.uniform(-acc_range, acc_range, size=(samples, robot.nv))
    return q, v, a


def _joint_stats(tau: np.ndarray, ref: np.ndarray, names: list[str], near_zero: float) -> list[dict]:
    err = np.abs(tau - ref)
    with np.errstate(divide="ignore", invalid="ignore"):
        pct = 100.0 * err / np.abs(ref)
    rms = np.sqrt(np.mean(ref**2, axis=0))
    out = []
    for j, name in enumerate(names):
        small = np.abs(ref[:, j]) < near_zero
        p = pct[:, j]
        out.append({
            "name": name,
            "mean_pct_error": float(np.mean(p)),
            "std_pct_error": float(np.std(p)),
            "max_abs_error": float(err[:, j].max()),
            "median_pct_error": float(np.median(p)),
            "max_pct_error": float(np.max(p)),
            "near_zero_samples": int(small.sum()),
            "mean_pct_error_excluding_near_zero": float(np.mean(p[~small])) if (~small).any() else None,
            "max_abs_error_over_rms_torque_pct": float(100.0 * err[:, j].max() / rms[j]) if rms[j] > 0 else None,
            "rms_torque": float(rms[j]),
        })
    return out


def _figures(out: Path, joints: list[dict], times: dict) -> list[str]:
    plt = pyplot()
    names = [j["name"] for j in joints]
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(8, 3.6))
    mean = np.array([j["mean_pct_error"] for j in joints])
    std = np.array([j["std_pct_error"] for j in joints])
    ax.bar(x, mean, yerr=std, capsize=4, color="tab:blue", label="mean (s.d.) of (6.5)")
    ax.plot(x, [j["median_pct_error"] for j in joints], "k_", markersize=18, label="median")
    ax.set_yscale("log")
    ax.set_xticks(x, [f"$q_{k + 1}$" for k in x])
    ax.set_ylabel("percentage error [%]")
    ax.set_title("DQGP vs RNEA torques (Fig. 6.20)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fig6_20_error.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 3.6))
    labels = ["DQGP\nsingle-shot", "DQGP\nbatched", "RNEA"]
    vals = [times["dqgp"]["mean"], times["dqgp_batched"]["per_sample"], times["rnea"]["mean"]]
    errs = [times["dqgp"]["std"], 0.0, times["rnea"]["std"]]
    bars = ax.bar(labels, vals, yerr=errs, capsize=4, color=["tab:blue", "tab:cyan", "tab:gray"])
    # linear bars, each labelled with its value: on log-scale bars a 2.5 µs bar next to a 100 µs one looked empty
    ax.bar_label(bars, labels=[f"{v:.3g} µs" for v in vals], padding=3, fontsize=9)
    ax.set_ylim(0, 1.15 * max(v + e for v, e in zip(vals, errs)))
    ax.set_ylabel("time per sample [µs]")
    ax.set_title("Mean (s.d.) computation time (Fig. 6.21)")
    fig.tight_layout()
    fig.savefig(out / "fig6_21_time.png", dpi=120)
    plt.close(fig)
    return ["fig6_20_error.png", "fig6_21_time.png"]


def _markdown(res: dict) -> str:
    lines = [
        f"# DQGP accuracy vs RNEA — {res['robot']} ({res['samples']} samples, seed {res['seed']})",
        "",
        "Percentage relative error (6.5) of the DQGP torques against `pinocchio.rnea`; "
        f"samples with |tau_RNEA| < {res['near_zero_threshold']} N m are counted as near zero "
        "(their relative error is included in mean/s.d. but is meaningless there).",
        "",
        "| joint | mean % | s.d. % | median % | max abs [N m] | near-zero samples | mean % w/o near-zero | max abs / RMS % |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for j in res["joints"]:
        ex = j["mean_pct_error_excluding_near_zero"]
        rr = j["max_abs_error_over_rms_torque_pct"]
        lines.append(f"| {j['name']} | {j['mean_pct_error']:.3g} | {j['std_pct_error']:.3g} | {j['median_pct_error']:.3g} | "
                     f"{j['max_abs_error']:.3g} | {j['near_zero_samples']} | {'-' if ex is None else f'{ex:.3g}'} | "
                     f"{'-' if rr is None else f'{rr:.3g}'} |")
    t = res["time_us"]
    lines += [
        "",
        "| method | time per sample [us] |",
        "|---|---|",
        f"| DQGP single-shot (M, C, g, tau; {t['dqgp']['count']} calls) | {t['dqgp']['mean']:.1f} ± {t['dqgp']['std']:.1f} "
        f"(median {t['dqgp']['median']:.1f}) |",
        f"| DQGP batched ({res['samples']} samples in one call) | {t['dqgp_batched']['per_sample']:.2f} |",
        f"| RNEA (pinocchio, per call) | {t['rnea']['mean']:.2f} ± {t['rnea']['std']:.2f} (median {t['rnea']['median']:.2f}) |",
        "",
        f"Wall time of the whole report: {res['wall_s']:.2f} s ({res['compute_s']:.2f} s before the figures). "
        f"BLAS single-threaded: {res['blas_single_threaded']}.",
        "",
        "![error](fig6_20_error.png) ![time](fig6_21_time.png)",
        "",
    ]
    return "\n".join(lines)


def run_accuracy(robot: str = "panda", samples: int = 10000, seed: int = 0, out: str | os.PathLike = "runs/accuracy",
                 *, acc_range: float = 10.0, near_zero: float = 1e-3, timing_samples: int = 1000,
                 figures: bool = True, verbose: bool = True) -> dict:
    """Write DIR/report.md, DIR/report.json and Fig. 6.20-6.21; return the report dict.

    CLI: ``wbcvfi accuracy [--robot R] [--samples N] [--seed S] [--out DIR]``. Keyword-only
    options: ``acc_range`` (|q_dd| bound), ``near_zero`` (N m threshold of the near-zero count),
    ``timing_samples`` (states timed single-shot), ``figures``, ``verbose`` (status line).
    """
    t_start = time.perf_counter()
    outdir = prepare_out(out)
    rob = load_robot(robot)
    model, data = rob.model, rob.model.createData()
    q, v, a = random_states(rob, int(samples), seed, acc_range)
    status = Status("accuracy", 3) if verbose else None
    with single_threaded_blas() as single:
        dyn = DQGP(model)
        dyn.terms(q[:64], v[:64], a[:64])  # warm-up
        t0 = time.perf_counter()
        tau = dyn.terms(q, v, a).tau
        batched = (time.perf_counter() - t0) / len(q) * 1e6
        if status:
            status.update(1, "DQGP batched done")
        ref = np.empty_like(tau)
        t_rnea = np.empty(len(q))
        clock = time.perf_counter
        for k in range(len(q)):
            t0 = clock()
            ref[k] = pin.rnea(model, data, q[k], v[k], a[k])
            t_rnea[k] = clock() - t0
        if status:
            status.update(2, "RNEA done")
        ks = iter(range(10**9))
        nt = min(int(timing_samples), len(q))

        def one() -> None:
            k = next(ks) % nt
            dyn.terms(q[k], v[k], a[k])

        t_dq = time_calls(one, nt, warmup=20)
        if status:
            status.update(3, "single-shot timing done")
    names = [str(n) for n in list(model.names)[1:]]
    times = {"dqgp": {**stats(t_dq), "count": nt}, "dqgp_batched": {"per_sample": batched},
             "rnea": {**stats(t_rnea * 1e6), "count": len(q)}}
    compute_s = time.perf_counter() - t_start
    res = {
        "robot": robot, "samples": int(samples), "seed": int(seed), "acc_range": acc_range,
        "near_zero_threshold": near_zero, "joints": _joint_stats(tau, ref, names, near_zero),
        "max_abs_error": float(np.abs(tau - ref).max()), "time_us": times,
        "blas_single_threaded": bool(single), "figures": [],
    }
    if figures:
        res["figures"] = _figures(outdir, res["joints"], times)
    res["compute_s"] = compute_s
    res["wall_s"] = time.perf_counter() - t_start
    (outdir / "report.md").write_text(_markdown(res))
    return write_json(outdir / "report.json", res)
