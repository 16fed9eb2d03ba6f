"""The contact equalities of the multi-contact experiments (thesis §4.4–§4.5, §6.2): a held frame (4.58)–(4.60), a
sliding plane (4.61), the set of those a step held, and the unactuated-base map of torque control.

- :func:`fixed_frame_equality`: J_ξ u = b (6 rows), the frame's body twist [ω; v] zero (stationary feet (4.58)–(4.59),
  a fixed hand contact (4.60)); :class:`HeldFrame` the config's ``fixed_frame`` item (the frame held where the hold
  began, drift corrected);
- :func:`sliding_plane_equality`: J_π u = b on the row space of the frame's compact plane rows (4.61);
  :class:`SlidingPlane` the config's ``sliding_plane`` item;
- :class:`ContactSet`: the equalities a controller evaluated at its last step (what a plant with held contacts holds);
- :func:`unactuated_base_map`: τ = P (M q̈ + n) with no base wrench and the contact forces λ = F (M q̈ + n).

Each equality is one fused compiled call per step (:mod:`wbcvfi.engine.contacts_kernels`) on the shared compiled
forward pass (:class:`~wbcvfi.engine.contacts_compiled.ContactKinematics`); inside
:func:`~wbcvfi.engine.contacts_compiled.numpy_path` the numpy oracle of :mod:`wbcvfi.engine.contacts_numpy` runs
instead. :mod:`wbcvfi.engine.contacts` re-exports every name here.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from wbcvfi.control.controllers import Equality
from wbcvfi.dq.primitives import plane_from_pose
from wbcvfi.engine import contacts_numpy as oracle
from wbcvfi.engine.contacts_compiled import ContactKinematics, plane_jets, use_numpy
from wbcvfi.engine.contacts_kernels import base_map, held_frame_rows, sliding_plane_rows
from wbcvfi.errors import ShapeError, WbcvfiError
from wbcvfi.kinematics import Kinematics
from wbcvfi.vfi.plane_task import check_plane

__all__ = ["ContactSet", "HeldFrame", "SlidingPlane", "fixed_frame_equality", "sliding_plane_equality",
           "unactuated_base_map"]

_PLANE_ROWS = np.array([1, 2, 3, 4])  # the compact rows [n_x, n_y, n_z, d] of a plane's vec8


def _frame(kin: Kinematics, frame: Any, second_order: bool) -> tuple[ContactKinematics, Any, Any]:
    """(compiled kinematics at kin's state, the frame's Site, its SiteJets: origin, x, y, z axes)."""
    ck = ContactKinematics.of(kin)
    if second_order and ck.v is None:
        raise WbcvfiError("second-order contact rows need joint velocities: call kin.update(q, v)")
    site = kin.site(frame)
    return ck, site, ck.frame_group(site)


_EMPTY = np.zeros(0)  # "no reference" for the fused kernels


def _checked_plane(plane: Any, name: str) -> np.ndarray:
    """``plane`` (8,) if it is n + ε d with a unit n (the checks of :func:`~wbcvfi.vfi.plane_task.check_plane`,
    whose error is raised otherwise), on floats: a few µs a step."""
    a = np.asarray(plane, dtype=float)
    if a.shape == (8,):
        n2 = a[1] * a[1] + a[2] * a[2] + a[3] * a[3]
        if abs(a[0]) <= 1e-8 and abs(a[5]) <= 1e-8 and abs(a[6]) <= 1e-8 and abs(a[7]) <= 1e-8 \
                and abs(math.sqrt(n2) - 1.0) <= 1e-8:
            return a
    return check_plane(a, name)


def _plane(F: np.ndarray, axis: str) -> np.ndarray:
    if axis not in ("x", "y", "z"):
        raise ShapeError(f"unknown axis {axis!r}; valid choices: x, y, z")
    return plane_jets(F[0], F[1 + "xyz".index(axis)])


def fixed_frame_equality(kin: Kinematics, frame: Any, name: str, reference: np.ndarray | None = None,
                         gain: float = 0.0, second_order: bool = False) -> Equality:
    """J_ξ u = b (6 rows): the frame's body twist [ω; v] is zero (stationary foot (4.58)–(4.59), fixed contact
    (4.60)); J_ξ of (5.2) from the compiled jets, one fused call
    (:func:`~wbcvfi.engine.contacts_kernels.held_frame_rows`; its blocks: ``contacts_compiled.body_twist_rows``,
    ``pose_error_compiled``).
    Velocity level (u = q̇): b = −g e with e = [φ; Rᵀ(p − p_ref)] against ``reference`` (a unit DQ), so that the
    drift of the integration does not accumulate. Acceleration level (u = q̈, after ``kin.update(q, v)``): (4.60)
    differentiated, b = :func:`baumgarte` with J̇_ξ q̇."""
    if use_numpy():
        return oracle.fixed_frame_equality(kin, frame, name, reference, gain, second_order)
    ck, _, g = _frame(kin, frame, second_order)
    ref = np.ascontiguousarray(reference, dtype=float) if reference is not None and gain > 0 else _EMPTY
    return _held_rows(ck, g, ref, gain, second_order, name)


def _held_rows(ck: ContactKinematics, g: Any, ref: np.ndarray, gain: float, second_order: bool,
               name: str) -> Equality:
    """:func:`fixed_frame_equality`'s compiled call on the frame jets ``g`` (``ref``: contiguous (8,) or empty)."""
    J, b = np.empty((6, ck.nv)), np.empty(6)
    held_frame_rows(*ck.tables, g.joint, g.placement, g.kind, g.axis, g.out, second_order,
                    ck.v if second_order else ck.zero_v, ref, float(gain), J, b)
    return Equality(J, b, name)


