"""Dense convex QPs for the controllers: problem type, ProxQP / quadprog backends, re-use per step.

Every controller of :mod:`wbcvfi.control` reduces one control step to

    minimize    ½ xᵀ H x + gᵀ x
    subject to  A x = b,   l ≤ C x ≤ u,   lb ≤ x ≤ ub,

e.g. x = q̇ [rad/s or m/s] in the velocity QP (3.1) with H = 2(JᵀJ + λI), g = 2ηJᵀx̃ and the
VFI rows Wq̇ ≤ w as C, u; or x = q̈ [rad/s²] in the acceleration QP (3.3) with the bounds
γ_l ≤ q̈ ≤ γ_u (3.4) as box; the hierarchical levels (3.5)/(3.6) add the equality A x = b.
One-sided rows use ±inf. Multipliers follow ProxQP's convention (checked by experiment,
see tests/test_qp.py): stationarity ``H x + g + Aᵀ y + Cᵀ z + z_box = 0`` with ``z_i > 0`` when
the upper bound ``u_i`` is active and ``z_i < 0`` when the lower bound ``l_i`` is active.

:class:`QPSolver` is built once per controller and re-used each control step. With ProxQP it
keeps one ``proxsuite.proxqp.dense.QP`` object (``init`` once, then ``update`` + ``solve``;
re-``init`` when the dimensions change) configured as measured in DESIGN.md and verified in
tests/test_qp.py, with a guard that re-solves from scratch when the status is not SOLVED or a
one-sided row has a multiplier of the wrong sign. Infeasible problems raise
:class:`~wbcvfi.errors.InfeasibleQPError`, unless slack relaxation
(:class:`~wbcvfi.control.slack.SlackOptions`) is enabled.
"""

from __future__ import annotations

import math
import time
from typing import Any, Literal, Protocol

import numpy as np

from wbcvfi.control.problem import QPProblem, QPResult, _Raw
from wbcvfi.control.slack import SlackOptions, recover
from wbcvfi.errors import NonFiniteError, QPError, ShapeError

__all__ = ["QPProblem", "QPResult", "QPSolver", "Backend"]

Backend = Literal["proxqp", "quadprog"]
_INF = np.inf


class _Backend(Protocol):
    def solve(self, p: QPProblem) -> _Raw: ...


def _bad_signs(p: QPProblem, z: np.ndarray, tol: float) -> bool:
    """True if a multiplier of [rows; box] pushes against a bound that does not exist (z < -tol, l = -inf)."""
    return bool(np.count_nonzero((z < -tol) & (p.lower == -_INF)) or np.count_nonzero((z > tol) & (p.upper == _INF)))


class _ProxQP:
    """One ``proxsuite.proxqp.dense.QP`` re-used step to step (native box constraints).

    ``update`` + ``solve`` warm-started with COLD_START_WITH_PREVIOUS_RESULT; the guard replaces
    the object by a fresh one (``init``, NO_INITIAL_GUESS) when the answer is not SOLVED or a
    multiplier has an impossible sign; a fresh object is also made when the dimensions change.
    """

    def __init__(self, settings: dict[str, Any], *, sign_tol: float, update_preconditioner: bool) -> None:
        from proxsuite import proxqp

        self._proxqp = proxqp
        self._settings = settings
        self._sign_tol = sign_tol
        self._update_preconditioner = update_preconditioner
        self._qp: Any = None
        self._dims: tuple[int, int, int] = (-1, -1, -1)

    @staticmethod
    def _args(p: QPProblem) -> tuple[Any, ...]:
        eq = (p.A, p.b) if p.n_eq else (None, None)
        ineq = (p.C, p.l, p.u) if p.n_in else (None, None, None)
        return (p.H, p.g, *eq, *ineq, p.lb, p.ub)

    def _fresh(self, p: QPProblem) -> None:
        self._qp = self._proxqp.dense.QP(p.n, p.n_eq, p.n_in, True)
        for key, value in self._settings.items():
            setattr(self._qp.settings, key, value)
        self._qp.settings.initial_guess = self._proxqp.InitialGuess.NO_INITIAL_GUESS
        self._qp.init(*self._args(p))
        self._dims = (p.n, p.n_eq, p.n_in)
        self._qp.solve()

    def solve(self, p: QPProblem) -> _Raw:
        fresh = self._dims != (p.n, p.n_eq, p.n_in)
        if fresh:
            self._fresh(p)
        else:
            self._qp.update(*self._args(p), update_preconditioner=self._update_preconditioner)
            self._qp.solve()
        iterations = self._qp.results.info.iter
        resolved = not fresh and not self._good(p)
        if resolved:
            self._fresh(p)
            iterations += self._qp.results.info.iter
        self._qp.settings.initial_guess = self._proxqp.InitialGuess.COLD_START_WITH_PREVIOUS_RESULT
        r = self._qp.results
        z = r.z.copy()
        status = r.info.status.name.removeprefix("PROXQP_")
        return _Raw(r.x.copy(), r.y.copy(), z[: p.n_in], z[p.n_in:], status, iterations, resolved, r.info.objValue)

    def _good(self, p: QPProblem) -> bool:
        r = self._qp.results
        return r.info.status == self._proxqp.QPSolverOutput.PROXQP_SOLVED and not _bad_signs(p, r.z, self._sign_tol)


