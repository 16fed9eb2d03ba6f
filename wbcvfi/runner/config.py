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

import os

import copy
from pathlib import Path
from typing import Any

from wbcvfi.errors import ConfigError
from wbcvfi.runner.schema import Either, Enum, Field, ListOf, MapOf, Number, Record, Variant, Vector, validate
from wbcvfi.runner.yaml_loader import read_yaml

__all__ = ["EXPERIMENT_SCHEMA", "MAX_STEPS", "load_experiment", "expand_cases", "check_against_robot", "load_cases",
           "experiment_json_schema"]

POS = Number(minimum=0.0, exclusive_minimum=True)
NONNEG = Number(minimum=0.0)
REAL = Number()
#: Largest number of control steps a case may take (duration / dt, summed over phases).
MAX_STEPS = 10_000_000
ALL_NONE_OR_NAMES = Either((Enum(("all", "none")), ListOf(str)))
SIDE = Field(str, "outside", choices=("outside", "inside"), doc="keep the distance above (outside) or below (inside) d_safe")
AXIS = Field(str, "z", choices=("x", "y", "z"), doc="the frame's own axis used")
FRAME_OFFSET = Field(Vector(3), None, unit="m",
                     doc="a point fixed in the frame, given in the frame's own axes (local coordinates); null: the frame origin")

ROBOT_POINT = Record({
    "frame": Field(Either((str, ListOf(str, min_items=1))), doc="frame name, or a list of frames: the closest one is used each step"),
    "offset": FRAME_OFFSET,
})
ROBOT_LINE = Record({
    "frame": Field(str, doc="frame name; the line passes through its origin (plus offset) along its axis"),
    "axis": AXIS,
    "offset": FRAME_OFFSET,
})
PLANE = Record({"point": Field(Vector(3), unit="m", doc="a point of the plane, in the world frame"),
                "normal": Field(Vector(3, unit=True), unit="1", doc="the plane's normal, in the world frame (the side it points to is 'outside')")})
LINE = Record({"point": Field(Vector(3), unit="m", doc="a point of the line, in the world frame"),
               "direction": Field(Vector(3, unit=True), unit="1", doc="the line's direction, in the world frame")})
#: An environment plane: an obstacle name (kind: plane) or an inline {point, normal}.
PLANE_REF = Either((str, PLANE))
#: A line: an obstacle name, a robot line {frame, axis, offset} or an inline {point, direction}.
LINE_REF = Either((str, ROBOT_LINE, LINE),
                  pick=lambda v: 0 if isinstance(v, str) else (1 if isinstance(v, dict) and "frame" in v else 2))


def _gains() -> dict[str, Field]:
    return {
        "eta": Field(Number(), None, unit="1/s", doc="first-order VFI gain (velocity control; default: controller.vfi_eta)"),
        "eta_d": Field(NONNEG, None, unit="1/s", doc="second-order VFI gain on the rate (torque control; default: controller.vfi_eta_d)"),
        "eta_p": Field(POS, None, unit="1/s^2", doc="second-order VFI gain on the distance (torque control; default: controller.vfi_eta_p)"),
        "use_residual": Field(bool, True, doc="false: the obstacle is assumed static (beta_res = 0, §4.1)"),
        "safety": Field(bool, True, doc="a collision row (relaxed only with controller.relax.safety: true, always reported)"),
    }


def _constraint(fields: dict[str, Field]) -> Record:
    return Record({**fields, **_gains()})


INFLUENCE = Field(POS, None, unit="m",
                  doc="rows whose margin past d_safe exceeds this are inactive (b = +inf) that step; null: always active")


def _distance(fields: dict[str, Field]) -> Record:
    return _constraint({**fields, "influence": INFLUENCE})


PAIR_NAMES = ("a geometry name (e.g. wrist_3_link_0), a link/frame name (every geometry on it) or a glob pattern "
              "over both (fnmatch: * any text, ? one character, [abc] one of; e.g. arm_left_*)")
