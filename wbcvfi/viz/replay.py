"""Self-contained ``replay.html`` files: meshcat static HTML with an animation of every case.

Layout (documented choice): each case of an experiment is its own robot instance, laid side
by side along the world y axis (``layout="side_by_side"``, spacing from the motion's extent)
with its own copy of the environment and its name floating above it; ``layout="overlay"``
puts all cases at the origin instead. Cases are tinted with the figure colours
(:data:`~wbcvfi.viz.meshcat_scene.CASE_COLORS`) and can be hidden one by one in the viewer
("Open Controls -> Scene -> wbcvfi -> <case>"); "Animations" has play / pause / reset and a
time slider. All clips share one time line (shorter cases hold their last pose);
``replay.html?t=1.5`` opens the page paused at t = 1.5 s.

The page needs no network and no server: the meshcat viewer JS is inlined and every scene
command is embedded once (meshes once per case, never per frame); frames are subsampled to
``fps`` (default 30) and only moving joints and moving obstacles are animated.
"""

from __future__ import annotations

import base64
import hashlib
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import meshcat
import numpy as np
import umsgpack
from meshcat.animation import Animation, AnimationClip, AnimationTrack
from meshcat.servers.tree import SceneTree, find_node, walk

from wbcvfi import dq
from wbcvfi.errors import ConfigError
from wbcvfi.robots import Robot
from wbcvfi.viz.elements import Element
from wbcvfi.viz.meshcat_scene import (GeometryKind, Layout, SceneCase, build_scene, case_color,
                                      mesh_bytes)
from wbcvfi.viz.replay_overlays import add_elements, contact_clips, controls_html, element_poses

GeometryChoice = Literal["auto", "visual", "collision"]
Trajectories = Mapping[str, tuple[np.ndarray, np.ndarray]]

#: meshcat's viewer files (``main.min.js`` is inlined in every page).
VIEWER_ROOT = os.path.join(os.path.dirname(meshcat.__file__), "viewer", "dist")
#: ``geometry="auto"`` uses visual meshes unless their embedded size (base64, all cases) exceeds this.
MAX_MESH_BYTES = 8_000_000


class RecordingWindow:
    """Stand-in for meshcat's ``ViewerWindow`` that records the scene instead of sending it.

    Commands are kept in a scene tree with the same semantics as ``meshcat-server`` (last
    object / transform / animation per path, properties accumulated) and :meth:`get_scene`
    renders the same self-contained page as the server's ``get_scene`` (what
    ``Visualizer.static_html()`` returns): the viewer JS inlined, every command embedded as a
    base64 msgpack blob. Differences: no server is needed, floats are packed in single
    precision (halves animation data), the blobs are decoded synchronously, in order, and a mesh
    sent again (the same vertices and triangles: the same link in another case) is embedded once:
    later copies carry ``"wbcvfi_ref": id`` instead of their arrays and the page fills them in.
    """

    def __init__(self, float_precision: Literal["single", "double"] = "single") -> None:
        self.tree = SceneTree()
        self.float_precision = float_precision
        self.web_url = None

    @staticmethod
    def _shared(data: dict[str, Any], meshes: dict[bytes, int]) -> dict[str, Any]:
        """``data`` with the arrays of BufferGeometries already in ``meshes`` replaced by a reference."""
        geometries = []
        for geom in data.get("object", {}).get("geometries", []):
            if geom.get("type") == "BufferGeometry" and "data" in geom:
                digest = hashlib.sha256()
                for attr in (*geom["data"].get("attributes", {}).values(), geom["data"].get("index", {})):
                    array = attr.get("array") if isinstance(attr, Mapping) else None
                    digest.update(array.data if isinstance(array, umsgpack.Ext) else repr(array).encode())
                key = digest.digest()
                if key in meshes:
                    geom = {k: v for k, v in geom.items() if k != "data"} | {"wbcvfi_ref": meshes[key]}
                else:
                    meshes[key] = len(meshes)
                    geom = {**geom, "wbcvfi_share": meshes[key]}
            geometries.append(geom)
        if not geometries:
            return data
        return {**data, "object": {**data["object"], "geometries": geometries}}

    def send(self, command: Any) -> None:
        """Record one meshcat command (``SetObject``, ``SetTransform``, ...)."""
        data = command.lower()
        path = [p for p in data["path"].split("/") if p]
        blob = umsgpack.packb(data, force_float_precision=self.float_precision)
        kind = data["type"]
        if kind == "delete":
            parent = find_node(self.tree, path[:-1]) if path else None
            if parent is None:
                self.tree = SceneTree()
            else:
                parent.pop(path[-1], None)
            return
        node = find_node(self.tree, path)
        if kind == "set_object":
            node.object, node.properties = data, []  # packed by blobs(), which shares meshes in page order
        elif kind == "set_transform":
            node.transform = blob
        elif kind == "set_property":
            node.properties.append(blob)
        elif kind == "set_animation":
            node.animation = blob
        else:
            raise ValueError(f"unsupported meshcat command {kind!r}")

    def blobs(self) -> list[bytes]:
        """The recorded commands in server order, except animations last (their clock starts
        when they load, so they must not run while the meshes are still being decoded)."""
        out: list[bytes] = []
        meshes: dict[bytes, int] = {}
        for node in walk(self.tree):
            if node.object is not None:
                packed = umsgpack.packb(self._shared(node.object, meshes), force_float_precision=self.float_precision)
                out.append(packed)
            out += node.properties
            out += [node.transform] if node.transform is not None else []
        return out + [node.animation for node in walk(self.tree) if node.animation is not None]

    def get_scene(self, *, title: str = "wbcvfi replay", overlay_html: str = "", controls_html: str = "") -> str:
        """The self-contained HTML page of the recorded scene (no network, no server).

        ``overlay_html`` is shown over the top-left corner of the viewer; ``controls_html`` (may
        define ``wbcvfi_controls(viewer)``, called once the scene is loaded) goes after it.
        """
        with open(os.path.join(VIEWER_ROOT, "main.min.js"), encoding="utf-8") as f:
            viewer_js = f.read()
        commands = ",\n".join(f'"{base64.b64encode(b).decode("ascii")}"' for b in self.blobs())
        return _HTML.format(title=_escape(title), viewer_js=viewer_js, commands=commands, overlay=overlay_html,
                            controls=controls_html)


