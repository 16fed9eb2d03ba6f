"""Validation of DQGP accelerations against an independent simulator, MuJoCo (thesis §6.3.2,
Fig. 6.23, Table 6.4, Fig. 6.24).

Protocol (Fig. 6.23). Each model is exported to MJCF (:mod:`wbcvfi.sim.mjcf`: same bodies, masses,
CoM inertias, joints and gravity; the differential drive on real wheels with contact and friction)
and simulated by MuJoCo (RK4). A torque trajectory drives it; at every step k the simulator's state
(q_k, q_d,k) is read *from MuJoCo* together with the applied torques tau_k and MuJoCo's own
accelerations qacc_k. From (q_k, q_d,k, tau_k) alone the DQGP gives the accelerations in one batched
call: (6.6) q_dd = M^-1 (tau - C q_d - g) for the 50-DOF chain and the holonomic base, (6.7) with
the rolling constraint (5.47)/(5.48) (Udwadia-Kalaba, :class:`wbcvfi.dynamics.ConstrainedDQGP`) for
the differential drive. They are compared with the simulator's accelerations in two ways:

- ``qacc``: MuJoCo's qacc_k (for the wheels the chassis accelerations mapped to (x, y, yaw),
  :func:`wbcvfi.sim.mjcf.diffdrive_state`);
- ``fd``: as in the thesis, where V-REP gave no accelerations: the logged velocities are low-pass
  filtered (Butterworth, order ``filter_order``, cut-off ``cutoff_hz``, zero-phase
  ``scipy.signal.filtfilt``) and differentiated by the second-order forward difference
  (-3 v_k + 4 v_k+1 - v_k+2) / (2 dt); the model accelerations pass through the same filter.
  The first and last ``edge`` s are left out of this comparison: near the ends of the window
  filtering and differencing do not commute (filtfilt's padding), which alone gave errors of
  ~1 rad/s^2 in the last sample.

Per coordinate the CMC (coefficient of multiple correlation, Ferrari et al. 2010,
:func:`wbcvfi.reports._common.cmc`) of the two waveforms is computed; per model its min / mean / s.d.
/ max as in Table 6.4. The second, labelled row ("RTNE" in the thesis) uses Pinocchio's forward
dynamics on the same logged data: ABA, or the KKT ``forwardDynamics`` with the rolling constraint.

Torques. The applied torques are produced during the simulation by a computed-torque tracking law
of a smooth sinusoidal reference q_ref(t) = q_0 + sum_i a_i (1 - cos(w_i t)), two terms per
coordinate (|a_i| in [0.5, 1] ``amplitude`` rad or m, random signs, w_i / 2 pi in [0.3, 1] Hz; the
reference starts at rest at q_0): tau = RNEA(q, q_d, q_dd,ref + Kp e + Kd e_d), omega_n = 10 rad/s,
zeta = 0.7, clipped to the model's effort limits (the defaults stay below them). MuJoCo evaluates the
law at every RK4 stage (its control callback), so the torque is continuous in time and state; the
logged tau_k is its value at (t_k, q_k, q_d,k). A torque held over each step instead makes the
accelerations of the stiff 50-link chain jump within every step (up to 1.5 rad/s^2 in 0.25 ms), so
the sampled qacc_k is not the derivative of the sampled velocities, and RK4 at 1 ms diverged. Pure
open-loop torques are not used because the horizontal 50-link chain held at q_0 is unstable (it
falls and whips within 0.2 s). The differential-drive base is driven open loop instead: a forward
force F(t) along the heading and a yaw moment N(t), smooth sinusoids (``base_force`` N, ``base_moment``
N m) starting at 0, so the base never asks for lateral motion; the arm rows of RNEA then assume zero
base acceleration. Before logging, the wheeled base settles on its contacts for ``settle`` s with the
arm held at q_0. The DQGP never sees the controller, only the logged (q_k, q_d,k, tau_k).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from wbcvfi.dynamics import DQGP, ConstrainedDQGP
from wbcvfi.errors import ConfigError
from wbcvfi.reports._common import Status, cmc, prepare_out, pyplot, single_threaded_blas, write_json
from wbcvfi.robots import load_robot

__all__ = ["run_validate_sim", "MODELS", "SETTINGS", "TrackingTorques", "THESIS_TABLE_6_4", "butterworth", "forward_difference"]

MODELS = {
    "chain50": ("chain", {"n": 50}, "50-DOF serial manipulator"),
    "mobile_holonomic_ur5": ("mobile_holonomic_ur5", {}, "9-DOF holonomic mobile manipulator"),
    "mobile_diffdrive_ur5": ("mobile_diffdrive_ur5", {}, "8-DOF nonholonomic mobile manipulator (9 coordinates)"),
}

#: Per model: reference amplitude (rad or m) and MuJoCo time step (s). On the chain 0.03 rad keeps
#: the torques within the effort limits (0.05 rad exceeds them by 15 %, and clipping them makes the
#: chain fall); its 1 ms RK4 trajectory equals the 0.125 ms one to 3e-12 rad. The holonomic base
#: gets 0.1 m / rad: at 0.2 its x and y forces would exceed the 500 N limits. The wheels take 0.5 ms
#: (contact time constant 4 ms).
SETTINGS = {
    "chain50": {"amplitude": 0.03, "timestep": 1e-3},
    "mobile_holonomic_ur5": {"amplitude": 0.1, "timestep": 1e-3},
    "mobile_diffdrive_ur5": {"amplitude": 0.2, "timestep": 5e-4},
}

#: Table 6.4 of the thesis (V-REP; Vortex for the chain): min, mean, s.d., max CMC of the DQGP.
THESIS_TABLE_6_4 = {
    "chain50": (0.9044, 0.9893, 0.0182, 0.9993),
    "mobile_holonomic_ur5": (0.9934, 0.9973, 0.0026, 0.9999),
    "mobile_diffdrive_ur5": (0.8860, 0.9839, 0.0368, 0.9999),
}
#: The thesis's RTNE row: the chain only (same figures as DQGP), N/A for the mobile manipulators.
THESIS_RTNE = {"chain50": THESIS_TABLE_6_4["chain50"]}

ROUTES = ("DQGP", "Pinocchio")
REFERENCES = ("fd", "qacc")


class TrackingTorques:
    """Computed-torque law around a sinusoidal reference (module docstring); call with (t, q, v).

    ``base_force`` [N] / ``base_moment`` [N m] > 0 switch the first three coordinates (x, y, yaw of a
    differential drive) to the open-loop heading force and yaw moment. ``hold`` is the settling law.
    """

    def __init__(self, robot, amplitude: float, seed: int, omega_n: float = 10.0, zeta: float = 0.7,
                 base_force: float = 0.0, base_moment: float = 0.0) -> None:
        self.model, self.data, self.q0 = robot.model, robot.model.createData(), robot.q0.copy()
        rng = np.random.default_rng(seed)
        nv = self.model.nv
        self.amp = amplitude * rng.uniform(0.5, 1.0, size=(2, nv)) * rng.choice([-1.0, 1.0], size=(2, nv))
        self.w = 2 * np.pi * rng.uniform(0.3, 1.0, size=(2, nv))  # rad/s
        self.kp, self.kd = omega_n**2, 2 * zeta * omega_n
        self.limit = np.asarray(self.model.effortLimit, dtype=float)
        self.open_base = base_force > 0 or base_moment > 0
        self.base = (base_force, base_moment, *(2 * np.pi * rng.uniform(0.3, 0.6, size=2)))  # N, N m, rad/s

    def _rnea(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        if self.open_base:
            a = a.copy()
            a[:3] = 0.0
        return pin.rnea(self.model, self.data, q, v, a)

    def _base(self, t: float, q: np.ndarray, tau: np.ndarray) -> np.ndarray:
        if self.open_base:
            F0, N0, wf, wn = self.base
            F = F0 * np.sin(wf * t)
            tau[:3] = F * np.cos(q[2]), F * np.sin(q[2]), N0 * np.sin(wn * t)
        return np.clip(tau, -self.limit, self.limit)

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        arg = self.w * t
        qr = np.sum(self.amp * (1.0 - np.cos(arg)), axis=0)
        vr = np.sum(self.amp * self.w * np.sin(arg), axis=0)
        ar = np.sum(self.amp * self.w**2 * np.cos(arg), axis=0)
        e = pin.difference(self.model, q, pin.integrate(self.model, self.q0, qr))
        return self._base(t, q, self._rnea(q, v, ar + self.kp * e + self.kd * (vr - v)))

    def hold(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """PD hold of q_0 (base free, no base force): the settling law."""
        e = pin.difference(self.model, q, self.q0)
        return self._base(0.0, q, self._rnea(q, v, self.kp * e - self.kd * v))


def butterworth(x: np.ndarray, dt: float, cutoff_hz: float, order: int) -> np.ndarray:
    """Zero-phase low-pass Butterworth filter along axis 0 (``scipy.signal.butter`` + ``filtfilt``)."""
    from scipy.signal import butter, filtfilt

    b, a = butter(order, cutoff_hz, fs=1.0 / dt)
    return filtfilt(b, a, x, axis=0)


def forward_difference(v: np.ndarray, dt: float) -> np.ndarray:
    """Second-order forward difference (-3 v_k + 4 v_k+1 - v_k+2) / (2 dt), shape (T - 2, ...)."""
    return (-3.0 * v[:-2] + 4.0 * v[1:-1] - v[2:]) / (2.0 * dt)


def _summary(values: np.ndarray) -> dict[str, float]:
    return {"min": float(values.min()), "mean": float(values.mean()), "std": float(values.std()), "max": float(values.max())}


def _units(model: pin.Model) -> list[str]:
    units = []
    for j in range(1, model.njoints):
        kind = model.joints[j].shortname()
        units += ["m/s²" if kind.startswith("JointModelP") else "rad/s²"] * model.joints[j].nv
    return units


def _validate_model(key: str, duration: float, log_dt: float, timestep: float | None, amplitude: float | None,
                    seed: int, cutoff_hz: float, filter_order: int, settle: float, edge: float) -> tuple[dict, tuple]:
    from wbcvfi.sim.mjcf import wheel_spin_inertia
    from wbcvfi.sim.mujoco_sim import MujocoSim, pinocchio_accelerations, simulate

    name, options, desc = MODELS[key]
    robot = load_robot(name, **options)
    m = robot.model
    wheeled = robot.constraint is not None
    sim = MujocoSim(robot, timestep=timestep or SETTINGS[key]["timestep"])
    every = max(1, int(round(log_dt / sim.dt)))
    amplitude = SETTINGS[key]["amplitude"] if amplitude is None else amplitude
    law = TrackingTorques(robot, amplitude, seed, **({"base_force": 40.0, "base_moment": 12.0} if wheeled else {}))
    t0 = time.perf_counter()
    log = simulate(sim, law, duration, robot.q0.copy(), np.zeros(m.nv), log_every=every,
                   settle=settle if wheeled else 0.0, settle_torques=law.hold)
    t_sim = time.perf_counter() - t0
    Q, V, U, h = log["q"], log["v"], log["tau"], sim.dt * every
    t0 = time.perf_counter()
    dq = ConstrainedDQGP(m, robot.constraint).forward_dynamics(Q, V, U) if wheeled else DQGP(m).forward_dynamics(Q, V, U)
    t_dq = time.perf_counter() - t0
    accel = {"DQGP": dq, "Pinocchio": pinocchio_accelerations(robot, Q, V, U)}
    fd = forward_difference(butterworth(V, h, cutoff_hz, filter_order), h)
    e = int(round(edge / h))
    inner = slice(e, len(fd) - e)
    ref = {"qacc": lambda a: (a, log["qacc"]),
           "fd": lambda a: (butterworth(a, h, cutoff_hz, filter_order)[:-2][inner], fd[inner])}
    per, summ, err = {}, {}, {}
    for route, a in accel.items():
        per[route], summ[route], err[route] = {}, {}, {}
        for r, pair in ref.items():
            x, y = pair(a)
            per[route][r] = np.array([cmc(x[:, j], y[:, j]) for j in range(m.nv)])
            summ[route][r] = _summary(per[route][r])
            err[route][r] = float(np.abs(x - y).max())
    res = {
        "description": desc, "nq": m.nq, "nv": m.nv, "dof": m.nv - (1 if wheeled else 0), "constrained": wheeled,
        "samples": len(log["t"]), "log_dt": h, "timestep": sim.dt, "integrator": "RK4", "amplitude": amplitude,
        "cmc": summ, "cmc_per_coordinate": per,
        "one_minus_cmc": {rt: {r: float(np.max(1.0 - per[rt][r])) for r in REFERENCES} for rt in ROUTES},
        "max_abs_qdd_difference": err, "max_abs_qacc": float(np.abs(log["qacc"]).max()),
        "t_of_max_abs_qdd_difference_s": float(log["t"][np.abs(dq - log["qacc"]).max(axis=1).argmax()]),
        "median_abs_qdd_difference": float(np.median(np.abs(dq - log["qacc"]))),
        "max_abs_dqgp_minus_pinocchio": float(np.abs(accel["DQGP"] - accel["Pinocchio"]).max()),
        "max_abs_tau_over_limit": float(np.max(np.abs(U) / m.effortLimit)),
        "saturated_fraction": float(np.mean(np.abs(U) >= m.effortLimit * (1 - 1e-12))),
        "time_s": {"simulation": t_sim, "dqgp_batched": t_dq},
    }
    if wheeled:
        spin = wheel_spin_inertia(sim.wheels)
        forward = np.abs(np.cos(Q[:, 2]) * V[:, 0] + np.sin(Q[:, 2]) * V[:, 1])
        res["wheels"] = {"radius_m": sim.wheels.radius, "track_m": sim.wheels.track, "mass_kg": sim.wheels.mass,
                         "friction": sim.wheels.friction, "added_forward_mass_kg": spin[0],
                         "added_yaw_inertia_kgm2": spin[1], "total_mass_kg": float(sum(i.mass for i in m.inertias))}
        res["chassis"] = {"z_range_m": float(np.ptp(log["z"])), "max_tilt_deg": float(np.degrees(log["tilt"].max()))}
        res["lateral_slip"] = {"max_abs_m_s": float(np.abs(log["slip"]).max()),
                               "rms_m_s": float(np.sqrt(np.mean(log["slip"] ** 2))),
                               "max_forward_speed_m_s": float(forward.max())}
    labels = [str(n) for n in list(m.names)[1:]]
    return res, (log["t"], log["qacc"], fd, dq, per["DQGP"], labels, _units(m), e * h)


def _figure(out: Path, name: str, times: np.ndarray, qacc: np.ndarray, fd: np.ndarray, dq: np.ndarray,
            per: dict, labels: list[str], units: list[str], edge: float) -> str:
    plt = pyplot()
    order = np.argsort(per["fd"])
    picks = [order[0], order[len(order) // 2], order[-1]]  # minimum, intermediate, maximum CMC (vs filtered FD)
    fig, axes = plt.subplots(len(picks), 1, figsize=(8, 7), sharex=True)
    for ax, j in zip(axes, picks):
        ax.plot(times, qacc[:, j], "-", color="tab:gray", lw=2.2, label="MuJoCo qacc")
        ax.plot(times[:-2], fd[:, j], ":", color="k", lw=1.2, label="MuJoCo, filtered FD of $\\dot q$")
        ax.plot(times, dq[:, j], "-.", color="tab:blue", lw=1.2, label="DQGP (6.6)/(6.7)")
        for span in ((times[0], times[0] + edge), (times[-3] - edge, times[-1])):
            ax.axvspan(*span, color="0.92", zorder=0)
        ax.set_ylabel(f"$\\ddot q_{{{j + 1}}}$ [{units[j]}]")
        ax.set_title(f"{labels[j]}: CMC vs filtered FD = {per['fd'][j]:.6f} (1 - CMC = {1 - per['fd'][j]:.1e}), "
                     f"vs qacc 1 - CMC = {1 - per['qacc'][j]:.1e}", fontsize=9)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("t [s]  (shaded: left out of the FD comparison)")
    fig.suptitle(f"Generalized accelerations, {name}: min / intermediate / max CMC (Fig. 6.24)", fontsize=10)
    fig.tight_layout()
    fname = f"fig6_24_{name}.png"
    fig.savefig(out / fname, dpi=110)
    plt.close(fig)
    return fname


def _row(label: str, cells: list[tuple | None], digits: int = 4) -> str:
    parts = []
    for c in cells:
        parts += ["N/A"] * 4 if c is None else [f"{x:.1e}" if i == 2 and digits > 4 else f"{x:.{digits}f}" for i, x in enumerate(c)]
    return f"| {label} | " + " | ".join(parts) + " |"


def _markdown(res: dict) -> str:
    keys = [k for k in MODELS if k in res["models"]]
    ms = res["models"]
    head = " | ".join(f"{k} min | mean | s.d. | max" for k in keys)
    lines = [
        "# DQGP accelerations vs MuJoCo (Table 6.4, Fig. 6.23-6.24)",
        "",
        f"Simulator: MuJoCo {res['simulator_version']} (RK4), models generated from the Pinocchio models "
        "(`wbcvfi.sim.mjcf`); the differential drive on two real wheels with contact and friction and two "
        f"frictionless casters. {res['duration_s']} s of computed-torque tracking of sinusoids per model "
        "(open-loop heading force and yaw moment on the wheeled base, applied as a wrench at the chassis origin); "
        "states and torques read from MuJoCo, for the wheeled base x, y = free-joint position of the chassis "
        "origin, yaw = atan2(R21, R11) of its rotation (unwrapped), rates = world linear velocity and world z "
        "angular velocity. "
        f"FD = second-order forward difference of the velocities after a zero-phase Butterworth filter "
        f"(order {res['filter_order']}, {res['cutoff_hz']} Hz), model accelerations filtered alike. CMC: Ferrari et al. (2010).",
        "",
        f"| method | {head} |",
        "|---|" + "---|" * (4 * len(keys)),
        _row("thesis DQGP (V-REP / Vortex, filtered FD)", [THESIS_TABLE_6_4[k] for k in keys]),
        _row("thesis RTNE", [THESIS_RTNE.get(k) for k in keys]),
    ]
    names = {"DQGP": "DQGP (6.6)/(6.7)", "Pinocchio": "Pinocchio ABA / KKT (RTNE row)"}
    what = {"fd": "vs MuJoCo filtered FD", "qacc": "vs MuJoCo qacc"}
    for r in REFERENCES:
        for rt in ROUTES:
            lines.append(_row(f"{names[rt]} {what[r]}", [tuple(ms[k]["cmc"][rt][r].values()) for k in keys], 6))
    lines += ["", "| model | 1 - min CMC, DQGP vs qacc | DQGP vs FD | Pinocchio vs qacc | max abs q_dd diff. DQGP vs qacc "
              "| max abs qacc | max abs tau / limit | sim. time [s] |", "|---|---|---|---|---|---|---|---|"]
    for k in keys:
        r = ms[k]
        om, e = r["one_minus_cmc"], r["max_abs_qdd_difference"]
        lines.append(f"| {k} | {om['DQGP']['qacc']:.2e} | {om['DQGP']['fd']:.2e} | {om['Pinocchio']['qacc']:.2e} | "
                     f"{e['DQGP']['qacc']:.2e} | {r['max_abs_qacc']:.3g} | {r['max_abs_tau_over_limit']:.2f} | "
                     f"{r['time_s']['simulation']:.1f} |")
    if "mobile_diffdrive_ur5" in ms:
        r = ms["mobile_diffdrive_ur5"]
        w, s = r["wheels"], r["lateral_slip"]
        lines += ["", f"Wheels: radius {w['radius_m']} m, track {w['track_m']} m, {w['mass_kg']} kg each, friction "
                  f"{w['friction']}; rolling adds {w['added_forward_mass_kg']:.2f} kg to the forward mass (of "
                  f"{w['total_mass_kg']:.1f} kg) and {w['added_yaw_inertia_kgm2']:.3f} kg m² to the yaw inertia. "
                  f"Lateral slip velocity (5.48): max {s['max_abs_m_s']:.2e} m/s, RMS {s['rms_m_s']:.2e} m/s, "
                  f"at forward speeds up to {s['max_forward_speed_m_s']:.3f} m/s."]
    lines += ["", "## Why the figures differ", "", *_explanation(res), ""]
    lines += [f"![{n}]({fn})" for n, fn in res["figures"].items()] + [""]
    return "\n".join(lines)


def _worst(r: dict, route: str, ref: str, labels: list[str]) -> str:
    per = np.asarray(r["cmc_per_coordinate"][route][ref])
    j = int(np.argmin(per))
    return f"{labels[j]} ({1.0 - per[j]:.1e})"


def _explanation(res: dict) -> list[str]:
    """The differences from the thesis and between the rows, with this run's numbers."""
    ms, out = res["models"], []
    rigid = [k for k in ms if not ms[k]["constrained"]]
    if rigid:
        diffs = ", ".join(f"{k} {ms[k]['max_abs_qdd_difference']['DQGP']['qacc']:.1e} of {ms[k]['max_abs_qacc']:.3g}"
                          for k in rigid)
        out.append(
            "- **vs qacc, fixed base and holonomic base.** At the same logged state and torque, MuJoCo (its own "
            "MJCF model, its own composite-rigid-body and RNE code) and the DQGP solve the same rigid-body "
            f"equations; the largest acceleration difference (rad/s² or m/s²) is {diffs}, i.e. round-off, so "
            "1 - CMC is below double-precision resolution and the table shows 1.0000. V-REP gave no "
            "accelerations, so the thesis could not make this check.")
    fd = ", ".join(f"{k} {ms[k]['one_minus_cmc']['DQGP']['fd']:.1e}" for k in ms)
    out.append(
        f"- **vs filtered FD (the thesis's protocol).** 1 - min CMC: {fd}. MuJoCo's RK4 velocities are smooth "
        "and noise-free, so what remains is the filter's attenuation and the O(dt²) difference quotient. The "
        "thesis's lower figures (minimum 0.9044 / 0.9934 / 0.8860) came from V-REP, Vortex for the chain: "
        "maximal-coordinate engines with soft joint constraints, velocities the thesis calls noisy (§6.3.2) and "
        "an unspecified filter. MuJoCo simulates in generalized coordinates, and no noise is added here, so "
        "this reproduction is closer to 1 than the thesis.")
    if "mobile_diffdrive_ur5" in ms:
        r = ms["mobile_diffdrive_ur5"]
        labels = ["x", "y", "yaw", "shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"]
        w, sl = r["wheels"], r["lateral_slip"]
        out.append(
            "- **Wheeled base: the one real model difference.** MuJoCo enforces (5.48) by frictional contacts, "
            f"with finite stiffness and creep (lateral slip up to {sl['max_abs_m_s']:.1e} m/s at "
            f"{sl['max_forward_speed_m_s']:.2f} m/s forward speed); the chassis moves on its soft wheel and caster "
            f"contacts (height range {r['chassis']['z_range_m']:.1e} m, tilt up to {r['chassis']['max_tilt_deg']:.2g}°: "
            "vertical dynamics the planar model lacks); the rolling wheels add "
            f"{w['added_forward_mass_kg']:.2f} kg forward and {w['added_yaw_inertia_kgm2']:.3f} kg m² yaw inertia. "
            f"Hence the acceleration differences vs qacc: median {r['median_abs_qdd_difference']:.1e}, largest "
            f"{r['max_abs_qdd_difference']['DQGP']['qacc']:.2g} of {r['max_abs_qacc']:.3g} at t = "
            f"{r['t_of_max_abs_qdd_difference_s']:.3f} s"
            + (" (there the torque steps from the settling law to the trajectory, and the soft contacts take a "
               "few ms to follow)" if r["t_of_max_abs_qdd_difference_s"] < 0.01 else "")
            + ", and the lowest CMC vs qacc, at "
            f"{_worst(r, 'DQGP', 'qacc', labels)}; "
            "still far above the thesis's 0.8860, which also carried V-REP's velocity noise.")
    gap = max(r["max_abs_dqgp_minus_pinocchio"] for r in ms.values())
    out.append(
        "- **Pinocchio row (the thesis's RTNE row).** Pinocchio's ABA (or KKT forward dynamics with the rolling "
        f"constraint) equals the DQGP on the same data to {gap:.1e}, so this row repeats the DQGP row, as RTNE "
        "did for the chain in the thesis; unlike the thesis it exists for the mobile manipulators too.")
    return out


