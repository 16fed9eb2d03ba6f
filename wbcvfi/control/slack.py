"""Slack relaxation of infeasible QPs and diagnosis of infeasibility.

A relaxable inequality row ``l_i ≤ C_i x ≤ u_i`` becomes ``l_i - s_i ≤ C_i x ≤ u_i + s_i`` with a
slack ``s_i ≥ 0`` [units of the row] penalised by ``weight · s_i + ½ · quadratic_weight · s_i²``.
The linear term makes the penalty exact: while ``weight`` exceeds the magnitude of the row's
multiplier (for VFI rows (3.1), of order ‖∂cost/∂w‖), a feasible problem is solved unchanged
(s = 0); the quadratic term keeps the relaxed QP strictly convex (quadprog needs it).
Two-sided rows are split into an upper and a lower half sharing one slack.

Safety rows (``QPProblem.safety``: collision/VFI constraints) are relaxed only with
``relax_safety=True``; then a :class:`SafetyRelaxationWarning` names them and
``QPResult.relaxed`` reports them like every other relaxed row.

When a solve fails (PRIMAL_INFEASIBLE, or MAX_ITER_REACHED, which ProxQP returns for many
infeasible problems) and relaxation is off or does not help, a phase-1 problem with every row
relaxed tells infeasibility (InfeasibleQPError, listing the minimal violations) from a solver
failure (QPError with the status).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from wbcvfi.errors import InfeasibleQPError, QPError, UnknownNameError

if TYPE_CHECKING:
    from wbcvfi.control.qp import QPProblem, QPResult, QPSolver, _Backend, _Raw

__all__ = ["SlackOptions", "SafetyRelaxationWarning", "slack_problem"]

_RETRY = ("PRIMAL_INFEASIBLE", "MAX_ITER_REACHED")


class SafetyRelaxationWarning(RuntimeWarning):
    """Safety (collision/VFI) rows were relaxed to make a QP feasible."""


@dataclass(frozen=True)
class SlackOptions:
    """Slack relaxation of infeasible QPs (``QPSolver(..., relax=SlackOptions(...))``).

    ``weight``: linear (exact) penalty per unit of slack; ``quadratic_weight`` (default 1.0, i.e.
    ½ s²): strict convexity. ``rows``: "all" or the names of relaxable rows.
    ``relax_safety``: allow relaxing safety rows (never by default; naming one without it is an
    error). ``tol``: rows violated by more than this are reported in ``QPResult.relaxed``.
    """

    weight: float = 1e6
    rows: Literal["all"] | Sequence[str] = "all"
    relax_safety: bool = False
    quadratic_weight: float = 1.0
    tol: float = 1e-7

    def __post_init__(self) -> None:
        if not (self.weight > 0 and self.quadratic_weight > 0 and self.tol > 0):
            raise ValueError("SlackOptions: weight, quadratic_weight and tol must be > 0")
        if isinstance(self.rows, str) and self.rows != "all":
            raise ValueError(f"SlackOptions.rows must be 'all' or a list of row names, got {self.rows!r}")

    def select(self, p: QPProblem) -> np.ndarray:
        """Indices of the rows of ``p`` to relax (rows with no finite bound are skipped)."""
        bounded = np.isfinite(p.l) | np.isfinite(p.u)  # type: ignore[arg-type]
        if self.rows == "all":
            chosen = bounded & (self.relax_safety | ~p.safety)  # type: ignore[operator]
            return np.flatnonzero(chosen)
        index = {name: i for i, name in enumerate(p.names)}  # type: ignore[arg-type]
        for name in self.rows:
            if name not in index:
                raise UnknownNameError("QP row", name, index, where="SlackOptions.rows")
        idx = np.array(sorted(index[name] for name in self.rows), dtype=int)
        unsafe = [p.names[i] for i in idx if p.safety[i]]  # type: ignore[index]
        if unsafe and not self.relax_safety:
            raise QPError(f"SlackOptions.rows names safety rows {unsafe}; set relax_safety=True to relax them", p)
        return idx[bounded[idx]]


def slack_problem(p: QPProblem, rows: np.ndarray, opts: SlackOptions) -> tuple[QPProblem, np.ndarray]:
    """The relaxed problem in variables [x; s] and the rows of ``p`` that got a second (lower) half."""
    from wbcvfi.control.qp import QPProblem

    n, m, k = p.n, p.n_in, rows.size
    up = np.isfinite(p.u[rows])  # type: ignore[index]
    split = rows[up & np.isfinite(p.l[rows])]  # type: ignore[index]
    C = np.zeros((m + split.size, n + k))
    C[:m, :n] = p.C
    C[rows, n + np.arange(k)] = np.where(up, -1.0, 1.0)  # upper half (or lower-only row)
    C[m:, :n] = p.C[split]  # type: ignore[index]
    C[m + np.arange(split.size), n + np.searchsorted(rows, split)] = 1.0
    l = np.concatenate([p.l, p.l[split]])  # type: ignore[index]
    l[rows[up]] = -np.inf
    u = np.concatenate([p.u, np.full(split.size, np.inf)])
    H = np.zeros((n + k, n + k))
    H[:n, :n] = p.H
    H[n + np.arange(k), n + np.arange(k)] = opts.quadratic_weight
    relaxed = QPProblem(
        H=H, g=np.concatenate([p.g, np.full(k, opts.weight)]), C=C, l=l, u=u, A=np.hstack([p.A, np.zeros((p.n_eq, k))]),
        b=p.b, lb=np.concatenate([p.lb, np.zeros(k)]), ub=np.concatenate([p.ub, np.full(k, np.inf)]),
    )
    return relaxed, split


def _solve_slack(backend: _Backend, p: QPProblem, rows: np.ndarray, opts: SlackOptions) -> _Raw:
    """Solve the relaxed problem; return it mapped back to the variables and rows of ``p``."""
    relaxed, split = slack_problem(p, rows, opts)
    raw = backend.solve(relaxed)
    z = raw.z[: p.n_in].copy()
    z[split] += raw.z[p.n_in:]
    raw.x, raw.z, raw.z_box = raw.x[: p.n], z, raw.z_box[: p.n]
    return raw


def _violations(p: QPProblem, x: np.ndarray, tol: float) -> dict[str, float]:
    v = p.row_violation(x)
    return {p.names[i]: float(v[i]) for i in np.flatnonzero(v > tol)}  # type: ignore[index]


def recover(solver: QPSolver, p: QPProblem, raw: _Raw | None, t0: float) -> QPResult:
    """Handle a failed nominal solve (``raw`` None: some l > u or lb > ub): relax, diagnose or raise."""
    status = "PRIMAL_INFEASIBLE" if raw is None else raw.status
    if status not in _RETRY:
        raise QPError(f"QP not solved by {solver.backend}: status {status}", p, status)
    nominal_iterations = 0 if raw is None else raw.iterations
    box = [name for name in p.conflicting_bounds() if name.startswith("x[")]
    if box:
        raise InfeasibleQPError(f"QP infeasible: box bounds with lb > ub at {box}", p, "PRIMAL_INFEASIBLE")
    opts = solver.relax
    if opts is not None:
        rows = opts.select(p)
        if rows.size:
            sub = _solve_slack(solver.helper("relax"), p, rows, opts)
            if sub.status == "SOLVED":
                relaxed = _violations(p, sub.x, opts.tol)
                unsafe = [name for name, flag in zip(p.names, p.safety) if flag and name in relaxed]  # type: ignore[arg-type]
                if unsafe:
                    warnings.warn(f"QP infeasible: safety rows relaxed: {unsafe}", SafetyRelaxationWarning, stacklevel=3)
                return solver._result(p, sub, t0, relaxed, nominal_iterations)
    _diagnose(solver, p, status, opts or SlackOptions())
    raise AssertionError("unreachable")  # pragma: no cover


def _diagnose(solver: QPSolver, p: QPProblem, status: str, opts: SlackOptions) -> None:
    """Phase 1 with every row relaxed: raise InfeasibleQPError (minimal violations) or QPError."""
    everything = SlackOptions(weight=opts.weight, quadratic_weight=opts.quadratic_weight, tol=opts.tol, relax_safety=True)
    sub = _solve_slack(solver.helper("phase1"), p, everything.select(p), everything)
    if sub.status != "SOLVED":
        raise InfeasibleQPError(
            f"QP infeasible ({solver.backend} status {status}); even with every inequality row relaxed "
            f"(status {sub.status}): equality and box constraints conflict", p, status,
        )
    need = _violations(p, sub.x, opts.tol)
    if not need:
        raise QPError(f"QP not solved by {solver.backend}: status {status}, yet phase 1 finds it feasible", p, status)
    safe = [name for name, flag in zip(p.names, p.safety) if flag and name in need]  # type: ignore[arg-type]
    note = f"; safety rows among them: {safe}" if safe else ""
    relaxed = "" if solver.relax is None else " after relaxing the relaxable rows"
    err = InfeasibleQPError(
        f"QP infeasible{relaxed} ({solver.backend} status {status}); minimal violations (phase 1): {need}{note}",
        p, "PRIMAL_INFEASIBLE",
    )
    err.violations = need  # type: ignore[attr-defined]
    raise err
