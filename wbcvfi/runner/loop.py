"""The control loop of one case: kinematics -> task and VFI rows -> QP -> command -> plant -> log.

Velocity control integrates q with the commanded q̇; torque control runs Pinocchio's forward dynamics
(ABA), so a controller built on any dynamics model is checked against an independent plant. coal
checks the real collision geometry (robot vs environment, robot vs itself) at every step.
"""

from __future__ import annotations

import math
import sys
import threading
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from wbcvfi.control.slack import SafetyRelaxationWarning
from wbcvfi.engine import Controller
from wbcvfi.reports._common import single_threaded_blas
from wbcvfi.vfi.types import DistanceTerms
from wbcvfi.engine.cdts import relative_pose_drift
from wbcvfi.engine.realtime import CollectBetweenSteps
from wbcvfi.runner.after_loop import AfterLoop, obstacle_positions
from wbcvfi.runner.phases import Schedule
from wbcvfi.runner.rowlog import RowLog
from wbcvfi.runner.scene import Scene, build_scene
from wbcvfi.sim import Recorder, TorquePlant, VelocityPlant
from wbcvfi.sim.log import Chunks
from wbcvfi.vfi.joint_limits import acceleration_bounds

__all__ = ["CaseResult", "run_case"]


@dataclass
class CaseResult:
    """Logged signals (T, ...) of a case, its metrics, and what the plots need to know."""

    case: str
    label: str
    signals: dict[str, np.ndarray]
    metrics: dict[str, Any]
    row_names: list[str]
    row_units: dict[str, str]
    row_bounds: dict[str, float]
    collisions: list[tuple[float, str, str]] = field(default_factory=list)
    groups: dict[str, list[str]] = field(default_factory=dict)  # constraint name -> its row names
    mode: str = "velocity"


def _controller(cfg: dict[str, Any], scene: Scene) -> tuple[Controller, str]:
    """The engine controller of a case: every phase's task, every constraint (enforced per phase), the
    equalities, the joint limits (held unless ``limits: none``), the box bounds of the config."""
    from wbcvfi.engine import JointLimits

    c = cfg["controller"]
    relax = None
    if c.get("relax"):
        from wbcvfi.control.slack import SlackOptions

        relax = SlackOptions(weight=c["relax"]["weight"], relax_safety=c["relax"]["safety"])
    mode = "velocity" if c["type"] == "velocity" else "torque"
    limits: Any = "none" if c.get("limits") == "none" else JointLimits(gain=c.get("joint_velocity_gain") or 5.0)
    tasks = [t for t in [scene.task, *scene.phase_tasks.values()] if t is not None]
    common = dict(mode=mode, tasks=tasks, constraints=scene.constraints, equalities=scene.equalities,
                  equality_names=scene.equality_names, damping=c["damping"], limits=limits, backend=c["backend"],
                  fallback=c["fallback"], relax=relax, kinematics=scene.kin)
    if mode == "velocity":
        ctrl = Controller(scene.robot, eta=c["eta"], vfi_eta=c["vfi_eta"], velocity_limit=c.get("velocity_limit"),
                          **common)
    else:
        bounds = None
        if c.get("acceleration_bounds") is not None:  # (3.4) on the task error e (README), both bounds at once
            k34 = c["acceleration_bounds"]
            g = (lambda e: float(np.linalg.norm(e))) if c.get("acceleration_bounds_g") == "norm" else None
            bounds = lambda q, v, e: acceleration_bounds(v, e, k=k34, g=g)  # noqa: E731
        ctrl = Controller(scene.robot, kp=c["kp"], kd=c["kd"], vfi_eta_d=c["vfi_eta_d"], vfi_eta_p=c["vfi_eta_p"],
                          dynamics=c["dynamics"], acceleration_limit=c.get("acceleration_limit"), bounds=bounds,
                          unactuated_base=c.get("floating_base") == "unactuated", **common)
    return ctrl, mode


@contextmanager
def _compile_notice(stream: Any, after: float = 3.0) -> Iterator[None]:
    """If the first step takes longer than ``after`` seconds (numba compiling the engine's kernels: once per
    machine and package version, then loaded from its cache in a fraction of a second), say so on ``stream``."""
    if stream is None:
        yield
        return

    def note() -> None:
        from wbcvfi import numba_cache_dir

        stream.write(f"  compiling the control kernels (first run on this machine, ~1 min; cached in "
                     f"{numba_cache_dir()} for later runs) ...\n")
        stream.flush()

    timer = threading.Timer(after, note)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


