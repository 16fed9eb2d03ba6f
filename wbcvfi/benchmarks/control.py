"""Benchmark of one full control step: kinematics, all VFI rows, a verified QP solve (thesis §6.1).

Scene: the cup-on-table setup of §6.1.1-6.1.2 on ``talos_upper_body`` (torso 2 + left arm 7 = 9 DOF),
built with the public APIs the experiment runner uses:

- task: signed distance of the point ``gripper_left_base_link`` + [-0.12, 0, 0] to the table plane
  z = 0.75 (normal +z), driven to 0 (:func:`~wbcvfi.vfi.distance_terms` + :func:`~wbcvfi.control.tasks.distance_task`);
- the 15 constraint rows of §6.1: 1 tilt cone (x-axis of the gripper within φ_safe = 0.1 rad of the
  vertical), 4 lateral point-plane rows (x = 0.30 / 0.55, y = 0.18 / 0.42, d_safe 0.01 m), the
  torso-arm point-line squared distance (gripper point vs the z-axis line of ``torso_2_link``,
  d_safe 0.07 m squared), 9 joint-limit cones; first-order rows (η = 1) for the velocity QP,
  second-order rows (η_d = 1.5, η_p = 0.3) for the torque QP. The 5 distance rows and the task share one
  :func:`~wbcvfi.vfi.distance_terms` call, the cones one :func:`~wbcvfi.vfi.joint_limits.joint_limit_cones`
  call, and the 15 rows go through one ``first_order_rows`` / ``second_order_rows`` call;
- controllers: the compiled path (:class:`~wbcvfi.vfi.compiled.RowProgram` with the task row first +
  :class:`~wbcvfi.control.compiled.CompiledController`: one compiled kinematics-and-rows kernel, the compiled
  dual active-set QP, every answer KKT-checked in the step), and, as the baseline in the same run, the numpy
  path ``VelocityController(9, eta=0.36, damping=0.01)`` and
  ``TorqueController(AccelerationController(9, kp=0.3, kd=1.5, damping=0.01), PinocchioDynamics)``,
  ProxQP (the default backend) and quadprog.

The closed loop runs on the library's plants (velocity: integrated q̇; torque: Pinocchio ABA), so the
QP is warm-started like in a run. After ``warmup`` steps, ``steps`` steps are timed: the full step
(kinematics -> rows -> QP [-> M, n and τ]) and its split (numpy path: kinematics = ``Kinematics.update``;
rows = distance terms, task, cones and VFI rows; QP = ``build`` + ``solve``; compiled path: kinematics =
the forward-pass and site-jet kernels, rows = the rest of ``RowProgram.jets``, QP = the rest of
``CompiledController.step`` (assembly, solve, KKT check and the Python around them), each re-run on the
same state outside the timed step; dynamics = ``mass_and_bias`` and τ = n + M a). Every timed ProxQP and
compiled answer is checked against quadprog on the same problem (outside the timed region): the largest
|Δu| is reported, and for the compiled path the largest KKT residual and the fallback count. numpy's BLAS runs single-threaded in the timed loops (its threads
only add synchronisation on these small products, and on a loaded 2-core machine they made every step
2-3x slower); one extra velocity run with the default BLAS threads shows that effect.

Baselines in the same process: Pinocchio ``computeJointJacobians`` + ``getFrameJacobian`` for the 15 row
frames (the gripper for the tilt, plane and torso-arm rows, each cone joint's frame), its second-order
counterpart (``computeJointJacobiansTimeVariation`` + ``getFrameJacobianTimeVariation``), quadprog alone and
the bare ProxQP loop (``update`` + ``solve``, same settings, no checks) on the benchmark's own QPs.

    wbcvfi bench control [--out runs/bench/control.json]
    python -m wbcvfi.benchmarks.control [--out ...] [--steps 600] [--warmup 200]

JSON: ``{"machine": {...}, "controllers": {NAME: {"step_time_us": {"median", "p90"}, "split_us":
{part: {"median", "p90"}}, "max_abs_du_vs_quadprog": float, "meets_target": bool, ...}}, "baselines":
{...}, "target_us": 90}`` (all times in µs).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

DEFAULT_OUT = Path("runs/bench/control.json")
TARGET_US = 90.0
Q_INIT = np.array([0.0, 0.0, -0.292, 0.534, -0.26, -1.186, 0.454, -0.25, -0.477])
HAND = "gripper_left_base_link"
HAND_OFFSET = np.array([-0.12, 0.0, 0.0])
TABLE_Z = 0.75
LATERAL = (  # (name, point on the plane, normal): the hand stays on the positive side
    ("plane_x_min", (0.30, 0.0, 0.0), (1.0, 0.0, 0.0)),
    ("plane_x_max", (0.55, 0.0, 0.0), (-1.0, 0.0, 0.0)),
    ("plane_y_min", (0.0, 0.18, 0.0), (0.0, 1.0, 0.0)),
    ("plane_y_max", (0.0, 0.42, 0.0), (0.0, -1.0, 0.0)),
)
D_SAFE_PLANE = 0.01
D_SAFE_TORSO = 0.07
PHI_SAFE = 0.1
ETA_VFI, ETA_D, ETA_P = 1.0, 1.5, 0.3


class Scene:
    """The robot, kinematics, distance pairs, cones, safe distances and controllers of the benchmark."""

    def __init__(self, backend: str = "proxqp") -> None:
        from wbcvfi.control.compiled import CompiledController
        from wbcvfi.control.controllers import (
            AccelerationController, PinocchioDynamics, TorqueController, VelocityController,
        )
        from wbcvfi.kinematics import Kinematics
        from wbcvfi.robots import load_robot
        from wbcvfi.vfi import DistancePair, RobotPrimitive, SafeDistance, StaticObstacle, plane_state
        from wbcvfi.vfi.joint_limits import joint_cone_sites

        self.robot = load_robot("talos_upper_body")
        self.model = self.robot.model
        self.kin = Kinematics(self.model)
        hand = RobotPrimitive("point", HAND, HAND_OFFSET)
        table = StaticObstacle("plane", plane_state([0.0, 0.0, TABLE_Z], [0.0, 0.0, 1.0]).value)
        # one batch: the task pair first, then the 4 lateral planes and the torso-arm line
        self.pairs = [DistancePair("task", hand, table)]
        self.pairs += [DistancePair(n, hand, StaticObstacle("plane", plane_state(p, nrm).value)) for n, p, nrm in LATERAL]
        self.pairs.append(DistancePair("torso_arm", RobotPrimitive("point", HAND),
                                       RobotPrimitive("line", "torso_2_link", axis="z")))
        self.cones = joint_cone_sites(self.model)  # precomputed once
        if len(self.cones) != 9:
            raise RuntimeError(f"expected 9 joint-limit cones, got {len(self.cones)}")
        # rows in the order: tilt cone, 4 planes, torso-arm, 9 cones; per-row safe distances
        torso = SafeDistance(D_SAFE_TORSO).squared()
        k = 1 + len(LATERAL) + 1 + len(self.cones)
        val, dot, ddot = np.zeros(k), np.zeros(k), np.zeros(k)
        val[1:5] = D_SAFE_PLANE
        val[5], dot[5], ddot[5] = float(torso.value), float(torso.dot), float(torso.ddot)
        self.d_safe = SafeDistance(val, dot, ddot)
        self.program = self.compiled_program()
        self.fast_velocity = CompiledController.velocity(self.program, eta=0.36, row_eta=ETA_VFI, d_safe=self.d_safe,
                                                         damping=0.01)
        self.fast_torque = CompiledController.acceleration(self.program, kp=0.3, kd=1.5, eta_d=ETA_D, eta_p=ETA_P,
                                                           d_safe=self.d_safe, damping=0.01)
        self.velocity = VelocityController(9, eta=0.36, damping=0.01, backend=backend)
        self.torque = TorqueController(AccelerationController(9, kp=0.3, kd=1.5, damping=0.01, backend=backend),
                                       PinocchioDynamics(self.model))

    def compiled_program(self) -> Any:
        """The same task + 15 rows as one :class:`~wbcvfi.vfi.compiled.RowProgram` (task row first)."""
        from wbcvfi.vfi.compiled import RowProgram

        prog = RowProgram(self.kin).add_pairs(self.pairs[:1])
        prog.add_tilt_cone(HAND, phi_safe=PHI_SAFE, axis="x", name="tilt_cone")
        return prog.add_pairs(self.pairs[1:]).add_joint_cones(self.cones)

    # ------------------------------------------------------------------------------ one step
    def terms(self, second_order: bool) -> tuple[Any, Any]:
        """(task, constraint DistanceTerms (15 rows)) at the last kinematics update."""
        from wbcvfi.control.tasks import distance_task
        from wbcvfi.vfi import concatenate, distance_terms
        from wbcvfi.vfi.angle import tilt_cone
        from wbcvfi.vfi.joint_limits import joint_limit_cones

        kin = self.kin
        dist = distance_terms(kin, self.pairs, second_order=second_order)
        task = distance_task(dist.select([0]), 0.0, name="task")
        tilt = tilt_cone(kin, HAND, phi_safe=PHI_SAFE, axis="x", second_order=second_order, name="tilt_cone")
        cones = joint_limit_cones(kin, cones=self.cones, second_order=second_order)
        return task, concatenate([tilt, dist.select(range(1, 6)), cones])

    def rows(self, terms: Any, v: np.ndarray | None) -> Any:
        from wbcvfi.vfi import first_order_rows, second_order_rows

        if v is None:
            return first_order_rows(terms, eta=ETA_VFI, d_safe=self.d_safe)
        return second_order_rows(terms, v, eta_d=ETA_D, eta_p=ETA_P, d_safe=self.d_safe)


def _stats(a: np.ndarray) -> dict[str, float]:
    return {"median": float(np.median(a)), "p90": float(np.percentile(a, 90))}


def _plant_and_reference(scene: Scene, mode: str, dt: float, check: bool) -> tuple[Any, Any]:
    """The plant of ``mode`` at Q_INIT and the quadprog solver that checks the timed answers (or None)."""
    from wbcvfi.control.qp import QPSolver
    from wbcvfi.sim import TorquePlant, VelocityPlant

    plant = VelocityPlant(scene.robot, Q_INIT, dt=dt) if mode == "velocity" else TorquePlant(scene.robot, Q_INIT, dt=dt)
    return plant, (QPSolver(9, backend="quadprog") if check else None)


def _torque(dyn: Any, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """τ = n + M a (3.7) with (M, n) from ``dyn``."""
    M, nle = dyn.mass_and_bias(q, v)
    return nle + M @ a


def _states(plant: Any, n: int) -> Any:
    """(k, q, v) of the plant's state before each of ``n`` steps (the caller steps the plant)."""
    for k in range(n):
        s = plant.state
        yield k, s.q, s.v


