"""The DQGP evaluation routes (compiled and numpy, each single-sample and batched; the reference direct
form) against Pinocchio and against each other, the joint-axis-frame factors they share, and the
single-sample input handling."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import wbcvfi.dq as dq
from wbcvfi.dynamics import DQGP
from wbcvfi.dynamics.gauss import _SINGLE_BELOW, ROUTES
from wbcvfi.errors import ShapeError
from wbcvfi.kinematics.batch import BatchKinematics, com_sites
from wbcvfi.kinematics.batch_factors import JointFactors, swap_transpose
from wbcvfi.kinematics.batch_tensors import inverse_adjoint6

from test_dynamics_batch import mixed_model
from test_dynamics_gp import ROBOTS, _close, get_robot, pin_reference

NAMES = list(ROBOTS) + ["mixed"]


def _model(name: str):
    if name == "mixed":
        return mixed_model(), None
    return get_robot(name)


def _states(m: pin.Model, robot, count: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    if robot is not None:
        q = np.stack([robot.random_configuration(rng) for _ in range(count)])
    else:
        q = np.stack([pin.randomConfiguration(m, -np.ones(m.nq), np.ones(m.nq)) for _ in range(count)])
    return q, rng.normal(size=(count, m.nv)), rng.normal(size=(count, m.nv))


@pytest.fixture(scope="module", params=[(name, route) for route in ROUTES for name in NAMES],
                ids=lambda p: f"{p[0]}-{p[1]}")
def case(request):
    name, route = request.param
    m, r = _model(name)
    dyn = DQGP(m, chunk=8, route=route)
    count = 3 if name == "chain50" else 2 * _SINGLE_BELOW + 11  # several chunks of 8
    q, v, a = _states(m, r, count)
    return f"{name} ({route})", m, dyn, (q, v, a), tuple(pin_reference(m, q, v, a))


def test_batched_route_matches_pinocchio_and_reference_form(case):
    name, m, dyn, (q, v, a), (tau, M, g, Cv) = case
    t = dyn.terms(q, v, a)
    assert _close(t.tau, tau) and _close(t.M, M) and _close(t.g, g), name
    assert _close(np.einsum("nij,nj->ni", t.C, v), Cv), name
    ref = dyn._reference_terms(q, v, a)  # the direct form: C as a matrix, not only C q_d
    for field in ("M", "C", "g", "tau"):
        assert _close(getattr(t, field), getattr(ref, field)), (name, field)


def test_single_sample_route_matches_pinocchio_and_batched_route(case):
    name, m, dyn, (q, v, a), (tau, M, g, Cv) = case
    batched = dyn.terms(q, v, a)
    for k in range(min(len(q), 4)):
        t = dyn.terms(q[k], v[k], a[k])
        assert t.M.shape == (m.nv, m.nv) and t.tau.shape == (m.nv,)
        assert _close(t.tau, tau[k]) and _close(t.M, M[k]) and _close(t.g, g[k]), name
        assert _close(t.C @ v[k], Cv[k]), name
        for field in ("M", "C", "g", "tau"):
            assert _close(getattr(t, field), getattr(batched, field)[k], 1e-12), (name, field)
        t2 = dyn.terms(q[k], v[k])
        assert t2.tau is None and _close(t2.C, t.C, 1e-14) and _close(t2.M, t.M, 1e-14)


def test_mass_matrix_and_gravity_on_both_routes(case):
    name, m, dyn, (q, v, a), (tau, M, g, Cv) = case
    assert _close(dyn.mass_matrix(q), M) and _close(dyn.gravity(q), g), name
    assert _close(dyn.mass_matrix(q[0]), M[0]) and _close(dyn.gravity(q[0]), g[0]), name


@pytest.mark.parametrize("name", ["panda", "talos_tree", "mixed"])
def test_joint_axis_frames_reproduce_the_site_poses_and_local_adjoints(name):
    m, r = _model(name)
    bk = BatchKinematics(m)
    sites = com_sites(m)
    F = JointFactors(bk, sites)
    q, _, _ = _states(m, r, 3, seed=2)
    theta = F.angles(q)
    Ad = F.local_adjoint(theta)  # (N, n, 6, 6) from the (1, cos, sin) coefficient form
    X = np.zeros((len(q), F.n, 8))
    for c in range(F.n):  # re-build the joint-axis frames from the DQ factors and exp(theta k / 2)
        A = dq.mul(dq.conj(F.rotations[F.parent[c]]) if F.parent[c] >= 0 else dq.identity(),
                   dq.mul(dq.from_se3(m.jointPlacements[int(F.joints[c])]), F.rotations[c]))
        if F.revolute[c]:
            E = np.zeros((len(q), 8))
            E[:, 0], E[:, 3] = np.cos(theta[:, c] / 2), np.sin(theta[:, c] / 2)
        else:
            E = np.zeros((len(q), 8))
            E[:, 0], E[:, 7] = 1.0, theta[:, c] / 2
        L = dq.mul(A, E)
        assert np.allclose(Ad[:, c], inverse_adjoint6(L), atol=1e-12)
        X[:, c] = L if F.parent[c] < 0 else dq.mul(X[:, F.parent[c]], L)
    x_sites = dq.mul(X[:, F.site_joint], dq.mul(dq.conj(F.rotations[F.site_joint]), np.array([s.placement for s in sites])))
    ref = bk.poses(q, sites)
    sign = np.sign(np.sum(x_sites * ref, axis=-1, keepdims=True))
    assert np.allclose(x_sites * sign, ref, atol=1e-12)
    assert np.allclose(F.site_adjoint, swap_transpose(swap_transpose(F.site_adjoint)))


@pytest.mark.parametrize("route", ROUTES)
def test_single_sample_inputs_are_validated_like_batches(route):
    m, r = get_robot("panda")
    dyn = DQGP(m, route=route)
    q, v, a = _states(m, r, 1)
    ref = dyn.terms(q, v, a)
    t = dyn.terms(list(q[0]), v[0].tolist(), a[0])  # sequences
    assert _close(t.tau, ref.tau[0])
    t = dyn.terms(q[0].astype(np.float32), v[0], a[0].astype(np.float32))  # other dtypes are converted
    assert _close(t.tau, dyn.terms(q[0].astype(np.float32).astype(float), v[0],
                                   a[0].astype(np.float32).astype(float)).tau)
    for bad in ("q", "v", "a"):
        args = {"q": q[0].copy(), "v": v[0].copy(), "a": a[0].copy()}
        args[bad][3] = np.nan
        with pytest.raises(ShapeError, match=f"{bad} contains NaN"):
            dyn.terms(args["q"], args["v"], args["a"])
        args[bad][3] = np.inf
        with pytest.raises(ShapeError, match=f"{bad} contains NaN"):
            dyn.terms(args["q"], args["v"], args["a"])
    with pytest.raises(ShapeError, match="shape"):
        dyn.terms(q[0, :5], v[0], a[0])
    with pytest.raises(ShapeError, match="same N"):
        dyn.terms(q[0], v, a)
    big = np.full(m.nv, 1e308)  # finite values whose sum overflows are still accepted
    with np.errstate(over="ignore", invalid="ignore"):
        assert dyn.terms(q[0], v[0], big).tau.shape == (m.nv,)
    empty = dyn.terms(np.zeros((0, m.nq)), np.zeros((0, m.nv)), np.zeros((0, m.nv)))
    assert empty.M.shape == (0, m.nv, m.nv) and empty.tau.shape == (0, m.nv)


@pytest.mark.parametrize("route", ROUTES)
@pytest.mark.parametrize("gravity", [[0.0, 0.0, -9.81], [1.5, -2.0, -9.3], [0.0, 0.0, 0.0], [0.0, 9.81, 0.0]])
def test_routes_with_any_gravity_vector(gravity, route):
    """g along an axis, tilted, zero: the single-sample routes (the numpy one has two gravity-column
    forms) and the batched ones."""
    m, r = get_robot("ur5")
    m = m.copy()
    m.gravity.linear = np.array(gravity)
    dyn = DQGP(m, route=route)
    q, v, a = _states(m, r, 2 * _SINGLE_BELOW + 2, seed=7)
    tau, M, g, Cv = pin_reference(m, q, v, a)
    t = dyn.terms(q, v, a)
    assert _close(t.tau, tau) and _close(t.g, g)
    for k in range(2):
        s = dyn.terms(q[k], v[k], a[k])
        assert _close(s.tau, tau[k]) and _close(s.g, g[k]) and _close(s.M, M[k])
