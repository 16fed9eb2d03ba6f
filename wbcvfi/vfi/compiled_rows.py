"""The compiled row formulas of :class:`~wbcvfi.vfi.compiled.RowProgram`: jet kernels (value, rate, second
derivative at q̈ = 0, Jacobian), the operands of a row and the rows ``offset + sign · f`` of the distance functions
of :mod:`wbcvfi.vfi.compiled` (point–point, point–line, point–plane, line angle, point coordinate), and the rows
with β_res = 0 of (4.6) (:func:`_without_residual`). The step's kernel (:func:`_row_jets_flat`) and the
kernels it calls allocate nothing (their scratch is the caller's: the program's, made once) and compile without
numba's reference counting (:data:`~wbcvfi.address_table.JIT_NO_REFCOUNT`)."""

from __future__ import annotations

import numba
import numpy as np

from wbcvfi.address_table import JIT_NO_REFCOUNT
from wbcvfi.kinematics.compiled import forward_pass, forward_pass_into, site_jets

_JIT = {"cache": True, "nogil": True}
_JIT_NO_RC = JIT_NO_REFCOUNT  # (kernels that allocate nothing: no reference counting, wbcvfi.address_table)
# operand sources: a robot site primitive (or two), or a slot of the world array
_SITE, _LINE, _PLANE, _WORLD = 0, 1, 2, 3
# row kinds
_PP, _PL, _PPI, _ANGLE, _COORD = 0, 1, 2, 3, 4


@numba.njit(inline="always", **_JIT)
def _acc_mul(a, b, scale, out):  # noqa: ANN001, ANN202 - out += scale * (a b) on scalar jets (W,)
    a0, a1, a2, b0, b1, b2 = a[0], a[1], a[2], b[0], b[1], b[2]
    out[0] += scale * a0 * b0
    out[1] += scale * (a1 * b0 + a0 * b1)
    out[2] += scale * (a2 * b0 + 2.0 * a1 * b1 + a0 * b2)
    for c in range(3, out.shape[0]):
        out[c] += scale * (a[c] * b0 + a0 * b[c])


@numba.njit(inline="always", **_JIT)
def _cross_into(A, B, out):  # noqa: ANN001, ANN202 - out (3, W) = A x B on vector jets (3, W)
    out[:, :] = 0.0
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        _acc_mul(A[j], B[k], 1.0, out[i])
        _acc_mul(A[k], B[j], -1.0, out[i])


@numba.njit(inline="always", **_JIT)
def _sq_into(E, out):  # noqa: ANN001, ANN202 - out (W,) = <E, E>
    for i in range(3):
        _acc_mul(E[i], E[i], 1.0, out)


@numba.njit(**_JIT_NO_RC)
def _operands(jets, world, op_src, op_a, op_b, ops, tmp):  # noqa: ANN001, ANN202
    """Operand jets ops (O, 2, 3, W): [l, m] of a line / [n, (d, 0, 0)] of a plane / a world slot (a site's operand,
    point or direction, is read from ``jets`` itself: :func:`_part0`). Only the entries that depend on the state are
    written: the others (a world primitive's Jacobian columns, a plane's (·, 0, 0), the sites' operands) keep the
    zeros ``ops`` was made with. tmp (3, W): scratch (any values)."""
    W = jets.shape[2]
    for o in range(op_src.shape[0]):
        src = op_src[o]
        if src == _SITE:
            continue
        if src == _WORLD:
            w = op_a[o]
            for s in range(2):
                for c in range(3):
                    for t in range(3):
                        ops[o, s, c, t] = world[w, s, c, t]
        else:  # robot line (l, p x l) or plane (n, <p, n>) through the site origin p = jets[op_a]
            P, L = jets[op_a[o]], jets[op_b[o]]
            for c in range(3):
                for t in range(W):
                    ops[o, 0, c, t] = L[c, t]
            if src == _LINE:
                _cross_into(P, L, tmp)
                for c in range(3):
                    for t in range(W):
                        ops[o, 1, c, t] = tmp[c, t]
            else:
                ops[o, 1, 0, :] = 0.0
                for c in range(3):
                    _acc_mul(P[c], L[c], 1.0, ops[o, 1, 0])


@numba.njit(inline="always", **_JIT)
def _row_f(kind, A0, B0, B1, comp, E, f):  # noqa: ANN001, ANN202
    """The jet f (W,) of one row's distance function on the operand parts A0 (a's first), B0, B1 (b's) (3, W)
    (``comp``: the coordinate of a ``_COORD`` row, which reads A0 only); E (3, W) scratch."""
    W = f.shape[0]
    f[:] = 0.0
    if kind == _PP or kind == _ANGLE:  # ||a - b||^2 (points, or unit directions)
        for i in range(3):
            for c in range(W):
                E[i, c] = A0[i, c] - B0[i, c]
        _sq_into(E, f)
    elif kind == _COORD:  # one world coordinate of a point
        for c in range(W):
            f[c] = A0[comp, c]
    elif kind == _PL:  # ||p x l - m||^2
        _cross_into(A0, B0, E)
        for i in range(3):
            for c in range(W):
                E[i, c] -= B1[i, c]
        _sq_into(E, f)
    else:  # <p, n> - d
        for c in range(3):
            _acc_mul(A0[c], B0[c], 1.0, f)
        for c in range(W):
            f[c] -= B1[0, c]


