"""The controller's box bounds given at once (``bounds=``, one evaluation of (3.4) a step) against the same
bounds given as two callables, and against the closed form of (3.4) γ_l = k(−g − q̇), γ_u = k(g − q̇) with
g = ||e||²."""

from __future__ import annotations

import numpy as np

from wbcvfi.engine import Controller, PositionTask
from wbcvfi.robots import load_robot
from wbcvfi.vfi.joint_limits import acceleration_bounds


def test_bounds_at_once_equal_the_two_callables_and_the_closed_form() -> None:
    ur5 = load_robot("ur5")
    task = PositionTask("tool0", np.array([0.12, 0.33, 0.45]))
    calls = []

    def both(q, v, e):
        calls.append(1)
        return acceleration_bounds(v, e, k=3.0)

    at_once = Controller(ur5, mode="acceleration", task=task, kp=16.0, kd=8.0, limits="none", bounds=both)
    two = Controller(ur5, mode="acceleration", task=PositionTask("tool0", task.target), kp=16.0, kd=8.0,
                     limits="none", lower=lambda q, v, e: acceleration_bounds(v, e, k=3.0)[0],
                     upper=lambda q, v, e: acceleration_bounds(v, e, k=3.0)[1])
    tight = Controller(ur5, mode="acceleration", task=PositionTask("tool0", task.target), kp=16.0, kd=8.0,
                       limits="none", bounds=both, lower=np.full(6, -0.5), upper=0.5)
    rng = np.random.default_rng(4)
    for _ in range(20):
        q, v = ur5.q0 + rng.normal(0, 0.4, 6), rng.normal(0, 0.5, 6)
        n = len(calls)
        u = at_once.step(q, v)
        assert len(calls) == n + 1  # (3.4) evaluated once a step
        assert np.array_equal(u, two.step(q, v))
        e = at_once.last_task_error
        g = float(e @ e)
        lo, hi = at_once.box(q, v, e)
        assert np.allclose(lo, 3.0 * (-g - v), rtol=0, atol=1e-15) and np.allclose(hi, 3.0 * (g - v), rtol=0, atol=1e-15)
        assert np.all(u >= lo - 1e-9) and np.all(u <= hi + 1e-9)
        lo2, hi2 = tight.box(q, v, e)  # both given: the intersection
        assert np.array_equal(lo2, np.maximum(lo, -0.5)) and np.array_equal(hi2, np.minimum(hi, 0.5))
