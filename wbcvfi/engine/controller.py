"""``Controller``: the one control engine — tasks, constraints, equalities and bounds -> one verified QP.

    ctrl = Controller(robot, mode="torque", task=PositionTask("tool0", [0.3, 0.3, 0.4]),
                      constraints=[DistanceConstraint("ee_ball", pairs, d_safe=0.2)], kp=16.0, kd=8.0)
    tau = ctrl.step(q, v, t)          # the command; ctrl.build(q, v, t) returns the QP for inspection

Per step: one compiled call evaluates every compiled row (tasks and constraints, :mod:`wbcvfi.vfi.compiled`);
external items (coal pairs, CoM support, CDTS frames) evaluate their numpy terms on a
:class:`~wbcvfi.kinematics.Kinematics` updated once; every constraint reports a :class:`Monitor`; the
enforced rows, the joint limits (:mod:`wbcvfi.engine.limits`, held unless ``limits="none"``), the box bounds
and the equalities go to :class:`~wbcvfi.engine.qp.JetQP` (compiled active set, KKT-checked, ProxQP fallback
with slack relaxation). Modes: ``velocity`` (3.1) returns q̇; ``acceleration`` (3.3) returns q̈; ``torque``
(3.7) returns τ = M q̈ + n with (M, n) from ``dynamics`` ("pinocchio", "dqgp" or an object with
``mass_and_bias(q, v)``); ``hierarchical`` (3.5)–(3.6) returns q̈ of the two-level controller
(``hierarchy_alpha`` [1/s] damps the null-space motion; given in torque mode, τ follows the two-level q̈).
``unactuated_base`` (torque, free-flyer robots): the base gets no torque; the active equalities are the contacts
and τ = P (M q̈ + n) with their forces λ (:func:`~wbcvfi.engine.contacts.unactuated_base_map`, the forces that
need the least joint torque relative to the effort limits).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from wbcvfi.address_table import c_array
from wbcvfi.control.controllers import Equality
from wbcvfi.control.qp import QPProblem
from wbcvfi.engine.contact_equalities import stack_equalities
from wbcvfi.engine.contacts import unactuated_base_map
from wbcvfi.engine.controller_parts import RowReports, dynamics_of, free_flyer_nv
from wbcvfi.engine import plan
from wbcvfi.engine.deferred import CompiledMonitor, ExternalMonitor, Pending, RowsMonitor
from wbcvfi.engine.items import ROW_EPOCH, Constraint, Monitor, Task, terms_to_jets
from wbcvfi.engine.limits import JointLimits, command_box, user_box
from wbcvfi.engine.qp import JetQP, RowParameters
from wbcvfi.engine.steady import SteadyStep
from wbcvfi.errors import NonFiniteError, ShapeError
from wbcvfi.kinematics import Kinematics
from wbcvfi.vfi.compiled import RowProgram
from wbcvfi.vfi.jets import task_jets

__all__ = ["Controller", "MODES"]

MODES = ("velocity", "acceleration", "hierarchical", "torque")
_F8 = np.dtype(np.float64)  # (the native float64 dtype: ``a.dtype is _F8`` as the fast test)
_BLOCK, _ONE, _EXT_OFF = plan.BLOCK, plan.ONE, plan.EXT_OFF


class Controller(RowReports):
    """A whole-body QP controller on the compiled engine (see the module docstring).

    Keyword-only options: ``eta`` [1/s] (velocity task gain), ``kp`` [1/s²], ``kd`` [1/s] (acceleration task
    gains), ``damping`` λ, default row gains ``vfi_eta`` [1/s], ``vfi_eta_d`` [1/s], ``vfi_eta_p`` [1/s²];
    ``limits``: a :class:`JointLimits`, "all" (default) or "none"; ``lower``/``upper``: extra box bounds on the
    command (callables (q, v, task_error) -> array allowed); ``bounds``: both at once, a callable (q, v,
    task_error) -> (lower, upper) (e.g. (3.4), one evaluation a step); ``acceleration_limit`` [rad/s²];
    ``velocity_limit`` [rad/s]; ``equalities``: callables kin -> :class:`Equality`; ``backend``
    (active_set | proxqp | quadprog), ``fallback``, ``relax`` (SlackOptions).
    """

    def __init__(self, robot: Any, *, mode: str = "velocity", task: Task | None = None,
                 tasks: Sequence[Task] = (), constraints: Sequence[Constraint] = (),
                 equalities: Sequence[Callable[[Kinematics], Equality]] = (), equality_names: Sequence[str] = (),
                 dynamics: Any = "pinocchio", eta: float = 1.0, kp: float = 1.0, kd: float = 2.0,
                 damping: float = 0.01, vfi_eta: float = 1.0, vfi_eta_d: float = 8.0, vfi_eta_p: float = 4.0,
                 limits: JointLimits | str = "all", acceleration_limit: float | None = None,
                 velocity_limit: float | None = None, lower: Any = None, upper: Any = None, bounds: Any = None,
                 backend: str = "active_set", fallback: bool = True, relax: Any = None,
                 hierarchy_alpha: float | None = None, kinematics: Kinematics | None = None,
                 unactuated_base: bool = False) -> None:
        if mode not in MODES:
            raise ShapeError(f"unknown controller mode {mode!r}; valid choices: {', '.join(MODES)}")
        self.model = getattr(robot, "model", robot)
        self.mode, self.n = mode, self.model.nv
        self._q_shape, self._v_shape = (self.model.nq,), (self.model.nv,)
        self.order = 1 if mode == "velocity" else 2
        if hierarchy_alpha is not None and mode == "velocity":
            raise ShapeError("hierarchy_alpha: the two-level controller (3.5)-(3.6) is acceleration-level "
                             "(mode acceleration, hierarchical or torque)")
        self.alpha = hierarchy_alpha if hierarchy_alpha is not None else (1.0 if mode == "hierarchical" else None)
        if self.alpha is not None and not (math.isfinite(self.alpha) and self.alpha >= 0):
            raise ShapeError(f"hierarchy_alpha must be a finite number >= 0 [1/s], got {self.alpha}")
        self.kin = kinematics if kinematics is not None else Kinematics(self.model)
        self.program = RowProgram(self.kin)
        self.constraints = list(constraints)
        names = [c.name for c in self.constraints]
        if len(set(names)) != len(names):
            raise ShapeError(f"constraint names must be unique, got {names}")
        all_tasks = list(tasks) + ([task] if task is not None else [])
        self._task_rows: dict[int, list[int]] = {}
        self._task_slices: dict[int, Any] = {}
        for t in all_tasks:
            self._register_task(t)
        self._rows: dict[str, list[int]] = {}
        for c in self.constraints:
            if c.compiled:
                self._rows[c.name] = c.register(self.program)
        self._plan = plan.items(self.constraints, self._rows, self.program)
        self._finite_in_program = self.program.k > 0  # (q, v tested in its call)
        self._segments: dict[tuple[bool, ...], plan.Layout] = {}  # per enforced flags: segments, last row layout
        self._layout = plan.Layout([])  # the last step's, and the enforced set it was planned for (and a copy)
        self._enforced_as: tuple[Any, Any] = (None, None)
        self._no_jets = np.zeros((0, 3 + self.n))
        self._views: tuple = (None, None, {})  # (the program's jets array, its values column, task -> (task, rows))
        self._zeros: dict[int, np.ndarray] = {}  # the zero targets of the external tasks, per row count (read only)
        self._monitor_slots = [CompiledMonitor(it.c, it.rows) if it.kind != plan.EXTERNAL else RowsMonitor(it.c, i)
                               for i, it in enumerate(self._plan)]  # (external: replaced unless monitor_from_rows)
        self.rows_values: list[Any] = [None] * len(self._plan)  # the step's (d, q, state) of each RowsMonitor
        self.compiled_values: tuple[np.ndarray, np.ndarray] = (np.zeros(0), np.zeros(0))  # the step's (d, q)
        self.task = task if task is not None else (all_tasks[0] if all_tasks else None)
        self.enforced = set(names)
        self.equalities, self.equality_names = list(equalities), list(equality_names)
        self.active_equalities = list(range(len(self.equalities)))
        self.dynamics = dynamics_of(dynamics, self.model) if mode == "torque" else None
        self.n_base = free_flyer_nv(self.model) if unactuated_base else 0  # unactuated base coordinates
        if unactuated_base and mode != "torque":
            raise ShapeError("unactuated_base: only torque control has actuation (mode torque)")
        self.last_contact_forces: np.ndarray | None = None  # λ of the contact equalities (unactuated base)
        tmax = np.asarray(self.model.effortLimit, dtype=float)[self.n_base:]
        self.contact_weights = np.where(np.isfinite(tmax) & (tmax > 0) & (tmax < 1e300), 1.0 / tmax, 0.0) \
            if self.n_base else None  # contact forces that need the least torque relative to the limits
        self.defaults = {"vfi_eta": vfi_eta, "vfi_eta_d": vfi_eta_d, "vfi_eta_p": vfi_eta_p}
        self.limits = JointLimits() if limits == "all" else (JointLimits.none() if limits == "none" else limits)
        if not isinstance(self.limits, JointLimits):
            raise ShapeError(f"limits must be 'all', 'none' or a JointLimits, got {limits!r}")
        self.acceleration_limit, self.velocity_limit = acceleration_limit, velocity_limit
        self.lower, self.upper, self.bounds = lower, upper, bounds
        gains = (eta, 0.0) if self.order == 1 else (kp, kd)
        self.qp = JetQP(self.n, order=self.order, task_gains=gains, damping=damping, backend=backend,
                        fallback=fallback, relax=relax)
        self.level2 = None if self.alpha is None else JetQP(self.n, order=2, task_gains=(1.0, 1.0), damping=0.0,
                                                            backend=backend, fallback=fallback, relax=relax)
        self._eta, self._kp, self._kd = eta, kp, kd
        self.brake_gain = 10.0  # [1/s]: q̈ = −k q̇ is the braking command when the rows cannot all hold
        self._params: dict[tuple, tuple] = {}
        self._epoch = ROW_EPOCH[0]  # (the row parameters' epoch the cached ones were made at: items.ROW_EPOCH)
        self._layouts: dict[tuple, tuple[RowParameters, list[list[str]]]] = {}  # per layout: parameters, names
        self.last_monitors: list[Monitor] = []
        self.last_task_error = np.zeros(0)
        self.last_acceleration: np.ndarray | None = None
        self.last_equalities: list[Equality] = []
        self._rowmap: tuple[list, list] = ([], [])  # the enforced rows of the last step (last_row_jets, last_row_names)
        self._poses_of: dict[tuple, tuple[Any, bool]] = {}  # _needs_poses per (task, active equalities)
        self._poses_last: tuple = (None, None, None, False)
        self._index = {c.name: i for i, c in enumerate(self.constraints)}
        self.updated_kinematics = False  # whether this step updated ``kin`` (external items need it)
        self._has_external = any(not c.compiled for c in self.constraints) or any(not t.compiled for t in all_tasks) \
            or bool(self.equalities)
        # external items that read only kin.q, kin.v or Pinocchio's joint placements (coal, the compiled contact
        # items: ``needs_poses = False``) need no DQ poses; tasks and equalities are checked per step (_needs_poses)
        self._poses = any(getattr(c, "needs_poses", True) for c in self.constraints if not c.compiled)
        self._steady_step: SteadyStep | None = None  # the armed steady step (wbcvfi.engine.steady), or None
        self._steady_wait = 1  # general steps left before the next arming (the first step's: never armed)

    # ------------------------------------------------------------------------------ configuration
    def _register_task(self, t: Task) -> None:
        if t.compiled and id(t) not in self._task_rows:
            self._task_rows[id(t)] = t.register(self.program)
            self._task_slices[id(t)] = plan.as_slice(self._task_rows[id(t)])

    def set_task(self, task: Task) -> None:
        """Switch the task (a compiled task must have been given at construction, in ``tasks``)."""
        if task.compiled and id(task) not in self._task_rows:
            raise ShapeError("Controller.set_task: give every compiled task at construction (tasks=[...])")
        self.task = task
        self._has_external = self._has_external or not task.compiled

    @property
    def eta(self) -> float:
        return self._eta

    @eta.setter
    def eta(self, value: float) -> None:
        self._eta = float(value)
        if self.order == 1:
            self.qp.task_gains[0] = self._eta

    @property
    def damping(self) -> float:
        return math.sqrt(self.qp.lam2)

    @damping.setter
    def damping(self, value: float) -> None:
        if not value >= 0:
            raise ShapeError(f"damping must be >= 0, got {value}")
        self.qp.lam2 = float(value) ** 2

    def _row_parameters(self, c: Constraint, k: int) -> tuple:
        key = (c.name, k)
        if key not in self._params:
            self._params[key] = plan.row_parameters(c, k, self.order, self.defaults)
        return self._params[key]

    @property
    def last_monitors(self) -> list[Monitor]:
        """A :class:`Monitor` per constraint at the last step, built on first access, outside the control step
        (:mod:`wbcvfi.engine.deferred`; they report and do not change the command): the compiled constraints'
        from that step's row values, those of the external constraints not enforced at that step (coal pairs,
        CoM support, CDTS cones) evaluated at that step's state (q, v, t)."""
        mons = self._monitors
        for i, mon in enumerate(mons):
            if isinstance(mon, Pending):
                mons[i] = mon.resolve(self)
        return mons

    @last_monitors.setter
    def last_monitors(self, value: list[Monitor]) -> None:
        self._monitors = value

    def monitor_into(self, i: int, out: np.ndarray) -> tuple[bool, Any]:
        """Constraint i's monitor at the last step written as its rows (value, distance, violation) into ``out``
        (3, k), the values ``last_monitors[i]`` holds, without building it (for a log that keeps only those rows):
        (True, its ``exact`` flags) where it is not built yet and its kind offers it
        (:meth:`Pending.into <wbcvfi.engine.deferred.Pending.into>`); else (False, None), nothing written: read
        :attr:`last_monitors`."""
        mon = self._monitors[i]
        return mon.into(self, out) if isinstance(mon, Pending) else (False, None)

    # ------------------------------------------------------------------------------ one step
    def _evaluate(self, q: np.ndarray, v: np.ndarray | None, t: float) -> tuple:
        vv = v if self.order == 2 else None
        program, kin = self.program, self.kin
        # (q, v checked by _assemble: the program's unchecked entry; its check of qᵀq + vᵀv when _finite_in_program)
        jets = program._jets(q, vv, t, self._finite_in_program) if program.k else self._no_jets
        if jets is None:  # (q or v not finite: raised here, nothing written; else only qᵀq + vᵀv overflowed)
            self._finite(q, vv)
            jets = program._jets(q, vv, t, False)
        task = self.task
        if task is None:
            raise ShapeError("Controller: no task")
        qc = q.copy()  # (the step's own copy of q: the monitors' and the kinematics' placements', none writes it)
        if self._has_external:
            last = self._poses_last  # (the last step's task, active equalities and a copy of them: its answer)
            ae = self.active_equalities
            poses = self._poses or ((ae or not task.compiled)  # (else: no equality, a compiled task: no poses)
                                    and (last[3] if last[0] is task and last[1] is ae and last[2] == ae
                                         else self._needs_poses(task)))
            if poses:
                kin.update(q, vv)
            else:  # (q, v checked above: the items read only them, no pass; Pinocchio's placements when read)
                kin.set_state(q, vv, qc)
            self.updated_kinematics = poses
        else:
            self.updated_kinematics = False
        views = self._views  # (views of the program's jets array, the same at every step: made once per array)
        if views[0] is not jets:
            views = self._views = (jets, jets[:, 0], {})
        if task.compiled:
            hit = views[2].get(id(task))
            if hit is None or hit[0] is not task:
                rows = self._task_slices[id(task)]
                tj = jets[rows]
                hit = (task if isinstance(rows, slice) else None, tj, tj[:, 0])
                if hit[0] is not None:
                    views[2][id(task)] = hit
            _, tj, e = hit
            target = task.target
        elif hasattr(task, "jets"):  # (the contact tasks: jets straight from their compiled kernels, no TaskTerms)
            tj = task.jets(kin, t, vv)
            e, target = tj[:, 0], self._zeros.get(tj.shape[0])
            if target is None:
                target = self._zeros[tj.shape[0]] = np.zeros(tj.shape[0])
        else:
            terms = task.evaluate(kin, t, self.order == 2)
            tj = task_jets(terms, vv)
            e, target = tj[:, 0], np.zeros(terms.e.shape[0])
        self.last_task_error = e - target
        enforced = self.enforced
        lay = self._layout
        if enforced is not self._enforced_as[0] or enforced != self._enforced_as[1]:  # (a new or changed set)
            lay = self._plan_layout(enforced)
        # the compiled rows' values and q (v): the monitors are built when read from these copies (deferred.py)
        self.compiled_values = (views[1].copy(), qc)
        vc = None
        monitors = self._monitor_slots.copy()
        row_jets, dyn, masks = [], [], []
        n_rows = 0
        for seg, it, view, d in (lay.bound if lay.src is jets else lay.bind(jets, program.closest_rows)):
            if seg == _BLOCK:  # whole compiled constraints in one slice of the program's jets
                row_jets.append(view)
                n_rows += it.k
                continue
            c = it.c
            if seg == _EXT_OFF:  # monitored only: evaluated when last_monitors is read (it reports, it does not control)
                if vc is None and vv is not None:
                    vc = vv.copy()
                monitors[it.index] = ExternalMonitor(c, qc, vc, t)
                continue
            if seg == _ONE:
                cj, rnames, o = plan.one_rows(it, view, d, jets)
                k = cj.shape[0]
            elif it.rows_step is not None:  # (coal: the jets, a copy of d, the names, the off rows and the
                cj, dc, rnames, o, state = it.rows_step(kin, t, vv)  # monitor's state in one call)
                k = cj.shape[0]
                self.rows_values[it.index] = (dc, qc, state)  # (its slot: a RowsMonitor, deferred.py)
                if k == 0:
                    continue
            else:
                if hasattr(c, "jets"):  # (compiled rows of their own: the jets straight from them, no DistanceTerms)
                    cj = c.jets(kin, t, vv)
                else:
                    cj = terms_to_jets(c.evaluate(kin, t, self.order == 2), vv, c.use_residual)
                k, dv = cj.shape[0], cj[:, 0]
                if c.monitor_from_rows:  # built when read, from this step's row values (deferred.py)
                    self.rows_values[it.index] = (dv.copy(), qc, c.monitor_state())  # (its slot: a RowsMonitor)
                    if k == 0:
                        continue
                    rnames = c.qp_names(k, None)
                else:
                    mon = monitors[it.index] = c.monitor(dv, q)
                    if k == 0:
                        continue
                    rnames = c.qp_names(k, mon)
                o = c.off_rows(dv)
            row_jets.append(cj)
            dyn.append((it, k, rnames))
            if o is not None:
                masks.append((n_rows, o))
            n_rows += k
        self._monitors = monitors  # (last_monitors, set without its property)
        offmask = self._rows_done(lay, dyn, row_jets, masks, n_rows)  # (before lay.rows: it may make them)
        return tj, target, row_jets, lay.rows, offmask

    def _rows_done(self, lay: plan.Layout, dyn: list, row_jets: list, masks: list, n_rows: int) -> np.ndarray | None:
        """The end of a step's rows: the layout made for them if they differ from the last step's, the report of
        the enforced rows (``_rowmap``) and the rows the QP switches off (None: none)."""
        if self._epoch != ROW_EPOCH[0]:  # (a constraint's d_safe, side, gains or safety set since: every layout's
            self._epoch = ROW_EPOCH[0]  # row parameters made again, from the values now)
            self._params.clear()
            self._layouts.clear()
            for other in self._segments.values():
                other.dyn = None
            lay.dyn = None
        if dyn != lay.dyn:  # (compared part by part: the same item, row count and names list as the last step's)
            lay.update(dyn, self._layouts, self._parameters)
        self._rowmap = (lay.meta, row_jets)
        if not masks:
            return None
        offmask = np.zeros(n_rows, bool)
        for a, o in masks:
            offmask[a:a + o.shape[0]] = o
        return offmask

    def _plan_layout(self, enforced: Any) -> plan.Layout:
        """The :class:`~wbcvfi.engine.plan.Layout` of the enforced set (made once per set of flags), remembered
        with a copy of the set: a step with the same set object, unchanged, reuses it."""
        on = tuple([nm in enforced for nm in self._index])
        lay = self._segments.get(on)
        if lay is None:
            lay = self._segments[on] = plan.Layout(plan.segments(self._plan, on))
        self._layout = lay
        try:
            self._enforced_as = (enforced, frozenset(enforced))
        except TypeError:  # (unhashable names: planned again at every step)
            self._enforced_as = (None, None)
        return lay

    def _needs_poses(self, task: Any) -> bool:
        """Whether this step's task (if numpy) or active equalities read the numpy Kinematics' DQ poses
        (``needs_poses``, default True; the external constraints': ``_poses``), remembered per (task, equalities)."""
        ae = self.active_equalities
        key = (id(task), *ae)
        hit = self._poses_of.get(key)
        if hit is None or hit[0] is not task:
            eqs = self.equalities
            if len(self._poses_of) >= 64:
                self._poses_of.clear()
            hit = self._poses_of[key] = (task, (not task.compiled and getattr(task, "needs_poses", True))
                                         or any(getattr(eqs[i], "needs_poses", True) for i in ae))
        self._poses_last = (task, ae, ae.copy(), hit[1]) if type(ae) is list else (None, None, None, False)
        return hit[1]

    def _parameters(self, layout: list[tuple[Constraint, int]], names: list[list[str]]) -> RowParameters:
        """The row parameters of one layout of enforced rows (built once per layout, then reused)."""
        if not layout:
            return RowParameters(np.zeros(0), np.zeros(0), np.zeros((3, 0)), np.zeros(0), np.zeros(0, bool), names=[])
        params = [self._row_parameters(c, k) for c, k in layout]
        return RowParameters(*(np.concatenate([p[i] for p in params], axis=1 if i == 2 else 0) for i in range(5)),
                             names=[nm for part in names for nm in part])

    def _user_box(self, q: np.ndarray, v: np.ndarray | None, e: np.ndarray) -> tuple[Any, Any]:
        """The user's box bounds (lower, upper) (n,) at (q, v) with task error e (``bounds``, ``lower``,
        ``upper``; e.g. (3.4)); None where there are none (:func:`~wbcvfi.engine.limits.user_box`)."""
        return user_box(self.bounds, self.lower, self.upper, self.n, q, v, e)

    def box(self, q: np.ndarray, v: np.ndarray | None, e: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Box bounds (lower, upper) (n,) of the command at (q, v) with task error e: the user's bounds (e.g.
        (3.4)), the joint limits (:class:`JointLimits`) and the velocity/acceleration limit; None if unbounded
        (:func:`~wbcvfi.engine.limits.command_box`; the step forms the same box inside the QP's compiled call:
        ``JetQP.solve(limits=...)``)."""
        lim = self.velocity_limit if self.order == 1 else self.acceleration_limit
        return command_box(self.limits, self.model, self.order, q, v, *self._user_box(q, v, e), lim)

    def _assemble(self, q: np.ndarray, v: np.ndarray | None, t: float) -> tuple:
        """The step's QP data (v, the arguments of ``JetQP.solve_at`` in its order with ``solve`` True, M, n):
        the user's box, the joint-limit tables with q, v, the velocity/acceleration limit and, in torque mode, M and
        n for the effort rows (all formed in the QP's compiled call), the equalities and the off rows."""
        if not (self._finite_in_program and type(q) is np.ndarray and q.dtype is _F8 and q.shape == self._q_shape
                and q.flags.carray and (self.order == 1 or (type(v) is np.ndarray and v.dtype is _F8
                                                            and v.shape == self._v_shape and v.flags.carray))):
            q, v = self._checked(q, v)  # (else as _checked returns them: finite tested in the program's call)
        tj, target, row_jets, rp, offmask = self._evaluate(q, v, t)
        jets = (tj, *row_jets) if row_jets else tj  # (the blocks: JetQP reads them where they lie, no copy)
        lo = hi = None
        if self.bounds is not None or self.lower is not None or self.upper is not None:
            lo, hi = self._user_box(q, v, self.last_task_error)
        ae = self.active_equalities
        if ae:
            eq = self.equalities
            E, f, self.last_equalities = stack_equalities(self.kin, [eq[i] for i in ae])
        else:
            E = f = None
            self.last_equalities = []
        M = nle = None
        if self.dynamics is not None:  # torque
            M, nle = self.dynamics.mass_and_bias(q, v)
            if self.n_base:  # the equalities are the contacts: τ = P (M q̈ + n), λ = F (M q̈ + n)
                P, self._contact_map = unactuated_base_map(np.zeros((0, self.n)) if E is None else E, self.n_base,
                                                           self.contact_weights)
                self._contact_mn = (M, nle)
                M, nle = P.dot(M), P.dot(nle)
        return v, self._qp_call(jets, tj.shape[0], target, rp, lo, hi, E, f, offmask, q, v, M, nle), M, nle

    def _qp_call(self, jets: Any, m: int, target: np.ndarray, rp: RowParameters, lo: Any, hi: Any, E: Any, f: Any,
                 offmask: Any, q: np.ndarray, v: np.ndarray | None, M: Any, nle: Any) -> tuple:
        """The arguments of ``JetQP.solve_at`` (``solve`` True) of a step: its rows, box, equalities and off rows,
        the joint-limit tables with q, v, the velocity/acceleration limit and, with effort limits, M and n."""
        limits = self.limits
        tables = limits.tables(self.model)  # (built once per model: JointLimits' own cache)
        if self.order == 1:
            return (jets, m, target, rp, lo, hi, None, None, None, E, f, offmask, True, tables, q, None,
                    self.velocity_limit, None, None)
        if M is not None and limits.effort:
            return (jets, m, target, rp, lo, hi, None, None, None, E, f, offmask, True, tables, q, v,
                    self.acceleration_limit, M, nle)
        return (jets, m, target, rp, lo, hi, None, None, None, E, f, offmask, True, tables, q, v,
                self.acceleration_limit, None, None)

    def build(self, q: np.ndarray, v: np.ndarray | None = None, t: float = 0.0) -> QPProblem:
        """Assemble the QP of the state (q, v) at time t [s] and return it (rows named) without solving."""
        call = self._assemble(q, v, t)[1]
        self.qp.solve_at(*call[:12], False, *call[13:])
        return self.qp.problem()

    def warm_up(self, q: np.ndarray, v: np.ndarray | None = None, t: float = 0.0) -> None:
        """Two steps at (q, v, t), discarded: loads the compiled kernels (the first call in a process costs
        ~0.1–0.5 s; loading one from numba's cache in a timed step took 40–70 ms) before a timed or real-time
        loop. The second step is the first one the QP can repeat (``JetQP.solve_at``'s repeated-step kernels:
        loaded then, not at the loop's second step). Call it at the loop's initial state (items that record a
        reference at their first call — held feet, relative poses — record that state); the QP's fallback and
        braking counters are left as they were."""
        counts = (self.qp.fallback_count, self.qp.braking_count)
        self.step(q, v, t)
        self.step(q, v, t)
        self.qp.warm_braking()  # (the braking path's kernels loaded too, not at the first braking step)
        self.qp.fallback_count, self.qp.braking_count = counts

    def step(self, q: np.ndarray, v: np.ndarray | None = None, t: float = 0.0) -> np.ndarray:
        """The command at (q, v, t): q̇ (velocity), q̈ (acceleration) or τ (torque).

        When the constraints cannot all hold, the task is given up for that step and the command minimises
        the safety rows' violations around braking (``qp.last_braking``; the rows in ``qp.last_relaxed``)."""
        st = self._steady_step
        if st is not None:  # (a step like the last: its calls behind one guard, wbcvfi.engine.steady)
            u = st.run(q, v, t)
            if u is not None:
                return u
            self._steady_step = None
            self._steady_wait = 8  # (general steps before the next arming: no arming at every step of a changing loop)
        u = self._command(*self._assemble(q, v, t))
        if self._steady_wait:
            self._steady_wait -= 1
        elif (st := SteadyStep.arm(self)) is not None:
            self._steady_step = st
        else:
            self._steady_wait = 8
        return u

    def _command(self, v: np.ndarray | None, call: tuple, M: Any, nle: Any) -> np.ndarray:
        """The command of a step from its QP's arguments ``call`` (:meth:`_qp_call`), v and, in torque mode, M and
        n: the QP solved (braking if its rows cannot all hold), then the second level and τ = M q̈ + n."""
        qp = self.qp
        if self.order == 2:  # q̈ = −k q̇ (formed only if the step brakes)
            qp.brake_at(self.brake_gain, v)
        else:
            qp.brake = None
        u = qp.solve_at(*call)
        if self.level2 is not None:  # (u finite: JetQP.solve_at returns no NaN/inf, it raises NonFiniteError)
            u = self._level2(call, v, u)
        if self.dynamics is None:
            self.last_acceleration = u if self.order == 2 else None
            return u
        tau = M.dot(u)
        tau += nle  # (= nle + M u, bit for bit: IEEE addition commutes; no second array)
        if self.n_base:
            M0, n0 = self._contact_mn
            self.last_contact_forces = self._contact_map.dot(M0.dot(u) + n0)
            tau[: self.n_base] = 0.0  # exactly zero (P's base rows vanish up to rounding)
        if not math.isfinite(tau.dot(tau)):
            raise NonFiniteError("Controller: non-finite torque (check the dynamics model)")
        self.last_acceleration = u
        return tau

    def _level2(self, call: tuple, v: np.ndarray, u1: np.ndarray) -> np.ndarray:
        """The second level (3.6): min ||q̈ + α q̇||² subject to J q̈ = J u₁ (the task's level-1 acceleration
        kept) and every level-1 row, bound and equality (``call``: level 1's ``solve_at`` arguments, as
        :meth:`_assemble` gives them)."""
        n = self.n
        jets, m, _, rp, lo, hi, _, _, c_names, E, f, off, _, limits, q, vv, a_max, M, nle = call
        jets = np.concatenate(jets) if type(jets) is tuple else jets
        J = jets[:m, 3:]
        jets2 = np.vstack([np.hstack([np.zeros((n, 2)), (self.alpha * v)[:, None], np.eye(n)]), jets[m:]])
        E = J if E is None else np.vstack([E, J])
        f = J @ u1 if f is None else np.concatenate([f, J @ u1])
        return self.level2.solve_at(jets2, n, np.zeros(n), rp, lo, hi, None, None, c_names, E, f, off, True, limits,
                                    q, vv, a_max, M, nle)

    def _checked(self, q: Any, v: Any) -> tuple[np.ndarray, np.ndarray | None]:
        """(q, v) as float arrays of the model's shapes, finite (else a ShapeError naming the wrong one, q first); v
        None at velocity level (ignored). Finite: tested here, or in the row program's call (``checked_jets``).
        A strided, misaligned or read-only array is copied: the compiled kernels are specialised for C-contiguous
        writeable float64 arrays, and another layout would compile a specialisation of its own inside the step
        (~40 s on the SOVFI arm)."""
        n = self.n
        if not (type(q) is np.ndarray and q.dtype is _F8 and q.shape == self._q_shape and q.flags.carray):
            q = c_array(q)
            if q.shape != self._q_shape:
                raise ShapeError(f"q must have shape ({self.model.nq},), got {q.shape}")
        later = self._finite_in_program
        if not later:
            self._finite(q, None)
        if self.order == 2:
            if v is None:
                self._finite(q, None)
                raise ShapeError(f"{self.mode} control needs the joint velocities v")
            if not (type(v) is np.ndarray and v.dtype is _F8 and v.flags.carray):
                v = c_array(v)
            if v.shape != (n,):
                self._finite(q, None)
                raise ShapeError(f"v must be a finite array of shape ({n},), got shape {v.shape}")
            if not (later or math.isfinite(v.dot(v))):
                raise ShapeError(f"v must be a finite array of shape ({n},), got shape {v.shape}")
        return q, v

    def _finite(self, q: np.ndarray, v: np.ndarray | None) -> None:
        """ShapeError if q (then v, if given) is not finite (NaN, inf, or |q| ≳ 1e154: qᵀq overflows)."""
        if not math.isfinite(q.dot(q)):
            raise ShapeError("q contains NaN or inf")
        if v is not None and not math.isfinite(v.dot(v)):
            raise ShapeError(f"v must be a finite array of shape ({self.n},), got shape {v.shape}")
