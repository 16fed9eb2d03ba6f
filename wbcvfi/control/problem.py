"""The data of one QP: :class:`QPProblem` (validated on construction) and :class:`QPResult`.

Kept apart from the solvers (:mod:`wbcvfi.control.qp`) and the slack relaxation (:mod:`wbcvfi.control.slack`)
so that both import it and neither imports the other at run time.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wbcvfi.errors import NonFiniteError, ShapeError

__all__ = ["QPProblem", "QPResult"]

_INF = np.inf


def _array(name: str, value: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    """``value`` as a C-contiguous float64 array of ``shape`` (None: any size) or ShapeError."""
    a = np.ascontiguousarray(value, dtype=np.float64)
    if a.ndim != len(shape) or any(w is not None and w != s for s, w in zip(a.shape, shape)):
        want = ", ".join("m" if w is None else str(w) for w in shape)
        raise ShapeError(f"QPProblem.{name} must have shape ({want}), got {a.shape}")
    return a


def _bounds(name: str, value: Any, size: int, fill: float, out: np.ndarray) -> None:
    """Copy the bound vector ``value`` (None: ``fill``) into ``out`` after a shape check."""
    if value is None:
        out[:] = fill
    else:
        out[:] = _array(name, value, (size,))


@dataclass(eq=False)
class QPProblem:
    """minimize ½ xᵀHx + gᵀx  s.t.  A x = b,  l ≤ C x ≤ u,  lb ≤ x ≤ ub  (validated on construction).

    ``C`` None: no inequality rows; ``l``/``u`` None: -inf/+inf (one-sided rows).
    ``A``/``b`` None: no equality. ``lb``/``ub`` None: no box (or ∓inf for the missing side).
    ``names``: one unique str per inequality row (default ``row0, row1, ...``, see :meth:`row_names`).
    ``safety``: one bool per inequality row: collision/VFI rows that are never relaxed silently
    (see :class:`~wbcvfi.control.slack.SlackOptions`); default all False.
    ``H`` must be symmetric (checked) and positive semidefinite (definite for quadprog).
    NaN anywhere, or inf in H, g, C, A, b, raises NonFiniteError; l = +inf or u = -inf too.
    After construction the arrays are float64 and ``l, lb`` / ``u, ub`` are views of
    ``lower = [l; lb]`` / ``upper = [u; ub]``.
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
    lower: np.ndarray = field(init=False, repr=False)
    upper: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        H = self.H = _array("H", self.H, (None, None))
        n = H.shape[0]
        if H.shape != (n, n):
            raise ShapeError(f"QPProblem.H must be square, got shape {H.shape}")
        self.g = _array("g", self.g, (n,))
        self.C = np.zeros((0, n)) if self.C is None else _array("C", self.C, (None, n))
        self.A = np.zeros((0, n)) if self.A is None else _array("A", self.A, (None, n))
        m, p = self.C.shape[0], self.A.shape[0]
        self.b = np.zeros(0) if self.b is None and p == 0 else _array("b", self.b, (p,))
        if not np.isfinite(H.sum() + self.g.sum() + self.C.sum() + self.A.sum() + self.b.sum()):
            for name in ("H", "g", "C", "A", "b"):
                bad = ~np.isfinite(getattr(self, name))
                if bad.any():
                    raise NonFiniteError(f"QPProblem.{name} contains NaN or inf at {np.argwhere(bad).tolist()[:10]}")
        if np.abs(H - H.T).max(initial=0.0) > 1e-9 * (1.0 + abs(H.trace())):
            raise ShapeError("QPProblem.H must be symmetric")
        self.has_box = self.lb is not None or self.ub is not None
        lower, upper = np.empty(m + n), np.empty(m + n)
        _bounds("l", self.l, m, -np.inf, lower[:m])
        _bounds("lb", self.lb, n, -np.inf, lower[m:])
        _bounds("u", self.u, m, np.inf, upper[:m])
        _bounds("ub", self.ub, n, np.inf, upper[m:])
        if not ((lower < np.inf).all() and (upper > -np.inf).all()):  # catches NaN too
            sides = (("l", lower[:m], np.inf), ("lb", lower[m:], np.inf), ("u", upper[:m], -np.inf), ("ub", upper[m:], -np.inf))
            for name, v, big in sides:
                for bad, what in ((np.isnan(v), "contains NaN"), (v == big, f"is {big} (an impossible bound)")):
                    if bad.any():
                        raise NonFiniteError(f"QPProblem.{name} {what} at index {np.flatnonzero(bad).tolist()}")
        self.lower, self.upper = lower, upper
        self.l, self.lb, self.u, self.ub = lower[:m], lower[m:], upper[:m], upper[m:]
        if self.names is not None and (len(self.names) != m or len(set(self.names)) != m):
            raise ShapeError(f"QPProblem.names must be {m} unique strings (one per row of C), got {list(self.names)}")
        if self.safety is not None:
            self.safety = np.asarray(self.safety, dtype=bool)
            if self.safety.shape != (m,):
                raise ShapeError(f"QPProblem.safety must have shape ({m},), got {self.safety.shape}")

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

    def row_names(self) -> list[str]:
        """Names of the inequality rows (``names`` or row0, row1, ...)."""
        return list(self.names) if self.names is not None else [f"row{i}" for i in range(self.n_in)]

    def safety_mask(self) -> np.ndarray:
        """Boolean mask of the safety rows."""
        return self.safety if self.safety is not None else np.zeros(self.n_in, dtype=bool)  # type: ignore[return-value]

    def objective(self, x: np.ndarray) -> float:
        """½ xᵀHx + gᵀx."""
        return float(x @ (0.5 * (self.H @ x) + self.g))

    def row_violation(self, x: np.ndarray) -> np.ndarray:
        """Per inequality row: max(l - Cx, Cx - u, 0) (units of the row)."""
        cx = self.C @ x  # type: ignore[operator]
        return np.maximum(np.maximum(self.l - cx, cx - self.u), 0.0)  # type: ignore[operator]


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
    """Backend answer before checks; ``status`` in SOLVED, PRIMAL_INFEASIBLE, MAX_ITER_REACHED, ...

    ``objective`` None: compute it from x.
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    z_box: np.ndarray
    status: str
    iterations: int
    resolved: bool = False
    objective: float | None = None
