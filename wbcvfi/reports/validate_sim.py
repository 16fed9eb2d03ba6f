"""Validation of DQGP accelerations against a simulator (thesis §6.3.2, Table 6.4, Fig. 6.24).

The simulator is Pinocchio: ``pinocchio.aba`` for the 50-DOF chain and the holonomic mobile UR5,
``pinocchio.forwardDynamics`` with the rolling constraint A q_dd = -A_dot q_d for the
differential-drive UR5. It integrates an open-loop torque trajectory with semi-implicit Euler
(step ``dt``); for the differential drive the velocity is projected back onto A(q) v = 0 after each
step, so every logged state is admissible.

From the same logged states (q_k, q_d,k) and torques, the DQGP gives the accelerations in one
batched call: (6.6) q_dd = M^-1 (tau - C q_d - g) without constraint, (6.7) with it. Per
generalized coordinate the CMC (coefficient of multiple correlation) between the DQGP waveform and
the simulator's is computed; per model its min / mean / s.d. / max as in Table 6.4, plus the
largest absolute acceleration difference. As in the thesis, where V-REP gave no accelerations,
``cmc_fd`` also compares with accelerations estimated from the simulated velocities by forward
differences (q_d,k+1 - q_d,k) / dt. With semi-implicit Euler that difference is the simulator's
acceleration itself, except where the velocity projection of the differential drive acts, so it
differs from ``cmc`` only there.

Torques: the applied torque trajectory is produced during the simulation by a computed-torque
tracking law of a sinusoidal reference q_ref(t) = q_0 + sum of two sinusoids per coordinate
(``amplitude`` rad or m): tau_k = RNEA(q_k, q_d,k, q_dd,ref + Kp e + Kd e_d), omega_n = 10 rad/s,
zeta = 0.7, and logged. Open-loop torques were tried first: the horizontal 50-link chain held at
q_0 is physically unstable (perturbations grow ~40x per 25 ms whatever the step), so a pure
feed-forward trajectory diverges within 0.2 s. The DQGP never sees the controller, only the
logged (q_k, q_d,k, tau_k).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from wbcvfi.dynamics import DQGP, ConstrainedDQGP
from wbcvfi.reports._common import Status, cmc, prepare_out, pyplot, single_threaded_blas, write_json
from wbcvfi.robots import load_robot

__all__ = ["run_validate_sim", "MODELS", "simulate", "TrackingTorques"]

MODELS = {
    "chain50": ("chain", {"n": 50}, "50-DOF serial manipulator"),
    "mobile_holonomic_ur5": ("mobile_holonomic_ur5", {}, "9-DOF holonomic mobile manipulator"),
    "mobile_diffdrive_ur5": ("mobile_diffdrive_ur5", {}, "8-DOF nonholonomic mobile manipulator (9 coordinates)"),
}


class TrackingTorques:
    """Computed-torque law around a sinusoidal reference (module docstring); call with (t, q, v)."""

    def __init__(self, robot, amplitude: float, seed: int, omega_n: float = 10.0, zeta: float = 0.7) -> None:
        self.model, self.data, self.q0 = robot.model, robot.model.createData(), robot.q0.copy()
        rng = np.random.default_rng(seed)
        nv = self.model.nv
        self.amp = amplitude * rng.uniform(0.5, 1.0, size=(2, nv))
        self.w = 2 * np.pi * rng.uniform(0.3, 1.0, size=(2, nv))  # rad/s
        self.phase = rng.uniform(0, 2 * np.pi, size=(2, nv))
        self.kp, self.kd = omega_n**2, 2 * zeta * omega_n

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        arg = self.w * t + self.phase
        qr = np.sum(self.amp * np.sin(arg), axis=0)
        vr = np.sum(self.amp * self.w * np.cos(arg), axis=0)
        ar = -np.sum(self.amp * self.w**2 * np.sin(arg), axis=0)
        e = pin.difference(self.model, q, pin.integrate(self.model, self.q0, qr))
        return pin.rnea(self.model, self.data, q, v, ar + self.kp * e + self.kd * (vr - v))


def simulate(robot, torques, times: np.ndarray, q0: np.ndarray, v0: np.ndarray) -> tuple[np.ndarray, ...]:
    """Semi-implicit Euler with Pinocchio forward dynamics.

    ``torques(t, q, v)`` gives the applied torque; returns q (T, nq), v (T, nv), the simulator's
    accelerations (T, nv) and the applied torques (T, nv).
    """
    m, d = robot.model, robot.model.createData()
    T, dt = len(times), float(times[1] - times[0])
    Q, V, A, U = np.empty((T, m.nq)), np.empty((T, m.nv)), np.empty((T, m.nv)), np.empty((T, m.nv))
    q, v = q0.copy(), v0.copy()
    constrained = robot.constraint is not None
    for k, t in enumerate(times):
        Q[k], V[k] = q, v
        U[k] = torques(t, q, v)
        if constrained:
            Ac, Ad = robot.constraint_matrix(q), robot.constraint_matrix_dot(q, v)
            a = pin.forwardDynamics(m, d, q, v, U[k], Ac, Ad @ v)  # A a = -A_dot v
        else:
            a = pin.aba(m, d, q, v, U[k])
        A[k] = a
        v = v + dt * a
        q = pin.integrate(m, q, dt * v)
        if constrained:
            Ac = robot.constraint_matrix(q)
            v = v - np.linalg.pinv(Ac) @ (Ac @ v)
    return Q, V, A, U


def _summary(values: np.ndarray) -> dict[str, float]:
    return {"min": float(values.min()), "mean": float(values.mean()), "std": float(values.std()), "max": float(values.max())}


def _figure(out: Path, name: str, times: np.ndarray, sim: np.ndarray, dq: np.ndarray, cmcs: np.ndarray, labels) -> str:
    plt = pyplot()
    order = np.argsort(cmcs)
    picks = [order[0], order[len(order) // 2], order[-1]]  # minimum, intermediate, maximum CMC
    fig, axes = plt.subplots(len(picks), 1, figsize=(8, 6), sharex=True)
    for ax, j in zip(axes, picks):
        ax.plot(times, sim[:, j], "-", color="tab:gray", lw=2, label="simulator")
        ax.plot(times, dq[:, j], "-.", color="tab:blue", lw=1.2, label="DQGP (6.6)/(6.7)")
        ax.set_ylabel(f"$\\ddot q_{{{j + 1}}}$")
        ax.set_title(f"{labels[j]}: CMC = {cmcs[j]:.6f}", fontsize=9)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"Generalized accelerations, {name} (Fig. 6.24)", fontsize=10)
    fig.tight_layout()
    fname = f"fig6_24_{name}.png"
    fig.savefig(out / fname, dpi=110)
    plt.close(fig)
    return fname


def _validate_model(key: str, duration: float, dt: float, amplitude: float, seed: int) -> tuple[dict, tuple]:
    name, options, desc = MODELS[key]
    robot = load_robot(name, **options)
    m = robot.model
    times = np.arange(0.0, duration, dt)
    q0, v0 = robot.q0.copy(), np.zeros(m.nv)
    t0 = time.perf_counter()
    Q, V, A_sim, tau = simulate(robot, TrackingTorques(robot, amplitude, seed), times, q0, v0)
    t_sim = time.perf_counter() - t0
    t0 = time.perf_counter()
    if robot.constraint is None:
        qdd = DQGP(m).forward_dynamics(Q, V, tau)  # (6.6)
    else:
        qdd = ConstrainedDQGP(m, robot.constraint).forward_dynamics(Q, V, tau)  # (6.7)
    t_dq = time.perf_counter() - t0
    A_fd = np.diff(V, axis=0) / dt  # forward differences of the simulated velocities
    cm = np.array([cmc(qdd[:, j], A_sim[:, j]) for j in range(m.nv)])
    cm_fd = np.array([cmc(qdd[:-1, j], A_fd[:, j]) for j in range(m.nv)])
    res = {
        "description": desc, "nq": m.nq, "nv": m.nv, "constrained": robot.constraint is not None,
        "steps": len(times), "dt": dt, "cmc": _summary(cm), "cmc_per_coordinate": cm,
        "one_minus_cmc_max": float(np.max(1.0 - cm)),
        "max_abs_qdd_error": float(np.abs(qdd - A_sim).max()),
        "max_abs_qdd": float(np.abs(A_sim).max()),
        "cmc_fd": _summary(cm_fd), "max_abs_qdd_error_fd": float(np.abs(qdd[:-1] - A_fd).max()),
        "time_s": {"simulation": t_sim, "dqgp_batched": t_dq},
    }
    labels = [str(n) for n in list(m.names)[1:]]
    return res, (times, A_sim, qdd, cm, labels)


def _markdown(res: dict) -> str:
    lines = [
        "# DQGP accelerations vs a Pinocchio simulation (Table 6.4)",
        "",
        f"Torque trajectories over {res['duration_s']} s (computed-torque tracking of a sinusoidal reference, logged), "
        f"dt = {res['dt']} s; simulator = Pinocchio forward dynamics (rolling constraint for the differential drive); "
        "DQGP = (6.6) / (6.7) on the logged states and torques.",
        "",
        "| model | CMC min | mean | s.d. | max | max abs q_dd error | max abs q_dd | CMC vs finite-difference accel. (min / mean) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, r in res["models"].items():
        c, f = r["cmc"], r["cmc_fd"]
        lines.append(f"| {name} ({r['description']}) | {c['min']:.6f} | {c['mean']:.6f} | {c['std']:.2e} | {c['max']:.6f} | "
                     f"{r['max_abs_qdd_error']:.2e} | {r['max_abs_qdd']:.3g} | {f['min']:.4f} / {f['mean']:.4f} |")
    lines += [""] + [f"![{n}]({fn})" for n, fn in res["figures"].items()] + [""]
    return "\n".join(lines)


def run_validate_sim(out: str | os.PathLike = "runs/validate_sim", *, duration: float = 3.0, dt: float = 1e-3,
                     amplitude: float = 0.2, seed: int = 0, models: tuple[str, ...] = tuple(MODELS),
                     figures: bool = True, verbose: bool = True) -> dict:
    """Write DIR/report.md, DIR/report.json and the Fig. 6.24 waveforms; return the report dict.

    CLI: ``wbcvfi validate-sim [--out DIR]``. Keyword-only options: ``duration`` [s], ``dt`` [s],
    ``amplitude`` (reference sinusoid amplitude, rad or m), ``seed``, ``models``
    (subset of chain50, mobile_holonomic_ur5, mobile_diffdrive_ur5), ``figures``, ``verbose``.
    """
    outdir = prepare_out(out)
    status = Status("validate-sim", len(models)) if verbose else None
    res: dict = {"duration_s": duration, "dt": dt, "amplitude": amplitude, "seed": seed, "models": {}, "figures": {}}
    with single_threaded_blas():
        for k, key in enumerate(models):
            r, wave = _validate_model(key, duration, dt, amplitude, seed)
            res["models"][key] = r
            if figures:
                res["figures"][key] = _figure(outdir, key, *wave)
            if status:
                status.update(k + 1, f"{key}: CMC min {r['cmc']['min']:.6f}")
    (outdir / "report.md").write_text(_markdown(res))
    return write_json(outdir / "report.json", res)