def recording_visualizer() -> meshcat.Visualizer:
    """A meshcat ``Visualizer`` writing into a :class:`RecordingWindow` (see ``.window``)."""
    return meshcat.Visualizer(window=RecordingWindow())


def _escape(text: str) -> str:
    return str(text).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


_HTML = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>
  body {{ margin: 0; }}
  #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
  #wbcvfi-overlay {{ position: absolute; left: 8px; top: 8px; font: 13px sans-serif;
    background: rgba(255,255,255,0.8); padding: 6px 10px; border-radius: 4px; }}
  #wbcvfi-playbar {{ position: absolute; left: 50%; bottom: 12px; transform: translateX(-50%); display: flex;
    gap: 8px; align-items: center; font: 13px sans-serif; background: rgba(255,255,255,0.85);
    padding: 6px 10px; border-radius: 4px; }}
  #wbcvfi-playbar button {{ width: 56px; }}
  #wbcvfi-time {{ width: 360px; }}
  #wbcvfi-clock {{ white-space: nowrap; min-width: 110px; }}
  #wbcvfi-toggles {{ position: absolute; left: 8px; bottom: 12px; font: 12px sans-serif; max-height: 45vh;
    overflow-y: auto; background: rgba(255,255,255,0.8); padding: 6px 10px; border-radius: 4px; }}
