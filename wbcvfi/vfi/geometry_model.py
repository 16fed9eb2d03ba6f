"""The pinocchio GeometryModel/GeometryData of one :class:`~wbcvfi.vfi.geometry_pairs.CollisionPairs` scene.

Exactly the distance geometries (robot hulls or meshes, environment shapes) and the requested
pairs, in body order; coal requests with signed distances, the GJK/EPA tolerance, no GJK warm
start unless asked (a warm start makes results depend on the previous query; the initial guess is the bounding
boxes' centres where both shapes have one, :func:`initial_guess`), and optional
activation of a subset of the pairs (the broad phase: ``pinocchio.computeDistances`` skips the
inactive ones).

Placements and results are read through zero-copy views of the GeometryData (:mod:`wbcvfi.vfi.geometry_raw`;
the same doubles as the bindings', checked against them on the first query), falling back to the bindings
where a view is not available.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from wbcvfi.errors import WbcvfiError
from wbcvfi.robots.robot import Robot
from wbcvfi.vfi.geometry_raw import object_placement_view, placement_view, read_results, result_view, unpack_placements
from wbcvfi.vfi.geometry_shapes import EnvironmentShape

__all__ = ["PairModel", "initial_guess"]

#: at most this many pairs whose activation changes are switched one by one (pinocchio's
#: (de)activateCollisionPair, ~0.3 µs a call); more: the whole activation map (setActiveCollisionPairs, ~8 µs)
_TOGGLE_MAX = 24


def initial_guess(shape1: Any, shape2: Any) -> Any:
    """coal's GJK initial guess for a pair without warm start: ``BoundingVolumeGuess`` (the difference of the two
    local AABB centres, from the current placements) where both are shapes with a finite AABB (computed here,
    once per shape), else ``DefaultGuess`` (the fixed direction (1, 0, 0)).

    Both are functions of the current placements only: neither makes a result depend on the previous query
    (``CachedGuess`` does; coal's support-vertex hint, kept by every query whatever the guess, only picks among
    tied vertices). Measured (``docs/PERFORMANCE.md``, session 9) on replayed states of the convex-hull pairs of
    Talos's ``legs`` (multicontact_table, 3,446 states, 95,667 pair queries) and UR5's self pairs (sovfi, 3,000
    states): GJK's iterations 10.35 → 8.70 on average (the tolerance, the criteria and the accelerated variants
    gain nothing on polytopes: 10.3–15.4), ``computeDistances`` 7–26 % faster (legs) and 34 % (UR5 self) in
    same-process A/Bs. Against the default guess the distances differ by ≤ 1.0e-9 m and the normals by ≤ 4.0e-6
    rad — GJK's own error at ``gjk_tolerance`` 1e-9, the default guess is as far from a 1e-13 reference (one pair,
    the nearly parallel soles) — and the witness points move (in 1.8 % of the legs' queries, by up to 5.0 cm)
    only where the closest features are not unique, the new points on both bodies' closest sets to 1e-9 m
    (``tests/test_coal_query_settings.py``). Halfspace and plane pairs (closed form in coal), meshes (BVH:
    per-triangle queries whose triangles have no AABB) and shapes of unbounded AABB keep the default guess.
    """
    guess = coal.GJKInitialGuess.BoundingVolumeGuess
    for shape in (shape1, shape2):
        if not isinstance(shape, coal.ShapeBase) or isinstance(shape, (coal.Halfspace, coal.Plane)):
            return coal.GJKInitialGuess.DefaultGuess
        if not shape.aabb_local.volume() >= 0:
            shape.computeLocalAABB()
        box = shape.aabb_local
        if not (np.all(np.isfinite(box.min_)) and np.all(np.isfinite(box.max_)) and box.volume() >= 0):
            return coal.GJKInitialGuess.DefaultGuess
    return guess


class PairModel:
    """A pinocchio GeometryModel with exactly the distance geometries and pairs of a scene."""

    def __init__(self, robot: Robot, robot_geoms: dict[str, Any], environment: Sequence[EnvironmentShape],
                 pairs: Sequence[tuple[str, str]], tol: float, gjk_cache: bool = False) -> None:
        self.robot = robot
        self.gm = pin.GeometryModel()
        self._index: dict[str, int] = {}
        self._joint: dict[str, int] = {}
        for name, geometry in robot_geoms.items():
            src = robot.collision_model.geometryObjects[robot.collision_model.getGeometryId(name)]
            self._add(name, int(src.parentJoint), int(src.parentFrame), src.placement, geometry)
        self._moving: list[tuple[int, EnvironmentShape]] = []
        for shape in environment:
            gid = self._add(shape.name, 0, 0, shape.placement(0.0), shape.geometry)
            if shape.moving:
                self._moving.append((gid, shape))
        ids = [(self._index[a], self._index[b]) for a, b in pairs]
        for i1, i2 in ids:
            self.gm.addCollisionPair(pin.CollisionPair(i1, i2))
        stored = [(int(p.first), int(p.second)) for p in self.gm.collisionPairs]
        if stored != ids:
            raise WbcvfiError("pinocchio reordered the collision pairs; cannot keep body order")
        self.pair_geoms = np.array(ids, dtype=int).reshape(-1, 2)
        self.gd = pin.GeometryData(self.gm)
        shapes = [o.geometry for o in self.gm.geometryObjects]
        for req, (i1, i2) in zip(self.gd.distanceRequests, ids):
            req.gjk_tolerance = tol
            req.epa_tolerance = tol
            req.epa_max_iterations = max(int(req.epa_max_iterations), 512)
            req.enable_signed_distance = True
            req.gjk_initial_guess = (coal.GJKInitialGuess.CachedGuess if gjk_cache
                                     else initial_guess(shapes[i1], shapes[i2]))
            with warnings.catch_warnings():  # (deprecated alias, still honoured by pinocchio's copies)
                warnings.simplefilter("ignore", DeprecationWarning)
                req.enable_cached_gjk_guess = gjk_cache
        self._results = list(self.gd.distanceResults)
        self._ngeom = len(self.gm.geometryObjects)
        self._upper = np.sort(self.pair_geoms, axis=1)  # (i < j) entries of the activation matrix
        self._all_active = True
        self._active_key: bytes | None = None  # the activation mask last sent (None: all, as constructed)
        self.mask = np.ones(len(self._results), np.bool_)  # the pairs active in coal's GeometryData (read only)
        self._oMg = list(self.gd.oMg)
        self._objects = list(self.gm.geometryObjects)
        self._placed_t: float | None = None  # the time of the moving shapes' poses in the model
        self._raw_oMg = placement_view(self.gd)  # (g, 12) view of gd.oMg, None: read .homogeneous
        self._raw_oMg_checked = False
        self._all = np.ones(len(self._results), np.bool_)
        self._all_key = self._all.tobytes()
        raw = result_view(self.gd)  # (view, columns of d, n, p1) of gd.distanceResults, None: the bindings
        self._raw_res, self._raw_cols = (None, (0, 0, 0)) if raw is None else (raw[0], raw[1:])
        self._raw_res_checked = False
        self._p_scratch, self._read_scratch = np.empty((len(self._results), 3)), np.empty(len(self._results), np.bool_)
        self._moving_views = [object_placement_view(self.gm, gid) for gid, _ in self._moving]
        self._moving_R: dict[int, Any] = {}  # the rotation array last written through each view
        #: per geometry its parent joint (g,) and object placement M_g (g, 12) (rotation column-major, then the
        #: translation [m]; the moving shapes' rows at the time of :meth:`place_moving`): oMg = oMi[joint] M_g
        self.geom_joint = np.array([int(o.parentJoint) for o in self._objects], np.int64)
        self.local = np.array([np.r_[np.asarray(o.placement.rotation).T.reshape(9), o.placement.translation]
                               for o in self._objects]).reshape(-1, 12)

    def _add(self, name: str, joint: int, frame: int, placement: pin.SE3, geometry: Any) -> int:
        gid = self.gm.addGeometryObject(pin.GeometryObject(name, joint, frame, placement, geometry))
        self._index[name] = int(gid)
        self._joint[name] = joint
        return int(gid)

    def joint(self, name: str) -> int:
        return self._joint[name]

    def geometry(self, name: str) -> Any:
        return self.gm.geometryObjects[self._index[name]].geometry

    def update(self, data: pin.Data, t: float = 0.0) -> None:
        """Geometry placements at the kinematics' configuration and time t (the moving shapes' poses are set
        once per t, :meth:`place_moving`)."""
        self.place_moving(t)
        pin.updateGeometryPlacements(self.robot.model, data, self.gm, self.gd)

    def place_moving(self, t: float) -> None:
        """The moving shapes' object placements at time t [s] (once per t), in the GeometryModel and in
        :attr:`local` (the robot geometries' rows there are constant)."""
        if self._moving and t != self._placed_t:
            for (gid, shape), view in zip(self._moving, self._moving_views):
                if view is None:
                    M = shape.placement(t)
                    self._objects[gid].placement = M
                    self.local[gid, :9] = np.asarray(M.rotation).T.reshape(9)
                    self.local[gid, 9:] = M.translation
                else:  # (the same doubles, written through the view of the object's placement)
                    R, p = shape.pose_arrays(t)
                    if R is not self._moving_R.get(gid):  # (a point obstacle's rotation: one array, written once)
                        view[:9] = self.local[gid, :9] = R.T.reshape(9)
                        self._moving_R[gid] = R
                    view[9:] = self.local[gid, 9:] = p
            self._placed_t = t

    def compute(self, data: pin.Data, t: float = 0.0, active: np.ndarray | None = None,
                placed: bool = False, witness: np.ndarray | None = None,
                keep_activation: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signed distances (k,), witness points on body 1 (k, 3) and normals (k, 3) of the ``active``
        pairs (default all; the other entries are left uninitialised). ``placed``: update() was called.
        ``witness`` (k,) bool: read the witness points and normals of these pairs only (the others NaN).
        ``keep_activation``: the pairs active in coal's GeometryData before the query are active again after it
        (a query for the logs between control steps leaves the step's pairs as the step set them: the next step
        then sends no activation)."""
        if not placed:
            self.update(data, t)
        before = self.mask.copy() if keep_activation else None
        d, p1, n, read = self.query(active, witness)
        if before is not None:
            self._activate(before)
        if witness is not None:
            p1[~read] = np.nan
            n[~read] = np.nan
        return d, p1, n

    def query(self, active: np.ndarray | None, witness: np.ndarray | None = None,
              within: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """coal's queries at the last :meth:`update`: signed distances (k,) [m] of the ``active`` pairs (None: all),
        witness points on body 1 (k, 3) and normals (k, 3) of those in ``witness`` (None: all queried) whose
        distance is not beyond ``within`` [m] (None: no limit; a NaN distance is read). Entries not queried / not
        read are left uninitialised; returns (d, p1, n, read (k,) bool)."""
        self.compute_active(active)
        return self.read(active, witness, within)

    def read(self, active: np.ndarray | None, witness: np.ndarray | None = None,
             within: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The results of the last :meth:`compute_active` (arguments and returns of :meth:`query`): through the
        results view once it has been checked, else through the bindings (checking the view on the way)."""
        k = len(self._results)
        d, p1, n = np.empty(k), np.empty((k, 3)), np.empty((k, 3))
        read = np.zeros(k, bool)
        limit = np.inf if within is None else float(within)
        if self._raw_res is not None:
            read_results(self._raw_res, *self._raw_cols, self._all if active is None else active,
                         self._all if witness is None else witness, limit, d, p1, n, read)
            if self._raw_res_checked:
                return d, p1, n, read
        rows: Any = range(k) if active is None else np.flatnonzero(active).tolist()
        if self._raw_res is not None and self._check_results(d, p1, n, read, rows):
            return d, p1, n, read
        results = self._results
        wanted = None if witness is None else witness.tolist()
        for i in rows:
            r = results[i]
            x = d[i] = r.min_distance
            if (wanted is None or wanted[i]) and not x > limit:
                read[i] = True
                p1[i] = r.getNearestPoint1()
                n[i] = r.normal
        return d, p1, n, read

    def compute_active(self, active: np.ndarray | None) -> None:
        """coal's queries of the ``active`` pairs (k,) bool (None: all) at the last :meth:`update`, into the results."""
        if active is None:
            if not self._all_active:
                self._activate(self._all)
        else:
            self._activate(active)
        pin.computeDistances(self.gm, self.gd)

    def compute_distances(self, active: np.ndarray) -> np.ndarray:
        """Signed distances (k,) [m] of the ``active`` pairs at the last :meth:`update` (the other entries are
        left uninitialised); no witness point is read."""
        self.compute_active(active)
        d = np.empty(len(self._results))
        if self._raw_res_checked:
            read_results(self._raw_res, *self._raw_cols, active, ~self._all, 0.0, d, self._p_scratch,
                         self._p_scratch, self._read_scratch)
            return d
        results = self._results
        for i in np.flatnonzero(active).tolist():
            d[i] = results[i].min_distance
        return d

    def _check_results(self, d: np.ndarray, p1: np.ndarray, n: np.ndarray, read: np.ndarray, rows: Any) -> bool:
        """Whether the results view gave exactly the bindings' values at the ``rows`` read (the first query that
        reads any; a view that differs is dropped). Checked at a real query: an extra query would not do, coal's
        results depend slightly (~1e-10 m) on the query before (GJK's support hints)."""
        results = self._results
        same, compared = True, 0
        for i in rows:
            compared += 1
            r = results[i]
            x = r.min_distance
            same &= d[i] == x or (x != x and d[i] != d[i])
            if read[i]:
                same &= bool(np.array_equal(p1[i], r.getNearestPoint1(), equal_nan=True)
                             and np.array_equal(n[i], r.normal, equal_nan=True))
        self._raw_res_checked = same and compared > 0
        if not same:
            self._raw_res = None
        return same

    def _activate(self, active: np.ndarray) -> None:
        """Activate exactly the pairs ``active`` (k,) bool in coal's GeometryData (unchanged masks are not re-sent)."""
        key = np.asarray(active, bool).tobytes()
        if key == self._active_key:
            return
        all_active = key == self._all_key
        if not (self._all_active and all_active):
            changed = np.flatnonzero(active != self.mask)  # (mask: the pairs active in self.gd, as sent)
            if len(changed) <= _TOGGLE_MAX:  # a few pairs: one call each (~0.3 µs) instead of the whole map (~8 µs)
                gd = self.gd
                for i in changed.tolist():
                    if active[i]:
                        gd.activateCollisionPair(i)
                    else:
                        gd.deactivateCollisionPair(i)
            else:
                M = np.zeros((self._ngeom, self._ngeom), bool)
                M[self._upper[active, 0], self._upper[active, 1]] = True
                self.gd.setActiveCollisionPairs(self.gm, M, True)
        self._all_active, self._active_key = all_active, key
        self.mask[:] = active

    def view_usable(self, data: pin.Data, t: float) -> bool:
        """Whether the zero-copy placements view can be written and read: checked once, at the first call, against
        the bindings after :meth:`update` (``data``: Pinocchio's at the kinematics' q); a view that differs is
        dropped (False from then on)."""
        if not self._raw_oMg_checked and self._raw_oMg is not None:
            self.update(data, t)
            self.placements()
        return self._raw_oMg is not None

    def placements(self) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (g, 3, 3) and translations (g, 3) of all geometries at the last compute (fresh)."""
        if self._raw_oMg is not None:
            R, pos = unpack_placements(self._raw_oMg)
            if self._raw_oMg_checked:
                return R, pos
            H = np.array([M.homogeneous for M in self._oMg])  # (first call: the view must give the same)
            self._raw_oMg_checked = bool(np.array_equal(R, H[:, :3, :3]) and np.array_equal(pos, H[:, :3, 3]))
            if self._raw_oMg_checked:
                return R, pos
            self._raw_oMg = None
        H = np.array([M.homogeneous for M in self._oMg])
        return np.ascontiguousarray(H[:, :3, :3]), np.ascontiguousarray(H[:, :3, 3])
