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

__all__ = ["DistanceTerms", "Jet", "concatenate"]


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


# ---------------------------------------------------------------------------------------------
# Jet: forward-mode propagation of (value, Jacobian, residual) and their time derivatives.
# ---------------------------------------------------------------------------------------------

_I1 = np.array([2, 3, 1])
_I2 = np.array([3, 1, 2])


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-D cross product of pure quaternions (..., 4) -> (..., 4), real parts ignored (set to 0)."""
    shape = np.broadcast_shapes(a.shape, b.shape)
    out = np.zeros(shape)
    out[..., 1:] = a[..., _I1] * b[..., _I2] - a[..., _I2] * b[..., _I1]
    return out


def _inner(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=-1, keepdims=True)


def _mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a * b


class Jet:
    """A batch of vector quantities X(q, t) (..., m) with their first and second time derivatives split
    as in the thesis: Ẋ = J q̇ + z and Ẍ = J q̈ + J̇ q̇ + ż.

    Fields (component axis last; the Jacobian keeps the n columns on the axis *before* the components):

    - ``val`` (..., m); ``J`` (..., n, m) (J[..., j, :] = ∂X/∂q_j; n may be 1 for "no q-dependence");
    - ``z`` (..., m) the residual; for second order also
    - ``dot`` (..., m) = Ẋ (needs q̇ at the leaves), ``Jd`` (..., n, m) = J̇ and ``zd`` (..., m) = ż.

    Products follow the product rule, so J̇ and ż come out as the *total* time derivatives of J and z,
    which is the split of d̈ used by (4.5)-(4.6) and (4.23). Everything broadcasts over leading axes.
    """

    __slots__ = ("val", "J", "z", "dot", "Jd", "zd")

    def __init__(self, val: np.ndarray, J: np.ndarray, z: np.ndarray,
                 dot: np.ndarray | None = None, Jd: np.ndarray | None = None, zd: np.ndarray | None = None) -> None:
        self.val, self.J, self.z = val, J, z
        self.dot, self.Jd, self.zd = dot, Jd, zd

    # ----------------------------------------------------------------- constructors
    @classmethod
    def robot(cls, val: np.ndarray, J: np.ndarray, *, J_dot: np.ndarray | None = None,
              q_dot: np.ndarray | None = None) -> Jet:
        """Leaf moved by the robot only: val (..., m), J (..., m, n) [DQ Robotics layout], z = 0.

        Second order needs both ``J_dot`` (..., m, n) and ``q_dot`` (n,) or (..., n).
        """
        val = np.asarray(val, dtype=float)
        Jt = np.swapaxes(np.asarray(J, dtype=float), -1, -2)
        z = np.zeros(val.shape)
        if J_dot is None or q_dot is None:
            return cls(val, Jt, z)
        qd = np.asarray(q_dot, dtype=float)
        dot = np.einsum("...nm,...n->...m", Jt, qd)
        return cls(val, Jt, z, dot, np.swapaxes(np.asarray(J_dot, dtype=float), -1, -2), z)

    @classmethod
    def time(cls, val: np.ndarray, dot: np.ndarray | None = None, ddot: np.ndarray | None = None) -> Jet:
        """Leaf that depends on time only (an environment primitive): J = 0, z = val_dot, ż = val_ddot."""
        val = np.asarray(val, dtype=float)
        zero = np.zeros(val.shape)
        d = zero if dot is None else np.broadcast_to(np.asarray(dot, dtype=float), val.shape)
        J0 = np.zeros(val.shape[:-1] + (1, val.shape[-1]))
        dd = zero if ddot is None else np.broadcast_to(np.asarray(ddot, dtype=float), val.shape)
        return cls(val, J0, d, d, J0, dd)

    # --------------------------------------------------------------------- algebra
    @property
    def second_order(self) -> bool:
        """True if Ẋ, J̇ and ż are carried."""
        return self.dot is not None and self.Jd is not None and self.zd is not None

    def _map(self, f) -> Jet:  # noqa: ANN001 - a linear map applied to every field
        so = self.second_order
        return Jet(f(self.val), f(self.J), f(self.z), *(
            (f(self.dot), f(self.Jd), f(self.zd)) if so else (None, None, None)))

    def part(self, start: int, stop: int) -> Jet:
        """Components start:stop (e.g. P/D parts of a DQ)."""
        return self._map(lambda a: a[..., start:stop])

    def take(self, idx: np.ndarray) -> Jet:
        """Rows ``idx`` of the first leading axis."""
        return self._map(lambda a: a[idx])

    def __neg__(self) -> Jet:
        return self._map(np.negative)

    def __add__(self, other: Jet) -> Jet:
        so = self.second_order and other.second_order
        return Jet(self.val + other.val, self.J + other.J, self.z + other.z, *(
            (self.dot + other.dot, self.Jd + other.Jd, self.zd + other.zd) if so else (None, None, None)))

    def __sub__(self, other: Jet) -> Jet:
        return self + (-other)

    def bilinear(self, other: Jet, B) -> Jet:  # noqa: ANN001 - B(a, b) bilinear, broadcasting
        """Z = B(X, Y) by the product rule (also for J̇ and ż)."""
        X, Y = self, other
        Yv, Xv = Y.val[..., None, :], X.val[..., None, :]
        val = B(X.val, Y.val)
        J = B(X.J, Yv) + B(Xv, Y.J)
        z = B(X.z, Y.val) + B(X.val, Y.z)
        if not (X.second_order and Y.second_order):
            return Jet(val, J, z)
        dot = B(X.dot, Y.val) + B(X.val, Y.dot)
        Jd = B(X.Jd, Yv) + B(X.J, Y.dot[..., None, :]) + B(X.dot[..., None, :], Y.J) + B(Xv, Y.Jd)
        zd = B(X.zd, Y.val) + B(X.z, Y.dot) + B(X.dot, Y.z) + B(X.val, Y.zd)
        return Jet(val, J, z, dot, Jd, zd)

    def cross(self, other: Jet) -> Jet:
        """3-D cross product of pure-quaternion jets (..., 4)."""
        return self.bilinear(other, _cross3)

    def inner(self, other: Jet) -> Jet:
        """Inner product over components -> (..., 1)."""
        return self.bilinear(other, _inner)

    def __mul__(self, other: Jet) -> Jet:
        return self.bilinear(other, _mul)

    def apply(self, f, f1, f2) -> Jet:  # noqa: ANN001 - elementwise f with derivatives f1 = f', f2 = f''
        """Elementwise scalar function by the chain rule (J̇ = f'' Ẋ J + f' J̇_X, ż = f'' Ẋ z + f' ż_X)."""
        x = self.val
        g1 = f1(x)
        val, J, z = f(x), g1[..., None, :] * self.J, g1 * self.z
        if not self.second_order:
            return Jet(val, J, z)
        g2d = f2(x) * self.dot
        return Jet(val, J, z, g1 * self.dot, g2d[..., None, :] * self.J + g1[..., None, :] * self.Jd,
                   g2d * self.z + g1 * self.zd)

    def reciprocal(self) -> Jet:
        """1 / X elementwise."""
        return self.apply(lambda x: 1.0 / x, lambda x: -1.0 / x**2, lambda x: 2.0 / x**3)

    def where(self, mask: np.ndarray, other: Jet) -> Jet:
        """Elementwise select: self where ``mask`` (leading shape) else ``other``."""
        m = np.asarray(mask)[..., None]
        mJ = m[..., None]
        so = self.second_order and other.second_order
        return Jet(np.where(m, self.val, other.val), np.where(mJ, self.J, other.J), np.where(m, self.z, other.z),
                   *((np.where(m, self.dot, other.dot), np.where(mJ, self.Jd, other.Jd),
                      np.where(m, self.zd, other.zd)) if so else (None, None, None)))

    # --------------------------------------------------------------------- output
    def jacobian(self) -> np.ndarray:
        """J in the DQ Robotics layout (..., m, n)."""
        return np.swapaxes(self.J, -1, -2)

    def jacobian_derivative(self) -> np.ndarray:
        """J̇ in the DQ Robotics layout (..., m, n) (second order only)."""
        if self.Jd is None:
            raise ShapeError("this Jet carries no second-order terms")
        return np.swapaxes(self.Jd, -1, -2)

    def terms(self, names: Sequence[str] | None = None, q_dot: np.ndarray | None = None) -> DistanceTerms:
        """Scalar jets (..., 1) -> :class:`DistanceTerms` with the leading axes flattened to k rows.

        ``q_dot`` (n,) (or one row per jet, (..., n)) forms J̇ q̇ when second-order terms are present.
        """
        if self.val.shape[-1] != 1:
            raise ShapeError(f"terms() needs scalar jets (..., 1), got components {self.val.shape[-1]}")
        k = int(np.prod(self.val.shape[:-1], dtype=int))
        full = self.val.shape[:-1] + self.J.shape[-2:-1]
        J = np.broadcast_to(self.J[..., 0], full).reshape(k, -1)
        jdqd = zd = None
        if self.second_order and q_dot is not None:
            Jd = np.broadcast_to(self.Jd[..., 0], full).reshape(k, -1)
            qd = np.asarray(q_dot, dtype=float)
            jdqd = Jd @ qd if qd.ndim == 1 else np.sum(Jd * qd.reshape(k, -1), axis=-1)
            zd = self.zd[..., 0].reshape(-1)
        return DistanceTerms(self.val[..., 0].reshape(-1), J, self.z[..., 0].reshape(-1), jdqd, zd,
                             list(names) if names else [])
