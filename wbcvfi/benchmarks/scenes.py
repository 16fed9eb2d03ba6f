"""Benchmark of two heavy control scenes on the engine, the numpy oracle path timed beside it in the same run.

- ``talos_upper_body_coal48``: Talos torso + left arm (9 DOF), velocity control, the gripper driven to a
  point low beside the torso, 48 convex-hull coal pairs held at d_safe = 0.01 m (45 arm–torso self pairs
  and 3 arm–table pairs, broad phase at 5 cm past d_safe, contact rows of near-parallel faces), joint limits.
- ``talos_feet_hand_com``: the full Talos (free-flyer, 34 DOF), velocity control, both soles held by
  fixed-frame equalities (4.58)–(4.59), the right hand driven to a point ahead, the CoM ground projection
  kept inside the feet's support polygon (4.62) with a 2 cm margin, joint limits.

Each scene runs in closed loop on the library's velocity plant for ``steps`` steps (after ``warmup``);
every engine step is timed (median, p90, p99, max [µs]); the numpy oracle
(:class:`~wbcvfi.engine.oracle.NumpyOracle`, the numpy row functions and ProxQP) is timed at every
``stride``-th state of the same run, and its command compared with the engine's (largest relative |Δu|).

    wbcvfi bench scenes [--out runs/bench/scenes.json] [--steps 400] [--warmup 50] [--stride 10]
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from wbcvfi.reports._common import save_report, single_threaded_blas

__all__ = ["run", "main", "build_scene"]

DEFAULT_OUT = Path("runs") / "bench" / "scenes.json"
SCENES = ("talos_upper_body_coal48", "talos_feet_hand_com")


def build_scene(name: str) -> tuple[Any, Any, np.ndarray]:
    """(robot, engine Controller, q0) of a benchmark scene."""
    from wbcvfi.engine import CoalConstraint, Controller, PositionTask
    from wbcvfi.engine.contacts import ComSupport, HeldFrame, SupportPolygon
    from wbcvfi.robots import load_robot
    from wbcvfi.vfi import geometry as geo

    if name == "talos_upper_body_coal48":
        robot = load_robot("talos_upper_body")
        table = geo.box("table", [0.8, 1.2, 0.05], [0.55, 0.0, 0.72])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # pairs intersecting at q0 are excluded (and named) by CollisionPairs
            pairs = geo.CollisionPairs(
                robot, self_pairs=[(["base_link", "torso_1_link", "torso_2_link"], ["arm_left_*", "wrist_left_*",
                                                                                     "gripper_left_*"])],
                environment=[table], environment_pairs=[(["arm_left_5_link", "arm_left_6_link", "arm_left_7_link"],
                                                         ["table"])])
        ctrl = Controller(robot, mode="velocity", task=PositionTask("gripper_left_base_link", [0.25, 0.25, 0.8]),
                          constraints=[CoalConstraint("coal", pairs, d_safe=0.01, influence=0.05, eta=1.0)],
                          eta=1.0, damping=0.01)
        return robot, ctrl, robot.q0.copy()
    if name == "talos_feet_hand_com":
        robot = load_robot("talos")
        q0 = robot.reference_configurations["half_sitting"].copy()
        ctrl = Controller(robot, mode="velocity", task=PositionTask("gripper_right_base_link", [0.75, -0.3, 0.9]),
                          eta=1.0, damping=0.05)
        support = SupportPolygon(ctrl.kin, ["left_sole_link", "right_sole_link"], [0.2, 0.12])
        ctrl.kin.update(q0)
        com = ComSupport("com", support, 0.02, eta=1.0)
        feet = [HeldFrame("left_sole_link", "left_foot"), HeldFrame("right_sole_link", "right_foot")]
        ctrl = Controller(robot, mode="velocity", task=ctrl.task, constraints=[com], equalities=feet,
                          equality_names=["left_foot", "right_foot"], eta=1.0, damping=0.05, kinematics=ctrl.kin)
        return robot, ctrl, q0
    from wbcvfi.errors import UnknownNameError

    raise UnknownNameError("scene", name, SCENES)


def _pct(t: np.ndarray) -> dict[str, float]:
    return {"median": float(np.median(t)), "p90": float(np.percentile(t, 90)), "p99": float(np.percentile(t, 99)),
            "max": float(np.max(t))}


def run_scene(name: str, *, steps: int, warmup: int, stride: int) -> dict[str, Any]:
    """One scene's closed loop: engine step times, oracle step times at the same states, largest |Δu|."""
    from wbcvfi.engine.oracle import NumpyOracle
    from wbcvfi.sim import VelocityPlant

    robot, ctrl, q0 = build_scene(name)
    oracle = NumpyOracle(ctrl)
    plant = VelocityPlant(robot, q0, dt=0.01)
    eng, orc, worst = [], [], 0.0
    for k in range(warmup + steps):
        s = plant.state
        tic = time.perf_counter()
        u = ctrl.step(s.q, None, s.t)
        dt_us = (time.perf_counter() - tic) * 1e6
        if k >= warmup:
            eng.append(dt_us)
            if (k - warmup) % stride == 0:
                tic = time.perf_counter()
                u0 = oracle.step(s.q, None, s.t)
                orc.append((time.perf_counter() - tic) * 1e6)
                worst = max(worst, float(np.abs(u - u0).max() / (1.0 + np.abs(u0).max())))
        plant.step(u)
    e, o = np.asarray(eng), np.asarray(orc)
    return {"nv": robot.nv, "steps": steps, "step_time_us": _pct(e), "oracle_step_time_us": _pct(o),
            "speedup_median": float(np.median(o) / np.median(e)), "max_rel_du_vs_oracle": worst,
            "fallback_steps": ctrl.qp.fallback_count}


def run(out: str | Path | None = None, *, steps: int = 400, warmup: int = 50, stride: int = 10,
        scenes: list[str] | None = None) -> dict[str, Any]:
    """Run the benchmark (see the module docstring) and write its JSON."""
    report: dict[str, Any] = {"scenes": {}}
    with single_threaded_blas():
        for name in scenes or list(SCENES):
            r = report["scenes"][name] = run_scene(name, steps=steps, warmup=warmup, stride=max(1, stride))
            print(f"{name:26s} engine median {r['step_time_us']['median']:8.1f} us (p99 {r['step_time_us']['p99']:.1f})"
                  f"  | oracle median {r['oracle_step_time_us']['median']:8.1f} us"
                  f"  | max rel du {r['max_rel_du_vs_oracle']:.1e}", flush=True)
    save_report(report, out, DEFAULT_OUT)
    return report


def main(argv: list[str] | None = None, prog: str | None = None) -> None:
    """Command line: ``--out FILE``, ``--steps``, ``--warmup``, ``--stride``, ``--scenes``."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="JSON output path (default %(default)s)")
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--warmup", type=int, default=50)
    parser.add_argument("--stride", type=int, default=10)
    parser.add_argument("--scenes", nargs="+", choices=SCENES, default=None)
    args = parser.parse_args(argv)
    if args.steps < 1 or args.warmup < 0 or args.stride < 1:
        parser.error("--steps and --stride must be >= 1, --warmup >= 0")
    run(args.out, steps=args.steps, warmup=args.warmup, stride=args.stride, scenes=args.scenes)


if __name__ == "__main__":
    main()