def _loop(scene: Scene, mode: str, warmup: int, steps: int, dt: float, check: bool) -> dict[str, Any]:
    """Closed loop of ``warmup + steps`` steps; per timed step the wall times [µs] of each part."""

    kin = scene.kin
    plant, ref = _plant_and_reference(scene, mode, dt, check)
    parts = ["kinematics", "rows", "qp", "qp_build", "qp_solve"] + ([] if mode == "velocity" else ["dynamics"])
    T = {p: np.zeros(steps) for p in ["total", *parts]}
    problems, du, active, resolved = [], 0.0, 0, 0
    inner = scene.velocity if mode == "velocity" else scene.torque.inner
    dyn = scene.torque.dynamics
    pc = time.perf_counter
    for k, q, v in _states(plant, warmup + steps):
        t0 = pc()
        if mode == "velocity":
            kin.update(q)
            t1 = pc()
            task, terms = scene.terms(False)
            rows = scene.rows(terms, None)
            t2 = pc()
            prob = inner.build(task, rows=[rows])
            t3 = pc()
            u = x = inner.solve(prob)
            t4 = t5 = pc()
        else:  # TorqueController.step, opened up to time its parts
            kin.update(q, v)
            t1 = pc()
            task, terms = scene.terms(True)
            rows = scene.rows(terms, v)
            t2 = pc()
            prob = inner.build(task, v, rows=[rows])
            t3 = pc()
            x = inner.solve(prob)
            t4 = pc()
            u = _torque(dyn, q, v, x)
            t5 = pc()
        if k >= warmup:
            i = k - warmup
            for p, t in zip(T, (t5 - t0, t1 - t0, t2 - t1, t4 - t2, t3 - t2, t4 - t3, t5 - t4)):
                T[p][i] = t * 1e6
            problems.append(prob)
            res = inner.last_result
            active += int(np.count_nonzero(np.abs(res.z) > 1e-9))
            resolved += int(res.resolved)
            if ref is not None:
                du = max(du, float(np.abs(x - ref.solve(prob).x).max()))
        plant.step(u)
    out: dict[str, Any] = {"step_time_us": _stats(T["total"]), "split_us": {p: _stats(T[p]) for p in parts}}
    if check:
        out["max_abs_du_vs_quadprog"] = du
    out["mean_active_rows"] = active / steps
    out["resolved_steps"] = resolved
    out["final_q"] = plant.state.q.tolist()
    out["_problems"] = problems
    return out


