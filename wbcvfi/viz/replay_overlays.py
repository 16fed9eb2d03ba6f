"""Replay extras: drawn constraints, contact highlighting, the page's playback bar and toggles.

* :func:`add_elements` draws the :class:`~wbcvfi.viz.elements.Element` list of a case under
  ``/meshcat/wbcvfi/<case>/constraints/<name>``; :func:`element_poses` gives their poses over
  the keyframes (robot-frame elements follow the frame, obstacle elements the obstacle).
* :func:`contact_clips`: robot links and obstacles turn red (:data:`CONTACT_RGB`) on the keyframes
  where they are in contact: a discrete ``.material.color`` track on each touched mesh. Contacts
  are ``(t, name_a, name_b)`` as in ``CaseResult.collisions``: a robot geometry name (its link's
  geometry is coloured) or an obstacle name.
* :func:`controls_html`: a play/pause button, a time slider and clock, and one checkbox per
  drawn group (robots, environment, each constraint, labels) that shows or hides it in every case.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
from meshcat.animation import AnimationClip, AnimationTrack

from wbcvfi.viz.elements import Element
from wbcvfi.viz.meshcat_scene import SceneCase, _material, _ZCylinder, node_name

#: Colour of a link or obstacle while in contact.
CONTACT_RGB = (0.9, 0.08, 0.08)
_DISCRETE = 2300  # THREE.InterpolateDiscrete
_SLAB = 0.002  # m, thickness of a drawn plane


class _ZCone(mg.Cylinder):
    """Cone with its apex at the origin, opening along +z (height h, half-angle phi)."""

    def __init__(self, height: float, half_angle: float) -> None:
        super().__init__(height, radiusTop=height * np.tan(half_angle), radiusBottom=0.0)

    def intrinsic_transform(self) -> np.ndarray:
        return np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0.5 * self.height], [0, 0, 0, 1]])


def element_geometry(el: Element) -> mg.Geometry:
    """Meshcat geometry of ``el`` in its own frame (cylinders, rods and cups along z)."""
    if el.kind == "sphere":
        return mg.Sphere(el.size[0])
    if el.kind == "plane":
        return mg.Box([el.size[0], el.size[1], _SLAB])
    if el.kind == "cone":
        return _ZCone(el.size[0], el.size[1])
    return _ZCylinder(el.size[1], el.size[0])


def add_elements(case: SceneCase, elements: Sequence[Element]) -> dict[str, Element]:
    """Draw ``elements`` under ``<case>/constraints``; returns node name -> element."""
    drawn: dict[str, Element] = {}
    for el in elements:
        name = node_name(el.name)
        node = case.vis["constraints"][name]
        material = _material(el.color)
        if el.kind in ("sphere", "cylinder"):  # safe zones around a body: a wire cage, so what is inside
            material.wireframe = True            # keeps its colour (a tinted skin over orange looks red)
        node.set_object(element_geometry(el), material)
        drawn[name] = el
    return drawn


def element_poses(el: Element, robot: Any, qs: np.ndarray, obstacle_poses: np.ndarray | None) -> np.ndarray:
    """Poses (K, 4, 4) of ``el`` (in the case frame) at configurations ``qs`` (K, nq).

    ``obstacle_poses`` (K, 4, 4): the poses of ``el.obstacle`` at the same keyframes.
    """
    placement = np.eye(4) if el.placement is None else el.placement
    K = len(qs)
    if el.obstacle is not None:
        base = np.broadcast_to(np.eye(4), (K, 4, 4)).copy()
        if obstacle_poses is not None:
            base[:, :3, 3] = obstacle_poses[:, :3, 3]
        return base @ placement
    if el.frame is None:
        return np.broadcast_to(placement, (K, 4, 4)).copy()
    model, data = robot.model, robot.model.createData()
    fid = model.getFrameId(el.frame)
    out = np.empty((K, 4, 4))
    for k, q in enumerate(qs):
        pin.framesForwardKinematics(model, data, q)
        T = data.oMf[fid].homogeneous @ placement
        if el.world_rotation is not None:
            T[:3, :3] = el.world_rotation
        out[k] = T
    return out


class _DiscreteTrack(AnimationTrack):
    """An animation track that holds each keyframe's value (no blending into the next)."""

    def lower(self) -> dict[str, Any]:
        return {**super().lower(), "interpolation": _DISCRETE}


def _in_contact(contact_times: np.ndarray, key_times: np.ndarray, fps: float) -> np.ndarray:
    """Keyframes (absolute times) with a contact sample within half a frame period of them."""
    if contact_times.size == 0:
        return np.zeros(len(key_times), dtype=bool)
    half = 0.5 / fps + 1e-9
    lo = np.searchsorted(contact_times, key_times - half, side="left")
    hi = np.searchsorted(contact_times, key_times + half, side="right")
    return hi > lo


