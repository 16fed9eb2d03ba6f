"""Shared data type of the VFI layer: a batch of distance functions and their derivatives.

Every distance-like function (Euclidean distance, squared distance, signed point-plane
distance, line-angle distance, joint-limit cone, ...) is delivered downstream as a
:class:`DistanceTerms`. With q the configuration (n coordinates) and t time,

- first order  (thesis (4.1)-(4.2), (4.21)):  ḋ = J q̇ + ζ,
- second order (thesis (4.3)-(4.6)):         d̈ = J q̈ + J̇ q̇ + ζ̇.

``zeta`` collects everything in ḋ that does not depend on q̇ (moving obstacles, time-varying
references); ``Jdot_qdot`` is the product J̇ q̇ and ``zeta_dot`` the total time derivative of ζ
along the trajectory. Units are those of the distance (m, m², rad, ...) per s or s².

:class:`Jet` is the forward-mode machinery that produces such terms: it carries a quantity with its
Jacobian, residual and their time derivatives through sums, bilinear products (cross, inner,
elementwise) and scalar functions; :meth:`Jet.terms` turns scalar jets into :class:`DistanceTerms`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from wbcvfi.errors import ShapeError

__all__ = ["DistanceTerms", "Jet", "concatenate"]


def _vec(name: str, value: object, k: int) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape == (k,):
        return a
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
        names = self.names
        if not names:
            names = [f"d{i}" for i in range(k)]
        elif type(names) is not list or not all(type(x) is str for x in names):
            names = [str(x) for x in names]
        else:
            names = list(names)
        if len(names) != k:
            raise ShapeError(f"DistanceTerms.names has {len(names)} entries for {k} rows")
        self.names = names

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
        k = self.k
        if isinstance(idx, range) and idx.step == 1 and 0 <= idx.start <= idx.stop <= k:  # a block of rows
            sl = slice(idx.start, idx.stop)
            cp = lambda a: None if a is None else a[sl].copy()  # noqa: E731 - fresh arrays, as fancy indexing gives
            return DistanceTerms(cp(self.d), cp(self.J), cp(self.zeta), cp(self.Jdot_qdot), cp(self.zeta_dot),
                                 self.names[sl])
        idx = np.asarray(idx, dtype=int)
        opt = lambda a: None if a is None else a[idx]  # noqa: E731
        return DistanceTerms(self.d[idx], self.J[idx], self.zeta[idx], opt(self.Jdot_qdot),
                             opt(self.zeta_dot), [self.names[i] for i in idx.tolist()])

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

def _cross_tensor3() -> np.ndarray:
    E = np.zeros((4, 4, 4))
    for i, j, k in ((1, 2, 3), (2, 3, 1), (3, 1, 2)):
        E[i, j, k], E[j, i, k] = 1.0, -1.0
    return E.reshape(16, 4)


_CROSS_E3 = _cross_tensor3()  # (a x b) = vec(a b^T) @ E (imaginary parts only)


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-D cross product of pure quaternions (..., 4) -> (..., 4), real parts ignored (set to 0)."""
    ab = a[..., :, None] * b[..., None, :]
    lead = ab.shape[:-2]
    return (ab.reshape(-1, 16) @ _CROSS_E3).reshape(lead + (4,))


#: Inner product over the last axis (np.vecdot on numpy >= 2, one call; einsum before).
vecdot = getattr(np, "vecdot", None) or (lambda a, b: np.einsum("...i,...i->...", a, b))
#: Matrix-vector product over the last two axes (np.matvec on numpy >= 2.2).
matvec = getattr(np, "matvec", None) or (lambda A, x: (A @ np.asarray(x)[..., None])[..., 0])


