"""Your own URDF: a self-collision-safe reach with first-order VFIs on the real (coal) geometry.

``models/reacher4.urdf`` is a 4-joint planar arm (cylinder links). Its tip is sent to a point close to
its own base, which it can only reach by folding. Velocity control (3.1) with one first-order VFI row
(4.1) per self-collision pair, d_safe = 1 cm, on coal's witness-point distances
(:class:`wbcvfi.vfi.geometry.CollisionPairs`); the same reach without the rows folds the arm through
itself, which coal's exact collision check reports.

    python examples/own_urdf_reach.py [--duration 6.0] [--urdf models/reacher4.urdf] [--json]

``--duration`` (or ``WBCVFI_EXAMPLE_DURATION``) sets the simulated time [s].

Bringing your own robot is three calls: Pinocchio reads the URDF, the collision pairs are set up
(all pairs on different joints, minus those touching at the reference configuration, as for the
catalogue's built-in robots), and :class:`wbcvfi.robots.Robot` holds it together.
"""

from __future__ import annotations

import argparse
import json
import os
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin

from wbcvfi.control.controllers import VelocityController
from wbcvfi.control.tasks import position_task
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import Robot
from wbcvfi.robots.build import remove_pairs_in_contact
from wbcvfi.robots.sources import setup_collision_pairs
from wbcvfi.sim import VelocityPlant
from wbcvfi.vfi import first_order_rows
from wbcvfi.vfi.geometry import CollisionChecker, CollisionPairs

URDF = Path(__file__).resolve().parents[1] / "models" / "reacher4.urdf"
TARGET = np.array([0.10, -0.10, 0.10])  # [m]: 0.14 m from the base axis (the arm is 1 m long): it must fold
D_SAFE = 0.01  # [m]


def load_urdf_robot(path: str | Path, q0: np.ndarray | None = None) -> Robot:
    """A :class:`Robot` from any URDF with collision geometry (fixed base)."""
    model, collision, visual = pin.buildModelsFromUrdf(str(path))
    q0 = pin.neutral(model) if q0 is None else np.asarray(q0, dtype=float)
    setup_collision_pairs(model, collision)
    remove_pairs_in_contact(model, collision, q0)  # e.g. neighbouring links that touch at their joint
    return Robot(name=model.name, model=model, collision_model=collision, visual_model=visual, q0=q0,
                 description=f"from {Path(path).name}", key_frames={"tool": "tip"}, source=str(path))


def simulate(robot: Robot, duration: float, dt: float, vfi: bool) -> dict:
    kin = Kinematics(robot.model)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pairs touching at q0 were already removed above
        pairs = CollisionPairs(robot, self_pairs="all")
        checker = CollisionChecker(robot, self_collision=True)
    ctrl = VelocityController(robot.nv, eta=2.0, damping=0.02)
    plant = VelocityPlant(robot, robot.q0, dt=dt)
    d_min, collided_steps = np.inf, 0
    for _ in range(int(round(duration / dt))):
        s = plant.state
        kin.update(s.q)
        terms = pairs.distance_terms(kin)  # d [m], J, per self pair (real geometry)
        d_min = min(d_min, float(terms.d.min()))
        collided_steps += bool(checker.check(kin, s.t))
        rows = [first_order_rows(terms, eta=2.0, d_safe=D_SAFE)] if vfi else []
        task = position_task(kin, "tip", TARGET)
        u = ctrl.step(task, rows=rows, lower=-robot.velocity_limit, upper=robot.velocity_limit)
        plant.step(u)
    kin.update(plant.state.q)
    # coal reports no penetration depth for these primitive pairs (a huge negative number): say "penetrated"
    return {"min_self_distance_m": d_min if d_min > -1.0 else None, "penetrated": d_min < 0.0,
            "collided_steps": collided_steps, "pairs": len(pairs.pairs),
            "task_error_m": float(np.linalg.norm(position_task(kin, "tip", TARGET).e)),
            "q_final": plant.state.q.tolist()}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=float(os.environ.get("WBCVFI_EXAMPLE_DURATION", 6.0)),
                        help="simulated time [s] (default 6, or $WBCVFI_EXAMPLE_DURATION)")
    parser.add_argument("--dt", type=float, default=0.01, help="control step [s]")
    parser.add_argument("--urdf", default=str(URDF), help="the URDF (default models/reacher4.urdf)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    args = parser.parse_args(argv)
    robot = load_urdf_robot(args.urdf, q0=[0.4, 0.6, 0.6, 0.6])
    out = {"robot": robot.name, "nv": robot.nv, "d_safe_m": D_SAFE,
           "with_vfi": simulate(robot, args.duration, args.dt, vfi=True),
           "without_vfi": simulate(robot, args.duration, args.dt, vfi=False)}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{robot.name}: {robot.nv} joints, {out['with_vfi']['pairs']} self-collision pairs")
        for case in ("with_vfi", "without_vfi"):
            r = out[case]
            closest = "penetrated" if r["penetrated"] else f"{r['min_self_distance_m']:+.4f} m"
            print(f"  {case:12s}: closest self distance {closest} (d_safe {D_SAFE} m), "
                  f"colliding steps {r['collided_steps']}, tip {r['task_error_m']:.3f} m from the target")
    return out


if __name__ == "__main__":
    main()
