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
- ``point_point`` task (reach the ball): the Euclidean distance ||p − c|| − target [m] (:class:`PointDistanceTask`).
- equalities: ``fixed_frame`` (J_ξ q̇ = 0, the frame's twist, (4.58)–(4.60): stationary feet, a fixed
  hand contact) and ``sliding_plane`` (J_π q̇ = 0, (4.61): the hand's plane held, sliding allowed),
  whose 4 compact plane rows have rank 3 and are reduced to an orthonormal basis of their row space.

Second order (acceleration and torque control, beyond the thesis): the CoM rows get J̇ q̇ with the edges'
motion (4.62'); the equalities are held as J u = −J̇ q̇ − 2 g J q̇ − g² e (:func:`baumgarte`); with a free-flyer
base left unactuated, :func:`unactuated_base_map` turns M q̈ + n into joint torques and contact forces.

Evaluation: the engine runs the compiled jets of :mod:`wbcvfi.engine.contacts_compiled` (one compiled forward
pass per step, the CoM jet, the frames' points and axes; the items read the state from ``kin.q``, ``kin.v`` and
need no numpy DQ poses: ``needs_poses = False``); each item is one fused compiled call per step
(:mod:`wbcvfi.engine.contacts_kernels`), and the CoM constraint and the contact tasks hand the engine their
jets [d, ḋ, d̈₀, J] directly (``jets(kin, t, v)``: no DistanceTerms/TaskTerms per step). Inside
:func:`numpy_path` (the :class:`~wbcvfi.engine.oracle.NumpyOracle`) they run the numpy oracle of
:mod:`wbcvfi.engine.contacts_numpy` on the numpy Kinematics instead.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from wbcvfi.control.controllers import Equality
from wbcvfi.control.tasks import TaskTerms
from wbcvfi.dq import algebra as dqa
from wbcvfi.dq.primitives import plane_from_pose
from wbcvfi.engine import contacts_numpy as oracle
from wbcvfi.engine.contacts_compiled import (
    ContactKinematics, area_jet, baumgarte, numpy_path, plane_jets, point_distance_jet, use_numpy,
)
from wbcvfi.engine.contacts_kernels import (
    base_map, com_support_rows, held_frame_rows, sliding_plane_rows, support_vertices,
)
from wbcvfi.engine.contacts_numpy import pose_error
from wbcvfi.engine.items import ExternalConstraint, ExternalTask, Monitor, terms_to_jets
from wbcvfi.errors import ConfigError, ShapeError, WbcvfiError
from wbcvfi.kinematics import Kinematics
from wbcvfi.vfi.distances import distance_terms
from wbcvfi.vfi.plane_task import check_plane
from wbcvfi.vfi.support_polygon import support_polygon_area
from wbcvfi.vfi.types import DistanceTerms

__all__ = ["ComSupport", "ContactSet", "HeldFrame", "PlaneContactTask", "PointDistanceTask", "SlidingPlane",
           "SupportAreaTask", "SupportPolygon", "baumgarte", "euclidean", "fixed_frame_equality", "numpy_path", "plane_task_terms",
           "pose_error", "sliding_plane_equality", "unactuated_base_map"]

_PLANE_ROWS = np.array([1, 2, 3, 4])  # the compact rows [n_x, n_y, n_z, d] of a plane's vec8


def _hull(points: np.ndarray) -> np.ndarray:
    """Indices of the convex hull of 2-D points, counter-clockwise (monotone chain; collinear points dropped);
    the numpy path's (the engine's: :func:`~wbcvfi.engine.contacts_compiled.convex_hull`)."""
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
        self._names: dict[tuple[str, int], list[str]] = {}  # the CoM rows' names per (name, edge count)

    def activate(self, names: Sequence[str]) -> None:
        """Make the named contacts part of the polygon (the others leave it)."""
        bad = [n for n in names if n not in self.available]
        if bad:
            raise ConfigError(f"unknown support contact(s) {bad}; valid choices: {', '.join(self.available) or '(none)'}")
        self.contacts = [self.available[n] for n in names]

    def _fixed_corners(self, ck: ContactKinematics | None = None) -> np.ndarray:
        """The sole corners (8, 3) [m], taken at the first call (the initial configuration: the feet are held
        after that), from the compiled poses ``ck`` or the numpy Kinematics."""
        if self.corners is None:
            lx, wy = 0.5 * self.foot_size
            local = np.array([[lx, wy, 0.0], [-lx, wy, 0.0], [-lx, -wy, 0.0], [lx, -wy, 0.0]])
            x = self.kin.poses(self.feet) if ck is None else [ck.pose(f) for f in self.feet]
            pts = [dqa.translation(dqa.mul(xf, dqa.from_translation(c)))[1:] for xf in x for c in local]
            self.corners = np.array(pts)
        return self.corners

    def vertices(self, kin: Kinematics | None = None) -> list[Any]:
        """Hull vertices in counter-clockwise order at the numpy Kinematics' state (default: the polygon's own):
        fixed points (3,) and contact :class:`Site` objects."""
        kin = self.kin if kin is None else kin
        fixed = self._fixed_corners()
        moving = dqa.translation(kin.poses(self.contacts))[:, 1:] if self.contacts else np.zeros((0, 3))
        pts = np.vstack([fixed, moving])
        items: list[Any] = [*fixed, *self.contacts]
        return [items[i] for i in _hull(pts[:, :2])]

    def points(self) -> np.ndarray:
        """Hull vertex positions (m, 3) [m], counter-clockwise (numpy Kinematics, for outputs)."""
        return np.array([np.asarray(v, dtype=float) if not hasattr(v, "placement") else
                         dqa.translation(self.kin.poses(v))[1:] for v in self.vertices()])

    def area(self) -> float:
        """Area [m²] of the current support polygon (numpy Kinematics, for outputs)."""
        from wbcvfi.vfi.support_polygon import polygon_area

        return float(polygon_area(self.points()))

    def vertex_jets(self, kin: Kinematics | None = None) -> np.ndarray:
        """x-y jets (m, 2, W) of the hull vertices, counter-clockwise, on the compiled kinematics at ``kin``'s
        state (q, v): value, rate, drift J̇ q̇, Jacobian (the fixed corners: value only)
        (:func:`~wbcvfi.engine.contacts_kernels.support_vertices`, one compiled call)."""
        ck, g, fixed, V = self._compiled(kin)
        m = support_vertices(*ck.tables, g.joint, g.placement, g.kind, g.axis, g.out, fixed, V)
        return V[:m]

    def _compiled(self, kin: Kinematics | None) -> tuple[ContactKinematics, Any, np.ndarray, np.ndarray]:
        """(compiled kinematics at ``kin``'s state, the contact sites' SiteJets, the sole corners, a fresh vertex
        buffer (f + c, 2, W))."""
        ck = ContactKinematics.of(self.kin if kin is None else kin)
        fixed = self._fixed_corners(ck)
        g = ck.point_group(self.contacts)
        return ck, g, fixed, np.empty((fixed.shape[0] + len(self.contacts), 2, 3 + ck.nv))

    def area_task(self, name: str = "support_area", kin: Kinematics | None = None,
                  second_order: bool = False) -> TaskTerms:
        """The area A [m²] (4.41) as a task (the controller's η < 0 makes it grow); J_A (4.54) from the contact
        sites (J̇_A q̇ at second order)."""
        if use_numpy():
            terms = support_polygon_area(self.kin if kin is None else kin, self.vertices(kin), name=name,
                                         second_order=second_order)
            return TaskTerms(terms.d, terms.J, None, terms.Jdot_qdot, None, name=name)
        A = area_jet(self.vertex_jets(kin))
        return TaskTerms(A[0:1], A[None, 3:], None, A[2:3] if second_order else None, None, name=name)

    def com_terms(self, margin: float, name: str, second_order: bool = False,
                  kin: Kinematics | None = None) -> DistanceTerms:
        """Signed distances [m] of the CoM ground projection to the hull edges, shrunk by ``margin`` (≥ 0 inside),
        with the edges' own motion in the Jacobian (4.62) and in J̇ q̇ (4.62', ``second_order``):
        :func:`~wbcvfi.engine.contacts_kernels.com_support_rows` (hull, CoM jet and rows in one compiled call; the
        numpy oracle:
        :func:`wbcvfi.engine.contacts_numpy.com_terms`). ζ = ζ̇ = 0: the edges move only with q."""
        kin = self.kin if kin is None else kin
        if use_numpy():
            return oracle.com_terms(kin, self.vertices(kin), margin, name, second_order)
        d = self.com_jets(margin, second_order, kin)
        m = d.shape[0]
        names = self._names.get((name, m))
        if names is None:
            names = self._names[(name, m)] = [f"{name}[{i}]" for i in range(m)]
        if not second_order:
            return DistanceTerms(d[:, 0], d[:, 3:], np.zeros(m), names=names)
        return DistanceTerms(d[:, 0], d[:, 3:], np.zeros(m), d[:, 2], np.zeros(m), names)

    def com_jets(self, margin: float, second_order: bool = False, kin: Kinematics | None = None) -> np.ndarray:
        """Jets (m, 3 + n) [d, ḋ, d̈₀, J] of :meth:`com_terms`'s rows (ζ = 0: ḋ = J q̇; first order: ḋ = d̈₀ = 0),
        one compiled call (:func:`~wbcvfi.engine.contacts_kernels.com_support_rows`: hull, CoM jet and rows)."""
        ck, g, fixed, V = self._compiled(kin)
        if second_order and ck.v is None:
            raise WbcvfiError("com_terms: second-order rows need joint velocities: call kin.update(q, v)")
        cg, w = ck.com_group
        out = np.empty((V.shape[0], V.shape[2]))
        m = com_support_rows(*ck.tables, g.joint, g.placement, g.kind, g.axis, g.out, fixed, V,
                             cg.joint, cg.placement, cg.kind, cg.axis, cg.out, w, ck._com, float(margin), out)
        ck._com_step = ck.step  # com_support_rows left the CoM jet of this state in ck._com
        d = out[:m]
        if not second_order:
            d[:, 1:3] = 0.0
        return d


class ComSupport(ExternalConstraint):
    """``com_support`` constraint (4.62): the CoM ground projection inside the support polygon shrunk by
    ``margin`` [m], one row per hull edge (:meth:`SupportPolygon.com_terms`, compiled), monitored as the smallest
    signed distance to the edges [m]."""

    needs_poses = False  # compiled kinematics at kin.q, kin.v

    def __init__(self, name: str, support: SupportPolygon, margin: float, **options: Any) -> None:
        self.support, self.margin_m = support, float(margin)
        super().__init__(name, self._terms, monitor=self._min_monitor, kind="com_support", **options)

    def _terms(self, kin: Kinematics, t: float, second_order: bool) -> DistanceTerms:
        return self.support.com_terms(self.margin_m, self.name, second_order, kin)

    def jets(self, kin: Kinematics, t: float, v: np.ndarray | None) -> np.ndarray:
        """Jets (m, 3 + n) [d, ḋ, d̈₀, J] of the rows at the last ``kin.update`` (v None: first order), what
        ``terms_to_jets(self.evaluate(kin, t, v is not None), v)`` gives, without DistanceTerms (the engine's
        per-step path; :meth:`SupportPolygon.com_jets`); the numpy oracle's inside :func:`numpy_path`."""
        if use_numpy():
            return terms_to_jets(self._terms(kin, t, v is not None), v, self.use_residual)
        return self.support.com_jets(self.margin_m, v is not None, kin)

    def _min_monitor(self, d: np.ndarray, q: np.ndarray) -> Monitor:
        dm = np.array([d.min()])  # the CoM projection's clearance to the shrunk polygon [m]
        return Monitor([self.name], dm, np.zeros(1), np.maximum(0.0, -dm), "m")


def _oracle_task_jets(task: ExternalTask, kin: Kinematics, t: float, v: np.ndarray | None) -> np.ndarray:
    """The task jets [e, ė, ë₀, J] of the numpy oracle's TaskTerms (inside :func:`numpy_path`)."""
    from wbcvfi.engine.controller import _task_jets  # the engine's TaskTerms -> jets (imported late: no cycle)

    return _task_jets(task.evaluate(kin, t, v is not None), v)


def _first_order(tj: np.ndarray, v: np.ndarray | None) -> np.ndarray:
    """Task jets at velocity level (v None): ë₀ = 0 (ė keeps ρ, the explicit time dependence)."""
    if v is None:
        tj[:, 2] = 0.0
    return tj


class SupportAreaTask(ExternalTask):
    """``support_area`` task: the support polygon's area (4.41) with J_A (4.54) (:meth:`SupportPolygon.area_task`);
    :meth:`jets` the engine's per-step jets (no TaskTerms)."""

    needs_poses = False

    def __init__(self, support: SupportPolygon, *, name: str = "task") -> None:
        super().__init__(lambda kin, t, so: support.area_task(kin=kin, second_order=so), name=name)
        self.support = support

    def jets(self, kin: Kinematics, t: float, v: np.ndarray | None) -> np.ndarray:
        """Jets (1, 3 + n) [A, Ȧ = J_A q̇, J̇_A q̇, J_A] at the last ``kin.update`` (v None: first order, Ȧ = 0)."""
        if use_numpy():
            return _oracle_task_jets(self, kin, t, v)
        A = area_jet(self.support.vertex_jets(kin))[None, :]
        if v is None:
            A[:, 1] = 0.0
        return _first_order(A, v)


class PointDistanceTask(ExternalTask):
    """``point_point`` task of a config: e = ||p − c|| − ``target`` [m] between the robot point of ``pair.robot``
    and the point obstacle ``pair.other`` (moving allowed: ρ = ∂e/∂t), the Euclidean distance of :func:`euclidean`
    (compiled: :func:`~wbcvfi.engine.contacts_compiled.point_distance_jet`; numpy oracle: :func:`euclidean` of
    :func:`~wbcvfi.vfi.distance_terms`); :meth:`jets` the engine's per-step jets (no TaskTerms)."""

    needs_poses = False

    def __init__(self, pair: Any, target: float, *, name: str = "task") -> None:
        if pair.robot.kind != "point" or pair.other.kind != "point":
            raise ShapeError(f"PointDistanceTask: a point-point pair is needed, got {pair.robot.kind}-{pair.other.kind}")
        super().__init__(self._terms, name=name)
        self.pair, self.target, self._pairs = pair, float(target), [pair]

    def _jet(self, kin: Kinematics, t: float, second_order: bool) -> tuple[ContactKinematics, np.ndarray]:
        """(compiled kinematics, the jet (W,) of ||p − c||: value, total rate, total drift, Jacobian)."""
        ck = ContactKinematics.of(kin)
        if second_order and ck.v is None:
            raise WbcvfiError("second-order task terms need joint velocities: call kin.update(q, v)")
        st = self.pair.other.state(t)
        c = np.column_stack([st.value[1:4], st.dot[1:4], st.ddot[1:4]])
        site = kin.site(self.pair.robot.frame, self.pair.robot.offset)
        return ck, point_distance_jet(ck.point_jets([site])[0], c)

    def _terms(self, kin: Kinematics, t: float, second_order: bool) -> TaskTerms:
        if use_numpy():
            terms = euclidean(distance_terms(kin, self._pairs, t=t, second_order=second_order),
                              kin.v if second_order else None)
            return TaskTerms(terms.d - self.target, terms.J, terms.zeta, terms.Jdot_qdot, terms.zeta_dot, name=self.name)
        ck, d = self._jet(kin, t, second_order)
        rho = d[1] - (d[3:] @ ck.v if ck.v is not None else 0.0)  # ḋ = J q̇ + ρ
        return TaskTerms(d[0:1] - self.target, d[None, 3:], np.array([rho]),
                         d[2:3] if second_order else None, np.zeros(1) if second_order else None, name=self.name)

    def jets(self, kin: Kinematics, t: float, v: np.ndarray | None) -> np.ndarray:
        """Jets (1, 3 + n) [e, ė = J q̇ + ρ, ë₀ = J̇ q̇ + ρ̇, J] at the last ``kin.update`` and time t [s] (v None:
        first order, ė = ρ, ë₀ = 0): the compiled jet's total rate and drift."""
        if use_numpy():
            return _oracle_task_jets(self, kin, t, v)
        d = self._jet(kin, t, v is not None)[1][None, :]
        d[0, 0] -= self.target
        return _first_order(d, v)


class PlaneContactTask(ExternalTask):
    """``plane_plane`` task (4.55)–(4.56): the plane of ``axis`` of the site ``frame`` onto the plane obstacle
    ``surface`` (its ``state(t).value``) (:func:`plane_task_terms`); :meth:`jets` the engine's per-step jets."""

    needs_poses = False

    def __init__(self, frame: Any, axis: str, surface: Any, *, name: str = "task") -> None:
        super().__init__(lambda kin, t, so: plane_task_terms(kin, frame, axis, surface.state(t).value,
                                                             second_order=so), name=name)
        self.frame, self.axis, self.surface = frame, axis, surface

    def jets(self, kin: Kinematics, t: float, v: np.ndarray | None) -> np.ndarray:
        """Jets (4, 3 + n) [e, ė = J_π q̇, J̇_π q̇, J_π] of π̃ = π(q) − π_d (4.55)–(4.56) at the last ``kin.update``
        (v None: first order, ė = 0)."""
        if use_numpy():
            return _oracle_task_jets(self, kin, t, v)
        target = _checked_plane(self.surface.state(t).value, "target")
        P = _plane(_frame(kin, self.frame, v is not None)[2](), self.axis)
        P[:, 0] -= target[_PLANE_ROWS]
        if v is None:
            P[:, 1] = 0.0
        return _first_order(P, v)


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


def plane_task_terms(kin: Kinematics, frame: Any, axis: str, target: np.ndarray, name: str = "task",
                     second_order: bool = False) -> TaskTerms:
    """The plane-plane contact task (4.55): e = compact rows [n; d] of π(q) − π_d, J = J_π (4.56) (J̇_π q̇ at
    second order), on the compiled jets (:func:`~wbcvfi.engine.contacts_compiled.plane_jets`)."""
    if use_numpy():
        return oracle.plane_task_terms(kin, frame, axis, target, name, second_order)
    target = _checked_plane(target, "target")
    P = _plane(_frame(kin, frame, second_order)[2](), axis)
    return TaskTerms(P[:, 0] - target[_PLANE_ROWS], P[:, 3:], None, P[:, 2] if second_order else None, None, name=name)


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
    A, b = np.empty((4, ck.nv)), np.empty(4)
    r = sliding_plane_rows(*ck.tables, g.joint, g.placement, g.kind, g.axis, g.out, 1 + "xyz".index(axis),
                           second_order, ck.v if second_order else ck.zero_v, np.ascontiguousarray(ref), float(gain),
                           A, b)
    return Equality(A[:r], b[:r], name)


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


class HeldFrame:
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
        if self.reference is None:
            self.reference = (np.asarray(kin.poses(self.frame), dtype=float).copy() if use_numpy()
                              else ContactKinematics.of(kin).pose(kin.site(self.frame)))
        return fixed_frame_equality(kin, self.frame, self.name, self.reference, self.gain, self.second_order)


class SlidingPlane:
    """``sliding_plane`` equality of a config (4.61): the plane of ``axis`` of the frame held where each phase
    that holds it began (sliding and turning about the normal allowed), drift corrected with ``gain`` [1/s]."""

    kind = "sliding"
    needs_poses = False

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
            self.reference = (plane_from_pose(kin.poses(self.frame), self.axis) if use_numpy()
                              else _plane_value(_plane(_frame(kin, self.frame, False)[2](), self.axis)))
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
