"""Which constraint rows reach the engine's QP at a step, planned once per set of enforced constraints.

Each constraint is an :class:`Item`: compiled (rows of the controller's
:class:`~wbcvfi.vfi.compiled.RowProgram`, with ``use_residual=False`` its rows with β_res = 0 (4.6), formed in the
program's call) or external (numpy or compiled terms of its own). For one set of
enforced constraints, :func:`segments` lists, in the constraints' order (the order of the QP rows):

- ``BLOCK``: enforced compiled constraints whose rows are all enforced as they are and follow each other in
  the program (no closest-point choice, no ``influence`` switch): one slice of the program's jets;
- ``ONE``: an enforced compiled constraint evaluated on its own (closest robot point (§4.3), β_res = 0,
  ``influence``);
- ``EXT_ON`` / ``EXT_OFF``: an external constraint enforced / only monitored.

A block's layout (its (name, k) pairs, the rows' names and where each constraint's rows lie in it) is fixed,
so a step handles it with one slice instead of one pass per constraint. (A compiled constraint's ``influence``
and rows are read when a plan is made, at the first step with that set of enforced constraints: set them
before stepping.) A :class:`Layout` keeps one set's segments and the row layout of its last step; a step whose
other segments give the same row counts and names (:func:`layout`) reuses it without building any list.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from wbcvfi.engine.items import Constraint

__all__ = ["COMPILED", "EXTERNAL", "BLOCK", "ONE", "EXT_ON", "EXT_OFF", "Item", "Block", "Layout", "as_slice",
           "items", "layout", "row_parameters", "segments"]

COMPILED, EXTERNAL = 0, 2  # item kinds
BLOCK, ONE, EXT_ON, EXT_OFF = 0, 1, 2, 3  # segment kinds


@dataclass(frozen=True)
class Item:
    """A constraint of the controller: its ``kind``, program ``rows`` (a slice, or an index array if not
    consecutive; None for external items; its monitor reads these rows), its row count k, its QP rows' names (compiled items), whether only the closest of its robot points is enforced (§4.3), its
    ``index`` in the controller's constraints (its monitor's) and whether its class has its own ``off_rows`` or
    ``unused`` (``own_off``; if not, a compiled item without ``influence`` switches no row off: not called)."""

    c: Constraint
    kind: int
    rows: Any
    k: int
    names: list[str] | None
    closest: bool
    index: int
    own_off: bool = True
    pick: int = -1  # (closest, compiled, consecutive rows) its least-d row in the program's ``closest_rows``, else -1
    #: (external, ``monitor_from_rows``) its ``rows_step`` (bound; e.g. :meth:`CoalConstraint.rows_step
    #: <wbcvfi.engine.items.CoalConstraint.rows_step>`): the jets, a copy of d, the QP names, the off rows and the
    #: monitor's state of a step in one call; else None
    rows_step: Any = None


@dataclass(frozen=True)
class Block:
    """Consecutive program rows ``rows`` (a slice) of whole compiled constraints: their (constraint, k) pairs,
    (name, k) layout keys, names per constraint and (name, start, stop) of each inside the block."""

    rows: slice
    layout: tuple[tuple[Constraint, int], ...]
    keys: tuple[tuple[str, int], ...]
    names: tuple[list[str], ...]
    parts: tuple[tuple[str, int, int], ...]
    k: int


def as_slice(rows: list[int] | None) -> Any:
    """Consecutive program rows as a slice (a view, no copy), else the index array."""
    if not rows:
        return rows
    return slice(rows[0], rows[-1] + 1) if rows == list(range(rows[0], rows[-1] + 1)) else np.asarray(rows)


def items(constraints: list[Constraint], rows: dict[str, list[int]], program: Any = None) -> list[Item]:
    """The :class:`Item` of each constraint (``rows``: the compiled ones' program rows, the β_res = 0 rows of (4.6)
    included: the program forms them, ``RowProgram.add_pairs``); with ``program`` (their
    :class:`~wbcvfi.vfi.compiled.RowProgram`) the closest row of each compiled closest-point constraint on
    consecutive rows is picked in the program's call (``RowProgram.add_closest``)."""
    out = []
    for i, c in enumerate(constraints):
        r = rows.get(c.name)
        kind = COMPILED if c.compiled else EXTERNAL
        k = len(r) if r is not None else 0
        closest = kind != EXTERNAL and k > 1 and c.kind == "distance"
        names = c.row_names(1 if closest else k) if kind != EXTERNAL else None
        own_off = type(c).off_rows is not Constraint.off_rows or type(c).unused is not Constraint.unused
        rs = as_slice(r)
        pick = program.add_closest(rs.start, rs.stop) if (program is not None and closest and kind == COMPILED
                                                          and isinstance(rs, slice)) else -1
        step = getattr(c, "rows_step", None) if kind == EXTERNAL and c.monitor_from_rows else None
        out.append(Item(c, kind, rs, k, names, closest, i, own_off, pick, step))
    return out


