"""MuJoCo as the independent simulator of a catalogue robot, in Pinocchio's coordinates.

:class:`MujocoSim` builds the MJCF of :mod:`wbcvfi.sim.mjcf` (fixed base, or the differential
drive on real wheels), and reads/writes states in the Pinocchio model's coordinates: q (nq), v (nv),
the generalized forces tau (nv) and MuJoCo's own accelerations ``qacc``. :func:`simulate` runs a
torque law ``torques(t, q, v)`` with zero-order hold over each step and logs everything.
"""

from __future__ import annotations

import contextlib
from typing import Callable, Iterator

import numpy as np
import pinocchio as pin

from wbcvfi.sim.mjcf import WheelSpec, apply_base_wrench, diffdrive_mjcf, diffdrive_state, joint_maps, mjcf_from_pinocchio

__all__ = ["MujocoSim", "simulate", "SimLog", "pinocchio_accelerations"]

TorqueLaw = Callable[[float, np.ndarray, np.ndarray], np.ndarray]


class MujocoSim:
    """A MuJoCo model of ``robot`` (a :class:`wbcvfi.robots.Robot`) with Pinocchio-coordinate I/O.

    Robots with a rolling constraint get :func:`diffdrive_mjcf` (free chassis on wheels, ``wheels``
    spec, default :meth:`WheelSpec.from_mobile`); others :func:`mjcf_from_pinocchio`.
    ``timestep`` [s] and ``integrator`` go to the MJCF ``option``.
    """

    def __init__(self, robot, *, timestep: float, integrator: str = "RK4", wheels: WheelSpec | None = None) -> None:
        import mujoco

        self._mj = mujoco
        self.model = robot.model
        self.wheeled = robot.constraint is not None
        if self.wheeled:
            self.wheels = wheels or WheelSpec.from_mobile()
            self.xml = diffdrive_mjcf(self.model, self.wheels, timestep=timestep, integrator=integrator)
            self._arm = list(self.model.names)[4:]
        else:
            self.wheels = None
            self.xml = mjcf_from_pinocchio(self.model, timestep=timestep, integrator=integrator)
            self._arm = list(self.model.names)[1:]
        self.mj_model = mujoco.MjModel.from_xml_string(self.xml)
        self.mj_data = mujoco.MjData(self.mj_model)
        self.qadr, self.dadr = joint_maps(self.mj_model, self.model, self._arm)
        self._yaw = 0.0

    @property
    def dt(self) -> float:
        """Simulator time step [s]."""
        return float(self.mj_model.opt.timestep)

    def reset(self, q: np.ndarray, v: np.ndarray) -> None:
        """Set the state from Pinocchio coordinates (the chassis resting on its wheels: z = 0, flat)."""
        d = self.mj_data
        d.qpos[:], d.qvel[:], d.qacc_warmstart[:] = 0.0, 0.0, 0.0
        if self.wheeled:
            d.qpos[0:2] = q[0:2]
            d.qpos[3:7] = [np.cos(q[2] / 2), 0.0, 0.0, np.sin(q[2] / 2)]
            d.qvel[0:2], d.qvel[5] = v[0:2], v[2]
            d.qpos[self.qadr], d.qvel[self.dadr] = q[3:], v[3:]
            self._yaw = float(q[2])
        else:
            d.qpos[self.qadr], d.qvel[self.dadr] = q, v
        self._mj.mj_forward(self.mj_model, d)

    def read(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, v, qacc) in Pinocchio coordinates; the yaw angle is unwrapped against the last read."""
        d = self.mj_data
        if not self.wheeled:
            return d.qpos[self.qadr].copy(), d.qvel[self.dadr].copy(), d.qacc[self.dadr].copy()
        q, v, a = diffdrive_state(d, self.qadr, self.dadr)
        q[2] = self._yaw + np.angle(np.exp(1j * (q[2] - self._yaw)))
        self._yaw = float(q[2])
        return q, v, a

    def apply(self, tau: np.ndarray) -> None:
        """Generalized forces tau (nv) [N m or N] as ``qfrc_applied`` (base wrench for the wheels)."""
        d = self.mj_data
        d.qfrc_applied[:] = 0.0
        if self.wheeled:
            d.qfrc_applied[self.dadr] = tau[3:]
            apply_base_wrench(self.mj_model, d, tau[:3])
        else:
            d.qfrc_applied[self.dadr] = tau

    def forward(self) -> None:
        """MuJoCo forward dynamics at the current state and applied forces (fills qacc)."""
        self._mj.mj_forward(self.mj_model, self.mj_data)

    def step(self) -> None:
        """One integrator step with the applied forces held."""
        self._mj.mj_step(self.mj_model, self.mj_data)

    def chassis_height_tilt(self) -> tuple[float, float]:
        """Height of the chassis origin [m] and angle between its z axis and the world's [rad]."""
        body = self._mj.mj_name2id(self.mj_model, self._mj.mjtObj.mjOBJ_BODY, "chassis")
        R = self.mj_data.xmat[body].reshape(3, 3)
        return float(self.mj_data.xpos[body][2]), float(np.arccos(np.clip(R[2, 2], -1.0, 1.0)))

    def lateral_velocity(self) -> float:
        """Lateral velocity of the chassis origin, -sin(yaw) x_d + cos(yaw) y_d [m/s] (5.48)."""
        q, v, _ = diffdrive_state(self.mj_data, self.qadr, self.dadr)
        return float(-np.sin(q[2]) * v[0] + np.cos(q[2]) * v[1])


