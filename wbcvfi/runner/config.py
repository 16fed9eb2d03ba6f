"""Experiment configuration: the YAML schema, loading, and expansion of cases.

An experiment file reads like the experiment's description (see ``experiments/*.yaml``)::

    experiment: sovfi_dynamic_obstacle
    robot: ur5
    time: {dt: 0.002, duration: 6.0}
    controller: {type: torque, kp: 4.0, kd: 4.0, damping: 0.01}
    task: {type: position, frame: tool0, target: [0.4, 0.3, 0.3]}
    obstacles:
      ball: {motion: {type: sinusoidal_linear, start: [0.23, 0.24, 0.8], a: 0.1, b: 0.2, omega: 0.6, axis: [0, 0, 1]}}
    constraints:
      ee_ball: {type: point_point, robot: {frame: tool0}, obstacle: ball, d_safe: 0.22, eta_d: 4.0, eta_p: 2.0}
    cases:
      no_vfi: {constraints: none}
      sovfi: {}

Each case starts from the base configuration, keeps the constraints it names (``all`` by default)
and applies ``set`` overrides given as dotted key paths (``constraints.ee_ball.use_residual: false``).
Every constraint is *monitored* in every case (its metrics are reported), enforced only where kept.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

from wbcvfi.errors import ConfigError
from wbcvfi.runner.schema import Field, ListOf, MapOf, Number, Record, Variant, Vector, validate

__all__ = ["EXPERIMENT_SCHEMA", "load_experiment", "expand_cases"]

POS = Number(minimum=0.0, exclusive_minimum=True)
NONNEG = Number(minimum=0.0)
REAL = Number()
SIDE = Field(str, "outside", choices=("outside", "inside"), doc="keep the distance above (outside) or below (inside) d_safe")

ROBOT_POINT = Record({
    "frame": Field((str, list), doc="frame name, or a list of frames: the closest one is used each step"),
    "offset": Field(Vector(3), None, doc="translation in the frame [m]"),
})
ROBOT_LINE = Record({
    "frame": Field(str, doc="frame name"),
    "axis": Field(str, "z", choices=("x", "y", "z")),
    "offset": Field(Vector(3), None),
})
PLANE = Record({"point": Field(Vector(3)), "normal": Field(Vector(3))})
LINE = Record({"point": Field(Vector(3)), "direction": Field(Vector(3))})


def _gains(order_default: int | None = None) -> dict[str, Field]:
    return {
        "eta": Field(Number(), None, doc="first-order VFI gain [1/s] (default: controller.vfi_eta)"),
        "eta_d": Field(NONNEG, None, doc="second-order VFI gain [1/s] (default: controller.vfi_eta_d)"),
        "eta_p": Field(POS, None, doc="second-order VFI gain [1/s^2] (default: controller.vfi_eta_p)"),
        "use_residual": Field(bool, True, doc="false: the obstacle is assumed static (beta_res = 0, §4.1)"),
        "safety": Field(bool, True, doc="a collision row (never relaxed silently)"),
    }


def _constraint(fields: dict[str, Field]) -> Record:
    return Record({**fields, **_gains()})


INFLUENCE = Field(POS, None, doc="rows farther than this past d_safe [m] are inactive (b = +inf) that step; null: always")


def _distance(fields: dict[str, Field]) -> Record:
    return _constraint({**fields, "influence": INFLUENCE})


CONSTRAINT = Variant({
    "point_point": _distance({"robot": Field(ROBOT_POINT), "obstacle": Field(str), "d_safe": Field(NONNEG), "side": SIDE}),
    "point_plane": _distance({
        "robot": Field(ROBOT_POINT),
        "plane": Field((dict, str), doc="{point, normal} or an obstacle name"),
        "d_safe": Field(REAL, 0.0), "side": SIDE}),
    "point_line": _distance({
        "robot": Field(ROBOT_POINT),
        "line": Field((dict, str), doc="{frame, axis} (a robot line), {point, direction} or an obstacle name"),
        "d_safe": Field(NONNEG), "side": SIDE}),
    "tilt_cone": _constraint({
        "frame": Field(str, doc="frame name, or cdts_absolute (the CDTS absolute frame)"),
        "axis": Field(str, "z", choices=("x", "y", "z")),
        "reference": Field(Vector(3), [0.0, 0.0, 1.0]), "phi_safe": Field(POS, doc="maximum tilt [rad]")}),
    "joint_limit_cones": _constraint({"joints": Field(ListOf(str), None, doc="default: every revolute joint")}),
    "com_support": _constraint({"margin": Field(NONNEG, 0.0, doc="the polygon shrunk by this [m] (4.62)")}),
    "coal": _distance({
        "environment_pairs": Field(ListOf(ListOf(str)), None, doc="[[robot geometry/link/pattern, obstacle], ...]"),
        "self_pairs": Field((str, list), None, doc="all, or [[geometry/link A, geometry/link B], ...]"),
        "d_safe": Field(NONNEG, doc="safe distance between the real (hull) geometries [m]"), "side": SIDE}),
})

OBSTACLE_MOTION = Variant({
    "static": Record({"position": Field(Vector(3))}),
    "sinusoidal_linear": Record({
        "start": Field(Vector(3)), "a": Field(REAL), "b": Field(REAL), "omega": Field(REAL),
        "axis": Field(Vector(3), [0.0, 0.0, 1.0])}),
})

SHAPE = Variant({
    "sphere": Record({"radius": Field(POS)}),
    "box": Record({"size": Field(Vector(3))}),
    "plane": Record({"normal": Field(Vector(3), [0.0, 0.0, 1.0])}),
})

OBSTACLE = Record({
    "motion": Field(OBSTACLE_MOTION),
    "shape": Field(SHAPE, None, doc="shape for collision checking and drawing"),
    "kind": Field(str, "point", choices=("point", "plane")),
    "normal": Field(Vector(3), [0.0, 0.0, 1.0], doc="normal of a plane obstacle"),
    "collision": Field(bool, True, doc="false: drawn but not collision-checked (an object the robot is to touch)"),
})

TASK_FRAME = Field(str, doc="frame name, or cdts_absolute (the CDTS absolute frame)")
TASK = Variant({
    "position": Record({"frame": TASK_FRAME, "offset": Field(Vector(3), None), "target": Field(Vector(3))}),
    "point_plane": Record({
        "frame": TASK_FRAME, "offset": Field(Vector(3), None),
        "plane": Field((dict, str), doc="{point, normal} or an obstacle name"), "distance": Field(REAL, 0.0)}),
    "point_point": Record({
        "frame": Field(str), "offset": Field(Vector(3), None), "obstacle": Field(str, doc="a point obstacle"),
        "distance": Field(NONNEG, 0.0, doc="target distance [m] (e.g. the radii of hand and ball)")}),
    "plane_plane": Record({
        "frame": Field(str), "axis": Field(str, "z", choices=("x", "y", "z")),
        "offset": Field(Vector(3), None, doc="the hand plane passes through this point of the frame [m]"),
        "plane": Field((dict, str), doc="{point, normal} or a plane obstacle name (the contact surface)")}),
    "support_area": Record({}),  # the area of the top-level support polygon (4.41); maximised with eta < 0
    "posture": Record({"q": Field((str, list), "initial", doc="initial (the run's first configuration) or a list (nq)")}),
})

RELAX = Record({
    "weight": Field(POS, 1e6, doc="linear penalty per unit of slack"),
    "safety": Field(bool, False, doc="also relax safety (collision) rows; always reported"),
})

CONTROLLER = Variant({
    "velocity": Record({
        "eta": Field(POS, doc="task convergence rate [1/s]"), "damping": Field(NONNEG, 0.01),
        "vfi_eta": Field(POS, 1.0), "joint_velocity_gain": Field(POS, None, doc="position-limit box gain [1/s]"),
        "velocity_limit": Field(POS, None, doc="box |q_dot| <= limit [rad/s]"),
        "relax": Field(RELAX, None, doc="slack relaxation of infeasible QPs (null: raise)"),
        "backend": Field(str, "proxqp", choices=("proxqp", "quadprog")),
        "fallback": Field(bool, True, doc="let the other QP backend answer when the first fails (counted)")}),
    "torque": Record({
        "kp": Field(POS), "kd": Field(POS), "damping": Field(NONNEG, 0.01),
        "vfi_eta_d": Field(NONNEG, 2.0), "vfi_eta_p": Field(POS, 1.0),
        "acceleration_bounds": Field(NONNEG, None, doc="k of the velocity-damping bounds (3.4); null: none"),
        "acceleration_bounds_g": Field(str, "squared_norm", choices=("squared_norm", "norm"),
                                       doc="g of (3.4) on the task error: ||e||^2 (thesis example) or ||e||"),
        "acceleration_limit": Field(POS, None, doc="box |q_ddot| <= limit [rad/s^2] (actuator capacity)"),
        "relax": Field(RELAX, None, doc="slack relaxation of infeasible QPs (null: raise)"),
        "dynamics": Field(str, "pinocchio", choices=("pinocchio", "dqgp")),
        "backend": Field(str, "proxqp", choices=("proxqp", "quadprog")),
        "fallback": Field(bool, True, doc="let the other QP backend answer when the first fails (counted)")}),
}, key="type")

CDTS = Record({
    "frames": Field(ListOf((str, dict), min_items=2),
                    doc="[F1, F2]: frame names or {frame, offset, rotation: {axis, angle}}; x_rel = x2* x1"),
})

EQUALITY = Variant({
    "cdts_relative_pose": Record({}),
    "rolling": Record({}),  # the robot's nonholonomic constraint A(q) q_dot = 0 (differential drive, (5.48))
    "fixed_frame": Record({  # the frame held at its pose (stationary foot, fixed contact)
        "frame": Field(str),
        "hold": Field(str, "initial", choices=("initial", "phase"), doc="pose held: at the run's start or each phase's"),
        "gain": Field(NONNEG, 1.0, doc="drift correction [1/s] (0: J q_dot = 0 only)")}),
    "sliding_plane": Record({"frame": Field(str), "axis": Field(str, "z", choices=("x", "y", "z"))}),  # (4.61)
})

SUPPORT = Record({
    "feet": Field(ListOf(str, min_items=1), doc="sole frames (held by equalities)"),
    "foot_size": Field(Vector(2), doc="sole [length, width] [m]"),
    "contacts": Field(MapOf(str), None, doc="name -> frame of contacts a phase may add to the polygon"),
})

PHASE = Record({
    "task": Field(TASK),
    "eta": Field(REAL, None, doc="task gain of this phase [1/s] (< 0 maximises, e.g. the SP area)"),
    "damping": Field(NONNEG, None),
    "constraints": Field((str, list), "all", doc="all, none or the constraint names enforced in this phase"),
    "equalities": Field((str, list), "all", doc="all, none or the equality names held in this phase"),
    "contacts": Field(ListOf(str), None, doc="support-polygon contacts active in this phase"),
    "until_error": Field(POS, None, doc="the phase succeeds when ||e|| <= this (null: runs max_duration)"),
    "max_duration": Field(POS, doc="the phase fails (and the case stops) after this time [s]"),
    "goal": Field(bool, False, doc="the main task (Fig. 4.13 TT): reached ends the case, failed moves to the next phase"),
    "stall": Field(Record({"window": Field(POS), "tolerance": Field(NONNEG)}), None,
                   doc="fail early when ||e|| fell by less than tolerance over the last window [s]"),
})

CASE = Record({
    "label": Field(str, None),
    "phases": Field(ListOf(str), None, doc="the phases run in order (experiments with phases)"),
    "constraints": Field((str, list), "all", doc="all, none, or a list of constraint names to enforce"),
    "set": Field(dict, None, doc="overrides: dotted key path -> value"),
})

EXPERIMENT_SCHEMA = Record({
    "experiment": Field(str),
    "description": Field(str, ""),
    "thesis": Field(str, "", doc="where in the thesis"),
    "robot": Field(str),
    "initial": Field(Record({"q": Field((str, list), "q0"), "joints": Field(dict, None)}), None),
    "time": Field(Record({"dt": Field(POS), "duration": Field(POS)})),
    "controller": Field(CONTROLLER),
    "task": Field(TASK, None, doc="the task (or give phases)"),
    "obstacles": Field(MapOf(OBSTACLE), None),
    "constraints": Field(MapOf(CONSTRAINT), None),
    "cdts": Field(CDTS, None, doc="cooperative dual task space of two frames (§4.5.1)"),
    "support": Field(SUPPORT, None, doc="support polygon: feet soles and contacts (§4.4, §4.5.2)"),
    "phases": Field(MapOf(PHASE), None, doc="steps of a multi-contact task (Table 6.2), run per case in order"),
    "equalities": Field(MapOf(EQUALITY), None, doc="equality rows held in every case (e.g. cdts_relative_pose)"),
    "collision": Field(Record({"self": Field(bool, True), "environment": Field(bool, True)}), None),
    "cases": Field(MapOf(CASE, min_items=1)),
    "figures": Field(Record({"joints": Field(ListOf(str), None)}, open=True), None),
})


def _set_path(cfg: dict[str, Any], dotted: str, value: Any, *, where: str) -> None:
    keys = dotted.split(".")
    node = cfg
    for i, k in enumerate(keys[:-1]):
        if not isinstance(node, dict) or k not in node or not isinstance(node[k], dict):
            raise ConfigError(f"{where}: set: {dotted!r}: no mapping at {'.'.join(keys[: i + 1])!r}")
        node = node[k]
    if keys[-1] not in node:
        raise ConfigError(f"{where}: set: {dotted!r}: unknown key {keys[-1]!r}; valid keys: {', '.join(sorted(node))}")
    node[keys[-1]] = value


def _phase_order(cfg: dict[str, Any], spec: dict[str, Any], where: str) -> list[str] | None:
    """The phases a case runs (None: a single-task experiment); checks task/phases are given consistently."""
    phases = cfg.get("phases") or {}
    order = spec.get("phases")
    if not phases:
        if order:
            raise ConfigError(f"{where}.phases: the experiment defines no phases")
        if cfg.get("task") is None:
            raise ConfigError(f"{where}: give a task (or phases)")
        return None
    if cfg.get("task") is not None:
        raise ConfigError(f"{where}: give either a task or phases, not both")
    order = list(phases) if order is None else list(order)
    bad = [p for p in order if p not in phases]
    if bad or not order:
        raise ConfigError(f"{where}.phases: unknown phase(s) {bad}; valid choices: {', '.join(phases)}")
    return order


def expand_cases(cfg: dict[str, Any], *, file: str = "<config>") -> dict[str, dict[str, Any]]:
    """One fully validated configuration per case (in file order), with ``enforced`` constraint names."""
    out: dict[str, dict[str, Any]] = {}
    names = list((cfg.get("constraints") or {}).keys())
    for case, spec in cfg["cases"].items():
        where = f"{file}: cases.{case}"
        c = copy.deepcopy({k: v for k, v in cfg.items() if k != "cases" and not k.startswith("_")})
        for path, value in (spec.get("set") or {}).items():
            _set_path(c, str(path), value, where=where)
        keep = spec["constraints"]
        if keep == "all":
            enforced = names
        elif keep == "none":
            enforced = []
        elif isinstance(keep, list):
            bad = [k for k in keep if k not in names]
            if bad:
                raise ConfigError(f"{where}.constraints: unknown constraint(s) {bad}; valid choices: {', '.join(names)}")
            enforced = list(keep)
        else:
            raise ConfigError(f"{where}.constraints: expected all, none or a list of names, got {keep!r}")
        c = validate({**c, "cases": {case: {}}}, EXPERIMENT_SCHEMA, file=f"{file} (case {case})")
        c.pop("cases")
        c["phase_order"] = _phase_order(c, spec, where)
        c["case"] = case
        c["source_file"] = file
        c["label"] = spec.get("label") or case
        c["enforced"] = enforced
        out[case] = c
    return out


def load_experiment(path: str | Path) -> dict[str, Any]:
    """Read and validate an experiment YAML file (ConfigError names the file and key path)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"experiment file not found: {p}")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML: {exc}") from None
    cfg = validate(data, EXPERIMENT_SCHEMA, file=str(p))
    cfg["_file"] = str(p)
    return cfg
