"""Zero-copy numpy views of Pinocchio's geometry placements and coal's distance results.

Reading a scene's results through the Python bindings costs ~0.5–1 µs a value (``oMg[i].homogeneous``,
``distanceResults[i].min_distance``, ``getNearestPoint1()``, ``normal``): more than coal's own queries
(~1 µs a hull pair). Both live in ``std::vector`` s of fixed size inside a ``GeometryData`` that never
reallocates after construction, so one strided numpy view over each vector reads them all at once,
exactly (the same doubles: outcomes are bit-identical to the binding reads).

The layouts are not assumed, they are measured:

- placements (``pin.SE3``: an Eigen 3×3 rotation, column-major, then the translation): eigenpy returns
  ``oMg[i].rotation`` / ``.translation`` as views of the C++ memory, so their addresses and strides give the
  layout; :func:`placement_view` checks them for every geometry (else None: the bindings are used);
- distance results (``coal::DistanceResult``): ``normal`` is a view; the offsets of ``min_distance`` and
  ``nearest_points[0]`` (not exposed as views) are found once per process on a probe scene of three
  spheres with distinct known results (:func:`result_layout`), and the caller
  (:class:`~wbcvfi.vfi.geometry_model.PairModel`) checks the view against the bindings on its first real
  query before trusting it.

The views do not keep their ``GeometryData`` alive: their owner must (``PairModel`` holds both).
"""

from __future__ import annotations

import ctypes
from typing import Any

import coal
import numba
import numpy as np
import pinocchio as pin

from wbcvfi.address_table import JIT_NO_REFCOUNT

__all__ = ["object_placement_view", "placement_view", "read_results", "result_layout", "result_view",
           "unpack_placements"]

_JIT = {"cache": True, "nogil": True}
_JIT_NO_RC = JIT_NO_REFCOUNT  # (no reference counting: kernels that allocate nothing; wbcvfi.address_table)
_F8 = 8  # bytes of a double


def _address(a: np.ndarray) -> int:
    return int(a.__array_interface__["data"][0])


def _view(address: int, shape: tuple[int, int], strides: tuple[int, int]) -> np.ndarray:
    """A writable float64 view (shape) with byte ``strides`` of the memory at ``address``."""
    span = (shape[0] - 1) * strides[0] + (shape[1] - 1) * strides[1] + _F8 if shape[0] and shape[1] else 0
    buf = (ctypes.c_char * max(span, 1)).from_address(address)
    return np.ndarray(shape, np.float64, buffer=buf, offset=0, strides=strides)


def _se3_layout(M: Any) -> int | None:
    """Address of an SE3's 12 doubles (rotation column-major, then translation), None if not laid out so."""
    R, p = M.rotation, M.translation
    if R.flags["OWNDATA"] or p.flags["OWNDATA"] or R.strides != (_F8, 3 * _F8) or p.strides != (_F8,):
        return None
    a = _address(R)
    return a if _address(p) == a + 9 * _F8 else None


def placement_view(gd: pin.GeometryData) -> np.ndarray | None:
    """(g, 12) view of ``gd.oMg``: per geometry the rotation column-major (9) then the translation (3);
    None if the vector is not one evenly strided block of such SE3s (then read ``.homogeneous``)."""
    oMg = gd.oMg
    g = len(oMg)
    addresses = [_se3_layout(oMg[i]) for i in range(g)]
    if g == 0 or any(a is None for a in addresses):
        return None
    stride = addresses[1] - addresses[0] if g > 1 else 12 * _F8
    if stride < 12 * _F8 or any(addresses[i] != addresses[0] + i * stride for i in range(g)):
        return None
    return _view(addresses[0], (g, 12), (stride, _F8))


def object_placement_view(gm: pin.GeometryModel, gid: int) -> np.ndarray | None:
    """(12,) view of the placement of geometry ``gid`` of ``gm`` (rotation column-major, translation): writing
    it moves the geometry (as ``gm.geometryObjects[gid].placement = M``); None if not so laid out."""
    a = _se3_layout(gm.geometryObjects[gid].placement)
    if a is None or a != _se3_layout(gm.geometryObjects[gid].placement):  # (the same object at every access)
        return None
    return _view(a, (1, 12), (12 * _F8, _F8))[0]


_LAYOUT: list[Any] = []  # [(stride, offset of min_distance, offset of nearest_points[0]) or None], once


