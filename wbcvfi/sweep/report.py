"""The report of a sweep: ``report.md``, ``report.json`` and figures from its table of rows.

Per case, over the samples that ran (status ok): the rates of (a) a violation beyond the tolerance
(the largest ``max_violation`` of the reported constraints' rows > ``report.tolerance``), (b) a
collision of the real geometry, (c) at least one step with a relaxed row, (d) at least one step of safety braking (the safety rows
could not all hold: the engine gave up the task and minimised their violation), each with its 95 % Wilson
score interval; the distribution of the safety margin min(d − d_safe) (the smallest over the
reported distance constraints) and the margin against the obstacle's peak speed and the gains; the
percentiles of the per-sample step times; and, for grid sweeps, a heat map of the violation rate.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from wbcvfi.sweep.spec import SweepSpec

__all__ = ["wilson_interval", "derive", "summarise", "write_report"]

Z95 = 1.959963984540054  # standard normal quantile of 0.975

#: Units of common experiment keys (by their last component), for axis labels.
UNITS = {"eta_p": "1/s²", "eta_d": "1/s", "eta": "1/s", "d_safe": "m", "kp": "1/s²", "kd": "1/s",
         "omega": "rad/s", "a": "m/s", "b": "m", "radius": "m", "duration": "s", "dt": "s"}


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n (default 95 %); (nan, nan) for n = 0."""
    if n <= 0:
        return math.nan, math.nan
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z / den * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def _columns(df: pd.DataFrame, prefix: str, names: list[str] | None) -> list[str]:
    cols = [c for c in df.columns if c.startswith(prefix)]
    return [c for c in cols if c[len(prefix):] in names] if names else cols


def derive(df: pd.DataFrame, spec: SweepSpec) -> pd.DataFrame:
    """Add ``margin`` [m], ``violation`` and ``initial_violation`` (at t = 0) [m or rad] and ``violated``
    (violation > tolerance), each over the reported constraints."""
    names = spec.report.get("constraints")
    out = df.copy()
    margins = _columns(out, "margin:", spec.report.get("margin") or names)
    viols = _columns(out, "max_violation:", names)
    out["margin"] = out[margins].astype(float).min(axis=1, skipna=True) if margins else np.nan
    out["violation"] = out[viols].astype(float).max(axis=1, skipna=True) if viols else np.nan
    out["violation_of"] = (out[viols].astype(float).fillna(-1.0).idxmax(axis=1).str.split(":", n=1).str[1]
                           if viols else None)
    starts = _columns(out, "initial_violation:", names)
    out["initial_violation"] = out[starts].astype(float).max(axis=1, skipna=True) if starts else np.nan
    ok = out["status"] == "ok"
    out["violated"] = (out["violation"] > spec.report["tolerance"]).where(ok, None)
    return out


def _rate(mask: pd.Series) -> dict[str, Any]:
    m = mask.astype(bool)
    k, n = int(m.sum()), int(len(m))
    lo, hi = wilson_interval(k, n)
    return {"k": k, "n": n, "rate": k / n if n else math.nan, "ci95": [lo, hi]}


def _pct(x: pd.Series, qs: tuple[float, ...]) -> dict[str, float]:
    x = x.dropna().astype(float)
    return {f"p{q:g}": float(np.percentile(x, q)) if len(x) else math.nan for q in qs}


def summarise(df: pd.DataFrame, spec: SweepSpec) -> dict[str, Any]:
    """The numbers of the report (as written to report.json)."""
    df = derive(df, spec)
    out: dict[str, Any] = {"sweep": spec.name, "file": spec.file, "tolerance": spec.report["tolerance"],
                           "samples_total": spec.total, "samples_recorded": int(df["sample"].nunique()), "cases": {}}
    if "draw" in df:  # samples whose first draws the sweep file's accept: rejected
        redrawn = df[df["draw"].fillna(0) > 0].groupby("sample")["draw"].first()
        out["redrawn"] = {"samples": int(len(redrawn)), "rejected_draws": int(redrawn.sum()),
                          "accept": dict(spec.accept) if spec.accept else None}
    speed = f"speed:{spec.report['speed_of']}" if spec.report.get("speed_of") else None
    for case in spec.cases:
        d = df[df["case"] == case]
        ok = d[d["status"] == "ok"]
        c: dict[str, Any] = {"ran": int(len(ok)), "error": int((d["status"] == "error").sum()),
                             "failed": int((d["status"] == "failed").sum())}
        if len(ok):
            c["violation"] = _rate(ok["violated"])
            c["collision"] = _rate(ok["collided"])
            c["relaxed"] = _rate(ok["relaxed_steps"] > 0)
            c["unsafe_at_start"] = _rate(ok["initial_violation"] > spec.report["tolerance"])
            c["braking"] = _rate(ok["braking_steps"].fillna(0) > 0) if "braking_steps" in ok else None
            c["lemma_broken"] = _rate(ok["lemma_ok"] == False) if ok["lemma_ok"].notna().any() else None  # noqa: E712
            c["margin_m"] = {"min": float(ok["margin"].min()), **_pct(ok["margin"], (1, 5, 50))}
            c["violation_max"] = float(ok["violation"].max())
            c["step_us_median"] = _pct(ok["step_us_median"], (50, 90, 99))
            c["step_us_p90"] = _pct(ok["step_us_p90"], (50, 90, 99))
            bad = ok[(ok["violated"] == True) | ok["collided"]].sort_values("violation", ascending=False)  # noqa: E712
            keep = ["sample", "seed", "margin", "violation", "violation_of", "collided", "relaxed_steps", "collision_pair"]
            keep += ["braking_steps"] if "braking_steps" in ok else []
            keep += [speed] if speed and speed in ok else []
            c["worst"] = bad[keep].head(10).to_dict("records")
        errs = d[d["status"] != "ok"]
        c["errors"] = errs.groupby("error")["sample"].apply(lambda s: sorted(int(x) for x in s)).to_dict() if len(errs) else {}
        out["cases"][case] = c
    hm = spec.report.get("heatmap")
    if hm:
        out["heatmap"] = _heat(df, spec, hm)
    return out