def _plane_value(P: np.ndarray) -> np.ndarray:
    """The plane n + ε d (8,) of compact plane jets (4, W)."""
    out = np.zeros(8)
    out[_PLANE_ROWS] = P[:, 0]
    return out


def sliding_plane_equality(kin: Kinematics, frame: Any, axis: str, name: str, reference: np.ndarray | None = None,
                           gain: float = 0.0, second_order: bool = False) -> Equality:
    """J_π u = b (4.61) on the frame's plane: the hand stays on its contact plane and may slide in it.

    The compact plane rows [n; d] have rank 3 (n stays unit); they are reduced to their row space
    (pivoted Gram–Schmidt and least squares, :func:`~wbcvfi.engine.contacts_kernels.sliding_plane_rows`; the
    oracle's: the SVD of :func:`~wbcvfi.engine.contacts_compiled.row_space_equality`). Velocity level: Vᵀ_r q̇ = 0 (−g e with
    e = π − π_ref against a ``reference`` plane). Acceleration level: J_π q̈ = b_π, b_π = :func:`baumgarte` with
    J̇_π q̇, taken on the row space. J_π, J̇_π q̇ from the compiled jets (:func:`plane_task_terms`'s).
    """
    if use_numpy():
        return oracle.sliding_plane_equality(kin, frame, axis, name, reference, gain, second_order)
    if axis not in ("x", "y", "z"):
        raise ShapeError(f"unknown axis {axis!r}; valid choices: x, y, z")
    ck, _, g = _frame(kin, frame, second_order)
    ref = _checked_plane(reference, "reference")[_PLANE_ROWS] if (reference is not None and gain > 0) else _EMPTY
    return _sliding_rows(ck, g, 1 + "xyz".index(axis), np.ascontiguousarray(ref), gain, second_order, name)


def _sliding_rows(ck: ContactKinematics, g: Any, axis: int, ref: np.ndarray, gain: float, second_order: bool,
                  name: str) -> Equality:
    """:func:`sliding_plane_equality`'s compiled call on the frame jets ``g`` (``axis`` 1, 2, 3: x, y, z; ``ref``
    the reference plane's compact rows (4,), contiguous, or empty)."""
    A, b = np.empty((4, ck.nv)), np.empty(4)
    r = sliding_plane_rows(*ck.tables, g.joint, g.placement, g.kind, g.axis, g.out, axis, second_order,
                           ck.v if second_order else ck.zero_v, ref, float(gain), A, b)
    return Equality(A[:r], b[:r], name)


class FrameItem:
    """What the frame items share (:class:`HeldFrame`, :class:`SlidingPlane`, the plane contact task): the
    frame's compiled jets at ``kin``'s state, its Site and SiteJets looked up once per compiled kinematics (not
    at every step)."""

    frame: Any
    second_order: bool = False
    _plan: tuple | None = None

    def _jets(self, kin: Kinematics, second_order: bool | None = None) -> tuple[ContactKinematics, Any, Any]:
        """(compiled kinematics at kin's state, the frame's SiteJets, its Site); second order (default
        ``self.second_order``) needs ``kin.v``."""
        ck = ContactKinematics.of(kin)
        plan = self._plan
        if plan is None or plan[0] is not ck:
            site = kin.site(self.frame)
            plan = self._plan = (ck, ck.frame_group(site), site)
        if (self.second_order if second_order is None else second_order) and ck.v is None:
            raise WbcvfiError("second-order contact rows need joint velocities: call kin.update(q, v)")
        return plan