def _loop_compiled(scene: Scene, mode: str, warmup: int, steps: int, dt: float, check: bool) -> dict[str, Any]:
    """Closed loop on the compiled path: ``CompiledController.step`` (kinematics, rows, QP, KKT check in
    compiled code) [+ Pinocchio M, n and τ]. The split re-runs the kinematics kernels and the row jets on the
    same state outside the timed step; every answer is checked against quadprog on the step's QPProblem."""
    from wbcvfi.kinematics.compiled import forward_pass, site_jets

    plant, ref = _plant_and_reference(scene, mode, dt, check)
    ctrl = scene.fast_velocity if mode == "velocity" else scene.fast_torque
    prog, dyn = scene.program, scene.torque.dynamics
    kin_tables, site_tables, _, _, _, scratch, _, _ = prog._compiled or prog._compile()
    parts = ["kinematics", "rows", "qp"] + ([] if mode == "velocity" else ["dynamics"])
    T = {p: np.zeros(steps) for p in ["total", "step", "jets", *parts]}
    du, kkt, active = 0.0, 0.0, 0
    fallbacks0 = ctrl.fallback_count
    pc = time.perf_counter
    for k, q, v in _states(plant, warmup + steps):
        t0 = pc()
        if mode == "velocity":
            u = x = ctrl.step(q)
            t1 = t2 = pc()
        else:
            x = ctrl.step(q, v)
            t1 = pc()
            u = _torque(dyn, q, v, x)
            t2 = pc()
        if k >= warmup:
            i = k - warmup
            vv = None if mode == "velocity" else v
            t3 = pc()
            forward_pass(q, prog._zero_v if vv is None else vv, *kin_tables[:7], *scratch[:4])
            site_jets(*scratch[:4], kin_tables[7], *site_tables, scratch[4])
            t4 = pc()
            prog.jets(q, vv)
            t5 = pc()
            T["total"][i], T["step"][i] = (t2 - t0) * 1e6, (t1 - t0) * 1e6
            T["kinematics"][i], T["jets"][i] = (t4 - t3) * 1e6, (t5 - t4) * 1e6
            T["rows"][i] = T["jets"][i] - T["kinematics"][i]
            T["qp"][i] = T["step"][i] - T["jets"][i]
            if mode != "velocity":
                T["dynamics"][i] = (t2 - t1) * 1e6
            kkt = max(kkt, ctrl.last_kkt)
            active += int(np.count_nonzero(ctrl.last_multipliers > 1e-12))
            if ref is not None:
                du = max(du, float(np.abs(x - ref.solve(ctrl.problem()).x).max()))
        plant.step(u)
    out: dict[str, Any] = {"step_time_us": _stats(T["total"]), "split_us": {p: _stats(T[p]) for p in parts}}
    if check:
        out["max_abs_du_vs_quadprog"] = du
    out["max_kkt_residual"] = kkt
    out["fallbacks"] = ctrl.fallback_count - fallbacks0
    out["mean_active_rows"] = active / steps
    out["final_q"] = plant.state.q.tolist()
    return out


