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
method (:mod:`wbcvfi.control.active_set`), all in one compiled call per step
(:func:`~wbcvfi.engine.qp_kernel.step_kernel`). Every answer's KKT conditions are checked in compiled code; an
infeasible QP goes to slack relaxation and safety braking (:mod:`wbcvfi.engine.qp_relax`, every relaxed row named),
a failed check or a solver failure to the fallback :class:`~wbcvfi.control.qp.QPSolver` (ProxQP with the settings
of DESIGN.md, with slack relaxation if configured, which reports every relaxed row by name). No NaN or inf leaves
:meth:`JetQP.solve`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np

from wbcvfi.control.active_set import INFEASIBLE, MAX_ITER, SOLVED, QPWorkspace
from wbcvfi.control.compiled import stack_rows
from wbcvfi.control.qp import QPProblem, QPSolver
from wbcvfi.engine.limits import LimitTables
from wbcvfi.engine.qp_kernel import (
    BAD_SHAPE, BOUND_NOT_FINITE, BOX_CROSSED, EQUALITY_NOT_FINITE, FORM_BOX, FORM_EFFORT, JETS_NOT_FINITE, STACK,
    X_NOT_FINITE, layout_size, layout_views, step_kernel, step_kernel_lite,
)
from wbcvfi.engine.qp_relax import InfeasibleSteps
from wbcvfi.errors import InfeasibleQPError, NonFiniteError, QPError, ShapeError

__all__ = ["JetQP", "RowParameters", "BACKENDS"]

BACKENDS = ("active_set", "proxqp", "quadprog")
_EMPTY = np.zeros(0)
_NO_OFF = np.zeros(0, np.bool_)  # no row switched off
_NO_TABLE, _NO_MATRIX = np.zeros(2, np.int64), np.zeros((0, 0))  # no limit tables (l = r = 0), no M
_REFUSED = frozenset((BAD_SHAPE, JETS_NOT_FINITE, BOX_CROSSED))  # step_kernel's outcomes that raise before any state
_NOT_FINITE = {BOUND_NOT_FINITE: "JetQP: a row bound is NaN or inf",
               EQUALITY_NOT_FINITE: "equality rows E u = f contain NaN or inf",
               X_NOT_FINITE: "JetQP: the QP returned a non-finite command"}


def _ndim(a: Any) -> int:
    """``np.ndim(a)`` (an array's ``ndim`` read directly)."""
    return a.ndim if type(a) is np.ndarray else np.ndim(a)


@dataclass
class RowParameters:
    """Per-row data of the VFI rows of one step (k rows): gains, safe distance and its rates (3, k),
    sides σ (k,), safety flags and names."""

    gain1: np.ndarray  # η (first order) or η_d (second order) [1/s]
    gain2: np.ndarray  # η_p [1/s²] (second order; unused at first order)
    ds: np.ndarray  # (3, k): d_safe, ḋ_safe, d̈_safe in the rows' units
    sign: np.ndarray  # +1 outside (d̃ ≥ 0), −1 inside
    safety: np.ndarray  # bool: collision rows, never relaxed silently
    names: list[str] = field(default_factory=list)

    def __setattr__(self, name: str, value: object) -> None:
        object.__setattr__(self, name, value)
        self.__dict__.pop("_pack", None)  # (a replaced array: packed again at the next solve)

    @property
    def k(self) -> int:
        return int(self.sign.shape[0])

    def packed(self) -> np.ndarray | None:
        """The (6, k) block (gain1, gain2, ds, sign) the step kernel reads, or None if the shapes do not fit (k,)
        and (3, k). Built once: gain1, gain2, ds and sign become views of it, so that writing into them in place
        still reaches the QP (replacing one of them packs again)."""
        pack = self.__dict__.get("_pack")
        if pack is not None:
            return pack
        k = self.sign.shape[0] if np.ndim(self.sign) == 1 else -1
        if k < 0 or any(np.shape(a) != (k,) for a in (self.gain1, self.gain2)) or np.shape(self.ds) != (3, k):
            return None
        pack = np.empty((6, k))
        pack[0], pack[1], pack[2:5], pack[5] = self.gain1, self.gain2, self.ds, self.sign
        d = self.__dict__
        d["gain1"], d["gain2"], d["ds"], d["sign"], d["_pack"] = pack[0], pack[1], pack[2:5], pack[5], pack
        return pack

    def subset(self, keep: np.ndarray) -> RowParameters:
        """The parameters of the rows ``keep`` (bool (k,) or indices)."""
        idx = np.flatnonzero(keep) if np.asarray(keep).dtype == bool else np.asarray(keep, int)
        return RowParameters(self.gain1[idx], self.gain2[idx], self.ds[:, idx], self.sign[idx], self.safety[idx],
                             names=[self.names[i] for i in idx])


