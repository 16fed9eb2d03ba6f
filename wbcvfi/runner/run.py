"""``wbcvfi run``: every case of an experiment file, then metrics.json, timeseries.npz, figures, replay.html."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from wbcvfi.errors import UnknownNameError
from wbcvfi.runner.config import expand_cases, load_experiment
from wbcvfi.runner.loop import CaseResult, run_case
from wbcvfi.sim import Recorder

__all__ = ["run_experiment", "write_outputs"]


def run_experiment(
    path: str | Path,
    *,
    out: str | Path | None = None,
    cases: list[str] | None = None,
    view: bool = False,
    figures: bool = True,
    replay: bool = True,
    progress: Any = sys.stderr,
) -> dict[str, Any]:
    """Run the cases of an experiment (all, or those named) and write the outputs to ``out``.

    ``out`` defaults to ``runs/<experiment>/``. Returns the metrics dictionary (as written to metrics.json).
    """
    cfg = load_experiment(path)
    expanded = expand_cases(cfg, file=str(path))
    if cases:
        bad = [c for c in cases if c not in expanded]
        if bad:
            raise UnknownNameError("case", bad[0], expanded, where=str(path))
        expanded = {c: expanded[c] for c in cases}
    out_dir = Path(out) if out is not None else Path("runs") / cfg["experiment"]
    out_dir.mkdir(parents=True, exist_ok=True)
    live = None
    if view:
        from wbcvfi.viz.live import LiveSession
        from wbcvfi.robots import load_robot

        live = LiveSession(load_robot(cfg["robot"]))  # prints its URL
    results: dict[str, CaseResult] = {}
    try:
        for name, case_cfg in expanded.items():
            hook = None
            if live is not None:
                hook = _live_hook(live, case_cfg["time"]["dt"])
            results[name] = run_case(case_cfg, progress=progress, on_step=hook)
    finally:
        if live is not None:
            live.close()
    return write_outputs(cfg, expanded, results, out_dir, figures=figures, replay=replay)


def _live_hook(live: Any, dt: float) -> Any:
    every = max(1, int(round(1.0 / 30.0 / dt)))
    state = {"k": 0}

    def hook(t: float, q: np.ndarray, scene: Any) -> None:
        if state["k"] % every == 0:
            live.display(q)
            for name, (obs, spec) in scene.obstacles.items():
                if spec.get("shape") and hasattr(obs, "position"):
                    live.set_obstacle(name, spec["shape"], obs.position(t)[0])
        state["k"] += 1

    return hook


def write_outputs(cfg: dict[str, Any], expanded: dict[str, dict[str, Any]], results: dict[str, CaseResult],
                  out_dir: Path, *, figures: bool = True, replay: bool = True) -> dict[str, Any]:
    """metrics.json, timeseries.npz, figures and replay.html of finished cases."""
    metrics = {
        "experiment": cfg["experiment"],
        "robot": cfg["robot"],
        "description": cfg.get("description", ""),
        "config": str(cfg.get("_file", "")),
        "cases": {name: r.metrics for name, r in results.items()},
        "rows": {nm: {"unit": u, "bound": results[next(iter(results))].row_bounds.get(nm)}
                 for nm, u in next(iter(results.values())).row_units.items()} if results else {},
        "enforced": {name: expanded[name]["enforced"] for name in results},
        "obstacles": _obstacle_specs(cfg),
        "dt": cfg["time"]["dt"],
    }
    Recorder.save_npz(str(out_dir / "timeseries.npz"), {name: r.signals for name, r in results.items()})
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    if figures:
        from wbcvfi.runner.figures import experiment_figures

        metrics["figures"] = [str(p.name) for p in experiment_figures(cfg, results, out_dir)]
    (out_dir / "summary.md").write_text(_summary(metrics))
    if replay:
        _replay(cfg, out_dir)
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics


def _summary(metrics: dict[str, Any]) -> str:
    cases = metrics["cases"]
    lines = [f"# {metrics['experiment']}", "", metrics.get("description", ""), "",
             "| case | collided | task error (final) | control effort ∫‖u‖dt | step median (µs) |",
             "|---|---|---|---|---|"]
    for name, m in cases.items():
        lines.append(f"| {name} | {m['collided']} | {m['task_error_final']:.4g} | {m['control_effort']:.4g} | "
                     f"{m['step_time_us']['median']:.0f} |")
    if any("cdts_relative_drift" in m for m in cases.values()):
        lines += ["", "Largest drift of the CDTS relative pose from its initial value (held by the equality):", "",
                  "| case | translation (m) | rotation (rad) |", "|---|---|---|"]
        for name, m in cases.items():
            d = m.get("cdts_relative_drift") or {}
            lines.append(f"| {name} | {d.get('translation_m', float('nan')):.3g} | {d.get('rotation_rad', float('nan')):.3g} |")
    if any("phases" in m for m in cases.values()):
        lines += ["", "Phases (reached: its goal met; done: ran its time; stalled / failed: no success — a failed goal phase moves on to the next phase, any other ends the case):", "",
                  "| case | phases | task done |", "|---|---|---|"]
        for name, m in cases.items():
            steps = ", ".join(f"{p['name']} {p['outcome']} at {p['end']:.2f} s (‖e‖ {p['task_error_final']:.3g})"
                              for p in m.get("phases", []))
            lines.append(f"| {name} | {steps} | {m.get('task_done')} |")
    rows = list(metrics.get("rows", {}))
    key = "max_violation_enforced" if all("max_violation_enforced" in m for m in cases.values()) else "max_violation"
    if rows:
        what = "while enforced (phases)" if key == "max_violation_enforced" else "(m or rad; 0 = never past its bound)"
        lines += ["", f"Maximum violation per row {what}:", "",
                  "| row | " + " | ".join(cases) + " |", "|---|" + "---|" * len(cases)]
        for r in rows:
            lines.append(f"| {r} | " + " | ".join(f"{cases[c][key][r]:.3g}" for c in cases) + " |")
    return "\n".join(lines) + "\n"


def _obstacle_specs(cfg: dict[str, Any]) -> list[dict[str, Any]]:
    """Drawing specs (wbcvfi.viz.meshcat_scene) of the obstacles with a shape; moving ones are in the npz."""
    specs = []
    for name, spec in (cfg.get("obstacles") or {}).items():
        shape = spec.get("shape")
        if not shape:
            continue
        d: dict[str, Any] = {"name": name, "type": shape["type"]}
        if shape["type"] == "sphere":
            d["radius"] = shape["radius"]
        elif shape["type"] == "box":
            d["size"] = shape["size"]
        if spec["motion"]["type"] == "static":
            d["position"] = spec["motion"]["position"]
        specs.append(d)
    return specs


def _replay(cfg: dict[str, Any], out_dir: Path) -> None:
    from wbcvfi.viz.replay import write_run_replay

    write_run_replay(out_dir, title=cfg["experiment"])