def _heat(df: pd.DataFrame, spec: SweepSpec, hm: dict[str, Any]) -> dict[str, Any]:
    d = df[(df["case"] == hm["case"]) & (df["status"] == "ok")]
    grid = dict(spec.grid)
    xs, ys = grid[hm["x"]], grid[hm["y"]]
    col = {k: ("p:" if k in spec.parameters else "v:") + k for k in (hm["x"], hm["y"])}
    rate = np.full((len(ys), len(xs)), np.nan)
    count = np.zeros((len(ys), len(xs)), int)
    for i, y in enumerate(ys):
        for j, x in enumerate(xs):
            cell = d[np.isclose(d[col[hm["x"]]].astype(float), x) & np.isclose(d[col[hm["y"]]].astype(float), y)]
            count[i, j] = len(cell)
            if len(cell):
                rate[i, j] = float(cell["violated"].astype(bool).mean())
    return {"x": hm["x"], "y": hm["y"], "case": hm["case"], "x_values": list(xs), "y_values": list(ys),
            "violation_rate": rate.tolist(), "samples": count.tolist()}


def _unit(key: str) -> str:
    return UNITS.get(key.rsplit(".", 1)[-1], "as in the experiment file")


def _figures(df: pd.DataFrame, spec: SweepSpec, summary: dict[str, Any], out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = df[df["status"] == "ok"]
    tol_mm = 1e3 * spec.report["tolerance"]
    files = []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        files.append(name)

    if ok["margin"].notna().any():
        fig, ax = plt.subplots(figsize=(7, 4))
        vals = 1e3 * ok["margin"].dropna()
        bins = np.linspace(vals.min(), vals.max(), 40) if vals.max() > vals.min() else 10
        for case in spec.cases:
            m = 1e3 * ok.loc[ok["case"] == case, "margin"].dropna()
            ax.hist(m, bins=bins, alpha=0.5, label=f"{case} (n={len(m)})")
        ax.axvline(0.0, color="k", lw=1)
        ax.axvline(-tol_mm, color="r", ls="--", lw=1, label=f"-tolerance ({tol_mm:g} mm)")
        ax.set(xlabel="safety margin min(d − d_safe) [mm]", ylabel="samples [count]", title="Margin per case")
        ax.legend()
        save(fig, "margin_hist.png")
    speed = f"speed:{spec.report['speed_of']}" if spec.report.get("speed_of") else None
    if speed and speed in ok and ok["margin"].notna().any():
        fig, ax = plt.subplots(figsize=(7, 4))
        for case in spec.cases:
            c = ok[ok["case"] == case]
            ax.scatter(c[speed], 1e3 * c["margin"], s=10, alpha=0.6, label=case)
        ax.axhline(0.0, color="k", lw=1)
        ax.set(xlabel=f"peak speed of {spec.report['speed_of']} [m/s]", ylabel="margin min(d − d_safe) [mm]",
               title="Margin vs obstacle speed")
        ax.legend()
        save(fig, "margin_vs_speed.png")
    gains = [g for g in spec.report.get("gains") or [] if f"p:{g}" in ok]
    if gains and ok["margin"].notna().any():
        fig, axes = plt.subplots(1, len(gains), figsize=(5 * len(gains), 4), squeeze=False)
        for ax, g in zip(axes[0], gains):
            for case in spec.cases:
                c = ok[ok["case"] == case]
                ax.scatter(c[f"p:{g}"].astype(float), 1e3 * c["margin"], s=10, alpha=0.6, label=case)
            ax.axhline(0.0, color="k", lw=1)
            ax.set(xlabel=f"{g} [{_unit(g)}]", ylabel="margin min(d − d_safe) [mm]")
        axes[0][0].legend()
        fig.suptitle("Margin vs gains")
        save(fig, "margin_vs_gains.png")
    if ok["step_us_median"].notna().any():
        fig, ax = plt.subplots(figsize=(7, 4))
        data = [ok.loc[ok["case"] == c, "step_us_median"].dropna() for c in spec.cases]
        ax.boxplot(data, whis=(1, 99))
        ax.set_xticks(range(1, len(spec.cases) + 1), spec.cases)
        ax.set(xlabel="case", ylabel="median control step per sample [µs]", title="Step time (whiskers p1-p99)")
        save(fig, "step_times.png")
    if "heatmap" in summary:
        save(*_heat_figure(summary["heatmap"], spec, plt))
    return files


def _edges(v: list[float]) -> np.ndarray:
    v = np.asarray(sorted(v), float)
    if len(v) == 1:
        return np.array([v[0] * 0.9, v[0] * 1.1]) if v[0] else np.array([-0.5, 0.5])
    logs = np.all(v > 0) and np.allclose(np.diff(np.log(v)), np.diff(np.log(v))[0])
    w = np.log(v) if logs else v
    mid = (w[1:] + w[:-1]) / 2
    e = np.concatenate([[w[0] - (mid[0] - w[0])], mid, [w[-1] + (w[-1] - mid[-1])]])
    return np.exp(e) if logs else e


def _heat_figure(h: dict[str, Any], spec: SweepSpec, plt: Any) -> tuple[Any, str]:
    fig, ax = plt.subplots(figsize=(7, 5.5))
    xs, ys = np.asarray(h["x_values"], float), np.asarray(h["y_values"], float)
    rate = np.asarray(h["violation_rate"], float)
    ix, iy = np.argsort(xs), np.argsort(ys)
    mesh = ax.pcolormesh(_edges(list(xs)), _edges(list(ys)), rate[np.ix_(iy, ix)], cmap="Reds", vmin=0, vmax=1)
    fig.colorbar(mesh, ax=ax, label=f"violation rate (> {1e3 * spec.report['tolerance']:g} mm) [fraction]")
    for i, y in enumerate(ys):
        for j, x in enumerate(xs):
            if not math.isnan(rate[i, j]):
                ax.text(x, y, f"{rate[i, j]:.2f}", ha="center", va="center", fontsize=7,
                        color="white" if rate[i, j] > 0.5 else "black")
    if spec.report["heatmap"].get("boundary") == "lemma_4_1":
        xe = np.geomspace(max(xs.min(), 1e-9) * 0.8, xs.max() * 1.2, 200) if np.all(xs > 0) else np.linspace(xs.min(), xs.max(), 200)
        if h["x"].endswith("eta_p"):  # eta_d^2 = 4 eta_p  <=>  eta_d = 2 sqrt(eta_p)
            ax.plot(xe, 2.0 * np.sqrt(np.clip(xe, 0, None)), "b-", lw=2, label="Lemma 4.1 boundary η_d² = 4 η_p (inside: above)")
        else:
            ax.plot(xe, xe ** 2 / 4.0, "b-", lw=2, label="Lemma 4.1 boundary η_d² = 4 η_p (inside: below)")
        ax.legend(loc="upper left")
    e1, e2 = _edges(list(xs)), _edges(list(ys))
    ax.set_xlim(e1[0], e1[-1]), ax.set_ylim(e2[0], e2[-1])
    for axis, vals, setter in (("x", xs, ax.set_xscale), ("y", ys, ax.set_yscale)):
        if np.all(vals > 0) and len(vals) > 2 and np.allclose(np.diff(np.log(np.sort(vals))), np.diff(np.log(np.sort(vals)))[0]):
            setter("log")
    ax.set(xlabel=f"{h['x']} [{_unit(h['x'])}]", ylabel=f"{h['y']} [{_unit(h['y'])}]",
           title=f"Violation rate of case {h['case']} over the gain grid")
    return fig, "violation_heatmap.png"


def _fmt_rate(r: dict[str, Any] | None) -> str:
    if not r:
        return "–"
    lo, hi = r["ci95"]
    return f"{r['k']}/{r['n']} = {100 * r['rate']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


def _markdown(s: dict[str, Any], spec: SweepSpec, figures: list[str]) -> str:
    tol = s["tolerance"]
    L = [f"# Sweep {spec.name}", "", spec.description.strip(), "",
         f"Sweep file `{spec.file}`, base experiment `{spec.base_file}`, seed {spec.seed}: "
         f"{s['samples_recorded']} of {s['samples_total']} samples recorded, cases {', '.join(spec.cases)}."
         + (f" Accepted only if case {spec.accept['lemma_4_1']} starts inside Lemma 4.1's conditions: "
            f"{s['redrawn']['samples']} samples redrawn ({s['redrawn']['rejected_draws']} draws rejected)."
            if spec.accept and spec.accept.get("lemma_4_1") and "redrawn" in s else ""), "",
         f"## Rates (95 % Wilson intervals; violation: a row past its bound by more than {tol:g} m or rad)", "",
         "| case | ran | violation > tol | collision | relaxed steps | safety braking | violated at t=0 | "
         "Lemma 4.1 broken at t=0 | error | failed |", "|---|---|---|---|---|---|---|---|---|---|"]
    for case, c in s["cases"].items():
        L.append(f"| {case} | {c['ran']} | {_fmt_rate(c.get('violation'))} | {_fmt_rate(c.get('collision'))} | "
                 f"{_fmt_rate(c.get('relaxed'))} | {_fmt_rate(c.get('braking'))} | {_fmt_rate(c.get('unsafe_at_start'))} | "
                 f"{_fmt_rate(c.get('lemma_broken'))} | {c['error']} | {c['failed']} |")
    L += ["", "## Safety margin min(d − d_safe) [mm] and largest violation", "",
          "| case | min | p1 | p5 | median | largest violation [mm] |", "|---|---|---|---|---|---|"]
    for case, c in s["cases"].items():
        if "margin_m" in c:
            m = c["margin_m"]
            L.append(f"| {case} | {1e3 * m['min']:.2f} | {1e3 * m['p1']:.2f} | {1e3 * m['p5']:.2f} | "
                     f"{1e3 * m['p50']:.2f} | {1e3 * c['violation_max']:.3f} |")
    L += ["", "## Step time per sample [µs] (percentiles over samples)", "",
          "| case | median step p50 | p90 | p99 | p90 step p50 | p90 | p99 |", "|---|---|---|---|---|---|---|"]
    for case, c in s["cases"].items():
        if "step_us_median" in c:
            a, b = c["step_us_median"], c["step_us_p90"]
            L.append(f"| {case} | {a['p50']:.0f} | {a['p90']:.0f} | {a['p99']:.0f} | {b['p50']:.0f} | {b['p90']:.0f} | {b['p99']:.0f} |")
    L += ["", "## Samples past the tolerance or colliding (worst 10 per case; rerun one with its index)", ""]
    for case, c in s["cases"].items():
        worst = c.get("worst") or []
        L.append(f"- **{case}**: " + ("none" if not worst else ", ".join(
            f"sample {w['sample']} (violation {1e3 * w['violation']:.2f} mm of {w['violation_of']}, collided "
            f"{w['collided']}{' (' + str(w['collision_pair']) + ')' if w['collided'] else ''}, relaxed steps "
            f"{w['relaxed_steps']}, braking steps {w.get('braking_steps', '–')})" for w in worst)))
    errs = {case: c["errors"] for case, c in s["cases"].items() if c["errors"]}
    if errs:
        L += ["", "## Errors and failures", ""]
        for case, e in errs.items():
            for msg, samples in e.items():
                L.append(f"- {case}: {len(samples)} sample(s) {samples[:10]}{' ...' if len(samples) > 10 else ''}: `{msg}`")
    if "heatmap" in s:
        h = s["heatmap"]
        L += ["", f"## Violation rate of {h['case']} over {h['y']} (rows) x {h['x']} (columns)", "",
              "| " + h["y"] + " \\ " + h["x"] + " | " + " | ".join(f"{x:g}" for x in h["x_values"]) + " |",
              "|---|" + "---|" * len(h["x_values"])]
        for y, row in zip(h["y_values"], h["violation_rate"]):
            L.append(f"| {y:g} | " + " | ".join("–" if v is None or math.isnan(v) else f"{v:.2f}" for v in row) + " |")
    L += ["", "## Figures", ""] + [f"![{f}]({f})" for f in figures]
    return "\n".join(L) + "\n"


def write_report(spec: SweepSpec, df: pd.DataFrame, out: str | Path) -> Path:
    """Write report.md, report.json and the figures into ``out``; returns the report.md path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    d = derive(df, spec)
    s = summarise(df, spec)
    figures = _figures(d, spec, s, out)
    (out / "report.json").write_text(json.dumps(s, indent=2, default=lambda x: x.item() if hasattr(x, "item") else str(x)))
    (out / "report.md").write_text(_markdown(s, spec, figures))
    return out / "report.md"