def row_parameters(c: Constraint, k: int, order: int, defaults: dict[str, float]) -> tuple:
    """(gain1 (k,), gain2 (k,), (d_safe, ḋ_safe, d̈_safe) (3, k), sign (k,), safety (k,)) of k rows of ``c`` at
    ``order`` 1 (η) or 2 (η_d, η_p; (4.6)–(4.8)), the controller's ``defaults`` where ``c`` gives none."""
    sd = c.safe()
    if order == 1:
        g1 = c.eta if c.eta is not None else defaults["vfi_eta"]
        g2 = 0.0
    else:
        g1 = c.eta_d if c.eta_d is not None else defaults["vfi_eta_d"]
        g2 = c.eta_p if c.eta_p is not None else defaults["vfi_eta_p"]
    ds = np.array([[float(sd.value)], [float(sd.dot)], [float(sd.ddot)]]) * np.ones((3, k))
    return np.full(k, g1), np.full(k, g2), ds, np.full(k, c.sign), np.full(k, c.safety)


def _plain(it: Item) -> bool:
    """Whether the item's rows reach the QP as they are: one slice, all rows, never switched off."""
    return it.kind == COMPILED and not it.closest and it.c.influence is None and isinstance(it.rows, slice)


def segments(plan: list[Item], on: tuple[bool, ...]) -> list[tuple]:
    """The step's segments (module docstring) for the enforced flags ``on`` (one per item):
    (BLOCK, Block), (ONE, Item), (EXT_ON, Item) or (EXT_OFF, Item)."""
    out: list[tuple] = []
    run: list[Item] = []

    def close() -> None:
        if run:
            rows = slice(run[0].rows.start, run[-1].rows.stop)
            parts, a = [], 0
            for it in run:
                parts.append((it.c.name, a, a + it.k))
                a += it.k
            out.append((BLOCK, Block(rows, tuple((it.c, it.k) for it in run), tuple((it.c.name, it.k) for it in run),
                                     tuple(it.names for it in run), tuple(parts), a)))
            run.clear()

    for it, enforced in zip(plan, on):
        if it.kind == EXTERNAL:
            close()
            out.append((EXT_ON if enforced else EXT_OFF, it))
        elif not enforced or it.k == 0:
            continue  # (a compiled constraint not enforced only reports: its monitor reads the step's values)
        elif _plain(it):
            if run and run[-1].rows.stop != it.rows.start:
                close()
            run.append(it)
        else:
            close()
            out.append((ONE, it))
    close()
    return out


