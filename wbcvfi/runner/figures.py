"""Figures of an experiment run (thesis Fig. 4.2, 6.2-6.4, 6.15, 6.18 style), from the logged signals.

- ``distances.png``: one panel per constraint (joint limits aside), the monitored quantity (distance in m,
  tilt angle in rad) of every case in one plot, its bound dashed (a coal constraint shows its closest pair);
- ``task.png``: task error (one panel per task unit: phases with tasks of different units get their own
  axes), for multicontact runs the hand–ball distance (Fig. 6.15/6.18), the command and velocity norms
  (and for torque control the joint accelerations);
- ``joints.png`` (+ ``joints_2.png``, ... when there are more than :data:`JOINTS_PER_PAGE` coordinates):
  every joint coordinate of each case against its limits (dashed): m for prismatic joints and the base
  x/y(/z), rad for revolute joints and base angles;
- ``effort.png``: control effort ∫‖u‖dt per case, in rad (velocity control) or N·m·s (torque control);
  titled "(Table 6.1)" only for the cup-on-table experiments.

Phase boundaries (multi-phase experiments) are dotted vertical lines in each case's colour.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wbcvfi.runner.loop import CaseResult
from wbcvfi.viz.figures import Panel, new_figure, plot_bars, plot_panels, plot_timeseries, save_figure

__all__ = ["JOINTS_PER_PAGE", "experiment_figures", "joint_coordinates"]

_UNITS = {"m": "distance [m]", "rad": "angle [rad]"}
#: Joint coordinates per joints page (6 rows of 3).
JOINTS_PER_PAGE = 18
#: Task error unit of each task type ((4.55): the plane error mixes normal components and an offset in m).
TASK_UNITS = {"position": "‖e‖ [m]", "point_plane": "distance error [m]", "point_point": "distance error [m]",
              "plane_plane": "‖π̃‖ (4.55) [normal: 1, offset: m]", "support_area": "area error [m²]",
              "posture": "‖q − q_d‖ [rad]"}


def _labels(results: dict[str, CaseResult]) -> dict[str, str]:
    return {name: r.label for name, r in results.items()}


def _events(results: dict[str, CaseResult]) -> dict[str, list[tuple[float, str]]]:
    """case label -> [(start time of a phase after the first, its name)] (empty without phases)."""
    return {r.label: [(float(p["start"]), str(p["name"])) for p in r.metrics.get("phases", [])[1:]]
            for r in results.values()}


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


def _phase_masks(r: CaseResult) -> list[tuple[str, np.ndarray]]:
    """(phase name, sample mask) of each phase the case ran, from the phase start/end times."""
    t = r.signals["t"]
    out = []
    for p in r.metrics.get("phases", []):
        out.append((str(p["name"]), (t >= p["start"] - 1e-12) & (t < p["end"] - 1e-12)))
    return out


def _task_error_panels(cfg: dict[str, Any], results: dict[str, CaseResult]) -> list[Panel]:
    """One task-error panel per task unit (a phase's samples go to the panel of its task's unit)."""
    lab = _labels(results)
    phases = cfg.get("phases") or {}
    if not phases:
        kind = (cfg.get("task") or {}).get("type", "position")
        series = {lab[n]: np.linalg.norm(r.signals["e"], axis=1) for n, r in results.items()}
        return [Panel(series, TASK_UNITS.get(kind, "‖e‖"), title=f"task error ({kind})")]
    by_unit: dict[str, dict[str, np.ndarray]] = {}
    kinds: dict[str, set[str]] = {}
    for n, r in results.items():
        e = np.linalg.norm(r.signals["e"].reshape(len(r.signals["t"]), -1), axis=1)
        for pname, mask in _phase_masks(r):
            kind = phases[pname]["task"]["type"]
            unit = TASK_UNITS.get(kind, "‖e‖")
            # every case in every panel (NaN where it has no such phase): the colours stay the cases' own
            series = by_unit.setdefault(unit, {lab[m]: np.full(len(x.signals["t"]), np.nan) for m, x in results.items()})
            series[lab[n]][mask] = e[mask]
            kinds.setdefault(unit, set()).add(kind)
    return [Panel(series, unit, title="task error (" + ", ".join(sorted(kinds[unit])) + " phases)")
            for unit, series in by_unit.items()]


def _hand_ball_panel(cfg: dict[str, Any], results: dict[str, CaseResult]) -> Panel | None:
    """Distance between a point_point task's hand point and its obstacle (Fig. 6.15/6.18), over the whole run."""
    tasks = [p["task"] for p in (cfg.get("phases") or {}).values()] + [cfg.get("task") or {}]
    task = next((t for t in tasks if t.get("type") == "point_point"), None)
    if task is None or not (cfg.get("phases") or {}):
        return None
    import pinocchio as pin

    from wbcvfi.robots import load_robot

    obstacle = (cfg.get("obstacles") or {}).get(task["obstacle"], {})
    motion = obstacle.get("motion") or {}
    if motion.get("type") != "static":
        return None
    robot = load_robot(cfg["robot"])
    frame = robot.model.getFrameId(task["frame"])
    offset = np.asarray(task.get("offset") or [0.0, 0.0, 0.0], dtype=float)
    ball = np.asarray(motion["position"], dtype=float)
    data = robot.model.createData()
    series = {}
    for r in results.values():
        d = np.empty(len(r.signals["t"]))
        for k, q in enumerate(r.signals["q"]):
            pin.framesForwardKinematics(robot.model, data, q)
            d[k] = np.linalg.norm(data.oMf[frame].act(offset) - ball)
        series[r.label] = d
    return Panel(series, "distance [m]", limit=float(task.get("distance", 0.0)), limit_label="contact",
                 title=f"{task['frame']} – {task['obstacle']} distance")


