"""Tasks and constraints of the control engine: each described once, evaluated compiled where it can be.

A *compiled* item registers its rows in the controller's :class:`~wbcvfi.vfi.compiled.RowProgram` (one
compiled call per step evaluates all of them as jets); an *external* item evaluates numpy library terms
(:class:`~wbcvfi.vfi.DistanceTerms` / :class:`~wbcvfi.control.tasks.TaskTerms`) that the engine turns into the
same jets. Either way the rows reach the one QP of :mod:`wbcvfi.engine.qp` with the row formulas
(4.1)/(4.7) (first order) and (4.6)/(4.8) (second order), and each constraint reports a :class:`Monitor`
of its physical values every step (also while it is not enforced).

Compiled: :class:`DistanceConstraint` (point–point, point–line, point–plane pairs, moving obstacles,
``use_residual``), :class:`TiltCone` (4.26)–(4.30), :class:`JointLimitCones` (Fig. 4.6), and the tasks
:class:`PositionTask`, :class:`DistanceTask`. External: :class:`CoalConstraint` (coal's witness points and
normals, :class:`~wbcvfi.vfi.geometry.CollisionPairs`), :class:`ExternalConstraint` (CoM support (4.62), the
CDTS absolute frame's cone, …) and :class:`ExternalTask`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wbcvfi.address_table import c_array
from wbcvfi.errors import ShapeError
from wbcvfi.kinematics import Kinematics
from wbcvfi.vfi.compiled import RowProgram
from wbcvfi.vfi.distances import DistancePair
from wbcvfi.vfi.jets import row_jets
from wbcvfi.vfi.rows import SIDES, SafeDistance
from wbcvfi.vfi.types import DistanceTerms

__all__ = ["Monitor", "cone_monitor", "Constraint", "DistanceConstraint", "TiltCone", "JointLimitCones", "CoalConstraint",
           "ExternalConstraint", "Task", "PositionTask", "DistanceTask", "ExternalTask", "row_jets", "terms_to_jets"]


@dataclass
class Monitor:
    """Physical values of a constraint's rows (k,): ``value`` (what is plotted: a distance [m], the tilt angle
    [rad], a joint's clearance to its nearest limit [rad]), its ``bound``, the ``violation`` (how far past the
    bound, >= 0) and the ``distance`` reported as min_distance: the distance itself for distance rows, the
    angular clearance φ_safe − φ for cones, the clearance to the nearest limit for joints."""

    names: list[str]
    value: np.ndarray
    bound: np.ndarray
    violation: np.ndarray
    unit: str
    distance: np.ndarray | None = None
    #: False where ``value`` is a lower bound, not the exact distance (coal pairs beyond the broad-phase
    #: threshold d_safe + influence: no violation there, hidden or invented); None: all exact
    exact: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.distance is None:
            self.distance = self.value


def terms_to_jets(terms: DistanceTerms, v: np.ndarray | None, use_residual: bool = True) -> np.ndarray:
    """Jets (k, 3 + n) [d, ḋ, d̈₀, J] of numpy terms: ḋ = J q̇ + ζ, d̈₀ = J̇ q̇ + ζ̇ (ζ, ζ̇ dropped when
    ``use_residual`` is False; v None: velocity control, ḋ = ζ)."""
    return row_jets(terms.d, terms.J, terms.zeta, terms.Jdot_qdot, terms.zeta_dot, v, use_residual, terms.names)


#: the row parameters' epoch: bumped whenever a constraint's d_safe, side, gains or safety is set (construction
#: included), so that a controller makes its QP rows' parameters (:func:`~wbcvfi.engine.plan.row_parameters`) again
#: at its next step instead of keeping those of the values it first saw
ROW_EPOCH = [0]
_ROW_FIELDS = frozenset({"d_safe", "d_safe_m", "side", "eta", "eta_d", "eta_p", "safety"})


@dataclass
class Constraint:
    """Common data of a constraint: its name, safe distance (units of its rows: m² for squared distances),
    side, gains (None: the controller's defaults), whether the residual is used, whether it is a safety
    (collision) row, and the ``influence`` distance [m] past d_safe beyond which its rows are switched off
    (still monitored)."""

    name: str
    d_safe: float = 0.0
    side: str = "outside"
    eta: float | None = None
    eta_d: float | None = None
    eta_p: float | None = None
    use_residual: bool = True
    safety: bool = True
    influence: float | None = None
    kind: str = "constraint"
    compiled: bool = field(default=False, init=False)

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _ROW_FIELDS:  # (the QP rows' parameters read it: ROW_EPOCH)
            ROW_EPOCH[0] += 1
        object.__setattr__(self, name, value)

    def __post_init__(self) -> None:
        if self.side not in SIDES:
            raise ShapeError(f"constraint {self.name!r}: side must be one of {', '.join(SIDES)}, got {self.side!r}")

    @property
    def sign(self) -> float:
        return float(SIDES[self.side])

    def safe(self) -> SafeDistance:
        return SafeDistance(self.d_safe)

    def margin(self, d: np.ndarray) -> np.ndarray:
        """Physical margin past d_safe [m] of row values d (for ``influence``)."""
        return self.sign * (d - self.d_safe)

    def monitor(self, d: np.ndarray, q: np.ndarray) -> Monitor:  # pragma: no cover - every kind overrides
        raise NotImplementedError

    def monitor_into(self, d: np.ndarray, q: np.ndarray, state: Any, out: np.ndarray) -> tuple[bool, Any]:
        """The monitor of row values d at q (``state``: the step's :meth:`monitor_state`, or None) written as the
        rows (value, distance, violation) of ``out`` (3, k) without building it: (True, its ``exact`` flags), for
        a kind whose monitor's names never change and whose k is out's; (False, None), nothing written, otherwise
        (then read the :class:`Monitor`). The default offers nothing."""
        return False, None

    def qp_names(self, k: int, monitor: Monitor | None) -> list[str]:
        """Names of this step's k QP rows (the monitored names when they match one to one; without the monitor,
        ``monitor_from_rows`` constraints: :meth:`row_names`)."""
        if monitor is None:
            return self.row_names(k)
        return list(monitor.names) if len(monitor.names) == k else [f"{self.name}[{i}]" for i in range(k)]

    def unused(self) -> np.ndarray | None:
        """Rows of the last evaluation that carry no constraint this step (switched off in the QP), or None."""
        return None

    def off_rows(self, d: np.ndarray) -> np.ndarray | None:
        """Rows (bool) the QP switches off this step, from the row values d of the last evaluation: those past
        d_safe + ``influence`` (:meth:`margin`) and the :meth:`unused` ones; None if none can be."""
        far = self.margin(d) > self.influence if self.influence is not None else None
        unused = self.unused()
        return far if unused is None else (unused if far is None else far | unused)

    #: True when :meth:`monitor` depends only on the step's row values d, q and :meth:`monitor_state` (taken
    #: at the step): the engine then builds the monitor when it is read, not in the step
    #: (:class:`~wbcvfi.engine.deferred.RowsMonitor`), and names the rows with ``qp_names(k, None)``.
    monitor_from_rows = False

    def monitor_state(self) -> Any:
        """What :meth:`monitor_from` needs besides (d, q), taken at the step (default None)."""
        return None

    def monitor_from(self, d: np.ndarray, q: np.ndarray, state: Any) -> Monitor:
        """The monitor of row values d at q with the step's :meth:`monitor_state` (default: :meth:`monitor`)."""
        return self.monitor(d, q)

    def row_names(self, k: int) -> list[str]:
        """Names of the k QP rows of a compiled constraint (fixed by its rows; :meth:`qp_names` with its
        monitor's names): its name for one row (a single row, or the closest of several robot points)."""
        return [self.name] if k == 1 else [f"{self.name}[{i}]" for i in range(k)]


class DistanceConstraint(Constraint):
    """Point–point / point–line (squared, m²) or point–plane (signed, m) distance rows of ``pairs`` (§3.2, §4.2).

    With several robot points (``pairs`` of one constraint) the closest one is enforced each step, as in the
    thesis' torso–arm constraint (§4.3). ``d_safe`` is given in m; the rows use its square for squared
    distances.
    """

    def __init__(self, name: str, pairs: Sequence[DistancePair], *, d_safe: float, **options: Any) -> None:
        kinds = {p.kinds for p in pairs}
        if not pairs or len(kinds) != 1:
            raise ShapeError(f"constraint {name!r}: give one or more pairs of one kind, got {kinds or 'none'}")
        self.squared = "plane" not in next(iter(kinds))
        self.d_safe_m = float(d_safe)
        super().__init__(name, d_safe=self.d_safe_m ** 2 if self.squared else self.d_safe_m, kind="distance",
                         **options)
        self.pairs = list(pairs)
        self.compiled = True

    def safe(self) -> SafeDistance:
        return SafeDistance(self.d_safe_m).squared() if self.squared else SafeDistance(self.d_safe_m)

    def register(self, program: RowProgram) -> list[int]:
        """Rows in ``program``; with ``use_residual=False`` the rows with β_res = 0 of (4.6) exactly, formed in the
        program's call (``RowProgram.add_pairs(without_residual=True)``): ḋ = J q̇ and d̈₀ = J̇ q̇ with the *total*
        J̇ of the thesis (it keeps the obstacle's velocity in J̇; only ζ, ζ̇ go; at first order ḋ = 0 at q̇ = 0)."""
        start = program.k
        renamed = [DistancePair(f"{self.name}@{i}" if len(self.pairs) > 1 else self.name, p.robot, p.other)
                   for i, p in enumerate(self.pairs)]
        program.add_pairs(renamed, without_residual=not self.use_residual)
        return list(range(start, program.k))

    def physical(self, d: np.ndarray) -> np.ndarray:
        return np.sqrt(np.maximum(d, 0.0)) if self.squared else d

    def margin(self, d: np.ndarray) -> np.ndarray:
        return self.sign * (self.physical(d) - self.d_safe_m)

    def _closest(self, d: np.ndarray) -> tuple[float, float]:
        """(the closest point's distance [m], its violation max(0, σ (d_safe − distance)) [m]) of row values d."""
        x = float(d.min()) if d.shape[0] > 1 else float(d[0])
        val = math.sqrt(max(x, 0.0)) if self.squared else x
        return val, max(0.0, self.sign * (self.d_safe_m - val))

    def monitor(self, d: np.ndarray, q: np.ndarray) -> Monitor:
        val, viol = self._closest(d)
        return Monitor([self.name], np.array([val]), np.array([self.d_safe_m]), np.array([viol]), "m")

    def monitor_into(self, d: np.ndarray, q: np.ndarray, state: Any, out: np.ndarray) -> tuple[bool, Any]:
        """:meth:`monitor`'s one row (its name, the constraint's) written into ``out`` (3, 1) (not offered by a
        subclass with a monitor of its own)."""
        if out.shape != (3, 1) or type(self).monitor is not DistanceConstraint.monitor:
            return False, None
        val, viol = self._closest(d)
        out[0, 0] = out[1, 0] = val
        out[2, 0] = viol
        return True, None


class TiltCone(Constraint):
    """Line-angle cone φ ≤ φ_safe [rad] of a frame axis about a fixed world direction, as the margin row
    f_safe − f ≥ 0 with f = ||l − l_ref||² = 2 − 2 cos φ (4.26)–(4.30)."""

    def __init__(self, name: str, frame: Any, *, phi_safe: float, axis: str = "z", reference: Any = (0.0, 0.0, 1.0),
                 **options: Any) -> None:
        options.pop("side", None)  # a margin row f_safe − f ≥ 0
        super().__init__(name, d_safe=0.0, side="outside", kind="tilt_cone", **options)
        self.frame, self.phi_safe, self.axis, self.reference = frame, float(phi_safe), axis, reference
        self.compiled = True

    def register(self, program: RowProgram) -> list[int]:
        program.add_tilt_cone(self.frame, phi_safe=self.phi_safe, axis=self.axis, reference=self.reference,
                              name=self.name)
        return [program.k - 1]

    def monitor(self, d: np.ndarray, q: np.ndarray) -> Monitor:
        return cone_monitor(self.name, self.phi_safe, d)


def cone_monitor(name: str, phi_safe: float, d: np.ndarray) -> Monitor:
    """Monitor of a cone's margin row d = f_safe − f: the angle φ [rad] from f = 2 − 2 cos φ (4.29), its
    bound φ_safe, the violation φ − φ_safe (≥ 0) and the clearance φ_safe − φ."""
    f = (2.0 - 2.0 * math.cos(phi_safe)) - float(d[0])
    phi = math.acos(min(1.0, max(-1.0, 1.0 - f / 2.0)))
    return Monitor([name], np.array([phi]), np.array([phi_safe]), np.array([max(0.0, phi - phi_safe)]), "rad",
                   np.array([phi_safe - phi]))


class JointLimitCones(Constraint):
    """Joint-limit cones (Fig. 4.6) of :func:`~wbcvfi.vfi.joint_limits.joint_cone_sites` cones; monitored as
    each joint's clearance to its nearest position limit [rad]."""

    def __init__(self, name: str, cones: Sequence[Any], model: Any, **options: Any) -> None:
        options.pop("side", None)  # margin rows
        super().__init__(name, d_safe=0.0, side="outside", kind="joint_limit_cones", **options)
        self.cones = list(cones)
        self.iq = np.array([c.idx_q for c in self.cones], dtype=int)
        self.lo = np.array([model.lowerPositionLimit[i] for i in self.iq])
        self.hi = np.array([model.upperPositionLimit[i] for i in self.iq])
        self.names = [f"joint_limit_{c.joint}" for c in self.cones]
        self.compiled = True

    def register(self, program: RowProgram) -> list[int]:
        start = program.k
        program.add_joint_cones(self.cones)
        return list(range(start, program.k))

    def row_names(self, k: int) -> list[str]:
        return list(self.names) if len(self.names) == k else super().row_names(k)

    def monitor(self, d: np.ndarray, q: np.ndarray) -> Monitor:
        qj = q[self.iq]
        margin = np.minimum(qj - self.lo, self.hi - qj)
        return Monitor(list(self.names), margin, np.zeros(len(self.iq)), np.maximum(0.0, -margin), "rad")


class ExternalConstraint(Constraint):
    """Rows from a numpy library function ``evaluate(kin, t, second_order) -> DistanceTerms``; ``monitor(d, q)``
    gives the Monitor (default: the rows' values against d_safe, in ``unit``)."""

    monitor_from_rows: bool | None = None  # None: decided per instance (the default monitor: True); subclasses say

    def __init__(self, name: str, evaluate: Callable[..., DistanceTerms], *, monitor: Callable[..., Monitor] | None = None,
                 unit: str = "m", kind: str = "external", **options: Any) -> None:
        super().__init__(name, kind=kind, **options)
        self.evaluate, self._monitor, self.unit = evaluate, monitor, unit
        self.distances: Callable[..., np.ndarray] | None = None  # values only (kin, t) -> d, for monitoring
        self.names: list[str] | None = None
        if type(self).monitor_from_rows is None:  # the default monitor reads only the row values (a given
            # ``monitor`` function may read anything)
            self.monitor_from_rows = monitor is None and type(self).monitor is ExternalConstraint.monitor

    def monitor(self, d: np.ndarray, q: np.ndarray) -> Monitor:
        if self._monitor is not None:
            return self._monitor(d, q)
        k = d.shape[0]
        names = self._names(k)
        return Monitor(list(names), d.copy(), np.full(k, self.d_safe), np.maximum(0.0, self.sign * (self.d_safe - d)),
                       self.unit)

    def _names(self, k: int) -> list[str]:
        return self.names if self.names is not None and len(self.names) == k else [self.name] * k

    def row_names(self, k: int) -> list[str]:
        """The QP rows' names: those of the default monitor (``names``, else the constraint's name per row)."""
        return list(self._names(k)) if self._monitor is None else super().row_names(k)


class CoalConstraint(ExternalConstraint):
    """Signed distances [m] between real robot geometry and environment shapes or the robot itself (coal), one
    row per pair of :class:`~wbcvfi.vfi.geometry.CollisionPairs` (its names, ``coal:<g1>|<g2>``)."""

    needs_poses = False  # reads only Pinocchio's joint placements and (q, v): the compiled coal rows
    monitor_from_rows = True  # its monitor: the rows' values and monitor_state(); built when read

    def __init__(self, name: str, pairs: Any, *, d_safe: float, compiled_points: bool = True, **options: Any) -> None:
        super().__init__(name, self._terms, d_safe=d_safe, kind="coal", **options)
        self.pairs = pairs
        if compiled_points:  # witness-point Jacobians and rates from the model's shared compiled pass
            from wbcvfi.vfi.compiled import PointKinematics

            pairs.point_kinematics = PointKinematics.shared(pairs.robot.model)
        self.k_pairs = len(pairs.pairs)
        from wbcvfi.vfi.geometry_step import violation_into

        self._violation = violation_into
        self._bound: np.ndarray | None = None  # the monitors' bound d_safe (k_pairs,), read only
        self._mon_key: tuple | None = None  # (d_safe, side, influence) of _mon
        self._mon = np.zeros(3)
        self._step_settings: tuple = (None, False, True)  # (within [m] or None, cut, use_residual) of _mon_key
        self._step_kin: Any = None  # the Kinematics object the pairs' CoalStep was first run with
        self._bound_settings: tuple | None = None  # the CoalStep's settings object of this constraint's last bind
        self._off: np.ndarray | None = None  # off_rows of the last jets
        self._last_jets: np.ndarray | None = None
        self._qp_names: list[str] | None = None
        self.names = list(pairs.names)[: self.k_pairs]  # monitored: one distance per pair
        # monitor-only: exact distances within the broad-phase threshold, bounds beyond (flagged in Monitor.exact)
        self.distances = lambda kin, t: pairs.bounded_distances(
            kin, t, None if self.influence is None else self.d_safe + self.influence)

    def _terms(self, kin: Any, t: float, second_order: bool) -> DistanceTerms:
        """All rows of the pairs (witness rows, then contact rows); pairs farther than d_safe + influence
        skip the exact query (the broad phase of CollisionPairs)."""
        within = None if self.influence is None else self.d_safe + self.influence
        return self.pairs.distance_terms(kin, t=t, second_order=second_order, active_within=within)

    def jets(self, kin: Any, t: float, v: np.ndarray | None) -> np.ndarray:
        """Jets (rows, 3 + nv) [d, ḋ, d̈₀, J] of all rows at the last ``kin.update`` and time t [s] (v None: first
        order): ``terms_to_jets(self.evaluate(kin, t, v is not None), v, self.use_residual)`` without building
        :class:`DistanceTerms` (the engine's per-step path). Rows held outside d_safe whose exact distance is past
        d_safe + influence get J = 0 and are flagged unused: the engine switches them off there anyway
        (:meth:`rows_step`'s jets). Fresh arrays: these jets, and the off rows :meth:`off_rows` gives for them, keep
        their values through later calls (:meth:`rows_step`, the engine's, gives the step's own arrays)."""
        jets = self.rows_step(kin, t, v)[0].copy()
        if self._off is not None:
            self._off = self._off.copy()
        self._last_jets = jets
        return jets

    def rows_step(self, kin: Any, t: float, v: np.ndarray | None) -> tuple:
        """The step's rows and what the controller reads of them, in one call: (the :meth:`jets`, a copy of their
        values d (rows,) [m], the QP rows' names (:meth:`qp_names`), the rows the QP switches off (:meth:`off_rows`
        of d) and the monitor's state (:meth:`monitor_state`)), as those calls give them one by one.

        The compiled path (:class:`~wbcvfi.vfi.geometry_step.CoalStep`, ``pairs.step_jets``): its settings
        (:meth:`CoalStep.bind <wbcvfi.vfi.geometry_step.CoalStep.bind>`) are made again when d_safe, side,
        influence, use_residual or the pairs' active_within, skipped_distance, second_order, contact_within
        change, or when another caller bound the step since; a step is then its ``run``. A step like the last is
        its ``steady``, whose jets and off rows are the step's own arrays, rewritten at its next such call (as the
        row program's jets are at every step: the controller's rows are views of its last step)."""
        pairs = self.pairs
        key = (self.d_safe, self.side, self.influence, self.use_residual, pairs.active_within, pairs.skipped_distance,
               pairs.second_order, pairs.contact_within)
        if key != self._mon_key:  # (d_safe [m], sign, influence [m] or inf: the compiled off rows, see off_rows)
            self._mon = np.array([self.d_safe, self.sign, np.inf if self.influence is None else self.influence])
            within = pairs.active_within if self.influence is None else self.d_safe + self.influence
            self._step_settings = (within, self.side == "outside" and within is not None, bool(self.use_residual))
            self._mon_key, self._bound_settings = key, None
        step = pairs._step
        jets = None
        if step is not None and kin is self._step_kin and step._settings is self._bound_settings:
            jets = step.steady(kin, t, v)  # (a step like the last: its compiled calls without run's checks)
        if jets is None:
            within, cut, residual = self._step_settings
            if step is not None and kin is self._step_kin:  # (the step built, for this kinematics object)
                if step._settings is not self._bound_settings:  # (bound by another caller since, or the key changed)
                    step.bind(within, cut, residual, self._mon)
                    self._bound_settings = step._settings
                jets = step.run(kin, t, v)
            else:
                jets = pairs.step_jets(kin, t, v, within, cut, residual, self._mon)
                step = pairs._step
                if step is not None and isinstance(kin, Kinematics):
                    self._step_kin, self._bound_settings = kin, step._settings
        if jets is not None:  # (the compiled per-step path: the same jets in one compiled call around coal's query)
            off = step.off
        else:
            arrays = pairs.terms_arrays(kin, t, v is not None, within, cut=cut)
            jets = row_jets(*arrays, v, self.use_residual, pairs.names)
            off = ~np.asarray(pairs.last_active, bool)
            if self.influence is not None:
                off |= self.margin(jets[:, 0]) > self.influence
        return self.rows_of(jets, off)

    def rows_of(self, jets: np.ndarray, off: np.ndarray | None) -> tuple:
        """:meth:`rows_step`'s answer for this step's jets and the off rows computed with them (also the controller's
        steady step, :mod:`wbcvfi.engine.steady`, after :meth:`CoalStep.steady_at
        <wbcvfi.vfi.geometry_step.CoalStep.steady_at>`)."""
        state = self.__dict__  # (per-step state: set in the instance's dict, past Constraint.__setattr__'s check)
        state["_off"], state["_last_jets"] = off, jets
        d = jets[:, 0]
        names = self._qp_names
        if (off is not None and type(self) is CoalConstraint and names is not None and len(names) == d.shape[0]
                and off.shape[0] == d.shape[0]):  # (what qp_names, off_rows(d) and monitor_state give here)
            return jets, d.copy(), names, off, self.pairs.last_exact
        return jets, d.copy(), self.qp_names(d.shape[0], None), self.off_rows(d), self.monitor_state()

    def off_rows(self, d: np.ndarray) -> np.ndarray | None:
        """:meth:`Constraint.off_rows` of the last :meth:`jets` (d: their values, ``jets[:, 0]``): past d_safe +
        influence or unused, computed with those jets (in the compiled call, or after the general path)."""
        if self._off is not None and d.base is self._last_jets and d.shape[0] == self._off.shape[0]:
            return self._off
        return super().off_rows(d)

    def monitor(self, d: np.ndarray, q: np.ndarray) -> Monitor:
        return self.monitor_from(d, q, self.monitor_state())

    def monitor_state(self) -> np.ndarray | None:
        """The pairs whose last distance is exact (``pairs.last_exact``, None: all; not copied: every query sets a
        fresh array, none writes it in place)."""
        return self.pairs.last_exact

    def monitor_from(self, d: np.ndarray, q: np.ndarray, state: np.ndarray | None) -> Monitor:
        """The Monitor of the pairs' distances ``d[:k_pairs]`` [m] (the contact rows are QP rows only) with the step's
        exactness flags ``state`` (:meth:`monitor_state`, owned)."""
        k, d_safe = self.k_pairs, self.d_safe
        d = d[:k].copy()
        if self._bound is None or (k and self._bound[0] != d_safe):
            self._bound = np.full(k, d_safe)
            self._bound.flags.writeable = False  # (shared by the monitors of every step)
        violation = np.empty(k)
        self._violation(d, float(d_safe), float(self.sign), violation)  # max(0, sign (d_safe − d)), compiled
        return Monitor(list(self.names), d, self._bound, violation, "m", exact=state)

    def monitor_into(self, d: np.ndarray, q: np.ndarray, state: np.ndarray | None, out: np.ndarray) -> tuple[bool, Any]:
        """:meth:`monitor_from` (its names: the pairs', fixed) written into ``out`` (3, k_pairs): the distances
        ``d[:k_pairs]`` as value and distance, the violation computed into the third row; returns ``state`` (not
        offered by a subclass with a monitor of its own)."""
        k = self.k_pairs
        if out.shape != (3, k) or d.shape[0] < k or type(self).monitor_from is not CoalConstraint.monitor_from:
            return False, None
        out[0] = out[1] = d[:k]
        self._violation(out[0], float(self.d_safe), float(self.sign), out[2])
        return True, state

    def exact_monitor(self, mon: Monitor, kin: Any, t: float) -> Monitor:
        """``mon`` with its lower bounds replaced by coal's exact distances (for logs; outside the control step)."""
        if mon.exact is None or mon.exact.all():
            return mon
        idx = np.flatnonzero(~mon.exact)
        d = mon.value.copy()
        d[idx] = self.pairs.exact_distances(kin, t, idx)
        return Monitor(mon.names, d, mon.bound, np.maximum(0.0, self.sign * (self.d_safe - d)), mon.unit)

    def qp_names(self, k: int, monitor: Monitor | None) -> list[str]:
        """The rows' names (``pairs.names``: one list, the same object at every step, as a compiled block's)."""
        if self._qp_names is None or len(self._qp_names) != k:
            self._qp_names = list(self.pairs.names)
        return self._qp_names

    def unused(self) -> np.ndarray | None:
        return ~np.asarray(self.pairs.last_active, bool)


# ------------------------------------------------------------------------------------------ tasks
@dataclass
class Task:
    """A task e = y − target driven to zero by the controller; ``name`` labels it."""

    name: str = "task"
    compiled: bool = field(default=False, init=False)

    #: the shape of a compiled task's ``target`` (None: no target array): an assigned target is converted to a
    #: float64 array of this shape, copied only when it is strided, misaligned or read-only (the compiled QP is
    #: specialised for C-contiguous writeable arrays; another layout would compile a kernel inside the step), so
    #: a C-contiguous float64 array given as the target stays the caller's (writing it moves the target)
    _target_shape = None

    def __setattr__(self, name: str, value: Any) -> None:
        if name == "target" and self._target_shape is not None:
            value = np.asarray(value, dtype=float)
            if value.shape != self._target_shape:
                value = value.reshape(self._target_shape)
            value = c_array(value)
        object.__setattr__(self, name, value)


class PositionTask(Task):
    """e = p − p_target [m] of a point on ``frame`` (with ``offset`` in the frame)."""

    _target_shape = (3,)

    def __init__(self, frame: Any, target: Any, *, offset: Any = None, name: str = "task") -> None:
        super().__init__(name)
        self.frame, self.offset = frame, offset
        self.target = target  # (a float64 (3,) array: Task.__setattr__)
        self.compiled = True

    def register(self, program: RowProgram) -> list[int]:
        start = program.k
        program.add_point_coordinates(self.frame, self.offset, name=f"{self.name}:{id(self)}")
        return list(range(start, program.k))


class DistanceTask(Task):
    """e = d − target of one distance pair (point–plane signed [m]; point–point/line squared [m²])."""

    _target_shape = (1,)

    def __init__(self, pair: DistancePair, target: float = 0.0, *, name: str = "task") -> None:
        super().__init__(name)
        self.pair, self.target = pair, np.array([float(target)])  # (an assigned float becomes (1,): Task.__setattr__)
        self.compiled = True

    def register(self, program: RowProgram) -> list[int]:
        program.add_pairs([DistancePair(f"{self.name}:{id(self)}", self.pair.robot, self.pair.other)])
        return [program.k - 1]


class ExternalTask(Task):
    """A task from a numpy function ``evaluate(kin, t, second_order) -> TaskTerms``."""

    def __init__(self, evaluate: Callable[..., Any], *, name: str = "task") -> None:
        super().__init__(name)
        self.evaluate = evaluate
