"""Environment shapes for coal-backed distances, pose handling, and the convex-hull cache.

An :class:`EnvironmentShape` is a rigid body of the scene (not of the robot): a coal geometry
used for distance queries (convex: sphere, capsule, box, cylinder, halfspace, plane, or the
convex hull of a mesh), the exact geometry used for collision checks (the mesh itself for a
mesh), and a pose that is either static or a function of time ``t`` (s).

Velocities and accelerations of a moving shape are taken analytically from a point obstacle of
:mod:`wbcvfi.vfi.obstacles` (translation only), or else obtained by central finite differences
of its pose function with step ``fd_step`` (default 1e-4 s: truncation error ~ h² |x⁽⁴⁾| / 12,
round-off ~ 1e-16 |x| / h², i.e. about 1e-8 m/s² for motions of order 1 m and 1 s).

Units: m, s, rad. Poses map shape-local coordinates to world coordinates.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from wbcvfi.dq import algebra as dqa
from wbcvfi.errors import ShapeError, UnknownNameError

__all__ = [
    "SHAPE_TYPES",
    "EnvironmentShape",
    "PoseLike",
    "as_se3",
    "box",
    "capsule",
    "convex_hull",
    "cylinder",
    "halfspace",
    "mesh",
    "plane",
    "shape_from_spec",
    "sphere",
]

#: A pose: ``pinocchio.SE3``, a 4x4 homogeneous matrix, a translation (3,) [m], a unit DQ (8,),
#: or a tuple (R (3, 3), p (3,)).
PoseLike = pin.SE3 | np.ndarray | Sequence[float] | tuple

#: Default finite-difference step (s) for the velocity/acceleration of moving shapes.
DEFAULT_FD_STEP = 1e-4
_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False  # (shared zero motion of static shapes)
_EYE3 = np.eye(3)
_EYE3.flags.writeable = False


def as_se3(pose: Any) -> pin.SE3:
    """Convert a :data:`PoseLike` into a ``pinocchio.SE3`` (``None`` gives the identity)."""
    if pose is None:
        return pin.SE3.Identity()
    if isinstance(pose, pin.SE3):
        return pose
    if isinstance(pose, tuple) and len(pose) == 2:
        R, p = (np.asarray(a, dtype=float) for a in pose)
        if R.shape != (3, 3) or p.shape != (3,):
            raise ShapeError(f"pose tuple must be (R (3, 3), p (3,)), got shapes {R.shape}, {p.shape}")
        return pin.SE3(R, p)
    a = np.asarray(pose, dtype=float)
    if a.shape == (3,):
        return pin.SE3(np.eye(3), a)
    if a.shape == (4, 4):
        return pin.SE3(a[:3, :3].copy(), a[:3, 3].copy())
    if a.shape == (8,):
        return dqa.to_se3(a)
    raise ShapeError(f"pose must be SE3, 4x4, translation (3,), unit DQ (8,) or (R, p); got shape {a.shape}")


def _vertices_key(vertices: np.ndarray) -> bytes:
    return hashlib.sha1(np.ascontiguousarray(vertices, dtype=float).tobytes()).digest()


_HULL_CACHE: dict[bytes, coal.ConvexBase] = {}


def convex_hull(geometry: coal.CollisionGeometry) -> coal.CollisionGeometry:
    """The convex hull (in the geometry's own frame) of a coal BVH mesh; other shapes unchanged.

    Hulls are built once with qhull (``BVHModel.buildConvexHull``, triangles kept so that GJK
    can hill-climb the support function) and cached by the mesh's vertex content, so robots
    sharing meshes (the Talos variants) and repeated :class:`~wbcvfi.vfi.geometry.CollisionPairs`
    constructions reuse them. The hull contains the mesh: hull distances are lower bounds of
    mesh distances.
    """
    if not isinstance(geometry, coal.BVHModelBase):
        return geometry
    key = _vertices_key(geometry.vertices())
    hull = _HULL_CACHE.get(key)
    if hull is None:
        g = geometry.clone()
        g.buildConvexHull(True, "Qt")  # its bool return is not a success flag; check the hull itself
        if g.convex is None or g.convex.num_points < 4:
            raise ShapeError("coal could not build the convex hull of a mesh")
        hull = _HULL_CACHE[key] = g.convex
    return hull


@dataclass(eq=False)
class EnvironmentShape:
    """A rigid environment body: distance geometry, exact collision geometry, static or moving pose.

    Attributes:
        name: unique name (row names are ``coal:<robot geometry>|<name>``).
        geometry: convex coal geometry used for distances.
        pose: a :data:`PoseLike` (static), a callable ``t -> PoseLike`` (moving; derivatives by
            finite differences), or a point obstacle of :mod:`wbcvfi.vfi.obstacles` (anything with
            ``state(t)`` returning a point state: pure translation with its analytic derivatives).
        collision_geometry: geometry for :func:`~wbcvfi.vfi.geometry.check_collisions`
            (``None``: same as ``geometry``; the mesh itself for :func:`mesh`).
        fd_step: finite-difference step (s) for the motion of a moving shape.
    """

    name: str
    geometry: coal.CollisionGeometry
    pose: Any = None
    collision_geometry: coal.CollisionGeometry | None = None
    fd_step: float = DEFAULT_FD_STEP
    _static: pin.SE3 | None = field(default=None, init=False, repr=False)
    _last_placement: tuple[float, pin.SE3] | None = field(default=None, init=False, repr=False)
    _last_position: tuple[float, np.ndarray] | None = field(default=None, init=False, repr=False)
    _last_state: tuple[float, Any] | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ShapeError("EnvironmentShape.name must be a non-empty string")
        if not self.moving:
            self._static = as_se3(self.pose)
        if self.collision_geometry is None:
            self.collision_geometry = self.geometry
        if not self.fd_step > 0:
            raise ShapeError(f"fd_step must be > 0 s, got {self.fd_step}")

    @property
    def moving(self) -> bool:
        """True if the pose is a function of time (a callable, or a point obstacle with ``state(t)``)."""
        return callable(self.pose) or hasattr(self.pose, "state")

    def _point_state(self, t: float) -> Any:
        t = float(t)
        last = self._last_state
        if last is not None and last[0] == t:  # (placement, pose_arrays and uniform_motion read it at each step)
            return last[1]
        st = self.pose.state(t)
        if getattr(st, "kind", None) != "point":
            raise ShapeError(f"shape {self.name!r}: an obstacle pose must be a point obstacle, got {st!r}")
        self._last_state = (t, st)
        return st

    def placement(self, t: float = 0.0) -> pin.SE3:
        """World pose of the shape at time ``t`` (s) (the last one is kept: a control step reads it several times;
        do not modify the returned pose)."""
        if self._static is not None:
            return self._static
        t = float(t)
        last = self._last_placement
        if last is not None and last[0] == t:
            return last[1]
        if hasattr(self.pose, "state"):
            M = pin.SE3(_EYE3, self._point_state(t).value[1:4])
        else:
            M = as_se3(self.pose(t))
        self._last_placement = (t, M)
        return M

    def pose_arrays(self, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(rotation (3, 3), translation (3,) [m]) of :meth:`placement` at time ``t`` (s), the same values; a
        translating point obstacle's without building its ``pin.SE3`` (do not modify them)."""
        if self._static is None and hasattr(self.pose, "state"):
            t = float(t)
            last = self._last_position
            if last is None or last[0] != t:
                last = self._last_position = (t, np.asarray(self._point_state(t).value[1:4], dtype=float))
            return _EYE3, last[1]
        M = self.placement(t)
        return M.rotation, M.translation

    def uniform_motion(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(velocity (3,) [m/s], acceleration (3,) [m/s²], angular velocity (3,) [rad/s]) shared by all the shape's
        material points at time ``t`` (s), in the world frame: zeros for a static shape, the analytic derivatives
        of a translating point obstacle; None for a pose function (it may rotate: see :meth:`motion`)."""
        if not self.moving:
            return _ZERO3, _ZERO3, _ZERO3
        if hasattr(self.pose, "state"):  # translating point obstacle: analytic derivatives
            st = self._point_state(t)
            return np.asarray(st.dot)[1:4], np.asarray(st.ddot)[1:4], _ZERO3
        return None

    def motion(self, t: float, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Motion of the shape's material points currently at ``points`` (k, 3) [m], at time ``t``.

        Returns velocities (k, 3) [m/s], accelerations (k, 3) [m/s²] of those material points and
        the angular velocity (3,) [rad/s], all in the world frame (zeros for a static shape),
        by central differences of the pose function with step :attr:`fd_step`.
        """
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        uniform = self.uniform_motion(t)
        if uniform is not None:
            ones = np.ones((len(points), 1))
            return ones * uniform[0], ones * uniform[1], uniform[2].copy()
        h = self.fd_step
        M0, Mm, Mp = (self.placement(t + s) for s in (0.0, -h, h))
        R0, p0 = np.asarray(M0.rotation), np.asarray(M0.translation)
        local = (points - p0) @ R0  # R0^T (x - p0), row-wise
        Xm = local @ np.asarray(Mm.rotation).T + np.asarray(Mm.translation)
        Xp = local @ np.asarray(Mp.rotation).T + np.asarray(Mp.translation)
        v = (Xp - Xm) / (2 * h)
        a = (Xp - 2 * points + Xm) / (h * h)
        W = (np.asarray(Mp.rotation) - np.asarray(Mm.rotation)) / (2 * h) @ R0.T  # R_dot R^T (skew)
        omega = 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])
        return v, a, omega


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not value > 0:
        raise ShapeError(f"{name} must be > 0 m, got {value}")
    return value


