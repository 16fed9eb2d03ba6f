"""Shared data type of the VFI layer: a batch of distance functions and their derivatives.

Every distance-like function (Euclidean distance, squared distance, signed point-plane
distance, line-angle distance, joint-limit cone, ...) is delivered downstream as a
:class:`DistanceTerms`. With q the configuration (n coordinates) and t time,

- first order  (thesis (4.1)-(4.2), (4.21)):  ḋ = J q̇ + ζ,
- second order (thesis (4.3)-(4.6)):         d̈ = J q̈ + J̇ q̇ + ζ̇.

``zeta`` collects everything in ḋ that does not depend on q̇ (moving obstacles, time-varying
references); ``Jdot_qdot`` is the product J̇ q̇ and ``zeta_dot`` the total time derivative of ζ
along the trajectory. Units are those of the distance (m, m², rad, ...) per s or s².
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from wbcvfi.errors import ShapeError

__all__ = ["DistanceTerms", "concatenate"]


def _vec(name: str, value: object, k: int) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(k, float(a))
    if a.shape != (k,):
        raise ShapeError(f"DistanceTerms.{name} must have shape ({k},), got {a.shape}")
    return a


@dataclass
class DistanceTerms:
    """k distance functions d_i(q, t) with Jacobian J (k, n) and residual ζ (k,).

    Attributes:
        d: (k,) values.
        J: (k, n) Jacobian ∂d/∂q.
        zeta: (k,) residual so that ḋ = J q̇ + ζ (zeros if omitted).
        Jdot_qdot: (k,) J̇ q̇ for second-order rows, or ``None``.
        zeta_dot: (k,) ζ̇ for second-order rows, or ``None`` (zeros if Jdot_qdot given).
        names: k row names (default ``d0, d1, ...``).

    Construction validates and copies to float arrays; shapes are checked against ``d``.
    """

    d: np.ndarray
    J: np.ndarray
    zeta: np.ndarray | None = None
    Jdot_qdot: np.ndarray | None = None
    zeta_dot: np.ndarray | None = None
    names: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        d = np.asarray(self.d, dtype=float)
        if d.ndim == 0:
            d = d.reshape(1)
        if d.ndim != 1:
            raise ShapeError(f"DistanceTerms.d must be 1-D (k,), got shape {d.shape}")
        k = d.shape[0]
        J = np.asarray(self.J, dtype=float)
        if J.ndim == 1 and k == 1:
            J = J.reshape(1, -1)
        if J.ndim != 2 or J.shape[0] != k:
            raise ShapeError(f"DistanceTerms.J must have shape ({k}, n), got {J.shape}")
        self.d, self.J = d, J
        self.zeta = np.zeros(k) if self.zeta is None else _vec("zeta", self.zeta, k)
        if self.Jdot_qdot is not None:
            self.Jdot_qdot = _vec("Jdot_qdot", self.Jdot_qdot, k)
            self.zeta_dot = np.zeros(k) if self.zeta_dot is None else _vec("zeta_dot", self.zeta_dot, k)
        elif self.zeta_dot is not None:
            self.zeta_dot = _vec("zeta_dot", self.zeta_dot, k)
        names = list(self.names) if self.names else [f"d{i}" for i in range(k)]
        if len(names) != k:
            raise ShapeError(f"DistanceTerms.names has {len(names)} entries for {k} rows")
        self.names = [str(s) for s in names]

    @property
    def k(self) -> int:
        """Number of distance functions (rows)."""
        return int(self.d.shape[0])

    @property
    def n(self) -> int:
        """Number of configuration coordinates (columns of J)."""
        return int(self.J.shape[1])

    @property
    def has_second_order(self) -> bool:
        """True if J̇ q̇ is available (ζ̇ then defaults to zero)."""
        return self.Jdot_qdot is not None

    def d_dot(self, qdot: np.ndarray) -> np.ndarray:
        """ḋ = J q̇ + ζ (k,)."""
        return self.J @ np.asarray(qdot, dtype=float) + self.zeta

    def select(self, idx: Sequence[int] | np.ndarray) -> DistanceTerms:
        """Rows ``idx`` as a new :class:`DistanceTerms`."""
        idx = np.asarray(idx, dtype=int)
        opt = lambda a: None if a is None else a[idx]  # noqa: E731
        return DistanceTerms(self.d[idx], self.J[idx], self.zeta[idx], opt(self.Jdot_qdot),
                             opt(self.zeta_dot), [self.names[i] for i in idx])

    @classmethod
    def concatenate(cls, parts: Sequence[DistanceTerms]) -> DistanceTerms:
        """Stack several batches (same n). Second-order terms are kept only if every part has them."""
        return concatenate(parts)

    def __len__(self) -> int:
        return self.k


def concatenate(parts: Sequence[DistanceTerms]) -> DistanceTerms:
    """Stack :class:`DistanceTerms` row-wise; all parts must share n.

    ``Jdot_qdot``/``zeta_dot`` survive only if every part carries second-order terms; a mix
    raises :class:`ShapeError` (silently dropping them would make second-order rows wrong).
    """
    parts = list(parts)
    if not parts:
        raise ShapeError("concatenate needs at least one DistanceTerms")
    ns = {p.n for p in parts}
    if len(ns) != 1:
        raise ShapeError(f"cannot concatenate DistanceTerms with different n: {sorted(ns)}")
    so = [p.has_second_order for p in parts]
    if any(so) and not all(so):
        missing = [p.names[0] if p.names else "?" for p, s in zip(parts, so) if not s]
        raise ShapeError(f"some parts lack second-order terms (first rows: {missing})")
    cat = lambda attr: np.concatenate([getattr(p, attr) for p in parts])  # noqa: E731
    return DistanceTerms(
        cat("d"), np.vstack([p.J for p in parts]), cat("zeta"),
        cat("Jdot_qdot") if all(so) else None,
        cat("zeta_dot") if all(so) else None,
        [s for p in parts for s in p.names],
    )
