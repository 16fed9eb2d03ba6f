"""The compiled half of :meth:`wbcvfi.engine.qp.JetQP.solve`: one call per control step.

:func:`step_kernel` runs, in this order and without returning to Python:

1. optionally the box of the joint limits, :func:`~wbcvfi.engine.limits.box_kernel` ((4.1) at velocity level,
   (4.6) and the velocity rows at acceleration level, intersected with the user's bounds such as (3.4) and
   clipped to |u| ≤ a_max), and the effort rows |M q̈ + n| ≤ τ_max, :func:`~wbcvfi.engine.limits.effort_kernel`;
2. the QP's data from the row jets, :func:`~wbcvfi.control.compiled.assemble_blocks` (the task cost (3.1)/(3.3),
   the VFI rows (4.1)/(4.7) and (4.6)/(4.8)), the box check lower ≤ upper;
3. the active set's rows, :func:`~wbcvfi.control.compiled.stack_rows_into` (live VFI rows, box, general rows);
4. the QP with its equalities eliminated and its KKT residual, :func:`~wbcvfi.control.null_space._equality_qp_into`
   (without equalities :func:`~wbcvfi.control.null_space.dense_qp_kkt`).

It returns five scalars and writes every array into buffers the caller owns: a compiled function that returns
arrays costs ~1.5 µs per array to box, and every array argument ~0.12 µs to type and unbox, so the step's
buffers are packed: what stays the same from step to step (n, order, max_iter, the task gains, λ², the limit
tables, H, g, x, the box, the active set's scratch, the effort rows, the multipliers and the VFI rows' block) is one
float and one integer array, the step's *layout* (:func:`layout_views`, built by the caller once per row capacity
and limit tables), and the row parameters are one (6, k) block; the switches are the bits of one ``mode``. A step
passes 17 arrays and 3 scalars (it passed 21 arrays and 9 scalars). The kernels it calls are the ones the separate
calls ran, in the same order: the command is bit-identical.

Steps 2–4 allocate nothing (without equalities): the stacked rows CqA, bqA, the active set's sweeps and active
rows and the KKT check's rows live in the layout's solver scratch (:func:`_scratch_size`, overwritten before it
is read), and :func:`_solve` and its callees compile without numba's reference counting
(:data:`~wbcvfi.address_table.JIT_NO_REFCOUNT`; the layout's views by
:func:`~wbcvfi.address_table.cview`, without meminfo). Per call that removed 6 allocations and most
of the ~250 increments and ~700 decrements of reference counts in the step's code (LLVM IR of step_table_lite
on sovfi: 19 allocation sites -> 11, 257 increments -> 89, 688 decrements -> 231). With equalities
:func:`step_kernel` allocates the null space's scratch (two arrays,
:func:`~wbcvfi.control.null_space.null_space_scratch`: its size depends on E) and solves that QP
(:func:`~wbcvfi.control.null_space._equality_qp_into`, no allocation; it allocated ~10 arrays).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from wbcvfi.address_table import JIT_NO_REFCOUNT, b1, cview, f8, i8, int_view
from wbcvfi.control.active_set import _BLOCKS, _PA, _VECTORS, MAX_ITER, SOLVED
from wbcvfi.control.compiled import assemble_blocks, stack_rows_into, stacked_count
from wbcvfi.control.null_space import _equality_qp_into, dense_qp_kkt, null_space_scratch
from wbcvfi.engine.limits import box_kernel, effort_kernel

__all__ = ["step_kernel", "step_kernel_lite", "step_table", "step_table_lite", "TABLE_SIZE", "workspace_views", "workspace_size", "layout_views", "layout_size", "scratch_span", "FORM_BOX",
           "FORM_EFFORT", "STACK", "READY", "JETS_NOT_FINITE", "BOX_CROSSED",
           "BOUND_NOT_FINITE", "BAD_SHAPE", "EQUALITY_NOT_FINITE", "X_NOT_FINITE"]

# step_kernel's outcomes (checked in this order after BAD_SHAPE)
READY, JETS_NOT_FINITE, BOX_CROSSED, BOUND_NOT_FINITE, BAD_SHAPE, EQUALITY_NOT_FINITE, X_NOT_FINITE = 0, 1, 2, 3, 4, 5, 6
_NULL_SPACE_TOL = 1e-10  # solve_qp's default rank threshold of the equalities
_EQUALITIES = -1  # _solve's outcome of a stacked step with equalities: step_kernel solves it (2 allocations)
_PAR = 6  # the limit tables' leading floats: position, velocity, gain, η_d, η_p, k_v
_HEAD = 8  # the layout's leading integers: n, order, max_iter, T, R, L, K, warm start (1: on, 0: off)
# mode bits of step_kernel
FORM_BOX, FORM_EFFORT, STACK = 1, 2, 4
# step_table's address table (int64): the addresses of ws, ints, live, rp, lower, upper (wbcvfi.address_table
# address_table's convention, read back with f8/i8/b1), then ws's length, ints' length, k, the box's lengths, mode
TABLE_SIZE = 12
_NO_RC = JIT_NO_REFCOUNT  # the step's kernels allocate nothing: no reference counting (wbcvfi.address_table)


@numba.njit(**_NO_RC)
def workspace_size(n, rows):  # noqa: ANN001, ANN201
    """The length of a step workspace of n variables with room for ``rows`` effort rows."""
    return n * n + 4 * n + (_BLOCKS * n + _VECTORS) * n + rows * (n + 1)


@numba.njit(cache=True, nogil=True)
def workspace_views(ws, n, rows):  # noqa: ANN001, ANN201
    """(H (n, n), g, x, lo, hi (n,), work (10 n + 13, n), C (rows, n), c (rows,)): the views of one flat step
    workspace ``ws`` (at least :func:`workspace_size` long; ``work`` is a
    :class:`~wbcvfi.control.active_set.QPWorkspace`'s scratch)."""
    a = n * n
    H, g, x, lo, hi = ws[:a].reshape((n, n)), ws[a:a + n], ws[a + n:a + 2 * n], ws[a + 2 * n:a + 3 * n], \
        ws[a + 3 * n:a + 4 * n]
    a += 4 * n
    b = a + (_BLOCKS * n + _VECTORS) * n
    work = ws[a:b].reshape((_BLOCKS * n + _VECTORS, n))
    C, c = ws[b:b + rows * n].reshape((rows, n)), ws[b + rows * n:b + rows * (n + 1)]
    return H, g, x, lo, hi, work, C, c


@numba.njit(**_NO_RC)
def _scratch_size(n, ll):  # noqa: ANN001, ANN202
    """The layout's solver scratch for n variables and ≤ ll stacked rows: CqA (n, ll), bqA, act, size (ll,) as
    floats, then (ll + 3n,) int64 (:func:`~wbcvfi.control.null_space._equality_qp_into`'s ``iscr``), in floats."""
    return (n + 3) * ll + ll + 3 * n


@numba.njit(cache=True, nogil=True)
def scratch_span(ints):  # noqa: ANN001, ANN201
    """(start, stop): the solver scratch's entries in the float layout ``ints`` describes (overwritten by every
    step before it is read: the tests poison it)."""
    n, ll = ints[0], ints[5]
    stop = layout_size(ints) - 2 * n
    return stop - _scratch_size(n, ll), stop


@numba.njit(**_NO_RC)
def layout_size(ints):  # noqa: ANN001, ANN201
    """The length of the float layout ``ints`` (:func:`layout_views`) describes."""
    n, t, r, ll, kk = ints[0], ints[3], ints[4], ints[5], ints[6]
    return 3 + t + workspace_size(n, r) + ll + (n + 2) * kk + _scratch_size(n, ll) + 2 * n


@numba.njit(cache=True, nogil=True)
def layout_views(ws, ints, k):  # noqa: ANN001, ANN201
    """The views of one step layout: ``ints`` = (n, order, max_iter, T, R, L, K, warm, then the limit tables' integers
    ``tab_i``) and the float array ``ws`` (:func:`layout_size` long) = (task gains (2,), λ² [same units as the
    task rows squared], the limit tables' floats ``tab_f`` (T,), the workspace of :func:`workspace_views` with R
    effort rows, the multipliers (L,), the VFI rows' block (n + 1) K, their multipliers by row (K,), the free box
    (−inf (n,), +inf (n,)): :func:`step_kernel_lite`'s user bounds; before it, the solver's scratch
    (:func:`_scratch_size`, overwritten by every step: :func:`_solve`)). Returns
    (par (3,), tab_f, H, g, x, lo, hi, work, C (R, n), c (R,), lam (L,), rows (k (n + 1),): Cq (n, k) stored as
    Cqᵀ (k, n), so that writing a row's column of Cq (assemble) and reading it (stack_rows) are contiguous, then bq
    (k,), mult (k,)) for k ≤ K rows."""
    n, t, r, ll, kk = ints[0], ints[3], ints[4], ints[5], ints[6]
    a = 3 + t
    b = a + workspace_size(n, r)
    H, g, x, lo, hi, work, C, c = workspace_views(ws[a:b], n, r)
    e = b + ll + (n + 1) * kk
    return ws[:3], ws[3:a], H, g, x, lo, hi, work, C, c, ws[b:b + ll], ws[b + ll:b + ll + (n + 1) * k], ws[e:e + k]


@numba.njit(**_NO_RC)
def _step_views(ws, ints, k):  # noqa: ANN001, ANN202
    """:func:`layout_views` inside the step, then the solver's scratch: its floats (:func:`_scratch_size`) and its
    int64 part. Every view without meminfo (:func:`cview`; no reshape helper): returned from a kernel without
    reference counting to one with it, a view that shared ws's meminfo would be released once too often."""
    n, t, r, ll, kk = ints[0], ints[3], ints[4], ints[5], ints[6]
    a = 3 + t
    h = a + n * n
    w = h + 4 * n
    cw = w + (_BLOCKS * n + _VECTORS) * n
    b = a + workspace_size(n, r)
    e = b + ll + (n + 1) * kk
    sc = e + kk
    si = sc + (n + 3) * ll
    return (cview(ws, 0, (3,)), cview(ws, 3, (t,)), cview(ws, a, (n, n)), cview(ws, h, (n,)), cview(ws, h + n, (n,)),
            cview(ws, h + 2 * n, (n,)), cview(ws, h + 3 * n, (n,)), cview(ws, w, (_BLOCKS * n + _VECTORS, n)),
            cview(ws, cw, (r, n)), cview(ws, cw + r * n, (r,)), cview(ws, b, (ll,)), cview(ws, b + ll, ((n + 1) * k,)),
            cview(ws, e, (k,)), cview(ws, sc, ((n + 3) * ll,)), int_view(ws, si, ll + 3 * n))


@numba.njit(**_NO_RC)
def _blocks_fit(jets, n, rows):  # noqa: ANN001, ANN202
    """The row jets' blocks (a tuple of (k_b, 3 + n) arrays, :func:`~wbcvfi.control.compiled.assemble_blocks`)
    hold ``rows`` rows in all, each block with rows of 3 + n entries (an empty block: any width)."""
    total = 0
    for b in jets:
        if b.shape[0] and b.shape[1] != 3 + n:
            return False
        total += b.shape[0]
    return total == rows


@numba.njit(**_NO_RC)
def _shapes_fit(jets, m, target, rp, off, ws, ints, live, lower, upper, C, c, mode, q, v, M, nle,
                E, f):  # noqa: ANN001, ANN202
    """Every length :func:`step_kernel` indexes without bounds checks (the caller names the wrong one)."""
    if ints.shape[0] < _HEAD + 2:
        return False
    n, order, t, r_ws, kk = ints[0], ints[1], ints[3], ints[4], ints[6]
    k = live.shape[0]
    if (n < 0 or t < 0 or r_ws < 0 or ints[5] < 0 or k > kk or ws.shape[0] < layout_size(ints)
            or not _blocks_fit(jets, n, m + k) or m < 0 or target.shape[0] < m
            or rp.shape[0] != 6 or rp.shape[1] != k or (off.shape[0] != 0 and off.shape[0] != k)
            or C.shape[1] != n or c.shape[0] != C.shape[0] or E.shape[1] != n or f.shape[0] != E.shape[0]):
        return False
    ll, r = ints[_HEAD], ints[_HEAD + 1]
    if (ll < 0 or r < 0 or ints.shape[0] != _HEAD + 2 + 2 * ll + r or (t != 0 and t != _PAR + 2 * ll + n + r)):
        return False
    tab_i = ints[_HEAD:]
    if not mode & FORM_BOX:
        if (lower.shape[0] != 0 and lower.shape[0] != n) or (upper.shape[0] != 0 and upper.shape[0] != n):
            return False
    elif (lower.shape[0] != n or upper.shape[0] != n or t == 0 or (order == 2 and v.shape[0] != n)):
        return False
    else:
        for j in range(ll):
            if not (0 <= tab_i[2 + j] < q.shape[0] and 0 <= tab_i[2 + ll + j] < n):
                return False
    if mode & FORM_EFFORT:
        if M.shape[0] != n or M.shape[1] != n or nle.shape[0] != n or t == 0 or r_ws != 2 * r:
            return False
        for a in range(r):
            if not 0 <= tab_i[2 + 2 * ll + a] < n:
                return False
    return True


@numba.njit(cache=True, nogil=True)
def step_kernel(jets, m, target, rp, off, live, lower, upper, C, c, q, v, a_max, M, nle, E, f, ws, ints,
                mode):  # noqa: ANN001, ANN201
    """One step of :meth:`~wbcvfi.engine.qp.JetQP.solve`; returns (outcome, status, iterations, KKT residual,
    number of live rows).

    - The step's layout (the same from step to step, built once per row capacity and limit tables): ``ws`` and
      ``ints`` (:func:`layout_views`): n variables, ``order``, ``max_iter``, the task gains (η, 0) or (k_p, k_d),
      λ², the limit tables (``tab_i`` = (l, r, the l limited coordinates' q indices, their v indices, the r
      coordinates with an effort limit), ``tab_f`` = (position, velocity (1.0/0.0), gain, η_d, η_p, k_v, the l
      lower then upper position limits, v_max (n,), the r effort limits) or (0,)), the workspace, the multipliers
      ``lam`` and the VFI rows' block.
    - ``jets``: the row jets (m + k, 3 + n) as a tuple of consecutive blocks (k_b, 3 + n) (one block: the whole
      array; :meth:`~wbcvfi.engine.qp.JetQP.solve_at` passes the controller's blocks as they are, with empty ones
      after them: no concatenated copy), ``target`` (≥ m,), the row parameters ``rp`` (6, k) = (gain1, gain2,
      d_safe, ḋ_safe, d̈_safe, sign) and ``off`` ((k,) or (0,)): :func:`~wbcvfi.control.compiled.assemble_blocks`
      into H, g and Cq (n, k), bq (k,) of the layout; ``live`` (k,) ← not off.
    - The box: with ``mode & FORM_BOX`` formed into the layout's lo, hi from q, v ((n,) at order 2), |u| ≤
      ``a_max`` (inf: none) and ``lower``/``upper`` (n,) as the user's bounds
      (:meth:`~wbcvfi.engine.limits.JointLimits.box`); else ``lower``/``upper`` ((n,) or (0,): none) as given.
    - General rows C u ≤ c: with ``mode & FORM_EFFORT`` the 2r effort rows of M (n, n), ``nle`` (n,) written into
      the layout's C, c (:meth:`~wbcvfi.engine.limits.JointLimits.effort_rows`); else C, c ((0, n), (0,): none)
      as given.
    - With ``mode & STACK``: the rows stacked, E u = f ((0, n), (0,): none) eliminated and the QP solved into the
      layout's x and ``lam`` (≥ k + 2n + the general rows); status is MAX_ITER without STACK or when an outcome
      other than READY stops the step.

    Outcomes: BAD_SHAPE (before anything is read), JETS_NOT_FINITE, BOX_CROSSED, then only with STACK
    BOUND_NOT_FINITE (a kept bound NaN, inf or overflowing bqAᵀbqA), EQUALITY_NOT_FINITE (NaN/inf in E, f, or
    EᵀE + fᵀf overflowing) and X_NOT_FINITE (a SOLVED answer x with NaN/inf, or xᵀx overflowing: the command
    check of the caller, done here on the x the kernel has just written)."""
    k = live.shape[0]
    if not _shapes_fit(jets, m, target, rp, off, ws, ints, live, lower, upper, C, c, mode, q, v, M, nle, E, f):
        return BAD_SHAPE, MAX_ITER, 0, math.inf, k
    n, order, max_iter = ints[0], ints[1], ints[2]
    form_box, form_effort, stack = (mode & FORM_BOX) != 0, (mode & FORM_EFFORT) != 0, (mode & STACK) != 0

    tab_i = ints[_HEAD:]
    ll, r = tab_i[0], tab_i[1]
    par, tab_f, H, g, x, lo, hi, work, Ce, ce, lam, rows_buf, mult, scr, iscr = _step_views(ws, ints, k)
    task_gains, lam2 = par[:2], par[2]
    if ints[7] == 0:  # no warm start: the active set starts from no rows (dual_active_set's vector PA cleared)
        for i in range(n):
            work[_BLOCKS * n + _PA, i] = 0.0
    if form_box:
        p = _PAR + 2 * ll
        box_kernel(order, q, v, tab_i[2:2 + ll], tab_i[2 + ll:2 + 2 * ll], tab_f[_PAR:_PAR + ll],
                   tab_f[_PAR + ll:p], tab_f[p:p + n], tab_f[0] != 0.0, tab_f[1] != 0.0, tab_f[2], tab_f[3],
                   tab_f[4], tab_f[5], lower, upper, a_max, lo, hi)
    if form_effort:
        p = _PAR + 2 * ll + n
        effort_kernel(M, nle, tab_i[2 + 2 * ll:2 + 2 * ll + r], tab_f[p:p + r], Ce, ce)
    # (two calls, not one with unified arrays: the caller's arrays may be typed differently from the workspace's)
    if form_box:
        if form_effort:
            res = _solve(n, jets, m, target, order, task_gains, lam2, rp, off, rows_buf, live, lo, hi, Ce, ce, E, f,
                         H, g, x, lam, mult, work, max_iter, stack, scr, iscr)
        else:
            res = _solve(n, jets, m, target, order, task_gains, lam2, rp, off, rows_buf, live, lo, hi, C, c, E, f,
                         H, g, x, lam, mult, work, max_iter, stack, scr, iscr)
    elif form_effort:
        res = _solve(n, jets, m, target, order, task_gains, lam2, rp, off, rows_buf, live, lower, upper, Ce, ce, E,
                     f, H, g, x, lam, mult, work, max_iter, stack, scr, iscr)
    else:
        res = _solve(n, jets, m, target, order, task_gains, lam2, rp, off, rows_buf, live, lower, upper, C, c, E, f,
                     H, g, x, lam, mult, work, max_iter, stack, scr, iscr)
    out, status, it, kkt, nl, K = res
    if out != _EQUALITIES:
        return out, status, it, kkt, nl
    ll = lam.shape[0]  # the stacked rows with equalities: their QP here, with the null space's scratch
    a = (n + 1) * ll
    nf, ni = null_space_scratch(E.shape[0], n)
    status, it, kkt = _equality_qp_into(H, g, cview(scr, 0, (n, K)), scr[n * ll:n * ll + K], E, f, _NULL_SPACE_TOL,
                                        x, lam, work, max_iter, scr[a:a + K], scr[a + ll:a + ll + K], iscr,
                                        np.empty(nf), np.empty(ni, dtype=np.int64))
    return _finish(n, live, x, lam, mult, status, it, kkt, nl)


@numba.njit(cache=True, nogil=True)
def step_kernel_lite(jets, m, target, rp, off, live, q, v, a_max, M, nle, ws, ints, mode):  # noqa: ANN001, ANN201
    """:func:`step_kernel` without the user's box, general rows and equalities (6 arguments fewer per call): a
    box formed with ``mode & FORM_BOX`` is bounded by the layout's free box only, effort rows are formed or
    there are none."""
    n = ints[0] if ints.shape[0] else -1
    if n < 0:
        return BAD_SHAPE, MAX_ITER, 0, math.inf, live.shape[0]
    e1 = ws[:0]
    e2 = cview(ws, 0, (0, n))
    if mode & FORM_BOX:
        a = layout_size(ints) - 2 * n
        return step_kernel(jets, m, target, rp, off, live, ws[a:a + n], ws[a + n:a + 2 * n], e2, e1, q, v, a_max,
                           M, nle, e2, e1, ws, ints, mode)
    return step_kernel(jets, m, target, rp, off, live, e1, e1, e2, e1, q, v, a_max, M, nle, e2, e1, ws, ints, mode)


@numba.njit(cache=True, nogil=True)
def step_table(jets, m, target, off, lower, upper, q, v, a_max, M, nle, E, f, P):  # noqa: ANN001, ANN201
    """:func:`step_kernel` without general rows, with the arrays that stay the same from step to step (the layout
    ``ws``, ``ints``, ``live``, the row parameters ``rp`` (6, k)) and ``mode`` read from the address table P
    (:data:`TABLE_SIZE`,): P = (addresses of ws, ints, live, rp, a lower and an upper bound (n,) or (0,) for
    :func:`step_table_lite`, then len(ws), len(ints), k, those bounds' lengths, mode). 14 arguments per call
    instead of 20; the caller keeps every array of P alive and makes P again when one of them is replaced."""
    k = P[8]
    ws, ints, live, rp = f8(P, 0, P[6]), i8(P, 1, P[7]), b1(P, 2, k), cview(f8(P, 3, 6 * k), 0, (6, k))
    return step_kernel(jets, m, target, rp, off, live, lower, upper, cview(ws, 0, (0, ints[0] if ints.shape[0] else 0)),
                       ws[:0], q, v, a_max, M, nle, E, f, ws, ints, P[11])


@numba.njit(cache=True, nogil=True)
def step_table_lite(jets, m, target, off, q, v, a_max, M, nle, P):  # noqa: ANN001, ANN201
    """:func:`step_table` without equalities and with the bounds of the table (10 arguments per call)."""
    ints = i8(P, 1, P[7])
    e1 = f8(P, 0, 0)
    return step_table(jets, m, target, off, f8(P, 4, P[9]), f8(P, 5, P[10]), q, v, a_max, M, nle,
                      cview(e1, 0, (0, ints[0] if ints.shape[0] else 0)), e1, P)


@numba.njit(**_NO_RC)
def _solve(n, jets, m, target, order, task_gains, lam2, rp, off, rows_buf, live, lo, hi, C, c, E, f, H, g, x, lam,
           mult, work, max_iter, stack, scr, iscr):  # noqa: ANN001, ANN202
    """Steps 2–4 of the module docstring for :func:`step_kernel` (the box lo, hi and rows C, c now fixed); a
    SOLVED step also scatters the live rows' multipliers lam[:nl] into ``mult`` (k,) by row (switched off: 0).
    ``scr``, ``iscr``: the layout's solver scratch (:func:`_scratch_size` for ll = lam's length): the stacked rows
    and the active set's and KKT check's scratch, so that the step allocates nothing."""
    k = live.shape[0]
    Cq, bq = cview(rows_buf, 0, (k, n)).T, rows_buf[n * k:]  # (Cq stored by rows of Cqᵀ: see layout_views)
    nl = k
    for j in range(k):
        live[j] = True
    for j in range(off.shape[0]):
        if off[j]:
            live[j] = False
            nl -= 1
    if not assemble_blocks(jets, m, target, order, task_gains, lam2, rp[0], rp[1], rp[2:5], rp[5], H, g, Cq, bq,
                           off):
        return JETS_NOT_FINITE, MAX_ITER, 0, math.inf, nl, 0
    if lo.shape[0] and hi.shape[0]:
        for i in range(lo.shape[0]):
            if lo[i] > hi[i]:
                return BOX_CROSSED, MAX_ITER, 0, math.inf, nl, 0
    if not stack:
        return READY, MAX_ITER, 0, math.inf, nl, 0
    if lam.shape[0] < nl + lo.shape[0] + hi.shape[0] + C.shape[0]:
        return BAD_SHAPE, MAX_ITER, 0, math.inf, nl, 0
    K, ll = stacked_count(Cq, live, lo, hi, C), lam.shape[0]  # (K ≤ ll: checked above)
    CqA, bqA = cview(scr, 0, (n, K)), scr[n * ll:n * ll + K]
    if not stack_rows_into(Cq, bq, live, lo, hi, C, c, K, CqA, bqA):
        return BOUND_NOT_FINITE, MAX_ITER, 0, math.inf, nl, 0
    ss = 0.0  # (as solve_qp's check: NaN, inf and |E|, |f| ≳ 1e154 fail)
    for a in range(E.shape[0]):
        for i in range(E.shape[1]):
            ss += E[a, i] * E[a, i]
        ss += f[a] * f[a]
    if not math.isfinite(ss):
        return EQUALITY_NOT_FINITE, MAX_ITER, 0, math.inf, nl, 0
    if E.shape[0]:
        return _EQUALITIES, MAX_ITER, 0, math.inf, nl, K  # (solved by step_kernel, with the null space scratch)
    a = (n + 1) * ll
    status, it, kkt = dense_qp_kkt(H, g, CqA, bqA, x, lam, work, max_iter, scr[a:a + K], scr[a + ll:a + ll + K], iscr)
    return _finish(n, live, x, lam, mult, status, it, kkt, nl) + (K,)


@numba.njit(**_NO_RC)
def _finish(n, live, x, lam, mult, status, it, kkt, nl):  # noqa: ANN001, ANN202
    """The end of a stacked step: a SOLVED step scatters the live rows' multipliers lam[:nl] into ``mult`` (k,) by
    row (switched off: 0) and checks x; returns (outcome, status, iterations, KKT residual, nl)."""
    if status == SOLVED:
        j = 0
        for i in range(live.shape[0]):
            if live[i]:
                mult[i] = lam[j]
                j += 1
            else:
                mult[i] = 0.0
        ss = 0.0  # (as the controller's former float(u @ u) check: NaN, inf and |x| ≳ 1e154 fail)
        for i in range(n):
            ss += x[i] * x[i]
        if not math.isfinite(ss):
            return X_NOT_FINITE, status, it, kkt, nl
    return READY, status, it, kkt, nl