class SimLog(dict):
    """Logged arrays: t (T,), q (T, nq), v (T, nv), qacc (T, nv) MuJoCo's, tau (T, nv); for the wheels
    slip (T,) lateral velocity [m/s], z (T,) chassis height [m], tilt (T,) [rad]."""


def _check(sim: MujocoSim, t: float) -> None:
    d = sim.mj_data
    if any(w.number for w in d.warning):
        raise FloatingPointError(f"MuJoCo reported an unstable simulation (warnings {[w.number for w in d.warning]}) "
                                 f"by t = {t:.4f} s; reduce the time step or the excitation")


@contextlib.contextmanager
def _control(sim: MujocoSim, holder: dict) -> Iterator[None]:
    """Install ``holder["law"]`` as MuJoCo's control callback (``mjcb_control``), called inside every
    ``mj_forward``, i.e. at every RK4 stage: tau = law(time - holder["t0"], q, v), kept in holder["tau"].
    MuJoCo's callback is process-global: one simulation at a time per process (not thread-safe)."""
    def callback(m, d) -> None:  # noqa: ARG001 - MuJoCo's signature
        q, v, _ = sim.read()
        holder["tau"] = holder["law"](float(d.time) - holder["t0"], q, v)
        sim.apply(holder["tau"])

    sim._mj.set_mjcb_control(callback)
    try:
        yield
    finally:
        sim._mj.set_mjcb_control(None)


def simulate(sim: MujocoSim, torques: TorqueLaw, duration: float, q0: np.ndarray, v0: np.ndarray, *,
             log_every: int = 1, settle: float = 0.0, settle_torques: TorqueLaw | None = None) -> SimLog:
    """Run the torque law ``torques(t, q, v)`` for ``duration`` s after ``settle`` s of
    ``settle_torques`` (not logged); t = 0 at the start of the logged part.

    The law is MuJoCo's control callback, evaluated at every RK4 stage, so the applied torque is a
    continuous function of time and state (a torque held over each step would, on the stiff 50-link
    chain, make the acceleration jump within every step; the accelerations sampled at the steps
    would then not be the derivative of the sampled velocities). Every ``log_every``-th step
    ``mj_forward`` gives, at the logged (q_k, v_k), the applied tau_k and MuJoCo's qacc_k (log
    period ``log_every * timestep``). Raises ``FloatingPointError`` if MuJoCo flags a bad
    qpos/qvel/qacc (it would otherwise silently reset the state).
    """
    sim.reset(q0, v0)
    holder: dict = {"law": settle_torques or torques, "t0": 0.0}
    steps = int(round(duration / sim.dt))
    T = (steps + log_every - 1) // log_every
    nq, nv = sim.model.nq, sim.model.nv
    log = SimLog(t=np.arange(T) * sim.dt * log_every, q=np.empty((T, nq)), v=np.empty((T, nv)),
                 qacc=np.empty((T, nv)), tau=np.empty((T, nv)), slip=np.zeros(T), z=np.zeros(T), tilt=np.zeros(T))
    with _control(sim, holder):
        for _ in range(int(round(settle / sim.dt))):
            sim.step()
        _check(sim, 0.0)
        holder["law"], holder["t0"] = torques, float(sim.mj_data.time)
        for k in range(steps):
            if k % log_every == 0:
                sim.forward()
                i = k // log_every
                log["q"][i], log["v"][i], log["qacc"][i] = sim.read()
                log["tau"][i] = holder["tau"]
                if sim.wheeled:
                    log["slip"][i] = sim.lateral_velocity()
                    log["z"][i], log["tilt"][i] = sim.chassis_height_tilt()
            sim.step()
            if k % 100 == 0:
                _check(sim, k * sim.dt)
    _check(sim, duration)
    bad = [k for k in ("q", "v", "qacc", "tau") if not np.all(np.isfinite(log[k]))]
    if bad:
        raise FloatingPointError(f"MuJoCo simulation: non-finite {', '.join(bad)} in the log")
    return log


def pinocchio_accelerations(robot, Q: np.ndarray, V: np.ndarray, U: np.ndarray) -> np.ndarray:
    """Pinocchio's forward dynamics at logged states: ABA, or for a rolling constraint the KKT
    ``pinocchio.forwardDynamics`` with A q_dd = -A_dot q_d (the "RTNE" row of Table 6.4)."""
    m, d = robot.model, robot.model.createData()
    out = np.empty_like(V)
    for k, (q, v, u) in enumerate(zip(Q, V, U)):
        if robot.constraint is None:
            out[k] = pin.aba(m, d, q, v, u)
        else:
            A, Ad = robot.constraint_matrix(q), robot.constraint_matrix_dot(q, v)
            out[k] = pin.forwardDynamics(m, d, q, v, u, A, Ad @ v)
    return out