CONSTRAINT = Variant({
    "point_point": _distance({
        "robot": Field(ROBOT_POINT, doc="the robot point"),
        "obstacle": Field(str, doc="name of a point obstacle (see obstacles)"),
        "d_safe": Field(NONNEG, unit="m", doc="safe distance between the point and the obstacle"), "side": SIDE}),
    "point_plane": _distance({
        "robot": Field(ROBOT_POINT, doc="the robot point"),
        "plane": Field(PLANE_REF, doc="{point, normal} or the name of a plane obstacle (kind: plane)"),
        "d_safe": Field(REAL, 0.0, unit="m", doc="signed safe distance along the normal"), "side": SIDE}),
    "point_line": _distance({
        "robot": Field(ROBOT_POINT, doc="the robot point"),
        "line": Field(LINE_REF, doc="{frame, axis, offset} (a robot line), {point, direction} or a line obstacle name"),
        "d_safe": Field(NONNEG, unit="m", doc="safe distance between the point and the line"), "side": SIDE}),
    "tilt_cone": _constraint({
        "frame": Field(str, doc="frame name, or cdts_absolute (the CDTS absolute frame)"),
        "axis": Field(str, "z", choices=("x", "y", "z"), doc="the frame axis kept inside the cone"),
        "reference": Field(Vector(3, unit=True), [0.0, 0.0, 1.0], unit="1", doc="the cone's axis, in the world frame"),
        "phi_safe": Field(POS, unit="rad", doc="maximum tilt: angle between the frame axis and the reference")}),
    "joint_limit_cones": _constraint({"joints": Field(ListOf(str), None, doc="joint names; default: every revolute joint")}),
    "com_support": _constraint({"margin": Field(NONNEG, 0.0, unit="m", doc="the support polygon shrunk by this (4.62)")}),
    "coal": _distance({
        "environment_pairs": Field(ListOf(ListOf(str)), None,
                                   doc=f"[[robot side, obstacle name], ...]; the robot side is {PAIR_NAMES}"),
        "self_pairs": Field(Either((Enum(("all",)), ListOf(ListOf((str, list), min_items=2)))), None,
                            doc=f"all (every active pair of the robot's SRDF), or [[A, B], ...] where A and B are each {PAIR_NAMES}"),
        "d_safe": Field(NONNEG, unit="m", doc="safe distance between the real (hull) geometries"), "side": SIDE}),
})

OBSTACLE_MOTION = Variant({
    "static": Record({"position": Field(Vector(3), unit="m", doc="fixed position in the world frame")}),
    "sinusoidal_linear": Record({
        "start": Field(Vector(3), unit="m", doc="p_s(0), world frame; p_s(t) = p_s(0) - (b sin^2(omega t) + a t) axis (§4.1)"),
        "a": Field(REAL, unit="m/s", doc="constant drift speed along -axis"),
        "b": Field(REAL, unit="m", doc="amplitude of the sin^2 term"),
        "omega": Field(REAL, unit="rad/s", doc="angular frequency of the sin^2 term"),
        "axis": Field(Vector(3, unit=True), [0.0, 0.0, 1.0], unit="1", doc="direction of the motion (world frame); the obstacle moves along -axis")}),
})

SHAPE = Variant({
    "sphere": Record({"radius": Field(POS, unit="m", doc="sphere radius")}),
    "box": Record({"size": Field(Vector(3), unit="m", doc="edge lengths along the world x, y, z axes",
                                 check=lambda v: None if min(v) > 0 else f"every edge must be > 0, got {v}")}),
    "plane": Record({"normal": Field(Vector(3, unit=True), [0.0, 0.0, 1.0], unit="1", doc="normal, world frame")}),
})

OBSTACLE = Record({
    "motion": Field(OBSTACLE_MOTION, doc="how the obstacle moves: static (position) or sinusoidal_linear (§4.1)"),
    "shape": Field(SHAPE, None, doc="shape for collision checking and drawing (sphere, box or plane); null: not drawn or checked"),
    "kind": Field(str, "point", choices=("point", "plane"),
                  doc="what the VFI rows see: a point, or a plane through motion.position with the given normal (tables, walls)"),
    "normal": Field(Vector(3, unit=True), [0.0, 0.0, 1.0], unit="1", doc="normal of a plane obstacle (kind: plane), world frame"),
    "collision": Field(bool, True, doc="false: drawn but not collision-checked (an object the robot is to touch)"),
})

