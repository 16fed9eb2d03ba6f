"""The step's call of :class:`~wbcvfi.vfi.compiled.RowProgram`: its per-program arrays through one argument table.

numba unboxes each argument of a call from Python (~0.1 µs apiece; the program's 23 arrays cost ~2 µs per call),
so the arrays that stay the same from step to step go in one int64 table of their addresses and sizes
(:func:`~wbcvfi.address_table.address_table`), viewed again in the call
(:func:`~wbcvfi.address_table.table_view`: no reshape, no meminfo): the step passes (q, v, table, check). The
program keeps the table's arrays alive with it and makes it again whenever it makes its arrays again
(``_compile``). The call allocates nothing (the scratch of the pass and the rows is one buffer of the program's,
:func:`row_scratch_size`) and compiles without numba's reference counting
(:data:`~wbcvfi.address_table.JIT_NO_REFCOUNT`), as the kernels it calls.
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np

from wbcvfi.address_table import JIT_NO_REFCOUNT, address_table, table_view
from wbcvfi.vfi.compiled_rows import _row_jets_flat
from wbcvfi.vfi.compiled_world import fill_sinusoid

__all__ = ["program_table", "row_jets_table", "row_scratch_size"]

_N_ARRAYS = 21  # the arrays of _row_jets_flat after (q, v), ``check`` left out, then its scratch; then the 8 sizes


def row_scratch_size(n: int) -> int:
    """The size (float64) of the scratch buffer of :func:`row_jets_table` for n DOFs (jets of width W = 3 + n):
    the pass's (5, 8), then E (3, W), f, frozen, rest (W,), Z (2, 3, W) (the sites need none)."""
    return 40 + 12 * (3 + n)


def program_table(arrays: Sequence[np.ndarray], points: Sequence[tuple[int, bool, np.ndarray]] = ()) -> np.ndarray:
    """The table of ``_row_jets_flat``'s 20 arrays after (q, v) without ``check`` (kin_i, basis, S_local, support,
    site_i, site_placement, site_axis, world, op_i, row_i, row_f, nores, X, axes, T, Tdot, jets, ops, closest,
    out) and the scratch buffer (:func:`row_scratch_size`), then their sizes nj, n, S (sites), slots, O (operands),
    R (rows), G (closest ranges), rows with β_res = 0, then the number of §4.1 points the call fills and, for each,
    (its world slot, frozen 1/0, the address of its parameters (9,) float64: ``points``, (slot, frozen, params)).
    The caller keeps the arrays (and the points' parameters) alive with the table."""
    if len(arrays) != _N_ARRAYS:
        raise ValueError(f"program_table: {_N_ARRAYS} arrays, got {len(arrays)}")
    kin_i, site_i, world, op_i, row_i, closest, nores = (arrays[0], arrays[4], arrays[7], arrays[8], arrays[9],
                                                         arrays[18], arrays[11])
    sizes = (kin_i.shape[1], arrays[2].shape[0], site_i.shape[1], world.shape[0], op_i.shape[1], row_i.shape[1],
             closest.shape[1], nores.shape[1])
    if arrays[20].shape != (row_scratch_size(sizes[1]),) or arrays[20].dtype != np.float64:
        raise ValueError(f"program_table: a scratch buffer ({row_scratch_size(sizes[1])},) float64, got "
                         f"{arrays[20].shape} {arrays[20].dtype}")
    for slot, _, par in points:
        if not (0 <= slot < world.shape[0] and isinstance(par, np.ndarray) and par.dtype == np.float64
                and par.shape == (9,) and par.flags.c_contiguous):
            raise ValueError(f"program_table: a point's slot in [0, {world.shape[0]}) and parameters (9,) float64")
    marks = [x for slot, frozen, par in points for x in (int(slot), int(bool(frozen)), par.ctypes.data)]
    return address_table(list(arrays), (*sizes, len(points), *marks))


@numba.njit(**JIT_NO_REFCOUNT)
def row_jets_table(q, v, t, P, check):  # noqa: ANN001, ANN201
    """``_row_jets_flat`` at (q, v) on the arrays of the table P (:func:`program_table`), after the table's §4.1
    points are filled at t [s] (:func:`~wbcvfi.vfi.compiled_world.fill_sinusoid`; none when t is NaN): 1, or 0
    where ``_row_jets_flat`` answers False; −1, the rows not evaluated, where a point's state at t is not finite
    (the caller fills the world slots from ``state(t)`` and calls again with t = NaN)."""
    k = _N_ARRAYS
    nj, n, S, ns, O, R, G, Sn = P[k], P[k + 1], P[k + 2], P[k + 3], P[k + 4], P[k + 5], P[k + 6], P[k + 7]
    W = 3 + n
    f, i = np.float64, np.int64
    if t == t:
        world = table_view(P, 7, 0, (ns, 2, 3, 3), f)
        for j in range(P[k + 8]):
            at = k + 9 + 3 * j
            if not fill_sinusoid(world[P[at]], t, table_view(P, at + 2, 0, (9,), f), P[at + 1] != 0):
                return -1
    ws = (table_view(P, 20, 0, (5, 8), f), table_view(P, 20, 40, (3, W), f),
          table_view(P, 20, 40 + 3 * W, (W,), f), table_view(P, 20, 40 + 4 * W, (W,), f),
          table_view(P, 20, 40 + 5 * W, (W,), f), table_view(P, 20, 40 + 6 * W, (2, 3, W), f))
    return 1 if _row_jets_flat(
        q, v, table_view(P, 0, 0, (5, nj), i), table_view(P, 1, 0, (nj, 4, 8), f), table_view(P, 2, 0, (n, 8), f),
        table_view(P, 3, 0, (nj, n), np.bool_), table_view(P, 4, 0, (2, S), i), table_view(P, 5, 0, (S, 8), f),
        table_view(P, 6, 0, (S, 3), f), table_view(P, 7, 0, (ns, 2, 3, 3), f), table_view(P, 8, 0, (3, O), i),
        table_view(P, 9, 0, (3, R), i), table_view(P, 10, 0, (2, R), f), table_view(P, 11, 0, (2, Sn), i),
        table_view(P, 12, 0, (nj, 8), f), table_view(P, 13, 0, (n, 6), f), table_view(P, 14, 0, (nj, 6), f),
        table_view(P, 15, 0, (nj, 6), f), table_view(P, 16, 0, (S, 3, W), f), table_view(P, 17, 0, (O, 2, 3, W), f),
        table_view(P, 18, 0, (2, G), i), check, table_view(P, 19, 0, (R + G, W), f), ws) else 0
