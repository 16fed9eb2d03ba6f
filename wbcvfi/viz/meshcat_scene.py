"""Meshcat scene building shared by static replays (:mod:`wbcvfi.viz.replay`) and live sessions.

Scene tree (identical in ``replay.html`` and in the live viewer; toggle any node in the
viewer's "Open Controls -> Scene" panel)::

    /meshcat/wbcvfi/<case>/                       one group per case (offset when side by side)
        robot/<joint>/<geometry>/<object>         geometry, fixed in its parent joint's frame
        env/<name>/<object>                       environment objects of that case
        label/<object>                            the case name, floating above the robot

Only joint nodes move (one transform per joint, not per geometry), which keeps live updates
and replay animations small. Meshes are sent as indexed triangle buffers built from the
meshes Pinocchio already loaded (float32 vertices, 16-bit indices where possible), which is
3-4 times smaller than embedding the original Collada/STL files.

Environment objects are plain dicts (see :func:`env_object`)::

    {"name": "obstacle", "type": "sphere", "size": 0.05, "pose": [x, y, z],
     "trajectory": {"t": (T,), "pose": (T, 3 | 7 | 8) or (T, 4, 4)},   # optional
     "color": [r, g, b] or [r, g, b, a], "opacity": 0.5}                  # optional

Tolerated too: ``"radius"`` for a sphere's size, ``"kind"`` for ``"type"``, ``"position"``
for ``"pose"``, and a flat trajectory ``{"t": (T,), "positions" | "poses": ...}``.

Poses may be a position (3,), ``[x, y, z, qx, qy, qz, qw]`` (Pinocchio XYZQUAT), a unit dual
quaternion (8,) (the thesis convention, :mod:`wbcvfi.dq`) or a 4x4 homogeneous matrix.
Sizes: sphere radius; box full edge lengths ``[lx, ly, lz]``; cylinder ``[radius, length]``
along its z axis; plane ``[lx, ly]`` (drawn as a thin slab whose normal is the pose z axis,
or given by ``"normal"`` and ``"offset"`` d = <p, n> as a DQ plane n + eps d).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
import umsgpack

from wbcvfi import dq
from wbcvfi.errors import ConfigError, check_shape
from wbcvfi.robots import Robot
from wbcvfi.viz import case_color

GeometryKind = Literal["visual", "collision"]
Layout = Literal["side_by_side", "overlay"]

#: Root of everything wbcvfi draws, below meshcat's own "/meshcat".
SCENE_ROOT = "wbcvfi"
# obstacles are neutral (grey, wood); red is kept for contact (replays turn what touches red)
_DEFAULT_ENV_COLORS = {"sphere": (0.55, 0.55, 0.57, 0.95), "box": (0.6, 0.45, 0.3, 1.0),
                       "cylinder": (0.55, 0.55, 0.57, 0.95), "plane": (0.7, 0.7, 0.72, 0.5)}
CAMERA_FOV = 40.0  # deg, vertical field of view (meshcat's default 75 distorts side-by-side cases)
_PLANE_THICKNESS = 0.004  # m, visual thickness of a plane slab
_EXT_FLOAT32, _EXT_UINT16, _EXT_UINT32 = 0x17, 0x14, 0x16  # msgpack-lite typed-array codes


def _rgb(color: str | Sequence[float]) -> np.ndarray:
    """``"#rrggbb"`` or an RGB(A) sequence in [0, 1] -> RGB array."""
    if isinstance(color, str):
        return np.array([int(color.lstrip("#")[i:i + 2], 16) / 255 for i in (0, 2, 4)])
    return np.asarray(color, dtype=float)[:3]


def _hex_int(rgb: Sequence[float]) -> int:
    r, g, b = (int(round(255 * float(np.clip(c, 0, 1)))) for c in rgb[:3])
    return (r << 16) + (g << 8) + b


def _material(rgba: Sequence[float]) -> mg.MeshPhongMaterial:
    opacity = float(rgba[3]) if len(rgba) > 3 else 1.0
    return mg.MeshPhongMaterial(color=_hex_int(rgba), opacity=opacity, transparent=opacity < 1.0)


def node_name(name: str) -> str:
    """A meshcat path component for ``name`` ("/" separates path levels)."""
    return str(name).replace("/", "_") or "_"


# --------------------------------------------------------------------------------- geometry
class IndexedMesh(mg.Geometry):
    """Triangle mesh as a three.js indexed ``BufferGeometry`` (normals computed by the viewer)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        super().__init__()
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float32)
        small = len(self.vertices) < 2 ** 16
        self.faces = np.ascontiguousarray(faces, dtype=np.uint16 if small else np.uint32)

    def lower(self, object_data: Any) -> dict[str, Any]:
        """three.js JSON of the geometry, arrays as msgpack typed-array extensions."""
        index_code, index_type = ((_EXT_UINT16, "Uint16Array") if self.faces.dtype == np.uint16
                                  else (_EXT_UINT32, "Uint32Array"))
        return {"uuid": self.uuid, "type": "BufferGeometry", "data": {
            "attributes": {"position": {"itemSize": 3, "type": "Float32Array", "normalized": False,
                                        "array": umsgpack.Ext(_EXT_FLOAT32, self.vertices.tobytes())}},
            "index": {"itemSize": 1, "type": index_type, "normalized": False,
                      "array": umsgpack.Ext(index_code, self.faces.tobytes())}}}