def engine_controller(scene: Scene, mode: str, limits: str = "none") -> Any:
    """The same task + 15 rows as library objects on the engine (:class:`wbcvfi.engine.Controller`), the path
    ``wbcvfi run`` takes; ``limits="all"`` adds the default joint-limit box."""
    from wbcvfi.engine import Controller, DistanceConstraint, DistanceTask, JointLimitCones, TiltCone
    from wbcvfi.vfi import DistancePair

    opts: dict[str, Any] = {"eta": ETA_VFI} if mode == "velocity" else {"eta_d": ETA_D, "eta_p": ETA_P}
    planes = [DistanceConstraint(p.name, [p], d_safe=D_SAFE_PLANE, **opts) for p in scene.pairs[1:5]]
    cons = [TiltCone("tilt_cone", HAND, phi_safe=PHI_SAFE, axis="x", **opts), *planes,
            DistanceConstraint("torso_arm", [scene.pairs[5]], d_safe=D_SAFE_TORSO, **opts),
            JointLimitCones("joint_limit", scene.cones, scene.model, **opts)]
    task = DistanceTask(DistancePair("task", scene.pairs[0].robot, scene.pairs[0].other), 0.0)
    gains = {"eta": 0.36} if mode == "velocity" else {"kp": 0.3, "kd": 1.5}
    return Controller(scene.robot, mode=mode, task=task, constraints=cons, damping=0.01, limits=limits, **gains)


