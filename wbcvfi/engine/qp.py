"""The one QP of every controller, assembled from row jets and solved in compiled code.

Every task and constraint row reaches the QP as a *jet* [d, ḋ, d̈₀, J_d] (see :mod:`wbcvfi.vfi.compiled`):
ḋ = J_d q̇ + ζ and d̈₀ = J̇_d q̇ + ζ̇ (so that d̈ = J_d q̈ + d̈₀); with q̇ = 0 (velocity control) ḋ is the
residual ζ alone. :func:`wbcvfi.control.compiled.assemble` turns them into

- the task cost (3.1) / (3.3): min ||J u + r||² + λ² ||u||², r = ζ + η e (velocity) or
  r = d̈₀ + k_d ḋ + k_p e (acceleration), as ½ uᵀHu + gᵀu with H = 2(JᵀJ + λ²I), g = 2Jᵀr;
- the VFI rows (4.1)/(4.7) and (4.6)/(4.8), A u ≤ b with A = −σ J_d (σ = +1 keeps d̃ = d − d_safe ≥ 0);

then :class:`JetQP` adds box bounds lo ≤ u ≤ hi (given, or formed from the joint limits (4.1)/(4.6)), general
rows C u ≤ c (e.g. the effort limits, given or formed from M, n) and equalities E u = f (eliminated exactly:
u = u_p + Z w with Z a null-space basis of E), and solves with the compiled Goldfarb–Idnani dual active-set
method (:mod:`wbcvfi.control.active_set`, warm-started from the last step's active rows), all in one compiled call
per step (:func:`~wbcvfi.engine.qp_kernel.step_kernel`; a step like the last one through
:func:`~wbcvfi.engine.qp_kernel.step_table`, its fixed arrays in one address table). Every answer's KKT conditions are checked in compiled code; an
infeasible QP goes to slack relaxation and safety braking (:mod:`wbcvfi.engine.qp_relax`, every relaxed row named),
a failed check or a solver failure to the fallback :class:`~wbcvfi.control.qp.QPSolver` (ProxQP with the settings
of DESIGN.md, with slack relaxation if configured, which reports every relaxed row by name). No NaN or inf leaves
:meth:`JetQP.solve`.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

from wbcvfi.address_table import address_table
from wbcvfi.control.active_set import INFEASIBLE, MAX_ITER, SOLVED, QPWorkspace
from wbcvfi.control.compiled import stack_rows
from wbcvfi.control.qp import QPProblem, QPSolver
from wbcvfi.engine.limits import LimitTables
from wbcvfi.engine.qp_kernel import (
    BAD_SHAPE, BOUND_NOT_FINITE, BOX_CROSSED, EQUALITY_NOT_FINITE, FORM_BOX, FORM_EFFORT, JETS_NOT_FINITE, STACK,
    X_NOT_FINITE, layout_size, layout_views, step_kernel, step_kernel_lite, step_table, step_table_lite,
)
from wbcvfi.engine.qp_checks import RowParameters, ShapeChecks, uniform_blocks as _uniform, whole_jets
from wbcvfi.engine.qp_relax import InfeasibleSteps
from wbcvfi.errors import InfeasibleQPError, NonFiniteError, QPError, ShapeError

__all__ = ["JetQP", "RowParameters", "BACKENDS"]

BACKENDS = ("active_set", "proxqp", "quadprog")
_EMPTY = np.zeros(0)
_NO_OFF = np.zeros(0, np.bool_)  # no row switched off
_NO_TABLE, _NO_MATRIX = np.zeros(2, np.int64), np.zeros((0, 0))  # no limit tables (l = r = 0), no M
_REFUSED = frozenset((BAD_SHAPE, JETS_NOT_FINITE, BOX_CROSSED))  # step_kernel's outcomes that raise before any state
_MAX_BLOCKS = 8  # the kernels' row-jet blocks: a tuple of this many (empty ones last), one type for any count
_NOT_FINITE = {BOUND_NOT_FINITE: "JetQP: a row bound is NaN or inf",
               EQUALITY_NOT_FINITE: "equality rows E u = f contain NaN or inf",
               X_NOT_FINITE: "JetQP: the QP returned a non-finite command"}


def _ndim(a: Any) -> int:
    """``np.ndim(a)`` (an array's ``ndim`` read directly)."""
    return a.ndim if type(a) is np.ndarray else np.ndim(a)


class JetQP(InfeasibleSteps, ShapeChecks):
    """Velocity (``order=1``) or acceleration (``order=2``) QP from jets, solved and verified.

    ``backend``: "active_set" (compiled, KKT-checked, the default), "proxqp" or "quadprog" (through
    :class:`~wbcvfi.control.qp.QPSolver`). ``fallback``: with active_set, ProxQP answers what the active-set
    method cannot (counted in :attr:`fallback_count`); with proxqp/quadprog, the other one. ``relax``: a
    :class:`~wbcvfi.control.slack.SlackOptions` for infeasible steps (relaxed rows are named in
    :attr:`last_relaxed`). ``task_gains``: (η, 0) or (k_p, k_d); ``damping`` λ. ``warm_start``: the active set
    tries the last step's active rows first (:func:`~wbcvfi.control.active_set.dual_active_set`: the same answer up
    to rounding, fewer sweeps of the rows); False: every step starts cold (bit for bit a fresh JetQP's answer).
    """

    def __init__(self, n: int, *, order: int, task_gains: tuple[float, float], damping: float,
                 backend: str = "active_set", fallback: bool = True, relax: Any = None, kkt_tol: float = 1e-8,
                 max_iter: int = 500, warm_start: bool = True) -> None:
        if order not in (1, 2):
            raise ShapeError(f"order must be 1 (velocity) or 2 (acceleration), got {order!r}")
        if backend not in BACKENDS:
            raise ShapeError(f"unknown QP backend {backend!r}; valid choices: {', '.join(BACKENDS)}")
        if not damping >= 0:
            raise ShapeError(f"damping must be >= 0, got {damping}")
        self.n, self.order, self.backend = int(n), int(order), backend
        self._par = np.array([*np.asarray(task_gains, dtype=float), float(damping) ** 2])  # (until _layout)
        self.kkt_tol, self.max_iter, self.warm_start = float(kkt_tol), int(max_iter), bool(warm_start)
        self.relax = relax
        if backend == "active_set":
            self.solver = QPSolver(self.n, backend="proxqp", relax=relax, fallback="quadprog" if fallback else None)
        else:
            other = "quadprog" if backend == "proxqp" else "proxqp"
            self.solver = QPSolver(self.n, backend=backend, relax=relax, fallback=other if fallback else None)
        self._buffers: dict[int, tuple] = {}  # per row count: Cq, bq, live, multipliers
        self._lay_limits, self._lay_k, self._lay_c = False, 0, 0  # (False: no layout built yet)
        self._ws: dict[tuple[int, int], QPWorkspace] = {}  # the slack QPs' workspaces
        self._layout(0, None, 0)  # the step's layout (step_kernel): gains, H, g, x, the box, scratch, rows
        self._active = backend == "active_set"
        self._free = (np.full(self.n, -np.inf), np.full(self.n, np.inf))  # no user bound (read only)
        self._live: dict[int, np.ndarray] = {}  # all rows live, per row count
        self._no_rows = np.zeros((0, self.n))
        empty = np.zeros((0, 3 + self.n))  # (read only by the kernels: no rows)
        self._pads = [(empty,) * (_MAX_BLOCKS - p) for p in range(_MAX_BLOCKS + 1)]
        self.fallback_count = 0
        self.last_backend = backend
        self.last_relaxed: dict[str, float] = {}
        self.last_kkt, self.last_iterations = 0.0, 0
        self.last_multipliers = np.zeros(0)
        self._last: tuple | None = None
        self._plan: tuple | None = None  # the decisions of the last step solve_at can repeat (see there)
        self.brake = None  # the braking command of :meth:`_brake` (set by the controller)
        self.braking_count, self.last_braking = 0, False

    @property
    def brake(self) -> np.ndarray | None:
        """The braking command u_b of :meth:`_brake` (None: u_b = 0): as set, or −k q̇ formed when read after
        :meth:`brake_at` (k, q̇) (the controller's per-step call: only a braking step forms it)."""
        kv = self._brake_kv
        return self._brake_u if kv is None else -kv[0] * kv[1]

    @brake.setter
    def brake(self, value: np.ndarray | None) -> None:
        self._brake_u, self._brake_kv = value, None

    def brake_at(self, gain: float, v: np.ndarray) -> None:
        """u_b = −``gain`` [1/s] ``v`` [rad/s], formed when :attr:`brake` is read (``v`` not copied: the step's)."""
        self._brake_kv = (gain, v)

    @property
    def last_multipliers(self) -> np.ndarray:
        """The VFI rows' multipliers (k,) of the last step (switched-off rows: 0), or the fallback's."""
        return self._multipliers

    @last_multipliers.setter
    def last_multipliers(self, value: np.ndarray) -> None:
        self._multipliers = value

    # ------------------------------------------------------------------------------ assembly
    @property
    def task_gains(self) -> np.ndarray:
        """(η, 0) or (k_p, k_d) [1/s, 1/s²]: a view of the step layout (writing into it reaches the next step)."""
        return self._par[:2]

    @task_gains.setter
    def task_gains(self, value: Any) -> None:
        self._par[:2] = value

    @property
    def lam2(self) -> float:
        """λ², the damping squared (held in the step layout)."""
        return float(self._par[2])

    @lam2.setter
    def lam2(self, value: float) -> None:
        self._par[2] = value

    @property
    def max_iter(self) -> int:
        """The active set's iteration limit (held in the step layout's integers)."""
        return self._max_iter

    @max_iter.setter
    def max_iter(self, value: int) -> None:
        self._max_iter = int(value)
        ints = self.__dict__.get("_ints")
        if ints is not None:
            ints[2] = self._max_iter

    @property
    def warm_start(self) -> bool:
        """Whether the active set starts from the last step's active rows (held in the step layout's integers)."""
        return self._warm

    @warm_start.setter
    def warm_start(self, value: bool) -> None:
        self._warm = bool(value)
        ints = self.__dict__.get("_ints")
        if ints is not None:
            ints[7] = self._warm

    def _rows_buffers(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The step's VFI rows for k ≤ the layout's row capacity (reused until the next :meth:`_layout`): views Cq
        (n, k), bq (k,) and the multipliers by row (k,) of the layout, and the live mask (k,)."""
        bufs = self._buffers.get(k)
        if bufs is None:
            rows, mult = layout_views(self._wsl, self._ints, k)[11:]
            Cq = rows[:self.n * k].reshape(k, self.n).T  # (stored as Cqᵀ: see layout_views)
            bufs = self._buffers[k] = (Cq, rows[self.n * k:], np.ones(k, np.bool_), mult)
        return bufs

    def _layout(self, k: int, limits: LimitTables | None, rows: int) -> None:
        """The step layout of :func:`~wbcvfi.engine.qp_kernel.layout_views` for ≥ k VFI rows (at least the last
        capacity), the limit tables ``limits`` (None: none) and ≥ ``rows`` given general rows: built when one of
        them changes, so that a step passes it as two arrays. H, g, x, lo, hi, the effort rows and the
        multipliers become views of it; the task gains and λ² are carried over."""
        n, kk, cc = self.n, max(k, self._lay_k), max(rows, self._lay_c)
        tab_i, tab_f = (_NO_TABLE, _EMPTY) if limits is None else (limits.ints, limits.floats)
        r = 2 * int(tab_i[1])
        ints = np.concatenate([np.array([n, self.order, self._max_iter, tab_f.shape[0], r, kk + 2 * n + max(r, cc),
                                         kk, self._warm], np.int64), tab_i])
        ws = np.zeros(layout_size(ints))
        ws[ws.shape[0] - 2 * n:ws.shape[0] - n], ws[ws.shape[0] - n:] = -np.inf, np.inf  # (the free box)
        par, tf, self.H, self.g, self._x, self._lo, self._hi, _, C, c, _, _, _ = layout_views(ws, ints, 0)
        par[:] = self._par
        tf[:] = tab_f
        self._wsl, self._ints, self._par, self._effort_views = ws, ints, par, (C, c)
        self._lay_limits, self._lay_k, self._lay_c = limits, kk, cc
        self._buffers.clear()

    @property
    def last_bounds(self) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None, np.ndarray | None,
                                   list[str]]:
        """(lower, upper, C, c, c_names) of the last step: the box and general rows the QP held (with ``limits``:
        the ones :meth:`solve` formed), None where there were none."""
        if self._last is None:
            raise ShapeError("JetQP.last_bounds: no step assembled yet")
        return self._last[5], self._last[6], self._last[7], self._last[8], self._last[9]

    def problem(self) -> QPProblem:
        """The last step's QP as a :class:`QPProblem` (rows named; box, general rows and equalities included)."""
        if self._last is None:
            raise ShapeError("JetQP.problem: no step assembled yet")
        H, g, Cq, bq, rp, lower, upper, C, c, cnames, E, f, off = self._last
        rows_C = -Cq.T
        bq = bq.copy()
        if off is not None and off.any():
            rows_C[off] = 0.0  # (their columns of Cq were not written this step)
            bq[off] = -np.inf  # switched off: no bound (u = +inf)
        names = list(rp.names)
        safety = list(rp.safety)
        if C is not None and C.shape[0]:
            rows_C = np.vstack([rows_C, C])
            bq_u = np.concatenate([-bq, c])
            names += list(cnames)
            safety += [False] * C.shape[0]
        else:
            bq_u = -bq
        return QPProblem(H=H.copy(), g=g.copy(), C=rows_C if rows_C.shape[0] else None,
                         u=bq_u.copy() if rows_C.shape[0] else None, A=E, b=f,
                         lb=None if lower is None else lower.copy(), ub=None if upper is None else upper.copy(),
                         names=names or None, safety=np.array(safety, bool) if rows_C.shape[0] else None)

    def _blocks(self, jets: Any) -> tuple:
        """The kernels' ``jets`` argument: an array as the one block (jets,); a tuple of blocks (as
        :meth:`solve_at` takes them; :func:`~wbcvfi.engine.qp_checks.uniform_blocks` checked by the caller)
        followed by empty blocks up to :data:`_MAX_BLOCKS` (the blocks past the 7th concatenated into the 8th), so
        that every count of blocks calls the same compiled kernel."""
        if type(jets) is not tuple:
            return (jets,)
        p = len(jets)
        if p <= _MAX_BLOCKS:
            return jets + self._pads[p]
        return jets[:_MAX_BLOCKS - 1] + (np.concatenate(jets[_MAX_BLOCKS - 1:]),)

    # ------------------------------------------------------------------------------ solve
    def solve(self, jets: np.ndarray | tuple, m: int, target: np.ndarray, rows: RowParameters, *,
              lower: np.ndarray | None = None, upper: np.ndarray | None = None,
              C: np.ndarray | None = None, c: np.ndarray | None = None, c_names: list[str] | None = None,
              E: np.ndarray | None = None, f: np.ndarray | None = None, off: np.ndarray | None = None,
              solve: bool = True, limits: LimitTables | None = None, q: np.ndarray | None = None,
              v: np.ndarray | None = None, a_max: float | None = None, M: np.ndarray | None = None,
              nle: np.ndarray | None = None) -> np.ndarray | None:
        """The command u (n,) of one step: task rows ``jets[:m]`` (driven to ``target``), VFI rows
        ``jets[m:]`` with ``rows``; box ``lower ≤ u ≤ upper``; general rows ``C u ≤ c`` named ``c_names``;
        equalities ``E u = f``. Rows flagged in ``off`` are switched off (0 ≤ 1). ``solve=False`` only
        assembles (see :meth:`problem`). ``jets`` (m + k, 3 + n), or a tuple of its consecutive row blocks
        (k_b, 3 + n) (e.g. the task's jets and each constraint's, as the controller has them): read where they
        lie, never concatenated on the compiled path (the same answer, bit for bit).

        With ``limits`` (:meth:`JointLimits.tables <wbcvfi.engine.limits.JointLimits.tables>`) the box is formed in
        the same compiled call, as :meth:`JointLimits.box <wbcvfi.engine.limits.JointLimits.box>` (model, order, q,
        v, lower, upper, a_max) forms it ((4.1) or (4.6) and the velocity rows, within the user's bounds ``lower``,
        ``upper`` (None: none) and |u| ≤ ``a_max``); given M (n, n), ``nle`` (n,) (torque control) also the effort
        rows of :meth:`JointLimits.effort_rows <wbcvfi.engine.limits.JointLimits.effort_rows>` as the general rows
        (``C`` must then be None). :attr:`last_bounds` gives the box and rows the step held.

        One compiled call on the active-set path (:func:`~wbcvfi.engine.qp_kernel.step_kernel`: box and effort
        rows, H, g, the rows, the box check, the active set's rows, the QP and its KKT residual)."""
        return self.solve_at(jets, m, target, rows, lower, upper, C, c, c_names, E, f, off, solve, limits, q, v, a_max,
                             M, nle)

    def solve_at(self, jets: np.ndarray | tuple, m: int, target: np.ndarray, rows: RowParameters,
                 lower: np.ndarray | None, upper: np.ndarray | None, C: np.ndarray | None, c: np.ndarray | None,
                 c_names: list[str] | None, E: np.ndarray | None, f: np.ndarray | None, off: np.ndarray | None,
                 solve: bool, limits: LimitTables | None, q: np.ndarray | None, v: np.ndarray | None,
                 a_max: float | None, M: np.ndarray | None, nle: np.ndarray | None) -> np.ndarray | None:
        """:meth:`solve` with every argument given in its order (the controller's per-step call: no keywords).

        A step like the last one (the same ``rows``, ``target``, ``limits`` and ``a_max`` objects, no user box or
        general rows, E, M and ``off`` given or not as then) reuses that step's decisions (:attr:`_plan`: the
        kernel, its mode and fixed arguments); every other call takes :meth:`_solve_general`, which makes the plan."""
        pl = self._plan
        if (pl is None or rows is not pl[0] or target is not pl[1] or limits is not pl[2] or a_max is not pl[3]
                or not solve or (lower is None) is not pl[8] or (upper is None) is not pl[8] or C is not None
                or c is not None or c_names is not None or (E is None) is not pl[4] or (M is None) is not pl[5]
                or (off is None) is not pl[6] or rows.__dict__.get("_pack") is not pl[7]
                or (type(jets) is not tuple and jets.ndim != 2)
                or (lower is not None and (type(lower) is not np.ndarray or lower.ndim != 1
                                           or type(upper) is not np.ndarray or upper.ndim != 1))
                or (limits is not None and (type(q) is not np.ndarray or q.ndim != 1
                                            or (v is not None and _ndim(v) != 1)))):
            return self._solve_general(jets, m, target, rows, lower, upper, C, c, c_names, E, f, off, solve, limits,
                                       q, v, a_max, M, nle)
        (_, _, _, _, _, _, _, rp, no_box, form_box, form_effort, amax, live, Cq, bq, mult, blo, bhi, C, c, c_names,
         table, _) = pl
        qq, vv = (q, _EMPTY if v is None else v) if form_box else (_EMPTY, _EMPTY)
        MM, nn = (M, nle) if form_effort else (_NO_MATRIX, _EMPTY)
        if off is None:
            offa = _NO_OFF
        elif off.ndim == 1:
            offa = np.ascontiguousarray(off, dtype=np.bool_)
        else:
            return self._solve_general(jets, m, target, rows, lower, upper, None, None, None, E, f, off, solve, limits,
                                       q, v, a_max, M, nle)
        if no_box:
            lo, hi = self._free if form_box else (_EMPTY, _EMPTY)
        elif form_box:  # (the user's bounds; the last step's box given back as them: copied, as _solve_general does)
            lo = lower.copy() if lower is self._lo else lower
            hi = upper.copy() if upper is self._hi else upper
        else:
            blo, bhi = lo, hi = lower, upper
        bl = self._blocks(jets)
        try:  # (the kernel checks every length it reads)
            if E is None and no_box:
                out, status, it, kkt, nl = step_table_lite(bl, m, target, offa, qq, vv, amax, MM, nn, table)
            elif E is None:
                out, status, it, kkt, nl = step_table(bl, m, target, offa, lo, hi, qq, vv, amax, MM, nn,
                                                      self._no_rows, _EMPTY, table)
            elif _ndim(E) != 2:
                return self._solve_general(jets, m, target, rows, lower, upper, None, None, None, E, f, off, solve,
                                           limits, q, v, a_max, M, nle)
            else:
                out, status, it, kkt, nl = step_table(bl, m, target, offa, lo, hi, qq, vv, amax, MM, nn,
                                                      np.ascontiguousarray(E, dtype=float),
                                                      np.ascontiguousarray(f, dtype=float), table)
        except numba.core.errors.TypingError:
            if type(jets) is tuple and not _uniform(jets):  # (blocks of other types than the plan's: one array)
                return self._solve_general(whole_jets(jets), m, target, rows, lower, upper, None, None, None, E, f,
                                           off, solve, limits, q, v, a_max, M, nle)
            self._check_shapes(jets, m, target, rows, lower, upper, None, None, off, E, f, limits, q, v, M, nle)
            raise
        if out or status != SOLVED or not kkt <= self.kkt_tol:
            return self._conclude(out, status, it, kkt, nl, True, jets, m, target, rows, blo, bhi, C, c, c_names, E,
                                  f, off, limits, q, v, M, nle, Cq, bq, live, mult)
        self._last = (self.H, self.g, Cq, bq, rows, blo, bhi, C, c, c_names, E, f, off)
        self.last_relaxed = {}
        self.last_iterations, self.last_kkt = it, kkt
        self.last_backend, self.last_braking = "active_set", False
        self._multipliers = mult.copy()
        return self._x.copy()

    def _solve_general(self, jets: np.ndarray | tuple, m: int, target: np.ndarray, rows: RowParameters,
                       lower: np.ndarray | None, upper: np.ndarray | None, C: np.ndarray | None, c: np.ndarray | None,
                       c_names: list[str] | None, E: np.ndarray | None, f: np.ndarray | None, off: np.ndarray | None,
                       solve: bool, limits: LimitTables | None, q: np.ndarray | None, v: np.ndarray | None,
                       a_max: float | None, M: np.ndarray | None, nle: np.ndarray | None) -> np.ndarray | None:
        """:meth:`solve_at` with every argument checked and every decision made (the plan of the next steps made
        when this call is one :meth:`solve_at` can repeat)."""
        self._plan = None
        if type(jets) is tuple and not _uniform(jets):  # (not one tuple type of blocks: one array)
            jets = whole_jets(jets)
        rp = rows.__dict__.get("_pack")
        if rp is None:
            rp = rows.packed()
        tgt = np.ascontiguousarray(target, dtype=float)
        if (rp is None or (type(jets) is not tuple and jets.ndim != 2) or tgt.ndim != 1
                or (off is not None and off.ndim != 1)
                or (lower is not None and lower.ndim != 1) or (upper is not None and upper.ndim != 1)
                or (C is not None and C.ndim != 2) or (c is not None and _ndim(c) != 1)
                or (E is not None and _ndim(E) != 2)
                or (limits is not None and (q is None or _ndim(q) != 1 or (v is not None and _ndim(v) != 1)))):
            self._check_shapes(jets, m, tgt, rows, lower, upper, C, c, off, E, f, limits, q, v, M, nle)
            raise ShapeError("JetQP: jets, row parameters, off, box, C, c, E or q, v of the wrong dimension")
        k = rp.shape[1]
        cr = 0 if C is None else C.shape[0]
        if limits is not self._lay_limits or k > self._lay_k or cr > self._lay_c:
            self._layout(k, limits, cr)  # (before any view of the layout is taken)
        bufs = self._buffers.get(k)
        Cq, bq, live, mult = self._rows_buffers(k) if bufs is None else bufs
        stack = solve and self._active
        plain = stack and (lower is None) == (upper is None) and C is None and c is None and c_names is None and (
            tgt is target) and (limits is None or type(q) is np.ndarray)  # (a call the plan can repeat)
        no_box = lower is None
        mode = STACK if stack else 0
        lite = lower is None and upper is None and C is None and c is None and E is None  # (step_kernel_lite)
        qq, vv, MM, nn = _EMPTY, _EMPTY, _NO_MATRIX, _EMPTY
        blo, bhi = lower, upper  # the box the step holds (None: none)
        form_effort = False
        if limits is not None:
            if limits.forms_box or a_max is not None:  # JointLimits.box: formed into the workspace's lo, hi
                qq, vv, mode = q, _EMPTY if v is None else v, mode | FORM_BOX
                lower = self._free[0] if lower is None else (lower.copy() if lower is self._lo else lower)
                upper = self._free[1] if upper is None else (upper.copy() if upper is self._hi else upper)
                blo, bhi = self._lo, self._hi  # (the last step's box given back as the user's bounds: copied)
            elif (lower is None) != (upper is None):  # (as Controller.box: the missing side unbounded)
                blo = lower = np.full(self.n, -np.inf) if lower is None else lower
                bhi = upper = np.full(self.n, np.inf) if upper is None else upper
            if M is not None and limits.eidx.shape[0]:  # JointLimits.effort_rows: formed into the workspace's C, c
                if C is not None:
                    self._check_shapes(jets, m, tgt, rows, lower, upper, C, c, off, E, f, limits, q, v, M, nle)
                MM, nn, form_effort, c_names = M, nle, True, limits.effort_names
                mode |= FORM_EFFORT
                C, c = self._effort_views
        offa = _NO_OFF if off is None else np.ascontiguousarray(off, dtype=np.bool_)
        amax = math.inf if a_max is None else float(a_max)
        lo_arg, hi_arg = _EMPTY if lower is None else lower, _EMPTY if upper is None else upper
        bl = self._blocks(jets)
        try:  # (the kernel checks every length it reads)
            if lite:
                out, status, it, kkt, nl = step_kernel_lite(bl, m, tgt, rp, offa, live, qq, vv, amax, MM, nn,
                                                            self._wsl, self._ints, mode)
            else:
                out, status, it, kkt, nl = step_kernel(
                    bl, m, tgt, rp, offa, live, lo_arg, hi_arg,
                    self._no_rows if C is None or form_effort else np.ascontiguousarray(C, dtype=float),
                    _EMPTY if c is None or form_effort else np.ascontiguousarray(c, dtype=float), qq, vv, amax, MM, nn,
                    self._no_rows if E is None else np.ascontiguousarray(E, dtype=float),
                    _EMPTY if E is None else np.ascontiguousarray(f, dtype=float), self._wsl, self._ints, mode)
        except numba.core.errors.TypingError:
            self._check_shapes(jets, m, tgt, rows, lower, upper, C, c, off, E, f, limits, q, v, M, nle)
            raise
        if plain and rp.flags.c_contiguous:  # (the address table's arrays: kept alive by the plan and the layout)
            tlo, thi = (lo_arg, hi_arg) if no_box else (_EMPTY, _EMPTY)  # (the bounds of step_table_lite)
            table = address_table((self._wsl, self._ints, live, rp, tlo, thi),
                                  (self._wsl.shape[0], self._ints.shape[0], k, tlo.shape[0], thi.shape[0], mode))
            self._plan = (rows, target, limits, a_max, E is None, M is None, off is None, rp, no_box,
                          (mode & FORM_BOX) != 0, form_effort, amax, live, Cq, bq, mult, blo, bhi, C, c, c_names or [],
                          table, (tlo, thi))
        return self._conclude(out, status, it, kkt, nl, solve, jets, m, tgt, rows, blo, bhi, C, c, c_names or [], E,
                              f, off, limits, q, v, M, nle, Cq, bq, live, mult)

    def _conclude(self, out: int, status: int, it: int, kkt: float, nl: int, solve: bool, jets: np.ndarray, m: int,
                  target: np.ndarray, rows: RowParameters, blo: Any, bhi: Any, C: Any, c: Any, c_names: list[str],
                  E: Any, f: Any, off: Any, limits: LimitTables | None, q: Any, v: Any, M: Any, nle: Any,
                  Cq: np.ndarray, bq: np.ndarray, live: np.ndarray, mult: np.ndarray) -> np.ndarray | None:
        """What a step does after its kernel call: the refused step's error, the last step's record, the command
        (the KKT-checked answer, the relaxation or braking of an infeasible step, the fallback)."""
        if out and out in _REFUSED:
            self._refuse(out, jets, m, target, rows, blo, bhi, C, c, off, E, f, limits, q, v, M, nle)
        self._last = (self.H, self.g, Cq, bq, rows, blo, bhi, C, c, c_names, E, f, off)
        self.last_relaxed = {}
        if not solve:
            return None
        if not (solve and self._active):
            return self._solve_problem()
        if out:  # (the outcomes of a stacked step: BOUND_NOT_FINITE, EQUALITY_NOT_FINITE, X_NOT_FINITE)
            raise NonFiniteError(_NOT_FINITE[out])
        self.last_iterations = it
        if status == SOLVED:
            self.last_kkt = kkt
            if kkt <= self.kkt_tol:
                self.last_backend, self.last_braking = "active_set", False
                # switched-off rows (0 ≥ −1) always hold: the active set never saw them (0 in mult, step_kernel)
                self._multipliers = mult.copy()
                return self._x.copy()
            status = MAX_ITER  # a failed KKT check
        if nl < live.shape[0]:
            rows = rows.subset(live)
        if status == INFEASIBLE:  # the rows cannot all hold: relax what may be relaxed, else brake
            CqA, bqA = self._active_rows(Cq, bq, blo, bhi, C, c, live)
            x = self._relaxed(CqA, bqA, E, f, rows)
        else:
            x = self._fallback()
        if not math.isfinite(x.dot(x)):  # (the solved path's x is checked in step_kernel: X_NOT_FINITE)
            raise NonFiniteError(_NOT_FINITE[X_NOT_FINITE])
        return x

    def warm_braking(self) -> None:
        """Run the braking path (:meth:`_brake`) once on the last solved problem and discard its answer: the first
        braking step of a process otherwise loads that path's kernels (its slack QP's sizes, the equalities' null
        space) and took 15–20 ms on the humanoid. The counters and ``last_*`` results are left as they were."""
        if self._last is None or self.backend != "active_set":
            return
        keep = ("braking_count", "last_braking", "last_relaxed", "last_backend", "last_iterations", "last_kkt")
        saved = {a: getattr(self, a) for a in keep}
        H, g, Cq, bq, rows, lower, upper, C, c, _, E, f, off = self._last
        live = None if off is None or not off.any() else ~off
        try:
            CqA, bqA = self._active_rows(Cq, bq, lower, upper, C, c, live)
            self._brake(CqA, bqA, E, f, rows if live is None else rows.subset(live))
        finally:
            for a, value in saved.items():
                setattr(self, a, value)

    def _all_live(self, k: int) -> np.ndarray:
        live = self._live.get(k)
        if live is None:
            live = self._live[k] = np.ones(k, np.bool_)
        return live

    def _active_rows(self, Cq: np.ndarray, bq: np.ndarray, lower: np.ndarray | None, upper: np.ndarray | None,
                     C: np.ndarray | None, c: np.ndarray | None,
                     live: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Every inequality as the active set's rows CqAᵀu ≥ bqA: the VFI rows (those ``live``, default all),
        the box (finite sides), the general rows (one compiled call, :func:`~wbcvfi.control.compiled.stack_rows`),
        of the last :meth:`solve`'s problem (its shapes checked there)."""
        CqA, bqA, finite = stack_rows(Cq, bq, self._all_live(Cq.shape[1]) if live is None else live,
                                      _EMPTY if lower is None else lower, _EMPTY if upper is None else upper,
                                      self._no_rows if C is None else np.ascontiguousarray(C, dtype=float),
                                      _EMPTY if c is None else np.ascontiguousarray(c, dtype=float))
        if not finite:
            raise NonFiniteError("JetQP: a row bound is NaN or inf")
        return CqA, bqA

    def _solve_problem(self) -> np.ndarray:
        self.last_braking = False
        try:
            res = self.solver.solve(self.problem())
        except QPError as exc:  # infeasible even after relaxing the relaxable rows, or the fallback ran out of
            # iterations (MAX_ITER_REACHED on an infeasible QP the active set did not flag): brake (as in _relaxed);
            # other failures (e.g. quadprog refusing a singular H) are configuration errors and raise
            if not (isinstance(exc, InfeasibleQPError) or exc.status == "MAX_ITER_REACHED"):
                raise
            H, g, Cq, bq, rows, lower, upper, C, c, _, E, f, off = self._last
            live = None if off is None or not off.any() else ~off  # (switched-off rows: unwritten columns of Cq)
            CqA, bqA = self._active_rows(Cq, bq, lower, upper, C, c, live)
            return self._brake(CqA, bqA, E, f, rows if live is None else rows.subset(live))
        self.last_relaxed = dict(res.relaxed or {})
        self.last_backend = res.backend
        self.last_iterations = res.iterations
        self.last_multipliers = res.z
        if not math.isfinite(float(res.x @ res.x)):
            raise NonFiniteError("JetQP: the QP returned a non-finite command")
        return res.x

    def _fallback(self) -> np.ndarray:
        self.fallback_count += 1
        x = self._solve_problem()
        self.last_backend = f"{self.last_backend} (fallback after active_set)"
        return x
