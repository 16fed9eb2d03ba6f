"""DQGP dynamics (Gauss's principle in dual-quaternion algebra, Algorithm 5.1) next to Pinocchio.

For random states of the Panda (7 DOF) it compares DQGP's M(q), C(q, q_dot) q_dot, g(q) and
tau = M q_ddot + C q_dot + g (5.20) with Pinocchio's CRBA, RNEA (with zero gravity for the Coriolis
part), computeGeneralizedGravity and RNEA, batched and single-shot, and DQGP's forward dynamics with
Pinocchio's ABA; then it times one call of each.

    python examples/dqgp_vs_pinocchio.py [--robot panda] [--samples 200] [--json]

``--samples`` (or ``WBCVFI_EXAMPLE_SAMPLES``) sets the number of random states.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import pinocchio as pin

from wbcvfi.dynamics import DQGP
from wbcvfi.robots import load_robot


def _time_us(fn, n: int = 200) -> float:
    fn()  # the first call compiles (or loads numba's cache)
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def compare(robot_name: str, samples: int, seed: int = 0) -> dict:
    robot = load_robot(robot_name)
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(seed)
    q = np.array([robot.random_configuration(rng) for _ in range(samples)])
    v = rng.uniform(-1, 1, (samples, model.nv)) * np.minimum(robot.velocity_limit, 2.0)
    a = rng.uniform(-5, 5, (samples, model.nv))
    dqgp = DQGP(model)
    batch = dqgp.terms(q, v, a)  # every sample in one call: M (N, n, n), C (N, n, n), g (N, n), tau (N, n)
    no_gravity = model.copy()
    no_gravity.gravity.linear[:] = 0.0
    d0 = no_gravity.createData()
    err = {"M": 0.0, "Cv": 0.0, "g": 0.0, "tau": 0.0, "tau_single": 0.0, "forward": 0.0}
    for k in range(samples):
        M = pin.crba(model, data, q[k])
        M = np.triu(M) + np.triu(M, 1).T  # CRBA fills the upper triangle
        Cv = pin.rnea(no_gravity, d0, q[k], v[k], np.zeros(model.nv))
        g = pin.computeGeneralizedGravity(model, data, q[k])
        tau = pin.rnea(model, data, q[k], v[k], a[k])
        err["M"] = max(err["M"], float(np.abs(batch.M[k] - M).max()))
        err["Cv"] = max(err["Cv"], float(np.abs(batch.C[k] @ v[k] - Cv).max()))
        err["g"] = max(err["g"], float(np.abs(batch.g[k] - g).max()))
        err["tau"] = max(err["tau"], float(np.abs(batch.tau[k] - tau).max()))
        if k < 20:
            single = dqgp.terms(q[k], v[k], a[k])
            err["tau_single"] = max(err["tau_single"], float(np.abs(single.tau - tau).max()))
            qdd = dqgp.forward_dynamics(q[k], v[k], tau)
            err["forward"] = max(err["forward"], float(np.abs(qdd - pin.aba(model, data, q[k], v[k], tau)).max()))
    q0, v0, a0 = q[0], v[0], a[0]
    timing = {"dqgp_terms_us": _time_us(lambda: dqgp.terms(q0, v0, a0)),
              "pinocchio_rnea_us": _time_us(lambda: pin.rnea(model, data, q0, v0, a0)),
              "pinocchio_crba_us": _time_us(lambda: pin.crba(model, data, q0))}
    return {"robot": robot_name, "nv": model.nv, "samples": samples, "max_abs_error": err, "timing": timing}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="panda", help="a fixed-base catalogue robot (default panda)")
    parser.add_argument("--samples", type=int, default=int(os.environ.get("WBCVFI_EXAMPLE_SAMPLES", 200)),
                        help="random states (default 200, or $WBCVFI_EXAMPLE_SAMPLES)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    args = parser.parse_args(argv)
    out = compare(args.robot, args.samples)
    if args.json:
        print(json.dumps(out))
    else:
        e, t = out["max_abs_error"], out["timing"]
        print(f"{out['robot']} ({out['nv']} DOF), {out['samples']} random states: largest |DQGP - Pinocchio|")
        print(f"  M {e['M']:.1e} kg m^2   C q_dot {e['Cv']:.1e} N m   g {e['g']:.1e} N m   tau {e['tau']:.1e} N m "
              f"(single-shot {e['tau_single']:.1e})   forward dynamics {e['forward']:.1e} rad/s^2")
        print(f"  one call: DQGP M, C, g, tau {t['dqgp_terms_us']:.1f} us; Pinocchio RNEA {t['pinocchio_rnea_us']:.1f} us, "
              f"CRBA {t['pinocchio_crba_us']:.1f} us")
    return out


if __name__ == "__main__":
    main()