TASK_FRAME = Field(str, doc="frame name, or cdts_absolute (the CDTS absolute frame)")
TASK = Variant({
    "position": Record({"frame": TASK_FRAME, "offset": FRAME_OFFSET,
                        "target": Field(Vector(3), unit="m", doc="target position of the point, world frame")}),
    "point_plane": Record({
        "frame": TASK_FRAME, "offset": FRAME_OFFSET,
        "plane": Field(PLANE_REF, doc="{point, normal} or a plane obstacle name"),
        "distance": Field(REAL, 0.0, unit="m", doc="target signed distance to the plane")}),
    "point_point": Record({
        "frame": Field(str, doc="frame name"), "offset": FRAME_OFFSET, "obstacle": Field(str, doc="a point obstacle"),
        "distance": Field(NONNEG, 0.0, unit="m", doc="target distance (e.g. the radii of hand and ball)")}),
    "plane_plane": Record({
        "frame": Field(str, doc="frame name of the hand"), "axis": Field(str, "z", choices=("x", "y", "z"), doc="the hand plane's normal axis in the frame"),
        "offset": Field(Vector(3), None, unit="m", doc="the hand plane passes through this point, in the frame's own axes"),
        "plane": Field(PLANE_REF, doc="{point, normal} or a plane obstacle name (the contact surface)")}),
    "support_area": Record({}),  # the area of the top-level support polygon (4.41); maximised with eta < 0
    "posture": Record({"q": Field(Either((Enum(("initial",)), ListOf(REAL))), "initial", unit="rad or m", doc="initial (the run's first configuration) or a list of nq values [rad or m]")}),
})

RELAX = Record({
    "weight": Field(POS, 1e6, unit="1", doc="linear penalty per unit of slack"),
    "safety": Field(bool, False, doc="also relax safety (collision) rows; always reported"),
})
BACKEND = Field(str, "active_set", choices=("active_set", "proxqp", "quadprog"),
                doc="QP solver: active_set (compiled dual active set, every answer KKT-checked, ProxQP fallback), "
                    "proxqp or quadprog")
LIMITS = Field(str, "all", choices=("all", "none"),
               doc="joint position, velocity and effort limits held by the controller (all) or not (none); "
                   "they are reported in the metrics either way")
FALLBACK = Field(bool, True, doc="let the other QP backend answer when the first fails (counted in metrics)")
DAMPING = Field(NONNEG, 0.01, unit="1", doc="damping (regularisation) weight of the QP's command norm")

CONTROLLER = Variant({
    "velocity": Record({
        "eta": Field(POS, unit="1/s", doc="task convergence rate"), "damping": DAMPING,
        "vfi_eta": Field(POS, 1.0, unit="1/s", doc="default first-order VFI gain of the constraints"),
        "joint_velocity_gain": Field(POS, None, unit="1/s", doc="position-limit box gain; null: no position-limit box"),
        "velocity_limit": Field(POS, None, unit="rad/s", doc="box |q_dot| <= limit; null: none"),
        "relax": Field(RELAX, None, doc="slack relaxation of infeasible QPs (null: raise)"),
        "backend": BACKEND, "fallback": FALLBACK, "limits": LIMITS}),
    "torque": Record({
        "kp": Field(POS, unit="1/s^2", doc="task stiffness"), "kd": Field(POS, unit="1/s", doc="task damping gain"),
        "damping": DAMPING,
        "vfi_eta_d": Field(NONNEG, 2.0, unit="1/s", doc="default second-order VFI rate gain"),
        "vfi_eta_p": Field(POS, 1.0, unit="1/s^2", doc="default second-order VFI distance gain"),
        "acceleration_bounds": Field(NONNEG, None, unit="1", doc="k of the velocity-damping bounds (3.4); null: none"),
        "acceleration_bounds_g": Field(str, "squared_norm", choices=("squared_norm", "norm"),
                                       doc="g of (3.4) on the task error: ||e||^2 (thesis example) or ||e||"),
        "acceleration_limit": Field(POS, None, unit="rad/s^2", doc="box |q_ddot| <= limit (actuator capacity); null: none"),
        "relax": Field(RELAX, None, doc="slack relaxation of infeasible QPs (null: raise)"),
        "dynamics": Field(str, "pinocchio", choices=("pinocchio", "dqgp"), doc="dynamics model of the controller (the plant is always Pinocchio)"),
        "floating_base": Field(str, "actuated", choices=("actuated", "unactuated"),
                               doc="free-flyer robots: unactuated, the held fixed_frame/sliding_plane equalities are "
                                   "contacts whose forces carry the base, in the controller and in the plant"),
        "backend": BACKEND, "fallback": FALLBACK, "limits": LIMITS}),
}, key="type")