def sphere(name: str, radius: float, pose: Any = None, **kw: Any) -> EnvironmentShape:
    """Sphere of ``radius`` (m) centred at the pose's origin."""
    return EnvironmentShape(name, coal.Sphere(_positive("radius", radius)), pose, **kw)


def capsule(name: str, radius: float, length: float, pose: Any = None, **kw: Any) -> EnvironmentShape:
    """Capsule: segment of ``length`` (m) along the local z axis, centred, swept by ``radius`` (m)."""
    return EnvironmentShape(name, coal.Capsule(_positive("radius", radius), _positive("length", length)), pose, **kw)


def box(name: str, size: Sequence[float], pose: Any = None, **kw: Any) -> EnvironmentShape:
    """Box with full side lengths ``size`` (3,) [m], centred at the pose's origin."""
    s = np.asarray(size, dtype=float)
    if s.shape != (3,):
        raise ShapeError(f"box size must have shape (3,), got {s.shape}")
    return EnvironmentShape(name, coal.Box(*(_positive("box side", x) for x in s)), pose, **kw)


def cylinder(name: str, radius: float, length: float, pose: Any = None, **kw: Any) -> EnvironmentShape:
    """Cylinder of ``radius`` and ``length`` (m) along the local z axis, centred."""
    return EnvironmentShape(name, coal.Cylinder(_positive("radius", radius), _positive("length", length)), pose, **kw)


