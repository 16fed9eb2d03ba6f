"""Cost model report (thesis §5.5, Tables 5.2-5.4) and a scaling benchmark over n-DOF chains.

For chains n = 2 ... 50 (``load_robot("chain", n=n)``) the median wall time per call of the DQGP
(M, C, g and tau of one state; single-shot and, per sample, batched) is measured next to
Pinocchio's RNEA and CRBA in the same run, and the growth exponent p of t ~ n^p is fitted by least
squares on log t vs log n over n >= ``fit_from``. The operation counts of Table 5.4 are tabulated and
plotted beside them (their exponents: 3 for the DQGP, 1 for the recursive algorithms).
"""

from __future__ import annotations

import os
import time

import numpy as np
import pinocchio as pin

from wbcvfi.dynamics import DQGP
from wbcvfi.dynamics.cost import table_5_2, table_5_3, table_5_4
from wbcvfi.reports._common import Status, prepare_out, pyplot, single_threaded_blas, time_calls, write_json
from wbcvfi.robots import load_robot

__all__ = ["run_cost", "DEFAULT_SIZES"]

DEFAULT_SIZES = (2, 3, 4, 6, 8, 12, 16, 20, 25, 30, 40, 50)


def _exponent(n: np.ndarray, t: np.ndarray, fit_from: int) -> float:
    sel = n >= fit_from
    if sel.sum() < 2:
        sel = np.ones_like(n, dtype=bool)
    return float(np.polyfit(np.log(n[sel]), np.log(t[sel]), 1)[0])


def _time_chain(n: int, calls: int, batch: int, rng: np.random.Generator) -> dict[str, float]:
    robot = load_robot("chain", n=n)
    m, d = robot.model, robot.model.createData()
    q = np.stack([robot.random_configuration(rng) for _ in range(batch)])
    v, a = rng.normal(size=(batch, n)), rng.normal(size=(batch, n))
    dyn = DQGP(m)
    out = {
        "dqgp": float(np.median(time_calls(lambda: dyn.terms(q[0], v[0], a[0]), calls, warmup=5))),
        "rnea": float(np.median(time_calls(lambda: pin.rnea(m, d, q[0], v[0], a[0]), calls, warmup=5))),
        "crba": float(np.median(time_calls(lambda: pin.crba(m, d, q[0]), calls, warmup=5))),
    }
    dyn.terms(q, v, a)
    reps = []
    for _ in range(3):
        t0 = time.perf_counter()
        dyn.terms(q, v, a)
        reps.append((time.perf_counter() - t0) / batch * 1e6)
    out["dqgp_batched_per_sample"] = float(np.median(reps))
    return out


def _log_axes(ax, sizes: np.ndarray) -> None:
    """Log-log axes with readable ticks: n at the measured sizes (plain integers), y at powers of ten
    only (matplotlib's default writes "2x10^0 3x10^0 ..." on top of each other on a short log axis)."""
    from matplotlib.ticker import FixedLocator, LogFormatterSciNotation, NullFormatter, NullLocator

    ax.xaxis.set_major_locator(FixedLocator([float(n) for n in sizes]))
    ax.xaxis.set_major_formatter(lambda value, pos: f"{value:.0f}")
    ax.xaxis.set_minor_locator(NullLocator())
    ax.yaxis.set_major_formatter(LogFormatterSciNotation())
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.grid(True, which="major", alpha=0.3)


def _figure(outdir, sizes: np.ndarray, times: dict, ops: dict, exps: dict) -> str:
    plt = pyplot()
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4))
    styles = {"dqgp": "o-", "dqgp_batched_per_sample": "s--", "rnea": "^-", "crba": "v-"}
    for key, st in styles.items():
        ax.loglog(sizes, times[key], st, label=f"{key} (p = {exps[key]:.2f})")
    _log_axes(ax, sizes)
    ax.set_xlabel("n (DOF)")
    ax.set_ylabel("time per call [µs]")
    ax.set_title("measured (median)")
    ax.legend(fontsize=7)
    for name, vals in ops.items():
        bx.loglog(sizes, vals, label=name)
    _log_axes(bx, sizes)
    bx.set_xlabel("n (DOF)")
    bx.set_ylabel("multiplications + additions [operations]")
    bx.set_title("operation counts (Table 5.4)")
    bx.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(outdir / "cost_scaling.png", dpi=110)
    plt.close(fig)
    return "cost_scaling.png"


