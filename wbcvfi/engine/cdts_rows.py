"""The engine's CDTS step: every term of the cooperative frames (thesis §4.5.1, §6.1.3) in one compiled call.

Per state (q, q̇, t) the engine needs, of one pair of sites, the jets [x, ẋ, ẍ₀ = J̇ q̇, J] of the relative and
absolute poses (:mod:`wbcvfi.kinematics.cdts_jets`), the relative twist Jacobian J_ξ,rel and J̇_ξ,rel q̇ (5.2)
for the held relative pose, and the rows of the absolute frame: the task and constraint rows

- the signed distance d = <p, n> − δ [m] of a frame point p to a (possibly moving) plane (3.8)-(3.9),
- the tilt margin f_safe − ||l − l_ref||² of a frame axis l about a fixed direction (4.28), f_safe = 2 − 2 cos φ_safe
  (4.29),
- the position p − p_target [m] of a frame point (3 rows),

each by the compiled row formulas of :mod:`wbcvfi.vfi.compiled` (``_rows``) on the point's or the axis's jet.
:class:`CooperativeStep` (one per :class:`~wbcvfi.kinematics.cdts.CooperativeFrames`, shared by the task, the
tilt cone and the held relative pose) evaluates all of them in one kernel call per state: the compiled forward
pass, the two sites' pose jets, the CDTS jets, the twist and every registered row, into one fresh array per
state (the items read views of it). The numpy oracle of these rows is in :mod:`wbcvfi.engine.cdts`
(``absolute_plane_terms``, ``absolute_tilt_terms``, ``cooperative_rates``); tests/test_cdts_jets.py and
tests/test_cdts_step.py compare them.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from wbcvfi.dq import algebra as dqa
from wbcvfi.dq.primitives import AXES
from wbcvfi.engine.contacts_compiled import _pose_error
from wbcvfi.errors import ConfigError, WbcvfiError
from wbcvfi.kinematics.cdts_jets import (CompiledCooperativeJets, _axis, _cdts_jets, _point, _site_pose_jet, _twist,
                                         site_jets)
from wbcvfi.kinematics.compiled import forward_pass
from wbcvfi.vfi.angle import _cone_bound_cached
from wbcvfi.vfi.compiled import _ANGLE, _PPI, PointKinematics, _rows, _set_world  # the row formulas (3.8), (4.28)
from wbcvfi.vfi.obstacles import PrimitiveState, StaticObstacle

__all__ = ["ABSOLUTE", "CooperativeStep", "cooperative_step", "AbsoluteRow", "FRAMES", "TWIST", "POINT_ROW", "AXIS_ROW",
           "POSITION_ROWS"]

ABSOLUTE = "cdts_absolute"

_JIT = {"cache": True, "nogil": True}

#: rows of the step's block: x_r's jet (0-7), x_a's jet (8-15), the relative twist (16-21: the held pose's error
#: e_rel in column 0 and −g e_rel in column 1 (:meth:`CooperativeStep.set_hold`), J̇_ξ q̇ in column 2, J_ξ in the
#: columns 3:), then the registered rows
FRAMES, TWIST = 16, 22
#: row kinds: a point of the frame against a plane (1 row), an axis of the frame against a direction (1 row),
#: a point of the frame minus a target (3 rows)
POINT_ROW, AXIS_ROW, POSITION_ROWS = 0, 1, 2
_ROWS_OF = {POINT_ROW: 1, AXIS_ROW: 1, POSITION_ROWS: 3}


@numba.njit(**_JIT)
def _frame_row(XA, X, axis, world, kind, a, b, sign, offset, V, ops, out):  # noqa: ANN001, ANN202
    """Row jet out (1, 3 + n) of the frame with jet XA (8, 3 + n): its point (axis False; X the unit DQ of the
    offset, :func:`~wbcvfi.kinematics.cdts_jets.frame_point_jet`) or axis direction (axis True; X the axis as a
    pure quaternion, ``frame_axis_jet``) against the world operand (2, 3, 3) (a plane's slot, or the fixed
    reference direction), by the compiled row formulas of :mod:`wbcvfi.vfi.compiled` (``_rows``). Scratch: V
    (4, 3 + n) and ops (2, 2, 3, 3 + n), zero outside the entries written here."""
    W = XA.shape[1]
    if axis:
        _axis(XA, X, V)
    else:
        _point(XA, X, V)
    for i in range(3):
        for c in range(W):
            ops[0, 0, i, c] = V[1 + i, c]
    for s in range(2):
        for i in range(3):
            for c in range(3):
                ops[1, s, i, c] = world[s, i, c]
    _rows(ops, kind, a, b, sign, offset, out)


@numba.njit(**_JIT)
def _hold_columns(out, hold):  # noqa: ANN001, ANN202
    """The twist rows' columns 0 and 1 of the block ``out``: e_rel = [φ; Rᵀ Δp] of x_rel (column 0 of rows 0-7)
    against the held x_rel0 = ``hold[2:]`` if ``hold[0]`` (else 0), and −g e_rel, g = ``hold[1]``."""
    e = np.zeros(6)
    if hold[0] > 0.0:
        x = np.empty(8)
        for i in range(8):
            x[i] = out[i, 0]
        _pose_error(x, hold[2:10], e)
    g = -hold[1]
    for i in range(6):
        out[FRAMES + i, 0] = e[i]
        out[FRAMES + i, 1] = g * e[i]


@numba.njit(**_JIT)
def _block_from_sites(X1, X2, row_i, row_x, row_w, row_f, hold, first, out):  # noqa: ANN001, ANN202
    """The block ``out`` (22 + rows, 3 + n) from the sites' pose jets X1, X2 (8, 3 + n): the CDTS jets, the
    relative twist and the rows. ``row_i`` (R, 3): [row kind, first block row, formula kind of ``_rows``];
    ``row_x`` (R, 8): the offset's unit DQ or the axis (pure quaternion); ``row_w`` (R, 2, 3, 3): the world
    operand; ``row_f`` (R, 5): [sign, offset, target xyz]; ``first``: zero d̈₀ of the point/axis rows. ``hold``
    (10,): [held, g, x_rel0 (8,)] of the held relative pose: the twist rows' column 0 gets its error e_rel =
    [φ; Rᵀ Δp] of x_rel against x_rel0 (``pose_error_compiled``'s kernel; 0 if not held), column 1 −g e_rel (the
    first-order right-hand side of :class:`~wbcvfi.engine.cdts.RelativePoseHold`)."""
    W = out.shape[1]
    XR, XA = out[0:8], out[8:FRAMES]
    _cdts_jets(X1, X2, XR, XA)
    acc = np.empty(6)
    J = out[FRAMES:TWIST, 3:]
    _twist(XR, J, acc)
    for i in range(6):
        out[FRAMES + i, 2] = acc[i]
    _hold_columns(out, hold)
    kind, a, b = np.empty(1, np.int64), np.zeros(1, np.int64), np.ones(1, np.int64)
    sign, off = np.empty(1), np.empty(1)
    V, ops = np.empty((4, W)), np.zeros((2, 2, 3, W))
    for r in range(row_i.shape[0]):
        rk, start = row_i[r, 0], row_i[r, 1]
        if rk == POSITION_ROWS:  # p − target (3 rows)
            _point(XA, row_x[r], V)
            for i in range(3):
                for c in range(W):
                    out[start + i, c] = V[1 + i, c]
                out[start + i, 0] -= row_f[r, 2 + i]
            continue
        kind[0], sign[0], off[0] = row_i[r, 2], row_f[r, 0], row_f[r, 1]
        _frame_row(XA, row_x[r], rk == AXIS_ROW, row_w[r], kind, a, b, sign, off, V, ops, out[start:start + 1])
        if first:
            out[start, 2] = 0.0


@numba.njit(**_JIT)
def _block(q, v, kin_i, basis, S_local, support, X, axes, T, Tdot, passed, joints, placements, row_i, row_x, row_w,
           row_f, hold, first, out):  # noqa: ANN001, ANN202
    """The block of :func:`_block_from_sites` at (q, v), the sites' pose jets from the compiled forward pass
    (:func:`~wbcvfi.kinematics.compiled.forward_pass`, ``_site_pose_jet``) in X, axes, T, Tdot: run here unless
    ``passed`` (the model's shared pass already holds (q, v)). ``kin_i`` (5, nj): parent, jtype, qidx, vidx, jnv."""
    W = out.shape[1]
    if not passed:
        forward_pass(q, v, kin_i[0], kin_i[1], kin_i[2], kin_i[3], kin_i[4], basis, S_local, X, axes, T, Tdot)
    X1, X2 = np.empty((8, W)), np.empty((8, W))
    _site_pose_jet(X, axes, T, Tdot, support, joints[0], placements[0], X1)
    _site_pose_jet(X, axes, T, Tdot, support, joints[1], placements[1], X2)
    _block_from_sites(X1, X2, row_i, row_x, row_w, row_f, hold, first, out)


class CooperativeStep:
    """All CDTS terms of ``coop`` at the Kinematics' last ``update(q[, v])`` and a time t, in one compiled call
    per state (module docstring). Items register their rows once (:meth:`add`) and read their rows of
    :meth:`block` (views of a fresh array per state: a later state never overwrites an earlier block).

    The sites' pose jets come from the compiled forward pass (reading only q and v: no DQ poses of the
    Kinematics needed, ``needs_poses`` False), or from the Kinematics for joints that pass does not cover."""

    def __init__(self, coop: Any, compiled: bool = True) -> None:
        self.coop = coop
        self.tables: CompiledCooperativeJets | None = None
        if compiled:
            try:
                self.tables = CompiledCooperativeJets(coop.kin.model, coop.sites)
            except WbcvfiError:  # e.g. SphericalZYX, composite or mimic joints: the Kinematics' poses instead
                self.tables = None
        self.needs_poses = self.tables is None
        self._shared = None  # the model's shared forward pass, if its tables are ours (its state reused, no pass)
        if self.tables is not None:
            fp, ct, nj = PointKinematics.shared(coop.kin.model)._cs, self.tables.tables, int(self.tables.nj)
            self._own = (np.empty((nj, 8)), np.empty((coop.kin.nv, 6)), np.empty((nj, 6)), np.empty((nj, 6)))
            if all(np.array_equal(a, b) for a, b in zip((*fp.kin_tables, fp.support), (*ct.kin_tables, ct.support))):
                self._shared = fp
        self.n = coop.kin.nv
        self.k = TWIST  # rows of the block
        self._specs: list[tuple] = []
        self._moving: list[tuple[int, Any]] = []  # (row index, obstacle) of the planes that move
        self._hold = np.zeros(10)  # [held, g, x_rel0] of the held relative pose (set_hold)
        self._held: tuple | None = None  # (x_rel0 bytes, g) the table holds
        self._tables()
        self._key: tuple | None = None
        self._block: np.ndarray | None = None
        self._zero_v = np.zeros(self.n)

    def add(self, kind: int, x: np.ndarray, *, plane: Any = None, reference: Any = None, formula: int = _PPI,
            sign: float = 1.0, offset: float = 0.0, target: Any = None) -> int:
        """Register a row (``kind``: :data:`POINT_ROW` against ``plane``, :data:`AXIS_ROW` against the unit
        direction ``reference``, :data:`POSITION_ROWS` minus ``target`` [m]; ``x`` the offset's unit DQ (8,) or
        the axis (pure quaternion (4,)); ``formula``, ``sign``, ``offset``: the ``_rows`` formula kind and
        offset + sign · f); returns its first row in :meth:`block`."""
        world = np.zeros((2, 3, 3))
        moving = None
        if kind == POINT_ROW:
            if isinstance(plane, (PrimitiveState, StaticObstacle)):  # (never moves)
                _set_world(world, plane if isinstance(plane, PrimitiveState) else plane.state(0.0), False)
            else:
                moving = plane
        elif kind == AXIS_ROW:
            ref = np.asarray(reference, dtype=float)
            world[0, :, 0] = ref / np.linalg.norm(ref)
        elif kind != POSITION_ROWS:
            raise ConfigError(f"CooperativeStep.add: unknown row kind {kind!r}")
        xx = np.zeros(8)
        xx[:len(x)] = x
        tgt = np.zeros(3) if target is None else np.asarray(target, dtype=float).reshape(3)
        start = self.k
        if moving is not None:
            self._moving.append((len(self._specs), moving))
        self._specs.append((kind, start, formula, xx, world, (sign, offset, *tgt)))
        self.k += _ROWS_OF[kind]
        self._tables()
        self._key = None  # (the next block has the new row)
        return start

    def set_target(self, start: int, target: Any) -> None:
        """The target [m] of the position rows that start at block row ``start``."""
        for r, spec in enumerate(self._specs):
            if spec[1] == start and spec[0] == POSITION_ROWS:
                sign, off = spec[5][:2]
                self._specs[r] = (*spec[:5], (sign, off, *np.asarray(target, dtype=float).reshape(3)))
                self._tables()
                self._key = None
                return
        raise ConfigError(f"CooperativeStep.set_target: no position rows at block row {start}")

    def set_hold(self, reference: np.ndarray, gain: float, block: np.ndarray | None = None) -> None:
        """The held relative pose x_rel0 (unit DQ (8,)) and gain g [1/s] of the block's twist rows' columns 0 and 1
        (e_rel and −g e_rel; not held, e_rel = 0, if g ≤ 0): the next block is computed with them when they change
        (compared by value: a reference changed in place counts). The first ones set fill in the columns of
        ``block`` if it is the last block (the caller's, at the state it reads; no hold has read them yet): that
        block is not computed again."""
        ref = np.ascontiguousarray(reference, dtype=float)
        key = (ref.tobytes(), gain)
        if key == self._held:
            return
        if ref.shape != (8,):
            raise ConfigError(f"CooperativeStep.set_hold: the reference must be a pose (8,), got {ref.shape}")
        h = self._hold
        h[0], h[1], h[2:] = (1.0 if gain > 0 else 0.0), gain, ref
        first, self._held = self._held is None, key
        if first and block is not None and block is self._block:  # (as the kernel: e_rel of x_rel, then −g e_rel)
            _hold_columns(block, h)
        else:
            self._key = None

    def _tables(self) -> None:
        s = self._specs
        R = len(s)
        self._row_i = np.array([[k, st, f] for k, st, f, *_ in s], dtype=np.int64).reshape(R, 3)
        self._row_x = np.array([e[3] for e in s], dtype=float).reshape(R, 8)
        self._row_w = np.array([e[4] for e in s], dtype=float).reshape(R, 2, 3, 3)
        self._row_f = np.array([e[5] for e in s], dtype=float).reshape(R, 5)
        tb = self.tables  # the compiled kernel's arguments after (q, v, the pass's arrays, passed), bound once
        if tb is not None:
            ct = tb.tables
            self._kin = (np.ascontiguousarray(np.vstack(ct.kin_tables[:5]), dtype=np.int64), *ct.kin_tables[5:],
                         ct.support)
            self._args = (tb.joints, tb.placements, self._row_i, self._row_x, self._row_w, self._row_f, self._hold)

    def block(self, t: float | None = None) -> np.ndarray:
        """The block (k, 3 + n) at the Kinematics' last ``update(q[, v])`` and time t [s] (None: any time, for
        the terms that do not depend on it — the frames, the twist); rates zero without v. Computed once per
        (q, v, t)."""
        kin = self.coop.kin
        q, v = kin.q, kin.v
        qb, vb = q.tobytes(), None if v is None else v.tobytes()
        key = self._key
        if key is not None and key[0] == qb and key[1] == vb and (t is None or key[2] == t):
            return self._block
        if t is None:
            t = 0.0 if key is None else key[2]
        for r, plane in self._moving:
            _set_world(self._row_w[r], plane.state(t), False)
        out = np.empty((self.k, 3 + self.n))
        first = v is None
        if self.tables is not None:
            fp = self._shared
            if fp is not None and fp.key is not None and fp.key[0] == qb and fp.key[1] == vb:
                _block(q, self._zero_v if first else v, *self._kin, fp.X, fp.axes, fp.T, fp.Tdot, True, *self._args,
                       first, out)
            else:  # (the pass runs in this step's own arrays: the shared one is left as it is)
                _block(q, self._zero_v if first else v, *self._kin, *self._own, False, *self._args, first, out)
        else:
            sites = self.coop.sites
            if first:
                (x1, x2), (J1, J2) = kin.pose_jacobians(sites)
                X1, X2 = site_jets(x1, J1), site_jets(x2, J2)
            else:
                (x1, x2), (J1, J2), _, (Jd1, Jd2) = kin.pose_jacobian_derivatives(sites)
                X1, X2 = site_jets(x1, J1, v, Jd1), site_jets(x2, J2, v, Jd2)
            _block_from_sites(X1, X2, self._row_i, self._row_x, self._row_w, self._row_f, self._hold, first, out)
        self._key, self._block = (qb, vb, t), out
        return out

    def frames(self) -> tuple[np.ndarray, np.ndarray]:
        """The jets (8, 3 + n) of x_r and x_a (views of :meth:`block`)."""
        out = self.block(None)
        return out[0:8], out[8:FRAMES]


def cooperative_step(coop: Any) -> CooperativeStep:
    """The :class:`CooperativeStep` of ``coop`` (built at the first call, then shared by its items)."""
    step = getattr(coop, "_step", None)
    if step is None:
        step = coop._step = CooperativeStep(coop)
    return step


def need(coop: Any, where: str) -> Any:
    """``coop``, or a ConfigError naming ``where`` if the config has no ``cdts`` entry (None)."""
    if coop is None:
        raise ConfigError(f"{where}: frame {ABSOLUTE!r} needs a top-level 'cdts: {{frames: [F1, F2]}}' entry")
    return coop


_OFFSETS: dict[tuple, np.ndarray] = {}


def offset_dq(offset: Any) -> np.ndarray:
    """The unit DQ of a translation offset [m] (cached by value)."""
    key = (0.0, 0.0, 0.0) if offset is None else tuple(float(o) for o in np.ravel(offset))
    P = _OFFSETS.get(key)
    if P is None:
        if len(_OFFSETS) > 1024:
            _OFFSETS.clear()
        P = _OFFSETS[key] = dqa.from_translation(np.asarray(key, dtype=float))
    return P


class AbsoluteRow:
    """Rows of the CDTS absolute frame as jets [d, ḋ, d̈₀, J] (rows of the shared :class:`CooperativeStep`: no
    numpy terms): with ``plane`` the signed distance d = <p, n> − δ − ``distance`` [m] of the frame point p
    (``offset`` [m] in the frame) to the (possibly moving) plane (3.8)-(3.9); with ``axis`` the tilt margin
    f_safe − ||l − l_ref||² of that axis about the fixed unit direction ``reference`` (4.28), f_safe =
    2 − 2 cos φ_safe (4.29); with ``target`` (3,) [m] the frame point's position minus the target (3 rows). The
    row formulas are those of the compiled rows (:mod:`wbcvfi.vfi.compiled`), on the point's or the axis's jet;
    the numpy oracles are ``absolute_plane_terms``, ``absolute_tilt_terms`` and ``absolute_point``
    (:mod:`wbcvfi.engine.cdts`)."""

    def __init__(self, coop: Any, name: str, *, offset: Any = None, plane: Any = None, axis: str | None = None,
                 reference: Any = (0.0, 0.0, 1.0), phi_safe: float | None = None, distance: float = 0.0,
                 target: Any = None) -> None:
        self.coop, self.name = need(coop, name), name
        if (plane is not None) + (axis is not None) + (target is not None) != 1:
            raise ConfigError(f"{name}: an absolute-frame row needs a plane, an axis or a target (one of them)")
        self.step = step = cooperative_step(self.coop)
        if plane is not None:  # point-plane row: <p, n> - δ - distance
            self.start = step.add(POINT_ROW, offset_dq(offset), plane=plane, formula=_PPI, offset=-float(distance))
            k = 1
        elif axis is not None:  # the margin f_safe - ||l - l_ref||^2
            if axis not in AXES or phi_safe is None:
                raise ConfigError(f"{name}: a tilt row needs an axis (x, y or z) and phi_safe; got {axis!r}")
            self.start = step.add(AXIS_ROW, AXES[axis], reference=reference, formula=_ANGLE, sign=-1.0,
                                  offset=_cone_bound_cached(phi_safe))
            k = 1
        else:
            self.start = step.add(POSITION_ROWS, offset_dq(offset), target=target)
            k = 3
        self.rows = slice(self.start, self.start + k)

    def retarget(self, target: Any) -> None:
        """A new target [m] of a position row (the next :meth:`jets` uses it)."""
        self.step.set_target(self.start, target)

    def jets(self, t: float, v: np.ndarray | None) -> np.ndarray:
        """The rows' jets (k, 3 + n) at the last ``kin.update(q[, v])`` and time t [s] (a view of the step's block
        of that state); v None (first order): ḋ = ζ (the frame's rates are zero without q̇) and d̈₀ = 0 (ζ of the
        plane's motion is kept: the tilt's reference is fixed, ζ = ζ̇ = 0, so ``use_residual`` changes nothing
        there); a position row's rates are then J q̇ = 0 and J̇ q̇ = 0."""
        out = self.step.block(t)[self.rows]
        if v is None and self.coop.kin.v is not None and self.rows.stop - self.start == 1:  # (rates of kin.v kept)
            out = out.copy()
            out[0, 2] = 0.0
        return out