@numba.njit(inline="always", **_JIT)
def _part0(jets, ops, op_src, op_a, o, sites):  # noqa: ANN001, ANN202
    """The first part (3, W) of operand o: its site's jet in ``jets`` (a ``_SITE`` operand, with ``sites``), else
    ``ops[o, 0]``."""
    return jets[op_a[o]] if sites and op_src[o] == _SITE else ops[o, 0]


@numba.njit(inline="always", **_JIT)
def _rows_of(jets, ops, op_src, op_a, sites, row_kind, row_a, row_b, row_sign, row_offset, out, E,
             f):  # noqa: ANN001, ANN202, PLR0913
    """Row jets out (R, W): offset + sign * f(a, b) for each row (row_b: the component of a ``_COORD`` row), the
    operands' parts by :func:`_part0`; E (3, W), f (W,): scratch (any values)."""
    W = ops.shape[3]
    for r in range(row_kind.shape[0]):
        kind, a, b = row_kind[r], row_a[r], row_b[r]
        A0 = _part0(jets, ops, op_src, op_a, a, sites)
        if kind == _COORD:
            _row_f(kind, A0, A0, A0, b, E, f)
        else:
            _row_f(kind, A0, _part0(jets, ops, op_src, op_a, b, sites), ops[b, 1], b, E, f)
        sign = row_sign[r]
        for c in range(W):
            out[r, c] = sign * f[c]
        out[r, 0] += row_offset[r]


@numba.njit(**_JIT)
def _rows(ops, row_kind, row_a, row_b, row_sign, row_offset, out):  # noqa: ANN001, ANN202
    """Row jets out (R, W): offset + sign * f(a, b) for each row on the operand jets ops (O, 2, 3, W) (row_b: the
    component of a ``_COORD`` row)."""
    W = ops.shape[3]
    _rows_of(ops[0], ops, row_kind, row_a, False, row_kind, row_a, row_b, row_sign, row_offset, out, np.empty((3, W)),
             np.empty(W))  # (no sites:
    # every part from ops; the jets, source and site arguments are not read)


@numba.njit(**_JIT_NO_RC)
def _without_residual(jets, ops, op_i, row_i, row_f, nores, out, E, frozen, rest, Z):  # noqa: ANN001, ANN202
    """Jets with β_res = 0 (4.6) ("obstacle assumed static", §4.1 case II) in the rows ``nores[0]`` (S,) of out
    (R, W), which hold their full jets (:func:`_rows`); ``nores[1]``: which operand of the row is the world's
    (0: a, 1: b). They become ḋ = J q̇ (ḋ − ζ) and d̈₀ = J̇ q̇ with the *total* J̇ (the obstacle's velocity kept in
    J̇; only ζ, ζ̇ dropped).

    For d = f(q, t): d̈₀ = q̇ᵀf_qq q̇ + 2 f_qt q̇ + f_tt (the full row), J̇ q̇ = q̇ᵀf_qq q̇ + f_qt q̇ and
    ζ̇ = f_qt q̇ + f_tt; the row on the world operand frozen at its pose (its rates 0) gives q̇ᵀf_qq q̇ and the
    row on the robot operand at rest (its rates 0: the jets at q̇ = 0) gives ζ and f_tt, so
    ḋ = ḋ_full − ζ and J̇ q̇ = (d̈₀,full + d̈₀,frozen − f_tt) / 2 (d, J: the full row's). E (3, W), frozen, rest
    (W,), Z (2, 3, W): scratch (any values)."""
    for s in range(nores.shape[1]):
        r = nores[0, s]
        kind, a, b, world_b = row_i[0, r], row_i[1, r], row_i[2, r], nores[1, s] == 1
        A0, B0, B1 = _part0(jets, ops, op_i[0], op_i[1], a, True), _part0(jets, ops, op_i[0], op_i[1], b, True), ops[b, 1]
        for k in range(2):  # k 0: the world operand frozen; 1: the robot operand at rest (its rates set to 0 in Z)
            on_b = world_b == (k == 0)
            Y = B0 if on_b else A0
            for c in range(3):  # (Z[0] = Y, Z[1] = B1 as loops: a slice copy allocates)
                for t in range(Y.shape[1]):
                    Z[0, c, t] = Y[c, t]
                    Z[1, c, t] = B1[c, t]
            for i in range(2):
                for c in range(3):
                    Z[i, c, 1] = 0.0
                    Z[i, c, 2] = 0.0
            g = frozen if k == 0 else rest
            if on_b:
                _row_f(kind, A0, Z[0], Z[1], b, E, g)
            else:
                _row_f(kind, Z[0], B0, B1, b, E, g)
        sign = row_f[0, r]
        out[r, 1] -= sign * rest[1]
        out[r, 2] = 0.5 * (out[r, 2] + sign * frozen[2] - sign * rest[2])


