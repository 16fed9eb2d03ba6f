"""N-DOF serial chain built in code (the 50-DOF manipulator of the thesis' DQGP validation).

Joint ``joint_i`` (i = 1..n) is revolute about z for odd i and about y for even i, so the chain
is non-planar.  Link i runs ``link_length`` along the x axis of joint frame i; the next joint
sits at its end.  Inertias are deterministic (seeded) and physically valid: each link is a solid
box of jittered size, with jittered off-axis CoM and a rotated principal frame, so the inertia
tensor about the CoM is full.  Each link carries a capsule collision/visual geometry.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from wbcvfi.robots.build import JointLimits, ModelBuilder, capsule_between, inertia_from_parameters
from wbcvfi.robots.robot import Robot
from wbcvfi.robots.sources import setup_collision_pairs

GRAVITY = 9.81  # m/s^2
VELOCITY_LIMIT = 5.0  # rad/s


def _link_inertia(rng: np.random.Generator, length: float, radius: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Random but valid (mass kg, CoM m, inertia about CoM kg m^2) of a link along x."""
    mass = 0.8 + 0.4 * rng.random()
    com = np.array([0.5 * length, 0.0, 0.0]) + rng.uniform(-0.1, 0.1, 3) * np.array([length, radius, radius])
    a, b, c = np.array([length, 2 * radius, 2 * radius]) * rng.uniform(0.8, 1.2, 3)
    principal = mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    rot = pin.exp3(rng.normal(scale=0.3, size=3))
    return mass, com, rot @ principal @ rot.T


def build_chain(n: int = 50, seed: int = 0, link_length: float = 0.1, radius: float = 0.02) -> Robot:
    """An ``n``-DOF serial chain with alternating z / y revolute axes (see module docstring).

    Args:
        n: number of joints (>= 1).
        seed: seed of the link inertia jitter (same seed, same model).
        link_length: distance between successive joints (m).
        radius: capsule radius of the link geometry (m).

    Position limits are +-pi rad, velocity limits 5 rad/s, effort limits twice the static
    torque of the fully stretched distal sub-chain (N m).  ``q0`` is a gentle deterministic bend.
    """
    if int(n) != n or n < 1:
        raise ValueError(f"chain: n must be a positive integer, got {n!r}")
    if link_length <= 0 or radius <= 0:
        raise ValueError("chain: link_length and radius must be > 0 m")
    n = int(n)
    rng = np.random.default_rng(seed)
    links = [_link_inertia(rng, link_length, radius) for _ in range(n)]
    masses = np.array([m for m, _, _ in links])
    # static torque of joint i: sum over distal links k of m_k g (lever arm, stretched chain)
    levers = np.array([[(k - i) * link_length + links[k][1][0] if k >= i else 0.0 for k in range(n)]
                       for i in range(n)])
    efforts = 2.0 * GRAVITY * levers @ masses

    b = ModelBuilder(f"chain{n}")
    offset = pin.SE3(np.eye(3), np.array([link_length, 0.0, 0.0]))
    parent = 0
    for i, (mass, com, inertia) in enumerate(links, start=1):
        joint_model = pin.JointModelRZ() if i % 2 else pin.JointModelRY()
        limits = JointLimits(-np.pi, np.pi, VELOCITY_LIMIT, float(efforts[i - 1]))
        placement = pin.SE3.Identity() if i == 1 else offset
        parent = b.add_joint(f"joint_{i}", joint_model, placement, limits, parent=parent)
        frame = b.add_body(f"link_{i}", parent, inertia_from_parameters(mass, com, inertia, what=f"link_{i}"))
        shape, where = capsule_between(np.zeros(3), offset.translation, radius)
        b.add_geometry(f"link_{i}_capsule", frame, shape, where)
    b.add_frame("tool", parent, offset)

    adjacent = [(f"link_{i}", f"link_{i + 1}") for i in range(1, n)]
    setup_collision_pairs(b.model, b.collision, extra_disabled=adjacent)
    q0 = 0.3 * np.sin(0.7 * np.arange(1, n + 1) + 0.5)
    return Robot(
        name="chain", model=b.model, collision_model=b.collision, visual_model=b.visual, q0=q0,
        description=f"{n}-DOF serial chain, alternating z/y revolute axes, built in code",
        key_frames={"base": "universe", "tool": "tool"},
    )
