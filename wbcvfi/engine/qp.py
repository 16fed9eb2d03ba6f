"""The one QP of every controller, assembled from row jets and solved in compiled code.

Every task and constraint row reaches the QP as a *jet* [d, ḋ, d̈₀, J_d] (see :mod:`wbcvfi.vfi.compiled`):
ḋ = J_d q̇ + ζ and d̈₀ = J̇_d q̇ + ζ̇ (so that d̈ = J_d q̈ + d̈₀); with q̇ = 0 (velocity control) ḋ is the
residual ζ alone. :func:`wbcvfi.control.compiled.assemble` turns them into

- the task cost (3.1) / (3.3): min ||J u + r||² + λ² ||u||², r = ζ + η e (velocity) or
  r = d̈₀ + k_d ḋ + k_p e (acceleration), as ½ uᵀHu + gᵀu with H = 2(JᵀJ + λ²I), g = 2Jᵀr;
- the VFI rows (4.1)/(4.7) and (4.6)/(4.8), A u ≤ b with A = −σ J_d (σ = +1 keeps d̃ = d − d_safe ≥ 0);

then :class:`JetQP` adds box bounds lo ≤ u ≤ hi, general rows C u ≤ c (e.g. effort limits) and equalities
E u = f (eliminated exactly: u = u_p + Z w with Z a null-space basis of E), and solves with the compiled
Goldfarb–Idnani dual active-set method (:mod:`wbcvfi.control.active_set`). Every answer's KKT conditions are
checked in compiled code; an infeasible QP, a failed check or a solver failure goes to the fallback
:class:`~wbcvfi.control.qp.QPSolver` (ProxQP with the settings of DESIGN.md, with slack relaxation if
configured, which reports every relaxed row by name). No NaN or inf leaves :meth:`JetQP.solve`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np

from wbcvfi.control.active_set import INFEASIBLE, MAX_ITER, SOLVED, QPWorkspace
from wbcvfi.control.compiled import assemble, stack_rows
from wbcvfi.control.null_space import equality_null_space, solve_qp
from wbcvfi.control.qp import QPProblem, QPSolver
from wbcvfi.errors import InfeasibleQPError, NonFiniteError, QPError, ShapeError

__all__ = ["JetQP", "RowParameters", "BACKENDS"]

BACKENDS = ("active_set", "proxqp", "quadprog")
_EMPTY = np.zeros(0)
_NO_OFF = np.zeros(0, np.bool_)  # assemble's ``off``: no row switched off
# _prepare's outcomes
_READY, _JETS_NOT_FINITE, _BOX_CROSSED, _BOUND_NOT_FINITE, _BAD_SHAPE = 0, 1, 2, 3, 4


@numba.njit(cache=True, nogil=True)
def _prepare(jets, m, target, order, task_gains, lam2, gain1, gain2, ds, sign, H, g, Cq, bq, off, lower, upper,
             C, c, stack):  # noqa: ANN001, ANN201
    """One step's QP data in one compiled call: :func:`~wbcvfi.control.compiled.assemble` (H, g, Cq, bq from the
    jets; rows ``off`` (k,) or (0,) switched off), the box check lower ≤ upper, and with ``stack`` the active set's
    rows (:func:`~wbcvfi.control.compiled.stack_rows` over the live rows, the box and C u ≤ c). Returns (outcome,
    CqA, bqA, live, number of live rows); outcome _READY, _JETS_NOT_FINITE, _BOX_CROSSED or _BOUND_NOT_FINITE
    (checked in this order; CqA, bqA are empty unless stacked), or _BAD_SHAPE before anything is read if an
    array's length does not fit (the caller then names it: :meth:`JetQP._check_shapes`)."""
    n, k = H.shape[0], Cq.shape[1]
    live = np.ones(k, np.bool_)
    if (jets.shape[1] != 3 + n or m < 0 or jets.shape[0] - m != k or target.shape[0] < m or gain1.shape[0] != k
            or gain2.shape[0] != k or ds.shape[0] != 3 or ds.shape[1] != k or sign.shape[0] != k
            or (off.shape[0] != 0 and off.shape[0] != k) or (lower.shape[0] != 0 and lower.shape[0] != n)
            or (upper.shape[0] != 0 and upper.shape[0] != n) or C.shape[1] != n or c.shape[0] != C.shape[0]):
        return _BAD_SHAPE, np.zeros((n, 0)), np.zeros(0), live, k
    nl = k
    for j in range(off.shape[0]):
        if off[j]:
            live[j] = False
            nl -= 1
    if not assemble(jets, m, target, order, task_gains, lam2, gain1, gain2, ds, sign, H, g, Cq, bq, off):
        return _JETS_NOT_FINITE, np.zeros((H.shape[0], 0)), np.zeros(0), live, nl
    if lower.shape[0] and upper.shape[0]:
        for i in range(lower.shape[0]):
            if lower[i] > upper[i]:
                return _BOX_CROSSED, np.zeros((H.shape[0], 0)), np.zeros(0), live, nl
    if not stack:
        return _READY, np.zeros((H.shape[0], 0)), np.zeros(0), live, nl
    CqA, bqA, finite = stack_rows(Cq, bq, live, lower, upper, C, c)
    return (_READY if finite else _BOUND_NOT_FINITE), CqA, bqA, live, nl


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

    @property
    def k(self) -> int:
        return int(self.sign.shape[0])

    def subset(self, keep: np.ndarray) -> RowParameters:
        """The parameters of the rows ``keep`` (bool (k,) or indices)."""
        idx = np.flatnonzero(keep) if np.asarray(keep).dtype == bool else np.asarray(keep, int)
        return RowParameters(self.gain1[idx], self.gain2[idx], self.ds[:, idx], self.sign[idx], self.safety[idx],
                             names=[self.names[i] for i in idx])


