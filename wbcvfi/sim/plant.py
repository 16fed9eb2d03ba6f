"""Plants: what the commands of a controller act on.

- :class:`VelocityPlant`: velocity control, q_{k+1} = q_k (+) v_k dt (integrated on the configuration
  manifold with ``pinocchio.integrate``).
- :class:`TorquePlant`: torque control, the robot's forward dynamics by Pinocchio's ABA (or, for a
  robot with a velocity constraint A(q) v = 0, the constrained dynamics solved as a KKT system with
  Pinocchio's CRBA/RNEA), semi-implicit Euler: v_{k+1} = v_k + a_k dt, q_{k+1} = q_k (+) v_{k+1} dt.

The plant is the independent side of every controller check: a DQGP-based controller is run on
Pinocchio's dynamics, never on its own model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from wbcvfi.errors import NonFiniteError, ShapeError

__all__ = ["PlantState", "VelocityPlant", "TorquePlant", "constrained_forward_dynamics"]


@dataclass
class PlantState:
    """Time t [s], configuration q (nq,), velocity v (nv,) and the last acceleration a (nv,)."""

    t: float
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray = field(default_factory=lambda: np.zeros(0))


def _finite(x: np.ndarray) -> bool:
    """Whether every entry of the float vector x is finite: xᵀx finite implies it (a NaN or inf entry makes the sum
    NaN or inf), and only where that sum is not (a NaN, an inf, or finite entries whose squares overflow) are the
    entries tested one by one. (The dot product runs no ufunc: between control steps the plant's checks then touch
    little code that the next step needs back from the caches. Entries past ~1e154 make the dot product overflow:
    numpy then warns, as it does for the controller's own vᵀv test.)"""
    return math.isfinite(x.dot(x)) or bool(np.all(np.isfinite(x)))


def _check(name: str, x: np.ndarray, n: int) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.shape != (n,):
        raise ShapeError(f"{name} must have shape ({n},), got {x.shape}")
    if not _finite(x):
        raise NonFiniteError(f"{name} contains NaN or inf: {x}")
    return x


def constrained_forward_dynamics(
    model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, tau: np.ndarray, A: np.ndarray, A_dot: np.ndarray
) -> np.ndarray:
    """Accelerations of M a + n = tau + A^T lambda subject to A a = -A_dot v (Appendix B form).

    Solved as the KKT system [[M, A^T], [A, 0]] [a; -lambda] = [tau - n; -A_dot v] with M from CRBA and
    n from RNEA (Pinocchio: this is the plant side, independent of the DQ dynamics).
    """
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    n = pin.rnea(model, data, q, v, np.zeros(model.nv))
    if A.shape[0] == 0:
        return np.linalg.solve(M, tau - n)
    m = A.shape[0]
    K = np.zeros((model.nv + m, model.nv + m))
    K[: model.nv, : model.nv] = M
    K[: model.nv, model.nv :] = A.T
    K[model.nv :, : model.nv] = A
    rhs = np.concatenate([tau - n, -A_dot @ v])
    return np.linalg.solve(K, rhs)[: model.nv]


class _Plant:
    def __init__(self, robot, q0: np.ndarray, v0: np.ndarray | None = None, *, dt: float) -> None:
        if not dt > 0:
            raise ShapeError(f"dt must be positive, got {dt}")
        self.robot = robot
        self.model: pin.Model = robot.model
        self.data = self.model.createData()
        self.dt = float(dt)
        q0 = _check("q0", q0, self.model.nq)
        v0 = np.zeros(self.model.nv) if v0 is None else _check("v0", v0, self.model.nv)
        self.state = PlantState(0.0, q0.copy(), v0.copy(), np.zeros(self.model.nv))

    def _integrate(self, v: np.ndarray) -> None:
        s = self.state
        s.q = pin.integrate(self.model, s.q, v * self.dt)
        s.t += self.dt


class VelocityPlant(_Plant):
    """Kinematic plant: the command is the joint velocity v (nv,)."""

    def step(self, v_cmd: np.ndarray) -> PlantState:
        v = _check("velocity command", v_cmd, self.model.nv)
        s = self.state
        s.a = (v - s.v) / self.dt
        s.v = v.copy()
        self._integrate(v)
        return s


class TorquePlant(_Plant):
    """Dynamic plant: the command is the joint torque tau (nv,) [N m or N]; Pinocchio's dynamics.

    ``last_projection`` is the size of the last velocity correction onto A(q) v = 0 (0 without a
    constraint): the integrator's drift, O(dt), which the constrained dynamics keeps small.
    """

    last_projection = 0.0

    def acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Forward dynamics a(q, v, tau), with the robot's velocity constraint if it has one."""
        c = getattr(self.robot, "constraint", None)
        if c is None:
            return pin.aba(self.model, self.data, q, v, tau).copy()
        return constrained_forward_dynamics(self.model, self.data, q, v, tau, c.matrix(q), c.matrix_dot(q, v))

    def step(self, tau_cmd: np.ndarray) -> PlantState:
        tau = _check("torque command", tau_cmd, self.model.nv)
        s = self.state
        a = self.acceleration(s.q, s.v, tau)
        if not _finite(a):
            raise NonFiniteError(f"forward dynamics returned a non-finite acceleration at t = {s.t:.4f} s")
        s.a = a
        s.v = s.v + a * self.dt
        self._integrate(s.v)
        c = getattr(self.robot, "constraint", None)
        if c is not None:  # remove the O(dt) drift off A(q) v = 0 at the new q (least-squares projection)
            A = c.matrix(s.q)
            if A.shape[0]:
                dv = A.T @ np.linalg.solve(A @ A.T, A @ s.v)
                self.last_projection = float(np.abs(dv).max())
                s.v = s.v - dv
        return s
