"""CDTS parts of an experiment (thesis §4.5.1, §6.1.3): the absolute frame as a task/tilt frame and the
relative pose held by an equality.

A config with ``cdts: {frames: [F1, F2]}`` may name the frame ``cdts_absolute`` in a ``point_plane`` or
``position`` task and in a ``tilt_cone`` constraint, and add ``equalities: {NAME: {type: cdts_relative_pose}}``.
Each entry of ``frames`` is a frame name or ``{frame, offset: [x, y, z], rotation: {axis, angle}}`` (a
site in that frame, e.g. the right gripper turned by π so both grippers' frames point alike and the
absolute frame has a vertical axis). The terms come from :class:`~wbcvfi.kinematics.cdts.CooperativeFrames`
(first order: velocity control only):

- point p of the absolute frame (with an offset): J_p = translation Jacobian of x_abs · P;
- its signed distance to a plane: :func:`~wbcvfi.vfi.distances.point_to_plane_distance_terms`;
- the tilt margin f_safe − ||l − l_ref||² of an axis l of x_abs: :func:`~wbcvfi.vfi.angle.line_angle_terms`;
- the relative pose held: J_ξ,rel q̇ = 0 with the relative twist Jacobian (6 independent rows, (5.2)).

Monitored: the drift of the relative pose from its initial value, translation [m] and rotation [rad].
"""

from __future__ import annotations

from typing import Any

import numpy as np

from wbcvfi.control.controllers import Equality
from wbcvfi.control.tasks import TaskTerms
from wbcvfi.dq import algebra as dqa
from wbcvfi.dq.primitives import line_from_pose
from wbcvfi.errors import ConfigError
from wbcvfi.kinematics import Kinematics
from wbcvfi.kinematics.cdts import CooperativeFrames
from wbcvfi.kinematics.jacobians import line_jacobian, translation_jacobian
from wbcvfi.vfi.angle import cone_bound, line_angle_terms, upper_margin
from wbcvfi.vfi.distances import point_to_plane_distance_terms
from wbcvfi.vfi.types import DistanceTerms

__all__ = ["ABSOLUTE", "check_config", "cooperative_frames", "absolute_point", "absolute_plane_terms", "absolute_tilt_terms",
           "relative_pose_equality", "relative_pose_drift"]

ABSOLUTE = "cdts_absolute"


def cooperative_frames(spec: dict[str, Any] | None, kin: Kinematics) -> CooperativeFrames | None:
    """The CDTS frames of the config's ``cdts`` entry (None if absent)."""
    if not spec:
        return None
    if len(spec["frames"]) != 2:
        raise ConfigError(f"cdts.frames: the CDTS needs exactly two frames, got {len(spec['frames'])}")
    sites = []
    for i, f in enumerate(spec["frames"]):
        if isinstance(f, str):
            sites.append(kin.site(f))
            continue
        unknown = set(f) - {"frame", "offset", "rotation"}
        if unknown or "frame" not in f:
            raise ConfigError(f"cdts.frames.{i}: expected a frame name or {{frame, offset, rotation}}; "
                              f"unknown keys {sorted(unknown)}" if unknown else f"cdts.frames.{i}: missing key 'frame'")
        rot = f.get("rotation") or {"axis": [0.0, 0.0, 1.0], "angle": 0.0}
        axis = np.asarray(rot["axis"], dtype=float)
        if axis.shape != (3,) or not np.linalg.norm(axis) > 0:
            raise ConfigError(f"cdts.frames.{i}.rotation.axis: expected a non-zero 3-vector, got {rot['axis']!r}")
        offset = dqa.from_axis_angle(axis / np.linalg.norm(axis), float(rot["angle"]),
                                     np.asarray(f.get("offset") or [0.0, 0.0, 0.0], dtype=float))
        sites.append(kin.site(f["frame"], offset))
    return CooperativeFrames(kin, sites)


