"""The controller's steady step: a step like the last one, its calls behind one guard.

A :class:`~wbcvfi.engine.controller.Controller` step checks, part by part, that what its fast branches rely on is
unchanged: the inputs' types, the task and its target, the enforced set and its row layout, each coal
constraint's settings and its steady path (:meth:`CoalConstraint.rows_step
<wbcvfi.engine.items.CoalConstraint.rows_step>`, :meth:`CoalStep.steady <wbcvfi.vfi.geometry_step.CoalStep.steady>`),
the shared forward pass's state (the q and v bytes). On the SOVFI arm that is ~300 lines of Python a step, and the
step's glue (its ~30 µs besides the compiled calls, coal and Pinocchio) is most of what the engine adds to them.

After a general step whose every part took those fast branches, :meth:`SteadyStep.arm` captures the objects they
read; at each next step :meth:`SteadyStep.run` checks once, before any work, that each is still the same object,
then makes the general step's calls in its order — the row program (:meth:`RowProgram._jets
<wbcvfi.vfi.compiled.RowProgram._jets>`), each coal constraint's :meth:`CoalStep.steady_at
<wbcvfi.vfi.geometry_step.CoalStep.steady_at>` at the program's pass, the dynamics, the QP
(:meth:`JetQP.solve_at <wbcvfi.engine.qp.JetQP.solve_at>`, with its own checks) — and sets the state the general
step sets (the monitors' values, the rows' report, the kinematics' state, the pairs' ``last_*``, the QP's
``last_*``), with the controller's own end of the rows and command (``_rows_done``, ``_qp_call``, ``_command``).
The command and every piece of state are the general step's, bit for bit (``tests/test_s19_steady_step.py``).

It covers the steps of a compiled task without equalities or second level (a user box included: the QP checks its
own plan), whose enforced items are compiled (whole blocks, or a closest robot point's row: ``plan.one_rows``) or
external items with a ``rows_step`` (a coal constraint off its steady path: its own checks), monitored-only
external items too; on the shipped experiments, the SOVFI arm and the cup on the table. Any other step, and any
step whose guard fails (the controller then waits 8 general steps before arming again), is the general step. A
constraint's row parameters set between steps (``items.ROW_EPOCH``) fail the guard too.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from wbcvfi.engine import plan
from wbcvfi.engine.deferred import ExternalMonitor
from wbcvfi.engine.items import ROW_EPOCH, CoalConstraint

__all__ = ["SteadyStep"]

_F8 = np.dtype(np.float64)
_BLOCK, _ONE, _EXT_OFF = plan.BLOCK, plan.ONE, plan.EXT_OFF


def _coal_entry(ctrl: Any, it: plan.Item, second: bool) -> tuple | None:
    """The captured objects of one enforced coal constraint on its steady path (None: not on it): the constraint,
    its pairs and step, the step's steady record, the settings' objects its rows_step compares, its bound
    settings."""
    c = it.c
    if type(c) is not CoalConstraint or it.rows_step is None:
        return None
    pairs = c.pairs
    step = pairs._step
    s = None if step is None else step._steady
    if (s is None or c._step_kin is not ctrl.kin or step._settings is not c._bound_settings or s[4] is not second
            or step._args is not s[0] or pairs.point_kinematics is not s[1] or ctrl.kin.model is not s[2]
            or step._cs is not ctrl.program._pass or not pairs.compiled):
        return None
    attrs = (c.d_safe, c.side, c.influence, c.use_residual, pairs.active_within, pairs.skipped_distance,
             pairs.second_order, pairs.contact_within)
    if attrs != c._mon_key:
        return None
    return (c, pairs, step, s, attrs, c._bound_settings, step._moving)


class SteadyStep:
    """The objects one steady controller step reads (see the module docstring); :meth:`run` is the step."""

    __slots__ = ("ctrl", "second", "task", "target", "enforced", "lay", "bound", "views", "jets", "tj", "e",
                 "values", "segs", "coal", "limits", "a_max", "dynamics", "offmask")

    @classmethod
    def arm(cls, ctrl: Any) -> SteadyStep | None:
        """A steady step of ``ctrl`` after its last step, or None if that step's parts cannot all repeat."""
        task = ctrl.task
        second = ctrl.order == 2
        if (task is None or not task.compiled or ctrl.level2 is not None or ctrl.n_base or ctrl.active_equalities
                or not ctrl._finite_in_program or ctrl._poses or ctrl.enforced is not ctrl._enforced_as[0]):
            return None
        views, lay = ctrl._views, ctrl._layout
        hit = views[2].get(id(task))
        if hit is None or hit[0] is not task or views[0] is None or lay.src is not views[0] or lay.dyn is None:
            return None
        segs, coal = [], []
        n_rows = 0
        rows_of = {id(it): k for it, k, _ in lay.dyn}  # (the last step's row count of each non-block part)
        for seg, it, view, d in lay.bound:
            if seg == _BLOCK or seg == _EXT_OFF:
                segs.append((seg, it, view, None, 0))
                n_rows += it.k if seg == _BLOCK else 0
                continue
            if seg == _ONE:  # (a compiled item's rows, or its closest point's: the general step's own code)
                if it.kind != plan.COMPILED:
                    return None
                segs.append((seg, it, view, d, -1))
                n_rows += rows_of.get(id(it), 0)
                continue
            entry = _coal_entry(ctrl, it, second)
            if entry is None:  # (not on the coal step's steady path: its rows_step, with its own checks)
                if it.rows_step is None:
                    return None
                segs.append((seg, it, None, None, -1))
                n_rows += rows_of.get(id(it), 0)
                continue
            segs.append((seg, it, None, entry, n_rows))
            coal.append(entry)
            n_rows += entry[2].n_rows
        # the rows the QP switches off, written where they lie: each coal step's off rows are a view of one array of
        # the step's rows (the blocks' stay False), given to the QP as it is (as its H, g: rewritten at each step)
        offmask = np.zeros(n_rows, bool)
        for seg in segs:
            if seg[4] >= 0 and seg[3] is not None:
                step = seg[3][2]
                step._off_steady = offmask[seg[4]:seg[4] + step.n_rows]
        self = cls()
        self.offmask = offmask
        self.ctrl, self.second, self.task, self.target = ctrl, second, task, task.target
        self.enforced, self.lay, self.bound, self.views = ctrl.enforced, lay, lay.bound, views
        self.jets, self.tj, self.e, self.values = views[0], hit[1], hit[2], views[1]
        self.segs, self.coal = segs, coal
        self.limits = ctrl.limits
        self.a_max = ctrl.acceleration_limit if second else ctrl.velocity_limit
        self.dynamics = ctrl.dynamics
        return self

    def _unchanged(self, ctrl: Any, t: float) -> bool:
        """Whether every captured object is still the one the general step would read (checked before any work)."""
        lay, enforced = self.lay, ctrl.enforced
        if (ctrl._epoch != ROW_EPOCH[0] or ctrl.task is not self.task or self.task.target is not self.target
                or enforced is not self.enforced or ctrl._enforced_as[0] is not enforced
                or enforced != ctrl._enforced_as[1] or ctrl._layout is not lay
                or lay.bound is not self.bound or lay.src is not self.jets or ctrl._views is not self.views
                or ctrl.active_equalities or ctrl.level2 is not None or ctrl.limits is not self.limits
                or ctrl.dynamics is not self.dynamics
                or (ctrl.acceleration_limit if self.second else ctrl.velocity_limit) is not self.a_max):
            return False
        kin = ctrl.kin
        for c, pairs, step, s, a, bound, moving in self.coal:
            if (c.d_safe is not a[0] or c.side is not a[1] or c.influence is not a[2] or c.use_residual is not a[3]
                    or pairs.active_within is not a[4] or pairs.skipped_distance is not a[5]
                    or pairs.second_order is not a[6] or pairs.contact_within is not a[7] or pairs._step is not step
                    or c._step_kin is not kin or c._bound_settings is not bound or step._settings is not bound
                    or step._steady is not s or step._args is not s[0] or pairs.point_kinematics is not s[1]
                    or not pairs.compiled or (moving and not (s[3] and t == t))):
                return False
        return True

    def run(self, q: Any, v: Any, t: float) -> np.ndarray | None:
        """The command at (q, v, t), as :meth:`Controller.step <wbcvfi.engine.controller.Controller.step>` gives it,
        or None (nothing done) where this step is not like the last: take the general step."""
        ctrl, second = self.ctrl, self.second
        if not (type(q) is np.ndarray and q.dtype is _F8 and q.shape == ctrl._q_shape and q.flags.carray
                and (not second or (type(v) is np.ndarray and v.dtype is _F8 and v.shape == ctrl._v_shape
                                    and v.flags.carray))):
            return None
        if not self._unchanged(ctrl, t):
            return None
        vv = v if second else None
        program, kin = ctrl.program, ctrl.kin
        jets = program._jets(q, vv, t, True)  # (q, v finite: tested in its call; else None, nothing written)
        if jets is not self.jets:
            return None
        qc = q.copy()  # (the step's own copy of q, as the general step's)
        if ctrl._has_external:
            kin.set_state(q, vv, qc)
        ctrl.updated_kinematics = False
        target = self.target
        ctrl.last_task_error = self.e - target
        ctrl.compiled_values = (self.values.copy(), qc)
        key = program._pass.key  # (the program's pass at (q, v): the coal steps' shared pass, not run again)
        vc = None
        monitors = ctrl._monitor_slots.copy()
        rows_values = ctrl.rows_values
        row_jets, dyn, masks = [], [], []
        n_rows = 0
        offmask = self.offmask
        direct = True  # (every coal step's off rows written into offmask: its own array's views)
        for seg, it, view, entry, at in self.segs:
            if seg == _BLOCK:
                row_jets.append(view)
                n_rows += it.k
                continue
            if seg == _EXT_OFF:  # (monitored only, evaluated when read)
                if vc is None and vv is not None:
                    vc = vv.copy()
                monitors[it.index] = ExternalMonitor(it.c, qc, vc, t)
                continue
            out = None  # (the coal step's own jets, on its steady path; else the off rows are a fresh array)
            if seg == _ONE:
                cj, rnames, o = plan.one_rows(it, view, entry, jets)  # (entry: the rows' values view)
                k = cj.shape[0]
            else:
                if entry is not None:  # (else an external item's rows_step: the general step's call)
                    c, _, step, s, _, _, _ = entry
                    out = step.steady_at(qc, vv, vv, t, s[3] and t == t, key)
                cj, dc, rnames, o, state = it.rows_step(kin, t, vv) if out is None else c.rows_of(out, step.off)
                k = cj.shape[0]
                rows_values[it.index] = (dc, qc, state)
                if k == 0:
                    continue
            row_jets.append(cj)
            dyn.append((it, k, rnames))
            if o is not None:
                masks.append((n_rows, o))
                direct = direct and out is not None and at == n_rows and o is step._off_steady and o.base is offmask
            n_rows += k
        ctrl._monitors = monitors
        lay = self.lay
        if direct and masks and n_rows == offmask.shape[0] and dyn == lay.dyn:  # (each at its offset: written)
            ctrl._rowmap = (lay.meta, row_jets)
        else:
            offmask = ctrl._rows_done(lay, dyn, row_jets, masks, n_rows)
        lo = hi = None
        if ctrl.bounds is not None or ctrl.lower is not None or ctrl.upper is not None:  # (e.g. (3.4))
            lo, hi = ctrl._user_box(q, v, ctrl.last_task_error)
        ctrl.last_equalities = []
        M = nle = None
        if self.dynamics is not None:
            M, nle = self.dynamics.mass_and_bias(q, v)
        tj = self.tj
        call = ctrl._qp_call((tj, *row_jets) if row_jets else tj, tj.shape[0], target, lay.rows, lo, hi, None, None,
                             offmask, q, v, M, nle)
        return ctrl._command(v, call, M, nle)