CDTS_FRAME = Record({
    "frame": Field(str, doc="frame name"),
    "offset": Field(Vector(3), None, unit="m", doc="translation of the CDTS frame in the frame's own axes"),
    "rotation": Field(Record({
        "axis": Field(Vector(3, unit=True), [0.0, 0.0, 1.0], unit="1", doc="rotation axis, in the frame's own axes"),
        "angle": Field(REAL, 0.0, unit="rad", doc="rotation angle about the axis")}), None,
        doc="rotation of the CDTS frame relative to the frame (null: none)"),
})
CDTS = Record({
    "frames": Field(ListOf(Either((str, CDTS_FRAME)), min_items=2),
                    doc="[F1, F2]: frame names or {frame, offset, rotation: {axis, angle}}; x_rel = x2* x1"),
})

EQUALITY = Variant({
    "cdts_relative_pose": Record({"gain": Field(NONNEG, 0.0, unit="1/s", doc="drift correction (Baumgarte rate at torque level; 0: J_rel q_dot = 0 only)")}),
    "rolling": Record({}),  # the robot's nonholonomic constraint A(q) q_dot = 0 (differential drive, (5.48))
    "fixed_frame": Record({  # the frame held at its pose (stationary foot, fixed contact)
        "frame": Field(str, doc="frame name"),
        "hold": Field(str, "initial", choices=("initial", "phase"), doc="pose held: at the run's start or each phase's"),
        "gain": Field(NONNEG, 1.0, unit="1/s", doc="drift correction (0: J q_dot = 0 only)")}),
    "sliding_plane": Record({"frame": Field(str, doc="frame name"),
                             "axis": Field(str, "z", choices=("x", "y", "z"), doc="the frame axis kept normal to the plane (4.61)"),
                             "gain": Field(NONNEG, 0.0, unit="1/s", doc="drift correction of the plane (0: J_pi q_dot = 0 only)")}),
})

SUPPORT = Record({
    "feet": Field(ListOf(str, min_items=1), doc="sole frames (held by equalities)"),
    "foot_size": Field(Vector(2), unit="m", doc="sole [length, width]"),
    "contacts": Field(MapOf(str), None, doc="name -> frame of contacts a phase may add to the polygon"),
})

PHASE = Record({
    "task": Field(TASK, doc="the phase's task"),
    "eta": Field(REAL, None, unit="1/s", doc="task gain of this phase (< 0 maximises, e.g. the SP area)"),
    "damping": Field(NONNEG, None, unit="1", doc="QP damping of this phase (default: controller.damping)"),
    "constraints": Field(ALL_NONE_OR_NAMES, "all", doc="all, none or the constraint names enforced in this phase"),
    "equalities": Field(ALL_NONE_OR_NAMES, "all", doc="all, none or the equality names held in this phase"),
    "contacts": Field(ListOf(str), None, doc="support-polygon contacts active in this phase"),
    "until_error": Field(POS, None, unit="task unit", doc="the phase succeeds when ||e|| <= this (null: runs max_duration)"),
    "max_duration": Field(POS, unit="s", doc="the phase fails (and the case stops) after this time"),
    "goal": Field(bool, False, doc="the main task (Fig. 4.13 TT): reached ends the case, failed moves to the next phase"),
    "stall": Field(Record({"window": Field(POS, unit="s", doc="look-back window"),
                           "tolerance": Field(NONNEG, unit="task unit", doc="least decrease of ||e|| over the window")}), None,
                   doc="fail early when ||e|| fell by less than tolerance over the last window"),
})

