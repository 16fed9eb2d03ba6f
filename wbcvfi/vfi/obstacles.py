"""Environment primitives for VFIs: static or moving points, lines and planes (thesis §3.2, §4.1).

A primitive's state at time t is a :class:`PrimitiveState`: its DQ value (point: pure quaternion (..., 4)
[m]; line: Plücker line l + ε m (..., 8); plane: n + ε d (..., 8)) with first and second time derivatives
(per s, per s²). These feed the residuals ζ and ζ̇ of the distance functions (4.2), (4.6), (4.21).

Obstacles:

- :class:`PrimitiveState` itself (a snapshot: value/velocity/acceleration given, e.g. from a sensor);
- :class:`StaticObstacle` (derivatives zero);
- :class:`TrajectoryObstacle` (callable ``t -> (value, value_dot, value_ddot)``);
- :class:`SinusoidalLinearObstacle`, the moving point of §4.1: p_s(t) = p_s(0) − (b sin²(ωt) + a t)·axis.

:func:`point_state`, :func:`line_state` and :func:`plane_state` build states from Cartesian motion
(point, direction/normal and their derivatives, 3-vectors), with the moment m = p × l and the offset
d = <p, n> differentiated analytically by the product rule (via :class:`wbcvfi.vfi.types.Jet`).
"""

from __future__ import annotations

import math

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wbcvfi.errors import ShapeError, UnknownNameError
from wbcvfi.vfi.types import Jet

__all__ = [
    "KINDS",
    "PrimitiveState",
    "Obstacle",
    "StaticObstacle",
    "TrajectoryObstacle",
    "SinusoidalLinearObstacle",
    "point_state",
    "line_state",
    "plane_state",
]

KINDS = {"point": 4, "line": 8, "plane": 8}
"""Primitive kinds and the size of their DQ representation."""


def _kind(kind: str) -> int:
    if kind not in KINDS:
        raise UnknownNameError("primitive kind", kind, KINDS)
    return KINDS[kind]


@dataclass(frozen=True)
class PrimitiveState:
    """Value and first/second time derivatives of an environment primitive (arrays (..., 4) or (..., 8))."""

    kind: str
    value: np.ndarray
    dot: np.ndarray = field(default=None)  # type: ignore[assignment]
    ddot: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        m = _kind(self.kind)
        v = np.asarray(self.value, dtype=float)
        if v.ndim == 0 or v.shape[-1] != m:
            raise ShapeError(f"{self.kind} value must have shape (..., {m}), got {v.shape}")
        object.__setattr__(self, "value", v)
        for name in ("dot", "ddot"):
            a = getattr(self, name)
            a = np.zeros(v.shape) if a is None else np.asarray(a, dtype=float)
            if a.shape != v.shape:
                raise ShapeError(f"{self.kind} {name} must have shape {v.shape}, got {a.shape}")
            object.__setattr__(self, name, a)
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(self.dot)) and np.all(np.isfinite(self.ddot))):
            raise ShapeError(f"{self.kind} state contains NaN or inf")

    def state(self, t: float = 0.0) -> PrimitiveState:  # noqa: ARG002 - a snapshot ignores t
        """The snapshot itself (so a state can be used wherever an obstacle is expected)."""
        return self

    @classmethod
    def _of_rows(cls, X: np.ndarray) -> PrimitiveState:
        """A point state from the rows of X (3, 4): pure quaternions of p, ṗ, p̈ (finite, computed by the library)."""
        out = object.__new__(cls)
        set_ = object.__setattr__
        set_(out, "value", X[0])
        set_(out, "dot", X[1])
        set_(out, "ddot", X[2])
        set_(out, "kind", "point")
        return out

    def frozen(self) -> PrimitiveState:
        """Same value with zero derivatives: the "obstacle assumed static" view of §4.1."""
        return PrimitiveState(self.kind, self.value)


class Obstacle:
    """Base class: an environment primitive whose state is a function of time t [s]."""

    kind: str = "point"

    def state(self, t: float) -> PrimitiveState:
        """Value and derivatives at time t."""
        raise NotImplementedError


