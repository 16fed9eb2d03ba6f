"""Multi-contact parts of an experiment (thesis §4.4–§4.5, §6.2, Table 6.2): support polygon, its area
as a task, CoM constraints against it, the plane-plane contact task and the contact equalities.

- **Support polygon**: the convex hull, in the ground plane, of the feet's sole corners (fixed world
  points taken at the initial configuration, feet held by equalities) and of the current contact
  sites (e.g. the left hand once on the table), counter-clockwise.
- ``support_area`` task: its area A (4.41) with J_A (4.54) (shoelace form, see
  :mod:`wbcvfi.vfi.support_polygon`); driven with η < 0 the area grows exponentially (§6.2.2).
- ``com_support`` constraint: the CoM ground projection kept inside the polygon shrunk by ``margin``
  (4.62): one point-to-plane row per hull edge (the hull is rebuilt every step: "the point-to-plane
  constraints are updated according to the multi-contact configuration"), each edge's plane moving with
  its contact vertices (their motion enters the row's Jacobian: a sliding hand moves its edges; the
  thesis's (4.62) treats the planes as fixed); monitored as the smallest signed distance to the edges [m].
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
from wbcvfi.dq.quaternion import qlog_unit
from wbcvfi.errors import ConfigError
from wbcvfi.kinematics import Kinematics
from wbcvfi.kinematics.jacobians import translation_jacobian, twist_jacobian
from wbcvfi.vfi.plane_task import plane_task
from wbcvfi.vfi.support_polygon import support_polygon_area
from wbcvfi.vfi.types import DistanceTerms

__all__ = ["HeldFrame", "SupportPolygon", "euclidean", "fixed_frame_equality", "sliding_plane_equality", "plane_task_terms"]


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
        """Signed distances [m] of the CoM ground projection c to the hull edges, shrunk by ``margin``
        (≥ 0 inside), with the edges' own motion in the Jacobian (4.62) (a sliding hand moves its edges).

        Edge a → b (counter-clockwise), e = b − a, w = c − a, L = ||e||:  d = (e × w) / L − margin,
        ∂d/∂c = n = S e / L (inward normal), ∂d/∂b = ((w_y, −w_x) − (d + margin) e / L) / L, ∂d/∂a = −∂d/∂b − n,
        J_d = ∂d/∂c J_c,xy + ∂d/∂a J_a,xy + ∂d/∂b J_b,xy (fixed corners: J = 0).
        """
        verts = self.vertices()
        m, n = len(verts), self.kin.nv
        P, J = np.zeros((m, 2)), np.zeros((m, 2, n))
        sites = [i for i, v in enumerate(verts) if hasattr(v, "placement")]
        for i in set(range(m)) - set(sites):
            P[i] = np.asarray(verts[i], dtype=float)[:2]
        if sites:
            x, Jx = self.kin.pose_jacobians([verts[i] for i in sites])
            P[sites] = dqa.translation(x)[:, 1:3]
            J[sites] = translation_jacobian(x, Jx)[:, 1:3, :]
        com, Jc = self.kin.com_jacobian()
        c, Jc = com[:2], Jc[:2]
        a, b = P, np.roll(P, -1, axis=0)
        Ja, Jb = J, np.roll(J, -1, axis=0)
        e, w = b - a, c[None, :] - a
        L = np.linalg.norm(e, axis=1)
        cross = e[:, 0] * w[:, 1] - e[:, 1] * w[:, 0]
        d = cross / L
        nrm = np.column_stack([-e[:, 1], e[:, 0]]) / L[:, None]
        db = (np.column_stack([w[:, 1], -w[:, 0]]) - d[:, None] * e / L[:, None]) / L[:, None]
        da = -db - nrm
        Jd = nrm @ Jc + np.einsum("ki,kin->kn", da, Ja) + np.einsum("ki,kin->kn", db, Jb)
        return DistanceTerms(d - margin, Jd, np.zeros(m), names=[f"{name}[{i}]" for i in range(m)])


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


def fixed_frame_equality(kin: Kinematics, frame: str, name: str, reference: np.ndarray | None = None,
                         gain: float = 0.0) -> Equality:
    """J_ξ q̇ = b (6 rows): the frame's body twist [ω; v] is zero (stationary foot (4.58)–(4.59), fixed contact
    (4.60)), with b = −gain [φ; Rᵀ(p − p_ref)] pulling it back to ``reference`` (a unit DQ) so that the drift of
    the integration does not accumulate (φ: rotation vector of r_ref* r; gain [1/s])."""
    x, J = kin.pose_jacobians(frame)
    b = np.zeros(6)
    if reference is not None and gain > 0:
        err = dqa.mul(dqa.conj(reference), x)  # the pose error, seen from the reference frame
        phi = 2.0 * qlog_unit(err[:4] * np.sign(err[0] if err[0] != 0 else 1.0))[1:]
        p_err = dqa.translation(x)[1:] - dqa.translation(reference)[1:]
        R = dqa.to_matrix(x)[:3, :3]
        b = -gain * np.concatenate([phi, R.T @ p_err])
    return Equality(twist_jacobian(x, J), b, name)


class HeldFrame:
    """``fixed_frame`` equality of a config: the frame held at its pose when the hold began (``hold``:
    "initial", the first step of the run, e.g. the feet; or "phase", the start of each phase that holds it,
    e.g. a hand contact made in an earlier phase), drift corrected with ``gain`` [1/s]."""

    def __init__(self, frame: str, name: str, hold: str = "initial", gain: float = 1.0) -> None:
        self.frame, self.name, self.hold, self.gain = frame, name, hold, float(gain)
        self.reference: np.ndarray | None = None

    def phase_started(self) -> None:
        if self.hold == "phase":
            self.reference = None

    def __call__(self, kin: Kinematics) -> Equality:
        if self.reference is None:
            self.reference = np.asarray(kin.poses(self.frame), dtype=float).copy()
        return fixed_frame_equality(kin, self.frame, self.name, self.reference, self.gain)


def sliding_plane_equality(kin: Kinematics, frame: str, axis: str, name: str) -> Equality:
    """J_π q̇ = 0 (4.61) on the frame's plane: the hand stays on its contact plane and may slide in it.

    The compact plane rows [n; d] have rank 3 (n stays unit); an orthonormal basis of their row space
    (SVD, singular values above 1e-9 of the largest) gives independent rows with the same null space.
    """
    J = plane_task(kin, frame, plane_from_pose(kin.poses(frame), axis), axis=axis).J
    _, s, Vt = np.linalg.svd(J, full_matrices=False)
    rank = int(np.count_nonzero(s > 1e-9 * max(s.max(initial=0.0), 1e-300)))
    return Equality(Vt[:rank], np.zeros(rank), name)
