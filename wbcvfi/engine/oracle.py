"""The numpy oracle of a :class:`~wbcvfi.engine.Controller`: the same controller on the numpy library path.

Every compiled item is re-evaluated by its independent numpy implementation on a separate
:class:`~wbcvfi.kinematics.Kinematics` (:func:`~wbcvfi.vfi.distance_terms`, :func:`~wbcvfi.vfi.angle.tilt_cone`,
:func:`~wbcvfi.vfi.joint_limits.joint_limit_cones`, :func:`~wbcvfi.control.tasks.position_task`), turned into rows
by :func:`~wbcvfi.vfi.rows.first_order_rows` / :func:`~wbcvfi.vfi.rows.second_order_rows` and solved by the
ProxQP controllers of :mod:`wbcvfi.control.controllers` ((3.1), (3.3), (3.7) written apart from the engine's
compiled assembly). External items, box bounds and equalities are the same library calls on both paths.
Used by the tests (closed loops against the engine) and by ``wbcvfi bench runner`` (timed beside it).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from wbcvfi.control.controllers import AccelerationController, VelocityController
from wbcvfi.control.tasks import distance_task, position_task
from wbcvfi.engine.contacts import unactuated_base_map
from wbcvfi.engine.contacts_compiled import numpy_path
from wbcvfi.engine.controller import Controller
from wbcvfi.engine.items import DistanceConstraint, DistanceTask, JointLimitCones, PositionTask, TiltCone
from wbcvfi.kinematics import Kinematics
from wbcvfi.vfi import DistanceTerms, VFIRows, distance_terms
from wbcvfi.vfi.angle import tilt_cone
from wbcvfi.vfi.joint_limits import joint_limit_cones
from wbcvfi.vfi.rows import first_order_rows, second_order_rows

__all__ = ["NumpyOracle"]


class NumpyOracle:
    """``NumpyOracle(ctrl).step(q, v, t)``: the command of ``ctrl``'s current task, enforced constraints,
    equalities and bounds, computed on the numpy path with ProxQP (``backend``)."""

    def __init__(self, ctrl: Controller, *, backend: str = "proxqp") -> None:
        self.ctrl = ctrl
        self.kin = Kinematics(ctrl.model)
        n, lam = ctrl.n, ctrl.damping
        if ctrl.order == 1:
            self.inner: Any = VelocityController(n, eta=ctrl.eta, damping=lam, backend=backend)
        else:
            self.inner = AccelerationController(n, kp=ctrl._kp, kd=ctrl._kd, damping=lam, backend=backend)

    def _task(self, t: float, so: bool) -> Any:
        task, kin = self.ctrl.task, self.kin
        if isinstance(task, PositionTask):
            return position_task(kin, kin.site(task.frame, task.offset), task.target, second_order=so)
        if isinstance(task, DistanceTask):
            return distance_task(distance_terms(kin, [task.pair], t=t, second_order=so), float(task.target[0]))
        return task.evaluate(kin, t, so)

    def _terms(self, c: Any, t: float, so: bool) -> DistanceTerms:
        kin = self.kin
        if isinstance(c, DistanceConstraint):
            terms = distance_terms(kin, c.pairs, t=t, second_order=so)
            i = int(np.argmin(terms.d))  # the closest robot point (§4.3)
            return terms.select([i])
        if isinstance(c, TiltCone):
            return tilt_cone(kin, c.frame, phi_safe=c.phi_safe, axis=c.axis, reference=c.reference, second_order=so,
                             name=c.name)
        if isinstance(c, JointLimitCones):
            return joint_limit_cones(kin, cones=c.cones, second_order=so)
        pairs = getattr(c, "pairs", None)
        if pairs is None or not hasattr(pairs, "point_kinematics"):
            return c.evaluate(kin, t, so)
        # coal rows: the numpy modules (features, contact rows) and the numpy Kinematics for the witness points
        hook, compiled = pairs.point_kinematics, pairs.compiled
        pairs.point_kinematics, pairs.compiled = None, False
        try:
            return c.evaluate(kin, t, so)
        finally:
            pairs.point_kinematics, pairs.compiled = hook, compiled

    def _rows(self, c: Any, terms: DistanceTerms, v: np.ndarray | None) -> VFIRows:
        d = self.ctrl.defaults
        common = dict(d_safe=c.safe(), side=c.side, use_residual=c.use_residual, safety=c.safety)
        if v is None:
            rows = first_order_rows(terms, eta=c.eta if c.eta is not None else d["vfi_eta"], **common)
        else:
            rows = second_order_rows(terms, v, eta_d=c.eta_d if c.eta_d is not None else d["vfi_eta_d"],
                                     eta_p=c.eta_p if c.eta_p is not None else d["vfi_eta_p"], **common)
        off = c.margin(terms.d) > c.influence if c.influence is not None else np.zeros(terms.k, bool)
        unused = c.unused()
        if unused is not None:
            off = off | unused
        rows.b = np.where(off, np.inf, rows.b)
        return rows

    def step(self, q: np.ndarray, v: np.ndarray | None = None, t: float = 0.0) -> np.ndarray:
        """The command (q̇, q̈ or τ as the controller's mode) on the numpy path (the contact items too:
        :func:`~wbcvfi.engine.contacts_compiled.numpy_path`)."""
        with numpy_path():
            return self._step(q, v, t)

    def _step(self, q: np.ndarray, v: np.ndarray | None, t: float) -> np.ndarray:
        ctrl = self.ctrl
        so = ctrl.order == 2
        self.kin.update(q, v if so else None)
        self.inner.damping = ctrl.damping
        if ctrl.order == 1:
            self.inner.eta = ctrl.eta
        task = self._task(t, so)
        rows = [self._rows(c, self._terms(c, t, so), v if so else None) for c in ctrl.constraints
                if c.name in ctrl.enforced]
        rows = [r for r in rows if r.k]
        lo, hi = ctrl.box(q, v, task.e)
        eqs = [ctrl.equalities[i](self.kin) for i in ctrl.active_equalities]
        if not so:
            return self.inner.step(task, rows=rows, equalities=eqs, lower=lo, upper=hi)
        M, nle = ctrl.dynamics.mass_and_bias(q, v) if ctrl.mode == "torque" else (None, None)
        if M is not None and ctrl.n_base:  # an unactuated floating base held by the contacts: τ = P (M q̈ + n)
            E = np.vstack([np.atleast_2d(e.A) for e in eqs]) if eqs else np.zeros((0, ctrl.n))
            P, _ = unactuated_base_map(E, ctrl.n_base, ctrl.contact_weights)  # the engine's force split
            M, nle = P @ M, P @ nle
        if M is not None and ctrl.limits.effort:
            C, c, names = ctrl.limits.effort_rows(ctrl.model, M, nle)
            if C.shape[0]:
                rows.append(VFIRows(C, c, names, np.zeros(C.shape[0], bool), 2, ["outside"] * C.shape[0]))
        a = self.inner.step(task, v, rows=rows, equalities=eqs, lower=lo, upper=hi)
        self.last_acceleration = a
        if M is None:
            return a
        tau = nle + M @ a
        tau[: ctrl.n_base] = 0.0
        return tau
