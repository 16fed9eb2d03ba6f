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
  whose 4 compact plane rows have rank 3 and are reduced to an orthonormal basis of their row space
  (:mod:`wbcvfi.engine.contact_equalities`, with the set of held contacts and the unactuated-base map).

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

from collections.abc import Sequence
from typing import Any

import numpy as np

from wbcvfi.control.tasks import TaskTerms
from wbcvfi.dq import algebra as dqa
from wbcvfi.dq.primitives import plane_from_pose  # noqa: F401 (a name of this module before the equalities moved)
from wbcvfi.engine import contacts_numpy as oracle
from wbcvfi.engine.contact_equalities import (  # (the equalities live there; re-exported here)
    _PLANE_ROWS, ContactSet, FrameItem, HeldFrame, SlidingPlane, _checked_plane, _frame, _plane, fixed_frame_equality,
    sliding_plane_equality, unactuated_base_map,
)
from wbcvfi.engine.contacts_compiled import ContactKinematics, baumgarte, numpy_path, use_numpy
from wbcvfi.engine.contacts_kernels import (
    com_support_rows, plane_task_rows, point_distance_row, support_area_row, support_scratch, support_vertices,
)
from wbcvfi.engine.contacts_numpy import pose_error
from wbcvfi.engine.items import ExternalConstraint, ExternalTask, Monitor, terms_to_jets
from wbcvfi.vfi.jets import task_jets
from wbcvfi.errors import ConfigError, ShapeError, WbcvfiError
from wbcvfi.kinematics import Kinematics
from wbcvfi.vfi.distances import distance_terms
from wbcvfi.vfi.support_polygon import support_polygon_area
from wbcvfi.vfi.types import DistanceTerms

