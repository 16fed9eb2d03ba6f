"""The step's call of :class:`~wbcvfi.vfi.compiled.RowProgram`: its per-program arrays through one argument table.

numba unboxes each argument of a call from Python (~0.1 µs apiece; the program's 23 arrays cost ~2 µs per call),
so the arrays that stay the same from step to step go in one int64 table of their addresses and sizes
(:func:`~wbcvfi.address_table.address_table`), read back in the call
(:func:`~wbcvfi.address_table.f8`, ``i8``, ``b1``): the step passes (q, v, table, check). The program
keeps the table's arrays alive with it and makes it again whenever it makes its arrays again (``_compile``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np

from wbcvfi.address_table import address_table, b1, f8, i8
from wbcvfi.vfi.compiled_rows import _row_jets_flat

__all__ = ["program_table", "row_jets_table"]

_JIT = {"cache": True, "nogil": True}
_N_ARRAYS = 20  # the arrays of _row_jets_flat after (q, v), ``check`` left out; then the 8 sizes


def program_table(arrays: Sequence[np.ndarray]) -> np.ndarray:
    """The table of ``_row_jets_flat``'s 20 arrays after (q, v) without ``check`` (kin_i, basis, S_local, support,
    site_i, site_placement, site_axis, world, op_i, row_i, row_f, nores, X, axes, T, Tdot, jets, ops, closest,
    out), then their sizes nj, n, S (sites), slots, O (operands), R (rows), G (closest ranges), rows with β_res = 0.
    The caller keeps the arrays alive with the table."""
    if len(arrays) != _N_ARRAYS:
        raise ValueError(f"program_table: {_N_ARRAYS} arrays, got {len(arrays)}")
    kin_i, site_i, world, op_i, row_i, closest, nores = (arrays[0], arrays[4], arrays[7], arrays[8], arrays[9],
                                                         arrays[18], arrays[11])
    sizes = (kin_i.shape[1], arrays[2].shape[0], site_i.shape[1], world.shape[0], op_i.shape[1], row_i.shape[1],
             closest.shape[1], nores.shape[1])
    return address_table(list(arrays), sizes)


@numba.njit(**_JIT)
def row_jets_table(q, v, P, check):  # noqa: ANN001, ANN201
    """``_row_jets_flat`` at (q, v) on the arrays of the table P (:func:`program_table`); returns its answer."""
    k = _N_ARRAYS
    nj, n, S, ns, O, R, G, Sn = P[k], P[k + 1], P[k + 2], P[k + 3], P[k + 4], P[k + 5], P[k + 6], P[k + 7]
    W = 3 + n
    return _row_jets_flat(
        q, v, i8(P, 0, 5 * nj).reshape((5, nj)), f8(P, 1, nj * 32).reshape((nj, 4, 8)),
        f8(P, 2, n * 8).reshape((n, 8)), b1(P, 3, nj * n).reshape((nj, n)), i8(P, 4, 2 * S).reshape((2, S)),
        f8(P, 5, S * 8).reshape((S, 8)), f8(P, 6, S * 3).reshape((S, 3)), f8(P, 7, ns * 18).reshape((ns, 2, 3, 3)),
        i8(P, 8, 3 * O).reshape((3, O)), i8(P, 9, 3 * R).reshape((3, R)), f8(P, 10, 2 * R).reshape((2, R)),
        i8(P, 11, 2 * Sn).reshape((2, Sn)), f8(P, 12, nj * 8).reshape((nj, 8)), f8(P, 13, n * 6).reshape((n, 6)),
        f8(P, 14, nj * 6).reshape((nj, 6)), f8(P, 15, nj * 6).reshape((nj, 6)),
        f8(P, 16, S * 3 * W).reshape((S, 3, W)), f8(P, 17, O * 6 * W).reshape((O, 2, 3, W)),
        i8(P, 18, 2 * G).reshape((2, G)), check, f8(P, 19, (R + G) * W).reshape((R + G, W)))