class _Progress:
    """One status line per case: rewritten in place on a terminal, a line every ~2 s otherwise."""

    def __init__(self, case: str, steps: int, stream: Any) -> None:
        self.case, self.steps, self.stream = case, steps, stream
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.t0 = self.last = time.perf_counter()

    def update(self, k: int, *, final: bool = False) -> None:
        if self.stream is None:
            return
        now = time.perf_counter()
        if not final and now - self.last < (0.2 if self.tty else 2.0):
            return
        self.last = now
        el = now - self.t0
        left = el / max(k, 1) * (self.steps - k)
        text = f"  [{self.case}] step {k}/{self.steps} ({100.0 * k / max(self.steps, 1):5.1f} %), {el:5.1f} s elapsed"
        text += f", ~{left:4.1f} s left" if not final else ", done"
        self.stream.write(("\r" + text + " ") if self.tty else text + "\n")
        if final and self.tty:
            self.stream.write("\n")
        self.stream.flush()


def run_case(cfg: dict[str, Any], *, progress: Any = sys.stderr, on_step: Callable[..., None] | None = None) -> CaseResult:
    """Simulate one expanded case configuration; returns logs and metrics (see DESIGN.md)."""
    from wbcvfi.vfi.geometry import CollisionChecker

    scene = build_scene(cfg)
    robot, kin = scene.robot, scene.kin
    dt = cfg["time"]["dt"]
    schedule = Schedule(cfg, scene)
    steps = schedule.max_steps(dt)
    ctrl, mode = _controller(cfg, scene)
    schedule.begin(scene, ctrl)
    plant = VelocityPlant(robot, scene.q0, dt=dt) if mode == "velocity" else TorquePlant(robot, scene.q0, dt=dt)
    coll = cfg.get("collision") or {"self": True, "environment": True}
    touched = {n for n, (_, spec) in scene.obstacles.items() if not spec.get("collision", True)}
    checked = [sh for sh in scene.shapes if getattr(sh, "name", None) not in touched]  # objects to touch: not checked
    checker = CollisionChecker(robot, checked if coll["environment"] else (),
                               self_collision=coll["self"])
    rec = Recorder(expect=steps)  # (the logs write into preallocated rows: no heap growth in the loop, sim/log.py)
    relaxed: dict[str, int] = {}
    braking = 0  # steps where the rows could not all hold: the task given up, safety violations minimised
    lemma: dict[str, bool] = {}
    rows_log = RowLog(scene.constraints, expect=steps)  # row:, dist:, viol:, von: of every monitored row
    after = AfterLoop(scene.constraints, kin, checker, rows_log, expect=steps)
    step_log = Chunks((), expect=steps)  # the engine's step times [µs]
    x_rel0 = None  # the CDTS relative pose at the first step
    poses_between = scene.cdts is not None or on_step is not None  # (the support area: the engine's compiled jet)
    eq_names = list(scene.equality_names)
    bar = _Progress(cfg["case"], steps, progress)
    # relaxed safety rows: metrics["relaxed_steps"]; Python's collector runs between steps, not inside them
    with warnings.catch_warnings(), single_threaded_blas(), CollectBetweenSteps() as gc_steps:
        warnings.simplefilter("ignore", SafetyRelaxationWarning)  # (BLAS threads only slow these small products)
        s0, phase0 = plant.state, schedule.phase  # the compiled kernels load here, not in the first timed step
        ctrl.set_task(phase0.task)
        ctrl.enforced, ctrl.active_equalities = phase0.enforced, phase0.equalities
        with _compile_notice(progress):
            ctrl.warm_up(s0.q, s0.v if mode == "torque" else None, s0.t)
        bar.t0 = bar.last = time.perf_counter()  # elapsed and remaining time count the loop, not the compilation
        for k in range(steps):
            s = plant.state
            t = s.t
            phase = schedule.phase
            if phase.task is not ctrl.task:
                ctrl.set_task(phase.task)
            ctrl.enforced = phase.enforced
            ctrl.active_equalities = phase.equalities
            v = s.v if mode == "torque" else None
            tic = time.perf_counter()
            u = ctrl.step(s.q, v, t)
            step_log.append((time.perf_counter() - tic) * 1e6)  # (a Chunks row: written in place)
            # the outputs below read the kinematics at this state: the DQ poses for the CDTS drift and a viewer hook,
            # Pinocchio's placements for the support area; the far coal pairs' exact distances (the step monitored
            # their broad-phase bounds) and the collision checks come after the loop, at the recorded states
            if poses_between:
                if not ctrl.updated_kinematics:
                    kin.update(s.q, v)
            elif scene.support is not None and (kin.q is not s.q or kin.v is not v):  # (the step left them at
                kin.update(s.q, v, poses=False)  # (s.q, v) when it updated them)
            after.step(rows_log.append_from(ctrl, phase.enforced))  # (rows written into the log: no Monitor built)
            if k == 0 and mode == "torque":  # Lemma 4.1 at the initial state, for the enforced second-order rows
                lemma.update(_lemma(ctrl, scene, s.v))
            command = u if mode == "velocity" else ctrl.last_acceleration  # the QP variable of the equalities
            eq_res = _equality_residuals(ctrl.last_equalities, command, eq_names) if eq_names else _NO_SIGNALS
            for nm in ctrl.qp.last_relaxed:
                relaxed[nm] = relaxed.get(nm, 0) + 1
            braking += bool(ctrl.qp.last_braking)
            task_e = ctrl.last_task_error
            acc = ctrl.last_acceleration if mode == "torque" else (u - s.v) / dt
            obs = {}  # (the obstacles' positions, functions of t: after the loop, obstacle_positions)
            if scene.cdts is not None:  # drift of the CDTS relative pose from its initial value
                x_rel = scene.cdts.update().x_rel
                if x_rel0 is None:
                    x_rel0 = x_rel.copy()
                obs["cdts_drift_m"], obs["cdts_drift_rad"] = relative_pose_drift(x_rel, x_rel0)
            e_norm = _norm(task_e)
            e_rec = np.array([e_norm]) if schedule.phased else task_e  # phases: tasks differ in size
            if scene.support is not None:
                obs["support_area"] = float(scene.support.area_jet(kin)[0])  # (4.41), the engine's value at (s.q, v)
            rec.record(t=t, q=s.q, v=s.v, u=u, a=acc, e=e_rec, phase=float(schedule.index), **obs, **eq_res)
            if on_step is not None:
                on_step(t, s.q, scene)
            plant.step(u)
            gc_steps.between_steps()
            bar.update(k + 1)
            running, new_phase = schedule.after_step(plant.state.t, e_norm, dt)
            if new_phase:
                schedule.begin(scene, ctrl)
            if not running:
                break
    bar.update(k + 1, final=True)
    sig = rec.arrays()
    # (the logs' exact distances and the collision checks at the logged states: after_loop.py)
    collided, collisions = after.finish(sig["q"], sig["v"] if mode == "torque" else None, sig["t"])
    sig = _with_rows(sig, collided, {**rows_log.signals(), **obstacle_positions(scene.obstacles, sig["t"])})
    step_us = step_log.array()
    sig["step_us"] = step_us  # the engine's step time [µs] (timing, not a state)
    names, groups = rows_log.row_names(), rows_log.groups()
    units, bounds = rows_log.units_bounds()
    metrics = _metrics(sig, names, step_us, dt)
    if mode == "torque" and cfg["controller"].get("floating_base") != "unactuated":  # ∫‖τ − g(q)‖dt (Table 6.1,
        # README); not with an unactuated base, where contact forces carry part of the weight and g(q) is not τ's share
        metrics["control_effort_without_gravity"] = _effort_without_gravity(robot.model, sig["q"], sig["u"], dt)
    first: dict[str, float] = {}
    for t_hit, g1, g2 in collisions:
        first.setdefault(f"{g1} | {g2}", float(t_hit))
    metrics["collision_pairs"] = dict(list(first.items())[:20])  # the first 20 colliding pairs, first time [s]
    if schedule.phased:
        metrics["max_violation_enforced"] = {nm: float(sig[f"von:{nm}"].max()) for nm in names}
        metrics["phases"] = schedule.outcomes
        metrics["task_done"] = schedule.succeeded
    metrics["relaxed_steps"] = relaxed
    metrics["safety_braking_steps"] = braking
    metrics["equality_residual"] = {k[3:]: float(sig[k].max()) for k in sig if k.startswith("eq:")}
    if scene.cdts is not None:
        metrics["cdts_relative_drift"] = {"translation_m": float(sig["cdts_drift_m"].max()),
                                          "rotation_rad": float(sig["cdts_drift_rad"].max())}
    metrics["lemma_4_1_ok"] = lemma
    from wbcvfi.engine.limits import joint_limit_report

    metrics["joint_limits"] = {"enforced": ctrl.limits.any,
                               "worst_violation": joint_limit_report(robot.model, sig["q"], sig["v"],
                                                                     sig["u"] if mode == "torque" else None)}
    metrics["qp"] = {"backend": ctrl.qp.backend, "fallback": ctrl.qp.solver.backend if cfg["controller"]["fallback"] else None,
                     "fallback_steps": ctrl.qp.fallback_count}
    return CaseResult(cfg["case"], cfg["label"], sig, metrics, names, units, bounds, collisions,
                      groups, mode)