def _task_panels(cfg: dict[str, Any], results: dict[str, CaseResult]) -> list[Panel]:
    lab = _labels(results)
    mode = next(iter(results.values())).mode
    norm = lambda key: {lab[n]: np.linalg.norm(r.signals[key], axis=1) for n, r in results.items()}  # noqa: E731
    first = next(iter(results.values()))
    panels = _task_error_panels(cfg, results)
    hand_ball = _hand_ball_panel(cfg, results)
    if hand_ball is not None:
        panels.append(hand_ball)
    if "support_area" in first.signals:
        panels.append(Panel({lab[n]: r.signals["support_area"] for n, r in results.items()}, "area [m²]",
                            title="support polygon area (4.41)"))
    mixed = _has_translations(cfg)
    vel = "‖q̇‖ [rad/s; m/s for translations]" if mixed else "‖q̇‖ [rad/s]"
    if mode == "torque":
        panels.append(Panel(norm("u"), "‖τ‖ [N m; N for forces]" if mixed else "‖τ‖ [N m]",
                            title="control input (torque)"))
        panels.append(Panel(norm("a"), "‖q̈‖ [rad/s²; m/s² for translations]" if mixed else "‖q̈‖ [rad/s²]",
                            title="joint accelerations"))
    else:
        panels.append(Panel(norm("u"), vel, title="control input (joint velocities)"))
    panels.append(Panel(norm("v"), vel, title="joint velocities (measured)"))
    return panels


# ------------------------------------------------------------------------------------ joints
@dataclass
class JointCoordinate:
    """One plotted coordinate of a joint: name, unit, value from q (T, nq), limits (finite or none)."""

    name: str
    unit: str
    value: Callable[[np.ndarray], np.ndarray]
    limits: list[float]


