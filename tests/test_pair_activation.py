"""coal pair activation (PairModel._activate): a few changed pairs are switched one by one, many by the whole
map; either way Pinocchio's GeometryData holds exactly the requested pairs, computeDistances leaves the other
pairs' results untouched, and the active pairs' distances are those of a GeometryData whose activation was set by
the whole map (pinocchio.setActiveCollisionPairs)."""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi import geometry as geo
from wbcvfi.vfi.geometry_model import _TOGGLE_MAX


@pytest.fixture(scope="module")
def pairs():
    robot = load_robot("talos_upper_body")
    table = geo.box("table", [0.8, 1.2, 0.05], [0.55, 0.0, 0.72])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (pairs intersecting at q0 are left out, and named, by CollisionPairs)
        p = geo.CollisionPairs(robot, self_pairs=[(["base_link", "torso_1_link", "torso_2_link"],
                                                   ["arm_left_*", "wrist_left_*", "gripper_left_*"])],
                               environment=[table], environment_pairs=[(["arm_left_*"], ["table"])])
    assert len(p.pairs) > _TOGGLE_MAX + 5  # (room for both paths)
    return robot, p


def _masks(rng, k):
    """Masks whose change from the one before is small (≤ 3 pairs), large (all flipped), or none."""
    m = np.ones(k, bool)
    for step in range(60):
        kind = step % 4
        if kind == 0:
            m = m.copy()
            m[rng.choice(k, size=int(rng.integers(1, 4)), replace=False)] ^= True
        elif kind == 1:
            m = ~m
        elif kind == 2:
            m = rng.random(k) < 0.5
        yield m.copy()


def test_the_activation_holds_exactly_the_requested_pairs(pairs):
    robot, p = pairs
    m = p._model
    k = len(m._results)
    rng = np.random.default_rng(11)
    data = robot.model.createData()
    oracle = pin.GeometryData(m.gm)
    for req, src in zip(oracle.distanceRequests, m.gd.distanceRequests):  # (the same query settings)
        req.gjk_tolerance, req.epa_tolerance = src.gjk_tolerance, src.epa_tolerance
        req.gjk_initial_guess, req.enable_signed_distance = src.gjk_initial_guess, src.enable_signed_distance
    for step, mask in enumerate(_masks(rng, k)):
        m._activate(mask)
        assert list(m.gd.activeCollisionPairs) == mask.tolist(), step
        assert np.array_equal(m.mask, mask)
        if step % 6 == 0:  # the queries: the same distances as the whole-map activation of a fresh GeometryData
            q = robot.random_configuration(step)
            pin.forwardKinematics(robot.model, data, q)
            pin.updateGeometryPlacements(robot.model, data, m.gm, m.gd)
            pin.updateGeometryPlacements(robot.model, data, m.gm, oracle)
            M = np.zeros((m._ngeom, m._ngeom), bool)
            M[m._upper[mask, 0], m._upper[mask, 1]] = True
            oracle.setActiveCollisionPairs(m.gm, M, True)
            before = [r.min_distance for r in m.gd.distanceResults]
            pin.computeDistances(m.gm, m.gd)
            pin.computeDistances(m.gm, oracle)
            after = [r.min_distance for r in m.gd.distanceResults]
            assert all(a == b for a, b, on in zip(after, before, mask) if not on), step  # not queried: untouched
            got = [r.min_distance for r, on in zip(m.gd.distanceResults, mask) if on]
            want = [r.min_distance for r, on in zip(oracle.distanceResults, mask) if on]
            # (GJK at tolerance 1e-9 m from a different history of support hints: 1.1e-9 m measured)
            assert np.allclose(got, want, rtol=0.0, atol=1e-8), (step, np.max(np.abs(np.subtract(got, want))))


def test_exact_distances_for_the_logs_leave_the_steps_activation(pairs):
    """CollisionPairs.exact_distances (the logs' query of far pairs, between control steps) queries its pairs and
    then restores the activation the step left, so that the next step sends none."""
    robot, p = pairs
    m = p._model
    k = len(m._results)
    rng = np.random.default_rng(5)
    kin = Kinematics(robot.model)
    for trial in range(6):
        q = robot.random_configuration(100 + trial)
        kin.update(q)
        step_mask = rng.random(k) < 0.3
        m._activate(step_mask)
        idx = np.flatnonzero(rng.random(k) < 0.5)
        d = p.exact_distances(kin, 0.0, idx)
        assert list(m.gd.activeCollisionPairs) == step_mask.tolist() and np.array_equal(m.mask, step_mask), trial
        everything = p.distances(kin, 0.0)  # (every pair queried: the reference)
        assert np.allclose(d, everything[idx], rtol=0.0, atol=1e-8), trial  # (GJK tolerance 1e-9 m, see above)
