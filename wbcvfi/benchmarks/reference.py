"""A fixed reference workload timed beside a benchmark: how fast this machine runs right now.

The engine's step is a mix of interpreted Python, small numpy calls, compiled numba kernels, Pinocchio and
coal. On a shared machine the same code runs at different speeds from one hour or day to the next: on this
project's 2-core machine, session 18 measured every case of ``wbcvfi bench runner`` 8–27 % slower than session
17 had, with the same engine code and the untouched numpy oracle slower by as much (``docs/PERFORMANCE.md``). A
step time alone cannot tell a slower engine from a slower machine.

:func:`reference` times one fixed piece of each kind (median per call over many batches, µs): the benchmarks
record it before and after their run, with the load average, so that two JSON files can be set side by side. It
is a yardstick for reading figures, not a correction: the issue's targets stay absolute medians.
"""

from __future__ import annotations

import os
import time
from typing import Any, Callable

import numba
import numpy as np

__all__ = ["reference", "machine_state", "hull", "hull_points", "REFERENCE_PARTS", "HULL_AXES"]

#: the parts of :func:`reference`, in order
REFERENCE_PARTS = ("python", "numpy", "numba", "pinocchio", "coal")


class _Item:
    __slots__ = ("a", "b")

    def __init__(self, a: float, b: float) -> None:
        self.a, self.b = a, b


def _python(items: list[_Item]) -> float:
    """Interpreted Python as the engine's glue runs it: attribute reads, a tuple and a branch per item."""
    s = 0.0
    for it in items:
        pair = (it.a, it.b)
        s += pair[0] * pair[1] if it.a > 0.0 else abs(pair[1])
    return s


def _numpy(v: np.ndarray, M: np.ndarray) -> float:
    """Small numpy calls as the engine makes them on 6-vectors: copies, a product, a sum, a norm check."""
    w = v.copy()
    u = M.dot(w)
    u += v
    x = np.empty(6)
    x[:] = u
    return float(x.dot(x))


@numba.njit(cache=True, nogil=True)
def _scan(V: np.ndarray, s: np.ndarray) -> tuple[int, float]:  # pragma: no cover - compiled
    """A compiled support scan (the coal rows' kind of kernel): the vertex of V (N, 3) farthest along s."""
    top, hmax = 0, -np.inf
    for j in range(V.shape[0]):
        h = V[j, 0] * s[0] + V[j, 1] * s[1] + V[j, 2] * s[2]
        if h > hmax:
            top, hmax = j, h
    return top, hmax


def _median_us(f: Callable[[], Any], batch: int, rounds: int) -> float:
    """Median time per call [µs] of ``f`` over ``rounds`` batches of ``batch`` calls (after one warm batch)."""
    for _ in range(batch):
        f()
    pc = time.perf_counter_ns
    t = np.empty(rounds)
    for r in range(rounds):
        t0 = pc()
        for _ in range(batch):
            f()
        t[r] = (pc() - t0) / batch
    return float(np.median(t)) / 1e3


#: the semi-axes [m] of the ellipsoid whose surface points make the coal workload's hull (an arm link's size)
HULL_AXES = (0.05, 0.04, 0.12)


def hull_points() -> np.ndarray:
    """The coal workload's 200 points (200, 3) [m]: on the surface of the ellipsoid :data:`HULL_AXES` (so that
    every one is a vertex of their hull), from a fixed seed."""
    axes = np.array(HULL_AXES)
    P = np.random.default_rng(180).normal(size=(200, 3)) * axes
    return P / np.linalg.norm(P / axes, axis=1)[:, None]


def hull() -> Any:
    """The coal workload's hull: qhull's convex hull of :func:`hull_points`, triangles kept as the engine's hulls keep
    them (so that GJK hill-climbs their vertices)."""
    import coal

    points = coal.StdVec_Vec3s()
    for p in hull_points():
        points.append(p)
    return coal.Convex.convexHull(points, True, "Qt")


def _workloads() -> dict[str, Callable[[], Any]]:
    import coal
    import pinocchio as pin

    rng = np.random.default_rng(18)
    items = [_Item(float(a), float(b)) for a, b in rng.normal(size=(100, 2))]
    v, M = rng.normal(size=6), rng.normal(size=(6, 6))
    V = rng.normal(size=(300, 3))
    s = np.array([0.48, 0.6, 0.64])
    model = pin.buildSampleModelManipulator()  # (6 revolute joints; no model file)
    data = model.createData()
    q, dq, z = pin.neutral(model) + 0.3, np.full(model.nv, 0.2), np.zeros(model.nv)
    shape, ball = hull(), coal.Sphere(0.05)
    T1, T2 = coal.Transform3s(), coal.Transform3s(np.eye(3), np.array([0.25, 0.05, 0.02]))
    req, res = coal.DistanceRequest(), coal.DistanceResult()

    def pinocchio_part() -> None:
        pin.crba(model, data, q)
        pin.rnea(model, data, q, dq, z)

    def coal_part() -> float:
        res.clear()
        return coal.distance(shape, T1, ball, T2, req, res)

    return {"python": lambda: _python(items), "numpy": lambda: _numpy(v, M), "numba": lambda: _scan(V, s),
            "pinocchio": pinocchio_part, "coal": coal_part}


def reference(*, rounds: int = 200) -> dict[str, float]:
    """The median time per call [µs] of each fixed workload (:data:`REFERENCE_PARTS`), and their sum ("total"):
    a 100-item Python loop, five numpy calls on 6-vectors, a compiled scan of 300 vertices, Pinocchio's crba + rnea
    on its 6-joint sample manipulator, and one coal distance between a 200-vertex hull and a ball. ``rounds``
    batches of 20 calls each (≥ 10 rounds); about 0.1 s in all."""
    if int(rounds) < 10:
        raise ValueError(f"reference: rounds must be >= 10, got {rounds!r}")
    out = {name: _median_us(f, 20, int(rounds)) for name, f in _workloads().items()}
    out["total"] = float(sum(out[name] for name in REFERENCE_PARTS))
    return out


def machine_state() -> dict[str, Any]:
    """The load average (1, 5, 15 min; None where the platform has none) and :func:`reference` now."""
    try:
        load = [float(x) for x in os.getloadavg()]
    except (AttributeError, OSError):
        load = None
    return {"load_average": load, "reference_us": reference()}
