"""Coal-backed distance pairs: :class:`CollisionPairs` and its :meth:`~CollisionPairs.distance_terms`.

Rows (names and count fixed at construction; the runner and the engine monitor rows by name):

- rows [0, k): one witness row per pair, ``coal:<geom1>|<geom2>``, in pair order, d = coal's
  signed distance (exactly as before issue 9);
- then, for every pair with a side that has vertices (box, hull; a cylinder's rim points) and a
  side that can present a face (box, hull, cylinder, halfspace, plane), ``contact_rows`` (default 2)
  near-parallel contact rows ``coal:<geom1>|<geom2>#1`` … ``#N``: vertex-vs-plane distances of
  the vertices nearest the other body's supporting face (:mod:`wbcvfi.vfi.geometry_rows`). One
  witness row lets the closest rim vertex alternate from step to step when a flat body is nearly
  parallel to a face (the command chatters and d falls below d_safe; issue 9 §2): the
  contact rows hold the rest of the contact patch. Each is ≥ the pair's d; an unused one (no
  such face, farther than ``contact_within``, moving like the witness row, or pair skipped) has
  J = 0, ζ = J̇q̇ = ζ̇ = 0 and d = the pair's d + 1 m, so it can never bind.
  ``contact_rows=0`` (forced by ``side="inside"``) restores one row per pair. :attr:`CollisionPairs.last_active` flags the rows
  in use.

Distance and derivatives of one witness row (body 1, body 2) with coal's witness points p1, p2 and
unit normal n from 1 to 2 (p2 − p1 = d n, d the signed distance in m):

- first order: ḋ = nᵀ(J_c2 − J_c1) q̇ + ζ, with J_c the translation Jacobian of the body-fixed
  point at the core point c (witness point moved by the sweep radius along n, see
  :mod:`wbcvfi.vfi.geometry_features`; nᵀ J_c = nᵀ J_p) and ζ = nᵀ(v_env2 − v_env1) the
  environment's velocity term. This treats the witness points as attached to their bodies
  (Danskin / envelope theorem): exact wherever d is differentiable, i.e. away from feature
  switches. It is exact *locally* only: for nearly parallel features the minimising feature
  switches within one control step, which the contact rows above take care of.
- second order: d̈ = J q̈ + J̇q̇ + ζ̇ with J̇q̇ = nᵀ(J̇_c2 − J̇_c1) q̇ + κ and
  ζ̇ = nᵀ(a_env2 − a_env1) + κ_env; κ is the normal-rate/sliding term of
  :func:`~wbcvfi.vfi.geometry_features.curvature_terms` (``second_order="curvature"``, exact
  for sphere/capsule/halfspace pairs and polytopes between feature switches) or 0
  (``second_order="attached"``: normal rotation and witness sliding neglected). κ is quadratic
  in the relative velocity; the split is κ = κ_static + κ_env with κ_static computed as if the
  environment stood still at its current pose, so that J, J̇q̇ are exactly those of a static
  scene and ζ, ζ̇ (zero for a static scene) carry everything the environment's motion adds.

History independence: coal's GJK is not warm-started from the previous query (``gjk_cache``
False; it starts from the bounding boxes' centres, :func:`~wbcvfi.vfi.geometry_model.initial_guess`): warm-started, its normal moved by up to ~4e-5 rad with the call history, enough to turn
a face into a "vertex" 1–29 cm from the witness point and J q̇ wrong by 10× in the second-order
rows (issue 9). The feature classification also tolerates normal errors (see
:data:`~wbcvfi.vfi.geometry_features.DEFAULT_NORMAL_TOL`) and falls back to the attached model
where a feature is inconsistent with coal's witness point.

Broad phase: ``distance_terms(..., active_within=r)`` skips the exact query of the pairs whose
lower bound exceeds r (normally d_safe + influence; bounding spheres, a sphere against a box or
halfspace, oriented bounding boxes: :class:`~wbcvfi.vfi.geometry_rows.BroadPhase`): their row reports that lower bound
(≤ the true distance, > r, so no violation is hidden and none invented; or coal's exact distance
with ``skipped_distance="exact"``, which still skips features and Jacobians) with zero
derivatives, and their contact rows are unused. The engine's per-step path
(:meth:`~wbcvfi.engine.CoalConstraint.jets`: :meth:`CollisionPairs.step_jets`, the same jets as
``terms_arrays(..., cut=True)`` in three compiled calls, :mod:`wbcvfi.vfi.geometry_step`) also leaves the
queried pairs whose exact distance exceeds r without witnesses and derivatives (rows held outside
d_safe are switched off there anyway).

Robot meshes are replaced by their convex hulls (cached) for distances: a hull contains its
mesh, so hull distances are conservative (≤ mesh distance). coal.distance costs ~5 µs a hull pair
from Python vs ~300–450 µs a mesh pair (:mod:`wbcvfi.benchmarks.geometry`).

Accuracy: with ``gjk_tolerance`` 1e-9 the separated distances are exact to ~1e-15–5e-14 m for most
polytope/sphere pairs, to ≤ tol (1 + d) always (coal's stopping rule; ~1e-9 m and normals to ~3e-6 rad on nearly
parallel faces, e.g. Talos's soles with the feet held: ``tests/test_coal_query_settings.py``; FD checks: h = 1e-6
for first, ≥ 5e-4 for second derivatives); in
penetration coal's EPA is accurate to ~1e-10 m only, so FD checks there need h ≳ 1e-5.
Penetration depth is a failure state for a VFI anyway; its Jacobian is still nᵀ(J_c2 − J_c1).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Sequence
from typing import Any, Literal

import numpy as np
import pinocchio as pin

from wbcvfi.errors import ShapeError, WbcvfiError
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots.robot import Robot
from wbcvfi.vfi.compiled import PointKinematics
from wbcvfi.vfi.geometry_compiled_rows import CompiledPairRows
from wbcvfi.vfi.geometry_features import DEFAULT_FEATURE_TOL, PairFeatures
from wbcvfi.vfi.geometry_model import PairModel
from wbcvfi.vfi.geometry_place import compiled_placements
from wbcvfi.vfi.geometry_pairs_numpy import _SAME_ROW_TOL, _UNUSED_ROW_OFFSET, numpy_query, numpy_rows
from wbcvfi.vfi.geometry_names import (
    GeometryIndex,
    PairRequest,
    resolve_environment_pairs,
    resolve_self_pairs,
)
from wbcvfi.vfi.geometry_rows import BroadPhase, ContactRows, VertexRow
from wbcvfi.vfi.geometry_shapes import EnvironmentShape, convex_hull
from wbcvfi.vfi.geometry_results import (
    _ABSURD_DISTANCE,
    CoalQueryWarning,
    PairResults,
    Witnesses,
    finish_query,
    row_name,
)
from wbcvfi.vfi.geometry_step import CoalStep
from wbcvfi.vfi.types import DistanceTerms

__all__ = ["CoalQueryWarning", "CollisionPairs", "DEFAULT_CONTACT_ROWS", "PairExcludedWarning", "Witnesses", "row_name"]

#: Extra vertex-vs-plane rows per eligible pair (issue 9 §2).
DEFAULT_CONTACT_ROWS = 2


class PairExcludedWarning(UserWarning):
    """Requested pairs were excluded (inactive in the collision model, or colliding at q0)."""


def _self_requests(spec: Any) -> tuple[bool, list[PairRequest]]:
    if spec is None:
        return False, []
    if isinstance(spec, str):
        if spec != "all":
            raise WbcvfiError(f"self_pairs must be 'all', None or a list of (names, names); got {spec!r}")
        return True, []
    return False, list(spec)


class CollisionPairs(PairResults):
    """Distances between robot geometries and environment shapes, built once per scene.

    Args:
        robot: the robot (its ``collision_model`` holds the SRDF-filtered active pairs).
        self_pairs: ``"all"`` (every active pair), ``None`` (none), or a list of
            (names, names) requests (see :mod:`wbcvfi.vfi.geometry_names`).
        environment: environment shapes.
        environment_pairs: ``"all"`` (every geometry on a moving joint vs every shape; the
            default when ``environment`` is given), ``None``, or (robot names, shape names) requests.
        hulls: replace robot meshes by their convex hulls (strongly recommended; meshes cost
            ~300 µs a pair and give no penetration depth).
        second_order: ``"curvature"`` or ``"attached"`` (see the module docstring).
        exclude_reference_collisions: drop robot–robot pairs whose (hull) geometries intersect at
            ``robot.q0`` — with a :class:`PairExcludedWarning` naming them; otherwise keep them.
        gjk_tolerance: coal GJK/EPA tolerance (m).
        feature_tol: support-set tolerance (m) of the polytope feature classification.
        contact_rows: extra vertex-vs-plane rows per eligible pair (see the module docstring; 0: one
            witness row per pair, the behaviour before issue 9).
        contact_margin: support-gap window (m) of the contact-row candidates.
        contact_within: pairs farther than this (m) leave their contact rows unused (with a broad-phase
            threshold ``active_within``, that threshold is used instead: normally d_safe + influence).
        active_within: default broad-phase threshold (m) of :meth:`distance_terms` (None: query every pair).
        skipped_distance: what a pair skipped by the broad phase reports: ``"bound"`` (its bounding-sphere
            lower bound, no coal query) or ``"exact"`` (coal's distance, ~3 µs a hull pair; only the
            features and the Jacobian are skipped), for monitors that must report true distances.
        side: the side the rows will be held on (VFI (4.1)/(4.7)). Contact rows only make sense for
            "outside" (keep away): with "inside" (stay within d_safe) they would pull the other vertices
            towards the plane and an unused one (d + 1 m) would be infeasible, so ``contact_rows`` is 0.
        gjk_cache: warm-start coal's GJK from the previous query (faster by ~1 µs a pair, but the
            result then depends on the call history: coal's normal moves by up to ~4e-5 rad).
        compiled: evaluate the rows after coal's queries in compiled code (:mod:`wbcvfi.vfi.geometry_compiled`,
            the default; the witnesses of pairs skipped by the broad phase are then not read: NaN in
            :attr:`last`) or with the numpy modules (``False``: the test oracle).

    Attributes:
        pairs: (geometry 1, geometry 2) names in row order (environment shapes are always 2nd).
        names: row names: ``coal:<geom1>|<geom2>`` for the k pairs (rows [0, k), pair order), then
            ``coal:<geom1>|<geom2>#j`` (j = 1..contact_rows) for every eligible pair (fixed over time).
        row_pair: (rows,) pair index of every row.
        last_active: (rows,) bool, rows of the last :meth:`distance_terms` call that carry an exact
            row (False: skipped by the broad phase or an unused contact row; J = 0 there).
        last_contacts: (row, :class:`~wbcvfi.vfi.geometry_rows.VertexRow`) of the contact rows in use.
        excluded: (geom 1, geom 2) -> reason, for pairs that were requested but not kept.
        n_self: rows [0, n_self) are robot–robot pairs, the others robot–environment.
        last: :class:`Witnesses` of the last query; last_features: (kind 1, kind 2) per row of the
            last second-order call with ``second_order="curvature"``.
        last_exact: (k,) bool, pairs whose last distance is coal's exact one (the others report their
            broad-phase lower bound); None: all exact.
    """

    def __init__(
        self,
        robot: Robot,
        self_pairs: str | Sequence[PairRequest] | None = None,
        environment: Iterable[EnvironmentShape] = (),
        environment_pairs: str | Sequence[PairRequest] | None = None,
        *,
        hulls: bool = True,
        second_order: Literal["curvature", "attached"] = "curvature",
        exclude_reference_collisions: bool = True,
        gjk_tolerance: float = 1e-9,
        feature_tol: float = DEFAULT_FEATURE_TOL,
        contact_rows: int = DEFAULT_CONTACT_ROWS,
        contact_margin: float = 0.005,
        contact_within: float = 0.05,
        active_within: float | None = None,
        skipped_distance: Literal["bound", "exact"] = "bound",
        gjk_cache: bool = False,
        side: Literal["outside", "inside"] = "outside",
        compiled: bool = True,
    ) -> None:
        if second_order not in ("curvature", "attached"):
            raise WbcvfiError(f"second_order must be 'curvature' or 'attached', got {second_order!r}")
        self.robot, self.second_order, self.hulls, self.compiled = robot, second_order, hulls, bool(compiled)
        self.environment = list(environment)
        self._tol, self._feature_tol, self._gjk_cache = gjk_tolerance, feature_tol, gjk_cache
        if contact_rows < 0 or not (contact_margin >= 0 and contact_within >= 0):
            raise WbcvfiError("contact_rows, contact_margin and contact_within must be >= 0")
        if side not in ("outside", "inside"):
            raise WbcvfiError(f"side must be 'outside' or 'inside', got {side!r}")
        if side == "inside":
            contact_rows = 0
        self.contact_rows, self.contact_margin, self.contact_within = int(contact_rows), contact_margin, contact_within
        self.active_within = active_within
        if skipped_distance not in ("bound", "exact"):
            raise WbcvfiError(f"skipped_distance must be 'bound' or 'exact', got {skipped_distance!r}")
        self.skipped_distance = skipped_distance
        self._scratch: pin.Data | None = None
        cm = robot.collision_model
        objs = list(cm.geometryObjects)
        self._robot_geoms = {g.name: g for g in objs}
        env_names = [s.name for s in self.environment]
        clash = sorted(set(env_names) & set(self._robot_geoms)) + sorted(
            {n for n in env_names if env_names.count(n) > 1})
        if clash:
            raise WbcvfiError(f"environment shape names must be unique and differ from robot geometries: {clash}")
        where = f"robot {robot.name!r}"
        self._index = GeometryIndex([g.name for g in objs], [robot.model.frames[g.parentFrame].name for g in objs],
                                    "robot geometry or link", where)
        joint_of = {g.name: int(g.parentJoint) for g in objs}
        all_self, requests = _self_requests(self_pairs)
        active = robot.collision_pair_names()
        sel = resolve_self_pairs(self._index, requests, active, joint_of)
        if all_self:
            for a, b in active:
                sel.add(a, b)
        self.excluded: dict[tuple[str, str], str] = dict(sel.excluded)
        self_list = sel.pairs
        if exclude_reference_collisions and self_list:
            self_list = self._drop_reference_collisions(self_list)
        env_list = self._environment_pairs(environment_pairs, joint_of)
        if self.excluded:
            shown = "; ".join(f"{a}|{b}: {why}" for (a, b), why in list(self.excluded.items())[:20])
            more = f" (and {len(self.excluded) - 20} more)" if len(self.excluded) > 20 else ""
            warnings.warn(f"CollisionPairs: {len(self.excluded)} requested pair(s) excluded: {shown}{more}",
                          PairExcludedWarning, stacklevel=2)
        self.pairs: list[tuple[str, str]] = self_list + env_list
        self._build(len(self_list))

    # -------------------------------------------------------------------------------- setup
    def _environment_pairs(self, spec: Any, joint_of: dict[str, int]) -> list[tuple[str, str]]:
        if not self.environment:
            if spec not in (None, "all", []):
                raise WbcvfiError("environment_pairs given but no environment shapes")
            return []
        if spec is None or spec == "all":
            moving = [g for g, j in joint_of.items() if j != 0]
            return [(g, s.name) for g in moving for s in self.environment]
        env_index = GeometryIndex([s.name for s in self.environment], [s.name for s in self.environment],
                                  "environment shape")
        return resolve_environment_pairs(self._index, env_index, spec).pairs

    def _distance_geometry(self, name: str) -> Any:
        g = self._robot_geoms[name].geometry
        return convex_hull(g) if self.hulls else g

    def _drop_reference_collisions(self, pairs: list[tuple[str, str]]) -> list[tuple[str, str]]:
        """Exclude robot pairs whose distance geometries intersect at q0 (reported in ``excluded``)."""
        probe = PairModel(self.robot, {n: self._distance_geometry(n) for p in pairs for n in p}, [], pairs, self._tol,
                           self._gjk_cache)
        data = self.robot.model.createData()
        pin.forwardKinematics(self.robot.model, data, self.robot.q0)
        d = probe.compute(data)[0]
        keep = []
        for (a, b), dist in zip(pairs, d):
            if dist > 0:
                keep.append((a, b))
            else:
                self.excluded[(a, b)] = f"intersecting at q0 ({'hull' if self.hulls else 'mesh'} distance {dist:.4g} m)"
        return keep

    def _build(self, n_self: int) -> None:
        geoms = {n: self._distance_geometry(n) for p in self.pairs for n in p if n in self._robot_geoms}
        self._model = PairModel(self.robot, geoms, self.environment, self.pairs, self._tol, self._gjk_cache)
        self.n_self = n_self  # rows [0, n_self) are robot-robot pairs, the rest robot-environment
        m = self._model
        shapes = [o.geometry for o in m.gm.geometryObjects]
        self._features_of = PairFeatures(shapes, m.pair_geoms, self._feature_tol)
        self._broad = BroadPhase(shapes, m.pair_geoms)
        self._contact = ContactRows(shapes, m.pair_geoms, self.contact_rows, self.contact_margin, self._feature_tol)
        self._moving_env = any(s.moving for s in self.environment)
        self._moving_shapes = [(e, s) for e, s in enumerate(self.environment) if s.moving]
        self._all_pairs = np.ones(len(self.pairs), bool)  # (read only, by convention: numba types a read-only array apart)
        self._nq = int(self.robot.nq)
        env_pos = {s.name: i for i, s in enumerate(self.environment)}
        self._env_of_pair = np.array([env_pos.get(b, -1) for _, b in self.pairs], dtype=int)
        self._joint = np.array([[m.joint(a), m.joint(b)] for a, b in self.pairs], dtype=int).reshape(-1, 2)
        k, E = len(self.pairs), self.contact_rows
        eligible = np.flatnonzero(self._contact.eligible)
        self.row_pair = np.r_[np.arange(k), np.repeat(eligible, E)].astype(int)
        self._env_of_row = self._env_of_pair[self.row_pair]  # environment index of every row (−1: none)
        self._slot_of = {int(i): k + E * j for j, i in enumerate(eligible)}  # first contact row of pair i
        self.names = [row_name(a, b) for a, b in self.pairs] + [
            f"{row_name(*self.pairs[i])}#{j}" for i in eligible for j in range(1, E + 1)]
        self.last = None
        self.last_exact: np.ndarray | None = None  # pairs whose last distance is exact (None: all)
        self.last_failed: list[str] = []  # pairs whose last coal query failed (CoalQueryWarning)
        self._warned: set[str] = set()
        self._stage: dict[str, np.ndarray] | None = None  # the last compiled call's arrays (read lazily by last_*)
        self._feature_stage: tuple | None = None
        self.last_features: list[tuple[str, str]] = []
        self.last_active = np.ones(len(self.names), bool)
        # optional hook (q, v, points (s, 3), joints (s,)) -> (jets (s, 3, 3 + nv), omega (s, 3)) giving the
        # body-fixed witness points' Jacobians, rates and accelerations at q_dd = 0 and the bodies' angular
        # velocities in compiled code (wbcvfi.vfi.compiled.PointKinematics); None: the numpy Kinematics
        self.point_kinematics: Any = None
        self.last_contacts: list[tuple[int, VertexRow]] = []
        self._step: CoalStep | None = None  # the per-step jets' packed tables (built on first use)
        self._compiled = CompiledPairRows(shapes, m.pair_geoms, self._joint, self._contact, self._slot_of, len(self.names),
                                          self._feature_tol, self._broad)

    # -------------------------------------------------------------------------------- queries
    def __len__(self) -> int:
        return len(self.pairs)

    def distances(self, kin: Kinematics | np.ndarray, t: float = 0.0) -> np.ndarray:
        """Signed distances (k,) [m] at the kinematics' configuration (or at q (nq,)) and time t."""
        return self._query(kin, t, None)[2]

    def bounded_distances(self, kin: Kinematics | np.ndarray, t: float = 0.0, within: float | None = None) -> np.ndarray:
        """Distances (k,) [m]: coal's exact distance where the broad-phase lower bound is ≤ ``within`` (m), the
        bound itself elsewhere (≤ the true distance, > within); :attr:`last_exact` flags the exact entries
        (None: all exact). What the engine monitors in a control step: far pairs cost no exact query there
        (:meth:`exact_distances` gives theirs when a log needs them)."""
        if within is None:
            return self.distances(kin, t)
        m = self._model
        lb, active = self._compiled.broad_phase(*self._placed(kin, t), within)
        d = m.compute_distances(active)
        failed = self._failures(d, None, None, active, None, lb)
        np.copyto(d, lb, where=~active)
        self.last_exact = active & ~failed
        return d

    def exact_distances(self, kin: Kinematics | np.ndarray, t: float, pairs: np.ndarray) -> np.ndarray:
        """coal's exact distances [m] of the pairs with indices ``pairs`` only, at the kinematics' configuration and
        time t (the geometry placements of the last query are reused when ``kin`` is the same state). The pairs
        active in coal's GeometryData are those of the last query again afterwards (a log's query between two control
        steps does not make the next step switch them back)."""
        pairs = np.asarray(pairs, dtype=int)
        sel = np.zeros(len(self.pairs), bool)
        sel[pairs] = True
        self._placed(kin, t)
        d = self._model.compute(None, t, sel, placed=True, witness=np.zeros(len(sel), bool), keep_activation=True)[0]
        self._failures(d, None, None, sel, None)
        return d[pairs]

    @property
    def n_rows(self) -> int:
        """Number of rows of :meth:`distance_terms` (pairs plus contact rows; fixed)."""
        return len(self.names)

    def distance_terms(self, kin: Kinematics, t: float = 0.0, second_order: bool | None = None,
                       active_within: float | None = None) -> DistanceTerms:
        """:class:`DistanceTerms` of all rows at the last ``kin.update(q, v)`` and time ``t`` (s).

        ``second_order`` (default: whether ``kin`` has velocities) adds J̇q̇ and ζ̇.
        ``active_within`` (m; default the constructor's, None: off) is the broad-phase threshold,
        normally d_safe + the influence distance: a pair whose bounding-sphere lower bound exceeds
        it is not queried; its row gets d = that lower bound (≤ the true distance, > the threshold;
        coal's distance with ``skipped_distance="exact"``) and J = 0, ζ = 0, J̇q̇ = 0, and its contact
        rows are unused. :attr:`last_active` flags the rows with derivatives.
        """
        return DistanceTerms(*self.terms_arrays(kin, t, second_order, active_within), self.names)

    def terms_arrays(self, kin: Kinematics, t: float = 0.0, second_order: bool | None = None,
                     active_within: float | None = None, cut: bool = False) -> tuple[np.ndarray, ...]:
        """The fields (d (rows,) [m], J (rows, nv), ζ (rows,) [m/s], J̇q̇, ζ̇ (rows,) [m/s²] or None) of
        :meth:`distance_terms`, without :class:`DistanceTerms`' checks (the engine's per-step path where
        :meth:`step_jets` does not apply). Fresh arrays at every call. ``cut`` (compiled only): also
        the pairs whose exact distance exceeds the threshold get J = 0 (unused, like the broad phase's skipped
        ones): for rows held outside d_safe that the engine switches off beyond d_safe + influence anyway."""
        if not isinstance(kin, Kinematics):
            raise ShapeError("distance_terms needs a wbcvfi.kinematics.Kinematics updated at q (and v)")
        if second_order is None:
            second_order = kin.v is not None
        if second_order and kin.v is None:
            raise WbcvfiError("second-order distance terms need joint velocities: call kin.update(q, v)")
        nv, k = kin.nv, len(self.pairs)
        if k == 0:
            z = np.zeros(0)
            return z, np.zeros((0, nv)), z, z if second_order else None, z if second_order else None
        within = self.active_within if active_within is None else active_within
        R, pos, d, p1, n, active = self._query(kin, t, within, cut and within is not None)
        if self.compiled:
            return self._compiled_terms(kin, t, second_order, within, R, pos, d, p1, n, active)
        terms = numpy_rows(self, kin, t, second_order, within, R, pos, d, n, active, self.last)
        return terms.d, terms.J, terms.zeta, terms.Jdot_qdot, terms.zeta_dot

    def step_jets(self, kin: Kinematics, t: float, v: np.ndarray | None, active_within: float | None = None,
                  cut: bool = False, use_residual: bool = True, monitor: np.ndarray | None = None) -> np.ndarray | None:
        """Jets (rows, 3 + nv) [d, ḋ, d̈₀, J] of all rows at the last ``kin.update(q, v)`` and time t [s] (v None:
        first order): ``row_jets(*terms_arrays(kin, t, v is not None, active_within, cut), v, use_residual)`` in
        three compiled calls (:class:`~wbcvfi.vfi.geometry_step.CoalStep`); None where that path does not apply
        (numpy oracle, no pairs, a shape moving by a pose function, no placements view of this Pinocchio's
        GeometryData): then call :meth:`terms_arrays`. ``monitor`` (d_safe [m], sign, influence [m] or inf): the
        step's ``off`` rows too (:meth:`CoalStep.jets <wbcvfi.vfi.geometry_step.CoalStep.jets>`)."""
        if not self.compiled or not isinstance(kin, Kinematics) or not len(self.pairs):
            return None
        if self._step is None:
            self._step = CoalStep(self, kin.nv, _ABSURD_DISTANCE, _UNUSED_ROW_OFFSET, _SAME_ROW_TOL)
        within = self.active_within if active_within is None else active_within
        return self._step.jets(self, kin, t, v, within, cut and within is not None, use_residual, monitor)

    def _query(self, kin: Kinematics, t: float, within: float | None, cut: bool = False) -> tuple:
        """coal's queries of one step: placements, the broad phase (``within`` m, None: off), the exact queries,
        the failure check; sets :attr:`last`, :attr:`last_exact`. ``cut`` (compiled only): the pairs whose exact
        distance exceeds ``within`` get no witnesses either (their rows J = 0, as the broad phase's skipped ones).
        Returns (R, pos, d, p1, n, rows: the pairs with rows, None: all)."""
        m = self._model
        R, pos = self._placed(kin, t)
        if not self.compiled:
            return numpy_query(self, None, t, within, R, pos)
        active = lb = None
        if within is not None:
            lb, active = self._compiled.broad_phase(R, pos, within)
        exact = self.skipped_distance == "exact"
        queried = None if exact else active
        d, p1, n, read = m.query(queried, active if exact else None, within if cut else None)
        if queried is None:
            queried = self._all_pairs
        bad, measured, any_bad, all_measured = finish_query(d, p1, n, queried, read, d if lb is None else lb,
                                                            _ABSURD_DISTANCE)
        rows = read
        if any_bad:
            self._handle_failures(bad, lb, R, pos, d, p1, n)
            rows = read | (bad if active is None else bad & active)
        else:
            self.last_failed = []
        self.last_exact = None if all_measured else measured
        self._set_last(p1, d, n)
        return R, pos, d, p1, n, rows

    def _compiled_terms(self, kin: Kinematics, t: float, second_order: bool, within: float | None, R: np.ndarray,
                        pos: np.ndarray, d: np.ndarray, p1: np.ndarray, n: np.ndarray,
                        active: np.ndarray | None) -> tuple[np.ndarray, ...]:
        """The rows' (d, J, ζ, J̇q̇, ζ̇) from coal's results in compiled code (:mod:`wbcvfi.vfi.geometry_compiled`)."""
        if self.point_kinematics is None:
            self.point_kinematics = PointKinematics.shared(self.robot.model)
        act = self._all_pairs if active is None else active
        st, rows = self._compiled.terms(
            self.point_kinematics, kin.q, kin.v if second_order else None, t, R, pos, d, p1, n, act,
            features=self.second_order == "curvature", contact_limit=self.contact_within if within is None else within,
            moving=self._moving_shapes, env_of_row=self._env_of_row, row_pair=self.row_pair,
            unused_offset=_UNUSED_ROW_OFFSET, same_tol=_SAME_ROW_TOL)
        self.last_active = st["ok"].copy()
        self._stage = st
        if second_order and self.second_order == "curvature":
            self._feature_stage = (st["kinds"], R, pos, act)
        return rows

    def _placed(self, kin: Kinematics | np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The geometry placements at the kinematics' configuration (or at q (nq,)) and time t [s] in coal's
        GeometryData; returns them (R (g, 3, 3), pos (g, 3) [m], fresh). Compiled pairs: from the joint poses of the
        shared compiled pass (no pass if it holds this q), written through the checked placements view
        (:mod:`wbcvfi.vfi.geometry_place`, as the per-step path); the numpy oracle (or no view):
        ``pinocchio.updateGeometryPlacements`` from Pinocchio's forward pass."""
        m = self._model
        if not (self.compiled and m._raw_oMg is not None):
            m.update(self._data(kin), t)
            return m.placements()
        if not m._raw_oMg_checked and not m.view_usable(self._data(kin), t):  # (the first query: the view checked)
            return m.placements()
        if isinstance(kin, Kinematics):
            self._check(kin)
            q, v = kin.q, kin.v
        else:
            q, v = self._configuration(kin), None
        if self.point_kinematics is None:
            self.point_kinematics = PointKinematics.shared(self.robot.model)
        return compiled_placements(m, self.point_kinematics, q, v, t)

    def _configuration(self, q: Any) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.robot.nq,):
            raise ShapeError(f"q must have shape ({self.robot.nq},), got {q.shape}")
        return q

    def _check(self, kin: Kinematics) -> None:
        if kin.q is None:
            raise WbcvfiError("Kinematics.update(q) must be called before a distance query")
        if kin.model.nq != self._nq:
            raise ShapeError(f"kinematics model has nq={kin.model.nq}, robot {self.robot.name!r} has {self._nq}")

    def _data(self, kin: Kinematics | np.ndarray) -> pin.Data:
        """Pinocchio's Data at the kinematics' q (its placements computed on this read, ``Kinematics.data``), or
        this scene's own at the configuration q (nq,)."""
        if isinstance(kin, Kinematics):
            self._check(kin)
            return kin.data
        q = self._configuration(kin)
        if self._scratch is None:
            self._scratch = self.robot.model.createData()
        pin.forwardKinematics(self.robot.model, self._scratch, q)
        return self._scratch