def geometry_model(robot: Robot, geometry: GeometryKind) -> pin.GeometryModel:
    """The robot's visual or collision geometry model."""
    if geometry not in ("visual", "collision"):
        raise ConfigError(f"geometry must be 'visual' or 'collision', got {geometry!r}")
    return robot.visual_model if geometry == "visual" else robot.collision_model


#: (mesh path, scale, sizes) -> (vertices, faces): the same file at the same scale is the same mesh.
_MESH_CACHE: dict[tuple[Any, ...], tuple[np.ndarray, np.ndarray]] = {}


def meshcat_geometry(obj: pin.GeometryObject) -> mg.Geometry | None:
    """Meshcat geometry of a Pinocchio geometry object, in the object's own frame.

    Meshes come from the vertices Pinocchio loaded (mesh scale already applied; mirrored
    meshes get their triangle winding flipped so normals point outwards); primitives use
    Pinocchio's own meshcat conversion. ``None`` for unsupported geometry.
    """
    import coal
    from pinocchio.visualize.meshcat_visualizer import loadPrimitive

    geom = obj.geometry
    if isinstance(geom, coal.BVHModelBase):
        key = (obj.meshPath, tuple(np.asarray(obj.meshScale).tolist()), geom.num_vertices, geom.num_tris)
        arrays = _MESH_CACHE.get(key) if obj.meshPath else None
        if arrays is None:
            vertices = np.asarray(geom.vertices(), dtype=np.float32)
            faces = np.array([[t[0], t[1], t[2]] for t in (geom.tri_indices(k) for k in range(geom.num_tris))],
                             dtype=np.int64).reshape(-1, 3)
            if np.prod(np.sign(obj.meshScale)) < 0:
                faces = faces[:, ::-1]
            arrays = (vertices, faces)
            if obj.meshPath:
                _MESH_CACHE[key] = arrays
        return IndexedMesh(*arrays)
    if isinstance(geom, coal.ShapeBase):
        return loadPrimitive(obj)
    return None


def mesh_bytes(robot: Robot, geometry: GeometryKind) -> int:
    """Raw size (bytes) of the mesh buffers :class:`RobotNode` would send for ``robot``."""
    total = 0
    for obj in geometry_model(robot, geometry).geometryObjects:
        if hasattr(obj.geometry, "num_tris"):
            n = int(obj.geometry.num_vertices)
            total += 12 * n + 3 * int(obj.geometry.num_tris) * (2 if n < 2 ** 16 else 4)
    return total


