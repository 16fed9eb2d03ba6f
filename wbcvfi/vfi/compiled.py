"""Compiled (numba) distance and angle rows of a fixed scene: one kinematics pass, all rows, one call.

A :class:`RowProgram` is built once from the same objects as the numpy path
(:class:`~wbcvfi.vfi.DistancePair`, tilt cones, :class:`~wbcvfi.vfi.joint_limits.JointCone`) and then
evaluates, at each (q, q̇, t), every row's distance d, Jacobian J_d, rate ḋ = J_d q̇ + ζ and second
derivative at q̈ = 0, d̈₀ = J̇_d q̇ + ζ̇ (so that d̈ = J_d q̈ + d̈₀), by forward-mode differentiation on
*jets* (value, rate, second derivative, Jacobian) of the primitives that
:mod:`wbcvfi.kinematics.compiled` returns. The distance functions are the polynomial forms of the numpy
path (thesis §3.2, §4.2):

    point–point   ||p₁ − p₂||²            (squared, m²)
    point–line    ||p × l − m||²          (squared, m²; Plücker line l + ε m, m = p_l × l)
    point–plane   <p, n> − d_π            (signed, m; plane n + ε d_π)
    line angle    f = ||l_a − l_b||² = 2 − 2 cos φ   (4.26)–(4.30), dimensionless

and each row is ``offset + sign · f`` (sign −1 and offset f_safe give the cone margins f_safe − f).
The product rule on jets, (ab)˙ = ȧb + aḃ, (ab)¨₀ = ä₀b + 2ȧḃ + ab̈₀, ∂(ab)/∂q̇ = J_a b + a J_b,
carries every term; environment primitives enter with their time derivatives (giving ζ and ζ̇)
and a zero Jacobian.

With ``v = None`` (velocity control) the rate is the residual ζ alone. Robot primitives: points,
lines (through the site origin along an axis) and planes (normal along an axis); line–line pairs are
not compiled (use :func:`~wbcvfi.vfi.distance_terms`). Tests compare every row with the numpy path and
with central finite differences.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numba
import numpy as np

from wbcvfi.address_table import c_array
from wbcvfi.errors import ShapeError, WbcvfiError
from wbcvfi.kinematics import Kinematics
from wbcvfi.kinematics.compiled import CompiledSites
from wbcvfi.vfi.angle import cone_bound
from wbcvfi.vfi.compiled_world import (  # noqa: F401 (_fill_world re-exported: cdts_rows)
    _fill_world, _set_world, _world_slot, fill_sinusoid)
from wbcvfi.vfi.compiled_rows import (  # noqa: F401 (_rows, _ANGLE, _PPI re-exported: cdts_rows)
    _ANGLE, _COORD, _LINE, _PL, _PLANE, _PP, _PPI, _SITE, _WORLD, _rows, row_jets)
from wbcvfi.vfi.compiled_table import program_table, row_jets_table, row_scratch_size
from wbcvfi.vfi.distances import DistancePair, RobotPrimitive
from wbcvfi.vfi.obstacles import Obstacle, PrimitiveState, StaticObstacle
from wbcvfi.vfi.types import DistanceTerms

__all__ = ["RowProgram", "row_jets"]

_JIT = {"cache": True, "nogil": True}
_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


@numba.njit(**_JIT)
def world_point_jets(axes, T, Tdot, support, joints, points, out):  # noqa: ANN001, ANN201
    """Jets out (s, 3, 3 + n) of body-fixed points at world positions ``points`` (s, 3) [m] on ``joints`` (s,),
    after a forward pass (the point-site formulas of :mod:`wbcvfi.kinematics.compiled` with the point given in
    the world): dp/dq̇_k = ω_k × p + v_k, ṗ = ω × p + v, p̈|q̈=0 = ω̇ × p + ω × ṗ + v̇ with (ω, v) = T_j."""
    n = axes.shape[0]
    for s in range(points.shape[0]):
        j = joints[s]
        p0, p1, p2 = points[s, 0], points[s, 1], points[s, 2]
        J = out[s]
        J[:, :] = 0.0
        J[0, 0], J[1, 0], J[2, 0] = p0, p1, p2
        for k in range(n):
            if support[j, k]:
                a = axes[k]
                J[0, 3 + k] = a[1] * p2 - a[2] * p1 + a[3]
                J[1, 3 + k] = a[2] * p0 - a[0] * p2 + a[4]
                J[2, 3 + k] = a[0] * p1 - a[1] * p0 + a[5]
        w0, w1, w2 = T[j, 0], T[j, 1], T[j, 2]
        r0 = w1 * p2 - w2 * p1 + T[j, 3]
        r1 = w2 * p0 - w0 * p2 + T[j, 4]
        r2 = w0 * p1 - w1 * p0 + T[j, 5]
        J[0, 1], J[1, 1], J[2, 1] = r0, r1, r2
        a0, a1, a2 = Tdot[j, 0], Tdot[j, 1], Tdot[j, 2]
        J[0, 2] = a1 * p2 - a2 * p1 + w1 * r2 - w2 * r1 + Tdot[j, 3]
        J[1, 2] = a2 * p0 - a0 * p2 + w2 * r0 - w0 * r2 + Tdot[j, 4]
        J[2, 2] = a0 * p1 - a1 * p0 + w0 * r1 - w1 * r0 + Tdot[j, 5]


class PointKinematics:
    """Compiled jets of body-fixed points given in the world, with the bodies' angular velocities: the hook
    that gives :class:`~wbcvfi.vfi.geometry.CollisionPairs` its witness-point Jacobians and rates in compiled
    code (one forward pass per state, cached).

    :meth:`shared` gives one instance per model, whose pass (``_cs``: X, axes, T, Tdot) the model's
    :class:`RowProgram` s, coal rows and compiled contact items all read: whichever runs the pass at a state
    (q, v) records it in ``_cs.key`` and the others, at that state, run none (one pass per control step)."""

    _registry: dict[int, tuple[Any, PointKinematics]] = {}

    def __init__(self, model: Any) -> None:
        self.model, self.n = model, model.nv
        self._cs = CompiledSites(model, [], [])

    @classmethod
    def shared(cls, model: Any) -> PointKinematics:
        """The instance of ``model`` (one per Pinocchio model object; the last few models kept)."""
        hit = cls._registry.get(id(model))
        if hit is not None and hit[0] is model:
            return hit[1]
        if len(cls._registry) >= 8:
            cls._registry.pop(next(iter(cls._registry)))
        pk = cls(model)
        cls._registry[id(model)] = (model, pk)
        return pk

    @property
    def _key(self) -> tuple | None:
        """The state (q bytes, v bytes or None) of the pass now in ``_cs`` (None: unknown)."""
        return self._cs.key

    def forward(self, q: np.ndarray, v: np.ndarray | None) -> CompiledSites:
        """The compiled forward pass at (q, v) (cached: repeated calls at the same state are free); its arrays
        ``axes, T, Tdot, support`` feed :func:`world_point_jets`."""
        key = (q.tobytes(), None if v is None else v.tobytes())
        cs = self._cs
        if key != cs.key:
            cs.forward(q, v)
            cs.key = key
        return cs

    def __call__(self, q: np.ndarray, v: np.ndarray | None, points: np.ndarray,
                 joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(jets (s, 3, 3 + n), ω (s, 3)) of the points (s, 3) on ``joints`` (s,) at (q, v) (v None: at rest)."""
        cs = self.forward(q, v)
        pts = np.ascontiguousarray(points, dtype=float).reshape(-1, 3)
        jnt = np.ascontiguousarray(joints, dtype=np.int64).reshape(-1)
        out = np.empty((pts.shape[0], 3, 3 + self.n))
        world_point_jets(cs.axes, cs.T, cs.Tdot, cs.support, jnt, pts, out)
        return out, cs.T[jnt, :3].copy()


