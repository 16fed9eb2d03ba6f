"""The jets [d, ḋ, d̈₀, J] of distance rows given as arrays: ḋ = J q̇ + ζ (4.1)/(4.7), d̈₀ = J̇ q̇ + ζ̇ (the drift of
d̈ = J q̈ + J̇ q̇ + ζ̇, (4.6)/(4.8)) -- the one home of that formula, for the engine's items
(:mod:`wbcvfi.engine.items`) and the coal rows' compiled step (:mod:`wbcvfi.vfi.geometry_step`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numba
import numpy as np

from wbcvfi.errors import ShapeError

__all__ = ["fill_jets", "row_jets", "task_jets", "without_residual"]


def row_jets(d: np.ndarray, J: np.ndarray, zeta: np.ndarray, Jdot_qdot: np.ndarray | None,
             zeta_dot: np.ndarray | None, v: np.ndarray | None, use_residual: bool = True,
             names: Sequence[str] = ()) -> np.ndarray:
    """Jets (k, 3 + n) [d, ḋ, d̈₀, J] of rows given as arrays (the fields of :class:`DistanceTerms`): ḋ = J q̇ + ζ
    (4.1)/(4.7), d̈₀ = J̇ q̇ + ζ̇ (the drift of d̈ = J q̈ + J̇ q̇ + ζ̇, (4.6)/(4.8)); ζ, ζ̇ dropped when
    ``use_residual`` is False; v None: velocity control, ḋ = ζ and d̈₀ = 0. ``names``: for the error message."""
    k, n = J.shape
    if v is not None and Jdot_qdot is None:
        raise ShapeError(f"rows {list(names)[:3]}: second-order control needs J̇q̇ (second_order terms)")
    out = np.empty((k, 3 + n))
    c = np.ascontiguousarray
    d = c(d, dtype=float)
    fill_jets(d, c(J, dtype=float), c(zeta, dtype=float), d if Jdot_qdot is None else c(Jdot_qdot, dtype=float),
              d if zeta_dot is None else c(zeta_dot, dtype=float), d if v is None else c(v, dtype=float),
              v is not None, bool(use_residual), bool(use_residual) and zeta_dot is not None, out)
    return out


@numba.njit(cache=True, nogil=True)
def fill_jets(d, J, zeta, jdqd, zeta_dot, v, second, use_zeta, use_zeta_dot, out):  # noqa: ANN001, ANN202
    """The rows of :func:`row_jets` into out (k, 3 + n) (jdqd, zeta_dot, v are read only when used)."""
    k, n = J.shape
    for r in range(k):
        out[r, 0] = d[r]
        z = zeta[r] if use_zeta else 0.0
        s = 0.0
        for c in range(n):
            x = J[r, c]
            out[r, 3 + c] = x
            if second:
                s += x * v[c]
        if second:
            out[r, 1] = s + z
            out[r, 2] = jdqd[r] + (zeta_dot[r] if use_zeta_dot else 0.0)
        else:
            out[r, 1] = z
            out[r, 2] = 0.0


def without_residual(full: np.ndarray, frozen: np.ndarray, at_rest: np.ndarray) -> np.ndarray:
    """Numpy oracle (tests) of the rows with β_res = 0 (4.6) that the row program forms in its call
    (:func:`~wbcvfi.vfi.compiled_rows._without_residual`, where the equations are): from the ``full`` jets, those
    with the environment ``frozen`` at its pose and those ``at_rest`` (q̇ = 0): ḋ = ḋ_full − ζ and
    J̇ q̇ = (d̈₀,full + d̈₀,frozen − f_tt) / 2."""
    out = full.copy()
    out[:, 1] = full[:, 1] - at_rest[:, 1]
    out[:, 2] = 0.5 * (full[:, 2] + frozen[:, 2] - at_rest[:, 2])
    return out


def task_jets(terms: Any, v: np.ndarray | None) -> np.ndarray:
    """Jets (m, 3 + n) [e, ė, ë₀, J] of :class:`~wbcvfi.control.tasks.TaskTerms` (e = y − target already):
    ė = J q̇ + ρ, ë₀ = J̇ q̇ + ρ̇ (v None: velocity control, ė = ρ and ë₀ = 0)."""
    m = terms.e.shape[0]
    out = np.empty((m, 3 + terms.J.shape[1]))
    out[:, 0] = terms.e
    out[:, 3:] = terms.J
    if v is None:
        out[:, 1] = terms.rho
        out[:, 2] = 0.0
    else:
        out[:, 1] = terms.J @ v + terms.rho
        out[:, 2] = terms.need_second_order() + terms.rho_dot
    return out