CASE = Record({
    "label": Field(str, None, doc="legend label (default: the case name)"),
    "phases": Field(ListOf(str), None, doc="the phases run in order (experiments with phases; default: all, in file order)"),
    "constraints": Field(ALL_NONE_OR_NAMES, "all", doc="all, none, or a list of constraint names to enforce (all are monitored)"),
    "set": Field(dict, None, doc="overrides: dotted key path -> value, e.g. {constraints.ee_ball.use_residual: false}"),
})


def _time_check(t: dict[str, Any]) -> str | None:
    """dt <= duration and at most MAX_STEPS steps."""
    if t["dt"] > t["duration"]:
        return f"dt ({t['dt']:g} s) is longer than duration ({t['duration']:g} s): the case would take no step"
    steps = t["duration"] / t["dt"]
    if steps > MAX_STEPS:
        return f"duration / dt = {steps:.3g} steps, more than the maximum of {MAX_STEPS:,}"
    return None


INITIAL = Record({
    "q": Field(Either((str, ListOf(REAL))), "q0", unit="rad or m", doc="a reference configuration of the robot (q0, see wbcvfi info) or a list of nq values [rad or m]"),
    "joints": Field(MapOf(REAL), None, unit="rad or m", doc="joint name -> value, set on top of q; must lie inside the joint's limits"),
})

EXPERIMENT_SCHEMA = Record({
    "experiment": Field(str, doc="name of the experiment (the default output folder runs/<experiment>/)"),
    "description": Field(str, "", doc="what the experiment shows"),
    "thesis": Field(str, "", doc="where in the thesis"),
    "robot": Field(str, doc="catalogue name (see wbcvfi robots)"),
    "initial": Field(INITIAL, None, doc="the initial configuration (default: the robot's q0, at rest)"),
    "time": Field(Record({"dt": Field(POS, unit="s", doc="control period"),
                          "duration": Field(POS, unit="s", doc="simulated time of each case")}),
                  check=_time_check, doc=f"sampling: dt <= duration, at most {MAX_STEPS:,} steps"),
    "controller": Field(CONTROLLER, doc="velocity (first-order VFIs) or torque (second-order VFIs) control"),
    "task": Field(TASK, None, doc="the task (or give phases)"),
    "obstacles": Field(MapOf(OBSTACLE), None, doc="name -> obstacle"),
    "constraints": Field(MapOf(CONSTRAINT), None, doc="name -> VFI constraint (monitored in every case, enforced where a case keeps it)"),
    "cdts": Field(CDTS, None, doc="cooperative dual task space of two frames (§4.5.1)"),
    "support": Field(SUPPORT, None, doc="support polygon: feet soles and contacts (§4.4, §4.5.2)"),
    "phases": Field(MapOf(PHASE), None, doc="steps of a multi-contact task (Table 6.2), run per case in order"),
    "equalities": Field(MapOf(EQUALITY), None, doc="equality rows held in every case (e.g. cdts_relative_pose)"),
    "collision": Field(Record({"self": Field(bool, True, doc="check self-collisions (coal, every step)"),
                               "environment": Field(bool, True, doc="check robot vs obstacle shapes")}), None,
                       doc="which real-geometry collision checks run (reported as collided)"),
    "cases": Field(MapOf(CASE, min_items=1), doc="name -> case; each runs from the base configuration with its overrides"),
    "figures": Field(Record({"joints": Field(ListOf(str), None, doc="joints plotted in joints.png (default: all 1-DOF joints)")},
                            open=True), None, doc="figure options"),
})


