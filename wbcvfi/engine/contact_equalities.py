"""The contact equalities of the multi-contact experiments (thesis §4.4–§4.5, §6.2): a held frame (4.58)–(4.60), a
sliding plane (4.61), the set of those a step held, and the unactuated-base map of torque control.

- :func:`fixed_frame_equality`: J_ξ u = b (6 rows), the frame's body twist [ω; v] zero (stationary feet (4.58)–(4.59),
  a fixed hand contact (4.60)); :class:`HeldFrame` the config's ``fixed_frame`` item (the frame held where the hold
  began, drift corrected);
- :func:`sliding_plane_equality`: J_π u = b on the row space of the frame's compact plane rows (4.61);
  :class:`SlidingPlane` the config's ``sliding_plane`` item;
- :class:`ContactSet`: the equalities a controller evaluated at its last step (what a plant with held contacts holds);
- :func:`stack_equalities`: a step's list of equalities as one (E, f): the held frames and sliding planes of the
  list written by one compiled call (:func:`~wbcvfi.engine.contacts_kernels.contact_equality_rows`), what the
  controller stacks each step (one item called alone, ``HeldFrame(kin)``, is the same call with one item);
- :func:`unactuated_base_map`: τ = P (M q̈ + n) with no base wrench and the contact forces λ = F (M q̈ + n).

The compiled calls run on the shared compiled forward pass
(:class:`~wbcvfi.engine.contacts_compiled.ContactKinematics`); inside
:func:`~wbcvfi.engine.contacts_compiled.numpy_path` the numpy oracle of :mod:`wbcvfi.engine.contacts_numpy` runs
instead. :mod:`wbcvfi.engine.contacts` re-exports every name here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from wbcvfi.control.controllers import Equality
from wbcvfi.dq.primitives import plane_from_pose
from wbcvfi.engine import contacts_numpy as oracle
from wbcvfi.engine.contacts_compiled import ContactKinematics, plane_jets, use_numpy
from wbcvfi.engine.contacts_kernels import (
    HELD, SLIDING, base_map, contact_equality_rows, equality_scratch, held_frame_rows, sliding_plane_rows,
)
from wbcvfi.errors import ShapeError, WbcvfiError
from wbcvfi.kinematics import Kinematics
from wbcvfi.vfi.plane_task import check_plane

__all__ = ["ContactEquality", "ContactSet", "HeldFrame", "SlidingPlane", "fixed_frame_equality", "sliding_plane_equality",
           "stack_equalities", "unactuated_base_map"]

_F8 = np.dtype(np.float64)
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
                    ck.v if second_order else ck.zero_v, ref, float(gain), J, b, equality_scratch(ck.nv))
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
                           ck.v if second_order else ck.zero_v, ref, float(gain), A, b, equality_scratch(ck.nv))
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
        plan = self._jets_of(ck, kin)
        if (self.second_order if second_order is None else second_order) and ck.v is None:
            raise WbcvfiError("second-order contact rows need joint velocities: call kin.update(q, v)")
        return plan

    def _jets_of(self, ck: ContactKinematics, kin: Kinematics) -> tuple[ContactKinematics, Any, Any]:
        """(``ck``, the frame's SiteJets, its Site), looked up once per compiled kinematics (``ck`` of ``kin``)."""
        plan = self._plan
        if plan is None or plan[0] is not ck:
            site = kin.site(self.frame)
            plan = self._plan = (ck, ck.frame_group(site), site)
        return plan


class ContactSet:
    """The contact equalities (:class:`HeldFrame`, :class:`SlidingPlane`) of a scene and ``active``, those the
    controller evaluated at its last step (each marks itself when called; a call at a new configuration starts
    a new step): what a plant with held contacts (:class:`~wbcvfi.sim.held_contacts.HeldContacts`) holds."""

    def __init__(self) -> None:
        self.active: list[Any] = []
        self._q: bytes | None = None  # the configuration of the last step, bytewise

    def mark(self, eq: Any, q: np.ndarray) -> None:
        self._mark(eq, np.ascontiguousarray(q, dtype=float).tobytes())

    def _mark(self, eq: Any, qb: bytes) -> None:
        """:meth:`mark` with the configuration's bytes ``qb``."""
        if qb != self._q:
            self._q, self.active = qb, []
        if eq not in self.active:
            self.active.append(eq)


class ContactEquality(FrameItem):
    """What :class:`HeldFrame` and :class:`SlidingPlane` share: the call kin -> :class:`Equality` (compiled: one
    :func:`stack_equalities` item; inside :func:`~wbcvfi.engine.contacts_compiled.numpy_path` the numpy oracle),
    marking itself in its :class:`ContactSet`."""

    name: str
    gain: float
    contacts: ContactSet | None = None
    reference: np.ndarray | None = None
    needs_poses = False  # compiled kinematics at kin.q, kin.v (numpy poses only inside numpy_path)
    _spec = (0, 0)  # (kind of contacts_kernels.contact_equality_rows, plane axis 1-3)

    def __call__(self, kin: Kinematics) -> Equality:
        if not use_numpy():
            return stack_equalities(kin, (self,))[2][0]
        if self.contacts is not None:
            self.contacts.mark(self, kin.q)
        return self._oracle(kin)

    def _oracle(self, kin: Kinematics) -> Equality:  # pragma: no cover - every kind overrides
        raise NotImplementedError

    def _initial_reference(self, ck: ContactKinematics, kin: Kinematics) -> np.ndarray:  # pragma: no cover - every kind overrides
        raise NotImplementedError

    def _reference_row(self, ref: np.ndarray) -> np.ndarray | None:  # pragma: no cover - every kind overrides
        raise NotImplementedError


class HeldFrame(ContactEquality):
    """``fixed_frame`` equality of a config: the frame held at its pose when the hold began (``hold``:
    "initial", the first step of the run, e.g. the feet; or "phase", the start of each phase that holds it,
    e.g. a hand contact made in an earlier phase), drift corrected with ``gain`` [1/s]; ``second_order``:
    held at acceleration level (acceleration and torque control)."""

    kind = "fixed"
    _spec = (HELD, 0)

    def __init__(self, frame: str, name: str, hold: str = "initial", gain: float = 1.0,
                 second_order: bool = False, contacts: ContactSet | None = None) -> None:
        self.frame, self.name, self.hold, self.gain = frame, name, hold, float(gain)
        self.second_order, self.contacts = second_order, contacts
        self.reference: np.ndarray | None = None

    def phase_started(self) -> None:
        if self.hold == "phase":
            self.reference = None

    def _oracle(self, kin: Kinematics) -> Equality:
        if self.reference is None:
            self.reference = np.asarray(kin.poses(self.frame), dtype=float).copy()
        return oracle.fixed_frame_equality(kin, self.frame, self.name, self.reference, self.gain, self.second_order)

    def _initial_reference(self, ck: ContactKinematics, kin: Kinematics) -> np.ndarray:
        """The frame's pose (8,) now (compiled DQ product)."""
        return ck.pose(self._jets_of(ck, kin)[2])

    def _reference_row(self, ref: np.ndarray) -> np.ndarray | None:
        """The reference pose (8,) the kernel reads (None: not a pose (8,), e = 0, as the kernel's own check)."""
        a = np.asarray(ref, dtype=float)
        return a if a.shape == (8,) else None


class SlidingPlane(ContactEquality):
    """``sliding_plane`` equality of a config (4.61): the plane of ``axis`` of the frame held where each phase
    that holds it began (sliding and turning about the normal allowed), drift corrected with ``gain`` [1/s]."""

    kind = "sliding"

    def __init__(self, frame: str, name: str, axis: str = "z", gain: float = 0.0, second_order: bool = False,
                 contacts: ContactSet | None = None) -> None:
        self.frame, self.name, self.axis, self.gain, self.second_order = frame, name, axis, float(gain), second_order
        self.contacts = contacts
        self.reference: np.ndarray | None = None

    @property
    def _spec(self) -> tuple[int, int]:  # type: ignore[override]
        if self.axis not in ("x", "y", "z"):
            raise ShapeError(f"unknown axis {self.axis!r}; valid choices: x, y, z")
        return SLIDING, 1 + "xyz".index(self.axis)

    def phase_started(self) -> None:
        self.reference = None

    def _oracle(self, kin: Kinematics) -> Equality:
        if self.reference is None:
            self.reference = plane_from_pose(kin.poses(self.frame), self.axis)
        return oracle.sliding_plane_equality(kin, self.frame, self.axis, self.name,
                                             self.reference if self.gain > 0 else None, self.gain, self.second_order)

    def _initial_reference(self, ck: ContactKinematics, kin: Kinematics) -> np.ndarray:
        """The frame's plane n + ε d (8,) now (compiled plane jets)."""
        return _plane_value(_plane(self._jets_of(ck, kin)[1](), self.axis))

    def _reference_row(self, ref: np.ndarray) -> np.ndarray | None:
        """The reference plane's compact rows [n; d] (4,), checked (a unit normal)."""
        return _checked_plane(ref, "reference")[_PLANE_ROWS]


class _Stack:
    """One list of contact equalities on one :class:`ContactKinematics`: the tables of
    :func:`~wbcvfi.engine.contacts_kernels.contact_equality_rows` (the items' frames, 4 site primitives each), made
    once; an item's kind, axis, gain and reference row refreshed when its reference, gain or axis changes (its
    frame and order are read once, as the items' frame jets are)."""

    def __init__(self, ck: ContactKinematics, kin: Kinematics, items: tuple[ContactEquality, ...]) -> None:
        groups = [it._jets_of(ck, kin)[1] for it in items]
        self.items, self.k = items, len(items)
        self.joint = np.concatenate([g.joint for g in groups])
        self.placement = np.ascontiguousarray(np.concatenate([g.placement for g in groups]))
        self.kind = np.concatenate([g.kind for g in groups])
        self.axis = np.ascontiguousarray(np.concatenate([g.axis for g in groups]))
        self.F = np.zeros((4 * self.k, 3, 3 + ck.nv))
        self.spec = np.zeros((self.k, 3), dtype=np.int64)
        self.gains, self.refs = np.zeros(self.k), np.zeros((self.k, 8))
        self.counts = np.zeros(self.k, dtype=np.int64)
        self.work = equality_scratch(ck.nv)  # the kernel's scratch, reused from step to step (E, f are fresh)
        self.rows = sum(6 if it._spec[0] == HELD else 4 for it in items)
        self.second = bool(items[0].second_order)
        self.names = [it.name for it in items]
        self._of: list[tuple | None] = [None] * self.k  # (reference, gain, kind and axis) each row was made from
        self.sets = [it.contacts for it in items]

    def refresh(self, ck: ContactKinematics, kin: Kinematics) -> None:
        """Each item's kind, gain and reference row (its reference taken now if it has none)."""
        of = self._of
        for i, it in enumerate(self.items):
            ref = it.reference
            if ref is None:
                ref = it.reference = it._initial_reference(ck, kin)
            o, spec = of[i], it._spec
            if o is None or o[0] is not ref or o[1] != it.gain or o[2] != spec:
                row = it._reference_row(ref) if it.gain > 0 else None
                self.spec[i] = (spec[0], spec[1], row is not None)
                if row is not None:
                    self.refs[i, :row.shape[0]] = row
                self.gains[i] = it.gain
                of[i] = (ref, it.gain, spec)

    def __call__(self, ck: ContactKinematics, kin: Kinematics) -> tuple[np.ndarray, np.ndarray, list[Equality]]:
        """(E, f, the equalities: views of their rows) at ``ck``'s state, each item marked in its ContactSet."""
        if self.second and ck.v is None:
            raise WbcvfiError("second-order contact rows need joint velocities: call kin.update(q, v)")
        self.refresh(ck, kin)
        E, f = np.empty((self.rows, ck.nv)), np.empty(self.rows)
        m = contact_equality_rows(*ck.tables, self.joint, self.placement, self.kind, self.axis, self.F, self.spec,
                                  self.gains, self.refs, self.second, ck.v if self.second else ck.zero_v, E, f,
                                  self.counts, self.work)
        qb, eqs, r = ck.q_bytes, [], 0
        for c, name, it, cs in zip(self.counts.tolist(), self.names, self.items, self.sets):
            eqs.append(Equality(E[r:r + c], f[r:r + c], name))
            r += c
            if cs is not None:
                cs._mark(it, qb)
        return (E, f, eqs) if m == self.rows else (E[:m], f[:m], eqs)


_FUSED: dict[tuple, bool] = {}  # whether a list of equalities is one compiled stack (by the items' identities)


def stack_equalities(kin: Kinematics, items: Sequence[Any]) -> tuple[np.ndarray | None, np.ndarray | None,
                                                                     list[Equality]]:
    """(E, f, the equalities) of a step's equalities ``items`` (callables kin -> :class:`Equality`), stacked in
    order: E u = f, E (m, n) (None without items). Contact equalities (:class:`HeldFrame`, :class:`SlidingPlane`,
    one order) are written by one compiled call into fresh E, f
    (:func:`~wbcvfi.engine.contacts_kernels.contact_equality_rows`; the equalities returned are views of their
    rows, each marked in its :class:`ContactSet`); any other list (and inside
    :func:`~wbcvfi.engine.contacts_compiled.numpy_path`) calls each item and stacks the copies."""
    items = tuple(items)
    fused = _FUSED.get(items)
    if fused is None:
        if len(_FUSED) >= 64:
            _FUSED.clear()
        fused = _FUSED[items] = bool(items) and all(isinstance(it, ContactEquality) for it in items) \
            and all(it.second_order == items[0].second_order for it in items)
    if fused and not use_numpy():
        ck = ContactKinematics.of(kin)
        st = ck.plans.get(items)
        if st is None:
            st = ck.plans[items] = _Stack(ck, kin, items)
        return st(ck, kin)
    if not items:
        return None, None, []
    eqs = [it(kin) for it in items]
    if len(eqs) == 1:  # (float arrays of the right dimensions copied as they are: C order, as np.array gives them)
        A, b = eqs[0].A, eqs[0].b
        return (A.copy() if type(A) is np.ndarray and A.dtype is _F8 and A.ndim == 2
                else np.array(A, dtype=float, ndmin=2, order="C"),
                b.copy() if type(b) is np.ndarray and b.dtype is _F8 and b.ndim == 1
                else np.array(b, dtype=float, ndmin=1), eqs)
    return (np.vstack([np.atleast_2d(np.asarray(e.A, float)) for e in eqs]),
            np.concatenate([np.atleast_1d(np.asarray(e.b, float)) for e in eqs]), eqs)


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
