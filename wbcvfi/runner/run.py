"""``wbcvfi run``: every case of an experiment file, then metrics.json, timeseries.npz, figures, replay.html.

The output folder is checked before anything runs and written atomically (:mod:`wbcvfi.runner.outputs`):
a temporary sibling folder is filled and renamed into place, replacing an older run only then.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from wbcvfi.errors import QPError
from wbcvfi.runner.config import load_cases
from wbcvfi.runner.loop import CaseResult, run_case
from wbcvfi.runner.outputs import OutputStaging, check_output_dir, split_violations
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
    progress: Any = "stderr",
) -> dict[str, Any]:
    """Run the cases of an experiment (all, or those named) and write the outputs to ``out``.

    ``out`` defaults to ``runs/<experiment>/``. Returns the metrics dictionary (as written to metrics.json).
    Every check (configuration, robot names and limits, output folder) runs before the first step; an
    error or interruption before the outputs are complete leaves ``out`` as it was.
    ``progress``: a text stream for the progress lines, None for none; "stderr" is ``sys.stderr`` at call time.
    """
    if isinstance(progress, str) and progress == "stderr":
        progress = sys.stderr
    cfg, expanded = load_cases(path, cases)
    out_dir = Path(out) if out is not None else Path("runs") / cfg["experiment"]
    check_output_dir(out_dir)  # nothing is written there until write_outputs renames a complete run into place
    live = _start_live(cfg, list(expanded)) if view else None  # the viewer server ends on every exit path
    results: dict[str, CaseResult] = {}
    try:
        for name, case_cfg in expanded.items():
            hook = None
            if live is not None:
                hook = _live_hook(live, case_cfg["time"]["dt"], name)
            results[name] = _run_one(str(path), name, case_cfg, progress, hook)
        metrics = write_outputs(cfg, expanded, results, out_dir, figures=figures, replay=replay)
        if live is not None:
            live.hold()  # until Enter or Ctrl-C (no wait without a terminal)
    finally:
        if live is not None:
            live.close()
    return metrics


def _start_live(cfg: dict[str, Any], cases: list[str]) -> Any:
    """A live viewer of every case (side by side, the environment drawn, each labelled "robot: case").

    Waits for a browser when stdin is a terminal (Enter starts without one).
    """
    from wbcvfi.robots import load_robot
    from wbcvfi.viz.elements import environment_specs
    from wbcvfi.viz.live import LiveSession

    live = LiveSession(load_robot(cfg["robot"]), cases=cases, obstacles=environment_specs(cfg),
                       labels={c: f"{cfg['robot']}: {c}" for c in cases})  # prints its URL
    try:
        live.wait_for_browser_or_enter()
    except BaseException:
        live.close()
        raise
    return live


def _live_hook(live: Any, dt: float, case: str) -> Any:
    """``run_case`` step hook streaming ``case``'s configuration and moving obstacles at <= 30 Hz."""
    every = max(1, int(round(1.0 / 30.0 / dt)))
    state = {"k": 0}

    def hook(t: float, q: np.ndarray, scene: Any) -> None:
        if state["k"] % every == 0:
            live.display(q, case)
            drawn = live.cases[case].env
            for name, (obs, spec) in scene.obstacles.items():
                if name in drawn and hasattr(obs, "position") and spec["motion"]["type"] != "static":
                    live.update_obstacle(name, np.asarray(obs.position(t)[0], dtype=float), case)
        state["k"] += 1

    return hook


def _run_one(file: str, name: str, case_cfg: dict[str, Any], progress: Any, hook: Any) -> CaseResult:
    """``run_case``; a QP that cannot be solved is reported with the file and the case it happened in."""
    try:
        return run_case(case_cfg, progress=progress, on_step=hook)
    except QPError as exc:
        err = type(exc)(f"{file}: case {name}: {exc}", exc.problem, exc.status)
        if hasattr(exc, "violations"):
            err.violations = exc.violations  # type: ignore[attr-defined]
        raise err from None


