"""The compiled half of :meth:`wbcvfi.engine.qp.JetQP.solve`: one call per control step.

:func:`step_kernel` runs, in this order and without returning to Python:

1. optionally the box of the joint limits, :func:`~wbcvfi.engine.limits.box_kernel` ((4.1) at velocity level,
   (4.6) and the velocity rows at acceleration level, intersected with the user's bounds such as (3.4) and
   clipped to |u| ≤ a_max), and the effort rows |M q̈ + n| ≤ τ_max, :func:`~wbcvfi.engine.limits.effort_kernel`;
2. the QP's data from the row jets, :func:`~wbcvfi.control.compiled.assemble` (the task cost (3.1)/(3.3), the VFI
   rows (4.1)/(4.7) and (4.6)/(4.8)), the box check lower ≤ upper;
3. the active set's rows, :func:`~wbcvfi.control.compiled.stack_rows` (live VFI rows, box, general rows);
4. the QP with its equalities eliminated and its KKT residual, :func:`~wbcvfi.control.null_space._equality_qp`.

It returns five scalars and writes every array into buffers the caller owns: a compiled function that returns
arrays costs ~1.5 µs per array to box, and every array argument ~0.12 µs to type and unbox, so the step's
buffers are packed (:func:`workspace_views`: H, g, x, the box, the active set's scratch and the effort rows in
one array; the row parameters in one (6, k) block, the limit tables in one integer and one float array). The
kernels it calls are the ones the separate calls ran, in the same order: the command is bit-identical.
"""

from __future__ import annotations

import math

import numba

from wbcvfi.control.active_set import _BLOCKS, _VECTORS, MAX_ITER, SOLVED
from wbcvfi.control.compiled import assemble, stack_rows
from wbcvfi.control.null_space import _equality_qp
from wbcvfi.engine.limits import box_kernel, effort_kernel

__all__ = ["step_kernel", "workspace_views", "workspace_size", "READY", "JETS_NOT_FINITE", "BOX_CROSSED",
           "BOUND_NOT_FINITE", "BAD_SHAPE", "EQUALITY_NOT_FINITE", "X_NOT_FINITE"]

# step_kernel's outcomes (checked in this order after BAD_SHAPE)
READY, JETS_NOT_FINITE, BOX_CROSSED, BOUND_NOT_FINITE, BAD_SHAPE, EQUALITY_NOT_FINITE, X_NOT_FINITE = 0, 1, 2, 3, 4, 5, 6
_NULL_SPACE_TOL = 1e-10  # solve_qp's default rank threshold of the equalities
_PAR = 6  # the limit tables' leading floats: position, velocity, gain, η_d, η_p, k_v


@numba.njit(cache=True, nogil=True)
def workspace_size(n, rows):  # noqa: ANN001, ANN201
    """The length of a step workspace of n variables with room for ``rows`` effort rows."""
    return n * n + 4 * n + (_BLOCKS * n + _VECTORS) * n + rows * (n + 1)