def _unit_normal(normal: Sequence[float]) -> np.ndarray:
    n = np.asarray(normal, dtype=float)
    if n.shape != (3,) or not np.linalg.norm(n) > 0:
        raise ShapeError(f"normal must be a non-zero vector (3,), got {normal!r}")
    return n / np.linalg.norm(n)


def halfspace(name: str, normal: Sequence[float], offset: float = 0.0, pose: Any = None, **kw: Any) -> EnvironmentShape:
    """Solid halfspace {x : n·x <= offset} (local frame); ``normal`` points into free space.

    Distances are signed: negative when the robot geometry penetrates the solid side.
    """
    return EnvironmentShape(name, coal.Halfspace(_unit_normal(normal), float(offset)), pose, **kw)


def plane(name: str, normal: Sequence[float], offset: float = 0.0, pose: Any = None, **kw: Any) -> EnvironmentShape:
    """Infinitely thin two-sided plane {x : n·x = offset}; distances are unsigned (use
    :func:`halfspace` for a solid side)."""
    return EnvironmentShape(name, coal.Plane(_unit_normal(normal), float(offset)), pose, **kw)


def _bvh_from_arrays(vertices: np.ndarray, triangles: np.ndarray | None) -> coal.BVHModelOBBRSS:
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 4:
        raise ShapeError(f"mesh vertices must have shape (N >= 4, 3), got {v.shape}")
    tri = None
    if triangles is not None:
        tri = np.asarray(triangles, dtype=np.int64)
        if tri.ndim != 2 or tri.shape[1] != 3 or tri.min() < 0 or tri.max() >= v.shape[0]:
            raise ShapeError(f"mesh triangles must be (M, 3) indices into {v.shape[0]} vertices")
    m = coal.BVHModelOBBRSS()
    m.beginModel(0 if tri is None else len(tri), len(v))
    m.addVertices(v)
    if tri is not None:
        m.addTriangles(tri)
    m.endModel()
    return m


def mesh(name: str, source: str | np.ndarray | tuple, scale: Sequence[float] | float = 1.0, pose: Any = None,
         **kw: Any) -> EnvironmentShape:
    """Mesh body: ``source`` is a mesh file path, vertices (N, 3) [m], or (vertices, triangles).

    Distances use the mesh's convex hull (a lower bound of the true distance; decompose a
    non-convex body into convex parts to be less conservative); collision checks use the mesh
    (triangles required for that; a point cloud is checked as its hull).
    """
    s = np.broadcast_to(np.asarray(scale, dtype=float), (3,)).copy()
    if isinstance(source, str):
        bvh = coal.MeshLoader().load(source, s)
    elif isinstance(source, tuple):
        bvh = _bvh_from_arrays(np.asarray(source[0]) * s, source[1])
    else:
        bvh = _bvh_from_arrays(np.asarray(source) * s, None)
    hull = convex_hull(bvh)
    exact = bvh if bvh.num_tris > 0 else hull
    return EnvironmentShape(name, hull, pose, collision_geometry=exact, **kw)


SHAPE_TYPES: dict[str, Callable[..., EnvironmentShape]] = {
    "sphere": sphere, "capsule": capsule, "box": box, "cylinder": cylinder,
    "halfspace": halfspace, "plane": plane, "mesh": mesh,
}


def shape_from_spec(spec: Mapping[str, Any], pose: Any = None) -> EnvironmentShape:
    """Build a shape from a mapping, e.g. ``{"name": "ball", "type": "sphere", "radius": 0.1,
    "position": [0.2, 0.3, 0.8]}``; ``pose`` (or a callable of t) overrides ``position``/``pose``.

    Keys besides ``name``/``type``/``position``/``pose`` are the constructor's arguments.
    """
    spec = dict(spec)
    kind = spec.pop("type", None)
    if kind not in SHAPE_TYPES:
        raise UnknownNameError("environment shape type", kind, SHAPE_TYPES)
    name = spec.pop("name", None)
    position, static_pose = spec.pop("position", None), spec.pop("pose", None)
    if pose is None:
        pose = static_pose if static_pose is not None else position
    return SHAPE_TYPES[kind](name, pose=pose, **spec)