def run_cost(out: str | os.PathLike = "runs/cost", *, sizes: tuple[int, ...] = DEFAULT_SIZES, calls: int = 200,
             batch: int = 256, fit_from: int = 8, seed: int = 0, figures: bool = True, verbose: bool = True) -> dict:
    """Write DIR/report.md, DIR/report.json and cost_scaling.png; return the report dict.

    CLI (suggested): ``wbcvfi cost [--out DIR]``. Keyword-only options: ``sizes`` (chain DOFs),
    ``calls`` (single-shot calls timed per size), ``batch`` (samples of the batched call),
    ``fit_from`` (smallest n of the exponent fit), ``seed``, ``figures``, ``verbose``.
    """
    outdir = prepare_out(out)
    rng = np.random.default_rng(seed)
    ns = np.array(sorted(set(int(n) for n in sizes)))
    status = Status("cost", len(ns)) if verbose else None
    rows = []
    with single_threaded_blas():
        for k, n in enumerate(ns):
            rows.append({"n": int(n), **_time_chain(int(n), calls, batch, rng)})
            if status:
                status.update(k + 1, f"n = {n}: DQGP {rows[-1]['dqgp']:.0f} us, RNEA {rows[-1]['rnea']:.1f} us")
    keys = ("dqgp", "dqgp_batched_per_sample", "rnea", "crba")
    times = {key: np.array([r[key] for r in rows]) for key in keys}
    exps = {key: _exponent(ns, times[key], fit_from) for key in keys}
    ops = {name: np.array([table_5_4(int(n))[name].mult + table_5_4(int(n))[name].add for n in ns])
           for name in table_5_4(2)}
    op_exps = {name: _exponent(ns, vals, fit_from) for name, vals in ops.items()}
    tables = {int(n): {"table_5_2": {k: v.as_dict() for k, v in table_5_2(int(n)).items()},
                       "table_5_3": {k: v.as_dict() for k, v in table_5_3(int(n)).items()},
                       "table_5_4": {k: v.as_dict() for k, v in table_5_4(int(n)).items()}} for n in ns}
    res = {"sizes": ns, "timings_us": rows, "growth_exponents": exps, "op_count_exponents": op_exps,
           "fit_from": fit_from, "op_counts": tables, "figures": []}
    if figures:
        res["figures"] = [_figure(outdir, ns, times, ops, exps)]
    lines = ["# DQGP cost: operation counts (Tables 5.2-5.4) and measured scaling on n-DOF chains", "",
             "| n | DQGP single [us] | DQGP batched / sample [us] | RNEA [us] | CRBA [us] | DQGP mult (5.4) | DQGP add (5.4) |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        c = table_5_4(r["n"])["DQGP (this thesis)"]
        lines.append(f"| {r['n']} | {r['dqgp']:.1f} | {r['dqgp_batched_per_sample']:.2f} | {r['rnea']:.2f} | {r['crba']:.2f} | "
                     f"{c.mult:.0f} | {c.add:.0f} |")
    lines += ["", f"Fitted growth exponents (t ~ n^p, n >= {fit_from}): "
              + ", ".join(f"{k} {v:.2f}" for k, v in exps.items()),
              "Operation-count exponents: " + ", ".join(f"{k} {v:.2f}" for k, v in op_exps.items()), "",
              "![scaling](cost_scaling.png)", ""]
    (outdir / "report.md").write_text("\n".join(lines))
    return write_json(outdir / "report.json", res)