__all__ = ["ComSupport", "ContactSet", "HeldFrame", "PlaneContactTask", "PointDistanceTask", "SlidingPlane",
           "SupportAreaTask", "SupportPolygon", "baumgarte", "euclidean", "fixed_frame_equality", "numpy_path", "plane_task_terms",
           "pose_error", "sliding_plane_equality", "unactuated_base_map"]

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
        # (compiled kinematics, the contact list, its point SiteJets, the kernels' scratch: V, float, int64)
        self._plan: tuple | None = None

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
        ck, g, fixed, plan = self._compiled(kin)
        V = np.empty_like(plan[3])  # (returned: a fresh buffer)
        m = support_vertices(*ck.tables, g.joint, g.placement, g.kind, g.axis, g.out, fixed, V, plan[4], plan[5])
        return V[:m]

    def _compiled(self, kin: Kinematics | None) -> tuple[ContactKinematics, Any, np.ndarray, tuple]:
        """(compiled kinematics at ``kin``'s state, the contact sites' SiteJets, the sole corners, the plan: its
        [3:6] the kernels' scratch, a vertex buffer V (f + c, 2, W) and :func:`support_scratch`'s, made once per
        compiled kinematics and contact list and reused from call to call)."""
        ck = ContactKinematics.of(self.kin if kin is None else kin)
        fixed = self._fixed_corners(ck)
        plan = self._plan
        if plan is None or plan[0] is not ck or plan[1] is not self.contacts:  # (activate() sets a new list)
            k = fixed.shape[0] + len(self.contacts)
            plan = self._plan = (ck, self.contacts, ck.point_group(self.contacts), np.empty((k, 2, 3 + ck.nv)),
                                 *support_scratch(k, ck.nv))
        return ck, plan[2], fixed, plan

    def area_task(self, name: str = "support_area", kin: Kinematics | None = None,
                  second_order: bool = False) -> TaskTerms:
        """The area A [m²] (4.41) as a task (the controller's η < 0 makes it grow); J_A (4.54) from the contact
        sites (J̇_A q̇ at second order)."""
        if use_numpy():
            terms = support_polygon_area(self.kin if kin is None else kin, self.vertices(kin), name=name,
                                         second_order=second_order)
            return TaskTerms(terms.d, terms.J, None, terms.Jdot_qdot, None, name=name)
        A = self.area_jet(kin)
        return TaskTerms(A[0:1], A[None, 3:], None, A[2:3] if second_order else None, None, name=name)

    def area_jet(self, kin: Kinematics | None = None) -> np.ndarray:
        """The area's jet (W,) [A, Ȧ, J̇_A q̇, J_A] (4.41)/(4.54) at ``kin``'s state, one compiled call (hull and
        shoelace sum: :func:`~wbcvfi.engine.contacts_kernels.support_area_row`)."""
        ck, g, fixed, plan = self._compiled(kin)
        A = np.empty(3 + ck.nv)
        support_area_row(*ck.tables, g.joint, g.placement, g.kind, g.axis, g.out, fixed, *plan[3:6], A)
        return A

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
        names = self._row_names(name, m)
        if not second_order:
            return DistanceTerms(d[:, 0], d[:, 3:], np.zeros(m), names=names)
        return DistanceTerms(d[:, 0], d[:, 3:], np.zeros(m), d[:, 2], np.zeros(m), names)

    def _row_names(self, name: str, m: int) -> list[str]:
        """The CoM rows' names ``name[i]`` (m,), one list per (name, m)."""
        names = self._names.get((name, m))
        if names is None:
            names = self._names[(name, m)] = [f"{name}[{i}]" for i in range(m)]
        return names

    def com_jets(self, margin: float, second_order: bool = False, kin: Kinematics | None = None) -> np.ndarray:
        """Jets (m, 3 + n) [d, ḋ, d̈₀, J] of :meth:`com_terms`'s rows (ζ = 0: ḋ = J q̇; first order: ḋ = d̈₀ = 0),
        one compiled call (:func:`~wbcvfi.engine.contacts_kernels.com_support_rows`: hull, CoM jet and rows)."""
        ck, g, fixed, plan = self._compiled(kin)
        if second_order and ck.v is None:
            raise WbcvfiError("com_terms: second-order rows need joint velocities: call kin.update(q, v)")
        cg, w = ck.com_group
        V = plan[3]
        out = np.empty((V.shape[0], V.shape[2]))  # (fresh: the rows are returned, a monitor may read them later)
        m = com_support_rows(*ck.tables, g.joint, g.placement, g.kind, g.axis, g.out, fixed, V, plan[4], plan[5],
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
    monitor_from_rows = True  # the monitor reads only the rows' values: built when read (engine.deferred)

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
        dm = float(d.min())  # the CoM projection's clearance to the shrunk polygon [m]
        a = np.array([dm, 0.0, -dm if not -dm <= 0.0 else 0.0])  # value, bound, violation (one array, three views)
        return Monitor([self.name], a[0:1], a[1:2], a[2:3], "m")

    def qp_names(self, k: int, monitor: Monitor | None) -> list[str]:
        """Names of this step's k QP rows: ``name[i]`` (one list per k, made once), ``[name]`` for one row."""
        return self.support._row_names(self.name, k) if k != 1 else [self.name]


def _oracle_task_jets(task: ExternalTask, kin: Kinematics, t: float, v: np.ndarray | None) -> np.ndarray:
    """The task jets [e, ė, ë₀, J] of the numpy oracle's TaskTerms (inside :func:`numpy_path`)."""
    return task_jets(task.evaluate(kin, t, v is not None), v)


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
        A = self.support.area_jet(kin)[None, :]
        if v is None:
            A[:, 1] = 0.0
        return _first_order(A, v)


class PointDistanceTask(ExternalTask):
    """``point_point`` task of a config: e = ||p − c|| − ``target`` [m] between the robot point of ``pair.robot``
    and the point obstacle ``pair.other`` (moving allowed: ρ = ∂e/∂t), the Euclidean distance of :func:`euclidean`
    (compiled: :func:`~wbcvfi.engine.contacts_kernels.point_distance_row`; numpy oracle: :func:`euclidean` of
    :func:`~wbcvfi.vfi.distance_terms`); :meth:`jets` the engine's per-step jets (no TaskTerms)."""

    needs_poses = False

    def __init__(self, pair: Any, target: float, *, name: str = "task") -> None:
        if pair.robot.kind != "point" or pair.other.kind != "point":
            raise ShapeError(f"PointDistanceTask: a point-point pair is needed, got {pair.robot.kind}-{pair.other.kind}")
        super().__init__(self._terms, name=name)
        self.pair, self.target, self._pairs = pair, float(target), [pair]
        self._plan: tuple | None = None  # (compiled kinematics, the robot point's SiteJets)

    def _jet(self, kin: Kinematics, t: float, second_order: bool) -> tuple[ContactKinematics, np.ndarray]:
        """(compiled kinematics, the jet (1, W) of e = ||p − c|| − target: value, total rate, total drift,
        Jacobian), one compiled call (:func:`~wbcvfi.engine.contacts_kernels.point_distance_row`)."""
        ck = ContactKinematics.of(kin)
        if second_order and ck.v is None:
            raise WbcvfiError("second-order task terms need joint velocities: call kin.update(q, v)")
        st = self.pair.other.state(t)
        plan = self._plan
        if plan is None or plan[0] is not ck:  # the robot point's SiteJets, looked up once per compiled kinematics
            site = kin.site(self.pair.robot.frame, self.pair.robot.offset)
            plan = self._plan = (ck, ck.point_group([site]))
        g = plan[1]
        out = np.empty((1, 3 + ck.nv))
        point_distance_row(*ck.tables, g.joint, g.placement, g.kind, g.axis, g.out, _pure(st.value), _pure(st.dot),
                           _pure(st.ddot), self.target, out[0])
        return ck, out

    def _terms(self, kin: Kinematics, t: float, second_order: bool) -> TaskTerms:
        if use_numpy():
            terms = euclidean(distance_terms(kin, self._pairs, t=t, second_order=second_order),
                              kin.v if second_order else None)
            return TaskTerms(terms.d - self.target, terms.J, terms.zeta, terms.Jdot_qdot, terms.zeta_dot, name=self.name)
        ck, e = self._jet(kin, t, second_order)
        d = e[0]
        rho = d[1] - (d[3:] @ ck.v if ck.v is not None else 0.0)  # ḋ = J q̇ + ρ
        return TaskTerms(d[0:1], d[None, 3:], np.array([rho]),
                         d[2:3] if second_order else None, np.zeros(1) if second_order else None, name=self.name)

    def jets(self, kin: Kinematics, t: float, v: np.ndarray | None) -> np.ndarray:
        """Jets (1, 3 + n) [e, ė = J q̇ + ρ, ë₀ = J̇ q̇ + ρ̇, J] at the last ``kin.update`` and time t [s] (v None:
        first order, ė = ρ, ë₀ = 0): the compiled jet's total rate and drift."""
        if use_numpy():
            return _oracle_task_jets(self, kin, t, v)
        return _first_order(self._jet(kin, t, v is not None)[1], v)


class PlaneContactTask(FrameItem, ExternalTask):
    """``plane_plane`` task (4.55)–(4.56): the plane of ``axis`` of the site ``frame`` onto the plane obstacle
    ``surface`` (its ``state(t).value``) (:func:`plane_task_terms`); :meth:`jets` the engine's per-step jets."""

    needs_poses = False

    def __init__(self, frame: Any, axis: str, surface: Any, *, name: str = "task") -> None:
        super().__init__(lambda kin, t, so: plane_task_terms(kin, frame, axis, surface.state(t).value,
                                                             second_order=so), name=name)
        self.frame, self.axis, self.surface = frame, axis, surface
        self._target_of: bytes | None = None  # the last target plane (8,), bytewise, and its compact rows
        self._target_rows = np.zeros(4)

    def jets(self, kin: Kinematics, t: float, v: np.ndarray | None) -> np.ndarray:
        """Jets (4, 3 + n) [e, ė = J_π q̇, J̇_π q̇, J_π] of π̃ = π(q) − π_d (4.55)–(4.56) at the last ``kin.update``
        (v None: first order, ė = 0)."""
        if use_numpy():
            return _oracle_task_jets(self, kin, t, v)
        target = np.asarray(self.surface.state(t).value, dtype=float)
        tb = target.tobytes()
        if tb != self._target_of:  # the target plane checked once per plane
            self._target_rows = np.ascontiguousarray(_checked_plane(target, "target")[_PLANE_ROWS])
            self._target_of = tb
        if self.axis not in ("x", "y", "z"):
            raise ShapeError(f"unknown axis {self.axis!r}; valid choices: x, y, z")
        ck, g, _ = self._jets(kin, v is not None)
        P = np.empty((4, 3 + ck.nv))
        plane_task_rows(*ck.tables, g.joint, g.placement, g.kind, g.axis, g.out, 1 + "xyz".index(self.axis),
                        self._target_rows, v is None, P)
        return P


def _pure(a: Any) -> np.ndarray:
    """A point state's pure quaternion (4,) as floats (the compiled kernels' argument)."""
    return a if type(a) is np.ndarray and a.dtype == np.float64 else np.asarray(a, dtype=float)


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
    """The plane-plane contact task (4.55): e = compact rows [n; d] of π(q) − π_d, J = J_π (4.56) (J̇_π q̇ at
    second order), on the compiled jets (:func:`~wbcvfi.engine.contacts_compiled.plane_jets`)."""
    if use_numpy():
        return oracle.plane_task_terms(kin, frame, axis, target, name, second_order)
    target = _checked_plane(target, "target")
    P = _plane(_frame(kin, frame, second_order)[2](), axis)
    return TaskTerms(P[:, 0] - target[_PLANE_ROWS], P[:, 3:], None, P[:, 2] if second_order else None, None, name=name)


