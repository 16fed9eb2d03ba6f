"""Scene of one experiment case: robot, obstacles, task and constraints built from a validated config.

The config becomes library objects of the control engine (:mod:`wbcvfi.engine`): tasks
(:class:`~wbcvfi.engine.PositionTask`, :class:`~wbcvfi.engine.DistanceTask`, or numpy library tasks as
:class:`~wbcvfi.engine.ExternalTask`) and constraints (:class:`~wbcvfi.engine.DistanceConstraint`,
:class:`~wbcvfi.engine.TiltCone`, :class:`~wbcvfi.engine.JointLimitCones`, :class:`~wbcvfi.engine.CoalConstraint`,
:class:`~wbcvfi.engine.ExternalConstraint`), each carrying its gains, safe distance and side and reporting a
:class:`~wbcvfi.engine.Monitor` of its physical values (value in m or rad, bound, violation) every step.
No maths lives here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from wbcvfi.control.controllers import Equality
from wbcvfi.control.tasks import TaskTerms
from wbcvfi.engine import (
    CoalConstraint,
    DistanceConstraint,
    DistanceTask,
    ExternalTask,
    JointLimitCones,
    Monitor,
    PositionTask,
    Task,
    TiltCone,
)
from wbcvfi.engine import Constraint as EngineConstraint
from wbcvfi.errors import ConfigError, UnknownNameError
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import Robot, load_robot
from wbcvfi.engine import cdts, contacts
from wbcvfi.vfi import (
    DistancePair,
    Obstacle,
    RobotPrimitive,
    SinusoidalLinearObstacle,
    StaticObstacle,
    plane_state,
    point_state,
)
from wbcvfi.vfi.joint_limits import joint_cone_sites

__all__ = ["Scene", "Constraint", "Monitor", "build_scene", "environment_shapes"]

Constraint = EngineConstraint  # the runner's constraints are the engine's


@dataclass
class Scene:
    robot: Robot
    kin: Kinematics
    q0: np.ndarray
    obstacles: dict[str, tuple[Obstacle, dict[str, Any]]]
    task: Task | None
    constraints: list[Constraint] = field(default_factory=list)
    shapes: list[Any] = field(default_factory=list)  # coal shapes of the obstacles that have a ``shape``
    cdts: Any = None  # CooperativeFrames of the config's ``cdts`` entry, if any
    equalities: list[Callable[[Kinematics], Any]] = field(default_factory=list)  # kin -> Equality, per step
    equality_names: list[str] = field(default_factory=list)
    support: Any = None  # SupportPolygon of the config's ``support`` entry, if any
    phase_tasks: dict[str, Task] = field(default_factory=dict)


def environment_shapes(obstacles: dict[str, tuple[Obstacle, dict[str, Any]]]) -> list[Any]:
    """coal shapes of the obstacles with a ``shape``; a moving point obstacle carries its shape along."""
    from wbcvfi.vfi.geometry import box, sphere

    out = []
    for name, (obs, spec) in obstacles.items():
        shape = spec.get("shape")
        if not shape:
            continue
        pose: Any = np.asarray(spec["motion"]["position"], float) if spec["motion"]["type"] == "static" else obs
        if shape["type"] == "sphere":
            out.append(sphere(name, shape["radius"], pose))
        elif shape["type"] == "box":
            out.append(box(name, shape["size"], pose))
    return out


def _initial_q(robot: Robot, spec: dict[str, Any] | None, where: str) -> np.ndarray:
    spec = spec or {"q": "q0", "joints": None}
    q = spec.get("q", "q0")
    if isinstance(q, str):
        if q not in robot.reference_configurations:
            raise UnknownNameError("reference configuration", q, robot.reference_configurations, where=where)
        q = robot.reference_configurations[q].copy()
    else:
        q = np.asarray(q, dtype=float)
        if q.shape != (robot.nq,):
            raise ConfigError(f"{where}: initial.q must have {robot.nq} entries, got {q.shape[0]}")
    for jname, val in (spec.get("joints") or {}).items():
        jid = robot.joint_id(jname)
        q[robot.model.joints[jid].idx_q] = float(val)
    return q


def _obstacle(name: str, spec: dict[str, Any]) -> Obstacle:
    m = spec["motion"]
    if m["type"] == "sinusoidal_linear":
        if spec["kind"] != "point":
            raise ConfigError(f"obstacles.{name}: a sinusoidal_linear motion moves a point, not a {spec['kind']}")
        return SinusoidalLinearObstacle(m["start"], a=m["a"], b=m["b"], omega=m["omega"], axis=m["axis"])
    if spec["kind"] == "plane":
        return StaticObstacle("plane", plane_state(m["position"], spec["normal"]).value)
    return StaticObstacle("point", point_state(m["position"]).value)


def _other(value: Any, kind: str, obstacles: dict[str, tuple[Obstacle, dict]], where: str) -> Any:
    """An environment primitive: an obstacle name or an inline {point, normal} / {point, direction}."""
    if isinstance(value, str):
        if value not in obstacles:
            raise UnknownNameError("obstacle", value, obstacles, where=where)
        obs = obstacles[value][0]
        if obs.kind != kind:
            raise ConfigError(f"{where}: obstacle {value!r} is a {obs.kind}, a {kind} is needed here")
        return obs
    if kind == "plane" and set(value) == {"point", "normal"}:
        return StaticObstacle("plane", plane_state(value["point"], value["normal"]).value)
    if kind == "line" and "frame" in value:
        return RobotPrimitive("line", value["frame"], value.get("offset"), value.get("axis", "z"))
    if kind == "line" and set(value) == {"point", "direction"}:
        from wbcvfi.vfi import line_state

        return StaticObstacle("line", line_state(value["point"], value["direction"]).value)
    raise ConfigError(f"{where}: expected an obstacle name or an inline {kind} ({'point, normal' if kind == 'plane' else 'point, direction or frame, axis'}), got {value!r}")


def _options(c: dict[str, Any]) -> dict[str, Any]:
    """The engine options of a constraint entry: side, gains (None: the controller's), residual, safety."""
    return dict(side=c.get("side", "outside"), eta=c.get("eta"), eta_d=c.get("eta_d"), eta_p=c.get("eta_p"),
                use_residual=c.get("use_residual", True), safety=c.get("safety", True), influence=c.get("influence"))


def _distance_constraint(name: str, c: dict[str, Any], kin: Kinematics, other: Any, squared: bool) -> Constraint:
    frames = c["robot"]["frame"] if isinstance(c["robot"]["frame"], list) else [c["robot"]["frame"]]
    for f in frames:
        kin.site(f)  # unknown frames fail here, naming the valid ones
    pairs = [DistancePair(name, RobotPrimitive("point", f, c["robot"]["offset"]), other) for f in frames]
    return DistanceConstraint(name, pairs, d_safe=float(c["d_safe"]), **_options(c))


def _tilt_constraint(name: str, c: dict[str, Any], kin: Kinematics, coop: Any) -> Constraint:
    phi_safe = float(c["phi_safe"])
    opts = _options(c)
    if c["frame"] == cdts.ABSOLUTE:  # the CDTS absolute frame (§6.1.3)
        return cdts.AbsoluteTiltCone(name, coop, axis=c["axis"], reference=c["reference"], phi_safe=phi_safe, **opts)
    kin.site(c["frame"])
    return TiltCone(name, c["frame"], phi_safe=phi_safe, axis=c["axis"], reference=c["reference"], **opts)


def _joint_constraint(name: str, c: dict[str, Any], kin: Kinematics) -> Constraint:
    cones = joint_cone_sites(kin.model, joints=c["joints"])
    return JointLimitCones(name, cones, kin.model, **_options(c))


def _coal_constraint(name: str, c: dict[str, Any], robot: Robot, shapes: list[Any]) -> Constraint:
    from wbcvfi.vfi.geometry import CollisionPairs

    env_pairs = [tuple(p) for p in c["environment_pairs"]] if c["environment_pairs"] else None
    self_pairs = c["self_pairs"]
    if isinstance(self_pairs, list):
        self_pairs = [tuple(p) for p in self_pairs]
    if env_pairs is None and self_pairs is None:
        raise ConfigError(f"constraints.{name}: give environment_pairs and/or self_pairs")
    pairs = CollisionPairs(robot, self_pairs=self_pairs, environment=shapes if env_pairs else (),
                           environment_pairs=env_pairs, side=c["side"])  # far pairs: bounds in the step, exact in the logs
    return CoalConstraint(name, pairs, d_safe=float(c["d_safe"]), **_options(c))


def _com_constraint(name: str, c: dict[str, Any], support: Any) -> Constraint:
    if support is None:
        raise ConfigError(f"constraints.{name}: a com_support constraint needs a top-level 'support' entry")
    return contacts.ComSupport(name, support, float(c["margin"]), **{**_options(c), "side": "outside"})


def _constraint(name: str, c: dict[str, Any], kin: Kinematics, obstacles: dict, robot: Robot, shapes: list[Any],
                coop: Any = None, support: Any = None) -> Constraint:
    where = f"constraints.{name}"
    kind = c["type"]
    if kind == "com_support":
        return _com_constraint(name, c, support)
    if kind == "coal":
        return _coal_constraint(name, c, robot, shapes)
    if kind == "point_point":
        return _distance_constraint(name, c, kin, _other(c["obstacle"], "point", obstacles, where), True)
    if kind == "point_plane":
        return _distance_constraint(name, c, kin, _other(c["plane"], "plane", obstacles, where), False)
    if kind == "point_line":
        return _distance_constraint(name, c, kin, _other(c["line"], "line", obstacles, where), True)
    if kind == "tilt_cone":
        return _tilt_constraint(name, c, kin, coop)
    return _joint_constraint(name, c, kin)


def _posture_task(spec: dict[str, Any], kin: Kinematics, q0: np.ndarray) -> Task:
    """Joint-space task e = q_j − q_ref,j over the 1-DOF joints (a free-flyer base follows), J = selection [rad]."""
    m = kin.model
    joints = [j for j in range(1, m.njoints) if m.joints[j].nq == 1 and m.joints[j].nv == 1]
    iq = np.array([m.joints[j].idx_q for j in joints])
    iv = np.array([m.joints[j].idx_v for j in joints])
    ref = spec["q"]
    if isinstance(ref, str):
        if ref != "initial":
            raise ConfigError(f"task.q: use 'initial' or a list of {m.nq} values, got {ref!r}")
        target = q0[iq].copy()
    else:
        full = np.asarray(ref, dtype=float)
        if full.shape != (m.nq,):
            raise ConfigError(f"task.q: expected {m.nq} values, got {full.shape[0]}")
        target = full[iq]
    S = np.zeros((len(iq), m.nv))
    S[np.arange(len(iq)), iv] = 1.0
    task = ExternalTask(lambda kin, t, so: TaskTerms(kin.q[iq] - target, S, np.zeros(len(iq)),
                                                     np.zeros(len(iq)) if so else None, name="posture"),
                        name="posture")
    task.needs_poses = False  # reads kin.q only: the engine skips the numpy DQ poses
    return task


def _task(spec: dict[str, Any], kin: Kinematics, obstacles: dict, coop: Any = None,
          support: Any = None, q0: np.ndarray | None = None) -> Task:
    """The engine task of a task entry: compiled for frame points (position, point_plane), numpy otherwise."""
    if spec["type"] == "posture":
        return _posture_task(spec, kin, q0)
    if spec["type"] == "support_area":
        if support is None:
            raise ConfigError("task: a support_area task needs a top-level 'support: {feet, foot_size}' entry")
        return contacts.SupportAreaTask(support)
    if spec["frame"] == cdts.ABSOLUTE:  # the CDTS absolute frame (§6.1.3)
        if spec["type"] == "position":
            return cdts.AbsolutePositionTask(coop, spec["offset"], spec["target"])
        plane = _other(spec["plane"], "plane", obstacles, "task.plane")
        return cdts.AbsolutePlaneTask(coop, spec["offset"], plane, float(spec["distance"]))
    kin.site(spec["frame"])
    if spec["type"] == "point_point":
        ball = _other(spec["obstacle"], "point", obstacles, "task.obstacle")
        pair = DistancePair("task", RobotPrimitive("point", spec["frame"], spec["offset"]), ball)
        return contacts.PointDistanceTask(pair, float(spec["distance"]))
    if spec["type"] == "plane_plane":
        surface = _other(spec["plane"], "plane", obstacles, "task.plane")
        hand = kin.site(spec["frame"], spec["offset"])
        return contacts.PlaneContactTask(hand, spec["axis"], surface)
    if spec["type"] == "position":
        return PositionTask(spec["frame"], spec["target"], offset=spec["offset"])
    plane = _other(spec["plane"], "plane", obstacles, "task.plane")
    pair = DistancePair("task", RobotPrimitive("point", spec["frame"], spec["offset"]), plane)
    return DistanceTask(pair, float(spec["distance"]))


def build_scene(cfg: dict[str, Any]) -> Scene:
    """Robot, kinematics, initial q, obstacles, task and constraints of one expanded case config."""
    file = cfg.get("source_file", "<config>")

    def at(where: str, build: Callable[[], Any]) -> Any:
        """Build one part; a bad name inside it becomes a ConfigError naming the file and key path."""
        try:
            return build()
        except UnknownNameError as exc:
            raise ConfigError(f"{file}: {where}: {exc}") from None
        except ConfigError as exc:  # already names its key path
            raise ConfigError(f"{file}: {exc}") from None

    robot = at("robot", lambda: load_robot(cfg["robot"]))
    kin = Kinematics(robot.model)
    q0 = at("initial", lambda: _initial_q(robot, cfg.get("initial"), "initial"))
    obstacles = {n: (at(f"obstacles.{n}", lambda n=n, o=o: _obstacle(n, o)), o)
                 for n, o in (cfg.get("obstacles") or {}).items()}
    coop = at("cdts", lambda: cdts.cooperative_frames(cfg.get("cdts"), kin))
    at("cdts", lambda: cdts.check_config(cfg, coop))
    sup = cfg.get("support")
    support = at("support", lambda: None if not sup else contacts.SupportPolygon(
        kin, sup["feet"], sup["foot_size"], sup.get("contacts")))
    task = None if cfg.get("task") is None else at("task", lambda: _task(cfg["task"], kin, obstacles, coop, support, q0))
    phase_tasks = {n: at(f"phases.{n}.task", lambda p=p: _task(p["task"], kin, obstacles, coop, support, q0))
                   for n, p in (cfg.get("phases") or {}).items()}
    shapes = environment_shapes(obstacles)
    cons = [at(f"constraints.{n}", lambda n=n, c=c: _constraint(n, c, kin, obstacles, robot, shapes, coop, support))
            for n, c in (cfg.get("constraints") or {}).items()]
    so = cfg["controller"]["type"] != "velocity"  # equalities held at acceleration level
    held = contacts.ContactSet()
    eqs = [at(f"equalities.{n}", lambda n=n, e=e: _equality(n, e, robot, coop, kin, so, held))
           for n, e in (cfg.get("equalities") or {}).items()]
    if so and cfg["controller"].get("floating_base") == "unactuated":  # the plant holds the same contacts
        at("controller.floating_base", lambda: _hold_contacts(robot, held))
    return Scene(robot, kin, q0, obstacles, task, cons, shapes, coop, eqs, list(cfg.get("equalities") or {}),
                 support, phase_tasks)


def _hold_contacts(robot: Robot, held: Any) -> None:
    """The plant's velocity constraint: the contacts the controller holds (free-flyer base unactuated)."""
    from wbcvfi.sim.held_contacts import HeldContacts

    if robot.model.joints[1].shortname() != "JointModelFreeFlyer" or robot.constraint is not None:
        raise ConfigError(f"controller.floating_base: unactuated needs a free-flyer robot without a rolling "
                          f"constraint; {robot.name!r} is not one")
    robot.constraint = HeldContacts(robot.model, held)


def _equality(name: str, spec: dict[str, Any], robot: Robot, coop: Any, kin: Kinematics, second_order: bool = False,
              held: Any = None) -> Callable[[Kinematics], Equality]:
    """kin -> the equality rows of one step (at acceleration level with ``second_order``): the CDTS relative
    pose held, the robot's rolling constraint, a frame held fixed (4.58)-(4.60) or a plane held with sliding
    allowed (4.61) (these two register in the contact set ``held``)."""
    if spec["type"] == "fixed_frame":
        kin.site(spec["frame"])  # unknown frames fail here
        return contacts.HeldFrame(spec["frame"], name, spec["hold"], spec["gain"], second_order, held)
    if spec["type"] == "sliding_plane":
        kin.site(spec["frame"])
        return contacts.SlidingPlane(spec["frame"], name, spec["axis"], spec["gain"], second_order, held)
    if spec["type"] == "cdts_relative_pose":
        if coop is None:
            raise ConfigError(f"equalities.{name}: a cdts_relative_pose equality needs a top-level 'cdts' entry")
        return cdts.RelativePoseHold(coop, name, spec["gain"], second_order)
    if robot.constraint is None:
        raise ConfigError(f"equalities.{name}: robot {robot.name!r} has no rolling constraint "
                          "(robots with one: mobile_diffdrive_ur5, mobile_diffdrive_talos_bimanual)")
    A = robot.constraint.matrix

    def rolling(kin: Kinematics) -> Equality:
        M = A(kin.q)
        return Equality(M, np.zeros(M.shape[0]), name)

    rolling.needs_poses = False  # reads only kin.q: the engine skips the Kinematics' DQ poses for it
    return rolling