def _find(block: np.ndarray, values: np.ndarray) -> list[int]:
    """Positions j where block[j:j + len(values)] == values exactly."""
    m = len(values)
    return [j for j in range(len(block) - m + 1) if np.array_equal(block[j:j + m], values)]


def result_layout() -> tuple[int, int, int] | None:
    """(stride, offset of ``min_distance``, offset of ``nearest_points[0]``) in bytes relative to ``normal`` of
    a ``coal::DistanceResult`` in a GeometryData's vector, measured once on a probe scene of three spheres
    (None if the values cannot be located uniquely)."""
    if _LAYOUT:
        return _LAYOUT[0]
    gm = pin.GeometryModel()
    centres = [(0.3, 0.5, 0.7), (1.1, -0.4, 2.3), (-0.9, 1.7, -0.6), (2.9, 0.35, 1.45)]
    for i, c in enumerate(centres):
        gm.addGeometryObject(pin.GeometryObject(f"s{i}", 0, 0, pin.SE3(np.eye(3), np.array(c)),
                                                coal.Sphere(0.1 + 0.05 * i)))
    for j in (1, 2, 3):
        gm.addCollisionPair(pin.CollisionPair(0, j))
    gd = pin.GeometryData(gm)
    pin.updateGeometryPlacements(pin.Model(), pin.Data(pin.Model()), gm, gd)
    pin.computeDistances(gm, gd)
    res = gd.distanceResults
    layout = None
    anchors = [_address(res[i].normal) for i in range(3)]
    stride = anchors[1] - anchors[0]
    if stride > 0 and anchors[2] - anchors[1] == stride and not res[1].normal.flags["OWNDATA"]:
        lo = -stride // _F8 + 1  # a window of the middle result's neighbourhood (inside the vector)
        block = _view(anchors[1] + lo * _F8, (1, 2 * (stride // _F8) - 1), (stride, _F8))[0]
        n_at = _find(block, np.asarray(res[1].normal))
        d_at = _find(block, np.array([res[1].min_distance]))
        p_at = _find(block, np.asarray(res[1].getNearestPoint1()))
        if n_at == [-lo] and len(d_at) == 1 and len(p_at) == 1:
            layout = (stride, (d_at[0] + lo) * _F8, (p_at[0] + lo) * _F8)
    _LAYOUT.append(layout)
    return layout


def result_view(gd: pin.GeometryData) -> tuple[np.ndarray, int, int, int] | None:
    """(view (k, W) of ``gd.distanceResults``, column of min_distance, of normal (3), of nearest point 1 (3)),
    or None (no measured layout, or a vector not evenly strided). Check it against the bindings before use."""
    layout = result_layout()
    res = gd.distanceResults
    k = len(res)
    if layout is None or k == 0:
        return None
    stride, od, op = layout
    anchors = [_address(res[i].normal) for i in range(k)]
    if any(anchors[i] != anchors[0] + i * stride for i in range(k)):
        return None
    lo = min(od, 0, op)
    hi = max(od + _F8, 3 * _F8, op + 3 * _F8)
    if hi - lo > stride:
        return None
    view = _view(anchors[0] + lo, (k, (hi - lo) // _F8), (stride, _F8))
    return view, (od - lo) // _F8, -lo // _F8, (op - lo) // _F8


@numba.njit(**_JIT_NO_RC)
def read_results(raw, cd, cn, cp, active, wanted, limit, d, p1, n, read):  # noqa: ANN001, ANN201
    """From the results view ``raw`` (k, W): d[i] of the ``active`` pairs, and p1[i], n[i] (read[i] True) of
    those also ``wanted`` whose distance is not beyond ``limit`` [m] (a NaN distance is read); the other entries
    are left as they are (read False)."""
    for i in range(active.shape[0]):
        read[i] = False
        if not active[i]:
            continue
        x = raw[i, cd]
        d[i] = x
        if wanted[i] and not x > limit:
            read[i] = True
            for a in range(3):
                p1[i, a] = raw[i, cp + a]
                n[i, a] = raw[i, cn + a]


@numba.njit(**_JIT)
def unpack_placements(raw):  # noqa: ANN001, ANN201
    """(R (g, 3, 3), pos (g, 3)), fresh, from the placements view (g, 12) (rotation column-major)."""
    g = raw.shape[0]
    R = np.empty((g, 3, 3))
    pos = np.empty((g, 3))
    for i in range(g):
        for c in range(3):
            for r in range(3):
                R[i, r, c] = raw[i, 3 * c + r]
            pos[i, c] = raw[i, 9 + c]
    return R, pos