@numba.njit(cache=True, nogil=True)
def workspace_views(ws, n, rows):  # noqa: ANN001, ANN201
    """(H (n, n), g, x, lo, hi (n,), work (10 n + 12, n), C (rows, n), c (rows,)): the views of one flat step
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


@numba.njit(cache=True, nogil=True)
def _shapes_fit(jets, m, target, rp, off, ws, n, rows_buf, live, lower, upper, C, c, form_box, form_effort,
                tab_i, tab_f, q, v, order, M, nle, E, f, lam):  # noqa: ANN001, ANN202
    """Every length :func:`step_kernel` indexes without bounds checks (the caller names the wrong one)."""
    k = live.shape[0]
    if (jets.shape[1] != 3 + n or m < 0 or jets.shape[0] - m != k or target.shape[0] < m or rp.shape[0] != 6
            or rp.shape[1] != k or (off.shape[0] != 0 and off.shape[0] != k) or rows_buf.shape[0] != k * (n + 1)
            or C.shape[1] != n or c.shape[0] != C.shape[0] or E.shape[1] != n or f.shape[0] != E.shape[0]
            or tab_i.shape[0] < 2):
        return False
    ll, r = tab_i[0], tab_i[1]
    if (ll < 0 or r < 0 or tab_i.shape[0] != 2 + 2 * ll + r or ws.shape[0] < workspace_size(n, 2 * r)
            or (tab_f.shape[0] != 0 and tab_f.shape[0] != _PAR + 2 * ll + n + r)):
        return False
    if not form_box:
        if (lower.shape[0] != 0 and lower.shape[0] != n) or (upper.shape[0] != 0 and upper.shape[0] != n):
            return False
    elif (lower.shape[0] != n or upper.shape[0] != n or tab_f.shape[0] == 0 or (order == 2 and v.shape[0] != n)):
        return False
    else:
        for j in range(ll):
            if not (0 <= tab_i[2 + j] < q.shape[0] and 0 <= tab_i[2 + ll + j] < n):
                return False
    if form_effort:
        if M.shape[0] != n or M.shape[1] != n or nle.shape[0] != n:
            return False
        for a in range(r):
            if not 0 <= tab_i[2 + 2 * ll + a] < n:
                return False
    return True


@numba.njit(cache=True, nogil=True)
def step_kernel(n, jets, m, target, order, task_gains, lam2, rp, off, ws, rows_buf, live, lower, upper, C, c,
                form_box, form_effort, tab_i, tab_f, q, v, a_max, M, nle, E, f, lam, max_iter,
                stack):  # noqa: ANN001, ANN201
    """One step of :meth:`~wbcvfi.engine.qp.JetQP.solve` with n variables; returns (outcome, status, iterations,
    KKT residual, number of live rows).

    - jets (m + k, 3 + n), ``target`` (≥ m,), ``order``, ``task_gains``, ``lam2``, the row parameters ``rp``
      (6, k) = (gain1, gain2, d_safe, ḋ_safe, d̈_safe, sign) and ``off`` ((k,) or (0,)):
      :func:`~wbcvfi.control.compiled.assemble` into H, g of ``ws`` (:func:`workspace_views`) and Cq (n, k), bq
      (k,) of ``rows_buf`` ((n + 1) k: Cq then bq); ``live`` (k,) ← not off.
    - The limit tables: ``tab_i`` = (l, r, the l limited coordinates' q indices, their v indices, the r
      coordinates with an effort limit), ``tab_f`` = (position, velocity (1.0/0.0), gain, η_d, η_p, k_v, the l
      lower then upper position limits, v_max (n,), the r effort limits) or (0,).
    - The box: with ``form_box`` formed into ws's lo, hi from q, v ((n,) at order 2), |u| ≤ ``a_max`` (inf: none)
      and ``lower``/``upper`` (n,) as the user's bounds (:meth:`~wbcvfi.engine.limits.JointLimits.box`); else
      ``lower``/``upper`` ((n,) or (0,): none) as given.
    - General rows C u ≤ c: with ``form_effort`` the 2r effort rows of M (n, n), ``nle`` (n,) written into ws's
      C, c (:meth:`~wbcvfi.engine.limits.JointLimits.effort_rows`); else C, c ((0, n), (0,): none) as given.
    - With ``stack``: the rows stacked, E u = f ((0, n), (0,): none) eliminated and the QP solved into ws's x,
      ``lam`` (≥ k + 2n + the general rows); status is MAX_ITER without ``stack`` or when an outcome other than
      READY stops the step.

    Outcomes: BAD_SHAPE (before anything is read), JETS_NOT_FINITE, BOX_CROSSED, then only with ``stack``
    BOUND_NOT_FINITE (a kept bound NaN, inf or overflowing bqAᵀbqA), EQUALITY_NOT_FINITE (NaN/inf in E, f, or
    EᵀE + fᵀf overflowing) and X_NOT_FINITE (a SOLVED answer x with NaN/inf, or xᵀx overflowing: the command
    check of the caller, done here on the x the kernel has just written)."""
    k = live.shape[0]
    if not _shapes_fit(jets, m, target, rp, off, ws, n, rows_buf, live, lower, upper, C, c, form_box,
                       form_effort, tab_i, tab_f, q, v, order, M, nle, E, f, lam):
        return BAD_SHAPE, MAX_ITER, 0, math.inf, k
    ll, r = tab_i[0], tab_i[1]
    H, g, x, lo, hi, work, Ce, ce = workspace_views(ws, n, 2 * r if form_effort else 0)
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
            return _solve(n, jets, m, target, order, task_gains, lam2, rp, off, rows_buf, live, lo, hi, Ce, ce, E,
                          f, H, g, x, lam, work, max_iter, stack)
        return _solve(n, jets, m, target, order, task_gains, lam2, rp, off, rows_buf, live, lo, hi, C, c, E, f,
                      H, g, x, lam, work, max_iter, stack)
    if form_effort:
        return _solve(n, jets, m, target, order, task_gains, lam2, rp, off, rows_buf, live, lower, upper, Ce, ce,
                      E, f, H, g, x, lam, work, max_iter, stack)
    return _solve(n, jets, m, target, order, task_gains, lam2, rp, off, rows_buf, live, lower, upper, C, c, E, f,
                  H, g, x, lam, work, max_iter, stack)


@numba.njit(cache=True, nogil=True)
def _solve(n, jets, m, target, order, task_gains, lam2, rp, off, rows_buf, live, lo, hi, C, c, E, f, H, g, x, lam,
           work, max_iter, stack):  # noqa: ANN001, ANN202
    """Steps 2–4 of the module docstring for :func:`step_kernel` (the box lo, hi and rows C, c now fixed)."""
    k = live.shape[0]
    Cq, bq = rows_buf[:n * k].reshape((n, k)), rows_buf[n * k:]
    nl = k
    for j in range(k):
        live[j] = True
    for j in range(off.shape[0]):
        if off[j]:
            live[j] = False
            nl -= 1
    if not assemble(jets, m, target, order, task_gains, lam2, rp[0], rp[1], rp[2:5], rp[5], H, g, Cq, bq, off):
        return JETS_NOT_FINITE, MAX_ITER, 0, math.inf, nl
    if lo.shape[0] and hi.shape[0]:
        for i in range(lo.shape[0]):
            if lo[i] > hi[i]:
                return BOX_CROSSED, MAX_ITER, 0, math.inf, nl
    if not stack:
        return READY, MAX_ITER, 0, math.inf, nl
    if lam.shape[0] < nl + lo.shape[0] + hi.shape[0] + C.shape[0]:
        return BAD_SHAPE, MAX_ITER, 0, math.inf, nl
    CqA, bqA, finite = stack_rows(Cq, bq, live, lo, hi, C, c)
    if not finite:
        return BOUND_NOT_FINITE, MAX_ITER, 0, math.inf, nl
    ss = 0.0  # (as solve_qp's check: NaN, inf and |E|, |f| ≳ 1e154 fail)
    for a in range(E.shape[0]):
        for i in range(E.shape[1]):
            ss += E[a, i] * E[a, i]
        ss += f[a] * f[a]
    if not math.isfinite(ss):
        return EQUALITY_NOT_FINITE, MAX_ITER, 0, math.inf, nl
    status, it, kkt = _equality_qp(H, g, CqA, bqA, E, f, _NULL_SPACE_TOL, x, lam, work, max_iter)
    if status == SOLVED:
        ss = 0.0  # (as the controller's former float(u @ u) check: NaN, inf and |x| ≳ 1e154 fail)
        for i in range(n):
            ss += x[i] * x[i]
        if not math.isfinite(ss):
            return X_NOT_FINITE, status, it, kkt, nl
    return READY, status, it, kkt, nl