class StaticObstacle(Obstacle):
    """A fixed primitive (value (4,)/(8,) in DQ form; derivatives zero)."""

    def __init__(self, kind: str, value: np.ndarray) -> None:
        self.kind = kind
        self._state = PrimitiveState(kind, value)

    def state(self, t: float = 0.0) -> PrimitiveState:  # noqa: ARG002
        return self._state


class TrajectoryObstacle(Obstacle):
    """A primitive given by a callable ``fn(t) -> (value, value_dot, value_ddot)`` in DQ form,
    or ``-> PrimitiveState``."""

    def __init__(self, kind: str, fn: Callable[[float], Any]) -> None:
        _kind(kind)
        self.kind = kind
        self.fn = fn

    def state(self, t: float) -> PrimitiveState:
        out = self.fn(t)
        if isinstance(out, PrimitiveState):
            if out.kind != self.kind:
                raise ShapeError(f"trajectory returned a {out.kind}, expected a {self.kind}")
            return out
        try:
            value, dot, ddot = out
        except (TypeError, ValueError):
            raise ShapeError("trajectory callable must return (value, value_dot, value_ddot) or a PrimitiveState") from None
        return PrimitiveState(self.kind, value, dot, ddot)


class SinusoidalLinearObstacle(Obstacle):
    """Moving point of §4.1: p_s(t) = p_s(0) − (b sin²(ωt) + a t)·axis.

    ṗ_s = −(b ω sin(2ωt) + a)·axis, p̈_s = −2 b ω² cos(2ωt)·axis (analytic).
    Thesis values: p_s(0) = (0.23, 0.24, 0.8) m, a = 0.1 m/s, b = 0.2 m, ω = 0.6 rad/s. The axis is
    illegible in the OCR (the text reads "(b sin(ωt)² + at})"); the default here is the world z axis
    (the obstacle moves down), a choice, not a reading. Parameters broadcast: p0 (..., 3), a/b/omega (...)
    give a batch of obstacles.
    """

    kind = "point"

    def __init__(self, p0: np.ndarray = (0.23, 0.24, 0.8), *, a: float | np.ndarray = 0.1,
                 b: float | np.ndarray = 0.2, omega: float | np.ndarray = 0.6,
                 axis: np.ndarray = (0.0, 0.0, 1.0)) -> None:
        self.p0 = np.asarray(p0, dtype=float)
        ax = np.asarray(axis, dtype=float)
        if self.p0.shape[-1:] != (3,) or ax.shape[-1:] != (3,):
            raise ShapeError(f"p0 and axis must be 3-vectors, got {self.p0.shape} and {ax.shape}")
        n = np.linalg.norm(ax, axis=-1, keepdims=True)
        if np.any(n < 1e-12):
            raise ShapeError("axis must be non-zero")
        self.axis = ax / n
        self.a, self.b, self.omega = (np.asarray(x, dtype=float)[..., None] for x in (a, b, omega))
        # one obstacle (not a batch): scalar parameters for the per-step state
        self._scalar = None
        self._fill_params: np.ndarray | None = None
        if self.p0.shape == (3,) and self.axis.shape == (3,) and all(x.size == 1 for x in (self.a, self.b, self.omega)):
            self._scalar = (float(self.a.ravel()[0]), float(self.b.ravel()[0]), float(self.omega.ravel()[0]))
            self._scalar_p0, self._scalar_axis = tuple(map(float, self.p0)), tuple(map(float, self.axis))
            # the same parameters for the compiled per-step fills (wbcvfi.vfi.compiled_world.sinusoid_point)
            self._fill_params = np.array([*self._scalar, *self._scalar_p0, *self._scalar_axis])

    def fill_params(self) -> np.ndarray | None:
        """(a [m/s], b [m], ω [rad/s], p₀ (3) [m], unit axis (3)) as one array (9,) for the compiled fills that write
        this obstacle's state at t straight into their arrays (:func:`~wbcvfi.vfi.compiled_world.fill_sinusoid`,
        :func:`~wbcvfi.vfi.geometry_place.place_sinusoid`: the values of :meth:`state`, bit for bit); None for a
        batch of obstacles or a subclass with its own :meth:`state` (then :meth:`state` is read)."""
        return self._fill_params if type(self).state is SinusoidalLinearObstacle.state else None

    def position(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p, ṗ, p̈) as 3-vectors [m, m/s, m/s²]."""
        a, b, w = self.a, self.b, self.omega
        s = b * np.sin(w * t) ** 2 + a * t
        s_dot = b * w * np.sin(2 * w * t) + a
        s_ddot = 2 * b * w**2 * np.cos(2 * w * t)
        return self.p0 - s * self.axis, -s_dot * self.axis, -s_ddot * self.axis

    def state(self, t: float) -> PrimitiveState:
        """The point state at t [s] (the last one is kept: a control step reads it several times)."""
        t = float(t)
        last = getattr(self, "_last", None)
        if last is not None and last[0] == t:
            return last[1]
        if self._scalar is not None and math.isfinite(t):  # the same formulas on scalars (a control step's cost)
            a, b, w = self._scalar
            sw, s2, c2 = math.sin(w * t), math.sin(2 * w * t), math.cos(2 * w * t)
            s_, sd, sdd = b * sw * sw + a * t, b * w * s2 + a, 2 * b * w * w * c2
            (px, py, pz), (ax, ay, az) = self._scalar_p0, self._scalar_axis  # (the float64 operations of numpy's)
            st = PrimitiveState._of_rows(np.array(((0.0, px - s_ * ax, py - s_ * ay, pz - s_ * az),
                                                   (0.0, -sd * ax, -sd * ay, -sd * az),
                                                   (0.0, -sdd * ax, -sdd * ay, -sdd * az))))
        else:
            st = point_state(*self.position(t))
        self._last = (t, st)
        return st


def _pure(v: Any, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape[-1:] != (3,):
        raise ShapeError(f"{name} must be a 3-vector (..., 3), got {v.shape}")
    return np.concatenate([np.zeros(v.shape[:-1] + (1,)), v], axis=-1)


def _time_jet(x: Any, xd: Any, xdd: Any, name: str) -> Jet:
    x = _pure(x, name)
    zero = np.zeros(x.shape)
    return Jet.time(x, zero if xd is None else _pure(xd, name + "_dot"), zero if xdd is None else _pure(xdd, name + "_ddot"))


def _unit(u: Jet, name: str) -> None:
    if not np.allclose(np.linalg.norm(u.val, axis=-1), 1.0, atol=1e-9):
        raise ShapeError(f"{name} must be a unit vector")


def point_state(p: Any, p_dot: Any = None, p_ddot: Any = None) -> PrimitiveState:
    """Point state from Cartesian position/velocity/acceleration (..., 3) [m, m/s, m/s²]."""
    j = _time_jet(p, p_dot, p_ddot, "p")
    return PrimitiveState("point", j.val, j.z, j.zd)


def line_state(p: Any, direction: Any, p_dot: Any = None, p_ddot: Any = None,
               direction_dot: Any = None, direction_ddot: Any = None) -> PrimitiveState:
    """Plücker line l + ε p × l through p along the unit ``direction`` (4.24), with derivatives."""
    P = _time_jet(p, p_dot, p_ddot, "p")
    L = _time_jet(direction, direction_dot, direction_ddot, "direction")
    _unit(L, "direction")
    M = P.cross(L)
    cat = lambda a, b: np.concatenate([a, b], axis=-1)  # noqa: E731
    return PrimitiveState("line", cat(L.val, M.val), cat(L.z, M.z), cat(L.zd, M.zd))


def plane_state(p: Any, normal: Any, p_dot: Any = None, p_ddot: Any = None,
                normal_dot: Any = None, normal_ddot: Any = None) -> PrimitiveState:
    """Plane n + ε <p, n> through p with unit ``normal`` (§3.2), with derivatives."""
    P = _time_jet(p, p_dot, p_ddot, "p")
    N = _time_jet(normal, normal_dot, normal_ddot, "normal")
    _unit(N, "normal")
    D = P.inner(N)
    out = []
    for a, b in ((N.val, D.val), (N.z, D.z), (N.zd, D.zd)):
        o = np.zeros(a.shape[:-1] + (8,))
        o[..., :4], o[..., 4:5] = a, b
        out.append(o)
    return PrimitiveState("plane", *out)
