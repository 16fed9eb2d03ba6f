"""The engine's per-step coal path (:meth:`wbcvfi.engine.CoalConstraint.jets`, ``CollisionPairs.terms_arrays``,
``bounded_distances``, the per-t caches of the moving shapes) against independent references:

- the numpy oracle (``CollisionPairs(..., compiled=False)``, its rows checked against closed forms and finite
  differences in ``test_vfi_geometry.py`` / ``test_coal_properties.py``), with the jets written out here from
  the oracle's terms: ḋ = J q̇ + ζ (4.1), d̈₀ = J̇ q̇ + ζ̇ (4.6);
- central finite differences of coal's exact distances along q(s) = q + s q̇, t + s (q̈ = 0);
- central finite differences of a moving shape's pose function, and a fresh shape for the cached poses.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.engine import CoalConstraint
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi import geometry as geo
from wbcvfi.vfi.obstacles import SinusoidalLinearObstacle


def _spinning(t):
    return pin.SE3(pin.rpy.rpyToMatrix(0.2 * t, 0.1, 1.3 * t), np.array([0.45, -0.2, 0.35 + 0.05 * np.sin(2 * t)]))


def _ball():
    return SinusoidalLinearObstacle([0.3, 0.2, 0.7], a=0.1, b=0.2, omega=0.6, axis=[0.0, 0.3, 1.0])


def _environment():
    return [geo.sphere("ball", 0.1, _ball()), geo.box("spinner", [0.1, 0.2, 0.15], _spinning),
            geo.box("block", [0.3, 0.3, 0.1], [0.5, 0.0, 0.05])]


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def _pairs(robot, compiled):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", geo.PairExcludedWarning)
        return geo.CollisionPairs(robot, self_pairs="all", environment=_environment(), compiled=compiled)


def _expected_jets(terms, v, use_residual):
    """[d, ḋ, d̈₀, J] from the oracle's terms, written out: ḋ = J q̇ + ζ, d̈₀ = J̇ q̇ + ζ̇ (ζ, ζ̇ only with the
    residual; first order: ḋ = ζ, d̈₀ = 0)."""
    k, n = terms.J.shape
    out = np.zeros((k, 3 + n))
    out[:, 0], out[:, 3:] = terms.d, terms.J
    r = 1.0 if use_residual else 0.0
    if v is None:
        out[:, 1] = r * terms.zeta
    else:
        out[:, 1] = terms.J @ v + r * terms.zeta
        out[:, 2] = terms.Jdot_qdot + r * terms.zeta_dot
    return out


def test_jets_match_the_numpy_oracle(ur5):
    fast, slow = _pairs(ur5, True), _pairs(ur5, False)
    constraints = {ur: CoalConstraint(f"coal_{ur}", fast, d_safe=0.01, influence=0.07, use_residual=ur)
                   for ur in (True, False)}
    within = 0.01 + 0.07
    rng = np.random.default_rng(21)
    kin, kin_slow = Kinematics(ur5.model), Kinematics(ur5.model)
    times = [0.0, 0.35, 0.35, 0.1, 1.7, 1.7, 0.6, 2.4]  # repeated and backward times: the per-t caches
    used = 0
    for s, t in enumerate(times):
        q = ur5.q0 + rng.uniform(-1.2, 1.2, ur5.nq)
        v = rng.uniform(-2.0, 2.0, ur5.nv)
        for order2 in (True, False):
            vv = v if order2 else None
            kin.update(q, vv, poses=False)
            kin_slow.update(q, vv)
            ref = slow.distance_terms(kin_slow, t=t, second_order=order2, active_within=within)
            for ur, c in constraints.items():
                got = c.jets(kin, t, vv)
                want = _expected_jets(ref, vv, ur)
                # rows past d_safe + influence (switched off by the engine) carry J = 0 and are flagged unused
                k = len(fast.pairs)
                far = (ref.d[:k] > within)[fast.row_pair]  # the rows of the pairs whose exact distance is past it
                np.testing.assert_array_equal(fast.last_active, slow.last_active & ~far)
                np.testing.assert_array_equal(got[far, 1:], 0.0)
                want[far, 1:] = 0.0
                scale = 1.0 + np.abs(want[:, 3:]).max()
                np.testing.assert_allclose(got[:, 0], want[:, 0], atol=1e-13, rtol=0)
                np.testing.assert_allclose(got[:, 3:], want[:, 3:], atol=1e-12 * scale, rtol=0)
                np.testing.assert_allclose(got[:, 1], want[:, 1], atol=1e-11 * scale, rtol=0)
                big = 1.0 + np.abs(want[:, 2]).max()
                np.testing.assert_allclose(got[:, 2], want[:, 2], atol=1e-9 * big, rtol=0)
                assert np.isfinite(got).all()
                assert got.shape == (len(fast.names), 3 + ur5.nv)
            used += int(fast.last_active.sum())
    assert used > 20  # rows with derivatives were compared, not only skipped ones


def test_jets_rates_match_finite_differences(ur5):
    """ḋ and d̈₀ (q̈ = 0) of the witness rows against central differences of coal's exact distances along
    q(s) = q + s q̇, t + s (UR5's joints are revolute: q̈ = 0 on that line). coal's distances are exact to ~1e-14 m
    when separated: h = 1e-6 s for ḋ, 5e-4 s for d̈₀ (at 1e-3 s three of these 38 pairs switch features inside ±h;
    tolerances: the O(h²) truncation of these paths plus that rounding over h, h²)."""
    fast = _pairs(ur5, True)
    c = CoalConstraint("coal", fast, d_safe=0.01)  # no influence: every pair queried
    k = len(fast.pairs)
    rng = np.random.default_rng(4)
    kin = Kinematics(ur5.model)
    checked = 0
    for s in range(6):
        q = ur5.q0 + rng.uniform(-1.0, 1.0, ur5.nq)
        v = rng.uniform(-1.0, 1.0, ur5.nv)
        t = 0.3 + 0.4 * s
        kin.update(q, v, poses=False)
        jets = c.jets(kin, t, v)[:k]
        sep = fast.last.d > 1e-3  # separated pairs (EPA in penetration is accurate to 1e-10 m only)
        d = lambda h: fast.distances(q + h * v, t + h)  # noqa: E731
        h1, h2 = 1e-6, 5e-4
        rate = (d(h1) - d(-h1)) / (2 * h1)
        acc = (d(h2) - 2 * d(0.0) + d(-h2)) / h2**2
        np.testing.assert_allclose(jets[sep, 1], rate[sep], atol=1e-7, rtol=0)
        np.testing.assert_allclose(jets[sep, 2], acc[sep], atol=2e-3, rtol=2e-3)
        checked += int(sep.sum())
    assert checked > 30


def test_bounded_distances_against_exact(ur5):
    """The monitor-only path: coal's exact distance (the oracle's) where the broad-phase bound is within the
    threshold, a lower bound (≤ exact, > threshold) elsewhere, flagged in last_exact."""
    fast, slow = _pairs(ur5, True), _pairs(ur5, False)
    rng = np.random.default_rng(8)
    kin = Kinematics(ur5.model)
    within = 0.05
    bounded = 0
    for s in range(10):
        q = ur5.q0 + rng.uniform(-1.2, 1.2, ur5.nq)
        t = 0.25 * s
        kin.update(q, None, poses=False)
        d = fast.bounded_distances(kin, t, within)
        exact = slow.distances(q, t)
        flag = np.ones(len(d), bool) if fast.last_exact is None else fast.last_exact
        np.testing.assert_allclose(d[flag], exact[flag], atol=1e-13, rtol=0)
        assert (d[~flag] > within).all() and (d[~flag] <= exact[~flag] + 1e-12).all()
        bounded += int((~flag).sum())
    assert bounded > 10


def test_uniform_motion_and_cached_placements():
    ball, spinner, block = _environment()
    h = 1e-5
    for t in (0.0, 0.8, 0.8, 0.2, 2.5):
        v, a, om = ball.uniform_motion(t)
        fresh = geo.sphere("fresh", 0.1, _ball())  # no cache: the pose at t from scratch
        x = lambda s: np.asarray(fresh.placement(s).translation)  # noqa: E731
        np.testing.assert_array_equal(np.asarray(ball.placement(t).translation), x(t))
        np.testing.assert_allclose(v, (x(t + h) - x(t - h)) / (2 * h), atol=1e-9)
        np.testing.assert_allclose(a, (x(t + 1e-3) - 2 * x(t) + x(t - 1e-3)) / 1e-6, atol=1e-5)
        np.testing.assert_array_equal(om, np.zeros(3))
        pts = np.array([[0.1, 0.2, 0.3], [-0.4, 0.0, 1.0]])
        mv, ma, mom = ball.motion(t, pts)
        np.testing.assert_array_equal(mv, np.tile(v, (2, 1)))
        np.testing.assert_array_equal(ma, np.tile(a, (2, 1)))
        assert spinner.uniform_motion(t) is None  # it rotates: per-point motion
        np.testing.assert_allclose(spinner.placement(t).homogeneous, _spinning(t).homogeneous, atol=0)
        assert all(np.array_equal(z, np.zeros(3)) for z in block.uniform_motion(t))


def test_broad_phase_bounds_boxes_and_halfspaces(ur5):
    """The broad phase's lower bounds (numpy and compiled) are ≤ coal's signed distances, in penetration too, and
    against a box or a halfspace tighter than the bounding spheres' (a table under the arm is skipped)."""
    env = [geo.box("table", [0.8, 1.2, 0.05], [0.5, 0.0, -0.03]), geo.halfspace("floor", [0, 0, 1], -0.2),
           geo.box("wall", [0.05, 1.0, 1.0], pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, 0.4), np.array([0.35, 0.1, 0.4]))),
           geo.sphere("ball", 0.1, [0.3, 0.3, 0.5])]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", geo.PairExcludedWarning)
        pairs = geo.CollisionPairs(ur5, self_pairs="all", environment=env)
    rng = np.random.default_rng(12)
    kin = Kinematics(ur5.model)
    box_side = np.isin(np.array([b for _, b in pairs.pairs]), ["table", "wall", "floor"])
    tighter, inside = 0, 0
    for _ in range(30):
        q = ur5.q0 + rng.uniform(-1.5, 1.5, ur5.nq)
        d = pairs.distances(q)
        kin.update(q, None, poses=False)
        pairs._model.update(kin.data)
        R, pos = pairs._model.placements()
        lb = pairs._compiled.lower_bounds(R, pos)
        np.testing.assert_allclose(lb, pairs._broad.lower_bounds(R, pos), atol=1e-12, rtol=0)
        assert (lb <= d + 1e-9).all()
        c = np.einsum("gij,gj->gi", R, pairs._broad.centre) + pos
        g = pairs._model.pair_geoms
        spheres = np.linalg.norm(c[g[:, 0]] - c[g[:, 1]], axis=1) - pairs._broad.rsum
        tighter += int((lb[box_side] > np.where(np.isfinite(spheres), spheres, -np.inf)[box_side] + 1e-6).sum())
        inside += int((d < 0).sum())
    assert tighter > 100 and inside > 0  # the box / halfspace bounds were used, and penetrations checked


def test_jets_with_every_pair_far(ur5):
    """No pair within d_safe + influence: the rows' d are the oracle's (exact or bounds), J = 0, ḋ = d̈₀ = 0."""
    fast, slow = _pairs(ur5, True), _pairs(ur5, False)
    c = CoalConstraint("coal", fast, d_safe=0.0, influence=1e-4)
    kin, kin_slow = Kinematics(ur5.model), Kinematics(ur5.model)
    rng = np.random.default_rng(2)
    far_states = 0
    for s in range(12):
        q, v = ur5.q0 + rng.uniform(-0.3, 0.3, ur5.nq), rng.uniform(-1.0, 1.0, ur5.nv)
        kin.update(q, v, poses=False)
        kin_slow.update(q, v)
        ref = slow.distance_terms(kin_slow, t=0.2 * s, active_within=1e-4)
        got = c.jets(kin, 0.2 * s, v)
        if (ref.d[: len(fast.pairs)] > 1e-4).all():
            far_states += 1
            np.testing.assert_allclose(got[:, 0], ref.d, atol=1e-13, rtol=0)
            np.testing.assert_array_equal(got[:, 1:], 0.0)
            assert not fast.last_active.any()
    assert far_states >= 3  # (the path was exercised)