def _loop_engine(scene: Scene, mode: str, warmup: int, steps: int, dt: float, check: bool,
                 limits: str = "none") -> dict[str, Any]:
    """Closed loop on the engine: ``Controller.step`` (compiled rows, the one QP, KKT check [, M, n and τ]);
    every answer is checked against quadprog on the step's QPProblem (outside the timed step)."""
    plant, ref = _plant_and_reference(scene, mode, dt, check)
    ctrl = engine_controller(scene, mode, limits)
    times = np.zeros(steps)
    du = 0.0
    pc = time.perf_counter
    for k, q, v in _states(plant, warmup + steps):
        t0 = pc()
        u = ctrl.step(q, None if mode == "velocity" else v)
        t1 = pc()
        if k >= warmup:
            times[k - warmup] = (t1 - t0) * 1e6
            if ref is not None:
                x = u if mode == "velocity" else ctrl.last_acceleration
                du = max(du, float(np.abs(x - ref.solve(ctrl.qp.problem()).x).max()))
        plant.step(u)
    out: dict[str, Any] = {"step_time_us": _stats(times), "p99_us": float(np.percentile(times, 99)),
                           "fallbacks": ctrl.qp.fallback_count, "final_q": plant.state.q.tolist()}
    if check:
        out["max_abs_du_vs_quadprog"] = du
    return out


def _cycle(problems: list[Any], fn: Callable[[Any], Any]) -> Callable[[], Any]:
    state = {"i": 0}

    def call() -> Any:
        p = problems[state["i"] % len(problems)]
        state["i"] += 1
        return fn(p)
    return call


def _baselines(scene: Scene, problems: dict[str, list[Any]], reps: int) -> dict[str, Any]:
    """Pinocchio Jacobians of the row frames, quadprog alone and bare ProxQP on the benchmark's QPs."""
    import pinocchio as pin
    import quadprog
    from proxsuite import proxqp

    from wbcvfi.reports._common import time_calls

    def timed(fn: Callable[[], Any]) -> dict[str, float]:
        return _stats(time_calls(fn, reps, warmup=50))

    model, data = scene.model, scene.model.createData()
    # one frame per row: the gripper (tilt, 4 planes, torso-arm), the joint's own frame for each cone
    fids = [model.getFrameId(HAND)] * 6 + [model.getFrameId(c.joint) for c in scene.cones]
    q, v = Q_INIT.copy(), np.full(model.nv, 0.1)
    LWA = pin.LOCAL_WORLD_ALIGNED

    def jac() -> None:
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        for f in fids:
            pin.getFrameJacobian(model, data, f, LWA)

    def jac_dot() -> None:
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        pin.updateFramePlacements(model, data)
        for f in fids:
            pin.getFrameJacobian(model, data, f, LWA)
            pin.getFrameJacobianTimeVariation(model, data, f, LWA)

    def quadprog_solve(p: Any) -> Any:  # rows C x <= u as -C x >= -u (no box in these problems)
        return quadprog.solve_qp(p.H, -p.g, -p.C.T.copy(), -p.u, 0)

    out: dict[str, Any] = {
        "frames": [model.frames[f].name for f in fids],
        "pinocchio_jacobians_15_frames_us": timed(jac),
        "pinocchio_jacobians_and_derivatives_15_frames_us": timed(jac_dot),
    }
    settings = scene.velocity.solver.proxqp_settings
    for name, probs in problems.items():
        out[f"quadprog_alone_{name}_us"] = timed(_cycle(probs, quadprog_solve))
        p0 = probs[0]
        qp = proxqp.dense.QP(p0.n, 0, p0.n_in, False)
        for key, value in settings.items():
            setattr(qp.settings, key, value)
        qp.init(p0.H, p0.g, None, None, p0.C, p0.l, p0.u)
        qp.solve()
        qp.settings.initial_guess = proxqp.InitialGuess.COLD_START_WITH_PREVIOUS_RESULT

        def raw(p: Any, qp: Any = qp) -> None:
            qp.update(p.H, p.g, None, None, p.C, p.l, p.u, update_preconditioner=True)
            qp.solve()
        out[f"proxqp_bare_{name}_us"] = timed(_cycle(probs, raw))
    return out


