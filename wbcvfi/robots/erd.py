"""Robots from example-robot-data: UR5, Panda (fingers locked) and Talos variants.

Every builder returns a fresh :class:`~wbcvfi.robots.robot.Robot`; URDF parsing is cached in
:func:`wbcvfi.robots.sources.load_urdf`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from wbcvfi.robots.robot import Robot
from wbcvfi.robots.sources import (
    erd_file,
    load_urdf,
    reduce_model,
    restrict_configuration,
    setup_collision_pairs,
    srdf_configurations,
)

UR5_URDF = "ur_description/urdf/ur5_robot.urdf"
UR5_SRDF = "ur_description/srdf/ur5.srdf"
PANDA_URDF = "panda_description/urdf/panda.urdf"
PANDA_SRDF = "panda_description/srdf/panda.srdf"
TALOS_URDF = "talos_data/robots/talos_reduced.urdf"
TALOS_SRDF = "talos_data/srdf/talos.srdf"

#: Hand-set UR5 reference (rad): elbow bent, wrist 2 at -pi/2, tool pointing down; far from
#: the elbow, wrist and shoulder singularities.
UR5_Q0 = np.array([0.0, -1.2, 1.6, -1.97, -1.5708, 0.0])
UR5_KEY_FRAMES = {"base": "base", "tool": "tool0", "ee": "ee_link", "wrist": "wrist_3_link"}

PANDA_ARM = [f"panda_joint{i}" for i in range(1, 8)]
PANDA_KEY_FRAMES = {"base": "panda_link0", "flange": "panda_link8", "hand": "panda_hand", "tool": "panda_hand_tcp"}

TALOS_TORSO = ["torso_1_joint", "torso_2_joint"]
TALOS_LEFT_ARM = [f"arm_left_{i}_joint" for i in range(1, 8)]
TALOS_RIGHT_ARM = [f"arm_right_{i}_joint" for i in range(1, 8)]
TALOS_LOCKED_IN_FULL = ["head_1_joint", "head_2_joint", "gripper_left_joint", "gripper_right_joint"]
TALOS_KEY_FRAMES = {
    "base": "base_link",
    "torso": "torso_2_link",
    "torso_1": "torso_1_link",
    "left_gripper": "gripper_left_base_link",
    "right_gripper": "gripper_right_base_link",
    "left_wrist": "arm_left_7_link",
    "right_wrist": "arm_right_7_link",
    "left_tool": "wrist_left_ft_tool_link",
    "right_tool": "wrist_right_ft_tool_link",
    "left_sole": "left_sole_link",
    "right_sole": "right_sole_link",
    "head": "head_2_link",
}


def ur5() -> Robot:
    """Universal Robots UR5 (example-robot-data ``ur5_robot.urdf``), fixed base, 6 DOF."""
    model, collision, visual = load_urdf(UR5_URDF)
    setup_collision_pairs(model, collision, erd_file(UR5_SRDF))
    return Robot(
        name="ur5", model=model, collision_model=collision, visual_model=visual, q0=UR5_Q0.copy(),
        description="Universal Robots UR5, fixed base, 6 DOF", key_frames=dict(UR5_KEY_FRAMES),
        source=str(erd_file(UR5_URDF)),
    )


def panda() -> Robot:
    """Franka Emika Panda arm, 7 DOF; fingers locked at the SRDF ``default`` state (0.001 m)."""
    model, collision, visual = load_urdf(PANDA_URDF)
    configs = srdf_configurations(model, erd_file(PANDA_SRDF))
    q_full = configs["default"]
    reduced, (collision, visual) = reduce_model(model, [collision, visual], keep=PANDA_ARM, q_ref=q_full)
    setup_collision_pairs(reduced, collision, erd_file(PANDA_SRDF))
    refs = {k: restrict_configuration(model, reduced, q) for k, q in configs.items()}
    return Robot(
        name="panda", model=reduced, collision_model=collision, visual_model=visual, q0=refs["default"],
        description="Franka Emika Panda arm, fingers locked, 7 DOF", key_frames=dict(PANDA_KEY_FRAMES),
        reference_configurations=refs, source=str(erd_file(PANDA_URDF)),
    )


def _talos(name: str, description: str, keep: Sequence[str] | None, lock: Sequence[str] | None) -> Robot:
    """Talos from ``talos_reduced.urdf`` with a free-flyer root, reduced at ``half_sitting``.

    With ``keep`` every other joint, the free-flyer root included, is locked at half-sitting:
    the result is fixed-base with the pelvis 1.019 m above the ground and the soles on it.
    """
    model, collision, visual = load_urdf(TALOS_URDF, free_flyer=True)
    configs = srdf_configurations(model, erd_file(TALOS_SRDF))
    q_full = configs["half_sitting"]
    reduced, (collision, visual) = reduce_model(model, [collision, visual], keep=keep, lock=lock, q_ref=q_full)
    setup_collision_pairs(reduced, collision, erd_file(TALOS_SRDF))
    refs = {k: restrict_configuration(model, reduced, q) for k, q in configs.items()}
    return Robot(
        name=name, model=reduced, collision_model=collision, visual_model=visual, q0=refs["half_sitting"],
        description=description, key_frames=dict(TALOS_KEY_FRAMES), reference_configurations=refs,
        source=str(erd_file(TALOS_URDF)),
    )


def talos() -> Robot:
    """Full Talos humanoid, free-flyer root, head and grippers locked: nq = 35, nv = 34."""
    return _talos("talos", "PAL Talos humanoid, free-flyer root, head and grippers locked, 6 + 28 DOF",
                  keep=None, lock=TALOS_LOCKED_IN_FULL)


def talos_upper_body() -> Robot:
    """Talos torso (2) + left arm (7), fixed base, rest locked at half-sitting: 9 DOF."""
    return _talos("talos_upper_body", "Talos torso (2) + left arm (7), fixed base, 9 DOF",
                  keep=TALOS_TORSO + TALOS_LEFT_ARM, lock=None)


def talos_bimanual() -> Robot:
    """Talos torso (2) + both arms (7 + 7), fixed base, rest locked at half-sitting: 16 DOF."""
    return _talos("talos_bimanual", "Talos torso (2) + both arms (7 + 7), fixed base, 16 DOF",
                  keep=TALOS_TORSO + TALOS_LEFT_ARM + TALOS_RIGHT_ARM, lock=None)


def ur5_parts() -> tuple[pin.Model, pin.GeometryModel, pin.GeometryModel]:
    """Copies of the UR5 model and geometry models (no pairs set), for building on top of it."""
    return load_urdf(UR5_URDF)
