"""Rigid held contacts as the plant's velocity constraint A(q) v = 0 (the plant side of a torque-controlled
multi-contact case, §6.2 at torque level).

:class:`~wbcvfi.sim.plant.TorquePlant` runs a robot with a ``constraint`` (``matrix(q)``, ``matrix_dot(q, v)``)
by the constrained forward dynamics M a + n = τ + Aᵀλ, A a = −Ȧ v (a KKT system on Pinocchio's CRBA/RNEA)
and removes the integrator's O(dt) drift off A v = 0 after each step. :class:`HeldContacts` is that
constraint for the contacts a controller holds: for every contact equality it evaluated at its last step
(:class:`~wbcvfi.engine.contacts.ContactSet`), the rows of the frame's LOCAL Jacobian (Pinocchio,
independent of the controller's DQ rows):

- a fixed frame (feet, a hand held, (4.58)-(4.60)): all six rows [v; ω] (the frame does not move);
- a sliding plane on ``axis`` (4.61): the rows v_axis and the two angular rows about the other axes
  (the frame stays on its plane, sliding and turning about the normal allowed; frictionless).

Ȧ v is Pinocchio's LOCAL Jacobian time variation times v (= the frame's LOCAL spatial acceleration at a = 0).
The contacts are bilateral: the plant does not check that a contact pushes rather than pulls.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

__all__ = ["HeldContacts"]

_AXIS = {"x": 0, "y": 1, "z": 2}


def _rows(eq: Any) -> np.ndarray:
    """Rows of the LOCAL [v; ω] Jacobian held by one contact equality."""
    if eq.kind == "fixed":
        return np.arange(6)
    i = _AXIS[eq.axis]
    return np.array([i] + [3 + j for j in range(3) if j != i])


class HeldContacts:
    """Velocity constraint of the contacts in ``contacts.active`` (see the module docstring)."""

    def __init__(self, model: pin.Model, contacts: Any) -> None:
        self.model, self.data, self.contacts = model, model.createData(), contacts
        self._fid: dict[str, int] = {}

    def _frames(self) -> list[tuple[int, np.ndarray]]:
        out = []
        for eq in self.contacts.active:
            if eq.frame not in self._fid:
                self._fid[eq.frame] = self.model.getFrameId(eq.frame)
            out.append((self._fid[eq.frame], _rows(eq)))
        return out

    def matrix(self, q: np.ndarray) -> np.ndarray:
        """A(q) (m, nv): the held rows of the contacts' LOCAL frame Jacobians."""
        frames = self._frames()
        if not frames:
            return np.zeros((0, self.model.nv))
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return np.vstack([pin.getFrameJacobian(self.model, self.data, f, pin.LOCAL)[r] for f, r in frames])

    def matrix_dot(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Ȧ(q, v) (m, nv): the held rows of the LOCAL frame Jacobians' time variation."""
        frames = self._frames()
        if not frames:
            return np.zeros((0, self.model.nv))
        pin.computeJointJacobiansTimeVariation(self.model, self.data, q, v)
        pin.updateFramePlacements(self.model, self.data)
        return np.vstack([pin.getFrameJacobianTimeVariation(self.model, self.data, f, pin.LOCAL)[r] for f, r in frames])
