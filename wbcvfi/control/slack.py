"""Slack relaxation of infeasible QPs and diagnosis of infeasibility.

A relaxable inequality row ``l_i ≤ C_i x ≤ u_i`` becomes ``l_i - s_i ≤ C_i x ≤ u_i + s_i`` with a
slack ``s_i ≥ 0`` [units of the row] penalised by ``weight · s_i + ½ · quadratic_weight · s_i²``:

    min_{x, s ≥ 0}  ½ xᵀHx + gᵀx + Σ_i (weight · s_i + ½ · quadratic_weight · s_i²).

The linear term makes the penalty exact: while ``weight`` exceeds the magnitude of a row's
multiplier, rows that can hold are not relaxed (s = 0); the quadratic term keeps the QP strictly
convex (quadprog needs it). Two-sided rows are split into an upper and a lower half sharing one
slack. Solved in two stages, because rows in conflict carry multipliers of size ``weight``, which
ProxQP cannot resolve to 1e-9: (1) the penalty QP divided by ``weight`` (and ProxQP's rho alike)
gives the slacks s; (2) the penalty QP itself on the rows widened by s: its own slacks stay ~0
(they absorb the error of s), so no multiplier of size ``weight`` acts on x, which comes out as
accurate as from a nominal solve. Should stage 2 fail (ProxQP stalls where an equality pins a
relaxed row), the rows widened by s + 1e-7 (1 + s) are solved as a plain QP instead. Only the
failure path pays for this (a few ms with ProxQP).

Safety rows (``QPProblem.safety``: collision/VFI constraints) are relaxed only with
``relax_safety=True``; then a :class:`SafetyRelaxationWarning` names them and
``QPResult.relaxed`` reports them like every other relaxed row.

When a solve fails (PRIMAL_INFEASIBLE, or MAX_ITER_REACHED, which ProxQP returns for many
infeasible problems, and sometimes PRIMAL_INFEASIBLE for feasible ones) and relaxation is off or
does not help, phase 1 (stage 1 with every row relaxed, safety rows included) decides: minimal
violations > tol raise InfeasibleQPError listing them (also as ``.violations``); none means the
problem is feasible and a fresh solver answers it (``QPResult.resolved``).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from wbcvfi.errors import InfeasibleQPError, QPError, UnknownNameError

from wbcvfi.control.problem import QPProblem, QPResult, _Raw

if TYPE_CHECKING:
    from wbcvfi.control.qp import QPSolver

__all__ = ["SlackOptions", "SafetyRelaxationWarning", "slack_problem", "widened", "recover"]

_RETRY = ("PRIMAL_INFEASIBLE", "MAX_ITER_REACHED")


class SafetyRelaxationWarning(RuntimeWarning):
    """Safety (collision/VFI) rows were relaxed to make a QP feasible."""


@dataclass(frozen=True)
class SlackOptions:
    """Slack relaxation of infeasible QPs (``QPSolver(..., relax=SlackOptions(...))``).

    ``weight``: linear (exact) penalty per unit of slack [objective units per row unit]; rows that
    can hold are not relaxed while it exceeds their multipliers |z|. ``quadratic_weight``
    (½ · it · s²): strict convexity. ``rows``: "all" (every non-safety row) or the names of
    the relaxable rows.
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
            chosen = bounded & (self.relax_safety | ~p.safety_mask())
            return np.flatnonzero(chosen)
        names, safety = p.row_names(), p.safety_mask()
        index = {name: i for i, name in enumerate(names)}
        for name in self.rows:
            if name not in index:
                raise UnknownNameError("QP row", name, index, where="SlackOptions.rows")
        idx = np.array(sorted(index[name] for name in self.rows), dtype=int)
        unsafe = [names[i] for i in idx if safety[i]]
        if unsafe and not self.relax_safety:
            raise QPError(f"SlackOptions.rows names safety rows {unsafe}; set relax_safety=True to relax them", p)
        return idx[bounded[idx]]


def slack_problem(p: QPProblem, rows: np.ndarray, opts: SlackOptions, *, scale: float = 1.0) -> tuple[QPProblem, np.ndarray]:
    """The penalty QP in variables [x; s] (objective times ``scale``) and the rows split in two.

    Slack k belongs to row ``rows[k]``; the second (lower) halves of two-sided rows are appended
    after the rows of ``p``, in the order of the returned array.
    """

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
    H[:n, :n] = scale * p.H
    H[n + np.arange(k), n + np.arange(k)] = scale * opts.quadratic_weight
    relaxed = QPProblem(
        H=H, g=scale * np.concatenate([p.g, np.full(k, opts.weight)]), C=C, l=l, u=u,
        A=np.hstack([p.A, np.zeros((p.n_eq, k))]), b=p.b, lb=np.concatenate([p.lb, np.zeros(k)]),
        ub=np.concatenate([p.ub, np.full(k, np.inf)]),
    )
    return relaxed, split


def widened(p: QPProblem, rows: np.ndarray, s: np.ndarray) -> QPProblem:
    """``p`` with row ``rows[k]`` widened on both sides by ``s[k]`` where s[k] > 1e-12."""

    l, u = p.l.copy(), p.u.copy()  # type: ignore[union-attr]
    rows, s = rows[s > 1e-12], s[s > 1e-12]
    l[rows] -= s
    u[rows] += s
    return QPProblem(H=p.H, g=p.g, C=p.C, l=l, u=u, A=p.A, b=p.b, lb=p.lb if p.has_box else None,
                     ub=p.ub if p.has_box else None, names=p.names, safety=p.safety)


