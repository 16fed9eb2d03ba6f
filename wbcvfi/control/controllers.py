"""QP controllers of thesis §3.1 on :class:`~wbcvfi.control.qp.QPSolver` (ProxQP by default).

Each controller separates ``build`` (assemble the :class:`~wbcvfi.control.qp.QPProblem` of one control
step, so users can inspect it) from ``solve`` (solve it and return the command), and ``step`` does both.

- :class:`VelocityController` (3.1): u = argmin ||J q̇ + ρ + η e||² + λ² ||q̇||²  s.t.  W q̇ ≤ w, box, A q̇ = b.
- :class:`AccelerationController` (3.3): u = argmin ||J q̈ + J̇ q̇ + ρ̇ + k_d ė + k_p e||² + λ² ||q̈||²
  s.t. W q̈ ≤ w, γ_l ≤ q̈ ≤ γ_u (3.4), A q̈ = b, with ė = J q̇ + ρ.
- :class:`HierarchicalController` (3.5)-(3.6): level 1 as (3.3); level 2 minimises ||q̈ + α q̇||² under
  J q̈ = J u₁ and the same constraints, which damps the joint velocities in the task's null space.
- :class:`TorqueController` (3.7): τ = n + M a, a from one of the above and (M, n) from a dynamics model.

Inequality rows come in blocks of :class:`~wbcvfi.vfi.rows.VFIRows` (or anything with ``A`` (k, n),
``b`` (k,), ``names`` and ``safety``): they are stacked as W u ≤ w, never dropped.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numba
import numpy as np

from wbcvfi.control.qp import QPProblem, QPResult, QPSolver
from wbcvfi.control.tasks import TaskTerms
from wbcvfi.errors import NonFiniteError, ShapeError

__all__ = [
    "Equality",
    "VelocityController",
    "AccelerationController",
    "HierarchicalController",
    "TorqueController",
    "DynamicsModel",
    "PinocchioDynamics",
    "DQGPDynamics",
    "stack_rows",
]


@dataclass
class Equality:
    """Equality rows A u = b (fixed contact J_c q̇ = 0, sliding contact J_π q̇ = 0, CDTS J_rel q̇ = 0)."""

    A: np.ndarray
    b: np.ndarray
    name: str = "equality"


def stack_rows(blocks: Sequence[Any], n: int) -> tuple[np.ndarray, np.ndarray, list[str], np.ndarray]:
    """Stack row blocks into (W (k, n), w (k,), names, safety (k,)); checks shapes and finiteness."""
    Ws, ws, names, safety = [], [], [], []
    for blk in blocks:
        A = np.atleast_2d(np.asarray(blk.A, dtype=float))
        b = np.atleast_1d(np.asarray(blk.b, dtype=float))
        k = A.shape[0]
        nm = list(getattr(blk, "names", None) or [f"row{len(names) + i}" for i in range(k)])
        if A.shape != (k, n) or b.shape != (k,) or len(nm) != k:
            raise ShapeError(f"constraint rows {nm[:3]}...: A must be ({k}, {n}) and b ({k},); got {A.shape}, {b.shape}")
        # one reduction each; the exact test only when it fails (A: finite, b: not NaN, ±inf allowed)
        if not (math.isfinite(np.vdot(A, A)) and not math.isnan(np.vdot(b, b))):  # (vdot: no FP warnings)
            bad = ~(np.isfinite(A).all(axis=1) & ~np.isnan(b))
            if bad.any():
                raise NonFiniteError(f"constraint rows contain NaN/inf: {[nm[i] for i in np.flatnonzero(bad)]}")
        s = getattr(blk, "safety", None)
        if s is None:
            s = np.ones(k, bool)
        elif not (isinstance(s, np.ndarray) and s.dtype == bool and s.shape == (k,)):
            s = np.broadcast_to(np.asarray(s, bool), (k,))
        Ws.append(A)
        ws.append(b)
        names += nm
        safety.append(s)
    if not Ws:
        return np.zeros((0, n)), np.zeros(0), [], np.zeros(0, bool)
    if len(Ws) == 1:  # (copies, as the stacked arrays of several blocks are)
        return Ws[0].copy(), ws[0].copy(), names, np.array(safety[0], dtype=bool)
    return np.vstack(Ws), np.concatenate(ws), names, np.concatenate(safety)


def _stack_eq(eqs: Sequence[Equality], n: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    if not eqs:
        return None, None
    A = np.vstack([np.atleast_2d(np.asarray(e.A, float)) for e in eqs])
    b = np.concatenate([np.atleast_1d(np.asarray(e.b, float)) for e in eqs])
    if A.shape[1] != n or A.shape[0] != b.shape[0]:
        raise ShapeError(f"equality constraints {[e.name for e in eqs]}: A must be (m, {n}) with b (m,)")
    return A, b


class _QPController:
    """Common parts: one QPSolver per controller, the quadratic cost of a task, the command check."""

    def __init__(self, n: int, *, damping: float, backend: str = "proxqp", relax: Any = None, **solver_options: Any) -> None:
        if damping < 0:
            raise ShapeError(f"damping must be >= 0, got {damping}")
        self.n = int(n)
        self.damping = float(damping)
        self.solver = QPSolver(self.n, backend=backend, relax=relax, **solver_options)
        self.last_result: QPResult | None = None
        self._damping_key: float | None = None
        self._damping_eye = np.zeros((self.n, self.n))

    def _problem(
        self, J: np.ndarray, r: np.ndarray, rows: Sequence[Any], eqs: Sequence[Equality], lower: Any, upper: Any,
        *, extra_H: np.ndarray | None = None, extra_g: np.ndarray | None = None,
    ) -> QPProblem:
        """min ||J u + r||² + λ² ||u||² (+ extra) as ½ uᵀ H u + gᵀ u with H = 2(JᵀJ + λ² I), g = 2 Jᵀ r."""
        if J.shape[1] != self.n:
            raise ShapeError(f"task Jacobian has {J.shape[1]} columns, controller has {self.n} variables")
        if self._damping_key != self.damping:  # λ² I, cached (damping may be changed between steps)
            self._damping_key, self._damping_eye = self.damping, self.damping**2 * np.eye(self.n)
        H = 2.0 * (J.T @ J + self._damping_eye)
        g = J.T @ (2.0 * r)  # = 2 Jᵀ r (scaling by 2 is exact)
        if extra_H is not None:
            H = H + extra_H
            g = g + extra_g
        W, w, names, safety = stack_rows(rows, self.n)
        A, b = _stack_eq(eqs, self.n)
        lb = None if lower is None else np.broadcast_to(np.asarray(lower, float), (self.n,)).copy()
        ub = None if upper is None else np.broadcast_to(np.asarray(upper, float), (self.n,)).copy()
        if lb is not None and ub is None:
            ub = np.full(self.n, np.inf)
        if ub is not None and lb is None:
            lb = np.full(self.n, -np.inf)
        return QPProblem(
            H=H, g=g, C=W if len(w) else None, u=w if len(w) else None, A=A, b=b, lb=lb, ub=ub,
            names=names or None, safety=safety if len(w) else None,
        )

    def solve(self, problem: QPProblem) -> np.ndarray:
        """Solve a built problem; returns the command u (n,), never NaN (raises instead)."""
        res = self.solver.solve(problem)
        self.last_result = res
        if not math.isfinite(np.vdot(res.x, res.x)) and not np.all(np.isfinite(res.x)):
            raise NonFiniteError(f"{type(self).__name__}: QP returned a non-finite command")
        return res.x


class VelocityController(_QPController):
    """Velocity QP (3.1); the command is q̇ (n,) [rad/s, m/s]. ``eta`` [1/s] is the convergence rate η:
    ė = −η e; a negative η makes the error grow exponentially, which §6.2.2 uses to maximise a quantity
    (the support-polygon area, its growth then limited by the constraints)."""

    def __init__(self, n: int, *, eta: float, damping: float = 0.01, **options: Any) -> None:
        super().__init__(n, damping=damping, **options)
        if not (math.isfinite(eta) and eta != 0):
            raise ShapeError(f"eta must be a finite non-zero rate [1/s] (> 0 converges, < 0 maximises), got {eta}")
        self.eta = float(eta)

    def build(self, task: TaskTerms, *, rows: Sequence[Any] = (), equalities: Sequence[Equality] = (),
              lower: Any = None, upper: Any = None) -> QPProblem:
        return self._problem(task.J, task.rho + self.eta * task.e, rows, equalities, lower, upper)

    def step(self, task: TaskTerms, **constraints: Any) -> np.ndarray:
        return self.solve(self.build(task, **constraints))


class AccelerationController(_QPController):
    """Acceleration QP (3.3); the command is q̈ (n,) [rad/s²]. Gains k_p [1/s²], k_d [1/s], k_d² > 4 k_p."""

    def __init__(self, n: int, *, kp: float, kd: float, damping: float = 0.01, **options: Any) -> None:
        super().__init__(n, damping=damping, **options)
        if kp <= 0 or kd <= 0:
            raise ShapeError(f"kp and kd must be > 0, got {kp}, {kd}")
        self.kp, self.kd = float(kp), float(kd)

    def task_residual(self, task: TaskTerms, v: np.ndarray) -> np.ndarray:
        """β = J̇ q̇ + ρ̇ + k_d ė + k_p e, so that the cost is ||J q̈ + β||²."""
        return task.need_second_order() + task.rho_dot + self.kd * task.error_rate(v) + self.kp * task.e

    def build(self, task: TaskTerms, v: np.ndarray, *, rows: Sequence[Any] = (), equalities: Sequence[Equality] = (),
              lower: Any = None, upper: Any = None) -> QPProblem:
        return self._problem(task.J, self.task_residual(task, v), rows, equalities, lower, upper)

    def step(self, task: TaskTerms, v: np.ndarray, **constraints: Any) -> np.ndarray:
        return self.solve(self.build(task, v, **constraints))


class HierarchicalController(AccelerationController):
    """Two-level acceleration control (3.5)-(3.6); ``alpha`` [1/s] damps the null-space joint velocities."""

    def __init__(self, n: int, *, kp: float, kd: float, alpha: float = 1.0, damping: float = 0.01, **options: Any) -> None:
        super().__init__(n, kp=kp, kd=kd, damping=damping, **options)
        self.alpha = float(alpha)
        self.level2 = QPSolver(self.n, backend=self.solver.backend, relax=self.solver.relax)

    def build_level2(self, task: TaskTerms, v: np.ndarray, u1: np.ndarray, *, rows: Sequence[Any] = (),
                     equalities: Sequence[Equality] = (), lower: Any = None, upper: Any = None) -> QPProblem:
        """min ||q̈ + α q̇||² s.t. J q̈ = J u₁ and the level-1 constraints (3.6)."""
        keep = Equality(task.J, task.J @ u1, name=f"{task.name} (level 1)")
        saved, self.damping = self.damping, 0.0
        try:
            eye = np.eye(self.n)
            return self._problem(eye, self.alpha * v, rows, [*equalities, keep], lower, upper)
        finally:
            self.damping = saved

    def step(self, task: TaskTerms, v: np.ndarray, **constraints: Any) -> np.ndarray:
        u1 = self.solve(self.build(task, v, **constraints))
        res = self.level2.solve(self.build_level2(task, v, u1, **constraints))
        if not np.all(np.isfinite(res.x)):
            raise NonFiniteError("HierarchicalController: level-2 QP returned a non-finite command")
        self.last_result = res
        return res.x


class DynamicsModel(Protocol):
    """(M, n) at (q, v): M q̈ + n = τ."""

    def mass_and_bias(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


class PinocchioDynamics:
    """M from CRBA and n = C q̇ + g from RNEA(q, v, 0) (Pinocchio's reference implementation)."""

    def __init__(self, model: Any) -> None:
        import pinocchio as pin

        self._pin, self.model, self.data = pin, model, model.createData()
        self._zero = np.zeros(model.nv)
        # Whether this Pinocchio's bindings return views (copied then) or fresh arrays of their own (Pinocchio 3/4:
        # copies of data.M and data.tau): a property of the bindings, found once here rather than every step.
        q0 = pin.neutral(model)
        M0 = pin.crba(model, self.data, q0)
        n0 = pin.rnea(model, self.data, q0, self._zero, self._zero)
        self._copy_M = not (M0.flags.owndata and M0.flags.c_contiguous and M0.flags.writeable) or (
            M0 is pin.crba(model, self.data, q0))
        self._copy_n = not n0.flags.owndata or n0 is pin.rnea(model, self.data, q0, self._zero, self._zero)

    def mass_and_bias(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M (n, n) [kg, kg m²], n = C q̇ + g (n,) [N, N m]) at (q, q̇): fresh arrays."""
        pin = self._pin
        M = pin.crba(self.model, self.data, q)  # (Pinocchio 3/4 return a copy of data.M; a view is copied)
        if self._copy_M:
            M = np.array(M, order="C")
        _mirror_upper(M)  # CRBA fills the upper triangle
        nle = pin.rnea(self.model, self.data, q, v, self._zero)
        return M, nle.copy() if self._copy_n else nle


@numba.njit(cache=True, nogil=True)
def _mirror_upper(M: np.ndarray) -> None:  # pragma: no cover - compiled
    """M[i, j] = M[j, i] below the diagonal (a symmetric matrix from its upper triangle), in place."""
    for i in range(M.shape[0]):
        for j in range(i):
            M[i, j] = M[j, i]


class DQGPDynamics:
    """(M, n = C q̇ + g) from the DQ Gauss's-principle model (Algorithm 5.1, :class:`wbcvfi.dynamics.DQGP`).

    Used by torque controllers to run on the DQ dynamics while the plant stays Pinocchio's ABA.
    """

    def __init__(self, model: Any) -> None:
        from wbcvfi.dynamics import DQGP

        self.model, self._dq = model, DQGP(model)

    def mass_and_bias(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        terms = self._dq.terms(q, v)
        return terms.M, terms.C @ v + terms.g


class TorqueController:
    """τ = n + M a (3.7) with a from an acceleration-level controller and (M, n) from ``dynamics``."""

    def __init__(self, inner: AccelerationController, dynamics: DynamicsModel) -> None:
        self.inner, self.dynamics = inner, dynamics
        self.last_acceleration: np.ndarray | None = None

    def step(self, task: TaskTerms, q: np.ndarray, v: np.ndarray, **constraints: Any) -> np.ndarray:
        a = self.inner.step(task, v, **constraints)
        M, nle = self.dynamics.mass_and_bias(q, v)
        tau = nle + M @ a
        if not np.all(np.isfinite(tau)):
            raise NonFiniteError("TorqueController: non-finite torque (check the dynamics model)")
        self.last_acceleration = a
        return tau