class _Quadprog:
    """quadprog.solve_qp (Goldfarb–Idnani, needs H positive definite): min ½xᵀGx - aᵀx, Nᵀx ≥ r.

    The rows of M = [A; C; I] with bounds lo = [b; l; lb], hi = [b; u; ub] become equalities
    (lo = hi), ``M_k x ≥ lo_k`` and ``-M_k x ≥ -hi_k``; quadprog's Hx + g = Nᵀλ maps back to
    ProxQP's Hx + g + Mᵀ[y; z; z_box] = 0.
    """

    def __init__(self) -> None:
        try:
            import quadprog
        except ImportError as exc:
            raise ImportError(
                "backend='quadprog' needs the optional package quadprog: pip install 'wbcvfi[test]' or pip install quadprog"
            ) from exc
        self._solve_qp = quadprog.solve_qp

    @staticmethod
    def rows(p: QPProblem) -> tuple[np.ndarray, np.ndarray, int, np.ndarray, np.ndarray]:
        """quadprog rows N x ≥ r (first meq equalities), their rows of M and signs: (N, r, meq, idx, sign)."""
        lo = np.concatenate([p.b, p.lower])
        hi = np.concatenate([p.b, p.upper])
        eq = lo == hi
        upper = (hi < _INF) & ~eq
        idx = np.concatenate([np.flatnonzero(eq), np.flatnonzero((lo > -_INF) & ~eq), np.flatnonzero(upper)])
        sign = np.ones(idx.size)
        sign[idx.size - np.count_nonzero(upper):] = -1.0
        N = np.vstack([p.A, p.C, np.eye(p.n)])[idx] * sign[:, None]  # type: ignore[list-item]
        return N, np.where(sign > 0, lo[idx], -hi[idx]), int(np.count_nonzero(eq)), idx, sign

    @staticmethod
    def check_definite(p: QPProblem, ratio: float = 1e-12) -> None:
        """Raise QPError unless H is numerically positive definite (quadprog's requirement).

        quadprog's own Cholesky test lets numerically singular H through with pivots of rounding size
        and then answers x of 1e15 or more (e.g. a 3-row position task on 6 joints with damping 0).
        Here the smallest squared Cholesky pivot must exceed ``ratio`` times the largest; that never
        rejects an H whose condition number is below 1/ratio (the squared pivots lie in [λ_min, λ_max]).
        """
        try:
            pivots = np.diagonal(np.linalg.cholesky(p.H)) ** 2
        except np.linalg.LinAlgError:
            pivots = np.zeros(1)
        if not pivots.min() > ratio * pivots.max():
            raise QPError(f"quadprog needs H positive definite, but H ({p.n}x{p.n}) is numerically singular "
                          f"(smallest/largest Cholesky pivot² {pivots.min():.3g}/{pivots.max():.3g}); add damping "
                          "or use backend proxqp", p, "ERROR")

    def solve(self, p: QPProblem) -> _Raw:
        self.check_definite(p)
        N, r, meq, idx, sign = self.rows(p)
        raw = self._attempt(p, N, r, meq, idx, sign, None, r)
        if raw.status != "SOLVED":  # Goldfarb–Idnani fails on dependent/duplicated active rows:
            keep = _independent_rows(N, r, meq)  # drop redundant rows, then break ties by ~1e-12
            tie = np.where(np.arange(len(r)) < meq, 0.0, 1e-12 * (1 + np.abs(r)) * (1 + np.arange(len(r)) % 7))
            for rhs in (r, r - tie):
                raw = self._attempt(p, N, r, meq, idx, sign, keep, rhs)
                if raw.status == "SOLVED":
                    break
        return raw

    def _attempt(self, p: QPProblem, N: np.ndarray, r: np.ndarray, meq: int, idx: np.ndarray, sign: np.ndarray,
                 keep: np.ndarray | None, rhs: np.ndarray) -> _Raw:
        """Solve with the rows ``keep`` (None: all) and right-hand sides ``rhs``; check every row against r."""
        rows = np.arange(len(r)) if keep is None else keep
        try:
            args = (N[rows].T.copy(), rhs[rows], int(np.count_nonzero(rows < meq))) if rows.size else (None, None, 0)
            x, f, _, its, lam, _ = self._solve_qp(p.H, -p.g, *args)
        except ValueError as exc:
            if "inconsistent" not in str(exc):
                raise QPError(f"quadprog failed: {exc}", p, "ERROR") from exc
            x, f, its, lam, status = np.full(p.n, np.nan), np.nan, [0], np.zeros(rows.size), "PRIMAL_INFEASIBLE"
        else:
            status = "SOLVED"
            if keep is not None:  # rows left out or shifted must hold too
                gap, tol = N @ x - r, 1e-9 * (1 + np.abs(r))
                if not ((gap >= -tol).all() and (np.abs(gap[:meq]) <= tol[:meq]).all()):
                    status = "PRIMAL_INFEASIBLE"
        mult = -np.bincount(idx[rows], weights=sign[rows] * lam, minlength=p.n_eq + p.n_in + p.n)
        y, z, z_box = np.split(mult, [p.n_eq, p.n_eq + p.n_in])
        return _Raw(x, y, z, z_box, status, int(its[0]), objective=float(f))


