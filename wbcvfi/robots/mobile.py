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
from wbcvfi.robots.erd import UR5_KEY_FRAMES, UR5_Q0, UR5_SRDF, UR5_URDF, ur5_parts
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


def _base_builder() -> tuple[ModelBuilder, int]:
    """The planar base alone; returns the builder and the index of the UR5 mounting frame."""
    b = ModelBuilder("mobile_base")
    jx = b.add_joint("base_x_joint", pin.JointModelPX(), pin.SE3.Identity(), TRANSLATION_LIMITS)
    jy = b.add_joint("base_y_joint", pin.JointModelPY(), pin.SE3.Identity(), TRANSLATION_LIMITS, parent=jx)
    jyaw = b.add_joint("base_yaw_joint", pin.JointModelRZ(), pin.SE3.Identity(), YAW_LIMITS, parent=jy)
    center = pin.SE3(np.eye(3), np.array([0.0, 0.0, BASE_CENTER_HEIGHT]))
    chassis = b.add_body("mobile_base_link", jyaw, pin.Inertia.FromBox(BASE_MASS, *BASE_SIZE), center)
    b.add_geometry("mobile_base_link_box", chassis, coal.Box(*BASE_SIZE), pin.SE3.Identity(), BASE_COLOR)
    mount = b.add_frame("ur5_mount", jyaw, pin.SE3(np.eye(3), MOUNT))
    return b, mount


def _mobile_ur5(name: str, description: str, nonholonomic: bool) -> Robot:
    base, mount = _base_builder()
    arm, arm_collision, arm_visual = ur5_parts()
    model, collision = pin.appendModel(base.model, arm, base.collision, arm_collision, mount, pin.SE3.Identity())
    _, visual = pin.appendModel(base.model, arm, base.visual, arm_visual, mount, pin.SE3.Identity())
    model.name = name
    setup_collision_pairs(model, collision, erd_file(UR5_SRDF),
                          extra_disabled=[("mobile_base_link", "base_link"), ("mobile_base_link", "shoulder_link")])
    constraint = None
    if nonholonomic:
        x, y, yaw = (model.joints[model.getJointId(n)] for n in ("base_x_joint", "base_y_joint", "base_yaw_joint"))
        constraint = RollingConstraint(x.idx_v, y.idx_v, yaw.idx_v, yaw.idx_q, model.nv)
    key_frames = {**UR5_KEY_FRAMES, "base": "mobile_base_link", "arm_base": UR5_KEY_FRAMES["base"], "mount": "ur5_mount"}
    return Robot(
        name=name, model=model, collision_model=collision, visual_model=visual,
        q0=np.concatenate([np.zeros(3), UR5_Q0]), description=description, key_frames=key_frames,
        constraint=constraint, source=f"built in code + {erd_file(UR5_URDF)}",
    )


def mobile_holonomic_ur5() -> Robot:
    """UR5 on a holonomic planar base (x, y, yaw): nq = nv = 9, no constraint."""
    return _mobile_ur5("mobile_holonomic_ur5", "UR5 on a holonomic planar base (x, y, yaw), 9 DOF", False)


def mobile_diffdrive_ur5() -> Robot:
    """UR5 on a differential-drive base: nq = nv = 9 with one rolling constraint (8 DOF)."""
    return _mobile_ur5("mobile_diffdrive_ur5",
                       "UR5 on a differential-drive base (x, y, yaw + no-slip constraint), 9 coords, 8 DOF", True)
