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

Second order (acceleration and torque control, beyond the thesis): the CoM rows get J̇ q̇ with the edges'
motion (4.62'); the equalities are held as J u = −J̇ q̇ − 2 g J q̇ − g² e (:func:`baumgarte`); with a free-flyer
base left unactuated, :func:`unactuated_base_map` turns M q̈ + n into joint torques and contact forces.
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
from wbcvfi.errors import ConfigError, ShapeError
from wbcvfi.kinematics import Kinematics
from wbcvfi.kinematics.jacobians import (
    translation_jacobian, translation_jacobian_derivative, twist_jacobian, twist_jacobian_derivative,
)
from wbcvfi.vfi.plane_task import plane_task
from wbcvfi.vfi.support_polygon import support_polygon_area
from wbcvfi.vfi.types import DistanceTerms

__all__ = ["ContactSet", "HeldFrame", "SlidingPlane", "SupportPolygon", "baumgarte", "euclidean", "fixed_frame_equality", "pose_error",
           "sliding_plane_equality", "plane_task_terms", "unactuated_base_map"]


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

    def com_terms(self, margin: float, name: str, second_order: bool = False) -> DistanceTerms:
        """Signed distances [m] of the CoM ground projection c to the hull edges, shrunk by ``margin``
        (≥ 0 inside), with the edges' own motion in the Jacobian (4.62) (a sliding hand moves its edges).

        Edge a → b (counter-clockwise), e = b − a, w = c − a, L = ||e||, f = e × w = e_x w_y − e_y w_x:

            d = f / L − margin,   ∂d/∂c = n = S e / L (inward normal),
            ∂d/∂b = ((w_y, −w_x) − (d + margin) e / L) / L,   ∂d/∂a = −∂d/∂b − n,
            J_d = ∂d/∂c J_c,xy + ∂d/∂a J_a,xy + ∂d/∂b J_b,xy (fixed corners: J = 0).            (4.62)

        Second order (``second_order``, after ``kin.update(q, v)``; the thesis's rows are first order):
        d̈ = J_d q̈ + J̇_d q̇ with J̇_d q̇ = d̈ at q̈ = 0. With ȧ = J_a q̇ and the drift ä₀ = J̇_a q̇ (likewise
        b, c; ė = ḃ − ȧ, ẇ = ċ − ȧ, ë₀ = b̈₀ − ä₀, ẅ₀ = c̈₀ − ä₀):

            ḟ = ė × w + e × ẇ,            f̈₀ = ë₀ × w + 2 ė × ẇ + e × ẅ₀,
            L̇ = e·ė / L,                 L̈₀ = (ė·ė + e·ë₀) / L − (e·ė)² / L³,
            J̇_d q̇ = f̈₀ / L − 2 ḟ L̇ / L² − f L̈₀ / L² + 2 f L̇² / L³.                          (4.62')

        ζ = ζ̇ = 0: the edges move only with q (their motion is in J and J̇).
        """
        verts = self.vertices()
        m, n = len(verts), self.kin.nv
        P, J = np.zeros((m, 2)), np.zeros((m, 2, n))
        A0 = np.zeros((m, 2))  # the vertices' drift accelerations J̇ q̇ (second order)
        sites = [i for i, v in enumerate(verts) if hasattr(v, "placement")]
        for i in set(range(m)) - set(sites):
            P[i] = np.asarray(verts[i], dtype=float)[:2]
        if sites:
            if second_order:
                x, Jx, xd, Jxd = self.kin.pose_jacobian_derivatives([verts[i] for i in sites])
                A0[sites] = translation_jacobian_derivative(x, Jx, xd, Jxd)[:, 1:3, :] @ self.kin.v
            else:
                x, Jx = self.kin.pose_jacobians([verts[i] for i in sites])
            P[sites] = dqa.translation(x)[:, 1:3]
            J[sites] = translation_jacobian(x, Jx)[:, 1:3, :]
        com, Jc = self.kin.com_jacobian()
        c, Jc = com[:2], Jc[:2]
        a, b = P, np.roll(P, -1, axis=0)
        Ja, Jb = J, np.roll(J, -1, axis=0)
        e, w = b - a, c[None, :] - a
        L = np.linalg.norm(e, axis=1)
        f = _cross2(e, w)
        d = f / L
        nrm = np.column_stack([-e[:, 1], e[:, 0]]) / L[:, None]
        db = (np.column_stack([w[:, 1], -w[:, 0]]) - d[:, None] * e / L[:, None]) / L[:, None]
        da = -db - nrm
        Jd = nrm @ Jc + np.einsum("ki,kin->kn", da, Ja) + np.einsum("ki,kin->kn", db, Jb)
        names = [f"{name}[{i}]" for i in range(m)]
        if not second_order:
            return DistanceTerms(d - margin, Jd, np.zeros(m), names=names)
        v = self.kin.v
        va = J @ v
        ve, vw = np.roll(va, -1, axis=0) - va, (Jc @ v)[None, :] - va
        ae, aw = np.roll(A0, -1, axis=0) - A0, (self.kin.com_jacobian_derivative()[:2] @ v)[None, :] - A0
        f_dot = _cross2(ve, w) + _cross2(e, vw)
        f_dd = _cross2(ae, w) + 2.0 * _cross2(ve, vw) + _cross2(e, aw)
        ee = np.sum(e * ve, axis=1)
        L_dot = ee / L
        L_dd = (np.sum(ve * ve, axis=1) + np.sum(e * ae, axis=1)) / L - ee ** 2 / L ** 3
        acc = f_dd / L - 2.0 * f_dot * L_dot / L ** 2 - f * L_dd / L ** 2 + 2.0 * f * L_dot ** 2 / L ** 3  # (4.62')
        return DistanceTerms(d - margin, Jd, np.zeros(m), acc, np.zeros(m), names)


def _cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise 2-D cross product a_x b_y − a_y b_x of (m, 2) arrays."""
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]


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


def plane_task_terms(kin: Kinematics, frame: Any, axis: str, target: np.ndarray, name: str = "task",
                     second_order: bool = False) -> TaskTerms:
    """The plane-plane contact task (4.55): e = compact rows of π(q) − π_d, J = J_π (J̇_π q̇ at second order)."""
    t = plane_task(kin, frame, target, axis=axis, name=name, second_order=second_order)
    return TaskTerms(t.d, t.J, None, t.Jdot_qdot, None, name=name)


def pose_error(x: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """[φ; Rᵀ(p − p_ref)] (6,) [rad, m] of a unit DQ pose x against ``reference``: φ the rotation vector of
    r_ref* r, R the rotation of x; to first order its rate is the body twist [ω; v] of (5.2)."""
    err = dqa.mul(dqa.conj(reference), x)  # the pose error, seen from the reference frame
    phi = 2.0 * qlog_unit(err[:4] * np.sign(err[0] if err[0] != 0 else 1.0))[1:]
    p_err = dqa.translation(x)[1:] - dqa.translation(reference)[1:]
    R = dqa.to_matrix(x)[:3, :3]
    return np.concatenate([phi, R.T @ p_err])


def baumgarte(J: np.ndarray, J_dot_v: np.ndarray, v: np.ndarray, e: np.ndarray, gain: float) -> np.ndarray:
    """b of J q̈ = b holding J q̇ = 0 at acceleration level with a critically damped Baumgarte term:
    b = −J̇ q̇ − 2 g J q̇ − g² e, g [1/s] (e the held quantity's drift; g = 0: J q̈ + J̇ q̇ = 0)."""
    return -J_dot_v - 2.0 * gain * (J @ v) - gain ** 2 * e


def fixed_frame_equality(kin: Kinematics, frame: str, name: str, reference: np.ndarray | None = None,
                         gain: float = 0.0, second_order: bool = False) -> Equality:
    """J_ξ u = b (6 rows): the frame's body twist [ω; v] is zero (stationary foot (4.58)–(4.59), fixed contact
    (4.60)). Velocity level (u = q̇): b = −g e with e = :func:`pose_error` against ``reference`` (a unit DQ),
    so that the drift of the integration does not accumulate. Acceleration level (u = q̈, after
    ``kin.update(q, v)``): (4.60) differentiated, b = :func:`baumgarte` with J̇_ξ q̇ (the time derivative of
    the twist Jacobian (5.2))."""
    e = np.zeros(6)
    if second_order:
        x, J, xd, Jd = kin.pose_jacobian_derivatives(frame)
    else:
        x, J = kin.pose_jacobians(frame)
    if reference is not None and gain > 0:
        e = pose_error(x, reference)
    J_xi = twist_jacobian(x, J)
    if not second_order:
        return Equality(J_xi, -gain * e, name)
    return Equality(J_xi, baumgarte(J_xi, twist_jacobian_derivative(x, J, xd, Jd) @ kin.v, kin.v, e, gain), name)


class ContactSet:
    """The contact equalities (:class:`HeldFrame`, :class:`SlidingPlane`) of a scene and ``active``, those the
    controller evaluated at its last step (each marks itself when called; a call at a new configuration starts
    a new step): what a plant with held contacts (:class:`~wbcvfi.sim.held_contacts.HeldContacts`) holds."""

    def __init__(self) -> None:
        self.active: list[Any] = []
        self._q: np.ndarray | None = None

    def mark(self, eq: Any, q: np.ndarray) -> None:
        if self._q is None or not np.array_equal(q, self._q):
            self._q, self.active = np.array(q, copy=True), []
        if eq not in self.active:
            self.active.append(eq)


class HeldFrame:
    """``fixed_frame`` equality of a config: the frame held at its pose when the hold began (``hold``:
    "initial", the first step of the run, e.g. the feet; or "phase", the start of each phase that holds it,
    e.g. a hand contact made in an earlier phase), drift corrected with ``gain`` [1/s]; ``second_order``:
    held at acceleration level (acceleration and torque control)."""

    kind = "fixed"

    def __init__(self, frame: str, name: str, hold: str = "initial", gain: float = 1.0,
                 second_order: bool = False, contacts: ContactSet | None = None) -> None:
        self.frame, self.name, self.hold, self.gain = frame, name, hold, float(gain)
        self.second_order, self.contacts = second_order, contacts
        self.reference: np.ndarray | None = None

    def phase_started(self) -> None:
        if self.hold == "phase":
            self.reference = None

    def __call__(self, kin: Kinematics) -> Equality:
        if self.contacts is not None:
            self.contacts.mark(self, kin.q)
        if self.reference is None:
            self.reference = np.asarray(kin.poses(self.frame), dtype=float).copy()
        return fixed_frame_equality(kin, self.frame, self.name, self.reference, self.gain, self.second_order)


def sliding_plane_equality(kin: Kinematics, frame: str, axis: str, name: str, reference: np.ndarray | None = None,
                           gain: float = 0.0, second_order: bool = False) -> Equality:
    """J_π u = b (4.61) on the frame's plane: the hand stays on its contact plane and may slide in it.

    The compact plane rows [n; d] have rank 3 (n stays unit); with the SVD J_π = U S Vᵀ (singular values
    above 1e-9 of the largest), the rows Vᵀ_r have the same null space. Velocity level: Vᵀ_r q̇ = 0 (−g e
    with a ``reference`` plane). Acceleration level: J_π q̈ = b_π, b_π = :func:`baumgarte` with J̇_π q̇ and
    e = π − π_ref, taken on the row space: Vᵀ_r q̈ = S_r⁻¹ U_rᵀ b_π.
    """
    t = plane_task(kin, frame, plane_from_pose(kin.poses(frame), axis) if reference is None else reference,
                   axis=axis, second_order=second_order)
    U, s, Vt = np.linalg.svd(t.J, full_matrices=False)
    rank = int(np.count_nonzero(s > 1e-9 * max(s.max(initial=0.0), 1e-300)))
    U, s, Vt = U[:, :rank], s[:rank], Vt[:rank]
    e = t.d if (reference is not None and gain > 0) else np.zeros(t.d.shape[0])
    if not second_order:
        return Equality(Vt, -gain * (U.T @ e) / s, name)
    b = baumgarte(t.J, t.Jdot_qdot, kin.v, e, gain)
    return Equality(Vt, (U.T @ b) / s, name)


class SlidingPlane:
    """``sliding_plane`` equality of a config (4.61): the plane of ``axis`` of the frame held where each phase
    that holds it began (sliding and turning about the normal allowed), drift corrected with ``gain`` [1/s]."""

    kind = "sliding"

    def __init__(self, frame: str, name: str, axis: str = "z", gain: float = 0.0, second_order: bool = False,
                 contacts: ContactSet | None = None) -> None:
        self.frame, self.name, self.axis, self.gain, self.second_order = frame, name, axis, float(gain), second_order
        self.contacts = contacts
        self.reference: np.ndarray | None = None

    def phase_started(self) -> None:
        self.reference = None

    def __call__(self, kin: Kinematics) -> Equality:
        if self.contacts is not None:
            self.contacts.mark(self, kin.q)
        if self.reference is None:
            self.reference = plane_from_pose(kin.poses(self.frame), self.axis)
        return sliding_plane_equality(kin, self.frame, self.axis, self.name, self.reference if self.gain > 0 else None,
                                      self.gain, self.second_order)


def unactuated_base_map(E: np.ndarray, n_base: int, weights: np.ndarray | None = None,
                        regularization: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """(P (n, n), F (m, n)) for a floating base of ``n_base`` unactuated coordinates held by contact rows
    E (m, n) (the contact equalities: J_c q̈ = b).

    The dynamics M q̈ + n = Sᵀ τ + Eᵀ λ with S = [0 I] (no force on the base): with h = M q̈ + n, the contact
    forces are the ones that need the least weighted joint torque,

        λ = argmin ||W (h_j − E_jᵀ λ)||²  subject to  E_bᵀ λ = h_b   (the base rows: no base wrench),

    W = diag(``weights``) over the joint coordinates (e.g. 1/τ_max: a weak arm does not carry the robot; None:
    W = I), a small ``regularization`` ε ||λ||² keeping it unique. The KKT system
    [[AᵀA + εI, E_b], [E_bᵀ, 0]] [λ; μ] = [Aᵀ W h_j; h_b], A = W E_jᵀ, is linear in h: λ = F h and the torques
    τ = h − Eᵀ λ = P h, P = I − Eᵀ F, whose base rows vanish. Needs rank E_b = n_base (the contacts can balance
    any base wrench); otherwise a :class:`ShapeError`."""
    m, n = E.shape
    Eb, Ej = E[:, :n_base], E[:, n_base:]
    if m == 0 or np.linalg.matrix_rank(Eb) < n_base:
        raise ShapeError(f"the contact equalities ({m} rows) cannot hold the unactuated floating base: the base "
                         f"columns have rank {np.linalg.matrix_rank(Eb) if m else 0} < {n_base}")
    w = np.ones(n - n_base) if weights is None else np.asarray(weights, dtype=float)
    A = w[:, None] * Ej.T
    K = np.zeros((m + n_base, m + n_base))
    K[:m, :m] = A.T @ A + regularization * np.trace(A.T @ A) / m * np.eye(m)
    K[:m, m:], K[m:, :m] = Eb, Eb.T
    rhs = np.zeros((m + n_base, n))
    rhs[:m, n_base:] = A.T * w[None, :]
    rhs[m:, :n_base] = np.eye(n_base)
    F = np.linalg.solve(K, rhs)[:m]
    return np.eye(n) - E.T @ F, F
