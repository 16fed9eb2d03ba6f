"""DQGP (Algorithm 5.1), Gibbs-Appell and Kane routes against Pinocchio (RNEA, CRBA, gravity, ABA)
and finite differences; the three routes against each other (the issue asks for equal M, C, tau)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.dynamics import DQGP, GibbsAppell, Kane
from wbcvfi.robots import load_robot

ROBOTS = {
    "ur5": 4, "panda": 4, "talos_upper_body": 3, "talos_bimanual": 3, "talos_tree": 2,
    "chain50": 2, "mobile_holonomic_ur5": 3, "mobile_diffdrive_ur5": 3,
}


def get_robot(name: str):
    """(model, sampler) for a fixed-base test robot; ``talos_tree`` is Talos with its root locked."""
    if name == "talos_tree":
        r = load_robot("talos")
        return pin.buildReducedModel(r.model, [1], r.q0), None
    r = load_robot("chain", n=50) if name == "chain50" else load_robot(name)
    return r.model, r


def samples(name: str, model: pin.Model, robot, seed: int = 0):
    rng = np.random.default_rng(seed)
    count = ROBOTS[name]
    if robot is not None:
        q = np.stack([robot.random_configuration(rng) for _ in range(count)])
    else:
        q = np.stack([pin.randomConfiguration(model) for _ in range(count)])
    return q, rng.normal(size=(count, model.nv)), rng.normal(size=(count, model.nv))


def pin_reference(m: pin.Model, q, v, a):
    d = m.createData()
    tau, M, g, Cv = [], [], [], []
    for qk, vk, ak in zip(q, v, a):
        tau.append(pin.rnea(m, d, qk, vk, ak))
        Mk = pin.crba(m, d, qk)
        M.append(np.triu(Mk) + np.triu(Mk, 1).T)
        g.append(pin.computeGeneralizedGravity(m, d, qk).copy())
        Cv.append(pin.rnea(m, d, qk, vk, np.zeros(m.nv)) - g[-1])
    return map(np.array, (tau, M, g, Cv))


@pytest.fixture(scope="module", params=list(ROBOTS))
def case(request):
    m, r = get_robot(request.param)
    q, v, a = samples(request.param, m, r)
    return request.param, m, (q, v, a), DQGP(m).terms(q, v, a)


def _close(x, ref, rtol=1e-10):
    scale = max(1.0, float(np.abs(ref).max()))
    return np.abs(x - ref).max() <= rtol * scale


def test_dqgp_matches_pinocchio(case):
    name, m, (q, v, a), t = case
    tau, M, g, Cv = pin_reference(m, q, v, a)
    assert _close(t.tau, tau), name
    assert _close(t.M, M), name
    assert _close(t.g, g), name
    assert _close(np.einsum("nij,nj->ni", t.C, v), Cv), name


@pytest.mark.parametrize("route", [GibbsAppell, Kane])
def test_gibbs_appell_and_kane_match_gplc(case, route):
    name, m, (q, v, a), t = case
    other = route(m).terms(q, v, a)
    for field in ("M", "C", "g", "tau"):
        assert _close(getattr(other, field), getattr(t, field)), (name, route.__name__, field)


def test_kane_inverse_dynamics_matches_rnea(case):
    name, m, (q, v, a), _ = case
    tau, *_ = pin_reference(m, q, v, a)
    assert _close(Kane(m).inverse_dynamics(q, v, a), tau), name


def test_mass_matrix_symmetric_positive_definite(case):
    _, _, _, t = case
    assert np.allclose(t.M, np.swapaxes(t.M, -1, -2), atol=1e-12)
    assert np.all(np.linalg.eigvalsh(t.M) > 0)


def test_skew_symmetry_of_half_mdot_minus_c(case):
    """u^T (M_dot/2 - C) u = 0 (5.21) for any u, with M_dot by central differences along q_dot."""
    name, m, (q, v, a), t = case
    dyn = DQGP(m)
    h = 1e-6
    rng = np.random.default_rng(1)
    for k in range(min(2, len(q))):
        qp, qm = pin.integrate(m, q[k], h * v[k]), pin.integrate(m, q[k], -h * v[k])
        M_dot = (dyn.mass_matrix(qp) - dyn.mass_matrix(qm)) / (2 * h)
        Aop = 0.5 * M_dot - t.C[k]
        scale = max(1.0, np.abs(M_dot).max())
        assert np.abs(Aop + Aop.T).max() <= 1e-6 * scale, name
        u = rng.normal(size=m.nv)
        assert abs(u @ Aop @ u) <= 1e-6 * scale * (u @ u), name


def test_gibbs_function_gradient_and_hessian_by_differences(case):
    """dS/dq_dd = M q_dd + C q_d and d2S/dq_dd2 = M, by central differences (exact for a quadratic)."""
    name, m, (q, v, a), t = case
    ga = GibbsAppell(m)
    n, h = m.nv, 0.5
    E = np.eye(n) * h
    qs, vs = np.repeat(q[:1], 2 * n + 1, axis=0), np.repeat(v[:1], 2 * n + 1, axis=0)
    acc = np.concatenate([a[:1] + E, a[:1] - E, a[:1]])
    S = ga.gibbs_function(qs, vs, acc)
    grad = (S[:n] - S[n:2 * n]) / (2 * h)
    hess_diag = (S[:n] + S[n:2 * n] - 2 * S[-1]) / h**2
    ref = t.M[0] @ a[0] + t.C[0] @ v[0]
    assert _close(grad, ref, 1e-8), name
    assert _close(hess_diag, np.diag(t.M[0]), 1e-8), name


def test_forward_dynamics_matches_aba_and_single_sample_api():
    m, r = get_robot("panda")
    dyn = DQGP(m)
    d = m.createData()
    q, v, a = samples("panda", m, r, seed=3)
    tau = np.array([pin.rnea(m, d, *s) for s in zip(q, v, a)])
    qdd = dyn.forward_dynamics(q, v, tau)
    ref = np.array([pin.aba(m, d, *s) for s in zip(q, v, tau)])
    assert _close(qdd, ref, 1e-9)
    # single samples give unbatched results of the same values
    assert dyn.inverse_dynamics(q[0], v[0], a[0]).shape == (m.nv,)
    assert _close(dyn.inverse_dynamics(q[0], v[0], a[0]), tau[0])
    Mu = pin.crba(m, d, q[0])
    assert _close(dyn.mass_matrix(q[0]), np.triu(Mu) + np.triu(Mu, 1).T)
    assert _close(dyn.gravity(q), np.array([pin.computeGeneralizedGravity(m, d, qk) for qk in q]))


def test_chunked_batches_match_pinocchio():
    """More samples than one chunk: the concatenation over chunks keeps every sample right."""
    m, r = get_robot("ur5")
    dyn = DQGP(m, chunk=7)
    rng = np.random.default_rng(5)
    q = np.stack([r.random_configuration(rng) for _ in range(30)])
    v, a = rng.normal(size=(30, 6)), rng.normal(size=(30, 6))
    tau, M, g, _ = pin_reference(m, q, v, a)
    t = dyn.terms(q, v, a)
    assert _close(t.tau, tau) and _close(t.M, M) and _close(t.g, g)