class Layout:
    """One set of enforced constraints: its ``segs`` (:func:`segments`) and the row layout of its last step:
    ``dyn``, the (item, k, QP row names) of each non-block segment that gave rows; ``rows``, the
    :class:`~wbcvfi.engine.qp.RowParameters` of that layout; ``meta``, per part of the step's rows (a block, or
    one segment's rows) the :class:`Block` or (constraint name, row names)."""

    __slots__ = ("segs", "dyn", "rows", "meta", "src", "bound")

    def __init__(self, segs: list[tuple]) -> None:
        self.segs, self.dyn, self.rows, self.meta = segs, None, None, []
        self.src, self.bound = None, []

    def bind(self, jets: Any, picked: Any) -> list[tuple]:
        """The segments as (kind, item, rows view, values view) on the program's jets array ``jets`` (the same
        array at every step, written in place by :meth:`~wbcvfi.vfi.compiled.RowProgram.jets`): the views of the
        blocks' and the compiled items' consecutive rows (None where the rows are not one slice; a picked closest
        row's: its row of ``picked``, the program's ``closest_rows``, values view None), made once per array
        (``src``)."""
        if jets is not self.src:
            out = []
            for seg, it in self.segs:
                view = None
                if seg == ONE and it.pick >= 0:
                    out.append((seg, it, picked[it.pick:it.pick + 1], None))
                    continue
                if seg == BLOCK or (seg == ONE and it.kind == COMPILED and isinstance(it.rows, slice)):
                    view = jets[it.rows]
                out.append((seg, it, view, None if view is None else view[:, 0]))
            self.src, self.bound = jets, out
        return self.bound

    def update(self, dyn: list[tuple], cache: dict[tuple, tuple[Any, list[list[str]]]],
               parameters: Callable[[list[tuple[Constraint, int]], list[list[str]]], Any]) -> None:
        """This layout for a step whose non-block segments gave the rows ``dyn``: its row parameters from ``cache``
        (per (name, k) key: (parameters, row names)), made by ``parameters(pairs, names)`` for a new key or
        other names (compared part by part: the compiled parts are fixed lists), and its parts."""
        pairs, key, names, meta = layout(self.segs, dyn)
        hit = cache.get(key)
        if hit is None or hit[1] != names:
            hit = cache[key] = (parameters(pairs, names), names)
        self.dyn, self.rows, self.meta = dyn, hit[0], meta


def layout(segs: list[tuple], dyn: list[tuple]) -> tuple[list[tuple[Constraint, int]], tuple, list[list[str]], list]:
    """(the (constraint, k) pairs, the (name, k) key, the row names per part, the parts' ``meta`` (see
    :class:`Layout`)) of one step's rows: the blocks of ``segs`` and the non-block segments with rows ``dyn``
    ((item, k, names), in the segments' order)."""
    pairs: list[tuple[Constraint, int]] = []
    keys: list[tuple[str, int]] = []
    names: list[list[str]] = []
    meta: list = []
    j = 0
    for seg, it in segs:
        if seg == BLOCK:
            pairs += it.layout
            keys += it.keys
            names += it.names
            meta.append(it)
        elif j < len(dyn) and dyn[j][0] is it:
            _, k, rnames = dyn[j]
            j += 1
            pairs.append((it.c, k))
            keys.append((it.c.name, k))
            names.append(rnames)
            meta.append((it.c.name, rnames))
    return pairs, tuple(keys), names, meta


def one_rows(it: Item, view: np.ndarray | None, d: np.ndarray | None, jets: np.ndarray) -> tuple:
    """(jets, QP names, off rows or None) of one compiled item's rows at a step (a ``ONE`` segment: ``view`` its
    rows' view of the program's ``jets``, or None where they are not one slice; ``d`` their values' view): the
    closest robot point's row only, for a closest-point constraint (§4.3) not picked in the program's call."""
    cj = view if view is not None else jets[it.rows]  # (a view: compiled, consecutive rows)
    if it.closest and it.pick < 0:  # the closest robot point (§4.3; else picked in the program's call)
        i = int((cj[:, 0] if d is None else d).argmin())
        cj = cj[i:i + 1]
    c = it.c
    return cj, it.names, c.off_rows(cj[:, 0]) if it.own_off or c.influence is not None else None
