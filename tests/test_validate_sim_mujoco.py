"""validate-sim on MuJoCo (Table 6.4): the generated MJCF against Pinocchio's crba / rnea, the
differential drive on real wheels, and a short run of the report."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.dynamics import DQGP
from wbcvfi.errors import ConfigError
from wbcvfi.reports.validate_sim import MODELS, TrackingTorques, run_validate_sim
from wbcvfi.robots import load_robot
from wbcvfi.sim.mjcf import MjcfError, WheelSpec, diffdrive_mjcf, joint_maps, mjcf_from_pinocchio, wheel_spin_inertia
from wbcvfi.sim.mujoco_sim import MujocoSim, simulate

RTOL = 1e-9


def _mj(xml: str) -> tuple[mujoco.MjModel, mujoco.MjData]:
    m = mujoco.MjModel.from_xml_string(xml)
    return m, mujoco.MjData(m)


def _full_mass(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return M


def _pin_terms(model: pin.Model, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    data = model.createData()
    M = pin.crba(model, data, q)
    return np.triu(M) + np.triu(M, 1).T, pin.rnea(model, data, q, v, np.zeros(model.nv))


def _states(robot, rng: np.random.Generator, n: int = 3):
    yield robot.q0.copy(), np.zeros(robot.model.nv)
    for _ in range(n):
        yield robot.q0 + rng.uniform(-1.5, 1.5, robot.model.nq), rng.normal(size=robot.model.nv)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


@pytest.mark.parametrize("key", ["chain50", "mobile_holonomic_ur5"])
def test_mjcf_mass_matrix_and_bias_equal_pinocchio(key):
    name, options, _ = MODELS[key]
    robot = load_robot(name, **options)
    m, d = _mj(mjcf_from_pinocchio(robot.model))
    qa, da = joint_maps(m, robot.model)
    assert m.nq == robot.model.nq and m.nv == robot.model.nv
    for q, v in _states(robot, np.random.default_rng(3)):
        d.qpos[qa], d.qvel[da] = q, v
        mujoco.mj_forward(m, d)
        M, b = _pin_terms(robot.model, q, v)
        assert _rel(_full_mass(m, d)[np.ix_(da, da)], M) < RTOL
        assert _rel(d.qfrc_bias[da], b) < RTOL  # C(q, v) v + g(q)


def _diffdrive_map(m, da, spec: WheelSpec, rolling: bool) -> np.ndarray:
    """MuJoCo dofs of the wheeled model from Pinocchio's (x_d, y_d, yaw_d, arm) with the chassis flat at
    yaw 0: wheels locked, or rolling without slip (5.48)."""
    S = np.zeros((m.nv, 9))
    S[0, 0] = S[1, 1] = S[5, 2] = 1.0  # free joint: world linear velocity, body angular velocity (= world z)
    S[da, np.arange(3, 9)] = 1.0
    if rolling:
        left = m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "wheel_left_joint")]
        right = m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "wheel_right_joint")]
        S[[left, right], 0] = 1.0 / spec.radius
        S[left, 2], S[right, 2] = -0.5 * spec.track / spec.radius, 0.5 * spec.track / spec.radius
    return S


def test_mjcf_diffdrive_equals_pinocchio_with_locked_wheels_and_adds_the_wheel_spin_inertia():
    robot = load_robot("mobile_diffdrive_ur5")
    spec = WheelSpec.from_mobile()
    assert spec.radius == pytest.approx(0.10) and spec.track == pytest.approx(0.55)
    m, d = _mj(diffdrive_mjcf(robot.model, spec))
    qa, da = joint_maps(m, robot.model, list(robot.model.names)[4:])
    rng = np.random.default_rng(5)
    for q, v in _states(robot, rng):
        q[2] = 0.0  # heading 0: the maps above are for yaw 0
        d.qpos[:] = 0.0
        d.qpos[0:2], d.qpos[3:7], d.qpos[qa] = q[0:2], [1, 0, 0, 0], q[3:]
        S = _diffdrive_map(m, da, spec, rolling=False)
        d.qvel[:] = S @ v
        mujoco.mj_forward(m, d)
        M, b = _pin_terms(robot.model, q, v)
        Mj = _full_mass(m, d)
        assert _rel(S.T @ Mj @ S, M) < RTOL
        assert _rel(S.T @ d.qfrc_bias, b) < RTOL
        # rolling wheels: the only addition is the spin inertia, 2 I / r^2 forward and 2 I (t/2)^2 / r^2 in yaw
        R = _diffdrive_map(m, da, spec, rolling=True)
        added = R.T @ Mj @ R - M
        mass, yaw = wheel_spin_inertia(spec)
        expected = np.zeros((9, 9))
        expected[0, 0], expected[2, 2] = mass, yaw
        assert np.abs(added - expected).max() < RTOL * np.abs(M).max()


def test_mjcf_rejects_joints_it_cannot_translate():
    with pytest.raises(MjcfError, match="nq=7"):
        mjcf_from_pinocchio(load_robot("talos").model)
    with pytest.raises(MjcfError, match="base_x_joint"):
        diffdrive_mjcf(load_robot("ur5").model, WheelSpec.from_mobile())


def test_diffdrive_wheels_keep_the_lateral_slip_small():
    robot = load_robot("mobile_diffdrive_ur5")
    sim = MujocoSim(robot, timestep=5e-4)
    law = TrackingTorques(robot, 0.2, 0, base_force=40.0, base_moment=12.0)
    log = simulate(sim, law, 1.5, robot.q0, np.zeros(9), log_every=2, settle=0.3, settle_torques=law.hold)
    q, v = log["q"], log["v"]
    forward = np.cos(q[:, 2]) * v[:, 0] + np.sin(q[:, 2]) * v[:, 1]
    assert np.abs(forward).max() > 0.2 and np.ptp(q[:, 2]) > 0.3  # it really drives and turns (m/s, rad)
    lateral = -np.sin(q[:, 2]) * v[:, 0] + np.cos(q[:, 2]) * v[:, 1]  # (5.48), from the logged states
    assert np.allclose(lateral, log["slip"], atol=1e-12)
    assert np.abs(lateral).max() < 0.01 * np.abs(forward).max()


def test_mujoco_acceleration_is_independent_a_wrong_mass_in_the_simulator_shows():
    robot = load_robot("mobile_holonomic_ur5")
    heavy = robot.copy()
    j = heavy.model.getJointId("elbow_joint")
    heavy.model.inertias[j] = pin.Inertia(1.2 * heavy.model.inertias[j].mass, heavy.model.inertias[j].lever,
                                          1.2 * heavy.model.inertias[j].inertia)
    for sim_robot, small in ((robot, True), (heavy, False)):
        log = simulate(MujocoSim(sim_robot, timestep=5e-4), TrackingTorques(robot, 0.1, 1), 0.2, robot.q0,
                       np.zeros(9), log_every=2)
        err = np.abs(DQGP(robot.model).forward_dynamics(log["q"], log["v"], log["tau"]) - log["qacc"]).max()
        assert (err < 1e-9 * np.abs(log["qacc"]).max()) == small, err


def test_validate_sim_short_run(tmp_path):
    res = run_validate_sim(out=tmp_path, duration=0.4, verbose=False)
    saved = json.loads((tmp_path / "report.json").read_text())
    assert set(saved["models"]) == set(MODELS) and saved["simulator"] == "MuJoCo"
    for key, r in res["models"].items():
        for route in ("DQGP", "Pinocchio"):
            for ref in ("qacc", "fd"):
                c = r["cmc"][route][ref]
                assert set(c) == {"min", "mean", "std", "max"}
                assert 0.5 < c["min"] <= c["mean"] <= c["max"] <= 1.0, (key, route, ref)
        # the simulator's qacc is MuJoCo's own, not Pinocchio's: equal to round-off for rigid models,
        # genuinely different (contacts, wheels) for the differential drive
        diff = r["max_abs_qdd_difference"]["DQGP"]["qacc"]
        if r["constrained"]:
            assert r["cmc"]["DQGP"]["qacc"]["min"] < 1.0 and diff > 1e-4 * r["max_abs_qacc"]
            assert r["lateral_slip"]["max_abs_m_s"] < 5e-3
        else:
            assert 0.0 < diff < 1e-8 * r["max_abs_qacc"]
        assert r["max_abs_dqgp_minus_pinocchio"] < 1e-8 * max(1.0, r["max_abs_qacc"])
        assert r["max_abs_tau_over_limit"] < 1.0 and r["saturated_fraction"] == 0.0
        assert (tmp_path / saved["figures"][key]).stat().st_size > 10_000
    md = (tmp_path / "report.md").read_text()
    assert "0.9044" in md and "0.8860" in md and "MuJoCo" in md and "N/A" in md


def test_validate_sim_bad_options_raise_before_running(tmp_path):
    with pytest.raises(ConfigError, match="chain50"):
        run_validate_sim(out=tmp_path / "x", models=("chain5",), verbose=False)
    with pytest.raises(ConfigError, match="too short"):
        run_validate_sim(out=tmp_path / "y", duration=0.05, verbose=False)
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_diffdrive_yaw_is_read_continuously_through_pi():
    robot = load_robot("mobile_diffdrive_ur5")
    sim = MujocoSim(robot, timestep=5e-4)
    q0 = robot.q0.copy()
    q0[2] = 3.0  # rad, just below pi
    law = TrackingTorques(robot, 0.0, 0, base_moment=1e-9)  # open-loop base: hold() holds the arm, base rows 0
    log = simulate(sim, lambda t, q, v: law.hold(t, q, v) + np.r_[0.0, 0.0, 40.0, np.zeros(6)], 0.6, q0,
                   np.zeros(9), log_every=2)
    yaw = log["q"][:, 2]
    assert yaw[-1] > np.pi + 0.2 and np.all(np.diff(yaw) > 0)  # turning left through +pi without a jump
    assert np.abs(np.diff(yaw)).max() < 10.0 * log["t"][1]  # |yaw rate| < 10 rad/s
    # the free joint's quaternion really has wrapped: its heading is near -pi + (yaw - pi)
    R = sim.mj_data.xmat[mujoco.mj_name2id(sim.mj_model, mujoco.mjtObj.mjOBJ_BODY, "chassis")].reshape(3, 3)
    heading = np.arctan2(R[1, 0], R[0, 0])
    assert heading < 0 and np.isclose(np.angle(np.exp(1j * (heading - sim.read()[0][2]))), 0.0, atol=1e-9)