def _solve_penalty(solver: QPSolver, key: str, p: QPProblem, rows: np.ndarray, opts: SlackOptions,
                   scale: float) -> tuple[_Raw, np.ndarray]:
    """Solve the penalty QP (objective times ``scale``); return the answer in the terms of ``p`` and the slacks."""
    relaxed, split = slack_problem(p, rows, opts, scale=scale)
    raw = solver.helper(key, scale=scale).solve(relaxed)
    slacks = raw.x[p.n:]
    z = raw.z[: p.n_in].copy()
    z[split] += raw.z[p.n_in:]
    raw.x, raw.z, raw.z_box, raw.objective = raw.x[: p.n], z, raw.z_box[: p.n], None
    return raw, slacks


def _two_stage(solver: QPSolver, key: str, p: QPProblem, rows: np.ndarray, opts: SlackOptions) -> _Raw | None:
    """Relax ``rows`` of ``p`` in two stages (module docstring); None if a stage failed."""
    raw1, s = _solve_penalty(solver, key + "/1", p, rows, opts, 1.0 / opts.weight)
    if raw1.status != "SOLVED":
        return None
    raw2, _ = _solve_penalty(solver, key + "/2", widened(p, rows, s), rows, opts, 1.0)
    raw2.iterations += raw1.iterations
    if raw2.status != "SOLVED":  # ProxQP can stall on the penalty QP where an equality pins a relaxed row
        # (q1 = 1 with q1 <= 0.5: MAX_ITER_REACHED); the rows widened by s (plus 1e-7 (1 + s) for the error
        # of stage 1) then form a feasible QP without slacks, solved as it stands
        margin = np.where(s > 1e-12, 1e-7 * (1.0 + s), 0.0)
        raw3 = solver.helper(key + "/2w").solve(widened(p, rows, s + margin))
        raw3.iterations += raw2.iterations
        raw2 = raw3
    return raw2 if raw2.status == "SOLVED" else None


def _names(p: QPProblem, index: np.ndarray, values: np.ndarray, tol: float) -> dict[str, float]:
    names = p.row_names()
    return {names[i]: float(v) for i, v in zip(index, values) if v > tol}


def _safety_names(p: QPProblem, names: dict[str, float]) -> list[str]:
    """The safety rows among ``names``."""
    return [name for name, flag in zip(p.row_names(), p.safety_mask()) if flag and name in names]


def recover(solver: QPSolver, p: QPProblem, raw: _Raw | None, t0: float) -> QPResult:
    """Handle a failed nominal solve (``raw`` None: some l > u or lb > ub): relax, decide or raise."""
    status = "PRIMAL_INFEASIBLE" if raw is None else raw.status
    if status not in _RETRY:
        raise QPError(f"QP not solved by {solver.backend}: status {status}", p, status)
    nominal_iterations = 0 if raw is None else raw.iterations
    box = np.flatnonzero(p.lb > p.ub)  # type: ignore[operator]
    if box.size:
        pairs = ", ".join(f"x[{i}]: lb {p.lb[i]:.6g} > ub {p.ub[i]:.6g}" for i in box[:10])  # type: ignore[index]
        raise InfeasibleQPError(f"QP infeasible: box bounds with lb > ub at x{box.tolist()} ({pairs})", p,
                                "PRIMAL_INFEASIBLE")
    opts = solver.relax
    if opts is not None:
        rows = opts.select(p)
        sub = _two_stage(solver, "relax", p, rows, opts) if rows.size else None
        if sub is not None:
            relaxed = _names(p, np.arange(p.n_in), p.row_violation(sub.x), opts.tol)
            unsafe = _safety_names(p, relaxed)
            if unsafe:
                warnings.warn(f"QP infeasible: safety rows relaxed: {unsafe}", SafetyRelaxationWarning, stacklevel=3)
            return solver._result(p, sub, t0, relaxed, nominal_iterations)
    opts = opts or SlackOptions()
    everything = SlackOptions(weight=opts.weight, quadratic_weight=opts.quadratic_weight, tol=opts.tol, relax_safety=True)
    rows = everything.select(p)
    raw1, s = _solve_penalty(solver, "phase1", p, rows, everything, 1.0 / everything.weight)
    if raw1.status != "SOLVED":
        raise QPError(
            f"QP not solved by {solver.backend} (status {status}), nor with every inequality row relaxed "
            f"(status {raw1.status}): the equality and box constraints conflict, the QP is unbounded "
            f"(H singular), or the solver failed", p, status,
        )
    need = _names(p, rows, s, opts.tol)
    if not need:  # feasible after all: the nominal failure was the solver's
        sub = solver.helper("phase1/nominal").solve(p)
        if sub.status != "SOLVED":
            raise QPError(f"QP not solved by {solver.backend}: status {status} (phase 1: feasible)", p, status)
        sub.resolved = True
        return solver._result(p, sub, t0, {}, nominal_iterations + raw1.iterations)
    safe = _safety_names(p, need)
    note = f"; safety rows among them: {safe}" if safe else ""
    after = "" if solver.relax is None else " after relaxing the relaxable rows"
    err = InfeasibleQPError(
        f"QP infeasible{after} ({solver.backend} status {status}); minimal violations (phase 1): {need}{note}",
        p, "PRIMAL_INFEASIBLE",
    )
    err.violations = need  # type: ignore[attr-defined]
    raise err