class ContactSet:
    """The contact equalities (:class:`HeldFrame`, :class:`SlidingPlane`) of a scene and ``active``, those the
    controller evaluated at its last step (each marks itself when called; a call at a new configuration starts
    a new step): what a plant with held contacts (:class:`~wbcvfi.sim.held_contacts.HeldContacts`) holds."""

    def __init__(self) -> None:
        self.active: list[Any] = []
        self._q: bytes | None = None  # the configuration of the last step, bytewise

    def mark(self, eq: Any, q: np.ndarray) -> None:
        qb = np.ascontiguousarray(q, dtype=float).tobytes()
        if qb != self._q:
            self._q, self.active = qb, []
        if eq not in self.active:
            self.active.append(eq)


class HeldFrame(FrameItem):
    """``fixed_frame`` equality of a config: the frame held at its pose when the hold began (``hold``:
    "initial", the first step of the run, e.g. the feet; or "phase", the start of each phase that holds it,
    e.g. a hand contact made in an earlier phase), drift corrected with ``gain`` [1/s]; ``second_order``:
    held at acceleration level (acceleration and torque control)."""

    kind = "fixed"
    needs_poses = False  # compiled kinematics at kin.q, kin.v (numpy poses only inside numpy_path)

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
        if use_numpy():
            if self.reference is None:
                self.reference = np.asarray(kin.poses(self.frame), dtype=float).copy()
            return oracle.fixed_frame_equality(kin, self.frame, self.name, self.reference, self.gain,
                                               self.second_order)
        ck, g, site = self._jets(kin)
        if self.reference is None:
            self.reference = ck.pose(site)
        ref = np.ascontiguousarray(self.reference, dtype=float) if self.gain > 0 else _EMPTY
        return _held_rows(ck, g, ref, self.gain, self.second_order, self.name)


class SlidingPlane(FrameItem):
    """``sliding_plane`` equality of a config (4.61): the plane of ``axis`` of the frame held where each phase
    that holds it began (sliding and turning about the normal allowed), drift corrected with ``gain`` [1/s]."""

    kind = "sliding"
    needs_poses = False

    def __init__(self, frame: str, name: str, axis: str = "z", gain: float = 0.0, second_order: bool = False,
                 contacts: ContactSet | None = None) -> None:
        self.frame, self.name, self.axis, self.gain, self.second_order = frame, name, axis, float(gain), second_order
        self.contacts = contacts
        self.reference: np.ndarray | None = None
        self._ref_of: np.ndarray | None = None  # the reference whose compact rows are _ref_rows
        self._ref_rows = _EMPTY

    def phase_started(self) -> None:
        self.reference = None

    def __call__(self, kin: Kinematics) -> Equality:
        if self.contacts is not None:
            self.contacts.mark(self, kin.q)
        if use_numpy():
            if self.reference is None:
                self.reference = plane_from_pose(kin.poses(self.frame), self.axis)
            return oracle.sliding_plane_equality(kin, self.frame, self.axis, self.name,
                                                 self.reference if self.gain > 0 else None, self.gain,
                                                 self.second_order)
        if self.axis not in ("x", "y", "z"):
            raise ShapeError(f"unknown axis {self.axis!r}; valid choices: x, y, z")
        ck, g, _ = self._jets(kin)
        if self.reference is None:
            self.reference = _plane_value(_plane(g(), self.axis))
        if self._ref_of is not self.reference:  # the reference's checked compact rows, once per reference
            self._ref_rows = (np.ascontiguousarray(_checked_plane(self.reference, "reference")[_PLANE_ROWS])
                              if self.gain > 0 else _EMPTY)
            self._ref_of = self.reference
        return _sliding_rows(ck, g, 1 + "xyz".index(self.axis), self._ref_rows, self.gain, self.second_order,
                             self.name)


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
    any base wrench; the rank by pivoted Gram–Schmidt, remainders below 1e-9 of the largest column dropped);
    otherwise a :class:`ShapeError`. Compiled: :func:`~wbcvfi.engine.contacts_kernels.base_map`."""
    E = np.ascontiguousarray(E, dtype=float)
    m, n = E.shape
    w = np.ones(n - n_base) if weights is None else np.ascontiguousarray(weights, dtype=float)
    P, F = np.empty((n, n)), np.empty((m, n))
    rank = base_map(E, n_base, w, float(regularization), P, F) if m else 0  # compiled (contacts_kernels)
    if rank < n_base:
        raise ShapeError(f"the contact equalities ({m} rows) cannot hold the unactuated floating base: the base "
                         f"columns have rank {rank} < {n_base}")
    return P, F
