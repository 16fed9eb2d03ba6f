"""Benchmark of the coal-backed distance pairs: mesh vs convex-hull distance per pair, and the
full :meth:`wbcvfi.vfi.geometry.CollisionPairs.distance_terms` call for Talos' arm–torso pairs.

    python -m wbcvfi.benchmarks.geometry [--out runs/bench/geometry.json] [--steps 300]

Prints and writes JSON (all times in µs, after a warm-up):

- ``pair_distance``: {robot: {"mesh": {"median", "p90"}, "hull": {...}, "pairs", "speedup_median"}},
  statistics over the pairs of each pair's median coal distance time (``coal.distance``);
- ``distance_terms``: {variant: {"median", "p90"}} over a smooth trajectory of ``steps``
  configurations, for talos_upper_body's arm–torso pairs (first order; second order with the
  curvature term; the attached approximation; ``*_numpy``: the numpy modules, ``compiled=False``, timed in
  the same run as the baseline of the compiled rows); ``kinematics_update_only`` is the
  ``Kinematics.update(q, v)`` that precedes each call (not included), ``coal_only`` is
  pinocchio.computeDistances on the same hull pairs plus reading the witness points;
- ``check_collisions``: the mesh collision check of all talos_upper_body self pairs per step.
"""

from __future__ import annotations

import argparse
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from wbcvfi.kinematics import Kinematics
from wbcvfi.reports._common import save_report
from wbcvfi.robots import Robot, load_robot
from wbcvfi.vfi import geometry as geo

DEFAULT_OUT = Path("runs/bench/geometry.json")
#: talos_upper_body: every torso/base geometry against every left-arm geometry (SRDF-filtered).
ARM_TORSO = [(["base_link", "torso_1_link", "torso_2_link"], ["arm_left_*", "wrist_left_*", "gripper_left_*"])]


def _stats(times_us: np.ndarray) -> dict[str, float]:
    return {"median": float(np.median(times_us)), "p90": float(np.percentile(times_us, 90))}


def _time_calls(fn: Callable[[int], Any], n: int, warmup: int) -> np.ndarray:
    """Wall time [µs] of fn(i) for i in range(n), after ``warmup`` untimed calls."""
    for i in range(warmup):
        fn(i)
    out = np.empty(n)
    for i in range(n):
        t = time.perf_counter()
        fn(i)
        out[i] = (time.perf_counter() - t) * 1e6
    return out


def _pair_times(robot: Robot, pairs: list[tuple[str, str]], repeats: int) -> dict[str, Any]:
    """Median coal.distance time of every pair at q0, on the meshes and on their hulls."""
    cm = robot.collision_model
    data, gdata = robot.model.createData(), pin.GeometryData(cm)
    pin.forwardKinematics(robot.model, data, robot.q0)
    pin.updateGeometryPlacements(robot.model, data, cm, gdata)
    req = coal.DistanceRequest()
    req.gjk_tolerance = 1e-9
    per: dict[str, list[float]] = {"mesh": [], "hull": []}
    for a, b in pairs:
        ia, ib = cm.getGeometryId(a), cm.getGeometryId(b)
        Ta, Tb = (coal.Transform3s(gdata.oMg[i].rotation, gdata.oMg[i].translation) for i in (ia, ib))
        ga, gb = cm.geometryObjects[ia].geometry, cm.geometryObjects[ib].geometry
        for kind, (g1, g2) in (("mesh", (ga, gb)), ("hull", (geo.convex_hull(ga), geo.convex_hull(gb)))):
            def call(_: int, g1: Any = g1, g2: Any = g2, Ta: Any = Ta, Tb: Any = Tb) -> None:
                coal.distance(g1, Ta, g2, Tb, req, coal.DistanceResult())  # fresh result: no pruning by a stale bound

            t = _time_calls(call, repeats, warmup=3)
            per[kind].append(float(np.median(t)))
    mesh, hull = np.array(per["mesh"]), np.array(per["hull"])
    return {"pairs": len(pairs), "mesh": _stats(mesh), "hull": _stats(hull),
            "speedup_median": float(np.median(mesh / hull))}


