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
:class:`AfterLoop` keeps the exactness flags of the coal monitors whose far pairs hold bounds (written into
preallocated rows, :class:`~wbcvfi.sim.log.Chunks`), and :meth:`AfterLoop.finish` computes both at each recorded
state (the run's own logs of q, v, t) once the loop has ended: the same queries at the same states, so the logs hold
the same values (coal's queries do not depend on the previous one: no GJK warm start, ``PairModel``), the
``collided`` signal and the collisions in step order. A run interrupted inside the loop writes no outputs
(:mod:`wbcvfi.runner.outputs`), so no log ever holds the bounds in place of the distances.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from wbcvfi.engine.items import Monitor
from wbcvfi.runner.rowlog import RowLog
from wbcvfi.sim.log import Chunks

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
        expect: the number of steps expected (the first preallocated block's rows, :class:`~wbcvfi.sim.log.Chunks`).
    """

    def __init__(self, constraints: list[Any], kin: Any, checker: Any, rows_log: RowLog, *,
                 expect: int = 1024) -> None:
        self._coal = [i for i, c in enumerate(constraints) if hasattr(c, "exact_monitor")]
        self._constraints, self._kin, self._checker, self._rows_log = constraints, kin, checker, rows_log
        self._expect = expect
        self._n = 0  # the steps seen (their states: the run's own logs, given to finish)
        self._exact: dict[int, Chunks] = {}  # coal constraint index -> its monitors' exactness flags, per step

    def step(self, exact: list[Any]) -> None:
        """Remember which of a step's coal monitors' values are broad-phase bounds (``exact``: each constraint's
        monitor's exactness flags, ``Monitor.exact``, as :meth:`RowLog.append_from
        <wbcvfi.runner.rowlog.RowLog.append_from>` returns them; the step's rows are in the row log, its state in
        the run's own log of it)."""
        k = self._n
        for i in self._coal:
            ex = exact[i]
            if ex is not None and np.count_nonzero(ex) != ex.shape[0]:  # (not all exact; no ufunc reduction)
                rows = self._exact.get(i)
                if rows is None:
                    rows = self._exact[i] = Chunks((len(ex),), bool, expect=self._expect)
                while len(rows) < k:  # (the steps since its last bounds: all exact)
                    rows.append(True)
                rows.append(ex)
        self._n = k + 1

    def finish(self, q: np.ndarray, v: np.ndarray | None,
               t: np.ndarray) -> tuple[np.ndarray, list[tuple[float, str, str]]]:
        """At every recorded state — q (T, nq), v (T, nv) (None at velocity level) and t (T,) [s], the run's logs
        of the T steps seen — the logged bounds replaced by coal's exact distances, and the collision check.
        Returns ``collided`` (T,) (1.0 where a pair collides) and the collisions (t [s], geometry 1, geometry 2) in
        step order."""
        kin, checker, constraints, log = self._kin, self._checker, self._constraints, self._rows_log
        check = len(checker) > 0
        T = self._n
        if len(q) != T or len(t) != T or (v is not None and len(v) != T):
            raise ValueError(f"AfterLoop.finish: the states of {T} steps, got {len(q)} q, {len(t)} t")
        collided = np.zeros(T)
        collisions: list[tuple[float, str, str]] = []
        flags = list(self._exact.items())
        for k in range(T):
            due = [(i, ex) for i, rows in flags if k < len(rows) for ex in (rows.row(k),) if not ex.all()]
            if not due and not check:
                continue
            tk = float(t[k])
            kin.update(q[k], None if v is None else v[k], poses=False)
            for i, exact in due:
                log.replace(k, i, constraints[i].exact_monitor(self._logged_monitor(k, i, exact), kin, tk))
            if check:
                hits = checker.check(kin, tk)
                collided[k] = float(bool(hits))
                collisions.extend((tk, h.geom1, h.geom2) for h in hits)
        return collided, collisions

    def _logged_monitor(self, k: int, i: int, exact: np.ndarray) -> Monitor:
        """Constraint ``i``'s monitor at step ``k`` as the row log holds it, with the step's exactness flags."""
        value, distance, violation = self._rows_log.logged(k, i).copy()
        last = self._rows_log.last(i)  # (names, bound and unit: those of every step's monitor of the constraint)
        return Monitor(list(last.names), value, last.bound, violation, last.unit, distance, exact=exact.copy())
