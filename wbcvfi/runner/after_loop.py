"""The observations a run logs at every step but computes after its control loop, at the recorded states.

Some of the runner's per-step observations are pure functions of the step's state (q, v, t) and do not feed back
into the loop: the obstacles' positions (:func:`obstacle_positions`), coal's exact distances of the far pairs (the
step monitors them by their broad-phase lower bounds, :meth:`~wbcvfi.engine.items.CoalConstraint.exact_monitor`
gives the logs the exact ones) and the collision check of the real geometry
(:class:`~wbcvfi.vfi.geometry.CollisionChecker`). Computed between two control steps they cost
the next step through the caches what they evict, as a real controller's logging would if it ran in the control
thread (``docs/PERFORMANCE.md``, session 14: in one closed loop whose steps are followed at random by the work or
not, the step after the far pairs' distances took +6.0 µs, after the collision check +7.0, after both +13.5 on
the SOVFI arm's ~125 µs step; about 25–30 µs on the 34-DOF humanoid's).
:class:`AfterLoop` keeps the states and the monitors whose far pairs hold bounds, and :meth:`AfterLoop.finish`
computes both at each recorded state once the loop has ended: the same queries at the same states, so the logs hold
the same values (coal's queries do not depend on the previous one: no GJK warm start, ``PairModel``), the
``collided`` signal and the collisions in step order. A run interrupted inside the loop writes no outputs
(:mod:`wbcvfi.runner.outputs`), so no log ever holds the bounds in place of the distances.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from wbcvfi.runner.rowlog import RowLog

__all__ = ["AfterLoop", "obstacle_positions"]


def obstacle_positions(obstacles: dict[str, tuple[Any, dict[str, Any]]], t: np.ndarray) -> dict[str, np.ndarray]:
    """``obstacles/<name>`` (T, 3) [m]: the position p(t) of every obstacle with a shape at the logged times t (T,)
    [s] (an obstacle's state is a function of t: :class:`~wbcvfi.vfi.obstacles.Obstacle`), for the logs."""
    return {f"obstacles/{n}": np.stack([np.array(o.position(float(tk))[0], dtype=float) for tk in t])
            for n, (o, spec) in obstacles.items() if spec.get("shape") and hasattr(o, "position")}


class AfterLoop:
    """The far pairs' exact distances and the collision checks of one run, computed after its loop.

    Args:
        constraints: the scene's constraints, in the order of the controller's monitors.
        kin: the scene's kinematics (put at each recorded state by :meth:`finish`).
        checker: the run's collision checker (none of its pairs: no check).
        rows_log: the run's row log; :meth:`finish` replaces the logged bounds by the exact distances.
    """

    def __init__(self, constraints: list[Any], kin: Any, checker: Any, rows_log: RowLog) -> None:
        self._coal = [i for i, c in enumerate(constraints) if hasattr(c, "exact_monitor")]
        self._constraints, self._kin, self._checker, self._rows_log = constraints, kin, checker, rows_log
        self._states: list[tuple[np.ndarray, np.ndarray | None, float]] = []  # (q, v, t) of every step
        self._bounded: dict[int, list[tuple[int, Any]]] = {}  # step -> (constraint index, monitor) with bounds

    def step(self, q: np.ndarray, v: np.ndarray | None, t: float, monitors: list[Any]) -> None:
        """Remember a step's state and its monitors that hold broad-phase bounds (``q``, ``v``: arrays the caller
        does not write afterwards, as the plant's state arrays, fresh at every step)."""
        k = len(self._states)
        self._states.append((q, v, float(t)))
        for i in self._coal:
            mon = monitors[i]
            if mon.exact is not None and not mon.exact.all():
                self._bounded.setdefault(k, []).append((i, mon))

    def finish(self) -> tuple[np.ndarray, list[tuple[float, str, str]]]:
        """At every recorded state: the logged bounds replaced by coal's exact distances, and the collision check.
        Returns ``collided`` (T,) (1.0 where a pair collides) and the collisions (t [s], geometry 1, geometry 2) in
        step order."""
        kin, checker, constraints, log = self._kin, self._checker, self._constraints, self._rows_log
        check = len(checker) > 0
        collided = np.zeros(len(self._states))
        collisions: list[tuple[float, str, str]] = []
        for k, (q, v, t) in enumerate(self._states):
            bounded = self._bounded.get(k)
            if not bounded and not check:
                continue
            if kin.q is not q or kin.v is not v:
                kin.update(q, v, poses=False)
            for i, mon in bounded or ():
                log.replace(k, i, constraints[i].exact_monitor(mon, kin, t))
            if check:
                hits = checker.check(kin, t)
                collided[k] = float(bool(hits))
                collisions.extend((t, h.geom1, h.geom2) for h in hits)
        return collided, collisions