def _trajectory(robot: Robot, steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Smooth configurations/velocities around q0 (rad, rad/s)."""
    rng = np.random.default_rng(seed)
    amp, freq, phase = 0.3 * rng.uniform(0.5, 1, robot.nv), rng.uniform(0.5, 2, robot.nv), rng.uniform(0, 6, robot.nv)
    t = np.linspace(0.0, 5.0, steps)[:, None]
    q = robot.q0 + amp * np.sin(freq * t + phase)
    v = amp * freq * np.cos(freq * t + phase)
    return q, v


def _distance_terms_times(robot: Robot, steps: int, seed: int) -> dict[str, Any]:
    qs, vs = _trajectory(robot, steps, seed)
    kin = Kinematics(robot.model)
    report: dict[str, Any] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", geo.PairExcludedWarning)
        variants = {
            "first_order": (geo.CollisionPairs(robot, self_pairs=ARM_TORSO), False),
            "second_order_curvature": (geo.CollisionPairs(robot, self_pairs=ARM_TORSO), True),
            "second_order_attached": (geo.CollisionPairs(robot, self_pairs=ARM_TORSO, second_order="attached"), True),
            # the baselines in the same run: the numpy modules the compiled rows replaced (their test oracle)
            "first_order_numpy": (geo.CollisionPairs(robot, self_pairs=ARM_TORSO, compiled=False), False),
            "second_order_curvature_numpy": (geo.CollisionPairs(robot, self_pairs=ARM_TORSO, compiled=False), True),
        }
    for name, (pairs, second) in variants.items():
        def call(i: int, pairs: geo.CollisionPairs = pairs, second: bool = second) -> None:
            kin.update(qs[i % steps], vs[i % steps] if second else None)
            pairs.distance_terms(kin, second_order=second)

        report[name] = _stats(_time_calls(call, steps, warmup=20))
        report["pairs"] = len(pairs)
    kin_times = _time_calls(lambda i: kin.update(qs[i % steps], vs[i % steps]), steps, warmup=20)
    report["kinematics_update_only"] = _stats(kin_times)
    coal_model = variants["first_order"][0]._model
    data = robot.model.createData()

    def coal_only(i: int) -> None:
        pin.forwardKinematics(robot.model, data, qs[i % steps])
        coal_model.compute(data)

    report["coal_only"] = _stats(_time_calls(coal_only, steps, warmup=20))
    return report


def run(out: str | Path | None = None, *, steps: int = 300, repeats: int = 30, seed: int = 0) -> dict[str, Any]:
    """Run all measurements; returns and writes the JSON report (see the module docstring)."""
    ur5, talos = load_robot("ur5"), load_robot("talos_upper_body")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", geo.PairExcludedWarning)
        talos_pairs = geo.CollisionPairs(talos, self_pairs=ARM_TORSO).pairs
    report: dict[str, Any] = {"steps": steps, "repeats": repeats, "seed": seed, "units": "us"}
    report["pair_distance"] = {
        "ur5": _pair_times(ur5, ur5.collision_pair_names(), repeats),
        "talos_upper_body_arm_torso": _pair_times(talos, talos_pairs, repeats),
    }
    for robot_name, entry in report["pair_distance"].items():
        print(f"{robot_name}: {entry['pairs']} pairs, mesh median {entry['mesh']['median']:.1f} us "
              f"(p90 {entry['mesh']['p90']:.1f}), hull median {entry['hull']['median']:.2f} us "
              f"(p90 {entry['hull']['p90']:.2f}), speedup x{entry['speedup_median']:.0f}")
    report["distance_terms"] = _distance_terms_times(talos, steps, seed)
    for name, st in report["distance_terms"].items():
        if isinstance(st, dict):
            print(f"talos arm-torso {name}: median {st['median']:.0f} us, p90 {st['p90']:.0f} us")
    checker = geo.CollisionChecker(talos)
    qs, _ = _trajectory(talos, steps, seed)
    report["check_collisions"] = {"pairs": len(checker), **_stats(_time_calls(lambda i: checker.check(qs[i % steps]),
                                                                               steps, warmup=20))}
    print(f"talos check_collisions ({len(checker)} mesh pairs): median {report['check_collisions']['median']:.0f} us")
    save_report(report, out, DEFAULT_OUT)
    return report


def main(argv: list[str] | None = None, prog: str | None = None) -> None:
    """Command line: ``--out FILE`` and the settings of :func:`run`."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="JSON output path (default %(default)s)")
    parser.add_argument("--steps", type=int, default=300, help="trajectory steps per variant (default %(default)s)")
    parser.add_argument("--repeats", type=int, default=30, help="timed calls per pair (default %(default)s)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    run(args.out, steps=args.steps, repeats=args.repeats, seed=args.seed)


if __name__ == "__main__":
    main()