def _independent_rows(N: np.ndarray, r: np.ndarray, meq: int, tol: float = 1e-10) -> np.ndarray:
    """Indices of the rows of ``N x ≥ r`` (first ``meq`` equalities) without redundant copies.

    Equalities: a greedily chosen linearly independent subset. Inequalities: of rows with the
    same direction only the tightest; zero rows are dropped (their feasibility is checked later).
    """
    norms = np.linalg.norm(N, axis=1)
    keep: list[int] = []
    basis = np.zeros((0, N.shape[1]))
    for i in range(meq):
        resid = N[i] - basis.T @ (basis @ N[i]) if basis.size else N[i]
        if np.linalg.norm(resid) > tol * max(norms[i], 1.0):
            keep.append(i)
            basis = np.vstack([basis, resid / np.linalg.norm(resid)])
    ineq = np.flatnonzero(norms[meq:] > tol) + meq
    unit = np.round(N[ineq] / norms[ineq, None], 9)
    _, group = np.unique(unit, axis=0, return_inverse=True)
    tight = r[ineq] / norms[ineq]
    for gid in np.unique(group):
        members = ineq[group.ravel() == gid]
        keep.append(int(members[np.argmax(tight[group.ravel() == gid])]))
    return np.array(sorted(keep), dtype=int)