class JetQP(InfeasibleSteps):
    """Velocity (``order=1``) or acceleration (``order=2``) QP from jets, solved and verified.

    ``backend``: "active_set" (compiled, KKT-checked, the default), "proxqp" or "quadprog" (through
    :class:`~wbcvfi.control.qp.QPSolver`). ``fallback``: with active_set, ProxQP answers what the active-set
    method cannot (counted in :attr:`fallback_count`); with proxqp/quadprog, the other one. ``relax``: a
    :class:`~wbcvfi.control.slack.SlackOptions` for infeasible steps (relaxed rows are named in
    :attr:`last_relaxed`). ``task_gains``: (η, 0) or (k_p, k_d); ``damping`` λ.
    """

    def __init__(self, n: int, *, order: int, task_gains: tuple[float, float], damping: float,
                 backend: str = "active_set", fallback: bool = True, relax: Any = None, kkt_tol: float = 1e-8,
                 max_iter: int = 500) -> None:
        if order not in (1, 2):
            raise ShapeError(f"order must be 1 (velocity) or 2 (acceleration), got {order!r}")
        if backend not in BACKENDS:
            raise ShapeError(f"unknown QP backend {backend!r}; valid choices: {', '.join(BACKENDS)}")
        if not damping >= 0:
            raise ShapeError(f"damping must be >= 0, got {damping}")
        self.n, self.order, self.backend = int(n), int(order), backend
        self._par = np.array([*np.asarray(task_gains, dtype=float), float(damping) ** 2])  # (until _layout)
        self.kkt_tol, self.max_iter = float(kkt_tol), int(max_iter)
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
        self.fallback_count = 0
        self.last_backend = backend
        self.last_relaxed: dict[str, float] = {}
        self.last_kkt, self.last_iterations = 0.0, 0
        self.last_multipliers = np.zeros(0)
        self._last: tuple | None = None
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

    def _rows_buffers(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The step's VFI rows for k ≤ the layout's row capacity (reused until the next :meth:`_layout`): views Cq
        (n, k), bq (k,) and the multipliers by row (k,) of the layout, and the live mask (k,)."""
        bufs = self._buffers.get(k)
        if bufs is None:
            rows, mult = layout_views(self._wsl, self._ints, k)[11:]
            bufs = self._buffers[k] = (rows[:self.n * k].reshape(self.n, k), rows[self.n * k:], np.ones(k, np.bool_),
                                       mult)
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
                                         kk], np.int64), tab_i])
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

    # ------------------------------------------------------------------------------ solve
    def _check_shapes(self, jets: np.ndarray, m: int, target: np.ndarray, rows: RowParameters,
                      lower: np.ndarray | None, upper: np.ndarray | None, C: np.ndarray | None, c: Any,
                      off: np.ndarray | None, E: Any = None, f: Any = None, limits: LimitTables | None = None,
                      q: Any = None, v: Any = None, M: Any = None, nle: Any = None) -> None:
        """Names the first wrong shape (raises ShapeError): the arrays :func:`~wbcvfi.engine.qp_kernel.step_kernel`
        indexes without bounds checks, called when a dimension or the kernel's own length check fails."""
        n, k = self.n, jets.shape[0] - m
        if k != rows.k:
            raise ShapeError(f"JetQP: {k} row jets but {rows.k} row parameters")
        if jets.ndim != 2 or jets.shape[1] != 3 + n or not 0 <= m <= jets.shape[0]:
            raise ShapeError(f"JetQP: jets must be (m + k, {3 + n}) with 0 <= m, got {jets.shape}, m = {m}")
        if target.ndim != 1 or target.shape[0] < m:
            raise ShapeError(f"JetQP: the task target must be ({m},), got {target.shape}")
        if (rows.gain1.shape != (k,) or rows.gain2.shape != (k,) or rows.ds.shape != (3, k)
                or rows.sign.shape != (k,)):
            raise ShapeError(f"JetQP: row parameters must be (k,) and ds (3, k) with k = {k}")
        if off is not None and off.shape != (k,):
            raise ShapeError(f"JetQP: off must have shape ({k},), got {off.shape}")
        for name, bnd in (("lower", lower), ("upper", upper)):
            if bnd is not None and bnd.shape != (n,):
                raise ShapeError(f"JetQP: {name} must have shape ({n},), got {bnd.shape}")
        if C is not None and (C.ndim != 2 or C.shape[1] != n or c is None or np.shape(c) != (C.shape[0],)):
            raise ShapeError(f"JetQP: general rows C must be (r, {n}) with c (r,), got {C.shape}, {np.shape(c)}")
        if E is not None and (np.ndim(E) != 2 or np.shape(E)[1] != n or f is None
                              or np.shape(f) != (np.shape(E)[0],)):
            raise ShapeError(f"JetQP: equalities E must be (p, {n}) with f (p,), got {np.shape(E)}, {np.shape(f)}")
        if limits is None:
            return
        if limits.vmax.shape != (n,):
            raise ShapeError(f"JetQP: the limit tables are of a model with {limits.vmax.shape[0]} velocities, not {n}")
        if q is None or np.ndim(q) != 1 or (limits.idx.shape[1] and np.shape(q)[0] <= limits.idx[0].max()):
            raise ShapeError(f"JetQP: q must be the limits' model's configuration, got shape {np.shape(q)}")
        if self.order == 2 and (v is None or np.shape(v) != (n,)):
            raise ShapeError(f"JetQP: v must have shape ({n},) at acceleration level, got {np.shape(v)}")
        if M is not None and limits.eidx.shape[0]:
            if np.shape(M) != (n, n) or nle is None or np.shape(nle) != (n,):
                raise ShapeError(f"JetQP: M must be ({n}, {n}) and nle ({n},), got {np.shape(M)}, {np.shape(nle)}")
            if C is not None:
                raise ShapeError("JetQP: general rows C given and effort rows to form from M, nle: give one of them")

    def solve(self, jets: np.ndarray, m: int, target: np.ndarray, rows: RowParameters, *,
              lower: np.ndarray | None = None, upper: np.ndarray | None = None,
              C: np.ndarray | None = None, c: np.ndarray | None = None, c_names: list[str] | None = None,
              E: np.ndarray | None = None, f: np.ndarray | None = None, off: np.ndarray | None = None,
              solve: bool = True, limits: LimitTables | None = None, q: np.ndarray | None = None,
              v: np.ndarray | None = None, a_max: float | None = None, M: np.ndarray | None = None,
              nle: np.ndarray | None = None) -> np.ndarray | None:
        """The command u (n,) of one step: task rows ``jets[:m]`` (driven to ``target``), VFI rows
        ``jets[m:]`` with ``rows``; box ``lower ≤ u ≤ upper``; general rows ``C u ≤ c`` named ``c_names``;
        equalities ``E u = f``. Rows flagged in ``off`` are switched off (0 ≤ 1). ``solve=False`` only
        assembles (see :meth:`problem`).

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

    def solve_at(self, jets: np.ndarray, m: int, target: np.ndarray, rows: RowParameters, lower: np.ndarray | None,
                 upper: np.ndarray | None, C: np.ndarray | None, c: np.ndarray | None, c_names: list[str] | None,
                 E: np.ndarray | None, f: np.ndarray | None, off: np.ndarray | None, solve: bool,
                 limits: LimitTables | None, q: np.ndarray | None, v: np.ndarray | None, a_max: float | None,
                 M: np.ndarray | None, nle: np.ndarray | None) -> np.ndarray | None:
        """:meth:`solve` with every argument given in its order (the controller's per-step call: no keywords)."""
        rp = rows.__dict__.get("_pack")
        if rp is None:
            rp = rows.packed()
        tgt = np.ascontiguousarray(target, dtype=float)
        if (rp is None or jets.ndim != 2 or tgt.ndim != 1 or (off is not None and off.ndim != 1)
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
        try:  # (the kernel checks every length it reads)
            if lite:
                out, status, it, kkt, nl = step_kernel_lite(jets, m, tgt, rp, offa, live, qq, vv, amax, MM, nn,
                                                            self._wsl, self._ints, mode)
            else:
                out, status, it, kkt, nl = step_kernel(
                    jets, m, tgt, rp, offa, live, _EMPTY if lower is None else lower,
                    _EMPTY if upper is None else upper,
                    self._no_rows if C is None or form_effort else np.ascontiguousarray(C, dtype=float),
                    _EMPTY if c is None or form_effort else np.ascontiguousarray(c, dtype=float), qq, vv, amax, MM, nn,
                    self._no_rows if E is None else np.ascontiguousarray(E, dtype=float),
                    _EMPTY if E is None else np.ascontiguousarray(f, dtype=float), self._wsl, self._ints, mode)
        except numba.core.errors.TypingError:
            self._check_shapes(jets, m, tgt, rows, lower, upper, C, c, off, E, f, limits, q, v, M, nle)
            raise
        if out and out in _REFUSED:
            self._refuse(out, jets, m, tgt, rows, blo, bhi, C, c, off, E, f, limits, q, v, M, nle)
        self._last = (self.H, self.g, Cq, bq, rows, blo, bhi, C, c, c_names or [], E, f, off)
        self.last_relaxed = {}
        if not solve:
            return None
        if not stack:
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
        if nl < k:
            rows = rows.subset(live)
        if status == INFEASIBLE:  # the rows cannot all hold: relax what may be relaxed, else brake
            CqA, bqA = self._active_rows(Cq, bq, blo, bhi, C, c, live)
            x = self._relaxed(CqA, bqA, E, f, rows)
        else:
            x = self._fallback()
        if not math.isfinite(x.dot(x)):  # (the solved path's x is checked in step_kernel: X_NOT_FINITE)
            raise NonFiniteError(_NOT_FINITE[X_NOT_FINITE])
        return x

    def _refuse(self, out: int, jets: np.ndarray, m: int, target: np.ndarray, rows: RowParameters,
                lower: np.ndarray | None, upper: np.ndarray | None, C: Any, c: Any, off: Any, E: Any, f: Any,
                limits: LimitTables | None, q: Any, v: Any, M: Any, nle: Any) -> None:
        """Raises the error of a step the kernel refused: the wrong shape named, the NaN/inf rows named, the
        crossed box's variables."""
        if out == BAD_SHAPE:
            self._check_shapes(jets, m, target, rows, lower, upper, None if limits is not None and M is not None
                               and limits.eidx.shape[0] else C, c, off, E, f, limits, q, v, M, nle)
            raise ShapeError("JetQP: inconsistent shapes")  # (_check_shapes names the array)
        if out == JETS_NOT_FINITE:
            names = [f"task[{i}]" for i in range(m)] + list(rows.names)
            bad = [names[i] for i in np.flatnonzero(~np.isfinite(jets).all(axis=1))]
            raise NonFiniteError(f"JetQP: rows {bad} are NaN/inf at this state")
        assert out == BOX_CROSSED, out
        bad = np.flatnonzero(lower > upper)
        raise ShapeError(f"JetQP: box bounds with lower > upper at variables {bad.tolist()}")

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
