"""The compiled DQGP route (wbcvfi.dynamics.gauss_compiled, the default of DQGP): M, C, g and tau
against Pinocchio (rnea, crba, computeCoriolisMatrix, computeGeneralizedGravity), single and batched,
against the numpy routes, on bodiless joints, and with inputs of any layout (one compiled specialisation)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.dynamics import DQGP
from wbcvfi.dynamics import gauss_compiled
from wbcvfi.errors import UnknownNameError

from test_dynamics_gp import _close, pin_reference
from test_dynamics_routes import NAMES, _model, _states


def _coriolis_times_v(m: pin.Model, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """C(q, q_d) q_d from pinocchio.computeCoriolisMatrix (C itself is not unique: only C q_d is compared)."""
    d = m.createData()
    return np.array([pin.computeCoriolisMatrix(m, d, qk, vk) @ vk for qk, vk in zip(q, v)])


@pytest.fixture(scope="module", params=NAMES)
def case(request):
    m, r = _model(request.param)
    q, v, a = _states(m, r, 2 if request.param == "chain50" else 5, seed=11)
    ref = tuple(pin_reference(m, q, v, a)) + (_coriolis_times_v(m, q, v),)
    return request.param, m, DQGP(m), DQGP(m, route="numpy"), (q, v, a), ref


def test_compiled_is_the_default_route(case):
    _, _, dyn, numpy_route, _, _ = case
    assert dyn.route == "compiled" and numpy_route.route == "numpy"
    with pytest.raises(UnknownNameError, match="route"):
        DQGP(case[1], route="fortran")


def test_compiled_route_matches_pinocchio_single_and_batched(case):
    name, m, dyn, _, (q, v, a), (tau, M, g, Cv, Cv_pin) = case
    assert _close(Cv, Cv_pin), name  # the two Pinocchio forms of C q_d agree
    t = dyn.terms(q, v, a)
    assert t.M.shape == (len(q), m.nv, m.nv) and t.tau.shape == (len(q), m.nv)
    assert _close(t.tau, tau) and _close(t.M, M) and _close(t.g, g), name
    assert _close(np.einsum("nij,nj->ni", t.C, v), Cv_pin), name
    for k in range(len(q)):
        s = dyn.terms(q[k], v[k], a[k])
        assert s.M.shape == (m.nv, m.nv) and s.tau.shape == (m.nv,)
        assert _close(s.tau, tau[k]) and _close(s.M, M[k]) and _close(s.g, g[k]), name
        assert _close(s.C @ v[k], Cv_pin[k]), name
        for field in ("M", "C", "g", "tau"):  # one kernel behind both entry points
            assert np.array_equal(getattr(s, field), getattr(t, field)[k]), (name, field)


def test_compiled_route_matches_the_numpy_routes(case):
    """The whole matrix C (not only C q_d) is the same on every route, and so are M, g, tau."""
    name, _, dyn, numpy_route, (q, v, a), _ = case
    t, ref = dyn.terms(q, v, a), numpy_route.terms(q, v, a)
    for field in ("M", "C", "g", "tau"):
        assert _close(getattr(t, field), getattr(ref, field), 1e-12), (name, field)
    s, ref1 = dyn.terms(q[0], v[0]), numpy_route.terms(q[0], v[0])
    assert s.tau is None
    for field in ("M", "C", "g"):
        assert _close(getattr(s, field), getattr(ref1, field), 1e-12), (name, field)
    assert _close(dyn.mass_matrix(q), ref.M, 1e-12) and _close(dyn.gravity(q[0]), ref.g[0], 1e-12)


def test_joints_without_a_body():
    """Massless links: the joint-axis frames carry the Jacobian through joints that have no CoM site."""
    m = pin.Model()
    rng = np.random.default_rng(4)
    parent = 0
    for k, jm in enumerate([pin.JointModelRZ(), pin.JointModelRY(), pin.JointModelPZ(), pin.JointModelRX(),
                            pin.JointModelRY()]):
        parent = m.addJoint(parent, jm, pin.SE3.Random(), f"j{k}")
        if k not in (1, 2):  # joints 1 and 2 carry no body
            m.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Identity())
    dyn = DQGP(m)
    assert len(dyn.bodies.sites) == 3
    q = rng.uniform(-1, 1, size=(4, m.nq))
    v, a = rng.normal(size=(2, 4, m.nv))
    tau, M, g, Cv = pin_reference(m, q, v, a)
    t = dyn.terms(q, v, a)
    assert _close(t.tau, tau) and _close(t.M, M) and _close(t.g, g)
    assert _close(np.einsum("nij,nj->ni", t.C, v), Cv)
    assert _close(dyn.terms(q[1], v[1], a[1]).tau, tau[1])


def test_inputs_of_any_layout_use_one_compiled_specialisation():
    """Strided, read-only, float32 and list inputs are brought to C-contiguous float64 first, so the
    kernels are never compiled again for another array type."""
    m, r = _model("panda")
    dyn = DQGP(m)
    q, v, a = _states(m, r, 6, seed=5)
    ref = dyn.terms(q, v, a)
    dyn.terms(q[0], v[0])
    before = {f: len(getattr(gauss_compiled, f).signatures) for f in ("_terms_one", "_terms_many")}
    Q = np.asfortranarray(q)  # rows of a Fortran array are strided
    ro = q.copy()
    ro.flags.writeable = False
    t = dyn.terms(Q, v, a)
    assert np.array_equal(t.tau, ref.tau)
    assert np.array_equal(dyn.terms(Q[2], v[2], a[2]).tau, ref.tau[2])
    assert np.array_equal(dyn.terms(ro[3], v[3], a[3]).M, ref.M[3])
    assert np.array_equal(dyn.terms(ro, v, a).C, ref.C)
    assert np.array_equal(dyn.terms(list(q[4]), v[4].tolist(), a[4]).g, ref.g[4])
    assert _close(dyn.terms(q.astype(np.float32), v, a).tau, dyn.terms(q.astype(np.float32).astype(float), v, a).tau)
    assert np.array_equal(dyn.mass_matrix(Q[1]), ref.M[1]) and np.array_equal(dyn.gravity(ro), ref.g)
    after = {f: len(getattr(gauss_compiled, f).signatures) for f in ("_terms_one", "_terms_many")}
    assert after == before
