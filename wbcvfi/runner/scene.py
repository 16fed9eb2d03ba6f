"""Scene of one experiment case: robot, obstacles, task and constraints built from a validated config.

Each :class:`Constraint` turns the kinematics at time t into :class:`~wbcvfi.vfi.types.DistanceTerms`,
into VFI rows (first order for velocity control, second order for torque control), and into
*monitored* physical quantities for the metrics: for every row its value (m or rad), its bound and
its violation (how far past the bound, 0 if not).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from wbcvfi.control.controllers import Equality
from wbcvfi.control.tasks import TaskTerms, distance_task, position_task
from wbcvfi.errors import ConfigError, UnknownNameError
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import Robot, load_robot
from wbcvfi.runner import cdts, contacts
from wbcvfi.vfi import (
    DistancePair,
    DistanceTerms,
    Obstacle,
    RobotPrimitive,
    SafeDistance,
    SinusoidalLinearObstacle,
    StaticObstacle,
    VFIRows,
    distance_terms,
    first_order_rows,
    plane_state,
    point_state,
    second_order_rows,
)
from wbcvfi.vfi.angle import tilt_cone
from wbcvfi.vfi.joint_limits import joint_cone_sites, joint_limit_cones

__all__ = ["Scene", "Constraint", "Monitor", "build_scene", "environment_shapes"]


@dataclass
class Monitor:
    """Physical values of a constraint's rows (k,): ``value`` (what is plotted: a distance [m], the tilt
    angle [rad], a joint's clearance to its nearest limit [rad]), its ``bound``, the ``violation`` (how far
    past the bound, >= 0) and the ``distance`` reported as min_distance: the distance itself for distance
    rows, the angular clearance phi_safe - phi for cones, the clearance to the nearest limit for joints."""

    names: list[str]
    value: np.ndarray
    bound: np.ndarray
    violation: np.ndarray
    unit: str
    distance: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.distance is None:
            self.distance = self.value


@dataclass
class Constraint:
    """One named constraint of the config (it may produce several rows, e.g. joint-limit cones)."""

    name: str
    kind: str
    cfg: dict[str, Any]
    evaluate: Callable[[Kinematics, float, bool], DistanceTerms]
    monitor: Callable[[DistanceTerms, np.ndarray], Monitor]
    d_safe: Any = 0.0  # in the units of the distance function (squared for squared distances)
    side: str = "outside"

    def gains(self, defaults: dict[str, float]) -> tuple[float, float]:
        """(eta_d, eta_p) of the second-order rows: the constraint's own or the controller's defaults."""
        c = self.cfg
        return (c["eta_d"] if c["eta_d"] is not None else defaults["vfi_eta_d"],
                c["eta_p"] if c["eta_p"] is not None else defaults["vfi_eta_p"])

    def lemma(self, terms: DistanceTerms, v: np.ndarray, defaults: dict[str, float]) -> Any:
        """Lemma 4.1 at the initial state (warns, naming the row, when its conditions fail)."""
        from wbcvfi.vfi.lemma import check_terms

        eta_d, eta_p = self.gains(defaults)
        return check_terms(terms, v, eta_d=eta_d, eta_p=eta_p, d_safe=self.d_safe, side=self.side,
                           use_residual=self.cfg["use_residual"])

    def rows(self, terms: DistanceTerms, v: np.ndarray | None, defaults: dict[str, float],
             monitor: Monitor | None = None) -> VFIRows:
        """VFI rows: first order (v is None) or second order (torque control).

        With an ``influence`` distance [m] and the step's ``monitor``, rows whose physical margin past
        d_safe exceeds it get b = +inf (inactive, still present and monitored): far pairs, whose small
        Jacobian would otherwise have to cancel large curvature terms J̇q̇, do not over-constrain the QP.
        """
        c = self.cfg
        common = dict(d_safe=self.d_safe, side=self.side, use_residual=c["use_residual"], safety=c["safety"])
        if v is None:
            eta = c["eta"] if c["eta"] is not None else defaults["vfi_eta"]
            rows = first_order_rows(terms, eta=eta, **common)
        else:
            eta_d, eta_p = self.gains(defaults)
            rows = second_order_rows(terms, v, eta_d=eta_d, eta_p=eta_p, **common)
        influence = c.get("influence")
        if influence is not None and monitor is not None:
            sign = 1.0 if self.side == "outside" else -1.0
            far = sign * (monitor.value - monitor.bound) > influence
            if far.any():
                rows.b = np.where(far, np.inf, rows.b)
        return rows


@dataclass
class Scene:
    robot: Robot
    kin: Kinematics
    q0: np.ndarray
    obstacles: dict[str, tuple[Obstacle, dict[str, Any]]]
    task: Callable[[Kinematics, float, bool], TaskTerms]
    constraints: list[Constraint] = field(default_factory=list)
    shapes: list[Any] = field(default_factory=list)  # coal shapes of the obstacles that have a ``shape``
    cdts: Any = None  # CooperativeFrames of the config's ``cdts`` entry, if any
    equalities: list[Callable[[Kinematics], Any]] = field(default_factory=list)  # kin -> Equality, per step
    equality_names: list[str] = field(default_factory=list)
    support: Any = None  # SupportPolygon of the config's ``support`` entry, if any
    phase_tasks: dict[str, Callable[[Kinematics, float, bool], TaskTerms]] = field(default_factory=dict)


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


def _distance_constraint(name: str, c: dict[str, Any], kin: Kinematics, other: Any, squared: bool) -> Constraint:
    frames = c["robot"]["frame"] if isinstance(c["robot"]["frame"], list) else [c["robot"]["frame"]]
    for f in frames:
        kin.site(f)  # unknown frames fail here, naming the valid ones
    pairs = [DistancePair(name, RobotPrimitive("point", f, c["robot"]["offset"]), other) for f in frames]
    d_safe = float(c["d_safe"])
    sd = SafeDistance(d_safe).squared() if squared else d_safe

    def evaluate(kin: Kinematics, t: float, second_order: bool) -> DistanceTerms:
        terms = distance_terms(kin, pairs, t=t, second_order=second_order)
        if len(pairs) == 1:
            return terms
        i = int(np.argmin(terms.d))  # closest robot point, as in the thesis' torso-arm constraint (§4.3)
        return DistanceTerms(terms.d[i:i + 1], terms.J[i:i + 1], terms.zeta[i:i + 1],
                             None if terms.Jdot_qdot is None else terms.Jdot_qdot[i:i + 1],
                             None if terms.zeta_dot is None else terms.zeta_dot[i:i + 1], [name])

    sign = 1.0 if c["side"] == "outside" else -1.0

    def monitor(terms: DistanceTerms, q: np.ndarray) -> Monitor:
        val = np.sqrt(np.maximum(terms.d, 0.0)) if squared else terms.d
        return Monitor([name], val, np.array([d_safe]), np.maximum(0.0, sign * (d_safe - val)), "m")

    return Constraint(name, c["type"], c, evaluate, monitor, sd, c["side"])


def _tilt_constraint(name: str, c: dict[str, Any], kin: Kinematics, coop: Any) -> Constraint:
    phi_safe = float(c["phi_safe"])
    if c["frame"] == cdts.ABSOLUTE:  # the CDTS absolute frame (§6.1.3)
        def evaluate(kin: Kinematics, t: float, second_order: bool) -> DistanceTerms:
            return cdts.absolute_tilt_terms(coop, c["axis"], c["reference"], phi_safe, second_order, name)
    else:
        kin.site(c["frame"])

        def evaluate(kin: Kinematics, t: float, second_order: bool) -> DistanceTerms:
            return tilt_cone(kin, c["frame"], phi_safe=phi_safe, axis=c["axis"], reference=c["reference"],
                             second_order=second_order, name=name)

    def monitor(terms: DistanceTerms, q: np.ndarray) -> Monitor:
        f = (2.0 - 2.0 * np.cos(phi_safe)) - terms.d  # f = 2 - 2 cos(phi) (4.29)
        phi = np.arccos(np.clip(1.0 - f / 2.0, -1.0, 1.0))
        return Monitor([name], phi, np.array([phi_safe]), np.maximum(0.0, phi - phi_safe), "rad", phi_safe - phi)

    return Constraint(name, "tilt_cone", c, evaluate, monitor, 0.0, "outside")


def _joint_constraint(name: str, c: dict[str, Any], kin: Kinematics) -> Constraint:
    cones = joint_cone_sites(kin.model, joints=c["joints"])
    lo = np.array([kin.model.lowerPositionLimit[k.idx_q] for k in cones])
    hi = np.array([kin.model.upperPositionLimit[k.idx_q] for k in cones])
    iq = np.array([k.idx_q for k in cones], dtype=int)

    def evaluate(kin: Kinematics, t: float, second_order: bool) -> DistanceTerms:
        return joint_limit_cones(kin, cones=cones, second_order=second_order)

    def monitor(terms: DistanceTerms, q: np.ndarray) -> Monitor:
        qj = q[iq]
        margin = np.minimum(qj - lo, hi - qj)  # distance to the nearest limit [rad]
        return Monitor(list(terms.names), margin, np.zeros(len(iq)), np.maximum(0.0, -margin), "rad")

    return Constraint(name, "joint_limit_cones", c, evaluate, monitor, 0.0, "outside")


def _coal_constraint(name: str, c: dict[str, Any], robot: Robot, shapes: list[Any]) -> Constraint:
    from wbcvfi.vfi.geometry import CollisionPairs

    env_pairs = [tuple(p) for p in c["environment_pairs"]] if c["environment_pairs"] else None
    self_pairs = c["self_pairs"]
    if isinstance(self_pairs, list):
        self_pairs = [tuple(p) for p in self_pairs]
    if env_pairs is None and self_pairs is None:
        raise ConfigError(f"constraints.{name}: give environment_pairs and/or self_pairs")
    pairs = CollisionPairs(robot, self_pairs=self_pairs, environment=shapes if env_pairs else (),
                           environment_pairs=env_pairs)
    d_safe = float(c["d_safe"])
    sign = 1.0 if c["side"] == "outside" else -1.0

    def evaluate(kin: Kinematics, t: float, second_order: bool) -> DistanceTerms:
        return pairs.distance_terms(kin, t=t, second_order=second_order)

    def monitor(terms: DistanceTerms, q: np.ndarray) -> Monitor:
        k = terms.k
        return Monitor(list(terms.names), terms.d, np.full(k, d_safe), np.maximum(0.0, sign * (d_safe - terms.d)), "m")

    return Constraint(name, "coal", c, evaluate, monitor, d_safe, c["side"])


def _com_constraint(name: str, c: dict[str, Any], support: Any) -> Constraint:
    if support is None:
        raise ConfigError(f"constraints.{name}: a com_support constraint needs a top-level 'support' entry")
    margin = float(c["margin"])

    def evaluate(kin: Kinematics, t: float, second_order: bool) -> DistanceTerms:
        if second_order:
            raise ConfigError(f"constraints.{name}: com_support rows are first order (velocity control) only")
        return support.com_terms(margin, name)

    def monitor(terms: DistanceTerms, q: np.ndarray) -> Monitor:
        d = np.array([terms.d.min()])  # the CoM projection's clearance to the shrunk polygon [m]
        return Monitor([name], d, np.zeros(1), np.maximum(0.0, -d), "m")

    return Constraint(name, "com_support", c, evaluate, monitor, 0.0, "outside")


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


def _posture_task(spec: dict[str, Any], kin: Kinematics, q0: np.ndarray) -> Callable[[Kinematics, float, bool], TaskTerms]:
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
    return lambda kin, t, so: TaskTerms(kin.q[iq] - target, S, name="posture")


def _task(spec: dict[str, Any], kin: Kinematics, obstacles: dict, coop: Any = None,
          support: Any = None, q0: np.ndarray | None = None) -> Callable[[Kinematics, float, bool], TaskTerms]:
    if spec["type"] == "posture":
        return _posture_task(spec, kin, q0)
    if spec["type"] == "support_area":
        if support is None:
            raise ConfigError("task: a support_area task needs a top-level 'support: {feet, foot_size}' entry")
        return lambda kin, t, so: support.area_task()
    if spec["frame"] == cdts.ABSOLUTE:  # the CDTS absolute frame (§6.1.3)
        if spec["type"] == "position":
            target = np.asarray(spec["target"], dtype=float)
            return lambda kin, t, so: cdts.absolute_position_task(coop, spec["offset"], target, so)
        plane = _other(spec["plane"], "plane", obstacles, "task.plane")
        dist = float(spec["distance"])
        return lambda kin, t, so: distance_task(cdts.absolute_plane_terms(coop, spec["offset"], plane, t, so, "task"),
                                                dist, name="task")
    kin.site(spec["frame"])
    if spec["type"] == "point_point":
        ball = _other(spec["obstacle"], "point", obstacles, "task.obstacle")
        pair = [DistancePair("task", RobotPrimitive("point", spec["frame"], spec["offset"]), ball)]
        target = float(spec["distance"])
        return lambda kin, t, so: distance_task(contacts.euclidean(distance_terms(kin, pair, t=t, second_order=so),
                                                                   kin.v if so else None), target, name="task")
    if spec["type"] == "plane_plane":
        surface = _other(spec["plane"], "plane", obstacles, "task.plane")
        hand = kin.site(spec["frame"], spec["offset"])
        return lambda kin, t, so: contacts.plane_task_terms(kin, hand, spec["axis"], surface.state(t).value)
    if spec["type"] == "position":
        site = kin.site(spec["frame"], spec["offset"])
        target = np.asarray(spec["target"], dtype=float)
        return lambda kin, t, so: position_task(kin, site, target, second_order=so)
    plane = _other(spec["plane"], "plane", obstacles, "task.plane")
    pair = [DistancePair("task", RobotPrimitive("point", spec["frame"], spec["offset"]), plane)]
    dist = float(spec["distance"])
    return lambda kin, t, so: distance_task(distance_terms(kin, pair, t=t, second_order=so), dist, name="task")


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
    eqs = [at(f"equalities.{n}", lambda n=n, e=e: _equality(n, e, robot, coop, kin))
           for n, e in (cfg.get("equalities") or {}).items()]
    return Scene(robot, kin, q0, obstacles, task, cons, shapes, coop, eqs, list(cfg.get("equalities") or {}),
                 support, phase_tasks)


def _equality(name: str, spec: dict[str, Any], robot: Robot, coop: Any, kin: Kinematics) -> Callable[[Kinematics], Equality]:
    """kin -> the equality rows of one step: the CDTS relative pose held, the robot's rolling constraint,
    a frame held fixed (4.58)-(4.60) or a plane held with sliding allowed (4.61)."""
    if spec["type"] == "fixed_frame":
        kin.site(spec["frame"])  # unknown frames fail here
        return contacts.HeldFrame(spec["frame"], name, spec["hold"], spec["gain"])
    if spec["type"] == "sliding_plane":
        kin.site(spec["frame"])
        return lambda kin: contacts.sliding_plane_equality(kin, spec["frame"], spec["axis"], name)
    if spec["type"] == "cdts_relative_pose":
        if coop is None:
            raise ConfigError(f"equalities.{name}: a cdts_relative_pose equality needs a top-level 'cdts' entry")
        return lambda kin: cdts.relative_pose_equality(coop, name)
    if robot.constraint is None:
        raise ConfigError(f"equalities.{name}: robot {robot.name!r} has no rolling constraint "
                          "(robots with one: mobile_diffdrive_ur5, mobile_diffdrive_talos_bimanual)")
    A = robot.constraint.matrix
    return lambda kin: Equality(A(kin.q), np.zeros(A(kin.q).shape[0]), name)