def _inner(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return vecdot(a, b)[..., None]


def _mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a * b


class Jet:
    """A batch of vector quantities X(q, t) (..., m) with their first and second time derivatives split
    as in the thesis: Ẋ = J q̇ + z and Ẍ = J q̈ + J̇ q̇ + ż.

    Everything lives in one array ("slab") ``S`` (..., R, m), component axis last, rows

    - first order  (R = 2 + n):  val, z, J[0..n)            (J[..., j, :] = ∂X/∂q_j)
    - second order (R = 4 + 2n): val, z, dot, zd, J[0..n), Jd[0..n)   (dot = Ẋ, zd = ż, Jd = J̇)

    exposed as the views ``val``, ``z``, ``J`` (..., n, m), ``dot``, ``zd``, ``Jd``. A product B(X, Y) of
    bilinear B is one gather of the operand rows, one call of B and one summation matmul (the product
    rule), so J̇ and ż come out as the *total* time derivatives of J and z — the split of d̈ used by
    (4.5)-(4.6) and (4.23). Time-only jets may have n = 0; they are zero-padded when combined.
    """

    __slots__ = ("S", "n", "second_order")

    def __init__(self, S: np.ndarray, n: int, second_order: bool) -> None:
        self.S, self.n, self.second_order = S, int(n), bool(second_order)

    # ----------------------------------------------------------------- constructors
    @classmethod
    def robot(cls, val: np.ndarray, J: np.ndarray, *, J_dot: np.ndarray | None = None,
              q_dot: np.ndarray | None = None) -> Jet:
        """Leaf moved by the robot only: val (..., m), J (..., m, n) [DQ Robotics layout], z = 0.

        Second order needs both ``J_dot`` (..., m, n) and ``q_dot`` (n,) or (..., n).
        """
        val = np.asarray(val, dtype=float)
        Jt = np.swapaxes(np.asarray(J, dtype=float), -1, -2)
        lead = np.broadcast_shapes(val.shape[:-1], Jt.shape[:-2])
        m, n = val.shape[-1], Jt.shape[-2]
        so = J_dot is not None and q_dot is not None
        S = np.zeros(lead + ((4 + 2 * n) if so else (2 + n), m))
        S[..., 0, :] = val
        if so:
            S[..., 2, :] = np.einsum("...nm,...n->...m", Jt, np.asarray(q_dot, dtype=float))
            S[..., 4:4 + n, :] = Jt
            S[..., 4 + n:, :] = np.swapaxes(np.asarray(J_dot, dtype=float), -1, -2)
        else:
            S[..., 2:, :] = Jt
        return cls(S, n, so)

    @classmethod
    def from_rows(cls, val: np.ndarray, rows: np.ndarray, dot: np.ndarray | None = None,
                  rows_dot: np.ndarray | None = None) -> Jet:
        """Leaf moved by the robot only, from the row layout: val (k, m), rows (k, n, m) (rows[:, j] = ∂X/∂q_j),
        and for second order dot = J q̇ (k, m) and rows_dot = J̇ (k, n, m) (as given by
        :meth:`wbcvfi.kinematics.Kinematics.primitive_rows`); z = ż = 0."""
        k, n, m = rows.shape
        so = rows_dot is not None
        S = np.empty((k, (4 + 2 * n) if so else (2 + n), m))
        S[:, 0] = val
        if so:
            S[:, 1] = 0.0
            S[:, 2] = dot
            S[:, 3] = 0.0
            S[:, 4:4 + n] = rows
            S[:, 4 + n:] = rows_dot
        else:
            S[:, 1] = 0.0
            S[:, 2:] = rows
        return cls(S, n, so)

    @classmethod
    def time(cls, val: np.ndarray, dot: np.ndarray | None = None, ddot: np.ndarray | None = None) -> Jet:
        """Leaf that depends on time only (an environment primitive): J = 0, z = ẋ, ż = ẍ (n = 0)."""
        val = np.asarray(val, dtype=float)
        S = np.zeros(val.shape[:-1] + (4, val.shape[-1]))
        S[..., 0, :] = val
        if dot is not None:
            S[..., 1, :] = S[..., 2, :] = dot
        if ddot is not None:
            S[..., 3, :] = ddot
        return cls(S, 0, True)

    # ------------------------------------------------------------------------ views
    @property
    def _j0(self) -> int:
        return 4 if self.second_order else 2

    val = property(lambda self: self.S[..., 0, :], doc="value (..., m)")
    z = property(lambda self: self.S[..., 1, :], doc="residual z (..., m)")
    J = property(lambda self: self.S[..., self._j0:self._j0 + self.n, :], doc="Jacobian (..., n, m)")
    dot = property(lambda self: self.S[..., 2, :] if self.second_order else None, doc="Ẋ (..., m)")
    zd = property(lambda self: self.S[..., 3, :] if self.second_order else None, doc="ż (..., m)")
    Jd = property(lambda self: self.S[..., 4 + self.n:, :] if self.second_order else None, doc="J̇ (..., n, m)")

    # ---------------------------------------------------------------------- algebra
    def first(self) -> Jet:
        """The first-order part (val, z, J)."""
        if not self.second_order:
            return self
        return Jet(self.S.take(_first_rows(self.n), axis=-2), self.n, False)

    def padded(self, n: int) -> Jet:
        """Zero Jacobian columns appended up to n (only from n = 0 or n itself)."""
        if n == self.n:
            return self
        if self.n != 0:
            raise ShapeError(f"cannot combine jets with {self.n} and {n} Jacobian columns")
        S = self.S
        extra = (2 * n) if self.second_order else n
        return Jet(np.concatenate([S, np.zeros(S.shape[:-2] + (extra, S.shape[-1]))], axis=-2), n, self.second_order)

    def _match(self, other: Jet) -> tuple[Jet, Jet]:
        n = max(self.n, other.n)
        X, Y = self.padded(n), other.padded(n)
        if X.second_order != Y.second_order:
            X, Y = X.first(), Y.first()
        return X, Y

    def _map(self, f) -> Jet:  # noqa: ANN001 - a map applied to the slab
        return Jet(f(self.S), self.n, self.second_order)

    def part(self, start: int, stop: int) -> Jet:
        """Components start:stop (e.g. P/D parts of a DQ)."""
        return self._map(lambda a: a[..., start:stop])

    def take(self, idx: np.ndarray) -> Jet:
        """Rows ``idx`` of the first leading axis."""
        return self._map(lambda a: a[idx])

    def __neg__(self) -> Jet:
        return self._map(np.negative)

    def __add__(self, other: Jet) -> Jet:
        X, Y = self._match(other)
        return Jet(X.S + Y.S, X.n, X.second_order)

    def __sub__(self, other: Jet) -> Jet:
        X, Y = self._match(other)
        return Jet(X.S - Y.S, X.n, X.second_order)

    def bilinear(self, other: Jet, B) -> Jet:  # noqa: ANN001 - B(a, b) bilinear, broadcasting
        """Z = B(X, Y) by the product rule (also for J̇ and ż)."""
        X, Y = self._match(other)
        li, ri, Sum = _product_rule(X.n, X.second_order)
        P = B(X.S.take(li, axis=-2), Y.S.take(ri, axis=-2))
        return Jet(Sum @ P, X.n, X.second_order)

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
        out = f1(x)[..., None, :] * self.S
        out[..., 0, :] = f(x)
        if self.second_order:
            g2d = f2(x) * self.dot
            out[..., 3, :] += g2d * self.z
            out[..., 4 + self.n:, :] += g2d[..., None, :] * self.J
        return Jet(out, self.n, self.second_order)

    def reciprocal(self) -> Jet:
        """1 / X elementwise."""
        return self.apply(lambda x: 1.0 / x, lambda x: -1.0 / x**2, lambda x: 2.0 / x**3)

    def where(self, mask: np.ndarray, other: Jet) -> Jet:
        """Elementwise select: self where ``mask`` (leading shape) else ``other``."""
        X, Y = self._match(other)
        return Jet(np.where(np.asarray(mask)[..., None, None], X.S, Y.S), X.n, X.second_order)

    # ----------------------------------------------------------------------- output
    def jacobian(self) -> np.ndarray:
        """J in the DQ Robotics layout (..., m, n)."""
        return np.swapaxes(self.J, -1, -2)

    def jacobian_derivative(self) -> np.ndarray:
        """J̇ in the DQ Robotics layout (..., m, n) (second order only)."""
        if not self.second_order:
            raise ShapeError("this Jet carries no second-order terms")
        return np.swapaxes(self.Jd, -1, -2)

    def terms(self, names: Sequence[str] | None = None, q_dot: np.ndarray | None = None) -> DistanceTerms:
        """Scalar jets (..., 1) -> :class:`DistanceTerms` with the leading axes flattened to k rows.

        ``q_dot`` (n,) (or one row per jet, (..., n)) forms J̇ q̇ when second-order terms are present.
        """
        if self.S.shape[-1] != 1:
            raise ShapeError(f"terms() needs scalar jets (..., 1), got components {self.S.shape[-1]}")
        S = self.S[..., 0].reshape(-1, self.S.shape[-2])
        k, j0, n = S.shape[0], self._j0, self.n
        jdqd = zd = None
        if self.second_order and q_dot is not None:
            qd = np.asarray(q_dot, dtype=float)
            Jd = S[:, 4 + n:]
            jdqd = Jd @ qd if qd.ndim == 1 else np.sum(Jd * qd.reshape(k, -1), axis=-1)
            zd = S[:, 3]
        return DistanceTerms(S[:, 0], S[:, j0:j0 + n], S[:, 1], jdqd, zd, list(names) if names else [])


_RULES: dict[tuple[int, bool], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
_FIRST: dict[int, np.ndarray] = {}


def _first_rows(n: int) -> np.ndarray:
    """Rows val, z, J of a second-order slab of width n."""
    if n not in _FIRST:
        _FIRST[n] = np.r_[0, 1, 4:4 + n]
    return _FIRST[n]


def _product_rule(n: int, second_order: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row gathers (left, right) and the 0/1 summation matrix of the product rule for slabs of width n."""
    key = (n, second_order)
    if key not in _RULES:
        if second_order:
            J, Jd = range(4, 4 + n), range(4 + n, 4 + 2 * n)
            terms = [(0, 0, 0), (1, 0, 1), (0, 1, 1), (2, 0, 2), (0, 2, 2),
                     (3, 0, 3), (1, 2, 3), (2, 1, 3), (0, 3, 3)]
            for j, jd in zip(J, Jd):
                terms += [(j, 0, j), (0, j, j), (jd, 0, jd), (j, 2, jd), (2, j, jd), (0, jd, jd)]
            R = 4 + 2 * n
        else:
            terms = [(0, 0, 0), (1, 0, 1), (0, 1, 1)]
            for j in range(2, 2 + n):
                terms += [(j, 0, j), (0, j, j)]
            R = 2 + n
        li, ri, out = (np.array(c) for c in zip(*terms))
        Sum = np.zeros((R, len(terms)))
        Sum[out, np.arange(len(terms))] = 1.0
        _RULES[key] = (li, ri, Sum)
    return _RULES[key]
