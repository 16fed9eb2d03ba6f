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

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np

from wbcvfi.errors import NonFiniteError, QPError, ShapeError

__all__ = ["QPProblem", "QPResult", "QPSolver", "Backend"]

Backend = Literal["proxqp", "quadprog"]
_INF = np.inf


def _matrix(name: str, value: Any, rows: int | None, cols: int) -> np.ndarray:
    """Return ``value`` as a C-contiguous float64 array of shape (rows, cols); finite entries only."""
    a = np.ascontiguousarray(value, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != cols or (rows is not None and a.shape[0] != rows):
        want = f"({'m' if rows is None else rows}, {cols})"
        raise ShapeError(f"QPProblem.{name} must have shape {want}, got {a.shape}")
    if not np.isfinite(a).all():
        raise NonFiniteError(f"QPProblem.{name} contains NaN or inf")
    return a


def _vector(name: str, value: Any, size: int, *, fill: float | None = None, inf_ok: int = 0) -> np.ndarray:
    """Return ``value`` as a float64 vector of ``size``. ``None`` gives ``fill`` (if allowed).

    ``inf_ok``: 0 all entries finite; -1 ``-inf`` allowed (lower bounds); +1 ``+inf`` allowed.
    """
    if value is None:
        if fill is None:
            raise ShapeError(f"QPProblem.{name} is required")
        return np.full(size, fill)
    a = np.ascontiguousarray(value, dtype=np.float64)
    if a.shape != (size,):
        raise ShapeError(f"QPProblem.{name} must have shape ({size},), got {a.shape}")
    if np.isnan(a).any():
        raise NonFiniteError(f"QPProblem.{name} contains NaN at index {np.flatnonzero(np.isnan(a)).tolist()}")
    bad = ~np.isfinite(a) & ((a > 0) if inf_ok < 0 else (a < 0) if inf_ok > 0 else True)
    if bad.any():
        allowed = {0: "no inf", -1: "only -inf", 1: "only +inf"}[inf_ok]
        raise NonFiniteError(f"QPProblem.{name} allows {allowed}; bad entries at {np.flatnonzero(bad).tolist()}")
    return a


@dataclass(eq=False)
class QPProblem:
    """minimize ½ xᵀHx + gᵀx  s.t.  A x = b,  l ≤ C x ≤ u,  lb ≤ x ≤ ub  (arrays are validated).

    ``C`` None means no inequality rows; ``l``/``u`` None mean -inf/+inf (one-sided rows).
    ``A``/``b`` None: no equality. ``lb``/``ub`` None: no box (or ∓inf for the missing side).
    ``names``: one str per inequality row (default ``row0, row1, ...``), unique.
    ``safety``: one bool per inequality row: collision/VFI rows that must never be relaxed
    silently (see :class:`~wbcvfi.control.slack.SlackOptions`).
    ``H`` must be symmetric (checked) and positive semidefinite (positive definite for quadprog).
    """

    H: np.ndarray
    g: np.ndarray
    C: np.ndarray | None = None
    l: np.ndarray | None = None
    u: np.ndarray | None = None
    A: np.ndarray | None = None
    b: np.ndarray | None = None
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None
    names: Sequence[str] | None = None
    safety: Sequence[bool] | np.ndarray | None = None
    has_box: bool = field(init=False)

    def __post_init__(self) -> None:
        H = np.ascontiguousarray(self.H, dtype=np.float64)
        if H.ndim != 2 or H.shape[0] != H.shape[1]:
            raise ShapeError(f"QPProblem.H must be a square matrix, got shape {H.shape}")
        n = H.shape[0]
        self.H = _matrix("H", H, n, n)
        if np.abs(H - H.T).max(initial=0.0) > 1e-9 * (1.0 + np.abs(H).max(initial=0.0)):
            raise ShapeError("QPProblem.H must be symmetric")
        self.g = _vector("g", self.g, n)
        self.C = _matrix("C", np.zeros((0, n)) if self.C is None else self.C, None, n)
        m = self.C.shape[0]
        self.l = _vector("l", self.l, m, fill=-_INF, inf_ok=-1)
        self.u = _vector("u", self.u, m, fill=_INF, inf_ok=1)
        self.A = _matrix("A", np.zeros((0, n)) if self.A is None else self.A, None, n)
        self.b = _vector("b", self.b, self.A.shape[0], fill=0.0 if self.A.shape[0] == 0 else None)
        self.has_box = self.lb is not None or self.ub is not None
        self.lb = _vector("lb", self.lb, n, fill=-_INF, inf_ok=-1)
        self.ub = _vector("ub", self.ub, n, fill=_INF, inf_ok=1)
        if self.names is None:
            self.names = [f"row{i}" for i in range(m)]
        elif len(self.names) != m or len(set(self.names)) != m:
            raise ShapeError(f"QPProblem.names must be {m} unique strings (one per row of C), got {list(self.names)}")
        safety = np.zeros(m, dtype=bool) if self.safety is None else np.asarray(self.safety, dtype=bool)
        if safety.shape != (m,):
            raise ShapeError(f"QPProblem.safety must have shape ({m},), got {safety.shape}")
        self.safety = safety

    @property
    def n(self) -> int:
        """Number of variables."""
        return self.H.shape[0]

    @property
    def n_eq(self) -> int:
        """Number of equality rows (rows of A)."""
        return self.A.shape[0]  # type: ignore[union-attr]

    @property
    def n_in(self) -> int:
        """Number of inequality rows (rows of C)."""
        return self.C.shape[0]  # type: ignore[union-attr]

    def objective(self, x: np.ndarray) -> float:
        """½ xᵀHx + gᵀx."""
        return float(0.5 * x @ self.H @ x + self.g @ x)

    def row_violation(self, x: np.ndarray) -> np.ndarray:
        """Per inequality row: max(l - Cx, Cx - u, 0) (units of the row)."""
        cx = self.C @ x  # type: ignore[operator]
        return np.maximum(np.maximum(self.l - cx, cx - self.u), 0.0)  # type: ignore[operator]

    def conflicting_bounds(self) -> list[str]:
        """Names of rows with l > u and ``x[i]`` of box entries with lb > ub (trivially infeasible)."""
        rows = [self.names[i] for i in np.flatnonzero(self.l > self.u)]  # type: ignore[index,operator]
        return rows + [f"x[{i}]" for i in np.flatnonzero(self.lb > self.ub)]  # type: ignore[operator]


@dataclass
class QPResult:
    """Answer of :meth:`QPSolver.solve`.

    ``x`` (n,); ``y`` (n_eq,), ``z`` (n_in,), ``z_box`` (n,) or None: multipliers with
    ``H x + g + Aᵀy + Cᵀz + z_box = 0`` (z > 0: upper bound active, z < 0: lower bound active).
    ``status`` is "SOLVED" for every returned result. ``iterations``: solver iterations of all
    attempts. ``resolved``: the guard re-solved from scratch. ``relaxed``: {row name: violation}
    for rows relaxed by slack (only entries > ``SlackOptions.tol``). ``solve_time_us``: wall
    time of the backend calls [µs].
    """

    x: np.ndarray
    status: str
    iterations: int
    y: np.ndarray
    z: np.ndarray
    z_box: np.ndarray | None
    objective: float
    solve_time_us: float
    backend: str
    resolved: bool = False
    relaxed: dict[str, float] = field(default_factory=dict)


@dataclass
class _Raw:
    """Backend answer before checks; ``status`` in SOLVED, PRIMAL_INFEASIBLE, MAX_ITER_REACHED, ..."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    z_box: np.ndarray
    status: str
    iterations: int
    resolved: bool = False


class _Backend(Protocol):
    def solve(self, p: QPProblem) -> _Raw: ...


def _bad_signs(p: QPProblem, z: np.ndarray, z_box: np.ndarray, tol: float) -> bool:
    """True if a multiplier pushes against a bound that does not exist (e.g. z < -tol, l = -inf)."""
    bad_rows = ((z < -tol) & (p.l == -_INF)) | ((z > tol) & (p.u == _INF))  # type: ignore[operator]
    bad_box = ((z_box < -tol) & (p.lb == -_INF)) | ((z_box > tol) & (p.ub == _INF))  # type: ignore[operator]
    return bool(bad_rows.any() or bad_box.any())


class _ProxQP:
    """One ``proxsuite.proxqp.dense.QP`` re-used step to step (native box constraints)."""

    def __init__(self, settings: dict[str, Any], sign_tol: float) -> None:
        from proxsuite import proxqp

        self._proxqp = proxqp
        self._settings = settings
        self._sign_tol = sign_tol
        self._qp: Any = None
        self._dims: tuple[int, int, int] = (-1, -1, -1)

    def _args(self, p: QPProblem) -> tuple[Any, ...]:
        eq = (p.A, p.b) if p.n_eq else (None, None)
        ineq = (p.C, p.l, p.u) if p.n_in else (None, None, None)
        return (p.H, p.g, *eq, *ineq, p.lb, p.ub)

    def solve(self, p: QPProblem) -> _Raw:
        guess = self._proxqp.InitialGuess
        if self._dims != (p.n, p.n_eq, p.n_in):
            self._qp = self._proxqp.dense.QP(p.n, p.n_eq, p.n_in, True)
            for key, value in self._settings.items():
                setattr(self._qp.settings, key, value)
            self._qp.settings.initial_guess = guess.NO_INITIAL_GUESS
            self._qp.init(*self._args(p))
            self._dims = (p.n, p.n_eq, p.n_in)
        else:
            self._qp.update(*self._args(p))
        qp, resolved = self._qp, False
        qp.solve()
        iterations = qp.results.info.iter
        if not self._good(p):
            qp.settings.initial_guess = guess.NO_INITIAL_GUESS
            qp.solve()
            iterations += qp.results.info.iter
            resolved = True
        qp.settings.initial_guess = guess.COLD_START_WITH_PREVIOUS_RESULT
        r = qp.results
        status = r.info.status.name.removeprefix("PROXQP_")
        z = r.z
        return _Raw(r.x.copy(), r.y.copy(), z[: p.n_in].copy(), z[p.n_in:].copy(), status, iterations, resolved)

    def _good(self, p: QPProblem) -> bool:
        r = self._qp.results
        if r.info.status != self._proxqp.QPSolverOutput.PROXQP_SOLVED:
            return False
        return not _bad_signs(p, r.z[: p.n_in], r.z[p.n_in:], self._sign_tol)


class _Quadprog:
    """quadprog.solve_qp (Goldfarb–Idnani, needs H positive definite): min ½xᵀGx - aᵀx, Cᵀx ≥ b."""

    def __init__(self) -> None:
        try:
            import quadprog
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError(
                "backend='quadprog' needs the optional package quadprog: pip install 'wbcvfi[test]' or pip install quadprog"
            ) from exc
        self._solve_qp = quadprog.solve_qp

    def solve(self, p: QPProblem) -> _Raw:
        C, l, u, n, m = p.C, p.l, p.u, p.n, p.n_in
        eq = np.flatnonzero(l == u)  # two-sided rows with l = u are equalities
        up = np.flatnonzero((u < _INF) & (l != u))
        lo = np.flatnonzero((l > -_INF) & (l != u))
        bup = np.flatnonzero(p.ub < _INF)  # type: ignore[operator]
        blo = np.flatnonzero(p.lb > -_INF)  # type: ignore[operator]
        eye = np.eye(n)
        normals = np.vstack([p.A, C[eq], -C[up], C[lo], eye[blo], -eye[bup]])  # type: ignore[index]
        rhs = np.concatenate([p.b, l[eq], -u[up], l[lo], p.lb[blo], -p.ub[bup]])  # type: ignore[index]
        meq = p.n_eq + eq.size
        try:
            x, _, _, its, lam, _ = self._solve_qp(p.H, -p.g, normals.T.copy(), rhs, meq)
        except ValueError as exc:
            if "inconsistent" in str(exc):
                return _Raw(np.full(n, np.nan), np.zeros(p.n_eq), np.zeros(m), np.zeros(n), "PRIMAL_INFEASIBLE", 0)
            raise QPError(f"quadprog failed: {exc}", p, "ERROR") from exc
        # Hx + g = Σ lam_k normal_k  ->  proxqp convention Hx + g + Aᵀy + Cᵀz + z_box = 0
        k = np.cumsum([p.n_eq, eq.size, up.size, lo.size, blo.size])
        y = -lam[: k[0]]
        z = np.zeros(m)
        z[eq] -= lam[k[0]: k[1]]
        z[up] += lam[k[1]: k[2]]
        z[lo] -= lam[k[2]: k[3]]
        z_box = np.zeros(n)
        z_box[blo] -= lam[k[3]: k[4]]
        z_box[bup] += lam[k[4]:]
        return _Raw(x, y, z, z_box, "SOLVED", int(its[0]))


class QPSolver:
    """Solver for a sequence of QPs of fixed dimensions (n, n_eq, n_in), one per control step.

    Keyword-only options (ProxQP backend; defaults measured in tests/test_qp.py):
    ``eps_abs`` absolute residual tolerance, ``eps_duality_gap_abs`` duality-gap tolerance,
    ``default_rho`` proximal parameter, ``max_iter`` iteration cap per attempt, ``sign_tol``
    threshold of the multiplier-sign guard, ``settings`` extra ``proxqp`` settings (name → value).
    ``box``: the problems may carry lb/ub (False: a problem with a box is rejected).
    ``relax``: slack relaxation of infeasible problems (None: raise InfeasibleQPError).
    Dimensions other than those given are accepted: the backend is re-initialised.
    """

    def __init__(
        self,
        n: int,
        n_eq: int = 0,
        n_in: int = 0,
        *,
        backend: Backend = "proxqp",
        box: bool = True,
        eps_abs: float = 1e-9,
        eps_duality_gap_abs: float = 1e-9,
        default_rho: float = 1e-4,
        max_iter: int = 1000,
        sign_tol: float = 1e-9,
        settings: dict[str, Any] | None = None,
        relax: Any = None,
    ) -> None:
        from wbcvfi.control.slack import SlackOptions

        if backend not in ("proxqp", "quadprog"):
            raise ValueError(f"unknown QP backend {backend!r}; valid choices: proxqp, quadprog")
        if relax is not None and not isinstance(relax, SlackOptions):
            raise TypeError(f"relax must be a SlackOptions or None, got {type(relax).__name__}")
        self.n, self.n_eq, self.n_in = n, n_eq, n_in
        self.backend, self.box, self.relax = backend, box, relax
        self._proxqp_settings: dict[str, Any] = dict(
            eps_abs=eps_abs, eps_rel=0.0, check_duality_gap=True, eps_duality_gap_abs=eps_duality_gap_abs,
            eps_duality_gap_rel=0.0, eps_primal_inf=1e-14, default_rho=default_rho, max_iter=max_iter,
        )
        self._proxqp_settings.update(settings or {})
        self._sign_tol = sign_tol
        self._backend = self._new_backend()
        self._helpers: dict[str, _Backend] = {}  # relaxed / phase-1 problems, created on demand

    def _new_backend(self) -> _Backend:
        if self.backend == "quadprog":
            return _Quadprog()
        return _ProxQP(self._proxqp_settings, self._sign_tol)

    def helper(self, key: str) -> _Backend:
        """A second backend of the same kind for derived problems (slack relaxation, phase 1)."""
        if key not in self._helpers:
            self._helpers[key] = self._new_backend()
        return self._helpers[key]

    def solve(self, problem: QPProblem) -> QPResult:
        """Solve ``problem``; raise InfeasibleQPError / QPError / NonFiniteError instead of bad answers."""
        from wbcvfi.control import slack

        if not isinstance(problem, QPProblem):
            raise ShapeError(f"QPSolver.solve expects a QPProblem, got {type(problem).__name__}")
        if problem.has_box and not self.box:
            raise ShapeError("problem has box bounds lb/ub but the solver was built with box=False")
        t0 = time.perf_counter()
        raw = None if problem.conflicting_bounds() else self._backend.solve(problem)
        if raw is not None and raw.status == "SOLVED":
            return self._result(problem, raw, t0, {})
        return slack.recover(self, problem, raw, t0)

    def _result(self, p: QPProblem, raw: _Raw, t0: float, relaxed: dict[str, float], iterations: int = 0) -> QPResult:
        """Check a SOLVED backend answer and wrap it (called by :mod:`wbcvfi.control.slack` too)."""
        if not (np.isfinite(raw.x).all() and np.isfinite(raw.z).all() and np.isfinite(raw.z_box).all()):
            raise NonFiniteError(f"QP backend {self.backend} returned non-finite x or multipliers (status {raw.status})")
        return QPResult(
            x=raw.x, status=raw.status, iterations=raw.iterations + iterations, y=raw.y, z=raw.z,
            z_box=raw.z_box if p.has_box else None, objective=p.objective(raw.x),
            solve_time_us=(time.perf_counter() - t0) * 1e6, backend=self.backend, resolved=raw.resolved,
            relaxed=relaxed,
        )
