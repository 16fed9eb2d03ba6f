"""CDTS parts of an experiment (thesis §4.5.1, §6.1.3): the absolute frame as a task/tilt frame and the
relative pose held by an equality.

A config with ``cdts: {frames: [F1, F2]}`` may name the frame ``cdts_absolute`` in a ``point_plane`` or
``position`` task and in a ``tilt_cone`` constraint, and add ``equalities: {NAME: {type: cdts_relative_pose}}``.
Each entry of ``frames`` is a frame name or ``{frame, offset: [x, y, z], rotation: {axis, angle}}`` (a
site in that frame, e.g. the right gripper turned by π so both grippers' frames point alike and the
absolute frame has a vertical axis). All the engine's terms of one pair of frames come from one compiled call
per state (q, q̇, t), shared by the task, the tilt cone and the equality (:class:`CooperativeStep`,
:mod:`wbcvfi.engine.cdts_rows`): the jets [x, ẋ, J̇ q̇, J] of x_rel and x_abs by forward-mode differentiation
(:mod:`wbcvfi.kinematics.cdts_jets`, :func:`absolute_jets`), then

- point p of the absolute frame (with an offset): the jet of translation(x_abs · P) (the position task);
- its signed distance to a plane (3.8)-(3.9) and the tilt margin f_safe − ||l − l_ref||² of an axis l of x_abs
  (4.28) (:class:`AbsoluteRow`, the rows' jets by the compiled row formulas of :mod:`wbcvfi.vfi.compiled` on the
  point's or the axis's jet; :class:`AbsolutePlaneTask`, :class:`AbsoluteTiltCone`);
- the relative pose held: J_ξ,rel q̇ = −g e_rel with the relative twist Jacobian (6 independent rows, (5.2)).

The matrix formulas below, (CD.1)-(CD.4) (:func:`cooperative_rates`, :func:`half_pose_rates`, :func:`absolute_point`),
stay as the numpy oracle of those jets, and :func:`absolute_plane_terms` / :func:`absolute_tilt_terms` (the
library's :func:`~wbcvfi.vfi.distances.point_to_plane_distance_terms` and :func:`~wbcvfi.vfi.angle.line_angle_terms`
on those matrices) as that of the rows (tests/test_cdts_jets.py, tests/test_cdts_step.py, tests/test_torque_level.py).

Second order (acceleration and torque control; the thesis stayed at velocity level). With the two sites'
x_i, J_i, ẋ_i and J̇_i (:meth:`~wbcvfi.kinematics.Kinematics.pose_jacobian_derivatives`) and ẋ_r = J_rel q̇:

    J̇_rel = H+8(ẋ2*) J1 + H+8(x2*) J̇1 + H−8(ẋ1) C8 J2 + H−8(x1) C8 J̇2                          (CD.1)
    x_r^½:  r_h = s / ρ, s = 1 + r_r, ρ = ||s||  (= exp(½ log r_r), the same branch),  p_h = p_r / 2,
            J_rh = D J_r,  D = (I − r_h r_hᵀ) / ρ,
            J̇_rh = Ḋ J_r + D J̇_r,  Ḋ = −(ṙ_h r_hᵀ + r_h ṙ_hᵀ) / ρ − D ρ̇ / ρ,  ṙ_h = D ṙ_r,  ρ̇ = r_hᵀ ṙ_r   (CD.2)
            D(x_h) = ½ p_h r_h:  J_hD = ½ (H−4(r_h) J_ph + H+4(p_h) J_rh),
            J̇_hD = ½ (H−4(ṙ_h) J_ph + H−4(r_h) J̇_ph + H+4(ṗ_h) J_rh + H+4(p_h) J̇_rh)               (CD.3)
    J̇_abs = H−8(ẋ_h) J2 + H−8(x_h) J̇2 + H+8(ẋ2) J_h + H+8(x2) J̇_h                              (CD.4)

(J_p, J_p,h the translation Jacobians of x_r and x_h; J̇_ph = ½ J̇_pr by the product rule on p = 2 D(x) P(x)*.)
With J̇_abs every absolute-frame term gets its J̇ q̇ from the library's derivative formulas (translation,
line, the distance and angle functions) — the jets give the same J̇ q̇ directly — and the relative pose is held at
acceleration level,

    J_ξ,rel q̈ = −J̇_ξ,rel q̇ − 2 g J_ξ,rel q̇ − g² e_rel                                             (CD.5)

(J̇_ξ,rel of (5.2) differentiated; e_rel = [φ; Rᵀ Δp] of x_rel0* x_rel, g [1/s] the Baumgarte rate, critically
damped; g = 0 at velocity level gives the thesis's J_ξ,rel q̇ = 0).

Monitored: the drift of the relative pose from its initial value, translation [m] and rotation [rad].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from wbcvfi.control.controllers import Equality
from wbcvfi.control.tasks import TaskTerms, distance_task
from wbcvfi.dq import algebra as dqa
from wbcvfi.dq.primitives import AXES, line_from_pose
from wbcvfi.dq.quaternion import haminus4, hamiplus4
from wbcvfi.engine.cdts_rows import (ABSOLUTE, FRAMES, TWIST, AbsoluteRow, CooperativeStep, cooperative_step, need,
                                     offset_dq)
from wbcvfi.engine.items import ExternalConstraint, ExternalTask, Monitor, cone_monitor
from wbcvfi.errors import ConfigError
from wbcvfi.kinematics import Kinematics
from wbcvfi.kinematics.cdts import CooperativeFrames
from wbcvfi.kinematics.cdts_jets import frame_point_jet
from wbcvfi.kinematics.jacobians import (line_jacobian, line_jacobian_derivative, translation_jacobian,
                                         translation_jacobian_derivative)
from wbcvfi.vfi.angle import _cone_bound_cached, line_angle_terms, upper_margin
from wbcvfi.vfi.distances import point_to_plane_distance_terms
from wbcvfi.vfi.types import DistanceTerms

__all__ = ["ABSOLUTE", "check_config", "cooperative_frames", "CooperativeRates", "cooperative_rates", "half_pose_rates",
           "absolute_point", "absolute_jets", "absolute_plane_terms", "absolute_position_task", "absolute_tilt_terms",
           "AbsoluteRow", "AbsoluteTiltCone", "AbsolutePositionTask", "AbsolutePlaneTask", "RelativePoseHold",
           "relative_pose_drift", "CooperativeStep", "cooperative_step", "needs_poses"]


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
    """Where the config names ``cdts_absolute``, a ``cdts`` entry must exist."""
    tasks = {"task": cfg.get("task"), **{f"phases.{n}.task": p["task"] for n, p in (cfg.get("phases") or {}).items()}}
    users = [f"{where}.frame" for where, t in tasks.items() if t is not None and t.get("frame") == ABSOLUTE]
    users += [f"constraints.{n}.frame" for n, c in (cfg.get("constraints") or {}).items() if c.get("frame") == ABSOLUTE]
    for where in users:
        need(coop, where)


def _with_poses(coop: CooperativeFrames) -> None:
    """The matrix formulas read the Kinematics' DQ poses: compute them at its state if the last update skipped
    them (``poses=False``: the engine's compiled items read only q and v)."""
    kin = coop.kin
    if not getattr(kin, "poses_current", True) and kin.q is not None:
        kin.update(kin.q, kin.v)


# ------------------------------------------------------------------------------ second order (CD.1)-(CD.4)
def half_pose_rates(xr: np.ndarray, J_r: np.ndarray, J_r_dot: np.ndarray,
                    v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x_h = x_r^½ (8,), its Jacobian J_h (8, n) and J̇_h (8, n) from x_r, J_rel, J̇_rel and q̇ (CD.2)-(CD.3).

    The square root of the unit rotation r_r is (1 + r_r) / ||1 + r_r|| (singular only at a half turn,
    r_r = −1, as exp(½ log r_r) is); the translation of x_r^½ is p_r / 2 (Def. A.23)."""
    r, Jr, Jrd = xr[:4], J_r[:4], J_r_dot[:4]
    s = r + np.array([1.0, 0.0, 0.0, 0.0])
    rho = float(np.linalg.norm(s))
    rh = s / rho
    D = (np.eye(4) - np.outer(rh, rh)) / rho
    r_dot = Jr @ v
    rh_dot = D @ r_dot
    rho_dot = float(rh @ r_dot)
    D_dot = -(np.outer(rh_dot, rh) + np.outer(rh, rh_dot)) / rho - D * (rho_dot / rho)
    J_rh, J_rh_dot = D @ Jr, D_dot @ Jr + D @ Jrd
    x_r_dot = J_r @ v
    ph = 0.5 * dqa.translation(xr)
    J_ph = 0.5 * translation_jacobian(xr, J_r)
    J_ph_dot = 0.5 * translation_jacobian_derivative(xr, J_r, x_r_dot, J_r_dot)
    ph_dot = J_ph @ v
    J_hD = 0.5 * (haminus4(rh) @ J_ph + hamiplus4(ph) @ J_rh)
    J_hD_dot = 0.5 * (haminus4(rh_dot) @ J_ph + haminus4(rh) @ J_ph_dot + hamiplus4(ph_dot) @ J_rh
                      + hamiplus4(ph) @ J_rh_dot)
    xh = np.concatenate([rh, 0.5 * (hamiplus4(ph) @ rh)])
    return xh, np.vstack([J_rh, J_hD]), np.vstack([J_rh_dot, J_hD_dot])


@dataclass
class CooperativeRates:
    """The CDTS frames and their first and second-order terms at the last ``kin.update(q, v)``: poses
    ``x_abs``/``x_rel`` (8,), Jacobians (8, n), their time derivatives ``J_abs_dot``/``J_rel_dot`` (8, n)
    ((CD.1), (CD.4)) and the rates ``x_abs_dot``/``x_rel_dot`` (8,)."""

    x_abs: np.ndarray
    J_abs: np.ndarray
    J_abs_dot: np.ndarray
    x_rel: np.ndarray
    J_rel: np.ndarray
    J_rel_dot: np.ndarray
    v: np.ndarray

    @property
    def x_abs_dot(self) -> np.ndarray:
        return self.J_abs @ self.v

    @property
    def x_rel_dot(self) -> np.ndarray:
        return self.J_rel @ self.v


def cooperative_rates(coop: CooperativeFrames) -> CooperativeRates:
    """:class:`CooperativeRates` of ``coop`` at the last ``kin.update(q, v)`` (cached per (q, v)); J_abs and
    J_rel are those of :class:`CooperativeFrames`, J̇_rel is (CD.1) and J̇_abs (CD.4)."""
    kin = coop.kin
    if kin.v is None:
        raise ConfigError("the CDTS second-order terms need the joint velocities (kin.update(q, v))")
    key = (kin.q.tobytes(), kin.v.tobytes())
    cached = getattr(coop, "_rates", None)
    if cached is not None and cached[0] == key:
        return cached[1]
    _with_poses(coop)
    coop.update()
    v = kin.v
    (x1, x2), (J1, J2), (xd1, xd2), (Jd1, Jd2) = kin.pose_jacobian_derivatives(coop.sites)
    sg = coop.sign  # site 1's sign for x_r of non-negative real part (relative_sign)
    x1, J1, xd1, Jd1 = sg * x1, sg * J1, sg * xd1, sg * Jd1
    J_rel_dot = (dqa.hamiplus8(dqa.conj(xd2)) @ J1 + dqa.hamiplus8(dqa.conj(x2)) @ Jd1
                 + dqa.haminus8(xd1) @ (dqa.C8 @ J2) + dqa.haminus8(x1) @ (dqa.C8 @ Jd2))          # (CD.1)
    xh, J_h, J_h_dot = half_pose_rates(coop.x_rel, coop.J_rel, J_rel_dot, v)             # (CD.2)-(CD.3)
    J_abs_dot = (dqa.haminus8(J_h @ v) @ J2 + dqa.haminus8(xh) @ Jd2 + dqa.hamiplus8(xd2) @ J_h
                 + dqa.hamiplus8(x2) @ J_h_dot)                                                    # (CD.4)
    out = CooperativeRates(coop.x_abs, coop.J_abs, J_abs_dot, coop.x_rel, coop.J_rel, J_rel_dot, v.copy())
    coop._rates = (key, out)
    return out


# ------------------------------------------------------------------------------ terms
def absolute_point(coop: CooperativeFrames, offset: Any, second_order: bool = False
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Point (4,) of the absolute frame (offset [m] in that frame), its translation Jacobian (4, n) and, at
    second order, that Jacobian's time derivative (4, n) (matrix formulas, (CD.4); the engine's terms use
    :func:`absolute_jets`: this is their oracle, and a user API)."""
    _with_poses(coop)
    coop.update()
    x, J = coop.x_abs, coop.J_abs
    Jd = None
    if second_order:
        rates = cooperative_rates(coop)
        Jd = rates.J_abs_dot
    if offset is not None:
        P = dqa.from_translation(np.asarray(offset, dtype=float))
        H = dqa.haminus8(P)
        x, J = dqa.mul(x, P), H @ J
        Jd = None if Jd is None else H @ Jd
    J_p = translation_jacobian(x, J)
    if Jd is None:
        return dqa.translation(x), J_p, None
    return dqa.translation(x), J_p, translation_jacobian_derivative(x, J, J @ coop.kin.v, Jd)


def absolute_jets(coop: CooperativeFrames) -> tuple[np.ndarray, np.ndarray]:
    """Jets (8, 3 + n) [x, ẋ, ẍ₀ = J̇ q̇, J] of the relative and the absolute pose at the last ``kin.update(q[, v])``
    (rates zero without v): forward mode on the formulas of (CD.1)-(CD.4) (:func:`~wbcvfi.kinematics.cdts_jets.cdts_jets`;
    :func:`cooperative_rates` gives them matrix by matrix as its oracle), computed with every other CDTS term of
    ``coop`` in one compiled call per state (:class:`~wbcvfi.engine.cdts_rows.CooperativeStep`; views of its block).
    The sites' pose jets come from the compiled forward pass (reading only q and v: no DQ poses of the Kinematics
    needed, see :func:`needs_poses`), or from the Kinematics for joints that pass does not cover."""
    return cooperative_step(coop).frames()


def needs_poses(coop: CooperativeFrames | None) -> bool:
    """Whether the CDTS terms of ``coop`` read the Kinematics' DQ poses (False when the compiled pass covers
    the model: the engine then skips them, ``needs_poses`` of its items)."""
    return coop is not None and cooperative_step(coop).needs_poses


def absolute_plane_terms(coop: CooperativeFrames | None, offset: Any, plane: Any, t: float, second_order: bool,
                         name: str) -> DistanceTerms:
    """Signed distance d = <p, n> − δ [m] of the absolute-frame point p (offset [m] in that frame) to a
    (possibly moving) plane n + ε δ (3.8)-(3.9), as :class:`DistanceTerms`: the library's
    :func:`~wbcvfi.vfi.distances.point_to_plane_distance_terms` on the matrices of :func:`absolute_point`
    (J̇_p of (CD.4) at second order). The numpy oracle of the engine's :class:`AbsoluteRow`."""
    coop = need(coop, name)
    p, J_p, J_p_dot = absolute_point(coop, offset, second_order)
    s = plane.state(t)
    extra = dict(J_r_dot=J_p_dot, q_dot=coop.kin.v) if second_order else {}
    return point_to_plane_distance_terms(p, J_p, s.value, s.dot, s.ddot, names=[name], **extra)


def absolute_position_task(coop: CooperativeFrames | None, offset: Any, target: np.ndarray,
                           second_order: bool) -> TaskTerms:
    """Position task e = p − target [m] of the absolute-frame point (ë = J q̈ + J̇ q̇ at second order)."""
    coop = need(coop, "task")
    P = frame_point_jet(absolute_jets(coop)[1], offset_dq(offset))
    return TaskTerms(P[1:, 0] - target, P[1:, 3:], None, P[1:, 2] if second_order else None,
                     name="absolute position")


def absolute_tilt_terms(coop: CooperativeFrames | None, axis: str, reference: Any, phi_safe: float,
                        second_order: bool, name: str) -> DistanceTerms:
    """Tilt-cone margin f_safe − f, f = ||l − l_ref||² (4.28), of ``axis`` l of the absolute frame about the
    fixed direction l_ref (§4.2, (4.26)-(4.30)), as :class:`DistanceTerms`: the library's
    :func:`~wbcvfi.vfi.angle.line_angle_terms` on the line Jacobians of x_abs (J̇_l from J̇_abs (CD.4) at
    second order). The numpy oracle of the engine's :class:`AbsoluteRow`."""
    coop = need(coop, name)
    if axis not in AXES:
        raise ConfigError(f"{name}: unknown axis {axis!r}; valid choices: x, y, z")
    _with_poses(coop)
    coop.update()
    x, J = coop.x_abs, coop.J_abs
    extra: dict[str, Any] = {}
    if second_order:
        v = cooperative_rates(coop).v
        extra = dict(qdot=v, J_l_dot=line_jacobian_derivative(x, J, J @ v, cooperative_rates(coop).J_abs_dot,
                                                              axis)[:4])
    ref = np.r_[0.0, np.asarray(reference, dtype=float) / np.linalg.norm(reference)]
    terms = line_angle_terms(line_from_pose(x, axis)[:4], line_jacobian(x, J, axis)[:4], ref, **extra)
    return upper_margin(terms, _cone_bound_cached(phi_safe), names=[name])


# ------------------------------------------------------------------------------ the engine's items (compiled rows)
class AbsoluteTiltCone(ExternalConstraint):
    """``tilt_cone`` on the CDTS absolute frame: the margin f_safe − f (4.28) of its ``axis`` about ``reference``
    (φ ≤ ``phi_safe`` [rad]), its jets from :class:`AbsoluteRow` (the engine), its terms from
    :func:`absolute_tilt_terms` (the numpy oracle); monitored as the angle φ (:func:`cone_monitor`)."""

    monitor_from_rows = True  # (deferred.RowsMonitor: built from the step's row value when read)

    def __init__(self, name: str, coop: CooperativeFrames | None, *, axis: str, reference: Any, phi_safe: float,
                 **options: Any) -> None:
        options.pop("side", None)  # a margin row f_safe − f ≥ 0
        phi = self.phi_safe = float(phi_safe)
        super().__init__(name, lambda kin, t, so: absolute_tilt_terms(coop, axis, reference, phi, so, name),
                         unit="rad", kind="tilt_cone", side="outside", **options)
        self.row = AbsoluteRow(coop, name, axis=axis, reference=reference, phi_safe=phi)
        self.needs_poses = needs_poses(coop)  # the compiled CDTS jets read only (q, v)

    def monitor(self, d: np.ndarray, q: np.ndarray) -> Monitor:
        """The angle φ [rad] of the margin row d against φ_safe (:func:`cone_monitor`; a function of d alone:
        ``monitor_from_rows``, the engine builds it when it is read, not in the control step)."""
        return cone_monitor(self.name, self.phi_safe, d)

    def jets(self, kin: Kinematics, t: float, v: np.ndarray | None) -> np.ndarray:
        """Jets (1, 3 + n) [d, ḋ, d̈₀, J] at the last ``kin.update`` (see :meth:`AbsoluteRow.jets`)."""
        return self.row.jets(t, v)


class AbsolutePositionTask(ExternalTask):
    """``position`` task on the CDTS absolute frame: e = p − ``target`` [m] of the frame point (``offset`` [m] in
    the frame); jets [e, ė, ë₀, J] (3, 3 + n) straight from the point's jet (ė = J q̇, ë₀ = J̇ q̇; 0 at first
    order; rows of the shared CDTS step, :class:`AbsoluteRow`), terms from :func:`absolute_position_task`."""

    def __init__(self, coop: CooperativeFrames | None, offset: Any, target: Any, *, name: str = "task") -> None:
        self._target = np.asarray(target, dtype=float).reshape(3)
        super().__init__(lambda kin, t, so: absolute_position_task(coop, offset, self.target, so), name=name)
        self.coop = need(coop, name)
        self.row = AbsoluteRow(coop, name, offset=offset, target=self._target)
        self.needs_poses = needs_poses(coop)  # the compiled CDTS jets read only (q, v)

    @property
    def target(self) -> np.ndarray:
        """The target position [m] (3,)."""
        return self._target

    @target.setter
    def target(self, value: Any) -> None:
        self._target = np.asarray(value, dtype=float).reshape(3)
        self.row.retarget(self._target)

    def jets(self, kin: Kinematics, t: float, v: np.ndarray | None) -> np.ndarray:
        """Task jets (3, 3 + n) at the last ``kin.update`` (the frame's rates are zero without q̇)."""
        return self.row.jets(t, v)


class AbsolutePlaneTask(ExternalTask):
    """``point_plane`` task on the CDTS absolute frame: e = d − ``distance`` [m] of the frame point (``offset``
    in the frame) to ``plane`` (3.8); jets from :class:`AbsoluteRow`, terms from :func:`absolute_plane_terms`."""

    def __init__(self, coop: CooperativeFrames | None, offset: Any, plane: Any, distance: float, *,
                 name: str = "task") -> None:
        self.distance = float(distance)
        super().__init__(lambda kin, t, so: distance_task(absolute_plane_terms(coop, offset, plane, t, so, name),
                                                          self.distance, name=name), name=name)
        self.row = AbsoluteRow(coop, name, offset=offset, plane=plane, distance=self.distance)
        self.needs_poses = needs_poses(coop)  # the compiled CDTS jets read only (q, v)

    def jets(self, kin: Kinematics, t: float, v: np.ndarray | None) -> np.ndarray:
        """Task jets (1, 3 + n) [e, ė, ë₀, J] at the last ``kin.update`` (ė = ζ at first order)."""
        return self.row.jets(t, v)


class RelativePoseHold:
    """``cdts_relative_pose`` equality: J_ξ,rel u = b, the relative pose held at its value at the first call.

    Velocity level (u = q̇): b = −g e_rel (g = 0: the thesis's J_ξ,rel q̇ = 0); acceleration level (u = q̈): (CD.5).
    J_ξ,rel and J̇_ξ,rel q̇ (5.2) are rows of the shared CDTS step (:class:`~wbcvfi.engine.cdts_rows.CooperativeStep`).
    """

    def __init__(self, coop: CooperativeFrames, name: str, gain: float = 0.0, second_order: bool = False) -> None:
        self.coop, self.name, self.gain, self.second_order = coop, name, float(gain), second_order
        self.reference: np.ndarray | None = None
        self.step = cooperative_step(coop)
        self.needs_poses = self.step.needs_poses  # the compiled CDTS jets read only (q, v)

    def __call__(self, kin: Kinematics) -> Equality:
        step = self.step
        if self.reference is None:
            out = step.block(None)
            self.reference = out[0:8, 0].copy()  # x_rel now
            step.set_hold(self.reference, self.gain, out)  # (e_rel, −g e_rel filled in: this block's)
        else:
            step.set_hold(self.reference, self.gain)  # (e_rel, −g e_rel computed with the block)
        out = step.block(None)
        J_xi = out[FRAMES:TWIST, 3:]  # J_ξ,rel (5.2)
        if not self.second_order:
            return Equality(J_xi, out[FRAMES:TWIST, 1], self.name)  # −g e_rel
        e, acc = out[FRAMES:TWIST, 0], out[FRAMES:TWIST, 2]  # e_rel and J̇_ξ,rel q̇
        xi = J_xi @ kin.v
        return Equality(J_xi, -acc - 2.0 * self.gain * xi - self.gain ** 2 * e, self.name)  # (CD.5)


def relative_pose_drift(x_rel: np.ndarray, x_rel0: np.ndarray) -> tuple[float, float]:
    """(translation [m], rotation angle [rad]) of x_rel0* x_rel: how far the relative pose moved."""
    d = dqa.mul(dqa.conj(x_rel0), x_rel)
    w = min(1.0, abs(float(d[0])))
    return float(np.linalg.norm(dqa.translation(d)[1:])), 2.0 * float(np.arccos(w))
