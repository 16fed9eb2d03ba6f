"""The engine's per-step coal path: the jets of every row of a :class:`~wbcvfi.vfi.geometry_pairs.CollisionPairs`
in two compiled calls around coal's query.

:meth:`CollisionPairs.terms_arrays` followed by :func:`wbcvfi.engine.items.row_jets` runs the same kernels
(:mod:`wbcvfi.vfi.geometry_compiled`, :mod:`wbcvfi.vfi.geometry_compiled_rows`) but from Python, a call
per stage with some forty arguments each and a dozen numpy temporaries; with a handful of pairs that glue
costs several times the kernels and coal's queries together. Here, per step:

1. :func:`_place_broad` — the §4.1 ball, when the step's moving shapes are that point alone and the step is steady
   (:meth:`CoalStep.steady`; else :meth:`StepSetup._move` places it from Python, the same values), the compiled
   forward pass (when the model's shared
   :class:`~wbcvfi.vfi.compiled.PointKinematics` is not at this (q, v) yet: the controller's
   :class:`~wbcvfi.vfi.compiled.RowProgram` runs it in the same arrays), the geometry placements from its joint
   poses written into ``GeometryData.oMg`` through its zero-copy view (:mod:`wbcvfi.vfi.geometry_place`,
   :mod:`wbcvfi.vfi.geometry_raw`; no Pinocchio forward pass, no ``updateGeometryPlacements``) and the broad
   phase's lower bounds and active mask (with the cut, also the temporal bound of :mod:`wbcvfi.vfi.geometry_coherence`:
   coal's last exact distance of a pair minus how far its bodies can have moved since, stored here before the
   placements are overwritten; :attr:`CoalStep.temporal_bound`);
2. ``pinocchio.computeDistances`` of the active pairs (skipped, with the activation, when none is active);
3. :func:`_query_jets`, one call: :func:`_read_finish` (coal's results
   from the view of ``distanceResults`` and the failure check,
   :func:`~wbcvfi.vfi.geometry_compiled_rows._finish_query`), then :func:`_rows_jets` — the features and contact
   rows (``_classify``), the environment's motion at the rows (translating shapes: one velocity and acceleration
   per shape, read once per t), the rows' derivatives (``_assemble``, the Jacobians straight into the jets) and
   their jets [d, ḋ, d̈₀, J] (ḋ = J q̇ + ζ (4.1)/(4.7), d̈₀ = J̇q̇ + ζ̇ (4.6)/(4.8), the formula of
   :func:`wbcvfi.engine.items.row_jets`) — and, for
   :class:`~wbcvfi.engine.items.CoalConstraint`, the rows the QP switches off (:func:`_off_rows`).

The static tables, the stage arrays and the query's arrays are packed once into one array per dtype (AF, AI, AB:
:func:`_layouts`, :data:`_OFFSETS`), and both compiled calls reach them, the forward pass's arrays, the placements
view and the bound settings through one argument table (:data:`_TABLE`,
:func:`~wbcvfi.address_table.address_table`, made once per setting by :meth:`CoalStep.bind`: numba unboxes
each argument of a call from Python, 0.1–0.2 µs apiece); ``last_active`` is copied only when read
(:meth:`~wbcvfi.vfi.geometry_results.PairResults.last_active`). Translating point shapes are placed and their
motion read once per t in one compiled call each (:func:`~wbcvfi.vfi.geometry_place.place_point`).

Outcomes are bit-identical to ``row_jets(*terms_arrays(...))`` (whose broad phase has no temporal bound: with it,
the rows are the same but for the d of the off rows of the pairs it skips, a lower bound instead of coal's distance
beyond the threshold, and of the pairs whose bounding spheres are past it, the spheres' bound not raised by the
boxes: ``tests/test_s13a_temporal_bound.py``; without, ``tests/test_coal_step.py``: both place the
geometries from the compiled pass, equal to Pinocchio's placements to ~1e-15, ``tests/test_step_placements.py``).
A failed coal query stops the call after the read and is handled in Python as there (bounds and centre lines,
named), then :func:`_rows_jets` runs; until a query has checked the results view against the bindings, the
results are read through the bindings (a step that queries no pair reads nothing: it takes the fused call,
``tests/test_coal_fast_paths.py``); a shape moving by a pose function (motion by finite differences at the row
points) takes the general path.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
import pinocchio as pin

from wbcvfi.address_table import JIT_NO_REFCOUNT, cview, table_view
from wbcvfi.errors import WbcvfiError
from wbcvfi.vfi.compiled import PointKinematics
from wbcvfi.vfi.geometry_compiled import _classify
from wbcvfi.vfi.geometry_coherence import coherence_arrays, coherence_margin, reaches, remember
from wbcvfi.vfi.geometry_compiled_rows import _assemble
from wbcvfi.vfi.geometry_place import forward_placements, place_sinusoid
from wbcvfi.vfi.geometry_step_layout import (
    _OFFSETS,
    _layouts,
    _pack,
    _split,
    _unpack_broad,
    _unpack_kin,
    _unpack_query,
    _unpack_scratch,
    _unpack_stage,
    _unpack_static,
    _views,
)
from wbcvfi.vfi.geometry_step_args import (  # noqa: F401 - _placements_broad, violation_into: imported from here
    _broad,
    _broad_coherent,
    _off_rows,
    _placements_broad,
    _read_finish,
    StepSetup,
    violation_into,
)

__all__ = ["CoalStep", "violation_into"]

_JIT = {"cache": True, "nogil": True}
#: the step's kernels allocate nothing (their scratch: the end of AF, AI) and compile without numba's reference
#: counting (:data:`~wbcvfi.address_table.JIT_NO_REFCOUNT`): no atomic count on each array view and argument, and
#: no meminfo made for each array argument from Python
_JIT_NO_RC = JIT_NO_REFCOUNT
#: the float64 scratch of :func:`_place_arrays` at the start of the rows' scratch: the forward pass's (5, 8)
_PLACE_SCRATCH = 40


# ------------------------------------------------------------------------------------------ packing
#: the argument table of the step's two calls (:func:`~wbcvfi.address_table.address_table`): the addresses
#: of X (nj, 8), axes (nv, 6), T, Tdot (nj, 6), support (nj, nv) (the forward pass's arrays), local, the placements
#: view (g, 12), AF, AI, AB, dims, the pairs active in coal (k,), env_u (ne, 2, 3), mon, queried, wanted (k,) and
#: (within, limit, contact_limit) [m], then the sizes of AF, AI, AB, dims, ne, mon, broad, features, use_residual
#: (1/0) and the results view's columns (cd, cn, cp)
_TABLE = ("X", "axes", "T", "Tdot", "support", "local", "oMg", "AF", "AI", "AB", "dims", "mask", "env_u", "mon",
          "queried", "wanted", "limits", "n_AF", "n_AI", "n_AB", "n_dims", "ne", "n_mon", "broad", "features",
          "use_residual", "cd", "cn", "cp", "point", "point_e", "point_gid", "point_par", "point_view")
#: (the last five: the one translating §4.1 point the step places itself (1/0; :func:`_place_broad`), its shape's
#: index in env_u and geometry id, the addresses of its parameters (9,) and of its object placement view (12,))


@numba.njit(inline="always", **_JIT)
def _table(P):  # noqa: ANN001, ANN202
    """The arrays of an argument table :data:`_TABLE` at their shapes (:func:`~wbcvfi.address_table.table_view`:
    no meminfo)."""
    f, i, b = np.float64, np.int64, np.bool_
    dims = table_view(P, 10, 0, (P[20],), i)
    k, g, nv, nj, ne = dims[0], dims[1], dims[6], dims[18], P[21]
    return (table_view(P, 0, 0, (nj, 8), f), table_view(P, 1, 0, (nv, 6), f), table_view(P, 2, 0, (nj, 6), f),
            table_view(P, 3, 0, (nj, 6), f), table_view(P, 4, 0, (nj, nv), b), table_view(P, 5, 0, (g, 12), f),
            table_view(P, 6, 0, (g, 12), f), table_view(P, 7, 0, (P[17],), f), table_view(P, 8, 0, (P[18],), i),
            table_view(P, 9, 0, (P[19],), b), dims, table_view(P, 11, 0, (k,), b),
            table_view(P, 12, 0, (ne, 2, 3), f), table_view(P, 13, 0, (P[22],), f), table_view(P, 14, 0, (k,), b),
            table_view(P, 15, 0, (k,), b), table_view(P, 16, 0, (3,), f))


@numba.njit(**_JIT_NO_RC)
def _place_broad(forward, q, vk, t, P):  # noqa: ANN001, ANN201
    """:func:`_place_arrays` with the arrays of the argument table P (:data:`_TABLE`); first, if the table has a
    translating §4.1 point (P[29]) and t [s] is not NaN, that point placed at t
    (:func:`~wbcvfi.vfi.geometry_place.place_sinusoid`, as :meth:`StepSetup._move` places it). Returns (False, -1),
    nothing else done, if its state at t is not finite (the caller then places it from ``state(t)``)."""
    X, axes, T, Tdot, _, local, raw, AF, AI, AB, dims, mask, env_u, _, _, _, limits = _table(P)
    if P[29] != 0 and t == t:
        if not place_sinusoid(t, table_view(P, 32, 0, (9,), np.float64), P[30], P[31], env_u, local,
                              table_view(P, 33, 0, (12,), np.float64)):
            return False, -1
    return _place_arrays(forward, q, vk, X, axes, T, Tdot, local, raw, AF, AI, AB, dims, limits[0], P[23] != 0, mask)


@numba.njit(**_JIT_NO_RC)
def _place_arrays(forward, q, vk, X, axes, T, Tdot, local, raw, AF, AI, AB, dims, within, broad, mask):  # noqa: ANN001, ANN201, PLR0913
    """The point kinematics' forward pass at (q, vk) if ``forward`` (its static tables packed in AI, AF), the
    geometry placements from its joint poses into the placements view ``raw`` (g, 12) and the packed R (g, 3, 3),
    pos (g, 3) (:func:`~wbcvfi.vfi.geometry_place.forward_placements`), then :func:`_broad` into the packed lb,
    active (the broad phase's tables and the query's arrays packed in AF, AI, AB: :func:`_layouts`,
    :data:`_OFFSETS`; the scratch, :data:`_PLACE_SCRATCH`: the rows' at the end of AF)."""
    F, _, QF, _, I, _, _, _, QB = _split(AF, AI, AB, dims)
    fs = _unpack_scratch(AF, AI, dims)[0]
    parent, jtype, qidx, vidx, jnv, basis, S_local = _unpack_kin(AI, AF, dims)
    R, pos, lb, d, _, _, active, _, _, measured = _unpack_query(QF, QB, dims[0], dims[1])
    centre, radius, kind, half, plane, box_half, pg, geom_joint = _unpack_broad(F, I, dims)
    reach, margin, d0, M0 = coherence_arrays(F, QF, dims[0], dims[1], dims[19], dims[20])
    coherent = broad and dims[21] != 0
    if coherent:  # (the last step's exact distances and their placements, before they are overwritten)
        remember(R, pos, centre, pg, d, measured, d0, M0)
    forward_placements(forward, q, vk, parent, jtype, qidx, vidx, jnv, basis, S_local, X, axes, T, Tdot, geom_joint,
                       local, raw, R, pos, cview(fs, 0, (5, 8)))
    if coherent:
        return _broad_coherent(R, pos, centre, radius, kind, half, plane, box_half, pg, within, mask, lb, active,
                               reach, margin, d0, M0)
    return _broad(R, pos, centre, radius, kind, half, plane, box_half, pg, within, broad, mask, lb, active)


@numba.njit(**_JIT_NO_RC)
def _rows_jets(I, F, B, dims, prm, SF, SI, SB, R, pos, d, p1, n, act, axes, T, Tdot, support, v, second, features,
               moving, use_residual, contact_limit, env_u, jets, fs, ks, clean):  # noqa: ANN001, ANN201, PLR0913
    """Stage 1 (``_classify``), the translating shapes' motion at the rows, stage 2 (``_assemble``) and the jets
    [d, ḋ, d̈₀, J] (rows, 3 + nv) into ``jets``; returns whether any row has derivatives. fs, ks: the scratch of
    both stages (float64, int64; :meth:`~wbcvfi.vfi.geometry_compiled_rows.CompiledPairRows.scratch_sizes`, packed
    at the end of AF, AI: :func:`_unpack_scratch`). ``clean``: the rows of a kept ``jets`` whose J block is all
    zeros, or empty for a fresh one (:func:`~wbcvfi.vfi.geometry_compiled_rows._assemble`)."""
    k, g, nr, nf, nc, extra, nv = dims[0], dims[1], dims[2], dims[3], dims[4], dims[5], dims[6]
    (pg, gk, fv_start, fv_count, cv_start, cv_count, slot, joints, row_pair, env_of_row, grad, ghl, fv_reach,
     cv_reach, FV, CV, flat, eligible) = _unpack_static(I, F, B, k, g, nr, nf, nc)
    (P, D, T1, T2, d_row, gaps, env_v, env_a, env_om, zeta, acc, zeta_dot, kinds, plane_side, face, known,
     ok) = _unpack_stage(SF, SI, SB, k, nr, nv)
    tol, ntol, margin, spacing, unused_offset, same_tol = prm[0], prm[1], prm[2], prm[3], prm[4], prm[5]
    for r in range(nr):
        gaps[r] = 0.0
    classify_features = features and second
    _classify(pg, gk, grad, ghl, FV, fv_start, fv_count, fv_reach, CV, cv_start, cv_count,
              cv_reach, flat, eligible, slot, R, pos, d, p1, n, act, classify_features, contact_limit, tol, ntol,
              margin, spacing, extra, P, D, T1, T2, face, known, kinds, d_row, plane_side, ok, gaps, unused_offset,
              fs, ks)
    any_ok = False
    for r in range(nr):
        any_ok |= ok[r]
    if not any_ok:  # no row with derivatives (every pair far): J = 0, ζ = J̇q̇ = ζ̇ = 0
        flags = clean.shape[0] == nr and nr > 0
        for r in range(nr):
            jets[r, 0] = d_row[r]
            jets[r, 1] = 0.0
            jets[r, 2] = 0.0
            if not (flags and clean[r]):  # (a kept jets' J block already zero: not written again)
                for c in range(3, 3 + nv):
                    jets[r, c] = 0.0
                if flags:
                    clean[r] = True
        return False
    if moving:  # translating shapes: one (v, a) per shape (ω = 0); static shapes' rows stay zero
        for r in range(nr):
            e = env_of_row[r]
            if e >= 0:
                for a in range(3):
                    env_v[r, a] = env_u[e, 0, a]
                    env_a[r, a] = env_u[e, 1, a]
    # (the rows' Jacobians assembled in place: the jets' J block, column 3 on)
    _assemble(axes, T, Tdot, support, joints, row_pair, P, n, ok, plane_side, env_of_row, env_v, env_a, env_om,
              second, features, moving, D, T1, T2, face, known, same_tol, d_row, d, unused_offset, jets, 3, zeta, acc,
              zeta_dot, fs, ks, clean)
    finite_v = True
    if second:
        for c in range(nv):
            finite_v &= math.isfinite(v[c])
    for r in range(nr):  # wbcvfi.vfi.jets.fill_jets (4.1)/(4.6), J already in place (not copied onto itself)
        jets[r, 0] = d_row[r]
        z = zeta[r] if use_residual else 0.0
        if not ok[r] and finite_v:  # (a row without derivatives: J = 0, ζ = J̇q̇ = ζ̇ = 0, so J q̇ + ζ = 0.0 and
            jets[r, 1] = 0.0  # J̇q̇ + ζ̇ = 0.0 exactly for a finite q̇: the sum over J's zeros not formed)
            jets[r, 2] = 0.0
        elif second:
            s = 0.0
            for c in range(nv):
                s += jets[r, 3 + c] * v[c]
            jets[r, 1] = s + z
            jets[r, 2] = acc[r] + (zeta_dot[r] if use_residual else 0.0)
        else:
            jets[r, 1] = z
            jets[r, 2] = 0.0
    return True


@numba.njit(**_JIT_NO_RC)
def _query_jets(raw, v, second, jets, off, clean, P):  # noqa: ANN001, ANN201
    """:func:`_fused` with the results view ``raw``, v, second, the jets and off rows out (``clean``: see
    :func:`_rows_jets`), and the arrays and settings of the argument table P (:data:`_TABLE`)."""
    _, axes, T, Tdot, support, _, _, AF, AI, AB, dims, _, env_u, mon, queried, wanted, limits = _table(P)
    return _fused(raw, P[26], P[27], P[28], queried, wanted, limits[1], AF, AI, AB, dims, axes, T, Tdot, support,
                  P[24] != 0, P[25] != 0, limits[2], env_u, mon, v, second, jets, off, clean)


@numba.njit(**_JIT_NO_RC)
def _fused(raw, cd, cn, cp, queried, wanted, limit, AF, AI, AB, dims, axes, T, Tdot, support, features,
           use_residual, contact_limit, env_u, mon, v, second, jets, off, clean):  # noqa: ANN001, ANN201, PLR0913
    """One call after coal's query (the tables, the stage and the query's arrays packed in AF, AI, AB:
    :func:`_layouts`, :data:`_OFFSETS`; prm[6]: the absurd |distance| [m]): :func:`_read_finish`, then (no failed
    query) :func:`_rows_jets` with rows = read and, if mon has three entries, :func:`_off_rows`. Returns 1 if a
    query failed (stopped after the read: the caller handles the failures and calls :func:`_rows_jets`), plus 2 if
    all pairs were measured."""
    F, SF, QF, prm, I, SI, B, SB, QB = _split(AF, AI, AB, dims)
    R, pos, lb, d, p1, n, _, read, bad, measured = _unpack_query(QF, QB, dims[0], dims[1])
    absurd, moving, ok = prm[6], dims[15] != 0, SB[3 * dims[0]:3 * dims[0] + dims[2]]
    any_bad, all_measured = _read_finish(raw, cd, cn, cp, queried, wanted, limit, lb, absurd, d, p1, n, read, bad,
                                         measured)
    status = 2 if all_measured else 0
    if any_bad:
        return status | 1
    fs, ks = _unpack_scratch(AF, AI, dims)
    _rows_jets(I, F, B, dims, prm, SF, SI, SB, R, pos, d, p1, n, read, axes, T, Tdot, support, v, second, features,
               moving, use_residual, contact_limit, env_u, jets, fs, ks, clean)
    if mon.shape[0] == 3:
        _off_rows(jets, ok, mon, off)
    return status


class CoalStep(StepSetup):
    """The packed tables of one compiled :class:`~wbcvfi.vfi.geometry_pairs.CollisionPairs` and its per-step jets.

    :meth:`jets` takes the call's settings; :meth:`bind` then :meth:`run` split it for a caller whose settings
    rarely change (:class:`~wbcvfi.engine.items.CoalConstraint`): :meth:`bind` takes them (the compiled calls'
    argument table :data:`_TABLE` is made again at the next run when they changed), :meth:`run` is the step.

    Args:
        pairs: the pairs (compiled; its ``_compiled`` tables, row maps and environment are read once here).
        nv: the robot's velocity dimension.
        absurd: a |distance| [m] beyond this from coal is a failed query.
        unused_offset: an unused contact row's d − the pair's d [m].
        same_tol: a contact row whose Jacobian is within this of its witness row's is switched off.
    """

    def __init__(self, pairs: Any, nv: int, absurd: float, unused_offset: float, same_tol: float) -> None:
        cp = pairs._compiled
        k, g, nr, nf, nc = len(cp.pg), len(cp.gk), int(cp.n_rows), len(cp.FV), len(cp.CV)
        lay = _layouts(k, g, nr, nf, nc, nv)
        tables = {"pg": cp.pg, "gk": cp.gk, "fv_start": cp.fv_start, "fv_count": cp.fv_count, "cv_start": cp.cv_start,
                  "cv_count": cp.cv_count, "slot": cp.slot, "joints": cp.joints, "row_pair": pairs.row_pair,
                  "env_of_row": pairs._env_of_row, "grad": cp.grad, "ghl": cp.ghl, "fv_reach": cp.fv_reach,
                  "cv_reach": cp.cv_reach, "FV": cp.FV, "CV": cp.CV, "flat": cp.flat, "eligible": cp.eligible,
                  "kind": cp._kind, "geom_joint": pairs._model.geom_joint, "centre": cp._centre,
                  "radius": cp._radius, "half": cp._half, "plane": cp._plane, "box_half": cp._box_half,
                  "reach": reaches([o.geometry for o in pairs._model.gm.geometryObjects], cp._centre),
                  "coh_margin": coherence_margin(pairs._tol)}
        size = {key: sum(int(np.prod(shape)) for _, shape in lay[key]) for key in lay}
        prm = [cp.tol, cp.ntol, cp.margin, cp.spacing, unused_offset, same_tol, float(absurd)]
        if pairs.point_kinematics is None:
            pairs.point_kinematics = PointKinematics.shared(pairs.robot.model)
        kt = pairs.point_kinematics._cs.kin_tables  # (the forward pass's static tables: KI, KF, see _use_pass)
        nj = len(kt[0])
        ki, kf = 5 * nj, sum(a.size for a in kt[5:])
        n_fs, n_ks = cp.scratch_sizes(nv)
        n_fs = max(n_fs, _PLACE_SCRATCH)  # (the rows' scratch also serves _place_arrays, which runs before them)
        # one array per dtype (the compiled calls' arguments): AF = [F | SF | QF | prm | KF | scratch],
        # AI = [I | SI | KI | scratch], AB = [B | SB | QB] (the scratch of _rows_jets: _unpack_scratch)
        self._AF = np.concatenate([_pack(lay["F"], tables, np.float64), np.zeros(size["SF"] + size["QF"]), prm,
                                   np.zeros(kf + n_fs)])
        self._AI = np.concatenate([_pack(lay["I"], tables, np.int64), np.zeros(size["SI"] + ki + n_ks, np.int64)])
        self._AB = np.concatenate([_pack(lay["B"], tables, np.bool_), np.zeros(size["SB"] + size["QB"], np.bool_)])
        at = np.cumsum([size["F"], size["SF"], size["QF"], size["I"], size["B"], size["SB"]])
        f_broad = size["F"] - 15 * g - 2  # (the broad phase's fields: centre, radius, half, plane, box_half, then
        # the temporal bound's reach, coh_margin close F; I closes with kind, geom_joint)
        q_coh = size["QF"] - 25 * k  # (d0, M0 close QF)
        offsets = [at[0], at[1], at[2], size["I"], at[4] - at[3], at[5] - at[3], f_broad, size["I"] - 2 * g,
                   int(bool(pairs._moving_shapes)), size["I"] + size["SI"], at[2] + len(prm), nj, f_broad + 14 * g,
                   q_coh, 0]
        self._dims = np.array([k, g, nr, nf, nc, cp.extra, nv, *offsets], np.int64)
        self._coherent = self._dims[21:22]  # (StepSetup._arm: whether the step uses the temporal bound)
        o = dict(zip(_OFFSETS, offsets))
        self._I, self._F, self._B = self._AI[:o["SI"]], self._AF[:o["SF"]], self._AB[:o["SB"]]
        self._SF, self._SI, self._SB = self._AF[o["SF"]:o["QF"]], self._AI[o["SI"]:o["KI"]], self._AB[o["SB"]:o["QB"]]
        self._prm = self._AF[o["prm"]:o["KF"]]
        self._KI, self._KF = self._AI[o["KI"]:o["KI"] + ki], self._AF[o["KF"]:o["KF"] + kf]
        self._fs, self._ks = self._AF[o["KF"] + kf:], self._AI[o["KI"] + ki:]  # (the scratch of _rows_jets)
        self.stage = {**_views(self._SF, lay["SF"]), **_views(self._SI, lay["SI"]), **_views(self._SB, lay["SB"])}
        query = {**_views(self._AF[o["QF"]:o["prm"]], lay["QF"]), **_views(self._AB[o["QB"]:], lay["QB"])}
        self._env_u = np.zeros((max(len(pairs.environment), 1), 2, 3))  # (v, a) of each translating shape
        self._zero_v = np.zeros(nv)
        self._absurd = float(absurd)
        self.nv, self.n_rows = nv, nr
        # the query's arrays (views of AF, AB), rewritten at every call (CollisionPairs.last copies what it keeps)
        self._R, self._pos, self._lb = query["R"], query["pos"], query["lb"]
        self._d, self._p1, self._n, self._active = query["d"], query["p1"], query["n"], query["active"]
        self._read, self._bad, self._measured = query["read"], query["bad"], query["measured"]
        self._moving = bool(pairs._moving_shapes)
        self._out_shape = (nr, 3 + nv)
        #: the jets and off rows that :meth:`steady` writes (the same arrays at every such call: the controller's
        #: per-step path, whose rows are views of the last step; :meth:`run` returns fresh arrays)
        self._out_steady, self._off_steady = np.empty(self._out_shape), np.empty(nr, np.bool_)
        self._clean_steady = np.zeros(nr, np.bool_)  # (its rows whose J block is all zeros: _rows_jets' clean)
        self._ok, self._kinds = self.stage["ok"], self.stage["kinds"]
        self._last_raw = (self._p1, self._d, self._n)  # (CollisionPairs._set_last: the same arrays at every call)
        self._features_read = (self._kinds, self._R, self._pos, self._read)  # (CollisionPairs._feature_stage)
        self._model_checked: Any = None  # the kinematics model whose nq was checked
        self._env_t: float | None = None  # the time of the translating shapes' motion in _env_u
        self._points: list | None = None  # (e, gid, shape, view) of the shapes _move writes compiled (None: not known)
        self._no_mon, self._no_off = np.zeros(0), np.zeros(0, np.bool_)
        #: the rows switched off at the last call with ``monitor`` given (:func:`_off_rows`; else None)
        self.off: np.ndarray | None = None
        self._pairs, self._m = pairs, pairs._model
        self._settings: tuple | None = None  # the settings of bind
        self._steady: tuple | None = None  # (argument table, point kinematics, model, point, order) or None
        self._monitor: np.ndarray | None = None
        self._use_pass()
        m = self._m
        if m._raw_res is not None:  # load the fused kernel now: its first use (once a query has checked the view, or
            none = np.zeros(k, np.bool_)  # none is queried) otherwise lands in a timed step (numba's cache load)
            P, keep = self._table(np.zeros((g, 12)), none, none, 0.0, np.inf, 0.0, False, False, False, self._no_mon)
            _query_jets(m._raw_res, self._zero_v, False, np.zeros(self._out_shape), self._no_off, self._no_off, P)

    def jets(self, pairs: Any, kin: Any, t: float, v: np.ndarray | None, within: float | None, cut: bool,
             use_residual: bool, monitor: np.ndarray | None = None) -> np.ndarray | None:
        """Jets (rows, 3 + nv) [d, ḋ, d̈₀, J] of all rows at the last ``kin.update`` and time t [s] (v None: first
        order), exactly ``row_jets(*pairs.terms_arrays(kin, t, v is not None, within, cut), v, use_residual)``
        with the same ``last_*`` state; None where the general path must run (see the module docstring).
        ``monitor`` (d_safe [m], sign, influence [m] or inf): also :attr:`off`, the rows the QP switches off
        (:func:`_off_rows`). :meth:`bind` (these settings), then :meth:`run`."""
        if pairs is not self._pairs:
            raise WbcvfiError("CoalStep.jets: the pairs of another CoalStep")
        self.bind(within, cut, use_residual, monitor)
        return self.run(kin, t, v)

    def bind(self, within: float | None, cut: bool, use_residual: bool, monitor: np.ndarray | None) -> None:
        """The settings of the next :meth:`run` s (those of :meth:`jets`; with the pairs' ``skipped_distance``,
        ``second_order``, ``contact_within`` and point kinematics, read here): the compiled calls' arguments are
        made again only when one of them differs from the last call's (``monitor``: the same array object; its
        entries are read at each run)."""
        p = self._pairs
        settings = (within, bool(cut), bool(use_residual), None if monitor is None else id(monitor),
                    p.skipped_distance, p.second_order, p.contact_within)
        if settings != self._settings:
            self._settings, self._monitor, self._args = settings, monitor, None

    def run(self, kin: Any, t: float, v: np.ndarray | None) -> np.ndarray | None:
        """:meth:`jets` with the settings of the last :meth:`bind`."""
        pairs, m = self._pairs, self._m
        q = kin.q
        second = v is not None
        vk = kin.v if second else None
        if q is None or (second and vk is None) or not pairs.compiled:
            return None
        if pairs.point_kinematics is not self._pk:  # (another pass given since: its arrays in the arguments)
            self._use_pass()
        if self._moving and not self._move(t):  # (the shapes' motion and placements, once per t)
            return None
        if kin.model is not self._model_checked:
            pairs._check(kin)  # (the model's nq, once per kinematics model)
            self._model_checked = kin.model
        if not m._raw_oMg_checked and not self._ready(kin, t):  # (the first call: the view checked)
            return None
        P, _, query_active, query_all, features, broad, contact_limit, queried, wanted, limit = self._args or self._arm()
        cs = self._cs
        key = (q.tobytes(), None if vk is None else vk.tobytes())  # (the shared pass's state: PointKinematics)
        forward = key != cs.key  # (no pass when the controller's RowProgram or another item ran it at this state)
        cs.key = None
        changed, n_on = _place_broad(forward, q, self._zero_v if vk is None else vk, math.nan, P)
        cs.key = key
        none_queried = n_on == 0 and query_active
        if query_all:
            if not m._all_active:
                m._activate(pairs._all_pairs)
        elif changed and not none_queried:
            m._activate(self._active)
        if not none_queried:  # (no pair queried: nothing to compute, nothing read)
            pin.computeDistances(m.gm, m.gd)
        vv = self._zero_v if v is None else v
        out = np.empty(self._out_shape)
        monitor = self._monitor
        off = self._no_off if monitor is None else np.empty(self.n_rows, np.bool_)
        if m._raw_res_checked or (none_queried and m._raw_res is not None):  # (no pair queried: nothing to check)
            status = _query_jets(m._raw_res, vv, second, out, off, self._no_off, P)  # (a fresh out)
            rows = self._read
            if status & 1:
                rows = self._failed(broad, rows)
        else:  # (until a query has checked the results view: the bindings)
            status, rows = self._bindings(queried, wanted, limit, broad)
        # (the steady path's conditions, met from here on: the broad phase's pairs queried, off rows, the results
        # view checked, this model and pass, this order; see steady)
        self._steady = (self._args, self._pk, kin.model, P[29] != 0, second) if (
            query_active and not query_all and monitor is not None and m._raw_res_checked
            and kin.model is self._model_checked and m._raw_oMg_checked) else None
        return self._finish(status, rows, out, off, vv, second, features, contact_limit, monitor)

    def steady(self, kin: Any, t: float, v: np.ndarray | None) -> np.ndarray | None:
        """:meth:`run` with its one-time checks behind it: the same calls in the same order and the same outcome,
        for a step like the last one that took every fast branch of :meth:`run` (the broad phase's pairs queried,
        off rows, the results view checked: ``_steady``, made again by each :meth:`run`) at the same order (v given
        or not, as then) with the same argument table, point kinematics and model, q (and at second order the
        kinematics' v) given, the pairs compiled; None (nothing done) otherwise: call :meth:`run`. The controller's
        per-step path (:meth:`CoalConstraint.rows_step <wbcvfi.engine.items.CoalConstraint.rows_step>`): about 2 µs
        a call less interpreted work than :meth:`run`."""
        s = self._steady
        second = v is not None
        if s is None or second is not s[4]:
            return None
        pairs, q = self._pairs, kin.q
        vk = kin.v if second else None
        if (self._args is not s[0] or q is None or (second and vk is None) or pairs.point_kinematics is not s[1]
                or kin.model is not s[2] or not pairs.compiled):
            return None
        point = s[3] and t == t  # (the §4.1 point placed in the compiled call, else by _move: the same values;
        # t NaN: by _move, where state(t) raises)
        if self._moving and not point and not self._move(t):  # (the shapes' motion and placements, once per t)
            return None
        return self.steady_at(q, vk, v, t, point, (q.tobytes(), vk.tobytes() if second else None))

    def steady_at(self, q: np.ndarray, vk: np.ndarray | None, v: np.ndarray | None, t: float, point: bool,
                  key: tuple) -> np.ndarray | None:
        """The work of :meth:`steady`, its checks passed (also the controller's steady step,
        :mod:`wbcvfi.engine.steady`, which makes them once for the whole step): q, vk the kinematics' q and v (None
        at first order), v the step's (None: first order), ``point`` whether the §4.1 point is placed in the call
        (t finite), ``key`` the (q bytes, v bytes) of that state (the shared pass runs unless its key equals it).
        None if the point's state at t is not finite (nothing done: call :meth:`run`)."""
        second = v is not None
        m, args = self._m, self._steady[0]
        cs, P = self._cs, args[0]
        forward = key != cs.key  # (the shared pass's state, as in run)
        last, cs.key = cs.key, None
        vv = v if second else self._zero_v
        changed, n_on = _place_broad(forward, q, vk if second else self._zero_v, float(t) if point else math.nan, P)
        if n_on < 0:  # (the point's state at t not finite: nothing done; run places it from state(t))
            cs.key = last
            return None
        cs.key = key
        if point:
            self._env_t = self._m._placed_t = t
        if n_on:  # (none queried: nothing computed, nothing read)
            if changed:
                m._activate(self._active)
            pin.computeDistances(m.gm, m.gd)
        out, off = self._out_steady, self._off_steady  # (overwritten: the last steady call's jets are the step's)
        status = _query_jets(m._raw_res, vv, second, out, off, self._clean_steady, P)
        rows = self._read
        if status & 1:
            rows = self._failed(True, rows)
        return self._finish(status, rows, out, off, vv, second, args[4], args[6], self._monitor)

    def _finish(self, status: int, rows: np.ndarray, out: np.ndarray, off: np.ndarray, vv: np.ndarray, second: bool,
                features: bool, contact_limit: float, monitor: np.ndarray | None) -> np.ndarray:
        """The end of a step (:meth:`run`, :meth:`steady`): after failed queries (``status`` & 1) the rows' jets
        and off rows (``rows``: those with derivatives after the failures' bounds or the bindings' read), then the
        pairs' ``last_*`` state (read lazily from this step's arrays) and :attr:`off`; returns the jets ``out``."""
        pairs = self._pairs
        if status & 1:
            cs = self._cs
            _rows_jets(self._I, self._F, self._B, self._dims, self._prm, self._SF, self._SI, self._SB, self._R,
                       self._pos, self._d, self._p1, self._n, rows, cs.axes, cs.T, cs.Tdot, cs.support, vv, second,
                       features, self._moving, self._settings[2], contact_limit, self._env_u, out, self._fs,
                       self._ks, self._clean_steady if out is self._out_steady else self._no_off)
            if monitor is not None:
                _off_rows(out, self._ok, monitor, off)
        elif pairs.last_failed:
            pairs.last_failed = []
        pairs.last_exact = None if status & 2 else self._measured.copy()
        pairs._last_raw = self._last_raw  # (CollisionPairs._set_last)
        pairs._active_raw = self._ok  # (CollisionPairs._set_last_active: copied when read)
        pairs._stage = self.stage
        if second and features:
            pairs._feature_stage = self._features_read if rows is self._read else (self._kinds, self._R, self._pos,
                                                                                   rows)
        self.off = None if monitor is None else off
        return out
