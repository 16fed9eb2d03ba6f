"""A compiled control step: rows of a :class:`~wbcvfi.vfi.compiled.RowProgram` -> QP -> verified command.

The hot path of the velocity QP (3.1) and the acceleration QP (3.3) for a fixed scene, with the same
formulation as :class:`~wbcvfi.control.VelocityController` / :class:`~wbcvfi.control.AccelerationController`
on :func:`~wbcvfi.vfi.first_order_rows` / :func:`~wbcvfi.vfi.second_order_rows` rows:

- the first ``task_rows`` rows of the program are the task e = d − target, J = J_d, and
  velocity:      min ||J q̇ + ζ + η e||² + λ² ||q̇||²
  acceleration:  min ||J q̈ + (J̇ q̇ + ζ̇) + k_d ė + k_p e||² + λ² ||q̈||²,  ė = J q̇ + ζ
  as ½ uᵀHu + gᵀu with H = 2(JᵀJ + λ²I), g = 2Jᵀr;
- the other rows are VFIs, A u ≤ b with A = −σ J and, for d̃ = d − d_safe,
  first order (4.1)/(4.7):   b = σ (η d̃ + ζ − ḋ_safe)
  second order (4.6)/(4.8):  b = σ (η_d (ḋ − ḋ_safe) + (d̈₀ − d̈_safe) + η_p d̃),  ḋ = J q̇ + ζ, d̈₀ = J̇ q̇ + ζ̇
  (σ = +1 keeps d̃ ≥ 0, −1 keeps d̃ ≤ 0);
- assembled in compiled code, solved by the compiled dual active-set method of :mod:`wbcvfi.control.active_set`
  (Goldfarb–Idnani, as quadprog; or quadprog itself with ``solver="quadprog"``) and *verified*:
  every answer's KKT conditions (stationarity, primal and dual feasibility, complementarity) are checked
  in compiled code before the command leaves; an answer that fails the check, an infeasible QP or a
  solver error goes to the ``fallback`` :class:`~wbcvfi.control.qp.QPSolver` (ProxQP by default, with
  its slack relaxation if configured) on the same :class:`~wbcvfi.control.qp.QPProblem`, and is counted.

No NaN or inf leaves :meth:`CompiledController.step` (NonFiniteError names the rows instead).
:meth:`CompiledController.build` returns the step's QPProblem for inspection.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
import quadprog

from wbcvfi.address_table import JIT_NO_REFCOUNT
from wbcvfi.control.active_set import SOLVED, QPWorkspace, row_activities, solve_dense_qp
from wbcvfi.control.qp import QPProblem, QPSolver
from wbcvfi.errors import NonFiniteError, ShapeError
from wbcvfi.vfi.compiled import RowProgram
from wbcvfi.vfi.rows import SIDES, SafeDistance

__all__ = ["CompiledController", "CompiledTorqueController"]

_JIT = {"cache": True, "nogil": True}
_JIT_NO_RC = JIT_NO_REFCOUNT  # kernels that allocate nothing: no reference counting (wbcvfi.address_table)
_NO_OFF = np.zeros(0, np.bool_)  # assemble's ``off``: no row switched off


@numba.njit(**_JIT)
def assemble(jets, m, target, order, task_gains, lam2, gain1, gain2, ds, sign, H, g, Cq, bq, off):  # noqa: ANN001, ANN201
    """H, g and quadprog's rows Cqᵀ u ≥ bq from row jets (k_all, 3 + n); returns False on NaN/inf.

    ``off`` (k,) bool, or (0,) for none: rows switched off this step get bq = −1 and their column of Cq is not
    written (the active set never sees them; :meth:`wbcvfi.engine.qp.JetQP.problem` zeroes it), nor checked.
    (:func:`assemble_blocks` of the one block ``jets``.)"""
    return assemble_blocks((jets,), m, target, order, task_gains, lam2, gain1, gain2, ds, sign, H, g, Cq, bq, off)


@numba.njit(**_JIT_NO_RC)
def assemble_blocks(blocks, m, target, order, task_gains, lam2, gain1, gain2, ds, sign, H, g, Cq, bq,
                    off):  # noqa: ANN001, ANN201
    """:func:`assemble` of the row jets given as consecutive blocks (a tuple of (k_b, 3 + n) arrays: the rows of
    their concatenation, in order; e.g. the task's jets and each constraint's, as their producers wrote them), read
    where they lie: no concatenated copy. Each row is read once (its NaN/inf check, then its terms), in the
    concatenation's order with the same operations, so H, g, Cq, bq are those of :func:`assemble` on the
    concatenation, bit for bit (the check only sets the flag: every row is still assembled)."""
    n = H.shape[0]
    some_off = off.shape[0] > 0
    ok = True
    for i in range(n):
        g[i] = 0.0
        for j in range(n):
            H[i, j] = 0.0
        H[i, i] = 2.0 * lam2
    c = 0  # the row's index in the concatenation
    for b in blocks:
        for r in range(b.shape[0]):
            row = b[r]
            if not (some_off and c >= m and off[c - m]):  # (a row is checked, then used, in one visit)
                for j in range(b.shape[1]):
                    if not math.isfinite(row[j]):
                        ok = False
            if c < m:  # a task row t = c
                e = row[0] - target[c]
                if order == 1:
                    res = row[1] + task_gains[0] * e
                else:
                    res = row[2] + task_gains[1] * row[1] + task_gains[0] * e
                for i in range(n):
                    Ji = row[3 + i]
                    g[i] += 2.0 * Ji * res
                    for j in range(n):
                        H[i, j] += 2.0 * Ji * row[3 + j]
            else:  # VFI row v = c − m
                v = c - m
                if some_off and off[v]:
                    bq[v] = -1.0  # 0 ≥ −1: always holds
                else:
                    dt = row[0] - ds[0, v]
                    if order == 1:
                        beta = gain1[v] * dt + row[1] - ds[1, v]
                    else:
                        beta = gain1[v] * (row[1] - ds[1, v]) + (row[2] - ds[2, v]) + gain2[v] * dt
                    s = sign[v]
                    for i in range(n):
                        Cq[i, v] = s * row[3 + i]  # -A^T with A = -s J
                    bq[v] = -s * beta
            c += 1
    return ok


@numba.njit(**_JIT)
def kkt_residual(H, g, Cq, bq, x, lam):  # noqa: ANN001, ANN201
    """Largest violation of the KKT conditions of min ½xᵀHx + gᵀx s.t. Cqᵀx ≥ bq with multipliers lam,
    each scaled by (1 + the size of its terms): stationarity Hx + g − Cq lam, primal Cqᵀx − bq ≥ 0,
    dual lam ≥ 0 and complementarity lam_i (Cqᵀx − bq)_i."""
    k = Cq.shape[1]
    act, size_c = np.empty(k), np.empty(k)
    row_activities(Cq, bq, x, act, size_c)  # a = Cqᵀx − bq, each row summed over i in order
    return kkt_residual_swept(H, g, Cq, x, lam, act, size_c)


@numba.njit(**_JIT)
def kkt_residual_swept(H, g, Cq, x, lam, act, size_c):  # noqa: ANN001, ANN201
    """:func:`kkt_residual` from the rows' activities act = Cqᵀx − bq and sizes (k,) at x, as
    :func:`~wbcvfi.control.active_set.row_activities` gives them (the active set's last sweep at its answer)."""
    return kkt_residual_into(H, g, Cq, x, lam, act, size_c, np.empty(Cq.shape[1], dtype=np.int64))


@numba.njit(**_JIT_NO_RC)
def kkt_residual_into(H, g, Cq, x, lam, act, size_c, carry):  # noqa: ANN001, ANN201
    """:func:`kkt_residual_swept` with its scratch ``carry`` (≥ k,) int64 given: allocates nothing."""
    n, k = Cq.shape
    nc = 0  # carry: the rows with lam ≠ 0 (the others add exactly nothing to stationarity)
    for c in range(k):
        if lam[c] != 0.0:
            carry[nc] = c
            nc += 1
    worst = 0.0
    for i in range(n):
        s = g[i]
        size = abs(g[i])
        for j in range(n):
            s += H[i, j] * x[j]
            size += abs(H[i, j] * x[j])
        for t in range(nc):
            c = carry[t]
            s -= Cq[i, c] * lam[c]
            size += abs(Cq[i, c] * lam[c])
        worst = max(worst, abs(s) / (1.0 + size))
    for c in range(k):
        a, size = act[c], size_c[c]
        worst = max(worst, -a / (1.0 + size), -lam[c], abs(lam[c] * a) / (1.0 + size * (1.0 + abs(lam[c]))))
    return worst


@numba.njit(**_JIT)
def assemble_and_solve(jets, m, target, order, task_gains, lam2, gain1, gain2, ds, sign, H, g, Cq, bq, x, lam,
                       work, max_iter):  # noqa: ANN001, ANN201
    """:func:`assemble`, :func:`~wbcvfi.control.active_set.solve_dense_qp` and :func:`kkt_residual` in one call:
    returns (finite, status, iterations, kkt residual)."""
    if not assemble(jets, m, target, order, task_gains, lam2, gain1, gain2, ds, sign, H, g, Cq, bq, _NO_OFF):
        return False, -1, 0, math.inf
    status, it = solve_dense_qp(H, g, Cq, bq, x, lam, work, max_iter)
    if status != SOLVED:
        return True, status, it, math.inf
    return True, status, it, kkt_residual(H, g, Cq, bq, x, lam)


@numba.njit(**_JIT)
def stack_rows(Cq, bq, live, lower, upper, C, c):  # noqa: ANN001, ANN201
    """Every inequality of one QP as the active set's rows CqAᵀu ≥ bqA (n, K), in this order: the VFI rows
    Cq (n, k), bq (k,) where ``live`` (k,) (switched-off rows left out), the box lower ≤ u (finite entries of
    ``lower`` (n,) or (0,): unbounded), u ≤ upper as −u ≥ −upper, and the general rows C u ≤ c (r, n) as
    −C u ≥ −c. Returns (CqA, bqA, finite): finite is False if a kept bound is NaN or inf or so large that
    bqAᵀbqA overflows (an infinite box side is no row). (:func:`stack_rows_into` into new arrays.)"""
    K = stacked_count(Cq, live, lower, upper, C)
    CqA, bqA = np.empty((Cq.shape[0], K)), np.empty(K)
    finite = stack_rows_into(Cq, bq, live, lower, upper, C, c, K, CqA, bqA)
    return CqA, bqA, finite


@numba.njit(**_JIT_NO_RC)
def stacked_count(Cq, live, lower, upper, C):  # noqa: ANN001, ANN201
    """K, the number of rows :func:`stack_rows` stacks: the live VFI rows (of the k = Cq.shape[1]), the box's
    finite sides, the rows of C."""
    K = 0
    for j in range(Cq.shape[1]):
        if live[j]:
            K += 1
    for i in range(lower.shape[0]):
        if np.isfinite(lower[i]):
            K += 1
    for i in range(upper.shape[0]):
        if np.isfinite(upper[i]):
            K += 1
    return K + C.shape[0]


@numba.njit(**_JIT_NO_RC)
def stack_rows_into(Cq, bq, live, lower, upper, C, c, K, CqA, bqA):  # noqa: ANN001, ANN201
    """:func:`stack_rows` into the caller's CqA (n, K) and bqA (K,) (K: :func:`stacked_count`; every entry
    written); returns finite. Allocates nothing."""
    n, k = Cq.shape
    for i in range(n):
        for j in range(K):
            CqA[i, j] = 0.0
    col = 0
    for j in range(k):
        if live[j]:
            for i in range(n):
                CqA[i, col] = Cq[i, j]
            bqA[col] = bq[j]
            col += 1
    for i in range(lower.shape[0]):
        if np.isfinite(lower[i]):
            CqA[i, col] = 1.0
            bqA[col] = lower[i]
            col += 1
    for i in range(upper.shape[0]):
        if np.isfinite(upper[i]):
            CqA[i, col] = -1.0
            bqA[col] = -upper[i]
            col += 1
    for r in range(C.shape[0]):
        for i in range(n):
            CqA[i, col] = -C[r, i]
        bqA[col] = -c[r]
        col += 1
    ss = 0.0  # finite: bqAᵀbqA is finite (as the numpy check before it: NaN, inf and |b| ≳ 1e154 fail)
    for j in range(K):
        ss += bqA[j] * bqA[j]
    return np.isfinite(ss)


def _per_row(name: str, value: Any, k: int) -> np.ndarray:
    a = np.broadcast_to(np.asarray(value, dtype=float), (k,)).copy() if np.ndim(value) <= 1 else None
    if a is None or not np.all(np.isfinite(a)):
        raise ShapeError(f"{name} must be a finite scalar or ({k},) array, got {value!r}")
    return a


class CompiledController:
    """Velocity (``order=1``) or acceleration (``order=2``) QP of a :class:`RowProgram`, compiled.

    Use :meth:`velocity` / :meth:`acceleration`. ``solver``: "active_set" (:mod:`wbcvfi.control.active_set`,
    compiled, the default) or "quadprog"; either answer is KKT-checked to ``kkt_tol``. ``task_rows``: how many leading rows of the program are
    the task (driven to ``target``); the rest are VFI rows with ``d_safe`` (scalar, (k,) or
    :class:`SafeDistance`, units of each row), ``side`` ("outside"/"inside", or per row) and ``safety``
    flags. ``fallback``: the QPSolver for answers quadprog cannot give or that fail the KKT check.
    """

    def __init__(self, program: RowProgram, *, order: int, task_gains: tuple[float, float], row_gains: tuple[Any, Any],
                 task_rows: int = 1, target: Any = 0.0, d_safe: Any = 0.0, side: Any = "outside", safety: Any = True,
                 damping: float = 0.01, solver: str = "active_set", kkt_tol: float = 1e-8, max_iter: int = 200,
                 fallback: QPSolver | None = None) -> None:
        if order not in (1, 2):
            raise ShapeError(f"order must be 1 (velocity) or 2 (acceleration), got {order!r}")
        m = int(task_rows)
        if not 1 <= m < program.k:
            raise ShapeError(f"task_rows must be in [1, {program.k - 1}] (the program has {program.k} rows), got {task_rows}")
        if damping < 0:
            raise ShapeError(f"damping must be >= 0, got {damping}")
        if solver not in ("active_set", "quadprog"):
            raise ShapeError(f"unknown solver {solver!r}; valid choices: active_set, quadprog")
        self.solver, self.max_iter = solver, int(max_iter)
        self.program, self.order, self.m, self.n = program, order, m, program.n
        k = self.k = program.k - m
        self.names = program.names[m:]
        self.task_names = program.names[:m]
        self.target = _per_row("target", target, m)
        self.task_gains = np.array(task_gains, dtype=float)
        self.gain1, self.gain2 = _per_row("row gain", row_gains[0], k), _per_row("row gain", row_gains[1], k)
        sd = d_safe if isinstance(d_safe, SafeDistance) else SafeDistance(d_safe)
        self.ds = np.vstack([_per_row("d_safe", a, k) for a in (sd.value, sd.dot, sd.ddot)])
        sides = [side] * k if isinstance(side, str) else list(side)
        bad = [s for s in sides if s not in SIDES]
        if bad or len(sides) != k:
            raise ShapeError(f"side must be 'outside', 'inside' or one of them per row ({k}); got {side!r}")
        self.sign = np.array([SIDES[s] for s in sides])
        self.safety = np.broadcast_to(np.asarray(safety, dtype=bool), (k,)).copy()
        self.lam2, self.kkt_tol = float(damping) ** 2, float(kkt_tol)
        self.fallback = fallback if fallback is not None else QPSolver(self.n)
        self.H, self.g = np.zeros((self.n, self.n)), np.zeros(self.n)
        self.Cq, self.bq = np.zeros((self.n, k)), np.zeros(k)
        self._ws = QPWorkspace(self.n, k)
        self._q_shape, self._v_shape = (program.model.nq,), (self.n,)
        self.fallback_count = 0
        self.last_multipliers = np.zeros(k)
        self.last_kkt, self.last_iterations = 0.0, 0
        self.last_backend = solver

    @classmethod
    def velocity(cls, program: RowProgram, *, eta: float, row_eta: Any, **options: Any) -> CompiledController:
        """Velocity QP (3.1) with task gain ``eta`` [1/s] and first-order rows (4.1)/(4.7) with ``row_eta`` [1/s]."""
        if eta <= 0:
            raise ShapeError(f"eta must be > 0, got {eta}")
        return cls(program, order=1, task_gains=(eta, 0.0), row_gains=(row_eta, 0.0), **options)

    @classmethod
    def acceleration(cls, program: RowProgram, *, kp: float, kd: float, eta_d: Any, eta_p: Any,
                     **options: Any) -> CompiledController:
        """Acceleration QP (3.3) with task gains ``kp`` [1/s²], ``kd`` [1/s] and rows (4.6)/(4.8) with
        ``eta_d`` [1/s], ``eta_p`` [1/s²]."""
        if kp <= 0 or kd <= 0:
            raise ShapeError(f"kp and kd must be > 0, got {kp}, {kd}")
        return cls(program, order=2, task_gains=(kp, kd), row_gains=(eta_d, eta_p), **options)

    # ------------------------------------------------------------------------------ one step
    def _assemble(self, q: np.ndarray, v: np.ndarray | None, t: float) -> None:
        if self.order == 2 and v is None:
            raise ShapeError("the acceleration QP needs the joint velocities v")
        jets = self.program.jets(q, v if self.order == 2 else None, t)
        if not assemble(jets, self.m, self.target, self.order, self.task_gains, self.lam2, self.gain1, self.gain2,
                        self.ds, self.sign, self.H, self.g, self.Cq, self.bq, _NO_OFF):
            self._checked(q, v)  # names q or v if they are not finite
            bad = [self.program.names[i] for i in np.flatnonzero(~np.isfinite(jets).all(axis=1))]
            raise NonFiniteError(f"CompiledController: rows {bad} are NaN/inf at this state")

    def problem(self) -> QPProblem:
        """The last assembled QP as a :class:`QPProblem` (C u ≤ u_max, rows named, safety flags)."""
        return QPProblem(H=self.H.copy(), g=self.g.copy(), C=-self.Cq.T.copy(), u=-self.bq.copy(),
                         names=list(self.names), safety=self.safety.copy())

    def build(self, q: np.ndarray, v: np.ndarray | None = None, t: float = 0.0) -> QPProblem:
        """Assemble the QP of the state (q, v) at time t [s] and return it for inspection."""
        self._assemble(*self._checked(q, v), t)
        return self.problem()

    def _checked(self, q: Any, v: Any) -> tuple[np.ndarray, np.ndarray | None]:
        q = np.asarray(q, dtype=float)
        nq = self.program.model.nq
        if q.shape != (nq,) or not math.isfinite(q @ q):
            raise ShapeError(f"q must be a finite array of shape ({nq},), got shape {q.shape}")
        if v is not None:
            v = np.asarray(v, dtype=float)
            if v.shape != (self.n,) or not math.isfinite(v @ v):
                raise ShapeError(f"v must be a finite array of shape ({self.n},), got shape {v.shape}")
        return q, v

    def step(self, q: np.ndarray, v: np.ndarray | None = None, t: float = 0.0) -> np.ndarray:
        """The command u (n,) (q̇ for order 1, q̈ for order 2) at the state (q, v), time t [s]."""
        if not (type(q) is np.ndarray and q.shape == self._q_shape and q.dtype == np.float64) or not (
                v is None or (type(v) is np.ndarray and v.shape == self._v_shape and v.dtype == np.float64)):
            q, v = self._checked(q, v)  # (NaN/inf are caught below, from the rows)
        if self.order == 2 and v is None:
            raise ShapeError("the acceleration QP needs the joint velocities v")
        if self.solver == "quadprog":
            return self._step_quadprog(q, v, t)
        jets = self.program.jets(q, v if self.order == 2 else None, t)
        ws = self._ws
        finite, status, self.last_iterations, self.last_kkt = assemble_and_solve(
            jets, self.m, self.target, self.order, self.task_gains, self.lam2, self.gain1, self.gain2, self.ds,
            self.sign, self.H, self.g, self.Cq, self.bq, ws.x, ws.lam, ws.work, self.max_iter)
        if not finite:
            self._assemble(q, v, t)  # raises ShapeError naming q / v, or NonFiniteError naming the rows
        if status != SOLVED or not self.last_kkt <= self.kkt_tol:
            return self._fallback()
        self.last_multipliers, self.last_backend = ws.lam.copy(), "active_set"
        return ws.x.copy()

    def _step_quadprog(self, q: np.ndarray, v: np.ndarray | None, t: float) -> np.ndarray:
        self._assemble(q, v, t)
        try:
            x, _, _, _, lam, _ = quadprog.solve_qp(self.H, -self.g, self.Cq, self.bq, 0)
        except ValueError:  # infeasible ("constraints are inconsistent") or a singular H
            return self._fallback()
        self.last_kkt = kkt_residual(self.H, self.g, self.Cq, self.bq, x, lam)
        if not self.last_kkt <= self.kkt_tol:  # (also catches NaN)
            return self._fallback()
        self.last_multipliers, self.last_backend = lam, "quadprog"
        return x

    def _fallback(self) -> np.ndarray:
        res = self.fallback.solve(self.problem())
        self.fallback_count += 1
        self.last_multipliers, self.last_backend = res.z, f"{self.fallback.backend} (fallback)"
        if not math.isfinite(res.x @ res.x):
            raise NonFiniteError("CompiledController: the fallback QP returned a non-finite command")
        return res.x


class CompiledTorqueController:
    """τ = n + M a (3.7) with a from a compiled acceleration QP and (M, n) from ``dynamics``."""

    def __init__(self, inner: CompiledController, dynamics: Any) -> None:
        if inner.order != 2:
            raise ShapeError("CompiledTorqueController needs an acceleration-level CompiledController (order=2)")
        self.inner, self.dynamics = inner, dynamics
        self.last_acceleration: np.ndarray | None = None

    def step(self, q: np.ndarray, v: np.ndarray, t: float = 0.0) -> np.ndarray:
        a = self.inner.step(q, v, t)
        M, nle = self.dynamics.mass_and_bias(q, v)
        tau = nle + M @ a
        if not math.isfinite(tau @ tau):
            raise NonFiniteError("CompiledTorqueController: non-finite torque (check the dynamics model)")
        self.last_acceleration = a
        return tau
