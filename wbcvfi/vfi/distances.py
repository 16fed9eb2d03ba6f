"""Distance functions between a robot primitive and another primitive, with Jacobians, residuals
and second-order terms (thesis §3.2 Table 3.1, (3.8)-(3.9), (4.4)-(4.5), (4.20)-(4.23)).

For a distance d(r(q), w(t)) between a robot primitive r (Jacobian J_r: vec(ṙ) = J_r q̇) and a
primitive w moving with ẇ, ẅ:

    ḋ = J q̇ + ζ,          d̈ = J q̈ + J̇ q̇ + ζ̇,

J̇ and ζ̇ being the total time derivatives of J and ζ (the split used in (4.5)-(4.6)).

Distances (units: m for signed distances, m² for squared ones):

- point–point   D = ||p − p_s||²                                   (4.20), J and ζ as in (4.21)
- point–line    D = ||p × l − m||²              (DQ Robotics; line l + ε m, ||l|| = 1)
- line–line     D = (<l1, m2> + <m1, l2>)² / ||l1 × l2||² (skew lines: the dual part of the DQ dot
                product over the norm of the primary part of the DQ cross product), and for (nearly)
                parallel lines, ||l1 × l2|| <= ``parallel_tol``, D = ||l1 × m2 + m1 × l2||² (the dual part
                of the DQ cross product, exact for parallel lines). The true line–line distance is
                discontinuous at parallel directions; the switch is a choice (DQ Robotics switches at
                exactly parallel), and the default tolerance 1e-6 (on sin φ) keeps the skew formula,
                which is exact, wherever it is numerically meaningful.
- point–plane   d = <p, n> − d_π (signed, positive on the side the normal points to) (3.8)-(3.9)
- line–point, plane–point: the same functions with the robot holding the line / plane.

Each pair has DQ-Robotics-style named functions (``r`` robot primitive, ``w`` the other, both in DQ
form: points (..., 4), lines/planes (..., 8); ``J_r`` (..., 4|8, n); all batched over leading axes):

    <pair>(r, w)                                      value (...)
    <pair>_jacobian(J_r, r, w)                        J (..., n)
    <pair>_residual(r, w, w_dot)                      ζ (...)
    <pair>_jacobian_derivative(J_r, J_r_dot, r, w, w_dot, q_dot)   J̇ (..., n)
    <pair>_residual_derivative(J_r, r, w, w_dot, w_ddot, q_dot)    ζ̇ (...)
    <pair>_terms(r, J_r, w, w_dot=None, w_ddot=None, *, J_r_dot=None, q_dot=None, names=None) -> DistanceTerms

with <pair> one of ``point_to_point_squared_distance``, ``point_to_line_squared_distance``,
``line_to_point_squared_distance``, ``line_to_line_squared_distance``, ``point_to_plane_distance``,
``plane_to_point_distance``. All terms are computed by forward-mode propagation
(:class:`wbcvfi.vfi.types.Jet`) of the formulas above, so J̇ and ζ̇ are exact product-rule derivatives.

:func:`distance_terms` evaluates many pairs for a :class:`wbcvfi.kinematics.Kinematics` in one pass.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from wbcvfi.dq.algebra import check_unit, translation
from wbcvfi.dq.primitives import line_from_pose, plane_from_pose
from wbcvfi.errors import ShapeError, UnknownNameError
from wbcvfi.kinematics.jacobians import (
    line_jacobian, line_jacobian_derivative, plane_jacobian, plane_jacobian_derivative,
    translation_jacobian, translation_jacobian_derivative,
)
from wbcvfi.vfi.obstacles import KINDS, Obstacle, PrimitiveState
from wbcvfi.vfi.types import DistanceTerms, Jet

UNIT_TOL = 1e-6
"""Lines and planes given to the named distance functions must be unit DQs within this (NotUnitError)."""

DEFAULT_PARALLEL_TOL = 1e-6
"""Lines with ||l1 × l2|| (= sin of their angle) at or below this are treated as parallel."""


# ------------------------------------------------------------------------------------ core (on jets)
def _point_point(P: Jet, S: Jet) -> Jet:
    e = P - S
    return e.inner(e)


def _point_line(P: Jet, L: Jet) -> Jet:
    e = P.cross(L.part(0, 4)) - L.part(4, 8)
    return e.inner(e)


def _line_line(L1: Jet, L2: Jet, parallel_tol: float = DEFAULT_PARALLEL_TOL) -> Jet:
    l1, m1, l2, m2 = L1.part(0, 4), L1.part(4, 8), L2.part(0, 4), L2.part(4, 8)
    c = l1.cross(l2)
    c2 = c.inner(c)
    skew = c2.val[..., 0] > parallel_tol**2
    s = l1.inner(m2) + m1.inner(l2)
    safe_c2 = c2.where(skew, Jet.time(np.ones(c2.val.shape)))  # 1 where parallel: no division by ~0
    skew_d = (s * s) * safe_c2.reciprocal()
    e = l1.cross(m2) + m1.cross(l2)
    return skew_d.where(skew, e.inner(e))


def _point_plane(P: Jet, Pi: Jet) -> Jet:
    return P.inner(Pi.part(0, 4)) - Pi.part(4, 5)


# (robot kind, other kind) -> (core, swap): core(a, b) takes (point, line)/(point, plane) in that order
_PAIRS: dict[tuple[str, str], tuple[Callable[..., Jet], bool]] = {
    ("point", "point"): (_point_point, False),
    ("point", "line"): (_point_line, False),
    ("line", "point"): (_point_line, True),
    ("line", "line"): (_line_line, False),
    ("point", "plane"): (_point_plane, False),
    ("plane", "point"): (_point_plane, True),
}
SUPPORTED_PAIRS = tuple(f"{a}-{b}" for a, b in _PAIRS)
"""Robot-primitive/other-primitive kinds with a distance function."""


def _pair(kr: str, kw: str) -> tuple[Callable[..., Jet], bool]:
    try:
        return _PAIRS[(kr, kw)]
    except KeyError:
        raise UnknownNameError("primitive pair", f"{kr}-{kw}", SUPPORTED_PAIRS) from None


def _evaluate(kr: str, kw: str, R: Jet, W: Jet, **opts: Any) -> Jet:
    core, swap = _pair(kr, kw)
    return core(W, R, **opts) if swap else core(R, W, **opts)


# ------------------------------------------------------------------------------ named functions
def _arr(name: str, a: Any, m: int, *, matrix: bool = False) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    ok = a.ndim >= (2 if matrix else 1) and a.shape[-2 if matrix else -1] == m
    if not ok:
        raise ShapeError(f"{name} must have shape (..., {m}{', n' if matrix else ''}), got {a.shape}")
    return a


def _leaves(kr: str, kw: str, r: Any, w: Any, J_r: Any = None, w_dot: Any = None, w_ddot: Any = None,
            J_r_dot: Any = None, q_dot: Any = None) -> tuple[Jet, Jet]:
    mr, mw = KINDS[kr], KINDS[kw]
    r = _arr("robot primitive", r, mr)
    w = _arr("other primitive", w, mw)
    if J_r is None:
        J_r = np.zeros(r.shape + (1,))
    J_r = _arr("robot primitive Jacobian", J_r, mr, matrix=True)
    n = J_r.shape[-1]
    if q_dot is not None:
        q_dot = np.asarray(q_dot, dtype=float)
        if q_dot.shape[-1:] != (n,):
            raise ShapeError(f"q_dot must have shape (..., {n}), got {q_dot.shape}")
        J_r_dot = np.zeros(J_r.shape) if J_r_dot is None else _arr("robot primitive Jacobian derivative", J_r_dot, mr, matrix=True)
    for kind, name, a in ((kr, "r", r), (kw, "w", w)):
        if kind in ("line", "plane"):  # the formulas need ||l|| = 1 (and the Plücker <l, m> = 0) / ||n|| = 1
            check_unit(a, f"{name} ({'robot' if name == 'r' else 'other'} {kind}, "
                       f"{'l + eps m' if kind == 'line' else 'n + eps d'})", tol=UNIT_TOL)
    R = Jet.robot(r, J_r, J_dot=J_r_dot, q_dot=q_dot)
    W = Jet.time(w, None if w_dot is None else _arr("w_dot", w_dot, mw), None if w_ddot is None else _arr("w_ddot", w_ddot, mw))
    return R, W


def _family(kr: str, kw: str, name: str, doc: str) -> tuple[Callable[..., Any], ...]:
    """The six named functions of one primitive pair (see the module docstring)."""

    def value(r: Any, w: Any, **opts: Any) -> np.ndarray:
        return _evaluate(kr, kw, *_leaves(kr, kw, r, w), **opts).val[..., 0]

    def jacobian(J_r: Any, r: Any, w: Any, **opts: Any) -> np.ndarray:
        return _evaluate(kr, kw, *_leaves(kr, kw, r, w, J_r), **opts).jacobian()[..., 0, :]

    def residual(r: Any, w: Any, w_dot: Any, **opts: Any) -> np.ndarray:
        return _evaluate(kr, kw, *_leaves(kr, kw, r, w, None, w_dot), **opts).z[..., 0]

    def jacobian_derivative(J_r: Any, J_r_dot: Any, r: Any, w: Any, w_dot: Any, q_dot: Any, **opts: Any) -> np.ndarray:
        jet = _evaluate(kr, kw, *_leaves(kr, kw, r, w, J_r, w_dot, None, J_r_dot, q_dot), **opts)
        return jet.jacobian_derivative()[..., 0, :]

    def residual_derivative(J_r: Any, r: Any, w: Any, w_dot: Any, w_ddot: Any, q_dot: Any, **opts: Any) -> np.ndarray:
        return _evaluate(kr, kw, *_leaves(kr, kw, r, w, J_r, w_dot, w_ddot, None, q_dot), **opts).zd[..., 0]

    def terms(r: Any, J_r: Any, w: Any, w_dot: Any = None, w_ddot: Any = None, *, J_r_dot: Any = None,
              q_dot: Any = None, names: Sequence[str] | None = None, **opts: Any) -> DistanceTerms:
        R, W = _leaves(kr, kw, r, w, J_r, w_dot, w_ddot, J_r_dot if q_dot is not None else None, q_dot)
        return _evaluate(kr, kw, R, W, **opts).terms(names, q_dot)

    parts = {"": (value, "value (...)"), "_jacobian": (jacobian, "Jacobian J (..., n)"),
             "_residual": (residual, "residual ζ (...) of ḋ = J q̇ + ζ"),
             "_jacobian_derivative": (jacobian_derivative, "time derivative J̇ (..., n) of the Jacobian"),
             "_residual_derivative": (residual_derivative, "time derivative ζ̇ (...) of the residual"),
             "_terms": (terms, "all terms at once as DistanceTerms (leading axes flattened to rows)")}
    out = []
    for suffix, (f, what) in parts.items():
        f.__name__ = f.__qualname__ = name + suffix
        f.__doc__ = f"{doc}: {what}."
        out.append(f)
    return tuple(out)


_LL = "Line–line squared distance [m²] (keyword ``parallel_tol``, default 1e-6)"
(point_to_point_squared_distance, point_to_point_squared_distance_jacobian,
 point_to_point_squared_distance_residual, point_to_point_squared_distance_jacobian_derivative,
 point_to_point_squared_distance_residual_derivative, point_to_point_squared_distance_terms) = _family(
    "point", "point", "point_to_point_squared_distance", "Point–point squared distance ||p − p_s||² [m²] (4.20)-(4.21)")
(point_to_line_squared_distance, point_to_line_squared_distance_jacobian,
 point_to_line_squared_distance_residual, point_to_line_squared_distance_jacobian_derivative,
 point_to_line_squared_distance_residual_derivative, point_to_line_squared_distance_terms) = _family(
    "point", "line", "point_to_line_squared_distance", "Robot point to line squared distance ||p × l − m||² [m²]")
(line_to_point_squared_distance, line_to_point_squared_distance_jacobian,
 line_to_point_squared_distance_residual, line_to_point_squared_distance_jacobian_derivative,
 line_to_point_squared_distance_residual_derivative, line_to_point_squared_distance_terms) = _family(
    "line", "point", "line_to_point_squared_distance", "Robot line to point squared distance ||p × l − m||² [m²]")
(line_to_line_squared_distance, line_to_line_squared_distance_jacobian,
 line_to_line_squared_distance_residual, line_to_line_squared_distance_jacobian_derivative,
 line_to_line_squared_distance_residual_derivative, line_to_line_squared_distance_terms) = _family(
    "line", "line", "line_to_line_squared_distance", _LL)
(point_to_plane_distance, point_to_plane_distance_jacobian,
 point_to_plane_distance_residual, point_to_plane_distance_jacobian_derivative,
 point_to_plane_distance_residual_derivative, point_to_plane_distance_terms) = _family(
    "point", "plane", "point_to_plane_distance", "Robot point to plane signed distance <p, n> − d_π [m] (3.8)-(3.9)")
(plane_to_point_distance, plane_to_point_distance_jacobian,
 plane_to_point_distance_residual, plane_to_point_distance_jacobian_derivative,
 plane_to_point_distance_residual_derivative, plane_to_point_distance_terms) = _family(
    "plane", "point", "plane_to_point_distance", "Robot plane to point signed distance <p_s, n> − d_π [m]")


# ------------------------------------------------------------------------- kinematics-level helper
@dataclass(frozen=True)
class RobotPrimitive:
    """A primitive rigidly attached to a robot frame.

    ``kind``: "point" (the site origin), "line" (through the site origin along ``axis``) or "plane"
    (through the site origin, normal ``axis``); ``frame``: frame name/id or a kinematics ``Site``;
    ``offset``: translation (3,) [m], unit DQ (8,) or ``pinocchio.SE3`` in that frame.
    """

    kind: str
    frame: Any
    offset: Any = None
    axis: str = "z"

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise UnknownNameError("primitive kind", self.kind, KINDS)
        if self.axis not in ("x", "y", "z"):
            raise UnknownNameError("axis", self.axis, ("x", "y", "z"))

    def key(self) -> tuple:
        """Hashable identity (for sharing one kinematics evaluation between pairs)."""
        off = None if self.offset is None else np.asarray(getattr(self.offset, "homogeneous", self.offset)).tobytes()
        return (self.kind, self.frame, off, self.axis)


Other = RobotPrimitive | Obstacle | PrimitiveState


@dataclass(frozen=True)
class DistancePair:
    """One distance row: ``robot`` primitive against ``other`` (an obstacle, a state snapshot, or another
    robot primitive for self-collision, whose motion then enters J instead of ζ)."""

    name: str
    robot: RobotPrimitive
    other: Other

    @property
    def kinds(self) -> tuple[str, str]:
        return self.robot.kind, self.other.kind


_PRIM = {"point": (lambda x, a: translation(x), lambda x, J, a: translation_jacobian(x, J),
                   lambda x, J, xd, Jd, a: translation_jacobian_derivative(x, J, xd, Jd)),
         "line": (line_from_pose, line_jacobian, line_jacobian_derivative),
         "plane": (plane_from_pose, plane_jacobian, plane_jacobian_derivative)}


def _concat(jets: list[Jet], n: int) -> Jet:
    """Concatenate jets along the first axis (time-only jets are zero-padded to n Jacobian columns)."""
    so = all(j.second_order for j in jets)
    jets = [(j.padded(n) if so else j.padded(n).first()) for j in jets]
    return Jet(np.concatenate([j.S for j in jets], axis=0), n, so)


# ----------------------------------------------------------------------------------- cached plans
# distance_terms is called once per control step with the same pairs: everything that depends only on the
# pairs (primitive grouping, sites, gather indices, row order, names) is prepared once per (kinematics,
# pairs list) and kept in a small cache (keyed by the ids of the pairs, which the plan keeps alive).
@dataclass
class _KindTable:
    kind: str
    groups: list  # [(axis, sites, positions in the kind table)] (points and lines: one call per axis)
    prims: list  # the RobotPrimitive of each position (planes: for the pose-based path)
    perm: np.ndarray | None  # order of the concatenated axis groups -> table positions (None: identity)
    keys: dict  # primitive key -> position


@dataclass
class _Group:
    kinds: tuple[str, str]
    env: list  # obstacles of the environment pairs of this group (in order)
    env_names: list
    R_idx: np.ndarray  # positions of the robot primitives in the table of kr (order: env pairs, robot pairs)
    W_idx: np.ndarray | None  # positions of the other robot primitives in the table of kw (robot pairs)
    rows: list  # output rows of the group, in the group's order
    last_states: tuple = ()  # environment states of the cached environment jet
    env_jet: Any = None


@dataclass
class _Plan:
    pairs: tuple
    names: list
    tables: dict
    groups: list
    perm: np.ndarray | None  # concatenated group rows -> output rows (None: identity)


_PLANS: "weakref.WeakKeyDictionary[Any, dict[tuple, _Plan]]" = weakref.WeakKeyDictionary()
_PLAN_CACHE = 64


def _make_plan(kin: Any, pairs: tuple) -> _Plan:
    for p in pairs:
        _pair(*p.kinds)
    prims: dict[tuple, RobotPrimitive] = {}
    for p in pairs:
        for r in (p.robot, p.other):
            if isinstance(r, RobotPrimitive):
                prims.setdefault(r.key(), r)
    tables: dict[str, _KindTable] = {}
    for kind in _PRIM:
        plist = [(k, r) for k, r in prims.items() if r.kind == kind]
        if not plist:
            continue
        groups, order = [], []
        for axis in sorted({r.axis for _, r in plist}):
            pos = [i for i, (_, r) in enumerate(plist) if r.axis == axis]
            groups.append((axis, [kin.site(plist[i][1].frame, plist[i][1].offset) for i in pos], np.array(pos)))
            order += pos
        perm = None if order == list(range(len(plist))) else np.argsort(order)
        tables[kind] = _KindTable(kind, groups, [r for _, r in plist], perm, {k: i for i, (k, _) in enumerate(plist)})
    by_kind: dict[tuple[str, str], list[int]] = {}
    for i, p in enumerate(pairs):
        by_kind.setdefault(p.kinds, []).append(i)
    groups, out_order = [], []
    for (kr, kw), rows in by_kind.items():
        env = [i for i in rows if not isinstance(pairs[i].other, RobotPrimitive)]
        rob = [i for i in rows if isinstance(pairs[i].other, RobotPrimitive)]
        order = env + rob
        R_idx = np.array([tables[kr].keys[pairs[i].robot.key()] for i in order], dtype=np.intp)
        W_idx = np.array([tables[kw].keys[pairs[i].other.key()] for i in rob], dtype=np.intp) if rob else None
        groups.append(_Group((kr, kw), [pairs[i].other for i in env], [pairs[i].name for i in env], R_idx, W_idx, order))
        out_order += order
    perm = None if out_order == list(range(len(pairs))) else np.argsort(out_order)
    return _Plan(pairs, [p.name for p in pairs], tables, groups, perm)


def _plan(kin: Any, pairs: Sequence[DistancePair], second_order: bool) -> _Plan:
    items = tuple(pairs)
    key = (second_order,) + tuple(map(id, items))
    try:
        cache = _PLANS[kin]
    except (KeyError, TypeError):
        cache = {}
        try:
            _PLANS[kin] = cache
        except TypeError:  # not weak-referenceable: no caching
            return _make_plan(kin, items)
    plan = cache.get(key)
    if plan is None:
        if len(cache) >= _PLAN_CACHE:
            cache.clear()
        plan = cache[key] = _make_plan(kin, items)
    return plan


def _kind_jet(kin: Any, tab: _KindTable, second_order: bool) -> Jet:
    """One Jet holding every robot primitive of one kind (positions of the table)."""
    if tab.kind == "plane":  # from the poses (plane_jacobian and its derivative)
        sites = [s for _, ss, _ in tab.groups for s in ss]
        if second_order:
            x, J, xd, Jd = kin.pose_jacobian_derivatives(sites)
        else:
            x, J = kin.pose_jacobians(sites)
        fval, fjac, fjd = _PRIM["plane"]
        parts, start = [], 0
        for axis, ss, _ in tab.groups:
            sl = slice(start, start + len(ss))
            start += len(ss)
            parts.append(Jet.robot(fval(x[sl], axis), fjac(x[sl], J[sl], axis),
                                   J_dot=fjd(x[sl], J[sl], xd[sl], Jd[sl], axis) if second_order else None,
                                   q_dot=kin.v if second_order else None))
    else:  # points and lines straight from the world axes (one batched call per axis)
        prim = "point" if tab.kind == "point" else "line"
        slab = getattr(kin, "_primitive_slab", None)
        if slab is not None:  # the slab itself (a view of the step's batch; Jet never writes into it)
            parts = [Jet(slab(ss, prim, axis, second_order), kin.nv, second_order) for axis, ss, _ in tab.groups]
        else:
            parts = [Jet.from_rows(*(a for a in kin.primitive_rows(ss, prim, axis, second_order=second_order)
                                     if a is not None)) for axis, ss, _ in tab.groups]
    if len(parts) == 1:
        return parts[0]
    jet = Jet(np.concatenate([j.S for j in parts], axis=0), parts[0].n, parts[0].second_order)
    return jet if tab.perm is None else jet.take(tab.perm)


def _env_jet(g: _Group, t: float, n: int, second_order: bool) -> Jet | None:
    """Environment primitives of a group at time t, zero-padded to n columns (cached while the states
    are the same objects, e.g. static obstacles)."""
    if not g.env:
        return None
    states = tuple(o.state(t) for o in g.env)
    if g.env_jet is not None and len(states) == len(g.last_states) and all(a is b for a, b in zip(states, g.last_states)):
        return g.env_jet
    kw = g.kinds[1]
    for name, st in zip(g.env_names, states):
        if st.kind != kw or st.value.shape != (KINDS[kw],):
            raise ShapeError(f"pair {name!r}: obstacle state must be one {kw} ({KINDS[kw]},), "
                             f"got a {st.kind} {st.value.shape}")
    W = Jet.time(*(np.stack([getattr(st, f) for st in states]) for f in ("value", "dot", "ddot"))).padded(n)
    if not second_order:
        W = W.first()
    g.last_states, g.env_jet = states, W
    return W


def distance_terms(kin: Any, pairs: Sequence[DistancePair], *, t: float = 0.0, second_order: bool = False,
                   parallel_tol: float = DEFAULT_PARALLEL_TOL) -> DistanceTerms:
    """DistanceTerms of all ``pairs`` (rows in the given order) for an updated ``Kinematics``.

    One kinematics evaluation per primitive kind for all robot primitives, one state query per obstacle at
    time ``t`` [s], and one batched distance evaluation per pair kind. ``second_order=True`` needs
    ``kin.update(q, v)`` and fills ``Jdot_qdot`` and ``zeta_dot``. What depends only on the pairs is
    prepared once per (kinematics, pairs) and cached; obstacle states are values (a :class:`PrimitiveState`
    returned again as the same object, as by :class:`StaticObstacle`, is not re-read).
    """
    if not len(pairs):
        raise ShapeError("distance_terms needs at least one DistancePair")
    if second_order and kin.v is None:
        raise ShapeError("second_order=True needs joint velocities: call kin.update(q, v) first")
    plan = _plan(kin, pairs, second_order)
    n = kin.nv
    jets = {kind: _kind_jet(kin, tab, second_order) for kind, tab in plan.tables.items()}
    slabs = []
    for g in plan.groups:
        kr, kw = g.kinds
        R = jets[kr].take(g.R_idx)
        W_env = _env_jet(g, t, n, second_order)
        W_rob = None if g.W_idx is None else jets[kw].take(g.W_idx)
        if W_env is None:
            W = W_rob
        elif W_rob is None:
            W = W_env
        else:
            W = _concat([W_env, W_rob], n)
        jet = _evaluate(kr, kw, R, W, **({"parallel_tol": parallel_tol} if kr == kw == "line" else {}))
        slabs.append(jet.S[..., 0])
    S = slabs[0] if len(slabs) == 1 else np.concatenate(slabs, axis=0)
    if plan.perm is not None:
        S = S.take(plan.perm, axis=0)
    if second_order:
        return DistanceTerms(S[:, 0], S[:, 4:4 + n], S[:, 1], S[:, 4 + n:] @ kin.v, S[:, 3], plan.names)
    return DistanceTerms(S[:, 0], S[:, 2:2 + n], S[:, 1], None, None, plan.names)
