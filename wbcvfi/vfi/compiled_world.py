"""The world primitives of :class:`~wbcvfi.vfi.compiled.RowProgram` (obstacles, fixed directions) as the
operand slots its compiled call reads: [vector part 1, part 2] x xyz x (value, rate, acceleration) from a
primitive's DQ state (point p; line l, m; plane n, (d, 0, 0)), written by one compiled call per moving slot."""

from __future__ import annotations

import numba
import numpy as np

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
