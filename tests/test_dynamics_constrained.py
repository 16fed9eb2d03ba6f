"""Constrained DQGP: Udwadia-Kalaba (5.44) vs Lagrange multipliers (App. B) vs a KKT solve; the
differential-drive manipulator vs pinocchio.forwardDynamics; the floating-base humanoid vs
Pinocchio's free-flyer model (CRBA, gravity, RNEA, ABA) mapped to z = [q; vec8(x_p)]."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import wbcvfi.dq as dq
from wbcvfi.dynamics import (
    DQGP,
    ConstrainedDQGP,
    FloatingBaseDQGP,
    constrained_form,
    constraint_function,
    lagrange_multipliers,
    udwadia_kalaba,
    unit_norm_constraint,
)
from wbcvfi.errors import WbcvfiError
from wbcvfi.robots import load_robot


def kkt(M, Q, A, b):
    """Reference: solve [[M, A^T], [A, 0]] [q_dd; -lam] = [Q; b] with numpy."""
    n, k = M.shape[0], A.shape[0]
    K = np.block([[M, A.T], [A, np.zeros((k, k))]])
    return np.linalg.solve(K, np.concatenate([Q, b]))[:n]


def random_problem(rng, n=7, k=3):
    L = rng.normal(size=(n, n))
    return L @ L.T + n * np.eye(n), rng.normal(size=n), rng.normal(size=(k, n)), rng.normal(size=k)


def test_udwadia_kalaba_equals_lagrange_multipliers_and_kkt():
    rng = np.random.default_rng(0)
    for _ in range(5):
        M, Q, A, b = random_problem(rng)
        uk = udwadia_kalaba(M, Q, A, b)
        lm, lam = lagrange_multipliers(M, Q, A, b)
        ref = kkt(M, Q, A, b)
        assert np.allclose(uk, ref, atol=1e-10) and np.allclose(lm, ref, atol=1e-10)
        assert np.allclose(A @ uk, b, atol=1e-10)
        assert np.allclose(M @ lm, Q + A.T @ lam, atol=1e-10)


def test_udwadia_kalaba_handles_redundant_rows_and_batches():
    rng = np.random.default_rng(1)
    probs = [random_problem(rng) for _ in range(4)]
    M, Q, A, b = (np.stack(x) for x in zip(*probs))
    A2 = np.concatenate([A, A[:, :1] * 2.0], axis=1)  # a dependent, consistent extra row
    b2 = np.concatenate([b, b[:, :1] * 2.0], axis=1)
    uk = udwadia_kalaba(M, Q, A2, b2)
    for k in range(4):
        assert np.allclose(uk[k], kkt(M[k], Q[k], A[k], b[k]), atol=1e-10)


def test_constrained_form_5_47_holds_for_the_fundamental_equation():
    rng = np.random.default_rng(2)
    M, tau_bar, A, b = random_problem(rng)
    C = rng.normal(size=M.shape)
    v = rng.normal(size=M.shape[0])
    qdd = udwadia_kalaba(M, tau_bar - C @ v, A, b)
    Omega, d = constrained_form(M, A, b)
    assert np.allclose(M @ qdd + Omega @ C @ v - d, Omega @ tau_bar, atol=1e-10)


@pytest.fixture(scope="module")
def diffdrive():
    r = load_robot("mobile_diffdrive_ur5")
    rng = np.random.default_rng(3)
    q = np.stack([r.random_configuration(rng) for _ in range(3)])
    v = rng.normal(size=(3, r.nv))
    for k in range(3):  # make the velocities admissible: A(q) v = 0
        A = r.constraint_matrix(q[k])
        v[k] -= np.linalg.pinv(A) @ (A @ v[k])
    return r, q, v, rng.normal(scale=10.0, size=(3, r.nv))


def test_rolling_constraint_matches_robot_definition(diffdrive):
    r, q, v, _ = diffdrive
    A, b = constraint_function(r.constraint)(q, v)
    for k in range(len(q)):
        assert np.allclose(A[k], r.constraint_matrix(q[k]), atol=1e-14)
        assert np.allclose(b[k], -r.constraint_matrix_dot(q[k], v[k]) @ v[k], atol=1e-14)
    # the generic per-sample adapter gives the same
    class Plain:
        def matrix(self, qq):
            return r.constraint_matrix(qq)

        def matrix_dot(self, qq, vv):
            return r.constraint_matrix_dot(qq, vv)

    A2, b2 = constraint_function(Plain())(q, v)
    assert np.allclose(A2, A) and np.allclose(b2, b)


def test_differential_drive_matches_pinocchio_constrained_forward_dynamics(diffdrive):
    r, q, v, tau = diffdrive
    m, d = r.model, r.model.createData()
    qdd = ConstrainedDQGP(m, r.constraint).forward_dynamics(q, v, tau)
    for k in range(len(q)):
        A = r.constraint_matrix(q[k])
        Ad = r.constraint_matrix_dot(q[k], v[k])
        ref = pin.forwardDynamics(m, d, q[k], v[k], tau[k], A, Ad @ v[k])  # solves A qdd = -Ad v
        assert np.allclose(qdd[k], ref, atol=1e-9 * max(1.0, np.abs(ref).max()))
        assert np.allclose(A @ qdd[k], -Ad @ v[k], atol=1e-9)


def test_differential_drive_uk_equals_lagrange_multipliers(diffdrive):
    r, q, v, tau = diffdrive
    t = DQGP(r.model).terms(q, v)
    A, b = constraint_function(r.constraint)(q, v)
    Q = tau - t.g - np.einsum("nij,nj->ni", t.C, v)
    assert np.allclose(udwadia_kalaba(t.M, Q, A, b), lagrange_multipliers(t.M, Q, A, b)[0], atol=1e-9)


@pytest.fixture(scope="module")
def humanoid():
    r = load_robot("talos")
    fb = FloatingBaseDQGP(r.model)
    rng = np.random.default_rng(4)
    q = np.stack([r.random_configuration(rng) for _ in range(2)])
    v = rng.normal(scale=0.5, size=(2, r.nv))
    tau = rng.normal(scale=5.0, size=(2, fb.n))
    z, zd = fb.coordinates(q, v)
    return r, fb, q, v, tau, z, zd, fb.terms(z, zd)


def velocity_map(fb, z):
    """G with v_pinocchio = G z_d for admissible z_d (root twist = vec6(2 x_p* x_p_dot))."""
    n = fb.n
    G = np.zeros((n + 6, n + 8))
    Hx = 2 * dq.hamiplus8(dq.conj(z[n:]))
    G[0:3, n:], G[3:6, n:], G[6:, :n] = Hx[5:8], Hx[1:4], np.eye(n)
    return G


def test_floating_base_terms_match_pinocchio(humanoid):
    r, fb, q, v, _, z, zd, t = humanoid
    m, d = r.model, r.model.createData()
    for k in range(len(q)):
        G = velocity_map(fb, z[k])
        Mp = pin.crba(m, d, q[k])
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        g = pin.computeGeneralizedGravity(m, d, q[k])
        h = pin.rnea(m, d, q[k], v[k], np.zeros(m.nv)) - g
        scale = np.abs(Mp).max()
        assert np.abs(t.M[k] - G.T @ Mp @ G).max() <= 1e-10 * scale
        assert np.abs(t.g[k] - G.T @ g).max() <= 1e-10 * max(1.0, np.abs(g).max())
        # the G_dot z_d term vanishes: vec6(2 x_dot* x_dot) = 0 for admissible x_dot
        assert np.abs(t.C[k] @ zd[k] - G.T @ h).max() <= 1e-10 * max(1.0, np.abs(h).max())
        assert np.linalg.matrix_rank(t.M[k]) == fb.size - 2


def test_floating_base_accelerations_match_pinocchio_aba(humanoid):
    r, fb, q, v, tau, z, zd, _ = humanoid
    m, d = r.model, r.model.createData()
    zdd = fb.forward_dynamics(z, zd, tau)
    for k in range(len(q)):
        a = pin.aba(m, d, q[k], v[k], np.concatenate([np.zeros(6), tau[k]]))
        ref = fb.accelerations(q[k], v[k], a)
        assert np.abs(zdd[k] - ref).max() <= 1e-9 * max(1.0, np.abs(ref).max())


def test_floating_base_uk_equals_lagrange_multipliers(humanoid):
    _, fb, _, _, tau, z, zd, t = humanoid
    gen = np.concatenate([tau, np.zeros((len(z), 8))], axis=1)
    Q = gen - t.g - np.einsum("nij,nj->ni", t.C, zd)
    A, b = fb.constraint(z, zd)
    Ai, bi = fb.constraint(z, zd, independent=True)
    Mt, Qt = fb.augmented(t.M, Q, A, b)
    uk = udwadia_kalaba(Mt, Qt, A, b)
    lm, _ = lagrange_multipliers(Mt, Qt, Ai, bi)
    for k in range(len(z)):
        ref = kkt(t.M[k], Q[k], Ai[k], bi[k])  # singular M, but the KKT matrix is regular
        assert np.abs(uk[k] - ref).max() <= 1e-9 * np.abs(ref).max()
        assert np.abs(lm[k] - ref).max() <= 1e-9 * np.abs(ref).max()


def test_unit_norm_constraint_is_the_derivative_of_the_norm():
    rng = np.random.default_rng(5)
    x = dq.from_axis_angle(rng.normal(size=3), 0.7, rng.normal(size=3))
    x_dot = 0.5 * dq.mul(x, dq.pure6(rng.normal(size=6))) + 0.1 * rng.normal(size=8)  # not admissible
    P, b = unit_norm_constraint(x, x_dot)
    h = 1e-6
    nrm = lambda y: dq.mul(dq.conj(y), y)  # noqa: E731
    fd = (nrm(x + h * x_dot) - nrm(x - h * x_dot)) / (2 * h)
    assert np.allclose(P @ x_dot, fd, atol=1e-8)
    # b = -P(x_dot) x_dot is minus the curvature term: d2/dt2 (x* x) = P(x) x_dd + P(x_dot) x_dot
    x_dd = rng.normal(size=8)
    f = lambda t: nrm(x + t * x_dot + 0.5 * t * t * x_dd)  # noqa: E731
    fdd = (f(1e-4) - 2 * f(0.0) + f(-1e-4)) / 1e-8
    assert np.allclose(fdd, P @ x_dd - b, atol=1e-5)
    Pi, bi = unit_norm_constraint(x, x_dot, independent=True)
    assert Pi.shape == (2, 8) and np.allclose(np.delete(P, [0, 4], axis=0), 0.0, atol=1e-15)


def test_floating_base_needs_a_free_flyer():
    with pytest.raises(WbcvfiError, match="FreeFlyer"):
        FloatingBaseDQGP(load_robot("ur5").model)