def experiment_json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of an experiment file (``wbcvfi schema``), from :data:`EXPERIMENT_SCHEMA`."""
    from wbcvfi.runner.schema import to_json_schema

    return to_json_schema(
        EXPERIMENT_SCHEMA, title="wbcvfi experiment",
        description="An experiment file of wbcvfi (wbcvfi run EXP.yaml): robot, time, controller, task, obstacles, "
        "constraints and cases. Numbers must be finite; unit vectors must have norm 1; at most "
        f"{MAX_STEPS:,} steps per case. Generated by `wbcvfi schema` from the schema the runner validates with.")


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
        if c["phase_order"]:
            total = sum(c["phases"][p]["max_duration"] for p in c["phase_order"])
            if total / c["time"]["dt"] > MAX_STEPS:
                raise ConfigError(f"{where}.phases: the phases' max_duration sum ({total:g} s) / time.dt = "
                                  f"{total / c['time']['dt']:.3g} steps, more than the maximum of {MAX_STEPS:,}")
        c["case"] = case
        c["source_file"] = file
        c["label"] = spec.get("label") or case
        c["enforced"] = enforced
        out[case] = c
    return out


def load_experiment(path: str | Path) -> dict[str, Any]:
    """Read and validate an experiment YAML file (ConfigError names the file and key path).

    Duplicate keys, binary files and YAML syntax errors are errors too (:func:`~wbcvfi.runner.yaml_loader.read_yaml`).
    """
    p = Path(path)
    data = read_yaml(p)
    cfg = validate(data, EXPERIMENT_SCHEMA, file=str(p))
    cfg["_file"] = str(p)
    return cfg


def _limits_text(lo: float, hi: float, unit: str) -> str:
    return f"[{lo:.4g}, {hi:.4g}] {unit}"


def check_against_robot(cases: dict[str, dict[str, Any]], *, file: str = "<config>") -> None:
    """Checks of expanded cases that need the robot model: the initial configuration inside the joint
    limits (initial.q and initial.joints, each joint named with its limits), known joint names in
    initial.joints and figures.joints. Raises ConfigError naming the key path; loads each robot once."""
    from wbcvfi.errors import UnknownNameError
    from wbcvfi.robots import load_robot

    robots: dict[str, Any] = {}
    for case, c in cases.items():
        where = f"{file} (case {case})"
        if c["robot"] not in robots:
            try:
                robots[c["robot"]] = load_robot(c["robot"])
            except UnknownNameError as exc:
                raise ConfigError(f"{file}: robot: {exc}") from None
        robot = robots[c["robot"]]
        model = robot.model
        one_dof = {n: model.joints[robot.joint_id(n)] for n in robot.joint_names
                   if model.joints[robot.joint_id(n)].nq == 1}
        init = c.get("initial") or {}
        q = init.get("q")
        if isinstance(q, list):
            if len(q) != robot.nq:
                raise ConfigError(f"{where}: initial.q: expected {robot.nq} values (nq of {robot.name}), got {len(q)}")
            for name, j in one_dof.items():
                lo, hi, v = robot.lower[j.idx_q], robot.upper[j.idx_q], q[j.idx_q]
                if not lo - 1e-9 <= v <= hi + 1e-9:
                    unit = "m" if "P" in j.shortname() else "rad"
                    raise ConfigError(f"{where}: initial.q[{j.idx_q}] (joint {name}) = {v:g} is outside its limits "
                                      f"{_limits_text(lo, hi, unit)}")
        for name, v in (init.get("joints") or {}).items():
            if name not in one_dof:
                raise ConfigError(f"{where}: initial.joints: {UnknownNameError('1-DOF joint', name, one_dof)}")
            j = one_dof[name]
            lo, hi = robot.lower[j.idx_q], robot.upper[j.idx_q]
            if not lo - 1e-9 <= v <= hi + 1e-9:
                unit = "m" if "P" in j.shortname() else "rad"
                raise ConfigError(f"{where}: initial.joints.{name}: {v:g} is outside the joint's limits "
                                  f"{_limits_text(lo, hi, unit)}")
        for name in ((c.get("figures") or {}).get("joints") or []):
            if name not in one_dof:
                raise ConfigError(f"{where}: figures.joints: {UnknownNameError('1-DOF joint', name, one_dof)}")


def load_cases(path: str | os.PathLike[str], cases: list[str] | None = None) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """(config, expanded cases) of experiment ``path``: validated, the cases named in ``cases`` (all if None,
    an unknown one is an :class:`~wbcvfi.errors.UnknownNameError`), checked against the robot model."""
    from wbcvfi.errors import UnknownNameError

    cfg = load_experiment(path)
    expanded = expand_cases(cfg, file=str(path))
    if cases:
        bad = [c for c in cases if c not in expanded]
        if bad:
            raise UnknownNameError("case", bad[0], expanded, where=str(path))
        expanded = {c: expanded[c] for c in cases}
    check_against_robot(expanded, file=str(path))
    return cfg, expanded
