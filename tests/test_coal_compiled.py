"""The compiled coal rows (:mod:`wbcvfi.vfi.geometry_compiled`, the engine's path) against the numpy oracle.

``CollisionPairs(..., compiled=False)`` runs the numpy modules (features, contact rows, witness-point
kinematics of :class:`~wbcvfi.kinematics.Kinematics`), themselves checked against closed forms and central
finite differences in ``test_vfi_geometry.py`` / ``test_coal_properties.py``. Both paths get the same coal
results, so rows, features and contact vertices must agree to rounding, on:

- UR5 self pairs + every environment shape kind (sphere, capsule, cylinder, box, halfspace), static and
  moving (a point obstacle and a spinning box), at random states, first and second order, with and
  without the broad phase;
- UR5's flange against a slightly tilted box face (the near-parallel scene of ``test_coal_closed_loop``):
  faces, edges and the contact rows;
- talos_upper_body's self pairs and a table (the 48-pair scene of ``wbcvfi bench scenes``).
"""

from __future__ import annotations

import warnings
from collections import Counter

import numpy as np
import pinocchio as pin
import pytest

from test_coal_closed_loop import _tilted_box  # the near-parallel scene of that test

from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi import geometry as geo
from wbcvfi.vfi.geometry_shapes import DEFAULT_FD_STEP
from wbcvfi.vfi.obstacles import SinusoidalLinearObstacle