# ------------------------------------------------------------------------------------ robots
class RobotNode:
    """One robot instance in a meshcat scene, under ``vis`` (e.g. ``.../<case>/robot``).

    Geometry is attached to ``<joint>/<geometry>`` with its static placement; :meth:`display`
    moves only the joint nodes.
    """

    def __init__(self, vis: meshcat.Visualizer, robot: Robot, *, geometry: GeometryKind = "visual",
                 color: str | Sequence[float] | None = None, tint: float = 0.55) -> None:
        self.vis = vis
        self.robot = robot
        self.geometry = geometry
        self.geometry_model = geometry_model(robot, geometry)
        self.color = None if color is None else _rgb(color)
        self.tint = float(tint)
        self._data = robot.model.createData()
        self.joint_ids = sorted({int(g.parentJoint) for g in self.geometry_model.geometryObjects})
        self.colors: dict[str, np.ndarray] = {}  # geometry object name -> RGBA as drawn (after load)
        self.joint_paths = {j: node_name(robot.model.names[j]) for j in self.joint_ids}

    def load(self) -> None:
        """Send every geometry object (once) and place it in its joint's frame."""
        for obj in self.geometry_model.geometryObjects:
            geom = meshcat_geometry(obj)
            if geom is None:
                warnings.warn(f"{obj.name}: geometry {type(obj.geometry).__name__} is not drawn", stacklevel=2)
                continue
            rgba = np.array(obj.meshColor, dtype=float)
            if self.color is not None:
                rgba[:3] = (1 - self.tint) * rgba[:3] + self.tint * self.color
            node = self.vis[self.joint_paths[int(obj.parentJoint)]][node_name(obj.name)]
            node.set_object(geom, _material(rgba))
            self.colors[obj.name] = rgba
            node.set_transform(obj.placement.homogeneous)

    def joint_poses(self, q: np.ndarray) -> np.ndarray:
        """World poses (in the case frame) of the joint nodes at ``q``, shape (n_joints, 4, 4)."""
        q = np.asarray(q, dtype=float)
        check_shape("q", q, (self.robot.nq,))
        pin.forwardKinematics(self.robot.model, self._data, q)
        return np.array([self._data.oMi[j].homogeneous for j in self.joint_ids])

    def display(self, q: np.ndarray) -> None:
        """Move the robot to configuration ``q`` (nq,)."""
        for j, T in zip(self.joint_ids, self.joint_poses(q)):
            self.vis[self.joint_paths[j]].set_transform(T)


# ------------------------------------------------------------------------------ environment
def pose_matrix(pose: Any) -> np.ndarray:
    """4x4 homogeneous matrix from a position (3,), XYZQUAT (7,), unit DQ (8,) or 4x4 matrix.

    Batches work too: (..., 3), (..., 7), (..., 8), (..., 4, 4) -> (..., 4, 4).
    """
    p = np.asarray(pose, dtype=float)
    if p.shape[-2:] == (4, 4):
        return p.copy()
    out = np.broadcast_to(np.eye(4), p.shape[:-1] + (4, 4)).copy()
    if p.shape[-1:] == (3,):
        out[..., :3, 3] = p
    elif p.shape[-1:] == (7,):
        out[..., :3, :3] = dq.quat_to_matrix(p[..., [6, 3, 4, 5]] / np.linalg.norm(p[..., 3:], axis=-1)[..., None])
        out[..., :3, 3] = p[..., :3]
    elif p.shape[-1:] == (8,):
        out = dq.to_matrix(p)
    else:
        raise ConfigError(f"a pose must have shape (3,), (7,), (8,) or (4, 4), got {p.shape}")
    return out


@dataclass
class EnvObject:
    """An environment object: shape, colour and a static pose or a pose trajectory."""

    name: str
    kind: Literal["sphere", "box", "cylinder", "plane"]
    size: np.ndarray
    color: np.ndarray
    pose: np.ndarray
    times: np.ndarray | None = None
    poses: np.ndarray | None = None

    def pose_at(self, t: float | np.ndarray) -> np.ndarray:
        """Pose at time(s) ``t``: the trajectory sample at or just before ``t`` (held outside)."""
        if self.times is None or self.poses is None:
            return np.broadcast_to(self.pose, np.shape(t) + (4, 4)).copy()
        idx = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 1)
        return self.poses[idx]

    def geometry(self) -> mg.Geometry:
        """Meshcat geometry of the object in its own frame."""
        s = self.size
        if self.kind == "sphere":
            return mg.Sphere(float(s[0]))
        if self.kind == "box":
            return mg.Box([float(x) for x in s])
        if self.kind == "plane":
            return mg.Box([float(s[0]), float(s[1]), _PLANE_THICKNESS])
        return _ZCylinder(float(s[1]), float(s[0]))


