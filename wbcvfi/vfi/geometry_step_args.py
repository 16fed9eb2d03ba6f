"""The coal step's setup and slow paths (:class:`StepSetup`) and its small compiled parts
(:mod:`wbcvfi.vfi.geometry_step`). The step's two calls take the arrays that stay the same from step to step
through one argument table (:mod:`wbcvfi.address_table`), built once per setting by :class:`StepSetup`.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from wbcvfi.address_table import JIT_NO_REFCOUNT, address_table
from wbcvfi.errors import ShapeError
from wbcvfi.vfi.compiled import PointKinematics
from wbcvfi.vfi.geometry_coherence import raise_bounds
from wbcvfi.vfi.geometry_compiled_rows import _lower_bounds
from wbcvfi.vfi.geometry_place import place_point, place_sinusoid
from wbcvfi.vfi.geometry_raw import read_results
from wbcvfi.vfi.geometry_results import _finish_query, finish_query

__all__ = ["StepSetup", "violation_into"]

_JIT = {"cache": True, "nogil": True}
_JIT_NO_RC = JIT_NO_REFCOUNT  # (no reference counting: kernels that allocate nothing; wbcvfi.address_table)


@numba.njit(**_JIT_NO_RC)
def violation_into(d, d_safe, sign, out):  # noqa: ANN001, ANN201
    """out = max(0, sign (d_safe − d)) [m] elementwise: how far each row is past its bound (the monitors'
    violation; numpy.maximum(0.0, ·)'s values, NaN propagated, −0.0 kept as numpy's SIMD maximum does here).
    Allocates nothing (no reference counting: no meminfo made for its two arrays at each call from Python)."""
    for i in range(d.shape[0]):
        x = sign * (d_safe - d[i])
        out[i] = 0.0 if 0.0 > x else x


@numba.njit(inline="always", **_JIT)
def _activate(lb, within, broad, mask, active):  # noqa: ANN001, ANN202
    """active = not (lb > within) (every pair without ``broad``); returns (whether ``active`` differs from ``mask``
    (the pairs active in coal's GeometryData), the number of active pairs)."""
    changed = False
    n_on = 0
    for i in range(active.shape[0]):
        active[i] = not (lb[i] > within) if broad else True
        changed |= active[i] != mask[i]
        n_on += active[i]
    return changed, n_on


@numba.njit(inline="always", **_JIT)
def _broad(R, pos, centre, radius, kind, half, plane, box_half, pg, within, broad, mask, lb, active):  # noqa: ANN001, ANN202
    """The broad phase at the placements R (g, 3, 3), pos (g, 3): lower bounds lb (k,) and active (k,) (without
    ``broad``: every pair active, lb not computed); returns :func:`_activate`'s (changed, number active)."""
    if broad:
        _lower_bounds(R, pos, centre, radius, kind, half, plane, box_half, pg, lb)
    return _activate(lb, within, broad, mask, active)


@numba.njit(inline="always", **_JIT)
def _broad_coherent(R, pos, centre, radius, kind, half, plane, box_half, pg, within, mask, lb, active, reach, margin,
                    d0, M0):  # noqa: ANN001, ANN202, PLR0913
    """:func:`_broad` (with ``broad``) whose bounds ≤ within are raised to the pairs' temporal bounds where those
    exceed it (:func:`~wbcvfi.vfi.geometry_coherence.raise_bounds`: coal's last exact distance d0 (k,) [m] at the
    placements M0 (k, 2, 12), the geometries' reach (g,) [m], the margin (2,)); a pair whose bounding spheres are
    already farther apart than within keeps their bound (no box or halfspace bound: the same pairs skipped)."""
    _lower_bounds(R, pos, centre, radius, kind, half, plane, box_half, pg, lb, within)
    raise_bounds(R, pos, centre, reach, margin, pg, within, d0, M0, lb)
    return _activate(lb, within, True, mask, active)


@numba.njit(**_JIT_NO_RC)
def _placements_broad(raw, centre, radius, kind, half, plane, box_half, pg, within, broad, mask, R, pos, lb, active):  # noqa: ANN001, ANN201
    """Rotations R (g, 3, 3) and translations pos (g, 3) read from the placements view (g, 12) (rotation
    column-major), then :func:`_broad` (the collision checker's broad phase). Allocates nothing (no reference
    counting)."""
    for i in range(raw.shape[0]):
        for c in range(3):
            for r in range(3):
                R[i, r, c] = raw[i, 3 * c + r]
            pos[i, c] = raw[i, 9 + c]
    return _broad(R, pos, centre, radius, kind, half, plane, box_half, pg, within, broad, mask, lb, active)


@numba.njit(**_JIT_NO_RC)
def _read_finish(raw, cd, cn, cp, queried, wanted, limit, lb, absurd, d, p1, n, read, bad, measured):  # noqa: ANN001, ANN201
    """coal's results of the ``queried`` pairs from the results view into d, p1, n, read
    (:func:`~wbcvfi.vfi.geometry_raw.read_results`: witnesses of the ``wanted`` ones not beyond ``limit``) and the
    failure check into bad, measured (``_finish_query``); returns (any bad, all measured)."""
    read_results(raw, cd, cn, cp, queried, wanted, limit, d, p1, n, read)
    return _finish_query(d, p1, n, queried, read, lb, absurd, bad, measured)


@numba.njit(**_JIT_NO_RC)
def _off_rows(jets, ok, mon, off):  # noqa: ANN001, ANN201
    """The rows the QP switches off, from the jets' d = jets[:, 0] [m] and mon = (d_safe [m], sign, influence [m];
    inf: none): off[r] = sign (d − d_safe) > influence (past d_safe + influence, the controller's use of
    :meth:`~wbcvfi.engine.items.Constraint.margin`) or not ok[r] (no constraint this step: ``last_active``)."""
    d_safe, sign, influence = mon[0], mon[1], mon[2]
    for r in range(jets.shape[0]):
        off[r] = sign * (jets[r, 0] - d_safe) > influence or not ok[r]


class StepSetup:
    """The parts of :class:`~wbcvfi.vfi.geometry_step.CoalStep` outside its step (a mixin: it reads the step's packed
    arrays ``_AF, _AI, _AB, _dims, _KI, _KF``, the query's views and ``_pairs, _m, _settings, _monitor``): the
    argument tables of the bound settings, the pass, the one-time checks, the translating shapes and the slow paths
    (the bindings' read before the results view is checked, failed queries)."""

    #: whether the step's broad phase also skips the pairs whose temporal bound (:mod:`wbcvfi.vfi.geometry_coherence`:
    #: coal's last exact distance minus how far the two bodies can have moved since) exceeds the threshold, and leaves
    #: a pair whose bounding spheres are past the threshold at the spheres' bound (no box or halfspace bound: the same
    #: pairs skipped); used only with the cut and ``skipped_distance="bound"``, where a pair queried beyond the
    #: threshold gets the rows of a skipped one (J = 0, switched off) but for d: its exact distance, here a bound.
    #: False: the general path's broad phase and bounds, bit for bit (read when the settings are bound)
    temporal_bound: bool = True

    def _arm(self) -> tuple:
        """The compiled calls' argument table (:data:`~wbcvfi.vfi.geometry_step._TABLE`) of the bound settings and
        what the step reads of them: (table, its arrays, queried is active, queried is all pairs, features, broad,
        contact_limit, queried, wanted, limit); made once the placements view is checked."""
        p, m, cs = self._pairs, self._m, self._cs
        within, cut, use_residual = self._settings[:3]
        broad = within is not None
        exact = p.skipped_distance == "exact"
        active, all_pairs = self._active, p._all_pairs
        queried = active if broad and not exact else all_pairs
        wanted = active if exact else all_pairs
        limit = float(within) if cut and broad else np.inf
        features = p.second_order == "curvature"
        contact_limit = float(p.contact_within if within is None else within)
        mon = self._no_mon if self._monitor is None else np.ascontiguousarray(self._monitor, dtype=np.float64)
        # the temporal bound (geometry_coherence) only where a queried pair beyond within gets no witnesses (cut),
        # as a skipped one: the rows are then the same whichever of the two skips it
        self._coherent[0] = self.temporal_bound and broad and bool(cut) and not exact
        P, arrays = self._table(m._raw_oMg, queried, wanted, float(within) if broad else 0.0, limit, contact_limit,
                                broad, features, use_residual, mon)
        self._args = (P, arrays, queried is active, queried is all_pairs, features, broad, contact_limit, queried,
                      wanted, limit)
        return self._args

    def _table(self, oMg: np.ndarray, queried: np.ndarray, wanted: np.ndarray, within: float, limit: float,
               contact_limit: float, broad: bool, features: bool, use_residual: bool,
               mon: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        """The argument table :data:`_TABLE` of these arrays and settings, and the arrays it points to (kept with
        it)."""
        m, cs = self._m, self._cs
        arrays = [cs.X, cs.axes, cs.T, cs.Tdot, cs.support, m.local, oMg, self._AF, self._AI, self._AB, self._dims,
                  m.mask, self._env_u, mon, queried, wanted, np.array([within, limit, contact_limit])]
        values = [self._AF.size, self._AI.size, self._AB.size, self._dims.size, self._env_u.shape[0], mon.size,
                  broad, features, use_residual, *m._raw_cols]
        keep: list[np.ndarray] = []  # (the point's arrays: by address among the values, kept alive with the table)
        values += self._point_entries(keep)
        return address_table(arrays, values), arrays + keep

    def _point_entries(self, keep: list) -> list[int]:
        """The table's entries of the one translating §4.1 point the step's first call places itself (1, its index
        in env_u, its geometry id, the addresses of its parameters (9,) and of its object placement view (12,),
        both appended to ``keep``, the arrays the table keeps alive) when the step's moving shapes are that point
        alone (:meth:`_move`'s list: one shape with ``fill_params``); else zeros (placed by :meth:`_move`)."""
        points = self._points
        if self._moving and points and len(points) == 1 and points[0][4] is not None:
            e, gid, _, view, par = points[0]
            if (view.flags.c_contiguous and view.flags.writeable and view.dtype == np.float64 and view.shape == (12,)
                    and par.flags.c_contiguous and par.dtype == np.float64 and par.shape == (9,)):
                keep += [par, view]
                return [1, int(e), int(gid), par.ctypes.data, view.ctypes.data]
        return [0, 0, 0, 0, 0]

    def _use_pass(self) -> None:
        """The pairs' point kinematics (the model's shared one if None) as the pass of the compiled calls: its
        arrays in their arguments, its static tables copied into KI, KF (:data:`_OFFSETS`)."""
        p = self._pairs
        if p.point_kinematics is None:
            p.point_kinematics = PointKinematics.shared(p.robot.model)
        self._pk, self._cs, self._args = p.point_kinematics, p.point_kinematics._cs, None
        kt = self._cs.kin_tables
        KI, KF = np.concatenate(kt[:5]), np.concatenate([a.reshape(-1) for a in kt[5:]])
        if KI.shape != self._KI.shape or KF.shape != self._KF.shape:
            raise ShapeError(f"CoalStep: point kinematics of a model with {len(kt[0])} joints, not the robot's")
        self._KI[:], self._KF[:] = KI, KF

    def _ready(self, kin: Any, t: float) -> bool:
        """The one-time checks of the first call: the placements view checked (False: it is not usable)."""
        m = self._m
        return m._raw_oMg is not None and (m._raw_oMg_checked or m.view_usable(kin.data, t))

    def _move(self, t: float) -> bool:
        """The translating shapes at time t [s]: their motion in ``_env_u`` (once per t) and their placements
        (:meth:`~wbcvfi.vfi.geometry_model.PairModel.place_moving`, once per t); False: a shape moving by a pose
        function. Once they have been placed, translating point shapes with a placement view are written by one
        compiled call each (:func:`~wbcvfi.vfi.geometry_place.place_point`, the same values; the §4.1 point's from t
        and its parameters, :func:`~wbcvfi.vfi.geometry_place.place_sinusoid`, without its state's arrays)."""
        m, points = self._m, self._points
        if not points:
            if t != self._env_t and not self._motion(t):
                return False
            m.place_moving(t)
            if points is not None:
                return True
            # after the first placement: the shapes that place_point can write (all or none), then written once (the
            # same values again: the kernels load at this first call, e.g. Controller.warm_up's step, not in a timed
            # step: ~5 ms from cache)
            env = {id(s): e for e, s in self._pairs._moving_shapes}
            fast = [(env[id(s)], gid, s, view, getattr(s.pose, "fill_params", lambda: None)())
                    for (gid, s), view in zip(m._moving, m._moving_views)
                    if view is not None and hasattr(s.pose, "state") and gid in m._moving_R and id(s) in env]
            points = self._points = fast if len(fast) == len(m._moving) == len(env) else []
        elif t == self._env_t and t == m._placed_t:
            return True
        env_u, local = self._env_u, m.local
        for e, gid, shape, view, par in points:  # (par None, or t or the state not finite: state(t) read)
            if par is None or not place_sinusoid(float(t), par, e, gid, env_u, local, view):
                st = shape._point_state(t)
                place_point(st.value, st.dot, st.ddot, e, gid, env_u, local, view)
        if points:
            self._env_t = m._placed_t = t
        return True

    def _motion(self, t: float) -> bool:
        """The translating shapes' (velocity, acceleration) at t into ``_env_u`` (False: a pose function)."""
        env_u = self._env_u
        for e, shape in self._pairs._moving_shapes:
            u = shape.uniform_motion(t)
            if u is None:  # (a pose function: its motion differs from point to point)
                return False
            env_u[e, 0], env_u[e, 1] = u[0], u[1]
        self._env_t = t
        return True

    def _failed(self, broad: bool, rows: np.ndarray) -> np.ndarray:
        """The failed queries of the fused call (bounds and centre lines, named: ``_handle_failures``); returns
        the rows with derivatives."""
        bad = self._bad
        self._pairs._handle_failures(bad, self._lb if broad else None, self._R, self._pos, self._d, self._p1, self._n)
        return rows | (bad & self._active if broad else bad)

    def _bindings(self, queried: np.ndarray, wanted: np.ndarray, limit: float, broad: bool) -> tuple[int, np.ndarray]:
        """coal's results through the bindings (until a query has checked the results view) into the query's
        arrays, the failure check and the failures' handling; returns (status: 1, plus 2 if all pairs were
        measured; the rows with derivatives: the read's own array, as the general path's)."""
        all_pairs = self._pairs._all_pairs
        d, p1, n, read = self._m.read(None if queried is all_pairs else queried, None if wanted is all_pairs else
                                      wanted, limit)
        bad, measured, any_bad, all_measured = finish_query(d, p1, n, queried, read, self._lb, self._absurd)
        self._d[:], self._p1[:], self._n[:], self._read[:] = d, p1, n, read
        self._bad[:], self._measured[:] = bad, measured
        rows = read
        if any_bad:
            rows = self._failed(broad, rows)
        else:
            self._pairs.last_failed = []
        return 1 | (2 if all_measured else 0), rows
