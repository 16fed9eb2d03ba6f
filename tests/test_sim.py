"""Plants: constrained dynamics against the Lagrange-multiplier route (Appendix B) computed from
ABA and the inverse inertia; rolling constraint kept along a simulated trajectory; bad commands."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.errors import NonFiniteError, ShapeError
from wbcvfi.robots import load_robot
from wbcvfi.sim import Recorder, TorquePlant, VelocityPlant, constrained_forward_dynamics


@pytest.fixture(scope="module")
def diffdrive():
    return load_robot("mobile_diffdrive_ur5")


def test_constrained_dynamics_matches_multiplier_form(diffdrive):
    m = diffdrive.model
    d = m.createData()
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = diffdrive.random_configuration(rng)
        v = rng.standard_normal(m.nv)
        tau = rng.standard_normal(m.nv) * 10
        A = diffdrive.constraint_matrix(q)
        Ad = diffdrive.constraint_matrix_dot(q, v)
        a = constrained_forward_dynamics(m, d, q, v, tau, A, Ad)
        # independent route: a = a_free + Minv A^T (A Minv A^T)^-1 (b - A a_free), a_free by ABA
        a_free = pin.aba(m, d, q, v, tau).copy()
        Minv = pin.computeMinverse(m, d, q)
        Minv = np.triu(Minv) + np.triu(Minv, 1).T
        b = -Ad @ v
        ref = a_free + Minv @ A.T @ np.linalg.solve(A @ Minv @ A.T, b - A @ a_free)
        assert np.allclose(a, ref, atol=1e-8)
        assert np.allclose(A @ a, b, atol=1e-9)


def test_rolling_constraint_holds_along_a_torque_trajectory(diffdrive):
    plant = TorquePlant(diffdrive, diffdrive.q0, dt=1e-3)
    rng = np.random.default_rng(1)
    g = pin.computeGeneralizedGravity(diffdrive.model, diffdrive.model.createData(), diffdrive.q0)
    slip, drift = [], []
    for k in range(300):
        tau = g + 5 * np.sin(0.01 * k + rng.uniform(0, 1, diffdrive.nv))
        s = plant.step(tau)
        slip.append(abs(diffdrive.constraint_matrix(s.q) @ s.v).max())
        drift.append(plant.last_projection)
    assert max(slip) < 1e-12  # the state satisfies the rolling constraint
    assert 0 < max(drift) < 1e-4  # and the dynamics (not the projection) did almost all of it
    assert np.abs(plant.state.v).max() > 1e-2  # the robot really moved
    assert abs(plant.state.t - 0.3) < 1e-12


def test_velocity_plant_integrates_on_the_manifold():
    talos = load_robot("talos")
    plant = VelocityPlant(talos, talos.q0, dt=0.01)
    v = np.zeros(talos.nv)
    v[5] = 1.0  # yaw rate of the free-flyer, rad/s
    for _ in range(100):
        s = plant.step(v)
    quat = s.q[3:7]
    assert np.isclose(np.linalg.norm(quat), 1.0)
    ref = pin.integrate(talos.model, talos.q0, v * 1.0)
    assert np.allclose(s.q, ref, atol=1e-9)


def test_bad_commands_are_named():
    ur5 = load_robot("ur5")
    plant = TorquePlant(ur5, ur5.q0, dt=1e-3)
    with pytest.raises(ShapeError, match="torque command"):
        plant.step(np.zeros(5))
    with pytest.raises(NonFiniteError, match="torque command"):
        plant.step(np.full(6, np.nan))
    with pytest.raises(ShapeError, match="dt"):
        VelocityPlant(ur5, ur5.q0, dt=0.0)


def test_recorder_stacks_and_saves(tmp_path):
    r = Recorder()
    for k in range(3):
        r.record(t=k * 0.1, q=np.arange(3) + k)
    arr = r.arrays()
    assert arr["q"].shape == (3, 3) and np.allclose(arr["t"], [0, 0.1, 0.2])
    with pytest.raises(KeyError):
        r.record(t=1.0)
    Recorder.save_npz(str(tmp_path / "ts.npz"), {"case": arr})
    z = np.load(tmp_path / "ts.npz")
    assert np.allclose(z["case/q"], arr["q"])
