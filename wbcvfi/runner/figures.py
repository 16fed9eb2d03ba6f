"""Figures of an experiment run (thesis Fig. 4.2, 6.2-6.4 style), from the logged signals.

- ``distances.png``: one panel per constraint (joint limits aside), the monitored quantity (distance in m,
  tilt angle in rad) of every case in one plot, its bound dashed (a coal constraint shows its closest pair);
- ``task.png``: task error norm, command norm, and for torque control joint acceleration and velocity norms;
- ``joints.png``: joint positions of each case against their limits (dashed);
- ``effort.png``: control effort ∫‖u‖dt per case (Table 6.1).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from wbcvfi.runner.loop import CaseResult
from wbcvfi.viz.figures import Panel, new_figure, plot_bars, plot_panels, plot_timeseries, save_figure

__all__ = ["experiment_figures"]

_UNITS = {"m": "distance [m]", "rad": "angle [rad]"}


def _labels(results: dict[str, CaseResult]) -> dict[str, str]:
    return {name: r.label for name, r in results.items()}


def _distance_panels(results: dict[str, CaseResult]) -> list[Panel]:
    first = next(iter(results.values()))
    lab = _labels(results)
    panels = []
    for cname, rows in first.groups.items():
        if not rows or rows[0].startswith("joint_limit_"):
            continue
        unit = first.row_units[rows[0]]
        series = {}
        for name, r in results.items():
            vals = np.stack([r.signals[f"row:{nm}"] for nm in rows], axis=1)
            series[lab[name]] = vals.min(axis=1) if unit == "m" else vals.max(axis=1)
        bound = first.row_bounds[rows[0]]
        what = "closest of %d pairs" % len(rows) if len(rows) > 1 else rows[0]
        title = cname if len(rows) == 1 else f"{cname} ({what})"
        ylabel = "tilt angle [rad]" if unit == "rad" else _UNITS.get(unit, unit)
        panels.append(Panel(series, ylabel, limit=bound, limit_label="bound", title=title))
    return panels


def _task_panels(results: dict[str, CaseResult]) -> list[Panel]:
    lab = _labels(results)
    mode = next(iter(results.values())).mode
    norm = lambda key: {lab[n]: np.linalg.norm(r.signals[key], axis=1) for n, r in results.items()}  # noqa: E731
    first = next(iter(results.values()))
    phased = "phases" in first.metrics
    panels = [Panel(norm("e"), "task error ‖e‖ (unit of each phase's task)" if phased else "task error ‖e‖ [m]",
                    title="task error (per phase)" if phased else "task error")]
    if "support_area" in first.signals:
        panels.append(Panel({lab[n]: r.signals["support_area"] for n, r in results.items()}, "area [m²]",
                            title="support polygon area (4.41)"))
    if mode == "torque":
        panels.append(Panel(norm("u"), "‖τ‖ [N m]", title="control input (torque)"))
        panels.append(Panel(norm("a"), "‖q̈‖ [rad/s²]", title="joint accelerations"))
    else:
        panels.append(Panel(norm("u"), "‖q̇‖ [rad/s]", title="control input (joint velocities)"))
    panels.append(Panel(norm("v"), "‖q̇‖ [rad/s]", title="joint velocities (measured)"))
    return panels


def _joints_figure(cfg: dict[str, Any], results: dict[str, CaseResult], path: Path) -> Path | None:
    from wbcvfi.robots import load_robot

    robot = load_robot(cfg["robot"])
    model = robot.model
    joints = [j for j in robot.joint_names if model.joints[robot.joint_id(j)].nq == 1]
    wanted = (cfg.get("figures") or {}).get("joints")
    if wanted:
        joints = [j for j in joints if j in wanted]
    joints = joints[:16]
    if not joints:
        return None
    ncols = 3
    nrows = -(-len(joints) // ncols)
    fig, axes = new_figure(nrows, ncols, width=11.0, row_height=2.0)
    lab = _labels(results)
    for ax, jn in zip(axes.flat, joints):
        iq = model.joints[robot.joint_id(jn)].idx_q
        series = {lab[n]: r.signals["q"][:, iq] for n, r in results.items()}
        lo, hi = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
        lims = [x for x in (lo, hi) if np.isfinite(x) and abs(x) < 1e10]
        plot_timeseries(ax, {lab[n]: r.signals["t"] for n, r in results.items()}, series, ylabel="q [rad]",
                        limit=lims or None, title=jn, legend=ax is axes.flat[0])
    for ax in list(axes.flat)[len(joints):]:
        ax.set_visible(False)
    fig.suptitle("joint positions and limits (dashed)")
    return save_figure(fig, path)


def experiment_figures(cfg: dict[str, Any], results: dict[str, CaseResult], out_dir: Path) -> list[Path]:
    """Write the experiment's figures into ``out_dir``; returns their paths."""
    if not results:
        return []
    out: list[Path] = []
    t = {r.label: r.signals["t"] for r in results.values()}
    panels = _distance_panels(results)
    if panels:
        plot_panels(out_dir / "distances.png", t, panels, ncols=2 if len(panels) > 3 else 1,
                    title=f"{cfg['experiment']}: constrained quantities", width=11.0 if len(panels) > 3 else 6.4)
        out.append(out_dir / "distances.png")
    plot_panels(out_dir / "task.png", t, _task_panels(results), title=f"{cfg['experiment']}: task and inputs")
    out.append(out_dir / "task.png")
    j = _joints_figure(cfg, results, out_dir / "joints.png")
    if j is not None:
        out.append(j)
    plot_bars(out_dir / "effort.png", {r.label: r.metrics["control_effort"] for r in results.values()},
              ylabel="∫‖u‖ dt", title="control effort (Table 6.1)")
    out.append(out_dir / "effort.png")
    return out