class _ZCylinder(mg.Cylinder):
    """Cylinder along z (three.js cylinders are along y)."""

    def intrinsic_transform(self) -> np.ndarray:
        return np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])


_SIZE_LEN = {"sphere": 1, "box": 3, "cylinder": 2, "plane": 2}


def env_object(spec: Mapping[str, Any] | EnvObject, index: int = 0) -> EnvObject:
    """Parse an environment-object dict (module docstring); tolerant about missing keys."""
    if isinstance(spec, EnvObject):
        return spec
    kind = str(spec.get("type", spec.get("kind", "sphere"))).lower()
    if kind not in _SIZE_LEN:
        raise ConfigError(f"environment object type must be one of {sorted(_SIZE_LEN)}, got {kind!r}")
    name = node_name(spec.get("name", f"{kind}_{index}"))
    default_size = {"sphere": [0.05], "box": [0.1] * 3, "cylinder": [0.05, 0.2], "plane": [1.0, 1.0]}[kind]
    size = np.atleast_1d(np.asarray(spec.get("size", spec.get("radius", default_size)), dtype=float))
    if size.size == 1 and kind != "sphere":
        size = np.full(_SIZE_LEN[kind], float(size[0]))
    if size.size != _SIZE_LEN[kind]:
        raise ConfigError(f"{kind} {name!r}: size must have {_SIZE_LEN[kind]} entries, got {size.tolist()}")
    color = np.array(_DEFAULT_ENV_COLORS[kind], dtype=float)
    if "color" in spec:
        c = np.asarray(_rgb(spec["color"]) if isinstance(spec["color"], str) else spec["color"], dtype=float)
        color[:len(c)] = c
    if "opacity" in spec:
        color[3] = float(spec["opacity"])
    obj = EnvObject(name, kind, size, color, np.eye(4))  # type: ignore[arg-type]
    trajectory = _trajectory(spec, f"{kind} {name!r}")
    if trajectory is not None:
        obj.times, obj.poses = trajectory
        obj.pose = obj.poses[0]
    elif kind == "plane" and "normal" in spec and "pose" not in spec:
        obj.pose = _plane_pose(np.asarray(spec["normal"], dtype=float), float(spec.get("offset", 0.0)))
    else:
        obj.pose = pose_matrix(spec.get("pose", spec.get("position", np.zeros(3))))
        if obj.pose.shape != (4, 4):
            raise ConfigError(f"{kind} {name!r}: a static pose must be a single pose, got shape {obj.pose.shape}")
    return obj