class QPSolver:
    """Solver for a sequence of QPs of dimensions (n, n_eq, n_in), one per control step.

    Other dimensions are accepted (the backend is re-initialised). Keyword-only options; the
    ProxQP defaults are those verified in tests/test_qp.py (quadprog ignores them):
    one ``dense.QP`` with native box constraints (backend Automatic); each step
    ``update(..., update_preconditioner=True)`` + ``solve`` from COLD_START_WITH_PREVIOUS_RESULT;
    ``eps_abs`` 1e-10, eps_rel 0, duality-gap check with ``eps_duality_gap_abs`` 1e-9 (rel 0),
    eps_primal_inf 1e-14, ``default_rho`` 1e-4, ``max_iter`` 200 and ``max_iter_in`` 50 per
    attempt; ``settings``: other proxqp settings (name → value). Guard: if the status is not
    SOLVED or a multiplier exceeds ``sign_tol`` on a missing bound side, a fresh object solves
    from NO_INITIAL_GUESS. Still not solved: :func:`wbcvfi.control.slack.recover` relaxes
    (``relax``) or tells infeasibility (InfeasibleQPError) from a solver failure (QPError).
    ``box=False``: problems with lb/ub are rejected. ``fallback``: a second backend that gets one
    chance when the first raises QPError (a solver failure, or a relaxed problem it could not
    solve); its answers are marked in ``QPResult.backend`` and counted in :attr:`fallback_count`;
    if it fails too, the first error is raised.
    """

    def __init__(
        self,
        n: int,
        n_eq: int = 0,
        n_in: int = 0,
        *,
        backend: Backend = "proxqp",
        box: bool = True,
        eps_abs: float = 1e-10,
        eps_duality_gap_abs: float = 1e-9,
        default_rho: float = 1e-4,
        max_iter: int = 200,
        max_iter_in: int = 50,
        sign_tol: float = 1e-9,
        update_preconditioner: bool = True,
        settings: dict[str, Any] | None = None,
        relax: SlackOptions | None = None,
        fallback: Backend | None = None,
    ) -> None:
        if fallback not in (None, "proxqp", "quadprog") or fallback == backend:
            raise ValueError(f"fallback must be None or a backend other than {backend!r}, got {fallback!r}")
        if backend not in ("proxqp", "quadprog"):
            raise ValueError(f"unknown QP backend {backend!r}; valid choices: proxqp, quadprog")
        if relax is not None and not isinstance(relax, SlackOptions):
            raise TypeError(f"relax must be a SlackOptions or None, got {type(relax).__name__}")
        self.n, self.n_eq, self.n_in = n, n_eq, n_in
        self.backend, self.box, self.relax = backend, box, relax
        self._proxqp_settings: dict[str, Any] = dict(
            eps_abs=eps_abs, eps_rel=0.0, check_duality_gap=True, eps_duality_gap_abs=eps_duality_gap_abs,
            eps_duality_gap_rel=0.0, eps_primal_inf=1e-14, default_rho=default_rho, max_iter=max_iter,
            max_iter_in=max_iter_in,
        )
        self._proxqp_settings.update(settings or {})
        self._sign_tol = sign_tol
        self._update_preconditioner = update_preconditioner
        self._backend = self._new_backend()
        self._helpers: dict[str, _Backend] = {}  # relaxed / phase-1 problems, created on demand
        self.fallback = fallback
        self._fallback: QPSolver | None = None
        self.fallback_count = 0  # solves answered by the fallback backend

    @property
    def proxqp_settings(self) -> dict[str, Any]:
        """The ProxQP settings of the nominal solves (a copy; initial_guess is managed per solve)."""
        return dict(self._proxqp_settings)

    def _new_backend(self, **overrides: Any) -> _Backend:
        if self.backend == "quadprog":
            return _Quadprog()
        settings = {**self._proxqp_settings, **overrides}
        return _ProxQP(settings, sign_tol=self._sign_tol, update_preconditioner=self._update_preconditioner)

    def helper(self, key: str, *, scale: float = 1.0) -> _Backend:
        """A second backend of the same kind for derived problems (slack relaxation, phase 1).

        ``scale``: the objective of those problems is multiplied by it; ProxQP's proximal
        parameter ``default_rho`` is scaled alike (else the scaled QP stalls), infeasibility
        detection is off (eps_primal_inf 0) since these problems are feasible by construction,
        ``max_iter`` is 10 times larger (nearly infeasible problems need hundreds of iterations)
        and eps_abs is at least 1e-9 (1e-10 makes ProxQP fail on some of them).
        """
        if key not in self._helpers:
            base = self._proxqp_settings
            self._helpers[key] = self._new_backend(
                default_rho=base["default_rho"] * scale, eps_primal_inf=0.0, max_iter=10 * base["max_iter"],
                eps_abs=max(base["eps_abs"], 1e-9),
            )
        return self._helpers[key]

    def solve(self, problem: QPProblem) -> QPResult:
        """Solve ``problem``; raise InfeasibleQPError / QPError / NonFiniteError instead of bad answers."""
        if not isinstance(problem, QPProblem):
            raise ShapeError(f"QPSolver.solve expects a QPProblem, got {type(problem).__name__}")
        if problem.has_box and not self.box:
            raise ShapeError("problem has box bounds lb/ub but the solver was built with box=False")
        t0 = time.perf_counter()
        try:  # a backend error (e.g. quadprog and a singular H) or a failed recovery goes to the fallback
            raw = None if np.count_nonzero(problem.lower > problem.upper) else self._backend.solve(problem)
            if raw is not None and raw.status == "SOLVED":
                return self._result(problem, raw, t0, {})
            return recover(self, problem, raw, t0)
        except QPError as first:
            if self.fallback is None:
                raise
            return self._use_fallback(problem, first)

    def _use_fallback(self, problem: QPProblem, first: QPError) -> QPResult:
        """The other backend gets one chance; if it fails too, the first error stands."""
        if self._fallback is None:
            self._fallback = QPSolver(self.n, self.n_eq, self.n_in, backend=self.fallback or "proxqp", box=self.box,
                                      relax=self.relax)
        try:
            res = self._fallback.solve(problem)
        except QPError:
            raise first from None
        self.fallback_count += 1
        res.backend = f"{self.fallback} (fallback after {self.backend}: {first.status})"
        return res

    def _result(self, p: QPProblem, raw: _Raw, t0: float, relaxed: dict[str, float], iterations: int = 0) -> QPResult:
        """Check a SOLVED backend answer and wrap it (called by :mod:`wbcvfi.control.slack` too)."""
        if not math.isfinite(raw.x @ raw.x + raw.z @ raw.z + raw.z_box @ raw.z_box + raw.y @ raw.y):  # (or > 1e154)
            err = NonFiniteError(f"QP backend {self.backend} returned non-finite x or multipliers (status {raw.status})")
            err.problem = p  # type: ignore[attr-defined]
            raise err
        return QPResult(
            x=raw.x, status=raw.status, iterations=raw.iterations + iterations, y=raw.y, z=raw.z,
            z_box=raw.z_box if p.has_box else None,
            objective=p.objective(raw.x) if raw.objective is None else raw.objective,
            solve_time_us=(time.perf_counter() - t0) * 1e6, backend=self.backend, resolved=raw.resolved,
            relaxed=relaxed,
        )
