"""First- and second-order VFI rows A u ≤ b (thesis (4.1)-(4.8), (4.22)-(4.23)).

With a distance d (:class:`~wbcvfi.vfi.types.DistanceTerms`: ḋ = J q̇ + ζ, d̈ = J q̈ + J̇ q̇ + ζ̇), a safe
distance d_safe(t) in the *same units as d* (m for signed distances, m² for squared ones: use
:meth:`SafeDistance.squared`, (4.22)-(4.23)) and the error d̃ = d − d_safe:

    ζ_safe = ζ − ḋ_safe                                  (4.2)
    β_d    = (η_d J + J̇) q̇ + η_p d̃,   β_res = ζ̇_safe + η_d ζ_safe,   ζ̇_safe = ζ̇ − d̈_safe      (4.6)

Row convention (u = q̇ for first order, u = q̈ for second order; A u ≤ b):

    side "outside" (keep d̃ ≥ 0, collision avoidance):
        first order  (4.1)  d̃̇ ≥ −η d̃              ⇔  −J q̇ ≤ η d̃ + ζ_safe
        second order (4.6)  d̃̈ ≥ −η_d d̃̇ − η_p d̃    ⇔  −J q̈ ≤ β_d + β_res
    side "inside" (keep d̃ ≤ 0, stay in a safe region):
        first order  (4.7)  d̃̇ ≤ −η d̃              ⇔   J q̇ ≤ −(η d̃ + ζ_safe)
        second order (4.8)  d̃̈ ≤ −η_d d̃̇ − η_p d̃    ⇔   J q̈ ≤ −(β_d + β_res)

i.e. A = −σ J, b = σ β with σ = +1 outside, −1 inside. Gains: η, η_d, η_p in 1/s, 1/s, 1/s².

``use_residual=False`` drops the residual terms, the "obstacle assumed static" case of §4.1 (thesis:
"setting β_res = 0"): β_res = 0 in second order and ζ_safe = 0 in first order. As in the thesis this
also drops the safe-distance derivatives and keeps J̇ q̇ as given (for a fully static view that also
removes the obstacle velocity from J̇, build the terms from :meth:`PrimitiveState.frozen` states).

Every input row gives exactly one output row; rows are never dropped. NaN/inf in the inputs or the
result raise :class:`~wbcvfi.errors.NonFiniteError` naming the rows.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wbcvfi.errors import NonFiniteError, ShapeError
from wbcvfi.vfi.types import DistanceTerms, vecdot

__all__ = [
    "SafeDistance",
    "VFIRows",
    "first_order_constraint",
    "second_order_constraint",
    "first_order_rows",
    "second_order_rows",
    "stack_vfi_rows",
]

SIDES = {"outside": 1.0, "inside": -1.0}


@dataclass(frozen=True)
class SafeDistance:
    """Safe distance d_safe(t) with its first and second time derivatives (scalars or (k,) arrays).

    Units are those of the distance it is compared with; for squared distances convert a radius r
    [m] with :meth:`squared` (D_safe = r², (4.22)).
    """

    value: float | np.ndarray
    dot: float | np.ndarray = 0.0
    ddot: float | np.ndarray = 0.0

    @classmethod
    def from_function(cls, fn: Callable[[float], tuple[Any, Any, Any]], t: float) -> SafeDistance:
        """Evaluate a time-varying safe distance ``fn(t) -> (d, ḋ, d̈)`` at t [s]."""
        v, vd, vdd = fn(t)
        return cls(v, vd, vdd)

    def squared(self) -> SafeDistance:
        """D = d², Ḋ = 2 d ḋ, D̈ = 2 (ḋ² + d d̈): the safe distance of a squared-distance row (4.22)-(4.23)."""
        v, vd, vdd = (np.asarray(a, dtype=float) for a in (self.value, self.dot, self.ddot))
        return SafeDistance(v * v, 2.0 * v * vd, 2.0 * (vd * vd + v * vdd))


@dataclass
class VFIRows:
    """Rows A u ≤ b: ``A`` (k, n), ``b`` (k,), ``names``, ``safety`` (k,) bool (collision rows; default all
    True), ``order`` (1: u = q̇, 2: u = q̈) and ``side`` (k,) of "outside"/"inside" (default "outside")."""

    A: np.ndarray
    b: np.ndarray
    names: list[str] = field(default_factory=list)
    safety: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    order: int = 1
    side: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        A = np.atleast_2d(np.asarray(self.A, dtype=float))
        b = np.atleast_1d(np.asarray(self.b, dtype=float))
        k = b.shape[0]
        if A.ndim != 2 or b.ndim != 1 or A.shape[0] != k:
            raise ShapeError(f"VFIRows: A must be (k, n) and b (k,), got {A.shape} and {b.shape}")
        names = list(self.names) if len(self.names) else [f"row{i}" for i in range(k)]
        safety = np.ones(k, bool) if np.size(self.safety) == 0 and k else np.asarray(self.safety, dtype=bool)
        side = list(self.side) if len(self.side) else ["outside"] * k
        if len(names) != k or safety.shape != (k,) or len(side) != k:
            raise ShapeError(f"VFIRows: names, safety and side need {k} entries, got {len(names)}, "
                             f"{safety.shape}, {len(side)}")
        self.A, self.b, self.names, self.safety, self.side = A, b, names, safety, side

    @property
    def k(self) -> int:
        return int(self.b.shape[0])

    def violation(self, u: np.ndarray) -> np.ndarray:
        """A u − b (k,): positive where a row is violated by the command u."""
        return self.A @ np.asarray(u, dtype=float) - self.b

    def __len__(self) -> int:
        return self.k


def stack_vfi_rows(blocks: Sequence[VFIRows]) -> VFIRows:
    """Stack row blocks of the same order and width."""
    blocks = list(blocks)
    if not blocks:
        raise ShapeError("stack_vfi_rows needs at least one block")
    if len({b.order for b in blocks}) != 1 or len({b.A.shape[1] for b in blocks}) != 1:
        raise ShapeError("cannot stack VFI rows of different order or number of columns")
    return VFIRows(np.vstack([b.A for b in blocks]), np.concatenate([b.b for b in blocks]),
                   [s for b in blocks for s in b.names], np.concatenate([b.safety for b in blocks]),
                   blocks[0].order, [s for b in blocks for s in b.side])


# ------------------------------------------------------------------------------ array level
def first_order_constraint(d: Any, J: Any, zeta: Any, *, eta: Any, d_safe: Any = 0.0, d_safe_dot: Any = 0.0,
                           sign: Any = 1.0, use_residual: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) of (4.1)/(4.7) on arrays broadcasting over leading axes: J (..., n), the rest (...).

    ``sign`` +1 keeps d̃ ≥ 0 (outside), −1 keeps d̃ ≤ 0 (inside).
    """
    d, J, zeta = np.asarray(d, float), np.asarray(J, float), np.asarray(zeta, float)
    sign = np.asarray(sign, float)
    zeta_safe = (zeta - d_safe_dot) if use_residual else 0.0
    beta = np.asarray(eta, float) * (d - d_safe) + zeta_safe
    if sign.ndim == 0:  # one side for every row
        return (-sign) * J, sign * beta
    return -sign[..., None] * J, sign * beta