def _quat_rpy(quat: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad) of quaternions (T, 4) in Pinocchio order x, y, z, w."""
    x, y, z, w = quat.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=1)


def joint_coordinates(model: Any, names: list[str] | None = None) -> list[JointCoordinate]:
    """The plotted coordinates of every joint (or of those named), in model order.

    Revolute: angle [rad]; prismatic: position [m]; continuous (cos, sin): unwrapped angle [rad];
    planar base: x, y [m], θ [rad]; free-flyer: x, y, z [m], roll, pitch, yaw [rad].
    Limits: the model's position limits where finite (1-DOF joints).
    """
    out: list[JointCoordinate] = []
    for j in range(1, model.njoints):
        name, joint = model.names[j], model.joints[j]
        if names is not None and name not in names:
            continue
        iq, nq, short = joint.idx_q, joint.nq, joint.shortname()
        if nq == 1:
            unit = "m" if "Prismatic" in short or short.startswith("JointModelP") else "rad"
            lims = [float(x) for x in (model.lowerPositionLimit[iq], model.upperPositionLimit[iq])
                    if np.isfinite(x) and abs(x) < 1e10]
            out.append(JointCoordinate(name, unit, lambda q, i=iq: q[:, i], lims))
        elif nq == 2:  # continuous revolute (cos, sin)
            out.append(JointCoordinate(name, "rad", lambda q, i=iq: np.unwrap(np.arctan2(q[:, i + 1], q[:, i])), []))
        elif nq == 4 and "Planar" in short:
            out += [JointCoordinate(f"{name} x", "m", lambda q, i=iq: q[:, i], []),
                    JointCoordinate(f"{name} y", "m", lambda q, i=iq: q[:, i + 1], []),
                    JointCoordinate(f"{name} θ", "rad",
                                    lambda q, i=iq: np.unwrap(np.arctan2(q[:, i + 3], q[:, i + 2])), [])]
        elif nq == 7:  # free-flyer
            out += [JointCoordinate(f"{name} {a}", "m", lambda q, i=iq + k: q[:, i], []) for k, a in enumerate("xyz")]
            out += [JointCoordinate(f"{name} {a}", "rad", lambda q, i=iq, k=k: _quat_rpy(q[:, i + 3:i + 7])[:, k], [])
                    for k, a in enumerate(("roll", "pitch", "yaw"))]
    return out


def _joints_figures(cfg: dict[str, Any], results: dict[str, CaseResult], path: Path) -> list[Path]:
    """joints.png (and joints_2.png, ...): every coordinate of every joint against its limits."""
    from wbcvfi.robots import load_robot

    robot = load_robot(cfg["robot"])
    wanted = (cfg.get("figures") or {}).get("joints")
    coords = joint_coordinates(robot.model, list(wanted) if wanted else None)
    lab = _labels(results)
    times = {lab[n]: r.signals["t"] for n, r in results.items()}
    events = _events(results)
    pages = [coords[i:i + JOINTS_PER_PAGE] for i in range(0, len(coords), JOINTS_PER_PAGE)]
    out = []
    for p, page in enumerate(pages):
        ncols = 3
        fig, axes = new_figure(-(-len(page) // ncols), ncols, width=11.0, row_height=2.0)
        for i, (ax, c) in enumerate(zip(axes.flat, page)):
            series = {lab[n]: c.value(r.signals["q"]) for n, r in results.items()}
            plot_timeseries(ax, times, series, ylabel=f"q [{c.unit}]", limit=c.limits or None, title=c.name,
                            legend=i == 0, events=events, event_names=i == 0,
                            xlabel="time [s]" if i + ncols >= len(page) else "")
        for ax in list(axes.flat)[len(page):]:
            ax.set_visible(False)
        pages_note = f", page {p + 1} of {len(pages)}" if len(pages) > 1 else ""
        fig.suptitle(f"joint positions and limits (dashed){pages_note}")
        out.append(save_figure(fig, path if p == 0 else path.with_name(f"{path.stem}_{p + 1}{path.suffix}")))
    return out


def _has_translations(cfg: dict[str, Any]) -> bool:
    """True when the robot has prismatic joints or a moving base: part of q̇ is in m/s (of τ in N)."""
    if not cfg.get("robot"):
        return False
    from wbcvfi.robots import load_robot

    return any(c.unit == "m" for c in joint_coordinates(load_robot(cfg["robot"]).model))


def _effort_axes(cfg: dict[str, Any], results: dict[str, CaseResult], path: Path) -> Any:
    """effort.png (saved) and its axes: ∫‖u‖dt per case with the unit of u; Table 6.1 only for the cup runs."""
    mode = next(iter(results.values())).mode
    translations = _has_translations(cfg)
    if mode == "torque":
        unit = "∫‖τ‖ dt [N·m·s; N·s for forces]" if translations else "∫‖τ‖ dt [N·m·s]"
    else:
        unit = "∫‖q̇‖ dt [rad; m for translations]" if translations else "∫‖q̇‖ dt [rad]"
    table = " (Table 6.1)" if str(cfg["experiment"]).startswith("cup_on_table") else ""
    return plot_bars(path, {r.label: r.metrics["control_effort"] for r in results.values()},
                     ylabel=unit, title=f"control effort{table}")


def experiment_figures(cfg: dict[str, Any], results: dict[str, CaseResult], out_dir: Path) -> list[Path]:
    """Write the experiment's figures into ``out_dir``; returns their paths."""
    if not results:
        return []
    out: list[Path] = []
    t = {r.label: r.signals["t"] for r in results.values()}
    events = _events(results)
    panels = _distance_panels(results)
    if panels:
        plot_panels(out_dir / "distances.png", t, panels, ncols=2 if len(panels) > 3 else 1,
                    title=f"{cfg['experiment']}: constrained quantities", width=11.0 if len(panels) > 3 else 6.4,
                    events=events)
        out.append(out_dir / "distances.png")
    task = _task_panels(cfg, results)
    plot_panels(out_dir / "task.png", t, task, ncols=2 if len(task) > 4 else 1,
                width=11.0 if len(task) > 4 else 6.4, title=f"{cfg['experiment']}: task and inputs", events=events)
    out.append(out_dir / "task.png")
    out += _joints_figures(cfg, results, out_dir / "joints.png")
    _effort_axes(cfg, results, out_dir / "effort.png")
    out.append(out_dir / "effort.png")
    return out
