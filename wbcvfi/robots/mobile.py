"""UR5 on a planar mobile base: holonomic, or differential drive (rolling constraint, thesis 5.48).

The base coordinates (x, y, yaw) are realised as a prismatic-x joint, a prismatic-y joint
(both along the world axes) and a revolute-z joint, so nq = nv = 3 + 6 = 9.  The yaw joint
carries the chassis: a 0.7 x 0.5 x 0.3 m box of 60 kg, centred 0.25 m above the ground; the UR5
is bolted on its top face (0.4 m high), 0.15 m ahead of the centre.

The differential-drive variant adds the no-lateral-slip constraint
``-sin(yaw) ẋ + cos(yaw) ẏ = 0`` (thesis eq. 5.48), so it has 9 coordinates but 8 DOF.
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from wbcvfi.errors import check_shape
from wbcvfi.robots.build import JointLimits, ModelBuilder
from wbcvfi.robots.erd import TALOS_SRDF, UR5_KEY_FRAMES, UR5_Q0, UR5_SRDF, UR5_URDF, ur5_parts
from wbcvfi.robots.robot import Robot
from wbcvfi.robots.sources import erd_file, setup_collision_pairs

BASE_SIZE = np.array([0.7, 0.5, 0.3])  # m (x, y, z)
BASE_MASS = 60.0  # kg
BASE_CENTER_HEIGHT = 0.25  # m above the ground
MOUNT = np.array([0.15, 0.0, BASE_CENTER_HEIGHT + 0.5 * BASE_SIZE[2]])  # UR5 base in the chassis frame (m)
TRANSLATION_LIMITS = JointLimits(-10.0, 10.0, velocity=1.0, effort=500.0)  # m, m/s, N
YAW_LIMITS = JointLimits(-np.inf, np.inf, velocity=1.5, effort=200.0)  # rad, rad/s, N m
BASE_COLOR = np.array([0.3, 0.3, 0.35, 1.0])


@dataclass(frozen=True)
class RollingConstraint:
    """Differential-drive rolling without lateral slip: ``-sin(yaw) v_x + cos(yaw) v_y = 0``.

    ``x_v``, ``y_v``, ``yaw_v`` are velocity indices of the base coordinates, ``yaw_q`` the
    configuration index of the yaw angle (rad), ``nv`` the model's velocity dimension.
    """

    x_v: int
    y_v: int
    yaw_v: int
    yaw_q: int
    nv: int

    def matrix(self, q: np.ndarray) -> np.ndarray:
        """``A(q)``, shape (1, nv): ``A v`` is the lateral velocity of the base (m/s)."""
        yaw = float(q[self.yaw_q])
        a = np.zeros((1, self.nv))
        a[0, self.x_v], a[0, self.y_v] = -np.sin(yaw), np.cos(yaw)
        return a

    def matrix_dot(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``Ȧ = dA/dq · v``, shape (1, nv) (1/s)."""
        check_shape("v", np.asarray(v), (self.nv,))
        yaw, yaw_rate = float(q[self.yaw_q]), float(v[self.yaw_v])
        a_dot = np.zeros((1, self.nv))
        a_dot[0, self.x_v], a_dot[0, self.y_v] = -np.cos(yaw) * yaw_rate, -np.sin(yaw) * yaw_rate
        return a_dot


def _base_builder(mount_at: np.ndarray = MOUNT) -> tuple[ModelBuilder, int]:
    """The planar base alone; returns the builder and the index of the mounting frame (at ``mount_at``, m)."""
    b = ModelBuilder("mobile_base")
    jx = b.add_joint("base_x_joint", pin.JointModelPX(), pin.SE3.Identity(), TRANSLATION_LIMITS)
    jy = b.add_joint("base_y_joint", pin.JointModelPY(), pin.SE3.Identity(), TRANSLATION_LIMITS, parent=jx)
    jyaw = b.add_joint("base_yaw_joint", pin.JointModelRZ(), pin.SE3.Identity(), YAW_LIMITS, parent=jy)
    center = pin.SE3(np.eye(3), np.array([0.0, 0.0, BASE_CENTER_HEIGHT]))
    chassis = b.add_body("mobile_base_link", jyaw, pin.Inertia.FromBox(BASE_MASS, *BASE_SIZE), center)
    b.add_geometry("mobile_base_link_box", chassis, coal.Box(*BASE_SIZE), pin.SE3.Identity(), BASE_COLOR)
    mount = b.add_frame("ur5_mount" if mount_at is MOUNT else "top_mount", jyaw, pin.SE3(np.eye(3), np.asarray(mount_at)))
    return b, mount