def _machine() -> dict[str, Any]:
    import pinocchio as pin

    load = list(os.getloadavg()) if hasattr(os, "getloadavg") else []
    return {"python": platform.python_version(), "numpy": np.__version__, "pinocchio": pin.__version__,
            "cpus": os.cpu_count(), "loadavg_start": load, "platform": platform.platform()}


def run(out: str | Path | None = None, *, steps: int = 600, warmup: int = 200, dt: float = 0.01,
        check: bool = True, quiet: bool = False) -> dict[str, Any]:
    """Run the benchmark, print a table and write JSON to ``out`` (default runs/bench/control.json)."""
    from wbcvfi.reports._common import save_report, single_threaded_blas

    result: dict[str, Any] = {"benchmark": "control", "robot": "talos_upper_body", "rows": 15, "target_us": TARGET_US,
                              "steps": steps, "warmup": warmup, "dt": dt, "machine": _machine(), "controllers": {}}
    problems: dict[str, list[Any]] = {}
    with single_threaded_blas() as single:
        result["blas_single_threaded"] = bool(single)
        compiled_scene = Scene()
        for mode in ("velocity", "torque"):
            r = _loop_compiled(compiled_scene, mode, warmup, steps, dt, check)
            r["backend"] = "compiled (numba rows + active-set QP, KKT-checked)"
            r["meets_target"] = r["step_time_us"]["median"] <= TARGET_US
            result["controllers"][f"{mode}/compiled"] = r
        for mode in ("velocity", "torque"):  # the path users run: the engine, with and without joint limits
            for limits in ("none", "all"):
                r = _loop_engine(compiled_scene, mode, warmup, steps, dt, check, limits)
                r["backend"] = "engine (wbcvfi.engine.Controller)" + (", joint limits held" if limits == "all" else "")
                r["meets_target"] = r["step_time_us"]["median"] <= TARGET_US
                result["controllers"][f"{mode}/engine" + ("+limits" if limits == "all" else "")] = r
        for backend in ("proxqp", "quadprog"):
            scene = Scene(backend)
            for mode in ("velocity", "torque"):
                r = _loop(scene, mode, warmup, steps, dt, check and backend == "proxqp")
                if backend == "proxqp":
                    problems[mode] = r["_problems"]
                del r["_problems"]
                r["backend"] = backend
                r["meets_target"] = r["step_time_us"]["median"] <= TARGET_US
                result["controllers"][f"{mode}/{backend}"] = r
        result["baselines"] = _baselines(Scene(), problems, max(steps, 500))
    if single:  # the same velocity loop with numpy's default BLAS threads
        r = _loop(Scene("proxqp"), "velocity", warmup // 2, max(steps // 3, 100), dt, False)
        result["velocity_proxqp_default_blas_threads"] = {"step_time_us": r["step_time_us"], "split_us": r["split_us"]}
    result["machine"]["loadavg_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else []
    if not quiet:
        _print(result)
    save_report(result, out, DEFAULT_OUT, quiet=quiet)
    return result


def _print(r: dict[str, Any]) -> None:
    m = r["machine"]
    fmt = lambda xs: ", ".join(f"{x:.2f}" for x in xs)  # noqa: E731
    print(f"control step, {r['robot']}, task + {r['rows']} rows: median / p90 over {r['steps']} steps after "
          f"{r['warmup']} warm-up steps [us]; load average {fmt(m['loadavg_start'])} -> {fmt(m['loadavg_end'])}, "
          f"{m['cpus']} CPUs, BLAS single-threaded: {r['blas_single_threaded']}")
    head = (f"  {'controller':<18} {'median':>7} {'p90':>7}  | {'kinem.':>6} {'rows':>6} {'QP':>6} "
            f"({'build':>5} {'solve':>5}) {'M,n,tau':>7} | {'max|du| vs quadprog':>19}  {'<= 90?':>6}")
    print(head)
    print("  " + "-" * (len(head) - 2))
    for name, c in r["controllers"].items():
        if "split_us" not in c:  # the engine: the whole step (no split)
            du = f"{c['max_abs_du_vs_quadprog']:19.1e}" if "max_abs_du_vs_quadprog" in c else f"{'-':>19}"
            print(f"  {name:<18} {c['step_time_us']['median']:7.1f} {c['step_time_us']['p90']:7.1f}  | "
                  f"{'(whole step, p99 ' + format(c['p99_us'], '.1f') + ')':>46} | {du}  "
                  f"{'yes' if c['meets_target'] else 'no':>6}")
            continue
        s = {k: v["median"] for k, v in c["split_us"].items()}
        dyn = f"{s['dynamics']:7.1f}" if "dynamics" in s else f"{'-':>7}"
        du = f"{c['max_abs_du_vs_quadprog']:19.1e}" if "max_abs_du_vs_quadprog" in c else f"{'-':>19}"
        build = f"({s['qp_build']:5.1f} {s['qp_solve']:5.1f})" if "qp_build" in s else f"({'fused':>11})"
        print(f"  {name:<18} {c['step_time_us']['median']:7.1f} {c['step_time_us']['p90']:7.1f}  | {s['kinematics']:6.1f} "
              f"{s['rows']:6.1f} {s['qp']:6.1f} {build} {dyn} | {du}  "
              f"{'yes' if c['meets_target'] else 'no':>6}")
    for name, c in r["controllers"].items():
        if "max_kkt_residual" in c:
            print(f"  {name}: max KKT residual {c['max_kkt_residual']:.1e}, fallbacks {c['fallbacks']}, "
                  f"mean active rows {c['mean_active_rows']:.2f}")
    if "velocity_proxqp_default_blas_threads" in r:
        t = r["velocity_proxqp_default_blas_threads"]["step_time_us"]
        print(f"  velocity/proxqp with numpy's default BLAS threads: median {t['median']:.1f}, p90 {t['p90']:.1f}")
    b = r["baselines"]
    st = lambda key: f"{b[key]['median']:.1f} (p90 {b[key]['p90']:.1f})"  # noqa: E731
    print("  baselines, same process [us]:")
    print(f"    Pinocchio computeJointJacobians + 15 getFrameJacobian        {st('pinocchio_jacobians_15_frames_us')}")
    print(f"    Pinocchio ...TimeVariation + 15 (J, J_dot)                   {st('pinocchio_jacobians_and_derivatives_15_frames_us')}")
    for mode in ("velocity", "torque"):
        if f"quadprog_alone_{mode}_us" in b:
            print(f"    {mode} QPs: quadprog alone {st(f'quadprog_alone_{mode}_us')}, "
                  f"bare ProxQP update+solve {st(f'proxqp_bare_{mode}_us')}")
    print(f"  target: median <= {r['target_us']:.0f} us per controller")


def main(argv: list[str] | None = None, prog: str | None = None) -> None:
    """Command line: ``--out FILE``, ``--steps N``, ``--warmup N``."""
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(DEFAULT_OUT), help="JSON output path (default %(default)s)")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--warmup", type=int, default=200)
    args = ap.parse_args(argv)
    run(args.out, steps=args.steps, warmup=args.warmup)


if __name__ == "__main__":
    main()
