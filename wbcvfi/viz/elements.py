"""What a replay or live viewer draws besides the robot, read from an experiment configuration.

* :func:`environment_specs`: the obstacles (balls, boxes, table tops, planes) as environment-object
  specs of :mod:`wbcvfi.viz.meshcat_scene`; moving obstacles get their trajectory elsewhere (the
  run's ``obstacles/NAME`` signals, or the live loop).
* :func:`constraint_elements`: what the controller enforces in a case, as translucent shapes:

  ===============  =====================================================================
  point_point      safe sphere of radius d_safe around the obstacle point (moves with it)
  point_plane      the boundary plane (the plane shifted by d_safe along its normal)
  point_line       safe cylinder of radius d_safe around a robot line (e.g. the torso axis)
  tilt_cone        the cone of allowed directions (half-angle phi_safe about ``reference``),
                   apex at the frame, plus the frame axis it bounds (a thin rod)
  cup              a cup on a tilt-cone frame whose task point is offset along the cone axis
                   (cup experiments: the bottom of the cup is the task point); in every case
  ===============  =====================================================================

  Elements are world-fixed (``frame is None and obstacle is None``), fixed in a robot frame
  (``frame`` + ``placement``; only the position follows the frame when ``world_rotation`` is set) or
  centred on an obstacle (``obstacle``). Coal rows and joint-limit cones have no shape: in a replay
  links and obstacles turn red while in contact instead.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

#: Half the edge of a drawn plane (m): planes are unbounded, drawn as a square around a point of interest.
PLANE_HALF = 0.2
TABLE_HALF = 0.6  # plane obstacles (tables, walls) are drawn larger
CONE_HEIGHT = 0.15  # m, length of a drawn tilt cone
CUP_RADIUS = 0.035  # m
#: RGBA of the drawn elements: pink (constraints) and grey (planes), hues away from the case colours and contact red.
COLORS = {"sphere": (0.95, 0.35, 0.75, 0.6), "plane": (0.62, 0.62, 0.65, 0.35), "cylinder": (0.95, 0.35, 0.75, 0.5),
          "cone": (0.95, 0.45, 0.8, 0.35), "rod": (0.6, 0.1, 0.45, 1.0), "cup": (0.95, 0.95, 0.9, 1.0)}


@dataclass
class Element:
    """One drawn constraint (module docstring). Sizes in m, rad."""

    name: str
    kind: Literal["sphere", "plane", "cylinder", "cone", "rod", "cup"]
    size: tuple[float, ...]  # sphere (r,); plane (lx, ly); cylinder/rod/cup (r, length); cone (height, half-angle)
    color: tuple[float, float, float, float]
    frame: str | None = None  # robot frame the element is fixed in
    obstacle: str | None = None  # obstacle the element is centred on
    placement: np.ndarray | None = None  # 4x4 in the frame (or in the world when both are None)
    world_rotation: np.ndarray | None = None  # 3x3: orientation fixed in the world (follows the frame's position)


def _axis(name: str) -> np.ndarray:
    return np.eye(3)["xyz".index(name)]


def _frame_z_to(direction: np.ndarray) -> np.ndarray:
    """A rotation whose z axis is the unit ``direction``."""
    n = np.asarray(direction, dtype=float)
    n = n / np.linalg.norm(n)
    helper = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, n)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(n, x), n])


def _pose(R: np.ndarray, p: Any) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, np.asarray(p, dtype=float)
    return T


def environment_specs(cfg: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Drawing specs of every obstacle of ``cfg`` (validated experiment or case config).

    Shapes (sphere, box) at their static position or start; ``kind: plane`` obstacles (tables,
    walls) as translucent squares of edge 2 * TABLE_HALF through their position.
    """
    specs: list[dict[str, Any]] = []
    for name, spec in (cfg.get("obstacles") or {}).items():
        motion = spec.get("motion") or {}
        position = motion.get("position", motion.get("start", [0.0, 0.0, 0.0]))
        shape = spec.get("shape")
        if shape and shape["type"] in ("sphere", "box"):
            d: dict[str, Any] = {"name": name, "type": shape["type"], "position": list(position)}
            d["size"] = shape["radius"] if shape["type"] == "sphere" else shape["size"]
            if not spec.get("collision", True):
                d["color"] = [0.95, 0.75, 0.1, 0.9]  # an object to touch (not an obstacle)
            specs.append(d)
        elif shape and shape["type"] == "plane" or spec.get("kind") == "plane":
            normal = (shape or {}).get("normal", spec.get("normal", [0.0, 0.0, 1.0]))
            specs.append({"name": name, "type": "plane", "size": [2 * TABLE_HALF] * 2,
                          "pose": _pose(_frame_z_to(normal), position)})
    return specs


def _obstacle_point(cfg: Mapping[str, Any], name: str) -> np.ndarray | None:
    spec = (cfg.get("obstacles") or {}).get(name)
    if spec is None:
        return None
    motion = spec.get("motion") or {}
    return np.asarray(motion.get("position", motion.get("start", [0.0, 0.0, 0.0])), dtype=float)