</style></head>
<body>
<div id="meshcat-pane"></div>
{overlay}
{controls}
<script>
{viewer_js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
// meshes embedded once (RecordingWindow): later copies of a geometry refer to the first one
var wbcvfi_meshes = {{}};
var wbcvfi_handle = viewer.handle_command.bind(viewer);
viewer.handle_command = function (cmd) {{
  if (cmd.type === "set_object" && cmd.object && cmd.object.geometries) {{
    for (const g of cmd.object.geometries) {{
      if (g.wbcvfi_share !== undefined) wbcvfi_meshes[g.wbcvfi_share] = g.data;
      else if (g.wbcvfi_ref !== undefined) g.data = wbcvfi_meshes[g.wbcvfi_ref];
    }}
  }}
  wbcvfi_handle(cmd);
}};
var wbcvfi_commands = [
{commands}
];
for (const c of wbcvfi_commands) {{
  viewer.handle_command_bytearray(Uint8Array.from(atob(c), ch => ch.charCodeAt(0)));
}}
// replay.html?t=1.5 opens paused at 1.5 s (links to a moment; deterministic screenshots)
var wbcvfi_t = new URLSearchParams(window.location.search).get("t");
if (wbcvfi_t !== null && viewer.animator.actions.length > 0) {{
  viewer.animator.pause();
  viewer.animator.seek(parseFloat(wbcvfi_t));
  viewer.animator.display_progress(parseFloat(wbcvfi_t));
}}
if (typeof wbcvfi_controls === "function") wbcvfi_controls(viewer);
</script>
</body>
</html>
"""


# -------------------------------------------------------------------------------- animation
def frame_indices(t: np.ndarray, fps: float) -> np.ndarray:
    """Sorted unique indices of the samples of ``t`` nearest to a 1/``fps`` grid (last included)."""
    t = np.asarray(t, dtype=float).reshape(-1)
    if t.size == 0 or not fps > 0:
        raise ConfigError(f"need a non-empty time vector and fps > 0 (got {t.size} samples, fps={fps})")
    grid = t[0] + np.arange(int(math.floor((t[-1] - t[0]) * fps + 1e-9)) + 1) / fps
    right = np.clip(np.searchsorted(t, grid), 0, t.size - 1)
    left = np.clip(right - 1, 0, t.size - 1)
    nearest = np.where(np.abs(t[left] - grid) <= np.abs(t[right] - grid), left, right)
    return np.unique(np.append(nearest, t.size - 1))


def _key_samples(t: np.ndarray, t0: float, t_end: float, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Keyframe times (s, from ``t0``) and sample indices; padded to hold poses over [t0, t_end]."""
    idx = frame_indices(t, fps)
    times = t[idx] - t0
    if times[0] > 1e-12:
        times, idx = np.insert(times, 0, 0.0), np.insert(idx, 0, idx[0])
    if times[-1] < t_end - t0 - 1e-12:
        times, idx = np.append(times, t_end - t0), np.append(idx, idx[-1])
    return times, idx


#: A keyframe is dropped when interpolating its kept neighbours reproduces it this closely:
#: 0.2 mm in position, 2e-4 in each quaternion component (~0.02 deg).
KEY_TOLERANCE = (2e-4, 2e-4)


def simplify_keys(times: np.ndarray, values: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """Indices of the keyframes to keep: linear interpolation (in time) between kept ones reproduces
    every row of ``values`` (K, d) within ``tol`` (d,) (Ramer-Douglas-Peucker, max norm).

    Held poses (a joint at rest for seconds, a case that ended) shrink to two keys; moving joints
    keep what their motion needs. First and last keys are always kept.
    """
    K = len(values)
    keep = np.zeros(K, dtype=bool)
    keep[[0, K - 1]] = True
    stack = [(0, K - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        span = times[b] - times[a]
        w = (times[a + 1:b] - times[a]) / span if span > 0 else np.zeros(b - a - 1)
        interp = values[a] + w[:, None] * (values[b] - values[a])
        err = np.max(np.abs(values[a + 1:b] - interp) / tol, axis=1)
        i = int(np.argmax(err))
        if err[i] > 1.0:
            m = a + 1 + i
            keep[m] = True
            stack += [(a, m), (m, b)]
    return np.flatnonzero(keep)


def _add_clip(anim: Animation, vis: meshcat.Visualizer, times: np.ndarray, poses: np.ndarray, fps: float) -> None:
    """Animate node ``vis`` through ``poses`` (K, 4, 4) at ``times`` (s); nothing if it does not move.

    Keyframes that interpolation reproduces within :data:`KEY_TOLERANCE` are left out.
    """
    if np.allclose(poses, poses[0], atol=1e-9):
        return
    quat = dq.quat_from_matrix(poses[:, :3, :3])[:, [1, 2, 3, 0]]  # three.js order x, y, z, w
    flips = np.cumprod(np.r_[1.0, np.sign(np.einsum("ij,ij->i", quat[1:], quat[:-1]) + 1e-300)])
    quat *= flips[:, None]  # continuous sign
    position = poses[:, :3, 3]
    tol = np.r_[np.full(3, KEY_TOLERANCE[0]), np.full(4, KEY_TOLERANCE[1])]
    keep = simplify_keys(times, np.c_[position, quat], tol)
    frames = (times[keep] * fps).tolist()
    anim.clips[vis.path] = AnimationClip(tracks={
        "position": AnimationTrack("position", "vector3", frames, position[keep].tolist()),
        "quaternion": AnimationTrack("quaternion", "quaternion", list(frames), quat[keep].tolist())}, fps=fps)


def add_animation(vis: meshcat.Visualizer, scene: Sequence[SceneCase], trajectories: Trajectories, *,
                  fps: float = 30.0, loop: bool = True, elements: Mapping[str, Mapping[str, Element]] | None = None,
                  contacts: Mapping[str, Sequence[tuple[float, str, str]]] | None = None) -> dict[str, int]:
    """One meshcat animation of every case (robots, moving obstacles, drawn constraints, contact
    colours); keyframes per case. ``elements``: case -> node name -> element drawn by
    :func:`~wbcvfi.viz.replay_overlays.add_elements`; ``contacts``: case -> [(t, name, name)]."""
    t0 = min(float(t[0]) for t, _ in trajectories.values())
    t_end = max(float(t[-1]) for t, _ in trajectories.values())
    anim = Animation(default_framerate=fps)
    frames = {}
    for case in scene:
        t, q = trajectories[case.name]
        times, idx = _key_samples(t, t0, t_end, fps)
        node = case.robot
        poses = np.array([node.joint_poses(q[i]) for i in idx])  # (K, n_joints, 4, 4)
        for k, j in enumerate(node.joint_ids):
            _add_clip(anim, node.vis[node.joint_paths[j]], times, poses[:, k], fps)
        for obj in case.env.values():
            if obj.times is not None:
                _add_clip(anim, case.vis["env"][obj.name], times, obj.pose_at(times + t0), fps)
        for name, el in ((elements or {}).get(case.name) or {}).items():
            obstacle = case.env.get(el.obstacle) if el.obstacle is not None else None
            poses = element_poses(el, node.robot, q[idx], None if obstacle is None else obstacle.pose_at(times + t0))
            case.vis["constraints"][name].set_transform(poses[0])
            _add_clip(anim, case.vis["constraints"][name], times, poses, fps)
        anim.clips.update(contact_clips(case, (contacts or {}).get(case.name) or [], times + t0,
                                        (times * fps).tolist(), fps))
        frames[case.name] = len(times)
    vis.set_animation(anim, play=True, repetitions=math.inf if loop else 1)
    return frames


# ---------------------------------------------------------------------------------- replays
@dataclass(frozen=True)
class ReplayInfo:
    """What :func:`write_replay_html` produced: file, size (bytes), choices made, keyframes per case."""

    path: Path | None
    size_bytes: int
    geometry: GeometryKind
    layout: Layout
    fps: float
    duration: float
    frames: dict[str, int] = field(default_factory=dict)


def choose_geometry(robot: Robot, n_cases: int, geometry: GeometryChoice = "auto",
                    max_mesh_bytes: int = MAX_MESH_BYTES) -> GeometryKind:
    """``"auto"``: visual meshes unless embedding them (base64, once: cases share meshes) exceeds
    ``max_mesh_bytes``. ``n_cases`` is kept for callers; the size no longer grows with it."""
    if geometry != "auto":
        return geometry
    return "visual" if mesh_bytes(robot, "visual") * 4 / 3 <= max_mesh_bytes else "collision"


def _check_trajectories(robot: Robot, trajectories: Trajectories) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    if not trajectories:
        raise ConfigError("a replay needs at least one case trajectory")
    out = {}
    for name, (t, q) in trajectories.items():
        t = np.asarray(t, dtype=float).reshape(-1)
        q = np.asarray(q, dtype=float).reshape(len(t), -1) if np.size(q) else np.zeros((0, robot.nq))
        if len(t) == 0 or q.shape != (len(t), robot.nq):
            raise ConfigError(f"case {name!r}: need t (T,) and q (T, {robot.nq}) with T >= 1, "
                              f"got t {np.shape(t)} and q {np.shape(q)}")
        if np.any(np.diff(t) < 0) or not np.all(np.isfinite(q)):
            raise ConfigError(f"case {name!r}: t must be non-decreasing and q finite")
        out[str(name)] = (t, q)
    return out


def _legend(title: str, cases: Sequence[str], geometry: str, duration: float, contacts: bool) -> str:
    items = "".join(f'<div><span style="display:inline-block;width:12px;height:12px;margin-right:6px;'
                    f'background:{case_color(i)}"></span>{_escape(c)}</div>' for i, c in enumerate(cases))
    return (f'<div id="wbcvfi-overlay"><b>{_escape(title)}</b> ({duration:.2f} s, {geometry} geometry){items}'
            f'<div style="color:#555">{"red: in contact; " if contacts else "(no contact data); "}'
            'bottom: play / time and what is shown; Open Controls: Scene/wbcvfi (each case)</div></div>')


def _groups(scene: Sequence[SceneCase], elements: Mapping[str, Mapping[str, Element]]) -> dict[str, list[str]]:
    """Checkbox label -> case-relative scene paths: robots, environment objects, constraints, labels."""
    groups: dict[str, list[str]] = {"robots": ["robot"]}
    for case in scene:
        for name in case.env:
            groups.setdefault(f"obstacle {name}", [f"env/{name}"])
    for case in scene:
        for name, el in (elements.get(case.name) or {}).items():
            groups.setdefault(el.name, [f"constraints/{name}"])
    groups["labels"] = ["label"]
    return groups


def replay_html(robot: Robot, trajectories: Trajectories, *,
                obstacles: Sequence[Any] | Mapping[str, Sequence[Any]] | None = None, fps: float = 30.0,
                geometry: GeometryChoice = "auto", layout: Layout = "side_by_side", spacing: float | None = None,
                loop: bool = True, title: str = "wbcvfi replay", max_mesh_bytes: int = MAX_MESH_BYTES,
                elements: Mapping[str, Sequence[Element]] | None = None,
                contacts: Mapping[str, Sequence[tuple[float, str, str]]] | None = None) -> tuple[str, ReplayInfo]:
    """The replay page (HTML text) and its :class:`ReplayInfo`; arguments as :func:`write_replay_html`."""
    trajs = _check_trajectories(robot, trajectories)
    kind = choose_geometry(robot, len(trajs), geometry, max_mesh_bytes)
    vis = recording_visualizer()
    drawn = build_scene(vis, robot, list(trajs), configurations={c: q for c, (_, q) in trajs.items()},
                        obstacles=obstacles, geometry=kind, layout=layout, spacing=spacing)
    nodes = {c.name: add_elements(c, (elements or {}).get(c.name) or []) for c in drawn.cases}
    frames = add_animation(vis, drawn.cases, trajs, fps=fps, loop=loop, elements=nodes, contacts=contacts)
    duration = max(float(t[-1]) for t, _ in trajs.values()) - min(float(t[0]) for t, _ in trajs.values())
    html = vis.window.get_scene(title=title, overlay_html=_legend(title, list(trajs), kind, duration, contacts is not None),
                                controls_html=controls_html(list(trajs), _groups(drawn.cases, nodes), duration))
    return html, ReplayInfo(None, len(html.encode("utf-8")), kind, layout, float(fps), duration, frames)


def write_replay_html(path: str | os.PathLike[str], robot: Robot, trajectories: Trajectories,
                      **options: Any) -> ReplayInfo:
    """Write a self-contained replay page of every case of an experiment.

    Args:
        path: output file (parent directories are created).
        robot: the robot of every case.
        trajectories: case name -> ``(t (T,) in s, q (T, nq))``.
        obstacles: environment-object specs (:mod:`wbcvfi.viz.meshcat_scene`), one list for every
            case or case -> list; trajectories in the specs are animated.
        fps: keyframe rate (default 30; samples are picked, not interpolated; the viewer
            interpolates between keyframes).
        geometry: ``"visual"``, ``"collision"`` or ``"auto"`` (visual unless the meshes of all
            cases would exceed ``max_mesh_bytes``, then collision).
        layout: ``"side_by_side"`` (default) or ``"overlay"``; ``spacing`` in m (default: from
            the motion's extent).
        loop: repeat the animation forever (default) or play once and hold the last pose.
        title: page title and legend heading.
        elements: case -> drawn constraints (:func:`wbcvfi.viz.elements.constraint_elements`).
        contacts: case -> ``[(t, name, name)]`` (``CaseResult.collisions``): the links (robot
            geometry names) and obstacles named turn red while in contact.

    The page has a play/pause button and time slider at the bottom, and a checkbox per drawn
    group (robots, each obstacle, each constraint, labels) at the bottom left.
    """
    html, info = replay_html(robot, trajectories, **options)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(html, encoding="utf-8")
    return ReplayInfo(out, out.stat().st_size, info.geometry, info.layout, info.fps, info.duration, info.frames)
