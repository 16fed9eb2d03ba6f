"""Argument tables of compiled calls: one int64 array of array addresses instead of many array arguments.

numba unboxes each argument of a call from Python (~0.1–0.2 µs apiece under load: a call of twenty arrays costs
~2–3 µs before it starts), so a compiled step takes the arrays that stay the same from step to step through one
table (:func:`address_table`), built once per setting by their owner, and views them again inside the call
(:func:`f8`, :func:`i8`, :func:`b1`; :func:`shaped` views a slice of a packed table at a shape without numba's
reshape helper). The owner keeps every array of a table alive with the table (the addresses are those arrays'
buffers, which numpy never moves) and makes the table again whenever one of them is replaced.

Used by the coal step (:mod:`wbcvfi.vfi.geometry_step`), the row program (:mod:`wbcvfi.vfi.compiled_table`) and
the QP step (:mod:`wbcvfi.engine.qp_kernel`); it imports nothing of the package but its errors.
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np
from numba.core import cgutils, types
from numba.extending import intrinsic

from wbcvfi.errors import ShapeError

__all__ = ["address_table", "b1", "f8", "i8", "shaped", "JIT_NO_REFCOUNT"]

_JIT = {"cache": True, "nogil": True}


def _no_refcount() -> dict[str, bool]:
    """The jit options of kernels that allocate nothing and take their scratch from the caller: ``_JIT`` without
    numba's reference counting (``_nrt=False``; no atomic increments and decrements on the views of their arrays).
    ``_nrt`` is numba's own, undocumented option: where a numba version does not list it among its CPU target's
    options, the kernels compile with reference counting instead, with the same results."""
    try:
        from numba.core.cpu import CPUTargetOptions

        known = hasattr(CPUTargetOptions, "_nrt")
    except ImportError:
        known = False
    return {**_JIT, "_nrt": False} if known else dict(_JIT)


#: :func:`_no_refcount`'s options (the coal rows' kernels: ``wbcvfi.vfi.geometry_compiled*``)
JIT_NO_REFCOUNT = _no_refcount()


@intrinsic
def _pointer(typingctx, address):  # noqa: ANN001, ANN202, ARG001
    """The void pointer at an integer address (compiled code only)."""
    if not isinstance(address, types.Integer):
        return None

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return types.voidptr(address), codegen


@numba.njit(inline="always", **_JIT)
def f8(P, i, n):  # noqa: ANN001, ANN201
    """The float64 array (n,) whose address is P[i]."""
    return numba.carray(_pointer(P[i]), (n,), np.float64)


@numba.njit(inline="always", **_JIT)
def i8(P, i, n):  # noqa: ANN001, ANN201
    """The int64 array (n,) whose address is P[i]."""
    return numba.carray(_pointer(P[i]), (n,), np.int64)


@numba.njit(inline="always", **_JIT)
def b1(P, i, n):  # noqa: ANN001, ANN201
    """The bool array (n,) whose address is P[i]."""
    return numba.carray(_pointer(P[i]), (n,), np.bool_)


@numba.njit(inline="always", **_JIT)
def shaped(a, shape):  # noqa: ANN001, ANN201
    """The C-contiguous 1-d array ``a`` (e.g. a slice of a packed table) viewed at ``shape`` (whose size must be
    a.size: not checked), in place: ``a.reshape(shape)`` without numba's reshape helper (a C call, ~20 ns each;
    the packed tables' unpackers make ~20 views per call). The view does not keep ``a``'s owner alive (as
    :func:`f8`)."""
    return numba.carray(_pointer(a.ctypes.data), shape, a.dtype)


_DTYPES = {np.dtype(np.float64), np.dtype(np.int64), np.dtype(np.bool_)}


def address_table(arrays: Sequence[np.ndarray], values: Sequence[int] = ()) -> np.ndarray:
    """The table (len(arrays) + len(values),) int64: the addresses of ``arrays`` (each C-contiguous, writeable,
    float64, int64 or bool: read back with :func:`f8`, :func:`i8`, :func:`b1` at its shape), then ``values``. The
    caller keeps the arrays alive as long as the table is used."""
    for a in arrays:
        if not (isinstance(a, np.ndarray) and a.flags.c_contiguous and a.flags.writeable and a.dtype in _DTYPES):
            raise ShapeError(f"address_table: a C-contiguous writeable float64/int64/bool array, got {type(a)!r}"
                             + (f" {a.dtype} {a.flags}" if isinstance(a, np.ndarray) else ""))
    return np.array([a.ctypes.data for a in arrays] + [int(x) for x in values], np.int64)