def _plane(cfg: Mapping[str, Any], plane: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """(point, unit normal) of an inline plane or a plane obstacle."""
    if isinstance(plane, Mapping):
        n = np.asarray(plane["normal"], dtype=float)
        return np.asarray(plane["point"], dtype=float), n / np.linalg.norm(n)
    spec = (cfg.get("obstacles") or {}).get(plane)
    if spec is None:
        return None
    n = np.asarray((spec.get("shape") or {}).get("normal", spec.get("normal", [0, 0, 1])), dtype=float)
    return _obstacle_point(cfg, plane), n / np.linalg.norm(n)


def constraint_elements(case_cfg: Mapping[str, Any], frame_position: Any = None) -> list[Element]:
    """The drawn constraints enforced in an expanded case config (``case_cfg["enforced"]``).

    ``frame_position(name) -> (3,)``: a robot frame's world position at the start (centres the
    drawn planes near the robot); default: the plane's own point.
    """
    enforced = set(case_cfg.get("enforced") or [])
    phases = case_cfg.get("phases") or {}
    for phase in case_cfg.get("phase_order") or []:  # phases: what any phase of the case enforces
        keep = (phases.get(phase) or {}).get("constraints", "all")
        enforced |= set(case_cfg.get("constraints") or {}) if keep == "all" else set(keep if isinstance(keep, list) else [])
    out: list[Element] = []
    for name, c in (case_cfg.get("constraints") or {}).items():
        if name not in enforced:
            continue
        kind = c["type"]
        robot = c.get("robot") or {}
        frames = robot.get("frame")
        frame = frames[0] if isinstance(frames, list) else frames
        if kind == "point_point" and _obstacle_point(case_cfg, c["obstacle"]) is not None:
            out.append(Element(f"{name} (d_safe {c['d_safe']:g} m)", "sphere", (float(c["d_safe"]),),
                               COLORS["sphere"], obstacle=c["obstacle"], placement=np.eye(4)))
        elif kind == "point_plane":
            plane = _plane(case_cfg, c["plane"])
            if plane is None:
                continue
            p, n = plane
            p = p + float(c.get("d_safe", 0.0)) * n
            near = p if frame_position is None or frame is None else np.asarray(frame_position(frame), dtype=float)
            centre = near - np.dot(near - p, n) * n  # the point of the plane nearest the robot point
            out.append(Element(f"{name} (plane)", "plane", (2 * PLANE_HALF, 2 * PLANE_HALF), COLORS["plane"],
                               placement=_pose(_frame_z_to(n), centre)))
        elif kind == "point_line" and isinstance(c["line"], Mapping) and "frame" in c["line"]:
            line = c["line"]
            R = _frame_z_to(_axis(line.get("axis", "z")))
            origin = np.asarray(line.get("offset") or [0.0, 0.0, 0.0], dtype=float)
            out.append(Element(f"{name} (d_safe {c['d_safe']:g} m)", "cylinder", (float(c["d_safe"]), 0.8),
                               COLORS["cylinder"], frame=line["frame"], placement=_pose(R, origin)))
        elif kind == "tilt_cone" and c["frame"] != "cdts_absolute":
            axis = _axis(c["axis"])
            out.append(Element(f"{name} (phi_safe {c['phi_safe']:g} rad)", "cone",
                               (CONE_HEIGHT, float(c["phi_safe"])), COLORS["cone"], frame=c["frame"],
                               placement=np.eye(4), world_rotation=_frame_z_to(c["reference"])))
            out.append(Element(f"{name} (axis)", "rod", (0.004, CONE_HEIGHT), COLORS["rod"], frame=c["frame"],
                               placement=_pose(_frame_z_to(axis), 0.5 * CONE_HEIGHT * axis)))
    cup = _cup(case_cfg)
    return out + ([cup] if cup is not None else [])


def _cup(case_cfg: Mapping[str, Any]) -> Element | None:
    """The held cup (drawn in every case, enforced or not): on a tilt-cone frame that is also the task
    frame, from the frame origin to the task point (the cup bottom) when that lies on the cone axis."""
    task = case_cfg.get("task") or {}
    for c in (case_cfg.get("constraints") or {}).values():
        if (c["type"] != "tilt_cone" or task.get("frame") != c["frame"] or task.get("offset") is None
                or c["frame"] == "cdts_absolute"):  # the CDTS absolute frame is no model frame (not drawn)
            continue
        bottom = np.asarray(task["offset"], dtype=float)
        length = float(np.linalg.norm(bottom))
        if length > 1e-6 and abs(abs(np.dot(bottom / length, _axis(c["axis"]))) - 1) < 1e-6:
            return Element("cup", "cup", (CUP_RADIUS, length), COLORS["cup"], frame=c["frame"],
                           placement=_pose(_frame_z_to(-bottom), 0.5 * bottom))
    return None


def case_elements(case_configs: Mapping[str, Mapping[str, Any]], robot: Any,
                  trajectories: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> dict[str, list[Element]]:
    """:func:`constraint_elements` of every case with a trajectory, planes centred near the robot
    point at the case's first configuration."""
    import pinocchio as pin

    out = {}
    data = robot.model.createData()
    for case, (_, q) in trajectories.items():
        if case not in case_configs:
            continue
        pin.framesForwardKinematics(robot.model, data, np.asarray(q[0], dtype=float))

        def frame_position(name: str) -> np.ndarray:
            return np.array(data.oMf[robot.model.getFrameId(name)].translation) if robot.model.existFrame(name) \
                else np.zeros(3)

        out[case] = constraint_elements(case_configs[case], frame_position)
    return out
