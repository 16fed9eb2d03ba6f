"""The row parameters of :class:`~wbcvfi.engine.qp.JetQP`'s VFI rows and its shape checks: the errors that name
the wrong argument of a step (:class:`ShapeChecks`, a mixin), called only when a step's kernel refuses it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wbcvfi.engine.limits import LimitTables
from wbcvfi.engine.qp_kernel import BAD_SHAPE, BOX_CROSSED, JETS_NOT_FINITE
from wbcvfi.errors import NonFiniteError, ShapeError

__all__ = ["RowParameters", "ShapeChecks", "uniform_blocks", "whole_jets"]

_F8 = np.dtype(np.float64)


def uniform_blocks(jets: tuple) -> bool:
    """Whether every block of ``jets`` is a writeable C-contiguous float64 (k_b, ·) array: the blocks then make
    one tuple type for the compiled step (:meth:`JetQP.solve_at <wbcvfi.engine.qp.JetQP.solve_at>`: any other
    block and the jets are concatenated first)."""
    for b in jets:
        if (type(b) is not np.ndarray or b.ndim != 2 or b.dtype != _F8 or not b.flags.c_contiguous
                or not b.flags.writeable):
            return False
    return True


def whole_jets(jets: Any) -> np.ndarray:
    """The row jets as one (m + k, 3 + n) array: a tuple of consecutive row blocks concatenated (the shape checks'
    and refusals' copy; the compiled step reads the blocks where they lie), an array as it is."""
    if type(jets) is not tuple:
        return jets
    try:
        return np.ascontiguousarray(np.concatenate(jets), dtype=float)
    except (ValueError, TypeError) as exc:
        raise ShapeError(f"JetQP: the row jets' blocks do not stack into one (m + k, 3 + n) array: {exc}") from None


@dataclass
class RowParameters:
    """Per-row data of the VFI rows of one step (k rows): gains, safe distance and its rates (3, k),
    sides σ (k,), safety flags and names."""

    gain1: np.ndarray  # η (first order) or η_d (second order) [1/s]
    gain2: np.ndarray  # η_p [1/s²] (second order; unused at first order)
    ds: np.ndarray  # (3, k): d_safe, ḋ_safe, d̈_safe in the rows' units
    sign: np.ndarray  # +1 outside (d̃ ≥ 0), −1 inside
    safety: np.ndarray  # bool: collision rows, never relaxed silently
    names: list[str] = field(default_factory=list)

    def __setattr__(self, name: str, value: object) -> None:
        object.__setattr__(self, name, value)
        self.__dict__.pop("_pack", None)  # (a replaced array: packed again at the next solve)

    @property
    def k(self) -> int:
        return int(self.sign.shape[0])

    def packed(self) -> np.ndarray | None:
        """The (6, k) block (gain1, gain2, ds, sign) the step kernel reads, or None if the shapes do not fit (k,)
        and (3, k). Built once: gain1, gain2, ds and sign become views of it, so that writing into them in place
        still reaches the QP (replacing one of them packs again)."""
        pack = self.__dict__.get("_pack")
        if pack is not None:
            return pack
        k = self.sign.shape[0] if np.ndim(self.sign) == 1 else -1
        if k < 0 or any(np.shape(a) != (k,) for a in (self.gain1, self.gain2)) or np.shape(self.ds) != (3, k):
            return None
        pack = np.empty((6, k))
        pack[0], pack[1], pack[2:5], pack[5] = self.gain1, self.gain2, self.ds, self.sign
        d = self.__dict__
        d["gain1"], d["gain2"], d["ds"], d["sign"], d["_pack"] = pack[0], pack[1], pack[2:5], pack[5], pack
        return pack

    def subset(self, keep: np.ndarray) -> RowParameters:
        """The parameters of the rows ``keep`` (bool (k,) or indices)."""
        idx = np.flatnonzero(keep) if np.asarray(keep).dtype == bool else np.asarray(keep, int)
        return RowParameters(self.gain1[idx], self.gain2[idx], self.ds[:, idx], self.sign[idx], self.safety[idx],
                             names=[self.names[i] for i in idx])


class ShapeChecks:
    """The shape checks and refusals of :class:`~wbcvfi.engine.qp.JetQP` (a mixin: it reads the QP's ``n`` and
    ``order``)."""

    n: int
    order: int

    def _check_shapes(self, jets: np.ndarray, m: int, target: np.ndarray, rows: RowParameters,
                      lower: np.ndarray | None, upper: np.ndarray | None, C: np.ndarray | None, c: Any,
                      off: np.ndarray | None, E: Any = None, f: Any = None, limits: LimitTables | None = None,
                      q: Any = None, v: Any = None, M: Any = None, nle: Any = None) -> None:
        """Names the first wrong shape (raises ShapeError): the arrays :func:`~wbcvfi.engine.qp_kernel.step_kernel`
        indexes without bounds checks, called when a dimension or the kernel's own length check fails."""
        jets = whole_jets(jets)
        n, k = self.n, jets.shape[0] - m
        if k != rows.k:
            raise ShapeError(f"JetQP: {k} row jets but {rows.k} row parameters")
        if jets.ndim != 2 or jets.shape[1] != 3 + n or not 0 <= m <= jets.shape[0]:
            raise ShapeError(f"JetQP: jets must be (m + k, {3 + n}) with 0 <= m, got {jets.shape}, m = {m}")
        if target.ndim != 1 or target.shape[0] < m:
            raise ShapeError(f"JetQP: the task target must be ({m},), got {target.shape}")
        if (rows.gain1.shape != (k,) or rows.gain2.shape != (k,) or rows.ds.shape != (3, k)
                or rows.sign.shape != (k,)):
            raise ShapeError(f"JetQP: row parameters must be (k,) and ds (3, k) with k = {k}")
        if off is not None and off.shape != (k,):
            raise ShapeError(f"JetQP: off must have shape ({k},), got {off.shape}")
        for name, bnd in (("lower", lower), ("upper", upper)):
            if bnd is not None and bnd.shape != (n,):
                raise ShapeError(f"JetQP: {name} must have shape ({n},), got {bnd.shape}")
        if C is not None and (C.ndim != 2 or C.shape[1] != n or c is None or np.shape(c) != (C.shape[0],)):
            raise ShapeError(f"JetQP: general rows C must be (r, {n}) with c (r,), got {C.shape}, {np.shape(c)}")
        if E is not None and (np.ndim(E) != 2 or np.shape(E)[1] != n or f is None
                              or np.shape(f) != (np.shape(E)[0],)):
            raise ShapeError(f"JetQP: equalities E must be (p, {n}) with f (p,), got {np.shape(E)}, {np.shape(f)}")
        if limits is None:
            return
        if limits.vmax.shape != (n,):
            raise ShapeError(f"JetQP: the limit tables are of a model with {limits.vmax.shape[0]} velocities, not {n}")
        if q is None or np.ndim(q) != 1 or (limits.idx.shape[1] and np.shape(q)[0] <= limits.idx[0].max()):
            raise ShapeError(f"JetQP: q must be the limits' model's configuration, got shape {np.shape(q)}")
        if self.order == 2 and (v is None or np.shape(v) != (n,)):
            raise ShapeError(f"JetQP: v must have shape ({n},) at acceleration level, got {np.shape(v)}")
        if M is not None and limits.eidx.shape[0]:
            if np.shape(M) != (n, n) or nle is None or np.shape(nle) != (n,):
                raise ShapeError(f"JetQP: M must be ({n}, {n}) and nle ({n},), got {np.shape(M)}, {np.shape(nle)}")
            if C is not None:
                raise ShapeError("JetQP: general rows C given and effort rows to form from M, nle: give one of them")

    def _refuse(self, out: int, jets: np.ndarray, m: int, target: np.ndarray, rows: RowParameters,
                lower: np.ndarray | None, upper: np.ndarray | None, C: Any, c: Any, off: Any, E: Any, f: Any,
                limits: LimitTables | None, q: Any, v: Any, M: Any, nle: Any) -> None:
        """Raises the error of a step the kernel refused: the wrong shape named, the NaN/inf rows named, the
        crossed box's variables."""
        if out == BAD_SHAPE:
            self._check_shapes(jets, m, target, rows, lower, upper, None if limits is not None and M is not None
                               and limits.eidx.shape[0] else C, c, off, E, f, limits, q, v, M, nle)
            raise ShapeError("JetQP: inconsistent shapes")  # (_check_shapes names the array)
        if out == JETS_NOT_FINITE:
            jets = whole_jets(jets)
            names = [f"task[{i}]" for i in range(m)] + list(rows.names)
            bad = [names[i] for i in np.flatnonzero(~np.isfinite(jets).all(axis=1))]
            raise NonFiniteError(f"JetQP: rows {bad} are NaN/inf at this state")
        assert out == BOX_CROSSED, out
        bad = np.flatnonzero(lower > upper)
        raise ShapeError(f"JetQP: box bounds with lower > upper at variables {bad.tolist()}")