def run_validate_sim(out: str | os.PathLike = "runs/validate_sim", *, duration: float = 3.0, log_dt: float = 1e-3,
                     timestep: float | None = None, amplitude: float | None = None, seed: int = 0,
                     models: tuple[str, ...] = tuple(MODELS),
                     cutoff_hz: float = 25.0, filter_order: int = 4, settle: float = 0.3, edge: float = 0.05,
                     figures: bool = True, verbose: bool = True) -> dict:
    """Write DIR/report.md, DIR/report.json and the Fig. 6.24 waveforms; return the report dict.

    CLI: ``wbcvfi validate-sim [--out DIR] [--duration S]``. Keyword-only options: ``duration`` [s]
    logged per model, ``log_dt`` [s] sample period of the logged states, ``timestep`` [s] MuJoCo step
    and ``amplitude`` (reference amplitude, rad or m), both per model from :data:`SETTINGS` unless
    given, ``seed``, ``models`` (subset of :data:`MODELS`),
    ``cutoff_hz`` / ``filter_order`` of the Butterworth filter, ``edge`` [s] left out at both ends
    of the FD comparison, ``settle`` [s] of the wheeled base before logging, ``figures``, ``verbose``.
    """
    import mujoco

    bad = [k for k in models if k not in MODELS]
    if bad:
        raise ConfigError(f"validate-sim: unknown model(s) {bad}; choose from {list(MODELS)}")
    if not duration > 0 or not cutoff_hz > 0 or not log_dt > 0:
        raise ConfigError("validate-sim: duration, log_dt and cutoff_hz must be > 0")
    if duration / log_dt - 2 <= 2 * round(edge / log_dt) + 30 or edge < 0:
        raise ConfigError(f"validate-sim: duration {duration} s is too short for edges of {edge} s at both ends "
                          f"of the FD comparison (log period {log_dt} s); give at least {2 * edge + 32 * log_dt:.3f} s")
    if not cutoff_hz < 0.5 / log_dt:
        raise ConfigError(f"validate-sim: cutoff_hz must be below the Nyquist frequency {0.5 / log_dt} Hz")
    outdir = prepare_out(out)
    status = Status("validate-sim", len(models)) if verbose else None
    res: dict = {"simulator": "MuJoCo", "simulator_version": mujoco.__version__, "duration_s": duration,
                 "log_dt": log_dt, "timestep": timestep, "amplitude": amplitude, "seed": seed, "cutoff_hz": cutoff_hz, "filter_order": filter_order,
                 "settle_s": settle, "fd_edge_s": edge, "cmc_reference": "Ferrari et al. 2010 (wbcvfi.reports._common.cmc)",
                 "thesis_table_6_4": {"DQGP": THESIS_TABLE_6_4, "RTNE": THESIS_RTNE}, "models": {}, "figures": {}}
    with single_threaded_blas():
        for k, key in enumerate(models):
            r, wave = _validate_model(key, duration, log_dt, timestep, amplitude, seed, cutoff_hz, filter_order,
                                      settle, edge)
            res["models"][key] = r
            if figures:
                res["figures"][key] = _figure(outdir, key, *wave)
            if status:
                status.update(k + 1, f"{key}: CMC min {r['cmc']['DQGP']['fd']['min']:.6f} (FD), "
                                     f"{r['cmc']['DQGP']['qacc']['min']:.6f} (qacc)")
    (outdir / "report.md").write_text(_markdown(res))
    return write_json(outdir / "report.json", res)
