"""Monitors computed when they are read, not in the control step (:attr:`Controller.last_monitors`).

A :class:`~wbcvfi.engine.items.Monitor` reports; it never changes the command. The engine's step therefore
keeps only what a monitor needs and builds it on first access of ``last_monitors``, at the step's state:

- :class:`CompiledMonitor`: a compiled constraint's monitor from its rows' values d (a copy of the step's
  compiled row values, shared by all compiled constraints of that step) and q (a copy);
- :class:`RowsMonitor`: an enforced external constraint whose monitor is a function of its rows' values
  (``monitor_from_rows``: coal pairs, CoM support, CDTS cones) from copies of those values and q;
- :class:`ExternalMonitor`: an external constraint not enforced at that step (coal pairs, CoM support, CDTS
  cones) is evaluated at the step's (q, v, t) (the kinematics is put back there if it moved since; q and v the
  step's copies, shared by its monitors).

Either gives the same :class:`Monitor` as calling ``c.monitor`` in the step. A log that keeps only a monitor's
rows (value, distance, violation) can have them written into its own row instead (:meth:`Pending.into`,
:meth:`Controller.monitor_into <wbcvfi.engine.controller.Controller.monitor_into>`): the same values, no
:class:`Monitor` built, for the kinds that offer it (``Constraint.monitor_into``: names that never change).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from wbcvfi.engine.items import Constraint, Monitor

__all__ = ["Pending", "CompiledMonitor", "RowsMonitor", "ExternalMonitor"]


class Pending:
    """A monitor not built yet: :meth:`resolve` builds it (``ctrl``: the controller of that step)."""

    __slots__ = ()

    def resolve(self, ctrl: Any) -> Monitor:  # pragma: no cover - every kind overrides
        raise NotImplementedError

    def into(self, ctrl: Any, out: np.ndarray) -> tuple[bool, Any]:
        """The monitor's rows (value, distance, violation) written into ``out`` (3, k) without building it, where
        its constraint offers that (:meth:`Constraint.monitor_into <wbcvfi.engine.items.Constraint.monitor_into>`):
        (True, its ``exact`` flags); else (False, None), nothing written. The default offers nothing."""
        return False, None


class CompiledMonitor(Pending):
    """``c.monitor(d[rows], q)`` of a compiled constraint, with (d, q) = ``ctrl.compiled_values``: the step's
    compiled row values and configuration (copies, set by each step; one slot per constraint, reused by
    every step: the monitors of a step are resolved together, before the next step replaces them)."""

    __slots__ = ("c", "rows")

    def __init__(self, c: Constraint, rows: Any) -> None:
        self.c, self.rows = c, rows

    def resolve(self, ctrl: Any) -> Monitor:
        d, q = ctrl.compiled_values
        return self.c.monitor(d[self.rows], q)

    def into(self, ctrl: Any, out: np.ndarray) -> tuple[bool, Any]:
        d, q = ctrl.compiled_values
        return self.c.monitor_into(d[self.rows], q, None, out)


class RowsMonitor(Pending):
    """``c.monitor_from(d, q, state)`` of an enforced external constraint whose monitor depends only on its rows'
    values (``c.monitor_from_rows``), with (d, q, state) = ``ctrl.rows_values[index]`` (``index``: the
    constraint's): d and q copies of the step's, ``state`` its ``monitor_state()`` then (one slot per constraint,
    reused by every step, as :class:`CompiledMonitor`; the step writes only that tuple)."""

    __slots__ = ("c", "index")

    def __init__(self, c: Constraint, index: int) -> None:
        self.c, self.index = c, index

    def resolve(self, ctrl: Any) -> Monitor:
        d, q, state = ctrl.rows_values[self.index]
        return self.c.monitor_from(d, q, state)

    def into(self, ctrl: Any, out: np.ndarray) -> tuple[bool, Any]:
        d, q, state = ctrl.rows_values[self.index]
        return self.c.monitor_into(d, q, state, out)


class ExternalMonitor(Pending):
    """The monitor of an external constraint not enforced at a step, computed when it is read: values only where
    the constraint has them (``distances``), else its rows. ``q``, ``v``: the step's state, owned (copies the
    controller takes once a step and shares between that step's monitors; none writes them)."""

    __slots__ = ("c", "q", "v", "t")

    def __init__(self, c: Constraint, q: np.ndarray, v: np.ndarray | None, t: float) -> None:
        self.c, self.q, self.v, self.t = c, q, v, t

    def resolve(self, ctrl: Any) -> Monitor:
        c, kin = self.c, ctrl.kin
        same = kin.q is not None and kin.q.tobytes() == self.q.tobytes() and (
            self.v is None or (kin.v is not None and kin.v.tobytes() == self.v.tobytes()))
        if not same or (getattr(c, "needs_poses", True) and not getattr(kin, "poses_current", True)):
            kin.update(self.q, self.v)  # back to the step's state (with the DQ poses the item reads)
        if c.distances is not None:
            return c.monitor(c.distances(kin, self.t), self.q)
        if hasattr(c, "jets"):
            d = c.jets(kin, self.t, self.v)[:, 0]
        else:
            d = c.evaluate(kin, self.t, ctrl.order == 2).d
        return c.monitor(d, self.q)