def _trajectory(spec: Mapping[str, Any], label: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(times (T,), poses (T, 4, 4)) from ``spec["trajectory"]`` or top-level ``"t"`` + poses."""
    traj = spec.get("trajectory")
    if traj is None and "t" in spec:
        traj = spec  # tolerated flat form: {"t": (T,), "positions" | "poses" | "pose" | "position": ...}
    if traj is None:
        return None
    key = next((k for k in ("pose", "poses", "position", "positions") if k in traj), None)
    if "t" not in traj or key is None:
        raise ConfigError(f"{label}: a trajectory needs 't' and 'pose' (or 'position')")
    times = np.asarray(traj["t"], dtype=float).reshape(-1)
    poses = pose_matrix(traj[key]).reshape(-1, 4, 4)
    if len(times) != len(poses) or len(times) == 0:
        raise ConfigError(f"{label}: trajectory has {len(times)} times but {len(poses)} poses")
    return times, poses


def _plane_pose(normal: np.ndarray, offset: float) -> np.ndarray:
    """Pose whose z axis is the unit ``normal`` and origin ``offset * normal`` (plane n + eps d)."""
    n = normal / np.linalg.norm(normal)
    helper = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, n)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(n, x), n])
    T[:3, 3] = offset * n
    return T


def env_objects(specs: Sequence[Mapping[str, Any] | EnvObject] | None) -> list[EnvObject]:
    """Parse a list of environment-object specs (``None`` -> empty)."""
    return [env_object(s, i) for i, s in enumerate(specs or [])]


def add_env_object(vis: meshcat.Visualizer, obj: EnvObject) -> None:
    """Draw ``obj`` at ``vis/<name>`` at its initial pose."""
    vis[obj.name].set_object(obj.geometry(), _material(obj.color))
    vis[obj.name].set_transform(obj.pose)


# --------------------------------------------------------------------------- labels, camera
def add_label(vis: meshcat.Visualizer, text: str, position: Sequence[float], *, facing: Sequence[float] = (1, 0, 0),
              width: float = 0.6) -> None:
    """A text label (canvas texture on a thin vertical panel) at ``position``, facing ``facing``."""
    texture = mg.GenericTexture({"type": "_text", "text": str(text), "font_size": 48, "font_face": "sans-serif"})
    material = mg.MeshBasicMaterial(map=texture, transparent=True, side=0)  # front faces only
    c = np.array([facing[0], facing[1], 0.0])
    c /= np.linalg.norm(c)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[-c[1], c[0], 0.0], [0, 0, 1.0], c])
    T[:3, 3] = position
    vis.set_object(mg.Box([width, width, 1e-4]), material)
    vis.set_transform(T)


def set_camera(vis: meshcat.Visualizer, position: Sequence[float], fov: float = CAMERA_FOV) -> None:
    """Put the default camera at ``position`` (meshcat world, m); it orbits the origin. ``fov`` in deg."""
    x, y, z = (float(v) for v in position)
    camera = vis["/Cameras/default/rotated/<object>"]
    camera.set_property("position", [x, z, -y])  # the camera frame is y-up
    camera.set_property("fov", float(fov))


def center_view(vis: meshcat.Visualizer, target: Sequence[float]) -> None:
    """Make ``target`` (scene coordinates) the point the camera orbits.

    meshcat 0.3.2 has no command for the orbit target (always the origin), so the wbcvfi
    scene, meshcat's grid and axes are shifted by ``-target`` instead; plain meshcat commands,
    hence the same in live viewers and static pages.
    """
    shift = np.eye(4)
    shift[:3, 3] = -np.asarray(target, dtype=float)
    for node in (SCENE_ROOT, "/Grid", "/Axes"):
        vis[node].set_transform(shift)


def set_background(vis: meshcat.Visualizer, top: Sequence[float] = (0.98, 0.98, 0.98),
                   bottom: Sequence[float] = (0.78, 0.80, 0.84)) -> None:
    """Light gradient background (as Pinocchio's "gray" preset; better for screenshots)."""
    vis["/Background"].set_property("top_color", list(top))
    vis["/Background"].set_property("bottom_color", list(bottom))


# ------------------------------------------------------------------------------ whole scene
@dataclass
class SceneCase:
    """One case of a scene: its root node, robot instance, environment and offset (m)."""

    name: str
    vis: meshcat.Visualizer
    robot: RobotNode
    env: dict[str, EnvObject]
    offset: np.ndarray


def case_offsets(n: int, spacing: float, layout: Layout = "side_by_side") -> np.ndarray:
    """Offsets (n, 3) of the case groups: along world y, centred on 0 (``"overlay"``: all 0)."""
    if layout not in ("side_by_side", "overlay"):
        raise ConfigError(f"layout must be 'side_by_side' or 'overlay', got {layout!r}")
    offsets = np.zeros((n, 3))
    if layout == "side_by_side":
        offsets[:, 1] = (np.arange(n) - (n - 1) / 2) * spacing
    return offsets


def scene_points(robot: Robot, qs: np.ndarray, env: Sequence[EnvObject] = ()) -> np.ndarray:
    """Joint and visual-geometry origins over configurations ``qs`` (N, nq) and environment positions, (M, 3).

    Geometry origins matter where meshes hang on fixed frames (a locked head or legs drawn with an
    upper-body model)."""
    data = robot.model.createData()
    geoms = [(int(g.parentJoint), g.placement) for g in robot.visual_model.geometryObjects]
    points = []
    for q in np.atleast_2d(qs):
        pin.forwardKinematics(robot.model, data, q)
        points += [np.array(data.oMi[j].translation) for j in range(robot.model.njoints)]
        points += [np.array((data.oMi[j] * M).translation) for j, M in geoms]
    for obj in env:
        poses = obj.poses if obj.poses is not None else obj.pose[None]
        points += list(poses[:, :3, 3])
    return np.array(points)


def default_spacing(points: np.ndarray, margin: float = 0.25) -> float:
    """Side-by-side spacing (m): the y extent of ``points`` plus a margin on each side."""
    return float(max(0.8, np.ptp(points[:, 1]) + 2 * margin))


#: Direction from the orbit target to the camera: in front, ~40 deg from above (tables in front of a
#: robot do not hide its hands), slightly from the right.
CAMERA_DIRECTION = np.array([0.8, -0.2, 0.7])
ASPECT = 1.6  # width / height of a typical browser window
MESH_MARGIN = 0.25  # m, how far meshes reach beyond the joint and geometry origins


def camera_view(points: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and target (world) that see ``points`` repeated at every offset.

    The target is the centre of the bounding box; the distance is the smallest at which every
    point, grown by :data:`MESH_MARGIN`, lies inside the vertical field of view :data:`CAMERA_FOV`
    and the horizontal one of an :data:`ASPECT` window (points nearer the camera need more room).
    """
    every = (points[None, :, :] + offsets[:, None, :]).reshape(-1, 3)
    target = 0.5 * (every.min(axis=0) + every.max(axis=0))
    d = CAMERA_DIRECTION / np.linalg.norm(CAMERA_DIRECTION)
    right = np.cross(-d, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, -d)
    rel = every - target
    x, y, z = np.abs(rel @ right) + MESH_MARGIN, np.abs(rel @ up) + MESH_MARGIN, rel @ d + MESH_MARGIN
    tan_v = np.tan(np.radians(CAMERA_FOV) / 2)
    distance = float(np.max(np.maximum(z + y / tan_v, z + x / (ASPECT * tan_v))))
    return target + max(distance, 0.5) * d, target


@dataclass
class Scene:
    """What :func:`build_scene` drew: the cases and the camera position and target (world, m)."""

    cases: list[SceneCase]
    camera: np.ndarray
    target: np.ndarray


def build_scene(vis: meshcat.Visualizer, robot: Robot, cases: Sequence[str], *,
                configurations: Mapping[str, np.ndarray] | None = None,
                obstacles: Sequence[Any] | Mapping[str, Sequence[Any]] | None = None,
                geometry: GeometryKind = "visual", layout: Layout = "side_by_side",
                spacing: float | None = None, labels: bool | Mapping[str, str] = True) -> Scene:
    """Draw one robot instance per case (plus its environment objects) under ``/meshcat/wbcvfi``.

    ``configurations``: case -> configurations (N, nq) the robot will visit (used to size the
    layout; the first one is displayed), default ``robot.q0``. ``obstacles``: one list of
    environment-object specs for every case, or case -> list. ``labels``: draw the case names
    above the robots (side by side only), or case -> label text. Sets camera and background.
    """
    configurations = configurations or {}
    qs = {c: np.atleast_2d(configurations.get(c, robot.q0)) for c in cases}
    envs = {c: env_objects(obstacles.get(c, []) if isinstance(obstacles, Mapping) else obstacles) for c in cases}
    points = np.vstack([scene_points(robot, qs[c][:: max(1, len(qs[c]) // 50)], envs[c]) for c in cases])
    offsets = case_offsets(len(cases), default_spacing(points) if spacing is None else spacing, layout)
    label_at = [0.0, 0.0, float(points[:, 2].max()) + 0.3]  # the case labels float here
    cam, target = camera_view(np.vstack([points, [label_at]]) if labels else points, offsets)
    out = []
    for i, name in enumerate(cases):
        root = vis[SCENE_ROOT][node_name(name)]
        root.set_transform(pin.SE3(np.eye(3), offsets[i]).homogeneous)
        node = RobotNode(root["robot"], robot, geometry=geometry, color=case_color(i))
        node.load()
        node.display(qs[name][0])
        for obj in envs[name]:
            add_env_object(root["env"], obj)
        if labels and layout == "side_by_side":
            text = labels.get(name, name) if isinstance(labels, Mapping) else name
            add_label(root["label"], text, label_at, facing=cam - target)
        out.append(SceneCase(name, root, node, {o.name: o for o in envs[name]}, offsets[i]))
    center_view(vis, target)
    set_camera(vis, cam - target)
    set_background(vis)
    return Scene(out, cam, target)