_NO_SIGNALS: dict[str, float] = {}  # (a scene without equalities: no eq: signals; never written)


def _equality_residuals(held: list[Any], command: np.ndarray, names: list[str]) -> dict[str, float]:
    """The ``eq:<name>`` signals of a step: max |A u − b| of each equality held at that step (``held``, the
    controller's ``last_equalities``), 0.0 for those not held in this phase."""
    res = {e.name: float(np.abs(e.A @ command - e.b).max()) for e in held}
    return {f"eq:{n}": res.get(n, 0.0) for n in names}


def _norm(e: np.ndarray) -> float:
    """‖e‖₂ of the task error, ``float(numpy.linalg.norm(e))`` bit for bit (numpy forms √(eᵀe) for a real
    vector): the square root of the dot product for a float64 vector, without numpy.linalg's Python-level code
    between the control steps."""
    if type(e) is np.ndarray and e.ndim == 1 and e.dtype == np.float64:
        return math.sqrt(e.dot(e))
    return float(np.linalg.norm(e))


def _with_rows(sig: dict[str, np.ndarray], collided: np.ndarray,
               rows: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The run's signals with ``collided`` after ``phase`` and the rows' (:class:`~wbcvfi.runner.rowlog.RowLog`) and
    the obstacles' after it: t, q, v, u, a, e, phase, collided, the rows, the obstacles, the CDTS drift, the support
    area, the equalities."""
    out: dict[str, np.ndarray] = {}
    for key, val in sig.items():
        out[key] = val
        if key == "phase":
            out["collided"] = collided
            out.update(rows)
    return out


def _lemma(ctrl: Controller, scene: Scene, v: np.ndarray) -> dict[str, bool]:
    """Lemma 4.1's sufficient conditions at the initial state for every enforced second-order row."""
    from wbcvfi.vfi.lemma import check_terms

    out: dict[str, bool] = {}
    for c in scene.constraints:
        jets = ctrl.last_row_jets.get(c.name)
        if c.name not in ctrl.enforced or jets is None or jets.shape[0] == 0:
            continue
        J = jets[:, 3:]
        names = list(ctrl.last_row_names[c.name])
        terms = DistanceTerms(jets[:, 0], J, jets[:, 1] - J @ v, jets[:, 2], np.zeros(len(names)), names)
        eta_d = c.eta_d if c.eta_d is not None else ctrl.defaults["vfi_eta_d"]
        eta_p = c.eta_p if c.eta_p is not None else ctrl.defaults["vfi_eta_p"]
        chk = check_terms(terms, v, eta_d=eta_d, eta_p=eta_p, d_safe=c.safe(), side=c.side, use_residual=True)
        out.update({nm: bool(ok) for nm, ok in zip(chk.names, chk.ok)})
    return out


def _effort_without_gravity(model: Any, q: np.ndarray, tau: np.ndarray, dt: float) -> float:
    """∫‖τ − g(q)‖dt [N·m·s] over the logged steps (rectangle rule, as ``control_effort``), g(q) the generalized
    gravity torque (Pinocchio's computeGeneralizedGravity at each logged q)."""
    import pinocchio as pin

    data = model.createData()
    g = np.array([pin.computeGeneralizedGravity(model, data, qk) for qk in q]).reshape(tau.shape)
    return float(np.linalg.norm(tau - g, axis=1).sum() * dt)


def _metrics(sig: dict[str, np.ndarray], names: list[str], step_us: np.ndarray, dt: float) -> dict[str, Any]:
    u = sig["u"]
    return {
        "steps": int(u.shape[0]),
        "collided": bool(sig["collided"].any()),
        "first_collision_time": float(sig["t"][np.argmax(sig["collided"] > 0)]) if sig["collided"].any() else None,
        "min_distance": {nm: float(sig[f"dist:{nm}"].min()) for nm in names},
        "max_violation": {nm: float(sig[f"viol:{nm}"].max()) for nm in names},
        "task_error_final": float(np.linalg.norm(sig["e"][-1])),
        "control_effort": float(np.linalg.norm(u, axis=1).sum() * dt),
        "step_time_us": {"median": float(np.median(step_us)), "p90": float(np.percentile(step_us, 90)),
                         "p99": float(np.percentile(step_us, 99)), "max": float(np.max(step_us)),
                         "first": float(step_us[0]),  # (the kernels were loaded by Controller.warm_up before it)
                         "steps_over_100ms": int(np.count_nonzero(step_us > 1e5))},
    }