@numba.njit(**_JIT)
def row_jets(q, v, kin_tables, site_tables, world, op_tables, row_tables, scratch, out):  # noqa: ANN001, ANN201
    """One call: forward pass, site jets, operand jets and row jets out (R, 3 + n) at (q, v)."""
    parent, jtype, qidx, vidx, jnv, basis, S_local, support = kin_tables
    site_joint, site_placement, site_kind, site_axis = site_tables
    X, axes, T, Tdot, jets, ops = scratch
    forward_pass(q, v, parent, jtype, qidx, vidx, jnv, basis, S_local, X, axes, T, Tdot)
    site_jets(X, axes, T, Tdot, support, site_joint, site_placement, site_kind, site_axis, jets)
    op_src, op_a, op_b = op_tables
    W = ops.shape[3]
    E = np.empty((3, W))
    _operands(jets, world, op_src, op_a, op_b, ops, E)
    row_kind, row_a, row_b, row_sign, row_offset = row_tables
    _rows_of(jets, ops, op_src, op_a, True, row_kind, row_a, row_b, row_sign, row_offset, out, E, np.empty(W))


@numba.njit(**_JIT_NO_RC)
def _row_jets_flat(q, v, kin_i, basis, S_local, support, site_i, site_placement, site_axis, world, op_i, row_i, row_f,
                   nores, X, axes, T, Tdot, jets, ops, closest, check, out, ws):  # noqa: ANN001, ANN202, PLR0913
    """:func:`row_jets` with its tables packed, then the rows with β_res = 0 (:func:`_without_residual`, rows
    ``nores`` (2, S)) and the closest rows: ``kin_i`` (5, nj) = parent, jtype, qidx, vidx, jnv; ``site_i`` (2, S) =
    site joint, kind; ``op_i`` (3, O) = source, a, b; ``row_i`` (3, R) = kind, a, b; ``row_f`` (2, R) = sign, offset
    (rows of C arrays: the same kernels, on arrays of the same types). ``out`` (R + G, 3 + n): the rows, then the
    row of least d of each of the G ranges [a, b) of ``closest`` (2, G) (:meth:`RowProgram.add_closest`). With
    ``check``: False, nothing computed or written, if qᵀq + vᵀv is not finite (:meth:`RowProgram.checked_jets`).
    (The step calls it through its argument table, :func:`~wbcvfi.vfi.compiled_table.row_jets_table`.) ``ws``:
    the scratch (W5 (5, 8), E (3, W), f, frozen, rest (W,), Z (2, 3, W)) of the pass and the rows
    (:func:`~wbcvfi.vfi.compiled_table.row_jets_table`'s views of the program's buffer; any values: each written
    before it is read); allocates nothing."""
    if check:
        s = 0.0
        for i in range(q.shape[0]):
            s += q[i] * q[i]
        for i in range(v.shape[0]):
            s += v[i] * v[i]
        if not np.isfinite(s):
            return False
    W5, E, f, frozen, rest, Z = ws
    forward_pass_into(q, v, kin_i[0], kin_i[1], kin_i[2], kin_i[3], kin_i[4], basis, S_local, X, axes, T, Tdot, W5)
    site_jets(X, axes, T, Tdot, support, site_i[0], site_placement, site_i[1], site_axis, jets)
    _operands(jets, world, op_i[0], op_i[1], op_i[2], ops, E)
    _rows_of(jets, ops, op_i[0], op_i[1], True, row_i[0], row_i[1], row_i[2], row_f[0], row_f[1], out, E, f)
    if nores.shape[1]:
        _without_residual(jets, ops, op_i, row_i, row_f, nores, out, E, frozen, rest, Z)
    R = row_i.shape[1]
    for g in range(closest.shape[1]):
        a, b = closest[0, g], closest[1, g]
        best, bv = a, out[a, 0]
        if not np.isnan(bv):  # (as numpy's argmin: the first least value, or the first NaN)
            for r in range(a + 1, b):
                x = out[r, 0]
                if np.isnan(x):
                    best = r
                    break
                if x < bv:
                    best, bv = r, x
        for c in range(out.shape[1]):
            out[R + g, c] = out[best, c]
    return True

