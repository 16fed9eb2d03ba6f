"""Exact collision checks on the real geometry (robot meshes, environment meshes/shapes).

:class:`CollisionChecker` is built once per scene and queried every step (the experiment
runner's "collided" metric). It uses the robot's *mesh* collision model (not the hulls used
for distances) with its SRDF-filtered active pairs, plus every robot geometry against every
environment shape (its ``collision_geometry``: the mesh itself for mesh shapes). Cost without the
broad phase below, on the example-robot-data robots at q0: ~0.1 ms (UR5, 17 pairs) to ~0.9 ms (Talos,
883 pairs).

A broad phase skips the pairs that cannot touch: each geometry's bounding sphere (coal's local AABB, its
centre and the radius of the sphere around it) placed in the world; a pair whose spheres are farther apart
than the margin is not queried (an exact skip: such a pair is not in collision). Unbounded shapes (planes,
half-spaces) are always queried. In the runner's loop (talos_upper_body, 806 pairs, cup_on_table_velocity) a
check went from 369 to 79 µs (median, same states), on Talos (935 pairs, multicontact_table) from 906 to 333 µs;
the runner's control step after it also got faster, because the full query left the caches cold.

Limitation: coal meshes are triangle surfaces, so a body lying entirely *inside* a link mesh
(no triangle crossed) is not reported. ``geometry="hull"`` checks the convex hulls instead:
conservative (containment is caught, near-misses in concave regions are reported too).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Sequence
from typing import Literal, NamedTuple

import numpy as np
import pinocchio as pin

from wbcvfi.errors import ShapeError, WbcvfiError
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots.robot import Robot
from wbcvfi.vfi.geometry_pairs import PairExcludedWarning
from wbcvfi.vfi.geometry_raw import placement_view
from wbcvfi.vfi.geometry_step import _placements_broad
from wbcvfi.vfi.geometry_shapes import EnvironmentShape, convex_hull

__all__ = ["Collision", "CollisionChecker", "check_collisions"]


class Collision(NamedTuple):
    """A pair in collision: geometry names and ``kind`` ("self" or "environment")."""

    geom1: str
    geom2: str
    kind: str


def _bounding_spheres(gm: pin.GeometryModel) -> tuple[np.ndarray, np.ndarray]:
    """Local bounding sphere (centre (g, 3), radius (g,) [m]) of each geometry: coal's local AABB, the sphere
    around it; unbounded shapes get centre 0 and an infinite radius."""
    objs = list(gm.geometryObjects)
    centre, radius = np.zeros((len(objs), 3)), np.full(len(objs), np.inf)
    for i, obj in enumerate(objs):
        geom = obj.geometry
        geom.computeLocalAABB()
        c, r = np.asarray(geom.aabb_center, float), float(geom.aabb_radius)
        if np.isfinite(r) and np.all(np.isfinite(c)) and np.abs(c).max() < 1e6:
            centre[i], radius[i] = c, r
    return centre, radius


class CollisionChecker:
    """Which pairs collide, on the exact geometry, at a configuration and time.

    Args:
        robot: robot with its mesh collision model and active (SRDF-filtered) pairs.
        environment: environment shapes (checked against every robot geometry).
        self_collision: check the robot's active self pairs.
        margin: report pairs closer than this (m; coal's security margin), 0 = touching.
        exclude_reference_collisions: robot pairs already in collision at ``robot.q0`` are
            excluded (listed in :attr:`excluded`, with a :class:`PairExcludedWarning`).
        geometry: ``"mesh"`` (exact surfaces; default) or ``"hull"`` (convex hulls of robot meshes
            and the environment's distance geometry: conservative).
    """

    def __init__(self, robot: Robot, environment: Iterable[EnvironmentShape] = (), *, self_collision: bool = True,
                 margin: float = 0.0, exclude_reference_collisions: bool = True,
                 geometry: Literal["mesh", "hull"] = "mesh") -> None:
        if geometry not in ("mesh", "hull"):
            raise WbcvfiError(f"geometry must be 'mesh' or 'hull', got {geometry!r}")
        self.robot, self.geometry = robot, geometry
        self.environment = list(environment)
        self.gm = pin.GeometryModel()
        robot_objs = list(robot.collision_model.geometryObjects)
        for g in robot_objs:
            obj = pin.GeometryObject(g)
            if geometry == "hull":
                obj.geometry = convex_hull(g.geometry)
            self.gm.addGeometryObject(obj)
        self._moving: list[tuple[int, EnvironmentShape]] = []
        env_ids = []
        for shape in self.environment:
            exact = shape.collision_geometry if geometry == "mesh" else shape.geometry
            obj = pin.GeometryObject(shape.name, 0, 0, shape.placement(0.0), exact)
            gid = int(self.gm.addGeometryObject(obj))
            env_ids.append(gid)
            if shape.moving:
                self._moving.append((gid, shape))
        pairs: list[tuple[int, int, str]] = []
        if self_collision:
            pairs += [(int(p.first), int(p.second), "self") for p in robot.collision_model.collisionPairs]
        pairs += [(i, e, "environment") for e in env_ids for i in range(len(robot_objs))]
        self.excluded: dict[tuple[str, str], str] = {}
        if exclude_reference_collisions and self_collision:
            pairs = self._drop_reference(pairs)
        for i, j, _ in pairs:
            self.gm.addCollisionPair(pin.CollisionPair(i, j))
        self._kinds = [kind for _, _, kind in pairs]
        names = [o.name for o in self.gm.geometryObjects]
        self.pairs = [(names[i], names[j]) for i, j, _ in pairs]
        self.gd = pin.GeometryData(self.gm)
        for req in self.gd.collisionRequests:
            req.security_margin = float(margin)
        self._results = list(self.gd.collisionResults)
        self._objects = list(self.gm.geometryObjects)
        self._data = robot.model.createData()
        self.margin = float(margin)
        # broad phase: pair tables, local bounding spheres, the placements view (checked at the first check)
        cps = list(self.gm.collisionPairs)
        g, k = len(self._objects), len(cps)
        centre, radius = _bounding_spheres(self.gm)
        # the distance pairs' lower-bound kernel (BroadPhase) on the spheres alone: kind 0 (no box or half-space
        # refinement) and no oriented boxes (box_half < 0), so a half-space or plane is always queried
        pg = np.array([[int(c.first), int(c.second)] for c in cps], np.int64).reshape(k, 2)
        self._tables = (centre, radius, np.zeros(g, np.int64), np.zeros((g, 3)), np.zeros((g, 4)),
                        np.full((g, 3), -1.0), pg)
        self._scratch = (np.empty((g, 3, 3)), np.empty((g, 3)), np.empty(k))  # (R, pos, lower bounds)
        self._view = placement_view(self.gd) if k else None
        self._view_checked = False
        self._active = np.ones(k, bool)  # (GeometryData's pairs start active)
        self._near = np.empty(k, bool)
        self.last_queried = k  # pairs queried by coal at the last check

    def _drop_reference(self, pairs: list[tuple[int, int, str]]) -> list[tuple[int, int, str]]:
        probe = CollisionChecker(self.robot, (), exclude_reference_collisions=False, geometry=self.geometry)
        hits = {(c.geom1, c.geom2) for c in probe.check(self.robot.q0)}
        if not hits:
            return pairs
        names = [o.name for o in self.gm.geometryObjects]
        for a, b in sorted(hits):
            self.excluded[(a, b)] = "in collision at q0"
        warnings.warn(f"CollisionChecker: {len(hits)} self pair(s) collide at q0 and are not checked: {sorted(hits)}",
                      PairExcludedWarning, stacklevel=3)
        return [p for p in pairs if p[2] != "self" or (names[p[0]], names[p[1]]) not in hits]

    def check(self, q: np.ndarray | Kinematics, t: float = 0.0) -> list[Collision]:
        """Pairs in collision at configuration ``q`` (nq,) — or a :class:`Kinematics` updated at q — and time t."""
        if isinstance(q, Kinematics):
            if q.q is None:
                raise WbcvfiError("Kinematics.update(q) must be called before a collision check")
            data = q.data
        else:
            q = np.asarray(q, dtype=float)
            if q.shape != (self.robot.nq,):
                raise ShapeError(f"q must have shape ({self.robot.nq},), got {q.shape}")
            data = self._data
            pin.forwardKinematics(self.robot.model, data, q)
        for gid, shape in self._moving:
            self._objects[gid].placement = shape.placement(t)
        pin.updateGeometryPlacements(self.robot.model, data, self.gm, self.gd)
        self._broad_phase()
        if not pin.computeCollisions(self.gm, self.gd, False):
            return []
        active = self._active  # (the skipped pairs' results are stale: not read)
        return [Collision(self.pairs[k][0], self.pairs[k][1], self._kinds[k]) for k in np.flatnonzero(active).tolist()
                if self._results[k].isCollision()]

    def _broad_phase(self) -> None:
        """Activate in the GeometryData exactly the pairs whose bounding spheres are within the margin."""
        view = self._view
        if view is None:
            return
        if not self._view_checked:  # the placements view against the bindings, once
            same = all(np.array_equal(view[i, :9].reshape(3, 3, order="F"), M.rotation)
                       and np.array_equal(view[i, 9:], M.translation) for i, M in enumerate(self.gd.oMg))
            self._view_checked = True
            if not same:
                self._view = None
                return
        near = self._near
        changed, n_on = _placements_broad(view, *self._tables, self.margin, True, self._active, *self._scratch, near)
        if changed:
            for k in np.flatnonzero(near != self._active).tolist():
                if near[k]:
                    self.gd.activateCollisionPair(k)
                else:
                    self.gd.deactivateCollisionPair(k)
        self._active, self._near = near, self._active
        self.last_queried = int(n_on)

    def __len__(self) -> int:
        return len(self.pairs)


def check_collisions(robot: Robot, q: np.ndarray, environment: Sequence[EnvironmentShape] = (), t: float = 0.0,
                     **options: object) -> list[Collision]:
    """One-off :meth:`CollisionChecker.check` (builds the checker; build it once in a loop)."""
    return CollisionChecker(robot, environment, **options).check(q, t)  # type: ignore[arg-type]