def contact_clips(case: SceneCase, contacts: Sequence[tuple[float, str, str]], key_times: np.ndarray,
                  frames: list[float], fps: float) -> dict[Any, AnimationClip]:
    """Colour clips (meshcat path -> clip) turning touched links and obstacles red while in contact.

    ``key_times``: the keyframes' absolute times (s); ``frames``: their frame numbers in the clip.
    Names that are neither a robot geometry nor a drawn obstacle are ignored.
    """
    robot_node = case.robot
    collision = robot_node.robot.collision_model
    model = robot_node.robot.model
    by_frame: dict[int, list[Any]] = {}
    for obj in robot_node.geometry_model.geometryObjects:
        by_frame.setdefault(int(obj.parentFrame), []).append(obj)
    touched: dict[str, list[float]] = {}
    for t, a, b in contacts:
        for name in (a, b):
            touched.setdefault(str(name), []).append(float(t))
    clips: dict[Any, AnimationClip] = {}

    def add(path_node: meshcat.Visualizer, base_rgb: np.ndarray, mask: np.ndarray) -> None:
        change = np.flatnonzero(np.r_[True, mask[1:] != mask[:-1]])  # discrete: a key where the colour changes
        values = [list(CONTACT_RGB) if mask[k] else [float(c) for c in base_rgb[:3]] for k in change]
        track = _DiscreteTrack("material.color", "color", [frames[k] for k in change], values)
        clips[path_node["<object>"].path] = AnimationClip(tracks={"material.color": track}, fps=fps)

    for name, times in touched.items():
        mask = _in_contact(np.sort(np.asarray(times)), key_times, fps)
        if not mask.any():
            continue
        env_name = node_name(name)
        if env_name in case.env:
            add(case.vis["env"][env_name], case.env[env_name].color, mask)
            continue
        frame = None
        if collision.existGeometryName(name):
            frame = int(collision.geometryObjects[collision.getGeometryId(name)].parentFrame)
        elif model.existFrame(name):
            frame = int(model.getFrameId(name))
        for obj in by_frame.get(frame, []) if frame is not None else []:
            if obj.name in robot_node.colors:
                node = robot_node.vis[robot_node.joint_paths[int(obj.parentJoint)]][node_name(obj.name)]
                add(node, robot_node.colors[obj.name], mask)
    return clips


def controls_html(cases: Sequence[str], groups: Mapping[str, Sequence[str]], duration: float) -> str:
    """The playback bar and the toggles (HTML + script run after the scene is loaded).

    ``groups``: checkbox label -> scene paths below ``/meshcat/wbcvfi/<case>/`` it shows/hides
    (e.g. ``{"robots": ["robot"], "ee_ball": ["constraints/ee_ball"]}``).
    """
    boxes = "".join(f'<label><input type="checkbox" checked data-wbcvfi-group="{i}"> {_esc(name)}</label><br>'
                    for i, name in enumerate(groups))
    data = json.dumps({"cases": list(cases), "groups": [list(p) for p in groups.values()], "duration": duration})
    return _CONTROLS.format(boxes=boxes, duration=f"{duration:.2f}", data=data)


def _esc(text: str) -> str:
    return str(text).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


_CONTROLS = """<div id="wbcvfi-playbar">
  <button id="wbcvfi-play" type="button">pause</button>
  <input id="wbcvfi-time" type="range" min="0" max="{duration}" step="0.01" value="0">
  <span id="wbcvfi-clock">0.00 / {duration} s</span>
</div>
<div id="wbcvfi-toggles"><b>show</b><br>{boxes}</div>
<script>
function wbcvfi_controls(viewer) {{
  const cfg = {data};
  const A = viewer.animator, play = document.getElementById("wbcvfi-play");
  const slider = document.getElementById("wbcvfi-time"), clock = document.getElementById("wbcvfi-clock");
  const now = () => A.actions.length ? A.actions[0].time : 0;
  let dragging = false;
  const show = () => {{
    const t = Math.min(now(), cfg.duration);
    if (!dragging) slider.value = t;
    clock.textContent = t.toFixed(2) + " / " + cfg.duration.toFixed(2) + " s";
    play.textContent = A.playing ? "pause" : "play";
    requestAnimationFrame(show);
  }};
  play.addEventListener("click", () => {{
    if (A.playing) {{ A.pause(); return; }}
    if (now() >= cfg.duration - 1e-6) A.reset();
    A.play();
  }});
  slider.addEventListener("input", () => {{ dragging = true; A.pause(); A.seek(parseFloat(slider.value)); }});
  slider.addEventListener("change", () => {{ dragging = false; }});
  for (const box of document.querySelectorAll("[data-wbcvfi-group]")) {{
    box.addEventListener("change", () => {{
      for (const c of cfg.cases) for (const p of cfg.groups[parseInt(box.dataset.wbcvfiGroup)]) {{
        viewer.scene_tree.find(["meshcat", "wbcvfi", c].concat(p.split("/"))).set_property("visible", box.checked);
      }}
      viewer.set_dirty();
    }});
  }}
  requestAnimationFrame(show);
}}
</script>
"""