def _pair_of_paths(robot, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", geo.PairExcludedWarning)
        return (_at_pinocchio_placements(geo.CollisionPairs(robot, **options, compiled=True)),
                geo.CollisionPairs(robot, **options, compiled=False))


def _at_pinocchio_placements(pairs):
    """The compiled pairs queried at Pinocchio's geometry placements, as the oracle is, so that both paths get the
    same coal results (the compiled path's own placements, from its DQ pass, equal Pinocchio's to rounding,
    ``test_step_placements.py``; a rounding of the witness points can flip a knife-edge feature class)."""
    m = pairs._model

    def placed(kin, t):
        m.update(pairs._data(kin), t)
        return m.placements()

    pairs._placed = placed
    return pairs


def _compare(fast, slow, kin, t, second_order, within, fd_noise=0.0):
    """``fd_noise`` [m/s²]: the rounding of a shape's acceleration by central differences of its pose
    ((x₊ − 2x + x₋)/h², h = DEFAULT_FD_STEP): points equal to 1e-16 m differ there by ~eps·|x|/h²."""
    a = fast.distance_terms(kin, t=t, second_order=second_order, active_within=within)
    b = slow.distance_terms(kin, t=t, second_order=second_order, active_within=within)
    np.testing.assert_array_equal(fast.last_active, slow.last_active)
    scale = 1.0 + np.abs(b.J).max()
    np.testing.assert_allclose(a.d, b.d, atol=1e-13, rtol=0)
    np.testing.assert_allclose(a.J, b.J, atol=1e-12 * scale, rtol=0)
    np.testing.assert_allclose(a.zeta, b.zeta, atol=1e-11, rtol=0)
    if second_order:
        big = 1.0 + np.abs(b.Jdot_qdot).max() + np.abs(b.zeta_dot).max()
        np.testing.assert_allclose(a.Jdot_qdot, b.Jdot_qdot, atol=1e-9 * big, rtol=0)
        np.testing.assert_allclose(a.zeta_dot, b.zeta_dot, atol=1e-9 * big + fd_noise, rtol=0)
        k = len(fast.pairs)  # (pairs skipped by the broad phase have no witnesses on the compiled path: no features)
        used = np.flatnonzero(slow.last_active[:k])
        assert [fast.last_features[i] for i in used] == [slow.last_features[i] for i in used]
    ca, cb = fast.last_contacts, slow.last_contacts
    assert [r for r, _ in ca] == [r for r, _ in cb]
    for (_, va), (_, vb) in zip(ca, cb):
        assert va.vertex_side == vb.vertex_side
        np.testing.assert_allclose(va.point, vb.point, atol=1e-13)
        assert va.gap == pytest.approx(vb.gap, abs=1e-13)
    return slow


#: eps · 1 m / h² with h = 1e-4 s, times 8 (four rounded terms, |x| < 1 m): the FD rounding of the spinner
FD_NOISE = 8 * np.finfo(float).eps / DEFAULT_FD_STEP**2


def _spinning(t):
    return pin.SE3(pin.rpy.rpyToMatrix(0.2 * t, 0.1, 1.3 * t), np.array([0.45, -0.2, 0.35 + 0.05 * np.sin(2 * t)]))


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def test_every_shape_kind_static_and_moving(ur5):
    ball = SinusoidalLinearObstacle([0.3, 0.2, 0.7], a=0.1, b=0.2, omega=0.6, axis=[0.0, 0.3, 1.0])
    env = [geo.sphere("ball", 0.1, ball), geo.box("spinner", [0.1, 0.2, 0.15], _spinning),
           geo.capsule("pole", 0.04, 0.5, pin.SE3(pin.rpy.rpyToMatrix(0.3, 0.0, 0.0), np.array([0.4, 0.3, 0.3]))),
           geo.cylinder("can", 0.05, 0.2, [0.2, -0.45, 0.2]), geo.box("block", [0.3, 0.3, 0.1], [0.5, 0.0, 0.05]),
           geo.halfspace("floor", [0, 0, 1], 0.0, pose=[0, 0, 0.0])]
    fast, slow = _pair_of_paths(ur5, self_pairs="all", environment=env)
    rng = np.random.default_rng(3)
    kin = Kinematics(ur5.model)
    kinds = Counter()
    for s in range(40):
        q = ur5.q0 + rng.uniform(-1.2, 1.2, ur5.nq)
        v = rng.uniform(-2.0, 2.0, ur5.nv)
        t = 0.1 * s
        kin.update(q, v)
        for second_order, within in ((True, None), (True, 0.08), (False, None), (False, 0.08)):
            _compare(fast, slow, kin, t, second_order, within, fd_noise=FD_NOISE)
        fast.distance_terms(kin, t=t)
        kinds.update(k for pair in fast.last_features for k in pair)
    assert {"centre", "line", "vertex", "plane"} <= set(kinds), kinds


def test_near_parallel_faces_and_contact_rows(ur5):
    q0 = np.array([0.3, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
    data = ur5.model.createData()
    pin.framesForwardKinematics(ur5.model, data, q0)
    axis = data.oMf[ur5.frame_id("tool0")].rotation[:, 2]
    used, kinds = 0, Counter()
    for tilt in ((0.0, 0.0), (0.3, -0.2), (2.0, 1.0)):
        table = _tilted_box(ur5, q0, ["wrist_3_link_0", "ee_link_0"], axis, tilt, 0.004, "table")
        fast, slow = _pair_of_paths(ur5, self_pairs="all", environment=[table], environment_pairs=[
            (["forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link", "ee_link"], ["table"])])
        rng = np.random.default_rng(11)
        kin = Kinematics(ur5.model)
        for s in range(12):
            q = q0 + (0.0 if s == 0 else 1e-3) * rng.standard_normal(ur5.nq)
            kin.update(q, rng.uniform(-0.5, 0.5, ur5.nv))
            for second_order, within in ((True, None), (True, 0.05), (False, 0.05)):
                _compare(fast, slow, kin, 0.0, second_order, within)
            fast.distance_terms(kin)
            used += len(fast.last_contacts)
            kinds.update(k for pair in fast.last_features for k in pair)
    assert used > 20  # the contact rows are exercised
    assert {"face", "vertex"} <= set(kinds), kinds


@pytest.mark.slow
def test_talos_upper_body_48_pairs():
    robot = load_robot("talos_upper_body")
    table = geo.box("table", [0.8, 1.2, 0.05], [0.55, 0.0, 0.72])
    fast, slow = _pair_of_paths(robot, self_pairs="all", environment=[table])
    rng = np.random.default_rng(5)
    kin = Kinematics(robot.model)
    for _ in range(15):
        q = np.clip(robot.q0 + 0.6 * rng.uniform(-0.5, 0.5, robot.nq), robot.model.lowerPositionLimit,
                    robot.model.upperPositionLimit)  # (numpy's seeded generator: the same states every run)
        kin.update(q, rng.uniform(-1.0, 1.0, robot.nv))
        for second_order, within in ((True, 0.06), (False, 0.06), (True, None)):
            _compare(fast, slow, kin, 0.0, second_order, within)


def test_symmetric_pseudo_inverse_against_numpy():
    """κ's 4×4 minimum-norm solve: the Jacobi pseudo-inverse against numpy.linalg.pinv (same cut-off), on
    GᵀG of random tangent bases with zero-padded, parallel and generic columns, and against the four
    Moore-Penrose conditions (M X M = M, X M X = X, M X and X M symmetric).

    Tolerance: both are rounded results of an ill-conditioned problem when parallel edges leave a small retained
    eigenvalue (entries of M⁺ ~ 2e4 here), so they may differ by the pseudo-inverse's forward error,
    ~ eps · cond(M) · ‖M⁺‖ with cond over the retained spectrum (a 3.7e-10 entry against an exact 0 on this
    machine's LAPACK); the bound below is 100 times that, i.e. 1e-14 relative for well-conditioned M."""
    from wbcvfi.vfi.geometry_compiled_rows import _pinv_sym

    rng = np.random.default_rng(0)
    out = np.empty((4, 4))
    for case in range(300):
        G = np.zeros((3, 4))
        q1, _ = np.linalg.qr(rng.standard_normal((3, 2)))
        q2, _ = np.linalg.qr(rng.standard_normal((3, 2)))
        G[:, :2], G[:, 2:] = q1, q2
        if case % 3 == 0:
            G[:, 1] = 0.0  # an edge (one tangent column)
        if case % 5 == 0:
            G[:, 3] = 0.0
        if case % 7 == 0:
            G[:, 2] = G[:, 0]  # parallel edges
        M = G.T @ G
        _pinv_sym(M, 1e-10, out)
        ref = np.linalg.pinv(M, rcond=1e-10)
        lam = np.abs(np.linalg.eigvalsh(M))
        kept = lam[lam > 1e-10 * lam.max()]
        scale = np.abs(ref).max()
        tol = 100 * np.finfo(float).eps * (kept.max() / kept.min()) * scale
        np.testing.assert_allclose(out, ref, rtol=0, atol=tol)
        X = out
        for lhs, rhs, size in ((M @ X @ M, M, np.abs(M).max()), (X @ M @ X, X, scale),
                               (M @ X, (M @ X).T, 1.0), (X @ M, (X @ M).T, 1.0)):
            np.testing.assert_allclose(lhs, rhs, rtol=0, atol=tol / scale * size + 1e-13 * size)


def test_far_pairs_bounded_in_the_step_exact_in_the_logs():
    """The engine monitors a coal pair beyond d_safe + influence by its bounding-sphere lower bound (flagged,
    no exact query in the step); the runner's logs carry coal's exact distance of every pair at every step."""
    from wbcvfi.runner.config import expand_cases, load_experiment
    from wbcvfi.runner.loop import run_case
    from wbcvfi.runner.scene import build_scene

    path = "experiments/sovfi_dynamic_obstacle.yaml"
    cfg = expand_cases(load_experiment(path), file=path)["sovfi"]
    cfg["time"]["duration"] = 0.1
    res = run_case(cfg, progress=None)
    scene = build_scene(cfg)
    coal_cs = [c for c in scene.constraints if hasattr(c, "exact_monitor")]
    sig = res.signals
    kin = Kinematics(scene.robot.model)
    bounded = 0
    for k in range(0, len(sig["t"]), 10):
        q, t = sig["q"][k], float(sig["t"][k])
        kin.update(q)
        for c in coal_cs:
            exact = c.pairs.distances(kin, t)
            logged = np.array([sig[f"dist:{nm}"][k] for nm in c.names])
            np.testing.assert_allclose(logged, exact, atol=1e-9)
            d = c.pairs.bounded_distances(kin, t, c.d_safe + c.influence)
            far = ~c.pairs.last_exact
            bounded += int(far.sum())
            assert np.all(d[far] <= exact[far] + 1e-12) and np.all(d[far] > c.d_safe + c.influence)
            np.testing.assert_allclose(d[~far], exact[~far], atol=1e-12)
    assert bounded > 0  # the scene has far pairs


#: talos_upper_body with the left wrist's force-torque sensor deep inside the left thigh's hull: coal's GJK/EPA
#: returns d = -1.797e308 for this pair here, with GJK's bounding-box initial guess (the project's, see
#: geometry_model.initial_guess) and with the fixed default guess alike (a random state near the first one,
#: found by test_talos_upper_body_48_pairs, where coal converges with the bounding-box guess)
COAL_FAILS_Q = [float.fromhex(x) for x in (  # exact bits: a last-bit change can let coal converge
    "0x1.53da747d7bda4p-7", "-0x1.ba320b34d79cap-3", "0x1.a793a4ce4746ap-2", "0x1.1896af0811a97p-6",
    "0x1.89ee219321353p-3", "-0x1.96317ebc459bfp-5", "-0x1.1b0c2dc6d9e30p-3", "-0x1.0384938cc07c0p-8",
    "0x1.44b2e0f77910ep-3")]
COAL_FAILS_PAIR = ("leg_left_3_link_0", "wrist_left_ft_tool_link_0")


def test_failed_coal_query_gives_a_finite_named_row():
    """A pair coal cannot measure (a failed query in deep penetration) keeps a finite, active row from the
    bounding spheres (d = their lower bound, n along the centre line), named in a CoalQueryWarning and in
    last_failed, flagged not exact in the monitors; both paths agree and the engine's command is finite."""
    from wbcvfi.engine import CoalConstraint, Controller, PositionTask

    robot = load_robot("talos_upper_body")
    q, v = np.array(COAL_FAILS_Q), np.linspace(-0.5, 0.5, robot.nv)
    fast, slow = _pair_of_paths(robot, self_pairs=[COAL_FAILS_PAIR])
    kin = Kinematics(robot.model).update(q, v)
    assert not abs(fast._model.compute(kin.data)[0][0]) < 1e6  # coal itself fails here (the premise)
    with pytest.warns(geo.CoalQueryWarning, match="wrist_left_ft_tool_link_0"):
        _compare(fast, slow, kin, 0.0, True, 0.06)
    T = fast.distance_terms(kin, 0.0, True, 0.06)
    assert fast.last_failed == ["coal:leg_left_3_link_0|wrist_left_ft_tool_link_0"]
    assert np.isfinite(T.d).all() and np.isfinite(T.J).all() and np.isfinite(T.Jdot_qdot).all()
    assert fast.last_active[0] and np.abs(T.J[0]).max() > 0.01 and T.d[0] < 0  # an active row pushing apart
    d = fast.bounded_distances(kin, 0.0, 0.06)
    assert np.isfinite(d).all() and not fast.last_exact[0]
    ctrl = Controller(robot, mode="torque", task=PositionTask("gripper_left_base_link", [0.3, 0.3, 0.9]),
                      constraints=[CoalConstraint("self", fast, d_safe=0.01, influence=0.05)], kp=10.0, kd=7.0)
    tau = ctrl.step(q, v, 0.0)
    assert np.isfinite(tau).all()
    mon = ctrl.last_monitors[0]
    assert mon.exact is not None and not mon.exact[0] and mon.violation[0] > 0  # reported, not hidden
