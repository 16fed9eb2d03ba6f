"""Run folders: read what a replay needs from a finished run (:func:`load_run`, its format) and write its
``replay.html`` (:func:`write_run_replay`, with the enforced constraints drawn from the run's case configurations)."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wbcvfi.errors import ConfigError
from wbcvfi.robots import Robot, load_robot
from wbcvfi.viz.elements import case_elements, environment_specs
from wbcvfi.viz.meshcat_scene import env_object
from wbcvfi.viz.replay import ReplayInfo, write_replay_html

__all__ = ["RunData", "load_run", "write_run_replay"]

@dataclass
class RunData:
    """A finished run as read by :func:`load_run`."""

    run_dir: Path
    experiment: str
    robot: Robot | str
    robot_options: dict[str, Any]
    trajectories: dict[str, tuple[np.ndarray, np.ndarray]]
    obstacles: dict[str, list[dict[str, Any]]]

    def get_robot(self) -> Robot:
        """The run's robot (loaded from the catalogue when only its name is known)."""
        if isinstance(self.robot, str):
            self.robot = load_robot(self.robot, **self.robot_options)
        return self.robot


def load_run(run_dir: str | os.PathLike[str], *, robot: Robot | str | None = None) -> RunData:
    """Read what a replay needs from a run directory. Minimal format::

        RUN_DIR/timeseries.npz   "<case>/t" (T,) s and "<case>/q" (T, nq) for every case
                                 (or bare "t" and "q" for a single case); optional
                                 "<case>/obstacles/<name>": pose trajectory (T, 3|7|8) or
                                 (T, 4, 4) sampled at "<case>/t" (or at "<case>/obstacles/<name>/t")
        RUN_DIR/metrics.json     {"experiment": str, "robot": "ur5" | {"name": "chain", "options": {"n": 10}},
                                  "cases": {CASE: ...} (optional, gives the order),
                                  "obstacles": [spec, ...] or {CASE: [spec, ...]} (optional),
                                  "dt": float (optional, used when "<case>/t" is missing)}

    Obstacle specs are the dicts of :mod:`wbcvfi.viz.meshcat_scene` (static pose in the spec;
    trajectories from the npz); npz obstacles without a spec are drawn as small spheres.
    ``robot`` overrides (or replaces a missing) ``metrics.json`` "robot".
    """
    run_dir = Path(run_dir)
    npz_path, metrics_path = run_dir / "timeseries.npz", run_dir / "metrics.json"
    if not npz_path.is_file():
        raise ConfigError(f"{npz_path} not found: a run directory needs timeseries.npz with "
                          "'<case>/t' and '<case>/q' arrays (see wbcvfi.viz.run_files.load_run)")
    metrics = json.loads(metrics_path.read_text(encoding="utf-8")) if metrics_path.is_file() else {}
    with np.load(npz_path, allow_pickle=False) as npz:
        arrays = {k: np.asarray(npz[k]) for k in npz.files}
    robot_spec = robot if robot is not None else metrics.get("robot")
    if robot_spec is None:
        raise ConfigError(f"{metrics_path} has no 'robot' (a catalogue name or {{'name', 'options'}}); pass robot=")
    options: dict[str, Any] = {}
    if isinstance(robot_spec, Mapping):
        robot_spec, options = str(robot_spec["name"]), dict(robot_spec.get("options") or {})
    experiment = str(metrics.get("experiment", run_dir.name))
    if "q" in arrays:  # single unnamed case
        arrays = {f"{experiment}/{k}": v for k, v in arrays.items()}
    found = [k[:-2] for k in arrays if k.endswith("/q") and "/obstacles/" not in k]
    order = [c for c in metrics.get("cases", {}) if c in found] + [c for c in found if c not in metrics.get("cases", {})]
    if not order:
        raise ConfigError(f"{npz_path} has no '<case>/q' array (keys: {sorted(arrays)})")
    trajectories = {c: (_case_time(arrays, metrics, c), arrays[f"{c}/q"]) for c in order}
    specs = metrics.get("obstacles") or []
    obstacles = {c: _case_obstacles(arrays, specs.get(c, []) if isinstance(specs, Mapping) else specs, c,
                                    trajectories[c][0]) for c in order}
    return RunData(run_dir, experiment, robot_spec, options, trajectories, obstacles)


def _case_time(arrays: Mapping[str, np.ndarray], metrics: Mapping[str, Any], case: str) -> np.ndarray:
    if f"{case}/t" in arrays:
        return np.asarray(arrays[f"{case}/t"], dtype=float).reshape(-1)
    if "dt" in metrics:
        return float(metrics["dt"]) * np.arange(len(arrays[f"{case}/q"]))
    raise ConfigError(f"timeseries.npz has no '{case}/t' and metrics.json no 'dt'")


def _case_obstacles(arrays: Mapping[str, np.ndarray], specs: Sequence[Mapping[str, Any]], case: str,
                    t: np.ndarray) -> list[dict[str, Any]]:
    prefix = f"{case}/obstacles/"
    moving = [k[len(prefix):] for k in arrays if k.startswith(prefix) and not k.endswith("/t")]
    out = [dict(s) for s in specs]
    named = {env_object(s, i).name: s for i, s in enumerate(out)}
    for name in moving:
        spec = named.get(name)
        if spec is None:
            spec = {"name": name, "type": "sphere", "size": 0.03}
            out.append(spec)
        spec["trajectory"] = {"t": arrays.get(f"{prefix}{name}/t", t), "pose": arrays[prefix + name]}
    return out


def write_run_replay(run_dir: str | os.PathLike[str], path: str | os.PathLike[str] | None = None, *,
                     case_configs: Mapping[str, Mapping[str, Any]] | None = None, **options: Any) -> ReplayInfo:
    """``RUN_DIR/replay.html`` (or ``path``) from a run directory (format: :func:`load_run`).

    ``case_configs``: the expanded case configurations of the run (``wbcvfi.runner.config.expand_cases``):
    then the enforced constraints are drawn (:func:`wbcvfi.viz.elements.case_elements`) and so are
    the plane obstacles (tables, walls). Other options as :func:`write_replay_html`.
    """
    run = load_run(run_dir, robot=options.pop("robot", None))
    options.setdefault("title", run.experiment)
    if case_configs is not None:
        for case, specs in run.obstacles.items():
            have = {env_object(sp, i).name for i, sp in enumerate(specs)}
            specs += [sp for sp in environment_specs(case_configs.get(case, {})) if sp["name"] not in have]
        options.setdefault("elements", case_elements(case_configs, run.get_robot(), run.trajectories))
    options.setdefault("obstacles", run.obstacles)
    return write_replay_html(Path(run_dir) / "replay.html" if path is None else path, run.get_robot(),
                             run.trajectories, **options)