# ------------------------------------------------------------------------------------------ the program
def _fill_params(w: Any) -> np.ndarray | None:
    """The parameters of a world slot's obstacle for :func:`~wbcvfi.vfi.compiled_world.fill_sinusoid` (the §4.1
    point: ``SinusoidalLinearObstacle.fill_params``), or None (its ``state(t)`` and ``_set_world`` at each call)."""
    fill = getattr(w, "fill_params", None)
    return None if fill is None else fill()


class RowProgram:
    """Distance, tilt-cone and joint-cone rows of one scene, evaluated by one compiled call.

    Add rows in the order they should appear (:meth:`add_pairs`, :meth:`add_tilt_cone`,
    :meth:`add_joint_cones`), then call :meth:`jets` / :meth:`terms` at each step. ``kin`` supplies the
    model and resolves frame names into sites; its own ``update`` is not used. The forward pass runs in the
    arrays of the model's shared :class:`PointKinematics` (:meth:`PointKinematics.shared`), its state recorded
    there: the coal rows and contact items at the same (q, v) read it and run no pass of their own.
    """

    def __init__(self, kin: Kinematics) -> None:
        self.kin, self.model, self.n = kin, kin.model, kin.nv
        self._sites: list[Any] = []
        self._site_kind: list[str] = []
        self._site_axis: list[Any] = []
        self._site_index: dict[tuple, int] = {}
        self._ops: list[tuple[int, int, int]] = []
        self._op_index: dict[tuple, int] = {}
        self._world: list[Any] = []  # Obstacle / PrimitiveState per world slot
        self._world_static: list[bool] = []  # slot frozen at its current pose (use_residual=False)
        self._rows: list[tuple[int, int, int, float, float]] = []
        self._nores: list[tuple[int, int]] = []  # (row, 0/1: its operand a/b is the world's) with β_res = 0 (4.6)
        self.names: list[str] = []
        self._compiled: tuple | None = None
        self._closest: list[tuple[int, int]] = []  # row ranges whose least-d row each call copies (add_closest)
        self.closest_rows = np.zeros((0, 3 + self.n))  # those rows (G, 3 + n) at the last call (set by _compile)
        self._pass: CompiledSites | None = None  # the shared forward pass (set by _compile)
        self._state: tuple | None = None  # (q bytes, v bytes or None) of the last jets call

    # -------------------------------------------------------------------------- building
    def _site(self, frame: Any, offset: Any, kind: str, axis: str | None) -> int:
        site = self.kin.site(frame, offset)
        key = (site.joint, site.placement.tobytes(), kind, axis)
        if key not in self._site_index:
            self._site_index[key] = len(self._sites)
            self._sites.append(site)
            self._site_kind.append(kind)
            self._site_axis.append(None if axis is None else _AXES[axis])
        return self._site_index[key]

    def _operand(self, src: int, a: int, b: int = -1) -> int:
        key = (src, a, b)
        if key not in self._op_index:
            self._op_index[key] = len(self._ops)
            self._ops.append(key)
        return self._op_index[key]

    def _robot(self, prim: RobotPrimitive) -> int:
        p = self._site(prim.frame, prim.offset, "point", None)
        if prim.kind == "point":
            return self._operand(_SITE, p)
        d = self._site(prim.frame, prim.offset, "direction", prim.axis)
        return self._operand(_LINE if prim.kind == "line" else _PLANE, p, d)

    def _world_operand(self, other: Obstacle | PrimitiveState, static: bool = False) -> int:
        """A world slot; ``static`` freezes it at its current pose (rates 0: the residuals ζ, ζ̇ vanish)."""
        for i, (w, st) in enumerate(zip(self._world, self._world_static)):
            if w is other and st == static:
                return self._operand(_WORLD, i)
        self._world.append(other)
        self._world_static.append(bool(static))
        return self._operand(_WORLD, len(self._world) - 1)

    def _add(self, kind: int, a: int, b: int, sign: float, offset: float, name: str) -> None:
        if name in self.names:
            raise ShapeError(f"RowProgram: row name {name!r} is used twice (rows need unique names)")
        self._rows.append((kind, a, b, float(sign), float(offset)))
        self.names.append(name)
        self._compiled = None

    def add_pairs(self, pairs: Sequence[DistancePair], *, use_residual: bool = True,
                  without_residual: bool = False) -> RowProgram:
        """Distance rows of ``pairs`` (point–point, point–line, point–plane, either order).

        ``use_residual=False`` evaluates the environment side as if it stood still at its current pose:
        ζ = ζ̇ = 0 and J̇ without the obstacle's velocity. ``without_residual=True`` gives the rows with β_res = 0
        of (4.6) ("obstacle assumed static", §4.1 case II) as the thesis forms them: ḋ = J q̇ and d̈₀ = J̇ q̇ with
        the total J̇ (the obstacle's velocity kept in J̇; only ζ, ζ̇ dropped;
        :func:`~wbcvfi.vfi.compiled_rows._without_residual`, in the same call)."""
        kinds = {("point", "point"): _PP, ("point", "line"): _PL, ("point", "plane"): _PPI}
        for pair in pairs:
            kr, kw = pair.kinds
            swap = (kw, kr) in kinds and (kr, kw) not in kinds
            if (kr, kw) not in kinds and not swap:
                raise WbcvfiError(f"pair {pair.name!r}: {kr}-{kw} distances are not compiled; valid choices: "
                                  "point-point, point-line, line-point, point-plane, plane-point "
                                  "(use wbcvfi.vfi.distance_terms for the others)")
            a = self._robot(pair.robot)
            world = not isinstance(pair.other, RobotPrimitive)
            b = self._world_operand(pair.other, static=not use_residual) if world else self._robot(pair.other)
            self._add(kinds[(kw, kr) if swap else (kr, kw)], b if swap else a, a if swap else b, 1.0, 0.0, pair.name)
            if without_residual and world:  # (a robot–robot row has no residual: ζ = ζ̇ = 0)
                self._nores.append((self.k - 1, 0 if swap else 1))
        return self

    def add_point_coordinates(self, frame: Any, offset: Any = None, *, name: str = "position") -> RowProgram:
        """Three rows: the world coordinates x, y, z [m] of a point on ``frame`` (a position task's error
        e = p − p_target takes them with the target as the task target)."""
        a = self._operand(_SITE, self._site(frame, offset, "point", None))
        for c, axis in enumerate("xyz"):
            self._add(_COORD, a, c, 1.0, 0.0, f"{name}_{axis}")
        return self

    def add_tilt_cone(self, frame: Any, *, phi_safe: float, axis: str = "z", reference: Any = (0.0, 0.0, 1.0),
                      name: str | None = None) -> RowProgram:
        """Margin f_safe − ||l − l_ref||² of a cone φ ≤ φ_safe [rad] about a fixed world direction (§4.2)."""
        ref = np.asarray(reference, dtype=float)
        if ref.shape != (3,) or abs(np.linalg.norm(ref) - 1.0) > 1e-9:
            raise ShapeError(f"tilt cone reference must be a unit 3-vector, got {reference}")
        a = self._operand(_SITE, self._site(frame, None, "direction", axis))
        b = self._world_operand(PrimitiveState("point", np.r_[0.0, ref]))  # a fixed vector: same layout
        self._add(_ANGLE, a, b, -1.0, float(cone_bound(phi_safe)),
                  name or f"tilt_cone_{self.kin.site(frame).name}")
        return self

    def add_joint_cones(self, cones: Sequence[Any]) -> RowProgram:
        """Joint-limit cone margins (Fig. 4.6) of :func:`~wbcvfi.vfi.joint_limits.joint_cone_sites` cones."""
        for c in cones:
            a = self._operand(_SITE, self._site(c.child, None, "direction", "z"))
            b = self._operand(_SITE, self._site(c.reference, None, "direction", "z"))
            self._add(_ANGLE, a, b, -1.0, float(cone_bound(c.phi_safe)), f"joint_limit_{c.joint}")
        return self

    def add_closest(self, start: int, stop: int) -> int:
        """Have every :meth:`jets` call also copy the row of least d among the rows ``start:stop`` (the first one,
        or the first NaN, as ``argmin``) into ``closest_rows[g]`` (the closest robot point, §4.3); returns g."""
        if not 0 <= start < stop <= self.k:
            raise ShapeError(f"RowProgram.add_closest: rows {start}:{stop} outside the program's {self.k} rows")
        self._closest.append((int(start), int(stop)))
        self._compiled = None
        return len(self._closest) - 1

    # -------------------------------------------------------------------------- evaluation
    @property
    def k(self) -> int:
        return len(self._rows)

    def _compile(self) -> tuple:
        if not self._rows:
            raise ShapeError("RowProgram has no rows: add pairs, tilt cones or joint cones first")
        cs = CompiledSites(self.model, self._sites, self._site_kind, self._site_axis)
        fp = self._pass = PointKinematics.shared(self.model)._cs  # (the joint tables and pass of the model)
        kin_tables = (*fp.kin_tables, fp.support)
        site_tables = (cs.site_joint, cs.site_placement, cs.site_kind, cs.site_axis)
        ops = np.array(self._ops, dtype=np.int64).reshape(-1, 3)
        op_tables = (ops[:, 0].copy(), ops[:, 1].copy(), ops[:, 2].copy())
        rows = self._rows
        row_tables = (np.array([r[0] for r in rows], np.int64), np.array([r[1] for r in rows], np.int64),
                      np.array([r[2] for r in rows], np.int64), np.array([r[3] for r in rows]),
                      np.array([r[4] for r in rows]))
        W = 3 + self.n
        scratch = (fp.X, fp.axes, fp.T, fp.Tdot, cs.jets, np.zeros((len(self._ops), 2, 3, W)))
        world = np.zeros((max(len(self._world), 1), 2, 3, 3))
        static = [isinstance(w, (PrimitiveState, StaticObstacle)) for w in self._world]  # (never moves)
        for i, w in enumerate(self._world):
            if static[i]:
                world[i] = _world_slot(w if isinstance(w, PrimitiveState) else w.state(0.0))
        moving = [i for i, s in enumerate(static) if not s]
        full = np.zeros((len(rows) + len(self._closest), W))
        out, self.closest_rows = full[:len(rows)], full[len(rows):]
        closest = np.array(self._closest, dtype=np.int64).reshape(-1, 2).T.copy()
        nores = np.array(self._nores, dtype=np.int64).reshape(-1, 2).T.copy()
        self._compiled = (kin_tables, site_tables, world, op_tables, row_tables, scratch, moving, out)
        self._zero_v = np.zeros(self.n)
        packed = (np.ascontiguousarray(np.vstack(kin_tables[:5]), dtype=np.int64), kin_tables[5], kin_tables[6],
                  kin_tables[7], np.ascontiguousarray(np.vstack([cs.site_joint, cs.site_kind]), dtype=np.int64),
                  cs.site_placement, cs.site_axis, world, np.ascontiguousarray(np.vstack(op_tables), dtype=np.int64),
                  np.ascontiguousarray(np.vstack(row_tables[:3]), dtype=np.int64),
                  np.ascontiguousarray(np.vstack(row_tables[3:])), nores, *scratch, closest, full,
                  np.full(row_scratch_size(self.n), np.nan))
        self._flat = packed  # (_row_jets_flat's arguments after (q, v) but check, its scratch; kept alive with their
        # table)
        # (slot, obstacle, frozen, the §4.1 point's parameters for fill_sinusoid or None: its state(t) each call)
        self._moving = [(world[i], w, self._world_static[i], _fill_params(w)) for i, w in
                        ((i, self._world[i]) for i in moving)]
        # the moving slots filled inside the call when all of them are §4.1 points (else from Python, each call)
        self._points_in_call = bool(self._moving) and all(par is not None for *_, par in self._moving)
        points = [(i, frozen, par) for i, (_, _, frozen, par) in zip(moving, self._moving)]
        self._points = [par for *_, par in points]  # (their parameters: addresses in the table, kept alive here)
        self._table = program_table(packed, points if self._points_in_call else ())
        self._call = row_jets_table
        return self._compiled

    def jets(self, q: np.ndarray, v: np.ndarray | None = None, t: float = 0.0) -> np.ndarray:
        """Row jets (k, 3 + n) at (q, v, t): [d, ḋ, d̈₀, J_d]; ``v = None`` gives ḋ = ζ (the array is reused).
        q (nq,) and v (nv,): float arrays (any layout: copied to C-contiguous float64 where they are not; a wrong
        shape raises ShapeError)."""
        q, v = self._inputs(q, v)
        return self._jets(q, v, t, False)

    def checked_jets(self, q: np.ndarray, v: np.ndarray | None = None, t: float = 0.0) -> np.ndarray | None:
        """:meth:`jets`, or None if qᵀq + vᵀv is not finite (q or v not finite, or their squares' sum overflows):
        then nothing is computed and the rows, the shared pass and its state are left as they were (the
        controller's finiteness test of (q, v), in the same call)."""
        q, v = self._inputs(q, v)
        return self._jets(q, v, t, True)

    def _inputs(self, q: Any, v: Any) -> tuple[np.ndarray, np.ndarray | None]:
        """(q, v) as C-contiguous writeable float64 arrays of shapes (nq,), (nv,) — the compiled kernel's
        specialisation: another dtype or layout would compile one of its own at the call, and a shorter q would be
        read past its end — or a ShapeError. (The controller checks them itself and calls :meth:`_jets`.)"""
        q = c_array(q)
        if q.shape != (self.model.nq,):
            raise ShapeError(f"q must have shape ({self.model.nq},), got {q.shape}")
        if v is not None:
            v = c_array(v)
            if v.shape != (self.n,):
                raise ShapeError(f"v must have shape ({self.n},), got {v.shape}")
        return q, v

    def _jets(self, q: np.ndarray, v: np.ndarray | None, t: float, check: bool) -> np.ndarray | None:
        c = self._compiled or self._compile()
        inside = self._points_in_call and t == t  # (the §4.1 points filled in the call at t, as fill_sinusoid
        # fills them; t NaN: from Python, where state(t) raises)
        if not inside:
            self._fill_moving(t)
        fp = self._pass
        key, fp.key = fp.key, None  # (the shared pass is rewritten: its state is known again once the call is done)
        vv = self._zero_v if v is None else v
        done = self._call(q, vv, float(t) if inside else math.nan, self._table, check)
        if done < 0:  # (a point's state at t not finite: the slots from state(t), then the rows)
            self._fill_moving(t)
            done = self._call(q, vv, math.nan, self._table, check)
        if not done:
            fp.key = key  # (nothing written)
            return None
        fp.key = self._state = (q.tobytes(), None if v is None else v.tobytes())  # (the pass now there)
        return c[7]

    def _fill_moving(self, t: float) -> None:
        """The moving world slots at t [s] from Python: the §4.1 points by fill_sinusoid, the others (and a point
        whose state at t is not finite) from ``state(t)``."""
        for slot, w, frozen, par in self._moving:
            if par is None or not fill_sinusoid(slot, float(t), par, frozen):  # (t or its state not finite: state(t))
                _set_world(slot, w.state(t), frozen)

    def point_jets(self, points: np.ndarray, joints: np.ndarray) -> np.ndarray:
        """Jets (s, 3, 3 + n) of body-fixed points at world ``points`` (s, 3) [m] on ``joints`` (s,) at the state
        of the last :meth:`jets` call (value, rate, second derivative at q̈ = 0, Jacobian); e.g. coal's witness
        points. Joint 0 (the world) gives constant points."""
        c = self._compiled or self._compile()
        kin_tables, scratch = c[0], c[5]
        X, axes, T, Tdot = scratch[0], scratch[1], scratch[2], scratch[3]
        support = kin_tables[-1]
        if self._state is not None and self._pass.key != self._state:  # (another user's pass since: back to ours)
            qb, vb = self._state
            self._pass.forward(np.frombuffer(qb), None if vb is None else np.frombuffer(vb))
            self._pass.key = self._state
        pts = np.ascontiguousarray(points, dtype=float).reshape(-1, 3)
        jnt = np.ascontiguousarray(joints, dtype=np.int64).reshape(-1)
        out = np.empty((pts.shape[0], 3, 3 + self.n))
        world_point_jets(axes, T, Tdot, support, jnt, pts, out)
        return out

    def terms(self, q: np.ndarray, v: np.ndarray | None = None, t: float = 0.0) -> DistanceTerms:
        """The rows as :class:`~wbcvfi.vfi.DistanceTerms` (with J̇ q̇ and ζ̇ as one sum in ``Jdot_qdot``
        and ``zeta_dot = 0`` when ``v`` is given: only their sum enters the rows and tasks)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,) or not np.all(np.isfinite(q)):
            raise ShapeError(f"q must be a finite array of shape ({self.model.nq},), got {q.shape}")
        if v is not None:
            v = np.asarray(v, dtype=float)
            if v.shape != (self.n,) or not np.all(np.isfinite(v)):
                raise ShapeError(f"v must be a finite array of shape ({self.n},), got {v.shape}")
        S = self.jets(q, v, t).copy()
        J = S[:, 3:]
        if v is None:
            return DistanceTerms(S[:, 0], J, S[:, 1], names=list(self.names))
        return DistanceTerms(S[:, 0], J, S[:, 1] - J @ v, S[:, 2], np.zeros(self.k), list(self.names))