def second_order_constraint(d: Any, J: Any, zeta: Any, Jdot_qdot: Any, zeta_dot: Any, q_dot: Any, *, eta_d: Any,
                            eta_p: Any, d_safe: Any = 0.0, d_safe_dot: Any = 0.0, d_safe_ddot: Any = 0.0,
                            sign: Any = 1.0, use_residual: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) of (4.6)/(4.8) on arrays: J (..., n), q_dot (n,) or (..., n), the rest (...).

    b = σ (β_d + β_res), β_d = η_d J q̇ + J̇ q̇ + η_p d̃, β_res = ζ̇_safe + η_d ζ_safe (0 if not use_residual).
    """
    d, J = np.asarray(d, float), np.asarray(J, float)
    eta_d, eta_p, sign = np.asarray(eta_d, float), np.asarray(eta_p, float), np.asarray(sign, float)
    Jqd = vecdot(J, np.asarray(q_dot, float))
    beta_d = eta_d * Jqd + np.asarray(Jdot_qdot, float) + eta_p * (d - d_safe)
    beta_res = 0.0
    if use_residual:
        beta_res = (np.asarray(zeta_dot, float) - d_safe_ddot) + eta_d * (np.asarray(zeta, float) - d_safe_dot)
    if sign.ndim == 0:  # one side for every row
        return (-sign) * J, sign * (beta_d + beta_res)
    return -sign[..., None] * J, sign * (beta_d + beta_res)


# ------------------------------------------------------------------------------ DistanceTerms level
def _per_row(name: str, value: Any, k: int, names: list[str]) -> np.ndarray | float:
    """A scalar (returned as a float: it broadcasts in the formulas) or a (k,) array, checked finite."""
    if type(value) is float or type(value) is int:
        if math.isfinite(value):
            return float(value)
        value = float(value)
    a = np.asarray(value, dtype=float)
    if a.ndim > 1 or (a.ndim == 1 and a.shape != (k,)):
        raise ShapeError(f"{name} must be a scalar or have shape ({k},) (one per row), got {a.shape}")
    if a.ndim == 0 and math.isfinite(a):
        return float(a)
    if a.ndim == 1 and math.isfinite(np.vdot(a, a)):
        return a
    a = np.broadcast_to(a, (k,))
    bad = ~np.isfinite(a)
    if bad.any():
        raise NonFiniteError(f"{name} is NaN/inf for rows {[names[i] for i in np.flatnonzero(bad)]}")
    return a


def _sides(side: str | Sequence[str], k: int) -> tuple[list[str], np.ndarray | float]:
    """Row sides and their signs σ (a float when all rows share one side)."""
    if isinstance(side, str):
        if side not in SIDES:
            raise ShapeError(f"side must be 'outside' or 'inside', got {side!r}")
        return [side] * k, SIDES[side]
    sides = list(side)
    if len(sides) != k:
        raise ShapeError(f"side must be one string or {k} strings, got {len(sides)}")
    for s in sides:
        if s not in SIDES:
            raise ShapeError(f"side must be 'outside' or 'inside', got {s!r}")
    return sides, np.array([SIDES[s] for s in sides])


def _finite(*arrays: np.ndarray | None) -> bool:
    """True if every entry is finite: one ``vdot`` per array (no floating-point warnings; the exact test if a
    sum of squares overflows)."""
    for a in arrays:
        if a is not None and not math.isfinite(np.vdot(a, a)) and not np.isfinite(a).all():
            return False
    return True


def _check_rows(names: list[str], **arrays: np.ndarray) -> None:
    """Raise NonFiniteError naming every row with a NaN/inf in any of ``arrays`` ((k,) or (k, n))."""
    for what, a in arrays.items():
        if a is None:
            continue
        fin = np.isfinite(a) if a.ndim == 1 else np.isfinite(a).all(axis=1)
        if not fin.all():
            bad = [names[i] for i in np.flatnonzero(~fin)]
            raise NonFiniteError(f"VFI row(s) {bad}: {what} contains NaN or inf")


def _common(terms: DistanceTerms, d_safe: Any, side: Any, safety: Any) -> tuple[SafeDistance, list[str], Any, np.ndarray]:
    if not isinstance(terms, DistanceTerms):
        raise ShapeError(f"expected DistanceTerms, got {type(terms).__name__}")
    k, names = terms.k, terms.names
    if not _finite(terms.d, terms.J, terms.zeta):
        _check_rows(names, d=terms.d, J=terms.J, zeta=terms.zeta)
    sd = d_safe if isinstance(d_safe, SafeDistance) else SafeDistance(d_safe)
    sd = SafeDistance(*(_per_row(f"d_safe{s}", getattr(sd, a), k, names)
                        for s, a in (("", "value"), ("_dot", "dot"), ("_ddot", "ddot"))))
    sides, sign = _sides(side, k)
    if safety is True or safety is False:
        return sd, sides, sign, np.full(k, safety)
    saf = np.asarray(safety, dtype=bool)
    if saf.ndim > 1 or (saf.ndim == 1 and saf.shape != (k,)):
        raise ShapeError(f"safety must be a bool or have shape ({k},), got {saf.shape}")
    return sd, sides, sign, np.broadcast_to(saf, (k,)).copy()


def _finish(terms: DistanceTerms, A: np.ndarray, b: np.ndarray, safety: np.ndarray, order: int,
            sides: list[str]) -> VFIRows:
    if not _finite(A, b):
        _check_rows(terms.names, A=A, b=b)
    return VFIRows(A, b, list(terms.names), safety, order, sides)


def first_order_rows(terms: DistanceTerms, *, eta: Any, d_safe: Any = 0.0, side: str | Sequence[str] = "outside",
                     use_residual: bool = True, safety: Any = True) -> VFIRows:
    """First-order VFI rows (4.1)/(4.7) in joint velocities: A q̇ ≤ b.

    ``eta`` [1/s] scalar or per row (negative values are allowed, e.g. to push a distance up, §6.2);
    ``d_safe`` scalar, per-row array, or :class:`SafeDistance` (units of ``terms.d``); ``safety`` flags
    collision rows (bool or per row).
    """
    sd, sides, sign, saf = _common(terms, d_safe, side, safety)
    eta = _per_row("eta", eta, terms.k, terms.names)
    with np.errstate(all="ignore"):  # non-finite results are reported by _finish, naming the rows
        A, b = first_order_constraint(terms.d, terms.J, terms.zeta, eta=eta, d_safe=sd.value, d_safe_dot=sd.dot,
                                      sign=sign, use_residual=use_residual)
    return _finish(terms, A, b, saf, 1, sides)


def second_order_rows(terms: DistanceTerms, q_dot: Any, *, eta_d: Any, eta_p: Any, d_safe: Any = 0.0,
                      side: str | Sequence[str] = "outside", use_residual: bool = True, safety: Any = True) -> VFIRows:
    """Second-order VFI rows (4.6)/(4.8) in joint accelerations: A q̈ ≤ b.

    ``terms`` must carry ``Jdot_qdot`` (and ``zeta_dot``); ``q_dot`` (n,) [rad/s, m/s]; ``eta_d`` [1/s] and
    ``eta_p`` [1/s²] scalar or per row. Lemma 4.1's conditions are *not* checked here (see
    :func:`wbcvfi.vfi.lemma.check_lemma_4_1`).
    """
    sd, sides, sign, saf = _common(terms, d_safe, side, safety)
    if not terms.has_second_order:
        raise ShapeError(f"rows {terms.names[:3]}...: second-order rows need Jdot_qdot/zeta_dot "
                         "(build the terms with second_order=True)")
    q_dot = np.asarray(q_dot, dtype=float)
    if q_dot.shape != (terms.n,):
        raise ShapeError(f"q_dot must have shape ({terms.n},), got {q_dot.shape}")
    if not _finite(q_dot):
        raise NonFiniteError(f"q_dot contains NaN or inf (rows {terms.names})")
    if not _finite(terms.Jdot_qdot, terms.zeta_dot):
        _check_rows(terms.names, Jdot_qdot=terms.Jdot_qdot, zeta_dot=terms.zeta_dot)
    eta_d = _per_row("eta_d", eta_d, terms.k, terms.names)
    eta_p = _per_row("eta_p", eta_p, terms.k, terms.names)
    with np.errstate(all="ignore"):
        A, b = second_order_constraint(terms.d, terms.J, terms.zeta, terms.Jdot_qdot, terms.zeta_dot, q_dot,
                                       eta_d=eta_d, eta_p=eta_p, d_safe=sd.value, d_safe_dot=sd.dot,
                                       d_safe_ddot=sd.ddot, sign=sign, use_residual=use_residual)
    return _finish(terms, A, b, saf, 2, sides)
