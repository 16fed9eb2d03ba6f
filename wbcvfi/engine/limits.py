"""Joint limits held by default: position and velocity limits as box bounds, effort limits as rows.

- Velocity control: η (q_lo − q) ≤ q̇ ≤ η (q_hi − q), a first-order VFI (4.1) on each joint's distance to its
  limits, clipped to |q̇| ≤ v_max (:func:`~wbcvfi.vfi.joint_limits.velocity_bounds`).
- Acceleration / torque control: the second-order VFI (4.6) on the same distances,
  −η_d q̇ − η_p (q − q_lo) ≤ q̈ ≤ −η_d q̇ + η_p (q_hi − q)
  (:func:`~wbcvfi.vfi.joint_limits.position_acceleration_bounds`; η_d² > 4 η_p by default, Lemma 4.1, so a
  joint brakes without overshoot), the velocity limits as a first-order VFI on v_max ∓ q̇:
  k_v (−v_max − q̇) ≤ q̈ ≤ k_v (v_max − q̇), and the effort limits |M q̈ + n| ≤ τ_max as general rows
  (where the URDF gives them). Within an acceleration limit |q̈| ≤ a_max the box is clipped to it; where the
  limit rows ask for more braking than a_max allows, a_max wins (the actuators cannot do more) and the
  violation is reported by the run's joint-limit metrics.

Coordinates without finite limits (free-flyer, unbounded joints) get none.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numba
import numpy as np

from wbcvfi.errors import ShapeError
from wbcvfi.vfi.joint_limits import _velocity_limit, scalar_joint_limits

__all__ = ["JointLimits", "LimitTables", "command_box", "merge_box", "user_box"]

_BIG = 1e10


class LimitTables(NamedTuple):
    """The per-model constants of one :class:`JointLimits` in the form the engine's step kernel reads
    (:func:`~wbcvfi.engine.qp_kernel.step_kernel`, through :meth:`~wbcvfi.engine.qp.JetQP.solve`'s ``limits``):
    the box of :meth:`JointLimits.box` and the rows of :meth:`JointLimits.effort_rows` formed in the QP's call."""

    model: object
    idx: np.ndarray  # (2, l) int64: the limited coordinates' q and v indices
    val: np.ndarray  # (2, l): their lower and upper position limits [rad, m]
    vmax: np.ndarray  # (nv,): velocity limits [rad/s, m/s] (inf: none)
    par: np.ndarray  # (6,): position, velocity (1.0/0.0), gain [1/s], η_d [1/s], η_p [1/s²], velocity_gain [1/s]
    forms_box: bool  # position or velocity limits held
    eidx: np.ndarray  # (r,) int64: the coordinates with an effort limit ((0,) when effort limits are off)
    etmax: np.ndarray  # (r,): their limits τ_max [N m, N]
    effort_names: list[str]  # the 2r effort rows' names, upper sides then lower sides
    ints: np.ndarray  # (2 + 2l + r,) int64: l, r, then idx's rows and eidx (the step kernel's one integer table)
    floats: np.ndarray  # (6 + 2l + nv + r,): par, val's rows, vmax, etmax (its one float table)


@numba.njit(inline="always", cache=True, nogil=True)
def _nmax(a, b):  # noqa: ANN001, ANN202
    """np.maximum of two floats (NaN propagates)."""
    if a != a or b != b:
        return a + b
    return a if a >= b else b


@numba.njit(inline="always", cache=True, nogil=True)
def _nmin(a, b):  # noqa: ANN001, ANN202
    """np.minimum of two floats (NaN propagates)."""
    if a != a or b != b:
        return a + b
    return a if a <= b else b


@numba.njit(cache=True, nogil=True)
def box_kernel(order, q, v, iq, iv, lo_q, hi_q, vmax, position, velocity, gain, eta_d, eta_p, kv, lo_user, hi_user,
               a_max, lo, hi):  # noqa: ANN001, ANN201
    """The box of :meth:`JointLimits.velocity_box` (order 1) or :meth:`JointLimits.acceleration_box` (order 2) into
    ``lo``, ``hi`` (nv,), intersected with the user's bounds ``lo_user``/``hi_user`` (±inf: none) and clipped into
    |u| ≤ a_max (inf: none), crossing sides set to their midpoint: :func:`merge_box` in one call, the same
    floating-point operations in the same order."""
    nv = lo.shape[0]
    for i in range(nv):
        lo[i] = -np.inf
        hi[i] = np.inf
    if position:
        for j in range(iq.shape[0]):
            qj = q[iq[j]]
            if order == 1:
                lo[iv[j]] = gain * (lo_q[j] - qj)
                hi[iv[j]] = gain * (hi_q[j] - qj)
            else:
                vj = v[iv[j]]
                lo[iv[j]] = -eta_d * vj - eta_p * (qj - lo_q[j])
                hi[iv[j]] = -eta_d * vj + eta_p * (hi_q[j] - qj)
    if velocity:
        for i in range(nv):
            if order == 1:  # np.clip(x, -vmax, vmax) = min(max(x, -vmax), vmax)
                lo[i] = _nmin(_nmax(lo[i], -vmax[i]), vmax[i])
                hi[i] = _nmin(_nmax(hi[i], -vmax[i]), vmax[i])
            elif np.isfinite(vmax[i]):
                lo[i] = _nmax(lo[i], kv * (-vmax[i] - v[i]))
                hi[i] = _nmin(hi[i], kv * (vmax[i] - v[i]))
    for i in range(nv):
        a, b = _nmax(lo_user[i], lo[i]), _nmin(hi_user[i], hi[i])
        if a_max < np.inf:
            a = _nmin(_nmax(a, -a_max), a_max)
            b = _nmin(_nmax(b, -a_max), a_max)
        if a > b:
            mid = 0.5 * (a + b)
            a, b = mid, mid
        lo[i], hi[i] = a, b


@dataclass
class JointLimits:
    """Which joint limits a controller holds, with their gains.

    ``gain`` [1/s]: first-order position-limit gain (velocity control); ``eta_d`` [1/s], ``eta_p`` [1/s²]:
    second-order position-limit gains; ``velocity_gain`` [1/s]: how fast q̇ may approach v_max at
    acceleration level.
    """

    position: bool = True
    velocity: bool = True
    effort: bool = True
    gain: float = 5.0
    eta_d: float = 12.0
    eta_p: float = 25.0
    velocity_gain: float = 50.0

    def __post_init__(self) -> None:
        for name in ("gain", "eta_d", "eta_p", "velocity_gain"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ShapeError(f"JointLimits.{name} must be a finite number > 0, got {getattr(self, name)}")

    def __setattr__(self, name: str, value: object) -> None:
        object.__setattr__(self, name, value)
        self.__dict__.pop("_compiled", None)  # (a changed flag or gain: the tables are rebuilt)

    @classmethod
    def none(cls) -> JointLimits:
        return cls(position=False, velocity=False, effort=False)

    @property
    def any(self) -> bool:
        return self.position or self.velocity or self.effort

    def _tables(self, model: object) -> tuple:
        """Per-model constants (built once): the limited coordinates' q/v indices and their limits, v_max."""
        cache = self.__dict__.setdefault("_cache", {})
        hit = cache.get(id(model))
        if hit is None or hit[0] is not model:
            iq, iv, lo, hi = scalar_joint_limits(model)  # type: ignore[arg-type]
            lim = np.isfinite(lo[iv]) & np.isfinite(hi[iv]) & (np.abs(lo[iv]) < _BIG) & (np.abs(hi[iv]) < _BIG)
            vmax = _velocity_limit(model)  # type: ignore[arg-type]
            nv = model.nv  # type: ignore[attr-defined]
            hit = cache[id(model)] = (model, iq[lim], iv[lim], lo[iv][lim], hi[iv][lim], vmax, np.isfinite(vmax), nv)
        return hit[1:]

    def tables(self, model: object) -> LimitTables:
        """The :class:`LimitTables` of these limits on ``model`` (built once; rebuilt after a field changes)."""
        hit = self.__dict__.get("_compiled")
        if hit is not None and hit.model is model:
            return hit
        iq, iv, lo_q, hi_q, vmax, _, _ = self._tables(model)
        _, eidx, etmax, names = self._effort_tables(model)
        if not self.effort:
            eidx, etmax, names = eidx[:0], etmax[:0], []
        par = np.array([float(self.position), float(self.velocity), self.gain, self.eta_d, self.eta_p,
                        self.velocity_gain], dtype=float)
        idx, val = np.vstack([iq, iv]).astype(np.int64), np.vstack([lo_q, hi_q]).astype(float)
        eidx, etmax, vmax = eidx.astype(np.int64), etmax.astype(float), np.asarray(vmax, dtype=float)
        ints = np.concatenate([[idx.shape[1], eidx.shape[0]], idx.ravel(), eidx]).astype(np.int64)
        hit = LimitTables(model, idx, val, vmax, par, bool(self.position or self.velocity), eidx, etmax, list(names),
                          ints, np.concatenate([par, val.ravel(), vmax, etmax]))
        self.__dict__["_compiled"] = hit
        return hit

    def velocity_box(self, model: object, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) (nv,) on q̇ [rad/s, m/s]: η (q_lo − q) ≤ q̇ ≤ η (q_hi − q) (4.1) on each limited joint's
        distance to its limits (:func:`~wbcvfi.vfi.joint_limits.velocity_bounds`), within |q̇| ≤ v_max."""
        iq, iv, lo_q, hi_q, vmax, vfin, nv = self._tables(model)
        lo, hi = np.full(nv, -np.inf), np.full(nv, np.inf)
        if self.position:
            qj = q[iq]
            lo[iv], hi[iv] = self.gain * (lo_q - qj), self.gain * (hi_q - qj)
        if self.velocity:
            lo, hi = np.clip(lo, -vmax, vmax), np.clip(hi, -vmax, vmax)
        return lo, hi

    def acceleration_box(self, model: object, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) (nv,) on q̈ [rad/s², m/s²]: −η_d q̇ − η_p (q − q_lo) ≤ q̈ ≤ −η_d q̇ + η_p (q_hi − q) (4.6)
        (:func:`~wbcvfi.vfi.joint_limits.position_acceleration_bounds`) and k_v (∓v_max − q̇)."""
        iq, iv, lo_q, hi_q, vmax, vfin, nv = self._tables(model)
        lo, hi = np.full(nv, -np.inf), np.full(nv, np.inf)
        if self.position:
            qj, vj = q[iq], v[iv]
            lo[iv] = -self.eta_d * vj - self.eta_p * (qj - lo_q)
            hi[iv] = -self.eta_d * vj + self.eta_p * (hi_q - qj)
        if self.velocity:
            lo[vfin] = np.maximum(lo[vfin], self.velocity_gain * (-vmax[vfin] - v[vfin]))
            hi[vfin] = np.minimum(hi[vfin], self.velocity_gain * (vmax[vfin] - v[vfin]))
        return lo, hi

    def box(self, model: object, order: int, q: np.ndarray, v: np.ndarray | None, lower: np.ndarray | None,
            upper: np.ndarray | None, a_max: float | None) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) (nv,) of the command: :meth:`velocity_box` (order 1) or :meth:`acceleration_box`
        (order 2) intersected with the given bounds (None: none) and clipped into |u| ≤ a_max, as
        :func:`merge_box` (one compiled call, :func:`box_kernel`)."""
        iq, iv, lo_q, hi_q, vmax, vfin, nv = self._tables(model)
        lo, hi = np.empty(nv), np.empty(nv)
        inf = self.__dict__.get("_inf")
        if inf is None or inf[0].shape[0] != nv:
            inf = self.__dict__["_inf"] = (np.full(nv, -np.inf), np.full(nv, np.inf))
        box_kernel(order, q, q[:0] if v is None else v, iq, iv, lo_q, hi_q, vmax, self.position, self.velocity,
                   float(self.gain), float(self.eta_d), float(self.eta_p), float(self.velocity_gain),
                   inf[0] if lower is None else lower, inf[1] if upper is None else upper,
                   np.inf if a_max is None else float(a_max), lo, hi)
        return lo, hi

    def _effort_tables(self, model: object) -> tuple:
        """Per model (built once): the coordinates with a finite effort limit, their limits, the rows' names."""
        cache = self.__dict__.setdefault("_effort", {})
        hit = cache.get(id(model))
        if hit is None or hit[0] is not model:
            tmax = np.asarray(model.effortLimit, dtype=float)  # type: ignore[attr-defined]
            idx = np.flatnonzero(np.isfinite(tmax) & (tmax > 0) & (tmax < _BIG))
            names = [f"effort_upper:{i}" for i in idx] + [f"effort_lower:{i}" for i in idx]
            hit = cache[id(model)] = (model, idx, tmax[idx], names)
        return hit

    def effort_rows(self, model: object, M: np.ndarray, nle: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """Rows C q̈ ≤ c of |M q̈ + n| ≤ τ_max [N m, N] for the coordinates with a finite effort limit."""
        _, idx, tm, names = self._effort_tables(model)
        if not self.effort or idx.size == 0:
            return np.zeros((0, M.shape[0])), np.zeros(0), []
        r, n = idx.shape[0], M.shape[1]
        C, c = np.empty((2 * r, n)), np.empty(2 * r)
        effort_kernel(M, nle, idx, tm, C, c)
        return C, c, list(names)


@numba.njit(cache=True, nogil=True)
def effort_kernel(M, nle, idx, tmax, C, c):  # noqa: ANN001, ANN201
    """The effort rows of :meth:`JointLimits.effort_rows` into C (2r, n), c (2r,): M_i q̈ ≤ τ_max,i − n_i (upper)
    then −M_i q̈ ≤ τ_max,i + n_i (lower) for the r coordinates ``idx`` with limits ``tmax``."""
    r, n = idx.shape[0], M.shape[1]
    for a in range(r):
        i = idx[a]
        for j in range(n):
            C[a, j] = M[i, j]
            C[r + a, j] = -M[i, j]
        c[a] = tmax[a] - nle[i]
        c[r + a] = tmax[a] + nle[i]


def merge_box(lo: np.ndarray | None, hi: np.ndarray | None, lo2: np.ndarray, hi2: np.ndarray,
              a_max: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Intersect two boxes, then clip into |u| ≤ a_max; where they cross, the nearer side of a_max wins
    and then the midpoint (lower ≤ upper always)."""
    lo = lo2 if lo is None else np.maximum(lo, lo2)
    hi = hi2 if hi is None else np.minimum(hi, hi2)
    if a_max is not None:
        lo, hi = np.clip(lo, -a_max, a_max), np.clip(hi, -a_max, a_max)
    cross = lo > hi
    if cross.any():  # (the midpoint formed only where they cross: elsewhere a free coordinate's -inf + inf)
        mid = 0.5 * (np.where(cross, lo, 0.0) + np.where(cross, hi, 0.0))
        lo, hi = np.where(cross, mid, lo), np.where(cross, mid, hi)
    return lo, hi


def _side_copy(b: Any, n: int, q: np.ndarray, v: np.ndarray | None, e: np.ndarray) -> np.ndarray | None:
    """One side (n,) of a user's box as a float array of its own (None stays None; a callable called at (q, v, e))."""
    if b is None:
        return None
    if callable(b):
        b = b(q, v, e)
    if not (type(b) is np.ndarray and b.dtype == np.float64 and b.shape == (n,)):
        b = np.broadcast_to(np.asarray(b, float), (n,))
    return b.copy()


def user_box(bounds: Any, lower: Any, upper: Any, n: int, q: np.ndarray, v: np.ndarray | None,
             e: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
    """A controller's own box bounds (lower, upper) (n,) at (q, v) with task error e: ``bounds`` (None or a callable
    (q, v, e) -> (lower, upper), e.g. (3.4)), ``lower`` and ``upper`` (None, arrays, scalars or callables (q, v, e)),
    intersected; None where there are none."""
    if bounds is None and lower is None and upper is None:
        return None, None
    if lower is None and upper is None:  # (one callable, e.g. (3.4): its two sides, copied)
        lo, hi = bounds(q, v, e)
        return _side_copy(lo, n, q, v, e), _side_copy(hi, n, q, v, e)
    lo = hi = None
    both = bounds(q, v, e) if bounds is not None else (None, None)
    for bound, is_lo, given in ((lower, True, both[0]), (upper, False, both[1])):
        for b in (given, bound):
            if b is None:
                continue
            b = b(q, v, e) if callable(b) else b
            if not (type(b) is np.ndarray and b.dtype == np.float64 and b.shape == (n,)):
                b = np.broadcast_to(np.asarray(b, float), (n,))
            if is_lo:
                lo = b.copy() if lo is None else np.maximum(lo, b)
            else:
                hi = b.copy() if hi is None else np.minimum(hi, b)
    return lo, hi


def command_box(limits: JointLimits, model: Any, order: int, q: np.ndarray, v: np.ndarray | None,
                lo: np.ndarray | None, hi: np.ndarray | None,
                limit: float | None) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The command's box (lower, upper) (nv,) at (q, v) (``order`` 1: q̇, 2: q̈): the user's box ``lo``, ``hi``
    (None: none, :func:`user_box`), the joint limits (:meth:`JointLimits.box`: (4.1) or (4.6) and the velocity
    rows) and |u| ≤ ``limit`` (the velocity/acceleration limit, None: none); None if unbounded, else both sides."""
    nv = model.nv  # type: ignore[attr-defined]
    if limits.position or limits.velocity:  # JointLimits.velocity_box / acceleration_box + merge_box
        lo, hi = limits.box(model, order, q, v, lo, hi, limit)
    elif limit is not None:
        lo, hi = merge_box(lo, hi, np.full(nv, -np.inf), np.full(nv, np.inf), limit)
    if lo is not None and hi is None:
        hi = np.full(nv, np.inf)
    if hi is not None and lo is None:
        lo = np.full(nv, -np.inf)
    return lo, hi


def joint_limit_report(model: object, q: np.ndarray, v: np.ndarray, tau: np.ndarray | None = None) -> dict[str, dict]:
    """Worst violation of each joint's position [rad or m], velocity [rad/s or m/s] and effort [N m or N]
    limits over a run (q (T, nq), v (T, nv), τ (T, nv) or None), 0 when never violated; joints without a
    finite limit of a kind report None for it. Keys: joint names (1-DOF joints; multi-DOF joints per
    coordinate ``name[i]``)."""
    m = model
    lo, hi = np.asarray(m.lowerPositionLimit), np.asarray(m.upperPositionLimit)  # type: ignore[attr-defined]
    vmax = _velocity_limit(m)
    tmax = np.asarray(m.effortLimit, dtype=float)  # type: ignore[attr-defined]
    out: dict[str, dict] = {}
    for j in range(1, m.njoints):  # type: ignore[attr-defined]
        jm = m.joints[j]  # type: ignore[attr-defined]
        name = m.names[j]  # type: ignore[attr-defined]
        if jm.nq == jm.nv:
            coords = [(f"{name}[{i}]" if jm.nv > 1 else name, jm.idx_q + i, jm.idx_v + i) for i in range(jm.nv)]
        else:  # quaternion / unbounded joints: velocities only
            coords = [(f"{name}[{i}]" if jm.nv > 1 else name, None, jm.idx_v + i) for i in range(jm.nv)]
        for label, iq, iv in coords:
            entry: dict = {"position": None, "velocity": None, "effort": None}
            if iq is not None and abs(lo[iq]) < _BIG and abs(hi[iq]) < _BIG:
                entry["position"] = float(max(0.0, np.max(np.maximum(q[:, iq] - hi[iq], lo[iq] - q[:, iq]))))
            if np.isfinite(vmax[iv]):
                entry["velocity"] = float(max(0.0, np.max(np.abs(v[:, iv]) - vmax[iv])))
            if tau is not None and np.isfinite(tmax[iv]) and 0 < tmax[iv] < _BIG:
                entry["effort"] = float(max(0.0, np.max(np.abs(tau[:, iv]) - tmax[iv])))
            out[label] = entry
    return out
