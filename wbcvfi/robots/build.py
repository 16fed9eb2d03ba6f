"""Helpers to build Pinocchio models in code: joints with bodies and frames, capsule geometry,
validated inertias.  Used by the N-DOF chain, the mobile bases and the DH builder.

Units: m, rad, kg, kg m^2, N, N m, m/s, rad/s.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from wbcvfi.errors import ShapeError

#: RGBA colour given to geometry built in code.
DEFAULT_COLOR = np.array([0.55, 0.6, 0.7, 1.0])


@dataclass(frozen=True)
class JointLimits:
    """Symmetric velocity/effort limits and position bounds of a 1-DOF joint (SI units)."""

    lower: float
    upper: float
    velocity: float
    effort: float


def inertia_from_parameters(mass: float, com: Sequence[float], inertia: np.ndarray, *, what: str = "link") -> pin.Inertia:
    """A :class:`pinocchio.Inertia` from mass (kg), CoM (m) and 3x3 inertia about the CoM (kg m^2).

    Raises ``ValueError`` unless the parameters are physically valid: mass > 0, the inertia
    symmetric positive definite with principal moments obeying the triangle inequality.
    """
    com = np.asarray(com, dtype=float)
    inertia = np.asarray(inertia, dtype=float)
    if com.shape != (3,) or inertia.shape != (3, 3):
        raise ShapeError(f"{what}: com must have shape (3,), inertia (3, 3); got {com.shape}, {inertia.shape}")
    if not mass > 0:
        raise ValueError(f"{what}: mass must be > 0 kg, got {mass}")
    if not np.allclose(inertia, inertia.T, atol=1e-12):
        raise ValueError(f"{what}: inertia must be symmetric")
    moments = np.linalg.eigvalsh(inertia)
    if moments[0] <= 0 or moments[2] > moments[0] + moments[1] + 1e-12:
        raise ValueError(f"{what}: inertia principal moments {moments} violate positivity or the triangle inequality")
    return pin.Inertia(float(mass), com, inertia)


def capsule_between(p0: Sequence[float], p1: Sequence[float], radius: float) -> tuple[coal.Capsule, pin.SE3] | None:
    """A capsule of ``radius`` (m) whose axis segment joins ``p0`` and ``p1``, and its placement.

    The caps stick out by ``radius`` beyond the end points. ``None`` for a degenerate segment.
    """
    p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    if length < 1e-9:
        return None
    z = axis / length
    rot = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), z).matrix()
    return coal.Capsule(radius, length), pin.SE3(rot, 0.5 * (p0 + p1))


class ModelBuilder:
    """Accumulates a :class:`pinocchio.Model` with matching collision and visual models."""

    def __init__(self, name: str) -> None:
        self.model = pin.Model()
        self.model.name = name
        self.collision = pin.GeometryModel()
        self.visual = pin.GeometryModel()

    def add_joint(
        self,
        name: str,
        joint_model: pin.JointModel,
        placement: pin.SE3,
        limits: JointLimits,
        *,
        parent: int = 0,
    ) -> int:
        """Add a 1-DOF joint at ``placement`` in joint ``parent``; returns its index. Adds a joint frame."""
        one = np.ones(1)
        jid = self.model.addJoint(parent, joint_model, placement, name, limits.effort * one, limits.velocity * one,
                                  limits.lower * one, limits.upper * one)
        self.model.addJointFrame(jid, -1)
        return int(jid)

    def add_body(self, name: str, joint: int, inertia: pin.Inertia, placement: pin.SE3 | None = None) -> int:
        """Attach a body frame ``name`` at ``placement`` in ``joint``; ``inertia`` is expressed in it."""
        placement = pin.SE3.Identity() if placement is None else placement
        self.model.appendBodyToJoint(joint, inertia, placement)
        return self.add_frame(name, joint, placement, pin.FrameType.BODY)

    def add_frame(self, name: str, joint: int, placement: pin.SE3, kind: pin.FrameType = pin.FrameType.OP_FRAME) -> int:
        """Add a frame rigidly attached to ``joint`` at ``placement``; returns its index."""
        parent_frame = self.model.getFrameId(self.model.names[joint], pin.FrameType.JOINT) if joint > 0 else 0
        return int(self.model.addFrame(pin.Frame(name, joint, parent_frame, placement, kind)))

    def add_geometry(self, name: str, frame: int, shape: coal.CollisionGeometry, placement: pin.SE3,
                     color: np.ndarray = DEFAULT_COLOR) -> None:
        """Add ``shape`` at ``placement`` (relative to frame ``frame``) to both geometry models."""
        joint = self.model.frames[frame].parentJoint
        in_joint = self.model.frames[frame].placement * placement
        for gmodel in (self.collision, self.visual):
            obj = pin.GeometryObject(name, joint, frame, in_joint, shape)
            obj.meshColor = np.asarray(color, dtype=float)
            gmodel.addGeometryObject(obj)


def remove_pairs_in_contact(model: pin.Model, collision: pin.GeometryModel, q: np.ndarray, margin: float = 0.0) -> int:
    """Deactivate collision pairs closer than ``margin`` (m) at configuration ``q``; returns how many.

    For models built in code, geometries that touch in the reference configuration are
    treated like adjacent links (never checked).
    """
    data, gdata = model.createData(), pin.GeometryData(collision)
    pin.updateGeometryPlacements(model, data, collision, gdata, q)
    touching = []
    for k, pair in enumerate(collision.collisionPairs):
        pin.computeDistance(collision, gdata, k)
        if gdata.distanceResults[k].min_distance <= margin:
            touching.append(pair)
    for pair in touching:
        collision.removeCollisionPair(pair)
    return len(touching)
