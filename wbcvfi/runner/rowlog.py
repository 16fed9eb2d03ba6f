"""The run log of the constraints' monitored rows: one block per constraint and step, expanded once at the end.

Every step of a run logs, for each monitored row ``nm`` of each constraint, four signals: ``row:nm`` (the row's
value), ``dist:nm`` (its distance [m] or [rad]), ``viol:nm`` (how far the bound is broken, ≥ 0) and ``von:nm``
(the violation while the constraint is enforced, else 0). A humanoid scene has hundreds of such rows, and a
dictionary entry per row and step cost more than the control step itself, between the steps (and so, through
the caches, in them). :class:`RowLog` writes one (3, k) row per constraint and step and one flag (enforced or
not) into preallocated blocks (:class:`~wbcvfi.sim.log.Chunks`: no array kept per step, no heap growth in the
loop), and :meth:`RowLog.signals` gives the same signals, in the same order, with the same values, as the
per-row entries did: keys in the order of the constraints and their rows, a name repeated (in a constraint or
across two) keeping its first place and its last value.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from wbcvfi.sim.log import Chunks

__all__ = ["RowLog"]


class RowLog:
    """The rows' signals of one run (see the module docstring), for the monitors of ``constraints`` in order.

    Args:
        constraints: the constraints, in the order of the controller's monitors.
        expect: the number of steps expected (the first preallocated block's rows, :class:`~wbcvfi.sim.log.Chunks`).
    """

    def __init__(self, constraints: Sequence[Any], *, expect: int = 1024) -> None:
        self._names = [c.name for c in constraints]
        self._expect = expect
        self._blocks: list[Chunks | None] = [None] * len(constraints)  # per constraint: (3, k) per step
        self._on: list[Chunks] = [Chunks((), bool, expect=expect) for _ in constraints]  # enforced at that step
        self._rows: list[list[str] | None] = [None] * len(constraints)  # each monitor's row names
        self._last: list[Any] = [None] * len(constraints)  # the last step's monitors (units and bounds)
        self._source: Any = None  # the controller whose last monitors stand for the _last entries left None
        self._exact: list[Any] = [None] * len(constraints)  # append_from's exactness flags, per constraint

    def append(self, monitors: Sequence[Any], enforced: Any) -> None:
        """Log one step: ``monitors`` (one per constraint, in order: ``names``, ``value``, ``distance``,
        ``violation``, ``bound`` (k,), ``unit``) and the names of the constraints ``enforced`` at that step."""
        for i, mon in enumerate(monitors):
            self._append(i, mon, enforced)

    def _append(self, i: int, mon: Any, enforced: Any, block: np.ndarray | None = None) -> None:
        """Constraint i's monitor ``mon`` logged (into ``block``, its row of this step, if taken already)."""
        names = self._rows[i]
        if names is None:
            names = self._rows[i] = list(mon.names)
            self._blocks[i] = Chunks((3, len(names)), float, expect=self._expect)
        elif mon.names != names and list(mon.names) != names:
            missing = set(names) ^ set(mon.names)
            raise KeyError(f"signals differ from earlier steps: {sorted(missing)} (constraint {self._names[i]!r})")
        if block is None:
            block = self._blocks[i].next_row()  # type: ignore[union-attr]
        block[0], block[1], block[2] = mon.value, mon.distance, mon.violation
        self._on[i].append(self._names[i] in enforced)
        self._last[i] = mon

    def append_from(self, ctrl: Any, enforced: Any) -> list[Any]:
        """:meth:`append` of the controller's last step (``ctrl.last_monitors``, one per constraint): after the first
        step, each monitor whose kind offers it written straight into its row of the log
        (:meth:`Controller.monitor_into <wbcvfi.engine.controller.Controller.monitor_into>`: the same values, no
        :class:`~wbcvfi.engine.items.Monitor` built between steps), the others built and logged as :meth:`append`
        logs them. Returns each monitor's exactness flags (``Monitor.exact``; a list reused by the next call).
        The monitors kept for :meth:`last` and :meth:`units_bounds` are then ``ctrl``'s last ones, read when asked
        for: log a controller's steps until its last one."""
        exact, mons = self._exact, None
        for i in range(len(self._names)):
            block = None
            if self._rows[i] is not None:
                block = self._blocks[i].next_row()  # type: ignore[union-attr]
                done, ex = ctrl.monitor_into(i, block)
                if done:
                    self._on[i].append(self._names[i] in enforced)
                    self._last[i], self._source, exact[i] = None, ctrl, ex
                    continue
            if mons is None:
                mons = ctrl.last_monitors
            self._append(i, mons[i], enforced, block)
            exact[i] = mons[i].exact
        return exact

    def __len__(self) -> int:
        """The number of steps logged."""
        return len(self._on[0]) if self._on else 0

    def logged(self, step: int, i: int) -> np.ndarray:
        """Constraint ``i``'s logged (value, distance, violation) (3, k) at ``step``, a view (do not write it)."""
        block = self._blocks[i]
        if block is None:
            raise KeyError(f"no rows of constraint {self._names[i]!r} logged")
        return block.row(step)

    def last(self, i: int) -> Any:
        """Constraint ``i``'s monitor at the last step logged (None before a step)."""
        mon = self._last[i]
        if mon is None and self._source is not None and self._rows[i] is not None:  # (written by append_from)
            mon = self._last[i] = self._source.last_monitors[i]
        return mon

    def replace(self, step: int, i: int, mon: Any) -> None:
        """Log ``mon`` instead of constraint ``i``'s monitor at ``step`` (its rows' names, unit and bounds the same:
        coal's exact distances in place of a step's broad-phase bounds, :mod:`wbcvfi.runner.after_loop`)."""
        names = self._rows[i]
        if names is None or list(mon.names) != names:
            raise KeyError(f"replace: the rows of constraint {self._names[i]!r} differ from the logged ones")
        block = self._blocks[i].row(step)  # type: ignore[union-attr]
        block[0], block[1], block[2] = mon.value, mon.distance, mon.violation
        if step == len(self._on[i]) - 1:
            self._last[i] = mon

    def row_names(self) -> list[str]:
        """Every row's name, once each, in log order (the first step's)."""
        return list(dict.fromkeys(nm for names in self._rows if names for nm in names))

    def groups(self) -> dict[str, list[str]]:
        """Constraint name → its rows' names (the first step's monitors; none before a step is logged)."""
        if any(names is None for names in self._rows):
            return {}
        return {c: list(names) for c, names in zip(self._names, self._rows)}

    def units_bounds(self) -> tuple[dict[str, str], dict[str, float]]:
        """Each row's unit and bound [m or rad] (the last step's monitors; a repeated name: the last one)."""
        units: dict[str, str] = {}
        bounds: dict[str, float] = {}
        for j, names in enumerate(self._rows):
            mon = self.last(j)
            for i, nm in enumerate(names or ()):
                units[nm] = mon.unit
                bounds[nm] = float(mon.bound[i])
        return units, bounds

    def signals(self) -> dict[str, np.ndarray]:
        """``row:nm``, ``dist:nm``, ``viol:nm``, ``von:nm`` (T,) of every row, in the order of the per-row log."""
        out: dict[str, np.ndarray] = {}
        for names, blocks, on in zip(self._rows, self._blocks, self._on):
            if not names:
                continue
            B = blocks.array()  # (T, 3, k)
            held = on.array()[:, None]
            von = np.where(held, B[:, 2], 0.0)
            for i, nm in enumerate(names):
                out[f"row:{nm}"] = np.ascontiguousarray(B[:, 0, i])
                out[f"dist:{nm}"] = np.ascontiguousarray(B[:, 1, i])
                out[f"viol:{nm}"] = np.ascontiguousarray(B[:, 2, i])
                out[f"von:{nm}"] = np.ascontiguousarray(von[:, i])
        return out