class JetQP:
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
        self.task_gains = np.array(task_gains, dtype=float)
        self.lam2 = float(damping) ** 2
        self.kkt_tol, self.max_iter = float(kkt_tol), int(max_iter)
        self.relax = relax
        if backend == "active_set":
            self.solver = QPSolver(self.n, backend="proxqp", relax=relax, fallback="quadprog" if fallback else None)
        else:
            other = "quadprog" if backend == "proxqp" else "proxqp"
            self.solver = QPSolver(self.n, backend=backend, relax=relax, fallback=other if fallback else None)
        self.H, self.g = np.zeros((self.n, self.n)), np.zeros(self.n)
        self._buffers: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._ws: dict[tuple[int, int], QPWorkspace] = {}
        self._live: dict[int, np.ndarray] = {}  # all rows live, per row count
        self._no_rows = np.zeros((0, self.n))
        self.fallback_count = 0
        self.last_backend = backend
        self.last_relaxed: dict[str, float] = {}
        self.last_kkt, self.last_iterations = 0.0, 0
        self.last_multipliers = np.zeros(0)
        self._last: tuple | None = None
        self.brake: np.ndarray | None = None  # the braking command of :meth:`_brake` (set by the controller)
        self.braking_count, self.last_braking = 0, False

    @property
    def last_multipliers(self) -> np.ndarray:
        """The VFI rows' multipliers (k,) of the last step (switched-off rows: 0), or the fallback's."""
        mult = self._multipliers
        if isinstance(mult, tuple):
            lam, live = mult
            mult = self._multipliers = np.zeros(live.shape[0])
            mult[live] = lam
        return mult

    @last_multipliers.setter
    def last_multipliers(self, value: np.ndarray) -> None:
        self._multipliers = value

    # ------------------------------------------------------------------------------ assembly
    def _rows_buffers(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        if k not in self._buffers:
            self._buffers[k] = (np.zeros((self.n, k)), np.zeros(k))
        return self._buffers[k]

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
                      off: np.ndarray | None) -> None:
        """Names the first wrong shape (raises ShapeError): the arrays :func:`_prepare` indexes without bounds
        checks, called when a dimension or :func:`_prepare`'s own length check fails."""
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

    def solve(self, jets: np.ndarray, m: int, target: np.ndarray, rows: RowParameters, *,
              lower: np.ndarray | None = None, upper: np.ndarray | None = None,
              C: np.ndarray | None = None, c: np.ndarray | None = None, c_names: list[str] | None = None,
              E: np.ndarray | None = None, f: np.ndarray | None = None, off: np.ndarray | None = None,
              solve: bool = True) -> np.ndarray | None:
        """The command u (n,) of one step: task rows ``jets[:m]`` (driven to ``target``), VFI rows
        ``jets[m:]`` with ``rows``; box ``lower ≤ u ≤ upper``; general rows ``C u ≤ c`` named ``c_names``;
        equalities ``E u = f``. Rows flagged in ``off`` are switched off (0 ≤ 1). ``solve=False`` only
        assembles (see :meth:`problem`).

        Two compiled calls on the active-set path: :func:`_prepare` (H, g, the rows, the box check and the
        active set's rows) and :func:`~wbcvfi.control.null_space.solve_qp` (the QP and its KKT check)."""
        n, k = self.n, rows.k
        Cq, bq = self._rows_buffers(k)
        stack = solve and self.backend == "active_set"
        tgt = np.ascontiguousarray(target, dtype=float)
        if (jets.ndim != 2 or tgt.ndim != 1 or rows.gain1.ndim != 1 or rows.gain2.ndim != 1 or rows.ds.ndim != 2
                or rows.sign.ndim != 1 or (off is not None and off.ndim != 1) or (lower is not None and lower.ndim != 1)
                or (upper is not None and upper.ndim != 1) or (C is not None and C.ndim != 2)
                or (c is not None and np.ndim(c) != 1)):
            self._check_shapes(jets, m, tgt, rows, lower, upper, C, c, off)
            raise ShapeError("JetQP: jets, row parameters, off, box, C or c of the wrong dimension")
        try:  # (the kernel checks every length it reads)
            out, CqA, bqA, live, nl = _prepare(
                jets, m, tgt, self.order, self.task_gains, self.lam2,
                rows.gain1, rows.gain2, rows.ds, rows.sign, self.H, self.g, Cq, bq,
                _NO_OFF if off is None else np.ascontiguousarray(off, dtype=np.bool_),
                _EMPTY if lower is None else lower, _EMPTY if upper is None else upper,
                self._no_rows if C is None else np.ascontiguousarray(C, dtype=float),
                _EMPTY if c is None else np.ascontiguousarray(c, dtype=float), stack)
        except numba.core.errors.TypingError:
            self._check_shapes(jets, m, tgt, rows, lower, upper, C, c, off)
            raise
        if out == _BAD_SHAPE:
            self._check_shapes(jets, m, tgt, rows, lower, upper, C, c, off)
            raise ShapeError("JetQP: inconsistent shapes")  # (_check_shapes names the array)
        if out == _JETS_NOT_FINITE:
            names = [f"task[{i}]" for i in range(m)] + list(rows.names)
            bad = [names[i] for i in np.flatnonzero(~np.isfinite(jets).all(axis=1))]
            raise NonFiniteError(f"JetQP: rows {bad} are NaN/inf at this state")
        if out == _BOX_CROSSED:
            bad = np.flatnonzero(lower > upper)
            raise ShapeError(f"JetQP: box bounds with lower > upper at variables {bad.tolist()}")
        self._last = (self.H, self.g, Cq, bq, rows, lower, upper, C, c, c_names or [], E, f, off)
        self.last_relaxed = {}
        if not solve:
            return None
        if not stack:
            return self._solve_problem()
        if out == _BOUND_NOT_FINITE:
            raise NonFiniteError("JetQP: a row bound is NaN or inf")
        # switched-off rows (0 ≥ −1) always hold: the active set never sees them
        status, x, ws = self._dense(self.H, self.g, CqA, bqA, E, f)
        if status == SOLVED:
            self.last_backend, self.last_braking = "active_set", False
            if nl == k:
                self.last_multipliers = ws.lam[:k].copy()
            else:  # scattered to the k rows when read
                self._multipliers = (ws.lam[:nl].copy(), live)
            return x
        if nl < k:
            rows = rows.subset(live)
        if status == INFEASIBLE:  # the rows cannot all hold: relax what may be relaxed, else brake
            return self._relaxed(CqA, bqA, E, f, rows)
        return self._fallback()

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

    def _dense(self, H: np.ndarray, g: np.ndarray, CqA: np.ndarray, bqA: np.ndarray, E: np.ndarray | None,
               f: np.ndarray | None) -> tuple[int, np.ndarray, Any]:
        """min ½uᵀHu + gᵀu s.t. CqAᵀu ≥ bqA, E u = f (null-space elimination) by the compiled active set, every
        answer KKT-checked: (status, u, workspace); a failed check is reported as MAX_ITER."""
        n, kk = H.shape[0], CqA.shape[1]
        ws = self._ws.get((n, kk))
        if ws is None:
            ws = self._ws[(n, kk)] = QPWorkspace(n, kk)
        # one compiled call: the equalities eliminated (u = u_p + Z w), the reduced QP solved, its KKT checked
        status, self.last_iterations, kkt = solve_qp(np.ascontiguousarray(H), np.ascontiguousarray(g),
                                                     np.ascontiguousarray(CqA), bqA, E, f, ws, self.max_iter)
        if status != SOLVED:
            return status, np.zeros(n), ws
        self.last_kkt = kkt
        if not self.last_kkt <= self.kkt_tol:
            return MAX_ITER, np.zeros(n), ws
        return SOLVED, ws.x.copy(), ws

    def _relaxed(self, CqA: np.ndarray, bqA: np.ndarray, E: np.ndarray | None, f: np.ndarray | None,
                 rows: RowParameters) -> np.ndarray:
        """Infeasible rows, in compiled code: first the relaxable (non-safety) rows get slacks s ≥ 0 with the
        exact L1 penalty ``relax.weight`` Σ s (+ ½ Σ s²), the task kept (only if ``relax`` is configured);
        if that is still infeasible, safety first: the task is given up (cost ||u − u_brake||²) and every VFI
        row is relaxed (safety rows weigh 1e4, the others 1e2) — the command minimises their violations within the box,
        the general rows and the equalities. The relaxed rows are named in :attr:`last_relaxed`."""
        if self.relax is not None:
            k, safety = rows.k, np.asarray(rows.safety, bool)
            idx = np.flatnonzero(~safety) if not self.relax.relax_safety else np.arange(k)
            if idx.size:
                w = np.full(idx.size, float(self.relax.weight))
                out = self._slack_solve(self.H, self.g, CqA, bqA, idx, w, E, f, rows)
                if out is not None:
                    return out
        return self._brake(CqA, bqA, E, f, rows)

    def _brake(self, CqA: np.ndarray, bqA: np.ndarray, E: np.ndarray | None, f: np.ndarray | None,
               rows: RowParameters) -> np.ndarray:
        """Safety first: the task given up, the VFI rows relaxed (see :meth:`_relaxed`).

        First only the rows that need a slack near the braking command u_b (:meth:`_braking_rows`) get one, the
        others stay hard: a slack QP of n + (a few) variables instead of n + k (with k ~ 80 rows on the humanoid,
        ~20 ms per solve). If that QP is infeasible (a hard row binds), every row gets a slack, as before."""
        n, k = self.n, rows.k
        safety = np.asarray(rows.safety, bool)
        target = np.zeros(n) if self.brake is None else np.asarray(self.brake, float)
        self.last_braking = True
        self.braking_count += 1
        every = np.arange(k)
        near = self._braking_rows(CqA, bqA, k, target, E, f)
        for idx in ([near] if near.size < k else []) + [every]:
            for scale in (1.0, 1e-2):  # a degenerate slack QP can fail the KKT check: once more, better scaled
                w = np.where(safety[idx], 1e4, 1e2) * scale
                out = self._slack_solve(2.0 * np.eye(n), -2.0 * target, CqA, bqA, idx, w, E, f, rows)
                if out is not None:
                    self.last_backend = "active_set (safety braking)"
                    return out
        return self._last_resort(target, rows, E, f)

    def _braking_rows(self, CqA: np.ndarray, bqA: np.ndarray, k: int, target: np.ndarray, E: np.ndarray | None,
                      f: np.ndarray | None) -> np.ndarray:
        """The VFI rows (of the first k columns of CqA) that are violated, or within 1 % of their bound's scale,
        at the braking command projected on the equalities and clipped to the box: those get slacks first."""
        u0 = target
        if E is not None and E.shape[0]:
            up, Z = _null_space(E, f)
            u0 = up + Z @ (Z.T @ (u0 - up))
        lower, upper = self._last[5], self._last[6]
        if lower is not None:
            u0 = np.maximum(u0, lower)
        if upper is not None:
            u0 = np.minimum(u0, upper)
        b = bqA[:k]
        gap = b - CqA[:, :k].T @ u0  # > 0: row violated at u0
        return np.flatnonzero(~(gap < -0.01 * (1.0 + np.abs(b))))

    def _last_resort(self, target: np.ndarray, rows: RowParameters, E: np.ndarray | None,
                     f: np.ndarray | None) -> np.ndarray:
        """No QP answer at all (solver failures on a degenerate problem): the braking command, projected on
        the equalities and clipped to the box, with every VFI row reported relaxed (never a silent drop)."""
        lower, upper = self._last[5], self._last[6]
        u = target.copy()
        if E is not None and E.shape[0]:
            up, Z = _null_space(E, f)
            u = up + Z @ (Z.T @ (u - up))
        if lower is not None:
            u = np.maximum(u, np.where(np.isfinite(lower), lower, -np.inf))
        if upper is not None:
            u = np.minimum(u, np.where(np.isfinite(upper), upper, np.inf))
        self.last_relaxed = {nm: float("nan") for nm in rows.names}
        self.last_backend = "braking command (no QP answer)"
        return u

    def _slack_solve(self, H: np.ndarray, g: np.ndarray, CqA: np.ndarray, bqA: np.ndarray, idx: np.ndarray,
                     w: np.ndarray, E: np.ndarray | None, f: np.ndarray | None, rows: RowParameters) -> np.ndarray | None:
        """The L1-penalty slack QP in [u; s] (slacks on the columns ``idx`` of CqA); None if still infeasible."""
        n, r = self.n, idx.size
        Hs = np.zeros((n + r, n + r))
        Hs[:n, :n], Hs[n:, n:] = H, np.eye(r)
        gs = np.concatenate([g, w])
        Cs = np.zeros((n + r, CqA.shape[1] + r))
        Cs[:n, : CqA.shape[1]] = CqA
        Cs[n + np.arange(r), idx] = 1.0  # relaxed row i: Cq_iᵀu + s_i ≥ bq_i
        Cs[n + np.arange(r), CqA.shape[1] + np.arange(r)] = 1.0  # s ≥ 0
        bs = np.concatenate([bqA, np.zeros(r)])
        Es = None if E is None else np.hstack([E, np.zeros((E.shape[0], r))])
        status, x, _ = self._dense(Hs, gs, Cs, bs, Es, f)
        if status != SOLVED:
            return None
        slack = x[n:]
        names = rows.names
        self.last_relaxed = {names[i]: float(slack[j]) for j, i in enumerate(idx)
                             if slack[j] > 1e-7 * (1.0 + abs(bqA[i]))}
        return x[:n].copy()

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


def _null_space(E: np.ndarray, f: np.ndarray, tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """u_p (least-squares solution of E u = f) and an orthonormal basis Z (n, n − rank) of ker E (one compiled
    pivoted Householder QR, :func:`~wbcvfi.control.null_space.equality_null_space`; a full SVD cost 50–100 µs)."""
    return equality_null_space(E, f, tol)
