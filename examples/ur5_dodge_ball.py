"""UR5 dodging a falling ball with the Python API (thesis §4.1, second-order VFIs).

The UR5 moves its tool to a target under torque control while a ball (radius 0.15 m) falls through its
way, p_s(t) = p_s(0) - (b sin^2(w t) + a t) z. Second-order VFI rows (4.3) keep a safe sphere of
0.22 m between the ball's centre and four points of the arm (tool, wrist 2, wrist 1, forearm) using
the squared point-point distance (4.20) with the ball's velocity and acceleration (the residual of
(4.6)). The same loop runs once without the rows for comparison.

    python examples/ur5_dodge_ball.py [--duration 4.0] [--dt 0.002] [--json]

``--duration`` (or the environment variable ``WBCVFI_EXAMPLE_DURATION``) shortens the run; ``--json``
prints the summary as JSON (the tests read it).
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np

from wbcvfi.control.controllers import AccelerationController, PinocchioDynamics, TorqueController
from wbcvfi.control.slack import SlackOptions
from wbcvfi.control.tasks import position_task
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.sim import TorquePlant
from wbcvfi.vfi import DistancePair, RobotPrimitive, SafeDistance, SinusoidalLinearObstacle, distance_terms, second_order_rows

TARGET = np.array([0.12, 0.33, 0.45])  # tool target [m] (the experiment's, in the ball's way)
D_SAFE = 0.22  # [m] ball radius 0.15 + 0.07 clearance
POINTS = ("tool0", "wrist_2_link", "wrist_1_link", "forearm_link")


def simulate(duration: float, dt: float, vfi: bool) -> dict:
    """Run the closed loop; returns the smallest ball-to-arm distance [m] and the final task error [m]."""
    ur5 = load_robot("ur5")
    ball = SinusoidalLinearObstacle((0.23, 0.24, 0.8), a=0.1, b=0.2, omega=0.6, axis=(0, 0, 1))
    pairs = [DistancePair(f"ball_{p}", RobotPrimitive("point", p), ball) for p in POINTS]
    kin = Kinematics(ur5.model)
    inner = AccelerationController(ur5.nv, kp=16.0, kd=8.0, damping=0.01,
                                   relax=SlackOptions(weight=1e6, relax_safety=True))  # reported, never silent
    ctrl = TorqueController(inner, PinocchioDynamics(ur5.model))
    plant = TorquePlant(ur5, ur5.q0, dt=dt)
    d_min, relaxed = np.inf, 0
    for _ in range(int(round(duration / dt))):
        s = plant.state
        kin.update(s.q, s.v)
        terms = distance_terms(kin, pairs, t=s.t, second_order=True)  # d = ||p - p_s||^2, J, zeta, J_dot q_dot, ...
        d_min = min(d_min, float(np.sqrt(terms.d.min())))
        rows = [second_order_rows(terms, s.v, eta_d=8.0, eta_p=4.0, d_safe=SafeDistance(D_SAFE).squared())] if vfi else []
        task = position_task(kin, "tool0", TARGET, second_order=True)
        tau = ctrl.step(task, s.q, s.v, rows=rows, lower=np.full(6, -30.0), upper=np.full(6, 30.0))  # |q_ddot| <= 30
        relaxed += bool(inner.last_result is not None and inner.last_result.relaxed)
        plant.step(tau)
    kin.update(plant.state.q)
    error = float(np.linalg.norm(position_task(kin, "tool0", TARGET).e))
    return {"min_distance_m": d_min, "task_error_m": error, "relaxed_steps": relaxed}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=float(os.environ.get("WBCVFI_EXAMPLE_DURATION", 4.0)),
                        help="simulated time [s] (default 4, or $WBCVFI_EXAMPLE_DURATION)")
    parser.add_argument("--dt", type=float, default=0.002, help="control and integration step [s]")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    args = parser.parse_args(argv)
    out = {"duration_s": args.duration, "d_safe_m": D_SAFE,
           "with_vfi": simulate(args.duration, args.dt, vfi=True),
           "without_vfi": simulate(args.duration, args.dt, vfi=False)}
    if args.json:
        print(json.dumps(out))
    else:
        for case in ("with_vfi", "without_vfi"):
            r = out[case]
            print(f"{case:12s}: closest ball-arm distance {r['min_distance_m']:.3f} m (safe {D_SAFE} m), "
                  f"tool {r['task_error_m']:.3f} m from the target, relaxed steps {r['relaxed_steps']}")
    return out


if __name__ == "__main__":
    main()
