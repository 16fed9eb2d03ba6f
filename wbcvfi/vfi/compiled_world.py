"""The world primitives of :class:`~wbcvfi.vfi.compiled.RowProgram` (obstacles, fixed directions) as the
operand slots its compiled call reads: [vector part 1, part 2] x xyz x (value, rate, acceleration) from a
primitive's DQ state (point p; line l, m; plane n, (d, 0, 0)), written by one compiled call per moving slot.

The moving point of §4.1 (:class:`~wbcvfi.vfi.obstacles.SinusoidalLinearObstacle`) has its own fill,
:func:`fill_sinusoid`: its position, velocity and acceleration computed in the call from t and the obstacle's
parameters (:func:`sinusoid_point`, the float operations of its ``state(t)`` in the same order) and written
straight into the slot, without a :class:`~wbcvfi.vfi.obstacles.PrimitiveState` or arrays per step."""

from __future__ import annotations

import math

import numba
import numpy as np

from wbcvfi.address_table import JIT_NO_REFCOUNT
from wbcvfi.errors import ShapeError
from wbcvfi.vfi.obstacles import PrimitiveState

_JIT = {"cache": True, "nogil": True}
_WORLD_KINDS = {"point": 0, "line": 1, "plane": 2}


@numba.njit(**_JIT)
def _fill_world(slot, kind, value, dot, ddot, frozen):  # noqa: ANN001, ANN202
    """slot (2, 3, 3) = [vector part 1, part 2] x xyz x (value, rate, acc) of a world primitive (point: p; line:
    l, m; plane: n, (d, 0, 0)) from its DQ value and derivatives (4,)/(8,); ``frozen``: rates and accelerations 0."""
    slot[:, :, :] = 0.0
    for t in range(1 if frozen else 3):
        a = value if t == 0 else (dot if t == 1 else ddot)
        for c in range(3):
            slot[0, c, t] = a[1 + c]
        if kind == 1:
            for c in range(3):
                slot[1, c, t] = a[5 + c]
        elif kind == 2:
            slot[1, 0, t] = a[4]


def _world_slot(state: PrimitiveState) -> np.ndarray:
    """(2, 3, 3) operand of a world primitive state: [vector part 1, part 2] x xyz x (value, rate, acc)."""
    out = np.zeros((2, 3, 3))
    _set_world(out, state, False)
    return out


def _set_world(slot: np.ndarray, state: PrimitiveState, frozen: bool) -> None:
    """Write ``state`` into a world slot (2, 3, 3) (one compiled call; ``frozen``: its rates set to 0)."""
    value, dot, ddot = state.value, state.dot, state.ddot
    if value.ndim != 1 or dot.ndim != 1 or ddot.ndim != 1:
        raise ShapeError(f"RowProgram: a world primitive must be one {state.kind}, got a batch of shape {value.shape}")
    _fill_world(slot, _WORLD_KINDS[state.kind], np.ascontiguousarray(value), np.ascontiguousarray(dot),
                np.ascontiguousarray(ddot), frozen)


@numba.njit(inline="always", **_JIT)
def sinusoid_point(t, par):  # noqa: ANN001, ANN201
    """(finite, p (3), ṗ (3), p̈ (3)) [m, m/s, m/s²] of the §4.1 point p(t) = p₀ − (b sin²(ωt) + a t)·axis at time
    t [s] from par = (a, b, ω, p₀ (3), axis (3)) (``SinusoidalLinearObstacle._fill_params``): ṗ = −(b ω sin(2ωt) +
    a)·axis, p̈ = −2 b ω² cos(2ωt)·axis, by the float operations of ``SinusoidalLinearObstacle.state`` in the same
    order (the same values, bit for bit); ``finite``: t and the nine values are finite (else the caller takes
    ``state(t)``, which raises or returns what it did)."""
    a, b, w = par[0], par[1], par[2]
    sw, s2, c2 = math.sin(w * t), math.sin(2 * w * t), math.cos(2 * w * t)
    s_, sd, sdd = b * sw * sw + a * t, b * w * s2 + a, 2 * b * w * w * c2
    ax, ay, az = par[6], par[7], par[8]
    px, py, pz = par[3] - s_ * ax, par[4] - s_ * ay, par[5] - s_ * az
    vx, vy, vz = -sd * ax, -sd * ay, -sd * az
    ux, uy, uz = -sdd * ax, -sdd * ay, -sdd * az
    ok = math.isfinite(t)
    for x in (px, py, pz, vx, vy, vz, ux, uy, uz):
        ok = ok and math.isfinite(x)
    return ok, px, py, pz, vx, vy, vz, ux, uy, uz


@numba.njit(**JIT_NO_REFCOUNT)
def fill_sinusoid(slot, t, par, frozen):  # noqa: ANN001, ANN201
    """The world slot (2, 3, 3) of the §4.1 point at time t [s] (:func:`sinusoid_point` of par): what
    :func:`_fill_world` writes from its ``state(t)``, ``frozen``: rates and accelerations 0. Returns False, writing
    nothing, if t or the state is not finite (the caller then takes the general path)."""
    ok, px, py, pz, vx, vy, vz, ux, uy, uz = sinusoid_point(t, par)
    if not ok:
        return False
    slot[:, :, :] = 0.0
    slot[0, 0, 0], slot[0, 1, 0], slot[0, 2, 0] = px, py, pz
    if not frozen:
        slot[0, 0, 1], slot[0, 1, 1], slot[0, 2, 1] = vx, vy, vz
        slot[0, 0, 2], slot[0, 1, 2], slot[0, 2, 2] = ux, uy, uz
    return True
