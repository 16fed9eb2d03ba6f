"""Multi-contact parts of an experiment (thesis §4.4–§4.5, §6.2, Table 6.2): support polygon, its area
as a task, CoM constraints against it, the plane-plane contact task and the contact equalities.

- **Support polygon**: the convex hull, in the ground plane, of the feet's sole corners (fixed world
  points taken at the initial configuration, feet held by equalities) and of the current contact
  sites (e.g. the left hand once on the table), counter-clockwise.
- ``support_area`` task: its area A (4.41) with J_A (4.54) (shoelace form, see
  :mod:`wbcvfi.vfi.support_polygon`); driven with η < 0 the area grows exponentially (§6.2.2).
- ``com_support`` constraint: the CoM ground projection kept inside the polygon shrunk by ``margin``
  (4.62): one point-to-plane row per hull edge (the hull is rebuilt every step: "the point-to-plane
  constraints are updated according to the multi-contact configuration"); monitored as the smallest
  signed distance to the edges [m].
- ``plane_plane`` task: π̃ = π(q) − π_d (4.55)–(4.56), compact rows [n; d].
- equalities: ``fixed_frame`` (J_ξ q̇ = 0, the frame's twist, (4.58)–(4.60): stationary feet, a fixed
  hand contact) and ``sliding_plane`` (J_π q̇ = 0, (4.61): the hand's plane held, sliding allowed),
  whose 4 compact plane rows have rank 3 and are reduced to an orthonormal basis of their row space.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from wbcvfi.control.controllers import Equality
from wbcvfi.control.tasks import TaskTerms
from wbcvfi.dq import algebra as dqa
from wbcvfi.dq.primitives import plane_from_pose
from wbcvfi.errors import ConfigError
from wbcvfi.kinematics import Kinematics
from wbcvfi.kinematics.jacobians import twist_jacobian
from wbcvfi.vfi.com import com_plane_distances, support_planes
from wbcvfi.vfi.plane_task import plane_task
from wbcvfi.vfi.support_polygon import support_polygon_area
from wbcvfi.vfi.types import DistanceTerms

__all__ = ["SupportPolygon", "euclidean", "fixed_frame_equality", "sliding_plane_equality", "plane_task_terms"]


def _hull(points: np.ndarray) -> np.ndarray:
    """Indices of the convex hull of 2-D points, counter-clockwise (monotone chain; collinear points dropped)."""
    order = np.lexsort((points[:, 1], points[:, 0]))

    def half(idx: Sequence[int]) -> list[int]:
        out: list[int] = []
        for i in idx:
            while len(out) >= 2:
                a, b = points[out[-2]], points[out[-1]]
                if (b[0] - a[0]) * (points[i][1] - a[1]) - (b[1] - a[1]) * (points[i][0] - a[0]) > 1e-12:
                    break
                out.pop()
            out.append(int(i))
        return out

    lower, upper = half(order), half(order[::-1])
    return np.array(lower[:-1] + upper[:-1])


class SupportPolygon:
    """Feet sole corners (fixed, from the initial configuration) and contact sites; hull, area and CoM rows."""

    def __init__(self, kin: Kinematics, feet: Sequence[str], foot_size: Sequence[float],
                 contacts: dict[str, str] | None = None) -> None:
        if len(foot_size) != 2 or min(foot_size) <= 0:
            raise ConfigError(f"foot_size must be [length, width] > 0 [m], got {list(foot_size)}")
        self.kin = kin
        self.feet = [kin.site(f) for f in feet]
        self.available = {name: kin.site(frame) for name, frame in (contacts or {}).items()}
        self.contacts: list[Any] = []  # the active contact sites (set per phase by :meth:`activate`)
        self.foot_size = np.asarray(foot_size, dtype=float)
        self.corners: np.ndarray | None = None

    def activate(self, names: Sequence[str]) -> None:
        """Make the named contacts part of the polygon (the others leave it)."""
        bad = [n for n in names if n not in self.available]
        if bad:
            raise ConfigError(f"unknown support contact(s) {bad}; valid choices: {', '.join(self.available) or '(none)'}")
        self.contacts = [self.available[n] for n in names]

    def _fixed_corners(self) -> np.ndarray:
        if self.corners is None:  # at the first call (the initial configuration): the feet are held after that
            lx, wy = 0.5 * self.foot_size
            local = np.array([[lx, wy, 0.0], [-lx, wy, 0.0], [-lx, -wy, 0.0], [lx, -wy, 0.0]])
            x = self.kin.poses(self.feet)
            pts = [dqa.translation(dqa.mul(xf, dqa.from_translation(c)))[1:] for xf in x for c in local]
            self.corners = np.array(pts)
        return self.corners

    def vertices(self) -> list[Any]:
        """Hull vertices in counter-clockwise order: fixed points (3,) and contact :class:`Site` objects."""
        fixed = self._fixed_corners()
        moving = dqa.translation(self.kin.poses(self.contacts))[:, 1:] if self.contacts else np.zeros((0, 3))
        pts = np.vstack([fixed, moving])
        items: list[Any] = [*fixed, *self.contacts]
        return [items[i] for i in _hull(pts[:, :2])]

    def points(self) -> np.ndarray:
        """Hull vertex positions (m, 3) [m], counter-clockwise."""
        return np.array([np.asarray(v, dtype=float) if not hasattr(v, "placement") else
                         dqa.translation(self.kin.poses(v))[1:] for v in self.vertices()])

    def area(self) -> float:
        """Area [m²] of the current support polygon."""
        from wbcvfi.vfi.support_polygon import polygon_area

        return float(polygon_area(self.points()))

    def area_task(self, name: str = "support_area") -> TaskTerms:
        """The area A [m²] as a task (the controller's η < 0 makes it grow); J_A from the contact sites."""
        terms = support_polygon_area(self.kin, self.vertices(), name=name)
        return TaskTerms(terms.d, terms.J, name=name)

    def com_terms(self, margin: float, name: str) -> DistanceTerms:
        """Signed distances [m] of the CoM projection to the hull edges shrunk by ``margin`` (≥ 0 inside)."""
        planes = support_planes(self.points(), margin=margin)
        return com_plane_distances(self.kin, planes, names=[f"{name}[{i}]" for i in range(len(planes))])


def euclidean(terms: DistanceTerms, q_dot: np.ndarray | None = None) -> DistanceTerms:
    """Distance d = √D [m] from squared-distance terms D (point–point, point–line), for tasks: J_d = J_D / 2d
    does not vanish at the target as J_D does (a squared-distance task converges slowly under damping).
    Second order (with ``q_dot``): d̈ = D̈ / 2d − Ḋ² / 4d³, returned as J̇ q̇ (+ ζ̇ = 0)."""
    d = np.sqrt(np.maximum(terms.d, 1e-24))
    J = terms.J / (2.0 * d)[:, None]
    zeta = terms.zeta / (2.0 * d)
    if q_dot is None or terms.Jdot_qdot is None:
        return DistanceTerms(d, J, zeta, names=list(terms.names))
    D_dot = terms.J @ q_dot + terms.zeta
    acc = (terms.Jdot_qdot + terms.zeta_dot) / (2.0 * d) - D_dot**2 / (4.0 * d**3)
    return DistanceTerms(d, J, zeta, acc, np.zeros(len(d)), list(terms.names))


def plane_task_terms(kin: Kinematics, frame: Any, axis: str, target: np.ndarray, name: str = "task") -> TaskTerms:
    """The plane-plane contact task (4.55): e = compact rows of π(q) − π_d, J = J_π."""
    t = plane_task(kin, frame, target, axis=axis, name=name)
    return TaskTerms(t.d, t.J, name=name)


def fixed_frame_equality(kin: Kinematics, frame: str, name: str) -> Equality:
    """J_ξ q̇ = 0 (6 rows): the frame's twist is zero (stationary foot (4.58)–(4.59), fixed contact (4.60))."""
    x, J = kin.pose_jacobians(frame)
    return Equality(twist_jacobian(x, J), np.zeros(6), name)


def sliding_plane_equality(kin: Kinematics, frame: str, axis: str, name: str) -> Equality:
    """J_π q̇ = 0 (4.61) on the frame's plane: the hand stays on its contact plane and may slide in it.

    The compact plane rows [n; d] have rank 3 (n stays unit); an orthonormal basis of their row space
    (SVD, singular values above 1e-9 of the largest) gives independent rows with the same null space.
    """
    J = plane_task(kin, frame, plane_from_pose(kin.poses(frame), axis), axis=axis).J
    _, s, Vt = np.linalg.svd(J, full_matrices=False)
    rank = int(np.count_nonzero(s > 1e-9 * max(s.max(initial=0.0), 1e-300)))
    return Equality(Vt[:rank], np.zeros(rank), name)