def write_outputs(cfg: dict[str, Any], expanded: dict[str, dict[str, Any]], results: dict[str, CaseResult],
                  out_dir: Path, *, figures: bool = True, replay: bool = True) -> dict[str, Any]:
    """metrics.json, timeseries.npz, summary.md, figures and replay.html of finished cases, written atomically.

    The files go into a temporary sibling of ``out_dir`` that is renamed into place when all are written
    (an older run there is replaced only then, never mixed). metrics.json carries ``"complete": true``
    and ``"files"`` (what was written). Per case, beside ``max_violation``: ``initial_violation`` (each
    row's violation at t = 0, from the initial state) and ``caused_violation`` (the worst beyond it, see
    :func:`~wbcvfi.runner.outputs.split_violations`; ``caused_violation_enforced`` with phases).
    """
    cases = {}
    for name, r in results.items():
        m = dict(r.metrics)
        rows = list(m.get("max_violation", {}))
        split = split_violations(r.signals, rows)
        m["initial_violation"], m["caused_violation"] = split["initial"], split["caused"]
        if "max_violation_enforced" in m:
            m["caused_violation_enforced"] = split_violations(r.signals, rows, key="von")["caused"]
        cases[name] = m
    metrics: dict[str, Any] = {
        "experiment": cfg["experiment"],
        "complete": False,  # true only in the final metrics.json of a fully written run
        "robot": cfg["robot"],
        "description": cfg.get("description", ""),
        "config": str(cfg.get("_file", "")),
        "cases": cases,
        "rows": {nm: {"unit": u, "bound": results[next(iter(results))].row_bounds.get(nm)}
                 for nm, u in next(iter(results.values())).row_units.items()} if results else {},
        "enforced": {name: expanded[name]["enforced"] for name in results},
        "obstacles": _obstacle_specs(cfg),
        "dt": cfg["time"]["dt"],
    }
    with OutputStaging(out_dir) as staging:
        d = staging.path
        assert d is not None
        Recorder.save_npz(str(d / "timeseries.npz"), {name: r.signals for name, r in results.items()})
        (d / "metrics.json").write_text(json.dumps(metrics, indent=2))  # the replay reads it
        if figures:
            from wbcvfi.runner.figures import experiment_figures

            metrics["figures"] = [str(p.name) for p in experiment_figures(cfg, results, d)]
        (d / "summary.md").write_text(_summary(metrics))
        if replay:
            _replay(cfg, d, expanded, results)
        metrics["files"] = sorted({p.name for p in d.iterdir() if p.is_file()} | {"metrics.json"})
        metrics["complete"] = True
        (d / "metrics.json").write_text(json.dumps(metrics, indent=2))
        staging.commit()
    return metrics


def _summary(metrics: dict[str, Any]) -> str:
    cases = metrics["cases"]
    lines = [f"# {metrics['experiment']}", "", metrics.get("description", ""), "",
             "| case | collided | task error (final) | control effort ∫‖u‖dt | step median (µs) |",
             "|---|---|---|---|---|"]
    for name, m in cases.items():
        lines.append(f"| {name} | {m['collided']} | {m['task_error_final']:.4g} | {m['control_effort']:.4g} | "
                     f"{m['step_time_us']['median']:.0f} |")
    if any("control_effort_without_gravity" in m for m in cases.values()):  # torque control (Table 6.1, README)
        lines += ["", "Torque control: the effort without the gravity torque g(q), ∫‖τ − g(q)‖dt (N·m·s):", "",
                  "| case | ∫‖τ − g(q)‖dt |", "|---|---|"]
        lines += [f"| {n} | {m['control_effort_without_gravity']:.4g} |" for n, m in cases.items()
                  if "control_effort_without_gravity" in m]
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
    phased = all("caused_violation_enforced" in m for m in cases.values())
    key = "caused_violation_enforced" if phased else "caused_violation"
    if rows:
        what = " while enforced (phases)" if phased else ""
        lines += ["", f"Worst violation per row caused by the run{what} (m or rad; 0 = never past its bound "
                  "beyond what the initial state already had). A violation present at t = 0 comes from the "
                  "initial configuration, not the controller: it is given as 't = 0: value' and counts as caused "
                  "only where the row got worse, or once it had cleared:", "",
                  "| row | " + " | ".join(cases) + " |", "|---|" + "---|" * len(cases)]
        for r in rows:
            cells = []
            for c in cases:
                v0 = cases[c].get("initial_violation", {}).get(r, 0.0)
                cells.append(f"{cases[c][key][r]:.3g}" + (f" (t = 0: {v0:.3g})" if v0 > 0 else ""))
            lines.append(f"| {r} | " + " | ".join(cells) + " |")
    lines += _joint_limit_lines(cases)
    return "\n".join(lines) + "\n"


def _joint_limit_lines(cases: dict[str, Any]) -> list[str]:
    """Worst joint position / velocity / effort limit violation per joint and case (held or not)."""
    if not any("joint_limits" in m for m in cases.values()):
        return []
    held = ", ".join(f"{c}: {'held' if m.get('joint_limits', {}).get('enforced') else 'not held'}"
                     for c, m in cases.items())
    lines = ["", f"Joint limits ({held}): worst violation per joint, position (rad or m) / velocity (rad/s or "
             "m/s) / effort (N m or N); '-' where the model gives no limit, 0 = never past it:", "",
             "| joint | " + " | ".join(cases) + " |", "|---|" + "---|" * len(cases)]
    joints = list(next(m for m in cases.values() if "joint_limits" in m)["joint_limits"]["worst_violation"])
    fmt = lambda x: "-" if x is None else f"{x:.3g}"  # noqa: E731
    for j in joints:
        cells = []
        for m in cases.values():
            w = m.get("joint_limits", {}).get("worst_violation", {}).get(j)
            cells.append("" if w is None else " / ".join(fmt(w[k]) for k in ("position", "velocity", "effort")))
        lines.append(f"| {j} | " + " | ".join(cells) + " |")
    return lines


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


def _replay(cfg: dict[str, Any], out_dir: Path, expanded: dict[str, dict[str, Any]] | None = None,
            results: dict[str, CaseResult] | None = None) -> None:
    """replay.html: the cases with their enforced constraints drawn and contacts (``CaseResult.collisions``) red."""
    from wbcvfi.viz.run_files import write_run_replay

    write_run_replay(out_dir, title=cfg["experiment"], case_configs=expanded,
                     contacts={name: r.collisions for name, r in (results or {}).items()})