def check_config(cfg: dict[str, Any], coop: CooperativeFrames | None) -> None:
    """Where the config names ``cdts_absolute``: a ``cdts`` entry must exist and control be velocity-level."""
    tasks = {"task": cfg.get("task"), **{f"phases.{n}.task": p["task"] for n, p in (cfg.get("phases") or {}).items()}}
    users = [f"{where}.frame" for where, t in tasks.items() if t is not None and t.get("frame") == ABSOLUTE]
    users += [f"constraints.{n}.frame" for n, c in (cfg.get("constraints") or {}).items() if c.get("frame") == ABSOLUTE]
    for where in users:
        if coop is None:
            raise ConfigError(f"{where}: frame {ABSOLUTE!r} needs a top-level 'cdts: {{frames: [F1, F2]}}' entry")
        if cfg["controller"]["type"] != "velocity":
            raise ConfigError(f"{where}: the CDTS absolute frame is available to velocity control only (controller.type: "
                              f"{cfg['controller']['type']}); no time derivative of its Jacobian yet")


def _need(coop: CooperativeFrames | None, second_order: bool, where: str) -> CooperativeFrames:
    if coop is None:
        raise ConfigError(f"{where}: frame {ABSOLUTE!r} needs a top-level 'cdts: {{frames: [F1, F2]}}' entry")
    if second_order:
        raise ConfigError(f"{where}: the CDTS absolute frame is available to velocity control only "
                          "(no time derivative of its Jacobian yet)")
    return coop


def absolute_point(coop: CooperativeFrames, offset: Any) -> tuple[np.ndarray, np.ndarray]:
    """Point (4,) of the absolute frame (offset [m] in that frame) and its translation Jacobian (4, n)."""
    x, J = coop.x_abs, coop.J_abs
    if offset is not None:
        P = dqa.from_translation(np.asarray(offset, dtype=float))
        x, J = dqa.mul(x, P), dqa.haminus8(P) @ J
    return dqa.translation(x), translation_jacobian(x, J)


def absolute_plane_terms(coop: CooperativeFrames | None, offset: Any, plane: Any, t: float, second_order: bool,
                         name: str) -> DistanceTerms:
    """Signed distance [m] of the absolute-frame point to a (possibly moving) plane obstacle."""
    coop = _need(coop, second_order, name).update()
    p, J_p = absolute_point(coop, offset)
    s = plane.state(t)
    return point_to_plane_distance_terms(p, J_p, s.value, s.dot, s.ddot, names=[name])


def absolute_position_task(coop: CooperativeFrames | None, offset: Any, target: np.ndarray,
                           second_order: bool) -> TaskTerms:
    """Position task e = p − target [m] of the absolute-frame point."""
    coop = _need(coop, second_order, "task").update()
    p, J_p = absolute_point(coop, offset)
    return TaskTerms(p[1:] - target, J_p[1:], name="absolute position")


def absolute_tilt_terms(coop: CooperativeFrames | None, axis: str, reference: Any, phi_safe: float,
                        second_order: bool, name: str) -> DistanceTerms:
    """Tilt-cone margin f_safe − ||l − l_ref||² (≥ 0 inside) of ``axis`` of the absolute frame (§4.2)."""
    coop = _need(coop, second_order, name).update()
    l = line_from_pose(coop.x_abs, axis)[:4]
    J_l = line_jacobian(coop.x_abs, coop.J_abs, axis)[:4]
    ref = np.r_[0.0, np.asarray(reference, dtype=float) / np.linalg.norm(reference)]
    return upper_margin(line_angle_terms(l, J_l, ref, names=[name]), cone_bound(phi_safe), names=[name])


def relative_pose_equality(coop: CooperativeFrames | None, name: str) -> Equality:
    """J_ξ,rel q̇ = 0 (6 rows): the relative pose of the two frames is held (ẋ_rel = 0)."""
    if coop is None:
        raise ConfigError(f"equalities.{name}: a cdts_relative_pose equality needs a top-level 'cdts' entry")
    coop.update()
    return Equality(coop.relative_twist_jacobian(), np.zeros(6), name)


def relative_pose_drift(x_rel: np.ndarray, x_rel0: np.ndarray) -> tuple[float, float]:
    """(translation [m], rotation angle [rad]) of x_rel0* x_rel: how far the relative pose moved."""
    d = dqa.mul(dqa.conj(x_rel0), x_rel)
    w = min(1.0, abs(float(d[0])))
    return float(np.linalg.norm(dqa.translation(d)[1:])), 2.0 * float(np.arccos(w))
