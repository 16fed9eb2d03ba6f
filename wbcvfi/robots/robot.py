"""The :class:`Robot` container: a Pinocchio model with its geometry, limits and constraints.

Units: positions in m (prismatic) or rad (revolute), velocities in m/s or rad/s, efforts in
N or N m, masses in kg, inertias in kg m^2.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
import pinocchio as pin

from wbcvfi.errors import UnknownNameError, check_shape

#: Placeholder bound used for unbounded coordinates by :meth:`Robot.random_configuration` (rad, or m).
UNBOUNDED_SAMPLE_RANGE = np.pi
#: Pinocchio marks "no limit" with +-DBL_MAX; anything beyond this magnitude is treated as unbounded.
_UNBOUNDED = 1e300


@runtime_checkable
class VelocityConstraint(Protocol):
    """Constraints linear in the generalized velocity: ``A(q) v = 0`` (e.g. rolling without slip)."""

    def matrix(self, q: np.ndarray) -> np.ndarray:
        """``A(q)``, shape (m, nv)."""

    def matrix_dot(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Time derivative ``dA/dt`` along ``v``, shape (m, nv); ``A q̈ = -Ȧ v`` keeps ``A v = 0``."""


@dataclass(eq=False)
class Robot:
    """A robot of the catalogue (or built in code): model, geometry and reference configuration.

    Attributes:
        name: catalogue name (e.g. ``"ur5"``).
        model: the Pinocchio kinematic/dynamic model (possibly reduced: locked joints removed).
        collision_model: collision geometry, with the active collision pairs set up
            (all pairs between bodies on different joints, minus the SRDF-disabled ones).
        visual_model: visual geometry (meshes), no pairs.
        q0: reference configuration, shape (nq,), within the position limits.
        description: one-line human description.
        key_frames: role -> frame name for frames experiments need (e.g. ``{"tool": "tool0"}``).
        reference_configurations: named configurations (SRDF group states, reduced), incl. ``"q0"``.
        constraint: velocity constraint ``A(q) v = 0`` or ``None`` (unconstrained).
        source: where the model came from (URDF path, or ``"built in code"``).
    """

    name: str
    model: pin.Model
    collision_model: pin.GeometryModel
    visual_model: pin.GeometryModel
    q0: np.ndarray
    description: str = ""
    key_frames: dict[str, str] = field(default_factory=dict)
    reference_configurations: dict[str, np.ndarray] = field(default_factory=dict)
    constraint: VelocityConstraint | None = None
    source: str = "built in code"

    def __post_init__(self) -> None:
        self.q0 = np.array(self.q0, dtype=float)
        check_shape("q0", self.q0, (self.model.nq,))
        self.reference_configurations.setdefault("q0", self.q0.copy())

    # ----------------------------------------------------------------------------- sizes, names
    @property
    def nq(self) -> int:
        """Number of configuration coordinates."""
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        """Number of velocity coordinates (tangent space dimension)."""
        return int(self.model.nv)

    @property
    def n_constraints(self) -> int:
        """Number ``m`` of velocity constraint rows (0 when unconstrained)."""
        return 0 if self.constraint is None else int(self.constraint.matrix(self.q0).shape[0])

    @property
    def dof(self) -> int:
        """Degrees of freedom of motion: ``nv - m``."""
        return self.nv - self.n_constraints

    @property
    def joint_names(self) -> list[str]:
        """Names of the movable joints, in model order (the universe joint is excluded)."""
        return [str(n) for n in list(self.model.names)[1:]]

    @property
    def frame_names(self) -> list[str]:
        """Names of all frames of the model, in model order."""
        return [str(f.name) for f in self.model.frames]

    def frame_id(self, name: str) -> int:
        """Index of frame ``name``; raises :class:`UnknownNameError` listing the valid frames."""
        if not self.model.existFrame(name):
            raise UnknownNameError("frame", name, self.frame_names, where=f"robot {self.name!r}")
        return int(self.model.getFrameId(name))

    def joint_id(self, name: str) -> int:
        """Index of joint ``name``; raises :class:`UnknownNameError` listing the movable joints."""
        if not self.model.existJointName(name) or name == "universe":
            raise UnknownNameError("joint", name, self.joint_names, where=f"robot {self.name!r}")
        return int(self.model.getJointId(name))

    # ------------------------------------------------------------------------------------ limits
    @property
    def lower(self) -> np.ndarray:
        """Lower position limits, shape (nq,) (rad or m; +-1.8e308 where unbounded)."""
        return np.array(self.model.lowerPositionLimit, dtype=float)

    @property
    def upper(self) -> np.ndarray:
        """Upper position limits, shape (nq,) (rad or m; +-1.8e308 where unbounded)."""
        return np.array(self.model.upperPositionLimit, dtype=float)

    @property
    def velocity_limit(self) -> np.ndarray:
        """Velocity limits (symmetric), shape (nv,) (rad/s or m/s)."""
        return np.array(self.model.velocityLimit, dtype=float)

    @property
    def effort_limit(self) -> np.ndarray:
        """Effort limits (symmetric), shape (nv,) (N m or N)."""
        return np.array(self.model.effortLimit, dtype=float)

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        """True when ``lower - tol <= q <= upper + tol`` for every coordinate."""
        q = np.asarray(q, dtype=float)
        check_shape("q", q, (self.nq,))
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    # ------------------------------------------------------------------------------ constraints
    def constraint_matrix(self, q: np.ndarray) -> np.ndarray:
        """``A(q)`` of the velocity constraints ``A(q) v = 0``, shape (m, nv); (0, nv) if none."""
        q = np.asarray(q, dtype=float)
        check_shape("q", q, (self.nq,))
        if self.constraint is None:
            return np.zeros((0, self.nv))
        return self.constraint.matrix(q)

    def constraint_matrix_dot(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``Ȧ(q, v)``, shape (m, nv): with ``b = -Ȧ v``, ``A q̈ = b`` keeps ``A v = 0``."""
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        check_shape("q", q, (self.nq,))
        check_shape("v", v, (self.nv,))
        if self.constraint is None:
            return np.zeros((0, self.nv))
        return self.constraint.matrix_dot(q, v)

    # ------------------------------------------------------------------------------------- misc
    def data(self) -> pin.Data:
        """A fresh :class:`pinocchio.Data` for :attr:`model`."""
        return self.model.createData()

    def collision_data(self) -> pin.GeometryData:
        """A fresh :class:`pinocchio.GeometryData` for :attr:`collision_model`."""
        return pin.GeometryData(self.collision_model)

    def collision_pair_names(self) -> list[tuple[str, str]]:
        """Active collision pairs as (geometry name, geometry name)."""
        objs = self.collision_model.geometryObjects
        return [(objs[p.first].name, objs[p.second].name) for p in self.collision_model.collisionPairs]

    def random_configuration(self, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """A configuration drawn uniformly within the position limits, shape (nq,).

        Unbounded coordinates are drawn in ``[-pi, pi]``; quaternions (free-flyer, spherical
        joints) are drawn uniformly on the unit sphere and unit-complex coordinates of
        continuous joints from an angle in ``[-pi, pi]``.
        """
        rng = np.random.default_rng(rng)
        lo, hi = self.lower, self.upper
        unbounded = (np.abs(lo) > _UNBOUNDED) | (np.abs(hi) > _UNBOUNDED)
        lo = np.where(unbounded, -UNBOUNDED_SAMPLE_RANGE, lo)
        hi = np.where(unbounded, UNBOUNDED_SAMPLE_RANGE, hi)
        q = rng.uniform(lo, hi)
        for joint in self.model.joints[1:]:
            _fix_manifold_coordinates(joint, q, rng)
        return q

    def copy(self) -> Robot:
        """An independent copy (model, geometry models, arrays and dicts are copied)."""
        return dataclasses.replace(
            self,
            model=self.model.copy(),
            collision_model=self.collision_model.copy(),
            visual_model=self.visual_model.copy(),
            q0=self.q0.copy(),
            key_frames=dict(self.key_frames),
            reference_configurations={k: v.copy() for k, v in self.reference_configurations.items()},
        )

    def __repr__(self) -> str:
        return (f"Robot(name={self.name!r}, nq={self.nq}, nv={self.nv}, constraints={self.n_constraints}, "
                f"geometries={self.collision_model.ngeoms})")


def _fix_manifold_coordinates(joint: pin.JointModel, q: np.ndarray, rng: np.random.Generator) -> None:
    """Overwrite the non-Euclidean coordinates of ``joint`` in ``q`` with a valid random value."""
    kind = joint.shortname()
    i = joint.idx_q
    if kind in ("JointModelFreeFlyer", "JointModelSpherical"):
        start = i + 3 if kind == "JointModelFreeFlyer" else i
        quat = rng.normal(size=4)
        q[start:start + 4] = quat / np.linalg.norm(quat)
    elif kind.startswith("JointModelRUB") or kind == "JointModelPlanar":
        start = i + 2 if kind == "JointModelPlanar" else i
        angle = rng.uniform(-np.pi, np.pi)
        q[start:start + 2] = (np.cos(angle), np.sin(angle))
