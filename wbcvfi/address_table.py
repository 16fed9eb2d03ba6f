"""Argument tables of compiled calls: one int64 array of array addresses instead of many array arguments.

numba unboxes each argument of a call from Python (~0.1–0.2 µs apiece under load: a call of twenty arrays costs
~2–3 µs before it starts), so a compiled step takes the arrays that stay the same from step to step through one
table (:func:`address_table`), built once per setting by their owner, and views them again inside the call
(:func:`f8`, :func:`i8`, :func:`b1`; :func:`shaped` views a slice of a packed table at a shape without numba's
reshape helper). The owner keeps every array of a table alive with the table (the addresses are those arrays'
buffers, which numpy never moves) and makes the table again whenever one of them is replaced.

Used by the coal step (:mod:`wbcvfi.vfi.geometry_step`), the row program (:mod:`wbcvfi.vfi.compiled_table`) and
the QP step (:mod:`wbcvfi.engine.qp_kernel`); it imports nothing of the package but its errors. :func:`c_array`
gives an input the one array type the kernels are compiled for.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numba
import numpy as np
from numba.core import cgutils, types
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array

from wbcvfi.errors import ShapeError

__all__ = ["address_table", "b1", "c_array", "f8", "i8", "shaped", "table_view", "JIT_NO_REFCOUNT"]

_JIT = {"cache": True, "nogil": True}


def c_array(x: Any) -> np.ndarray:
    """x as a C-contiguous, writeable, aligned float64 array (x itself when it already is one, else a copy): the one
    array type the kernels are compiled for (another dtype or layout, e.g. a strided or read-only view, would make
    numba compile a specialisation of its own at the call)."""
    if isinstance(x, np.ndarray) and x.dtype == np.float64 and x.flags.carray:
        return x
    return np.array(x, dtype=np.float64, order="C")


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


def _c_array(context, builder, retty, data, dims, item):  # noqa: ANN001, ANN202
    """The C-contiguous array value of type ``retty`` over the pointer ``data`` with the shape ``dims`` (LLVM
    integers) and the LLVM element type ``item``, without a meminfo (codegen of the views below)."""
    itemsize = context.get_constant(types.intp, context.get_abi_sizeof(item))
    strides = [itemsize] * len(dims)
    for k in range(len(dims) - 2, -1, -1):
        strides[k] = builder.mul(strides[k + 1], dims[k + 1])
    out = make_array(retty)(context, builder)
    populate_array(out, data=data, shape=dims, strides=strides, itemsize=itemsize, meminfo=None)
    return out._getvalue()


@intrinsic
def cview(typingctx, a, at, shape):  # noqa: ANN001, ANN201, ARG001
    """The C-contiguous view at ``shape`` (a tuple of integers) of the 1-d C-contiguous array a from its element
    ``at`` on (compiled code only): a scratch array's parts in the kernels of :data:`JIT_NO_REFCOUNT`, where
    ``reshape`` is a C call (~17 ns) and ``numba.carray`` does not compile. The view has no meminfo (the caller
    keeps a alive; a view returned from such a kernel to one with reference counting must not share a's meminfo,
    which would be released once too often) and is not checked: the caller sizes a."""
    if not (isinstance(a, types.Array) and a.ndim == 1 and a.layout == "C" and isinstance(at, types.Integer)
            and isinstance(shape, types.BaseTuple) and all(isinstance(x, types.Integer) for x in shape)):
        return None
    nd = len(shape)
    retty = types.Array(a.dtype, nd, "C")

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        ary = make_array(signature.args[0])(context, builder, args[0])
        data = builder.gep(ary.data, [context.cast(builder, args[1], signature.args[1], types.intp)])
        dims = [context.cast(builder, builder.extract_value(args[2], i), signature.args[2][i], types.intp)
                for i in range(nd)]
        return _c_array(context, builder, retty, data, dims, context.get_data_type(a.dtype))

    return retty(a, at, shape), codegen


@intrinsic
def int_view(typingctx, a, at, count):  # noqa: ANN001, ANN202, ARG001
    """The int64 array (count,) over the float64 entries a[at:at + count] of the 1-d C-contiguous float64 array a
    (compiled code only; as :func:`cview`: no meminfo, not checked)."""
    if not (isinstance(a, types.Array) and a.ndim == 1 and a.layout == "C" and a.dtype == types.float64
            and isinstance(at, types.Integer) and isinstance(count, types.Integer)):
        return None
    retty = types.Array(types.int64, 1, "C")

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        ary = make_array(signature.args[0])(context, builder, args[0])
        data = builder.gep(ary.data, [context.cast(builder, args[1], signature.args[1], types.intp)])
        item = context.get_data_type(types.int64)
        data = builder.bitcast(data, item.as_pointer())
        return _c_array(context, builder, retty, data, [context.cast(builder, args[2], signature.args[2], types.intp)],
                        item)

    return retty(a, at, count), codegen


@intrinsic
def table_view(typingctx, P, i, at, shape, dtype):  # noqa: ANN001, ANN201, ARG001
    """The C-contiguous array at ``shape`` (a tuple of integers) of ``dtype`` (a numpy scalar type) from element
    ``at`` on of the array whose address is P[i] (compiled code only): :func:`f8` / :func:`shaped` in one, without
    ``numba.carray`` (which does not compile without reference counting) and without a meminfo (the table's owner
    keeps the array alive), for the kernels of :data:`JIT_NO_REFCOUNT`. Not checked: the owner sizes the array."""
    if not (isinstance(P, types.Array) and P.ndim == 1 and isinstance(P.dtype, types.Integer)
            and isinstance(i, types.Integer) and isinstance(at, types.Integer) and isinstance(shape, types.BaseTuple)
            and all(isinstance(x, types.Integer) for x in shape) and isinstance(dtype, types.NumberClass)):
        return None
    nd, dt = len(shape), dtype.dtype
    retty = types.Array(dt, nd, "C")

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        table = make_array(signature.args[0])(context, builder, args[0])
        address = builder.load(builder.gep(table.data, [context.cast(builder, args[1], signature.args[1], types.intp)]))
        item = context.get_data_type(dt)
        data = builder.gep(builder.inttoptr(address, item.as_pointer()),
                           [context.cast(builder, args[2], signature.args[2], types.intp)])
        dims = [context.cast(builder, builder.extract_value(args[3], k), signature.args[3][k], types.intp)
                for k in range(nd)]
        return _c_array(context, builder, retty, data, dims, item)

    return retty(P, i, at, shape, dtype), codegen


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