def _mobile(name: str, description: str, nonholonomic: bool, top: Robot | tuple, mount_at: np.ndarray,
            extra_disabled: list[tuple[str, str]], key_frames: dict[str, str], q0: np.ndarray,
            references: dict[str, np.ndarray] | None = None, source: str = "") -> Robot:
    """A robot (``top``: a Robot, or (model, collision, visual)) bolted on the planar base at ``mount_at``
    (chassis frame, m); with ``nonholonomic`` the rolling constraint (5.48) is attached."""
    base, mount = _base_builder(mount_at)
    parts = (top.model, top.collision_model, top.visual_model) if isinstance(top, Robot) else top
    arm, arm_collision, arm_visual = parts
    model, collision = pin.appendModel(base.model, arm, base.collision, arm_collision, mount, pin.SE3.Identity())
    _, visual = pin.appendModel(base.model, arm, base.visual, arm_visual, mount, pin.SE3.Identity())
    model.name = name
    srdf = erd_file(TALOS_SRDF) if isinstance(top, Robot) else erd_file(UR5_SRDF)
    setup_collision_pairs(model, collision, srdf, extra_disabled=extra_disabled)
    constraint = None
    if nonholonomic:
        x, y, yaw = (model.joints[model.getJointId(n)] for n in ("base_x_joint", "base_y_joint", "base_yaw_joint"))
        constraint = RollingConstraint(x.idx_v, y.idx_v, yaw.idx_v, yaw.idx_q, model.nv)
    return Robot(
        name=name, model=model, collision_model=collision, visual_model=visual,
        q0=np.concatenate([np.zeros(3), q0]), description=description, key_frames=key_frames,
        constraint=constraint, source=source,
        **({"reference_configurations": {k: np.concatenate([np.zeros(3), q]) for k, q in references.items()}}
           if references else {}),
    )


def _mobile_ur5(name: str, description: str, nonholonomic: bool) -> Robot:
    key_frames = {**UR5_KEY_FRAMES, "base": "mobile_base_link", "arm_base": UR5_KEY_FRAMES["base"], "mount": "ur5_mount"}
    return _mobile(name, description, nonholonomic, ur5_parts(), MOUNT,
                   [("mobile_base_link", "base_link"), ("mobile_base_link", "shoulder_link")], key_frames, UR5_Q0,
                   source=f"built in code + {erd_file(UR5_URDF)}")


def mobile_holonomic_ur5() -> Robot:
    """UR5 on a holonomic planar base (x, y, yaw): nq = nv = 9, no constraint."""
    return _mobile_ur5("mobile_holonomic_ur5", "UR5 on a holonomic planar base (x, y, yaw), 9 DOF", False)


def mobile_diffdrive_ur5() -> Robot:
    """UR5 on a differential-drive base: nq = nv = 9 with one rolling constraint (8 DOF)."""
    return _mobile_ur5("mobile_diffdrive_ur5",
                       "UR5 on a differential-drive base (x, y, yaw + no-slip constraint), 9 coords, 8 DOF", True)


TALOS_MOUNT = np.array([-0.05, 0.0, BASE_CENTER_HEIGHT + 0.5 * BASE_SIZE[2]])  # soles on the chassis top (m)


def mobile_diffdrive_talos_bimanual() -> Robot:
    """Talos torso + both arms (legs locked, standing on the chassis) on a differential-drive base:
    nq = nv = 3 + 16 = 19 with one rolling constraint (18 DOF); the mobile bimanual setup of §6.1.3."""
    from wbcvfi.robots.erd import TALOS_KEY_FRAMES, TALOS_URDF, talos_bimanual

    top = talos_bimanual()
    feet = [f.name for f in top.model.frames if f.name.startswith(("leg_", "base_link"))]
    key_frames = {**TALOS_KEY_FRAMES, "base": "mobile_base_link", "mount": "top_mount"}
    return _mobile("mobile_diffdrive_talos_bimanual",
                   "Talos torso + both arms on a differential-drive base (x, y, yaw + no-slip), 19 coords, 18 DOF",
                   True, top, TALOS_MOUNT, [("mobile_base_link", f) for f in feet], key_frames, top.q0,
                   references=top.reference_configurations, source=f"built in code + {erd_file(TALOS_URDF)}")
