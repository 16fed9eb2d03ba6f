"""The engine's fused per-step coal path (:class:`wbcvfi.vfi.geometry_step.CoalStep`, ``CollisionPairs.step_jets``)
and the zero-copy views it reads (:mod:`wbcvfi.vfi.geometry_raw`), against independent references:

- the views against Pinocchio's bindings: ``oMg[i].homogeneous`` after ``pin.updateGeometryPlacements`` and
  ``distanceResults[i].min_distance / getNearestPoint1() / normal`` after ``pin.computeDistances``, bit for bit,
  on a fixed-base robot (UR5) and a free-flyer humanoid (Talos);
- the fused jets against the general compiled path ``row_jets(*terms_arrays(...))`` (itself checked against the
  numpy oracle and finite differences in ``test_coal_compiled.py`` / ``test_coal_engine_fast.py``), bit for bit,
  with the same ``last_*`` state, on two identical scenes driven by the same calls (coal's results depend
  slightly on the query before, so each path keeps its own history).
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.engine import CoalConstraint
from wbcvfi.engine.items import row_jets
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi import geometry as geo
from wbcvfi.vfi.geometry_raw import placement_view, result_view, unpack_placements
from wbcvfi.vfi.obstacles import SinusoidalLinearObstacle


def _translating_environment():
    ball = SinusoidalLinearObstacle([0.3, 0.2, 0.7], a=0.1, b=0.2, omega=0.6, axis=[0.0, 0.3, 1.0])
    return [geo.sphere("ball", 0.1, ball), geo.box("block", [0.3, 0.3, 0.1], [0.5, 0.0, 0.05]),
            geo.halfspace("floor", [0.0, 0.0, 1.0], -0.3)]


def _pairs(robot, environment, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", geo.PairExcludedWarning)
        return geo.CollisionPairs(robot, self_pairs="all", environment=environment, **kw)


def _random_q(robot, rng, scale):
    """The joints around q0 (a free flyer's base pose kept: its joints start after the 7 base coordinates)."""
    q = robot.q0.copy()
    j = 0 if robot.model.nq == robot.model.nv else 7
    q[j:] += rng.uniform(-scale, scale, robot.nq - j)
    return np.clip(q, robot.model.lowerPositionLimit, robot.model.upperPositionLimit)


@pytest.fixture(scope="module", params=["ur5", "talos"])
def robot(request):
    return load_robot(request.param)


def test_views_match_the_bindings(robot):
    """Placements and results read through the views equal the bindings' values exactly."""
    pairs = _pairs(robot, _translating_environment())
    m = pairs._model
    view, res = placement_view(m.gd), result_view(m.gd)
    assert view is not None and res is not None  # (this Pinocchio / coal: the views are available)
    raw, cd, cn, cp = res
    rng = np.random.default_rng(3)
    data = robot.model.createData()
    compared = 0
    for s in range(6):
        q = _random_q(robot, rng, 0.8)
        pin.forwardKinematics(robot.model, data, q)
        m.update(data, 0.3 * s)
        R, pos = unpack_placements(view)
        for g, M in enumerate(m.gd.oMg):
            np.testing.assert_array_equal(R[g], M.rotation)
            np.testing.assert_array_equal(pos[g], M.translation)
        # (and Pinocchio's own geometry placements of the robot's collision model, for the robot geometries)
        ref = robot.collision_model
        gd = pin.GeometryData(ref)
        pin.updateGeometryPlacements(robot.model, data, ref, gd)
        for name, gid in m._index.items():
            if ref.existGeometryName(name) and m.joint(name) > 0:
                H = gd.oMg[ref.getGeometryId(name)].homogeneous
                np.testing.assert_array_equal(R[gid], H[:3, :3])
                np.testing.assert_array_equal(pos[gid], H[:3, 3])
        active = rng.uniform(size=len(pairs.pairs)) < 0.7
        m.compute_active(active)
        for i in np.flatnonzero(active):
            r = m.gd.distanceResults[int(i)]
            assert raw[i, cd] == r.min_distance
            np.testing.assert_array_equal(raw[i, cn:cn + 3], r.normal)
            np.testing.assert_array_equal(raw[i, cp:cp + 3], r.getNearestPoint1())
            compared += 1
    assert compared > 20


def _same_state(a, b):
    np.testing.assert_array_equal(a.last_active, b.last_active)
    assert (a.last_exact is None) == (b.last_exact is None)
    if a.last_exact is not None:
        np.testing.assert_array_equal(a.last_exact, b.last_exact)
    assert a.last_failed == b.last_failed
    for f in ("p1", "p2", "n", "d"):
        np.testing.assert_array_equal(getattr(a.last, f), getattr(b.last, f))
    assert [(r, v.point.tobytes(), v.vertex_side, v.gap) for r, v in a.last_contacts] == \
        [(r, v.point.tobytes(), v.vertex_side, v.gap) for r, v in b.last_contacts]
    assert a.last_features == b.last_features


@pytest.mark.parametrize("skipped", ["bound", "exact"])
def test_step_jets_equal_the_general_path(robot, skipped, monkeypatch):
    """step_jets gives exactly row_jets(*terms_arrays(...)): first and second order, with and without the broad
    phase and the cut, with and without the residual, a translating ball, a box and a halfspace. (The step's
    temporal bound off: the general path's sphere-only broad phase; with it, test_s13a_temporal_bound.py.)"""
    from wbcvfi.vfi.geometry_step import CoalStep

    monkeypatch.setattr(CoalStep, "temporal_bound", False)
    env = _translating_environment
    fast, slow = _pairs(robot, env(), skipped_distance=skipped), _pairs(robot, env(), skipped_distance=skipped)
    rng = np.random.default_rng(11)
    kin = Kinematics(robot.model)
    fused, live = 0, 0
    for s in range(8):
        q = _random_q(robot, rng, 0.9)
        v = rng.uniform(-1.5, 1.5, robot.nv)
        t = 0.37 * s
        for vv in (v, None):
            kin.update(q, vv, poses=False)
            for within, cut, residual in ((0.08, True, True), (0.08, False, False), (None, False, True)):
                got = fast.step_jets(kin, t, vv, within, cut, residual)
                want = row_jets(*slow.terms_arrays(kin, t, vv is not None, within, cut=cut), vv, residual)
                if got is None:  # (only the first query of a scene, before its results view is checked)
                    got = row_jets(*fast.terms_arrays(kin, t, vv is not None, within, cut=cut), vv, residual)
                else:
                    fused += 1
                assert got.tobytes() == want.tobytes()
                _same_state(fast, slow)
                live += int(fast.last_active.sum())
    assert fused >= 40 and live > 50


@pytest.mark.filterwarnings("ignore::wbcvfi.vfi.geometry_results.CoalQueryWarning")  # (random states: some penetrate)
def test_last_active_is_the_latest_calls_when_read_late_and_kept_when_held(robot):
    """``last_active`` after the fused path is copied when read (the step rewrites its array at every call): a value
    read after several unread calls is the latest call's, equal to the general path's (``terms_arrays``, a fresh
    array per call) on an identical scene driven by the same calls; an array read earlier keeps its values."""
    env = _translating_environment
    fast, slow = _pairs(robot, env()), _pairs(robot, env())
    rng = np.random.default_rng(5)
    kin = Kinematics(robot.model)
    held, reads = [], []
    for s in range(12):
        q, v = _random_q(robot, rng, 0.9), rng.uniform(-1.5, 1.5, robot.nv)
        kin.update(q, v, poses=False)
        got = fast.step_jets(kin, 0.2 * s, v, 0.08, True, True)
        slow.terms_arrays(kin, 0.2 * s, True, 0.08, cut=True)
        if got is None:
            fast.terms_arrays(kin, 0.2 * s, True, 0.08, cut=True)
        if s % 3 == 2:  # (two calls not read in between)
            a = fast.last_active
            np.testing.assert_array_equal(a, slow.last_active)
            assert fast.last_active is a  # (one copy per call, not one per read)
            held.append((a, a.copy()))
            reads.append(a.tobytes())
    for a, was in held:
        np.testing.assert_array_equal(a, was)
    assert len(set(reads)) > 1  # (the rows in use changed between the reads: a stale value would differ)


def test_coal_constraint_uses_it_and_falls_back_for_pose_functions():
    """CoalConstraint.jets: the fused path with translating shapes; a shape moving by a pose function (motion by
    finite differences at the row points) takes the general path, with the same jets."""
    robot = load_robot("ur5")

    def spinning(t):
        return pin.SE3(pin.rpy.rpyToMatrix(0.2 * t, 0.1, 1.3 * t), np.array([0.45, -0.2, 0.35 + 0.05 * np.sin(2 * t)]))

    spinner = [geo.box("spinner", [0.1, 0.2, 0.15], spinning)]
    a, b = _pairs(robot, spinner), _pairs(robot, spinner)
    c = CoalConstraint("coal", a, d_safe=0.01, influence=0.2)
    kin = Kinematics(robot.model)
    rng = np.random.default_rng(2)
    for s in range(4):
        q, v = robot.q0 + rng.uniform(-1, 1, robot.nq), rng.uniform(-1, 1, robot.nv)
        kin.update(q, v, poses=False)
        assert a.step_jets(kin, 0.1 * s, v, 0.21, True) is None
        want = row_jets(*b.terms_arrays(kin, 0.1 * s, True, 0.21, cut=True), v, True)
        assert c.jets(kin, 0.1 * s, v).tobytes() == want.tobytes()


def test_box_bounds_are_lower_bounds_and_tighter(robot):
    """The broad phase with oriented bounding boxes (numpy and compiled agree) stays ≤ coal's signed distances of
    the hulls, in penetration too, and is tighter than the bounding spheres on many self pairs."""
    pairs = _pairs(robot, _translating_environment())
    m, broad = pairs._model, pairs._broad
    rng = np.random.default_rng(7)
    kin = Kinematics(robot.model)
    g = m.pair_geoms
    tighter = inside = 0
    for s in range(12):
        q = _random_q(robot, rng, 1.2)
        d = pairs.distances(q, 0.2 * s)
        kin.update(q, None, poses=False)
        m.update(kin.data, 0.2 * s)
        R, pos = m.placements()
        lb = pairs._compiled.lower_bounds(R, pos)
        np.testing.assert_allclose(lb, broad.lower_bounds(R, pos), atol=1e-12, rtol=0)
        assert (lb <= d + 1e-9).all()
        c = np.einsum("gij,gj->gi", R, broad.centre) + pos
        spheres = np.linalg.norm(c[g[:, 0]] - c[g[:, 1]], axis=1) - broad.rsum
        ns = pairs.n_self  # (robot-robot pairs: hulls, where only the boxes can raise the spheres' bound)
        tighter += int((lb[:ns] > np.where(np.isfinite(spheres), spheres, -np.inf)[:ns] + 1e-3).sum())
        inside += int((d < 0).sum())
    assert tighter > 50 and inside > 0


def test_violation_matches_numpy_maximum():
    """The monitors' compiled violation max(0, sign (d_safe − d)) gives numpy.maximum's values, NaN (propagated) and
    infinities included (values compared: numpy's sign of a zero result depends on its SIMD path)."""
    from wbcvfi.vfi.geometry_step import violation_into

    rng = np.random.default_rng(1)
    d = np.r_[rng.uniform(-0.1, 0.3, 200), 0.05, -0.0, 0.0, np.nan, np.inf, -np.inf]
    for d_safe, sign in ((0.05, 1.0), (0.05, -1.0), (0.0, 1.0)):
        out = np.empty(len(d))
        violation_into(d, d_safe, sign, out)
        np.testing.assert_array_equal(out, np.maximum(0.0, sign * (d_safe - d)))


def test_failed_query_is_handled_alike():
    """A pair coal cannot measure (talos_upper_body's COAL_FAILS_Q, see test_coal_compiled): the fused path gives
    the general path's jets, named failure and state (bounds and centre lines; the row kept, finite)."""
    from test_coal_compiled import COAL_FAILS_PAIR, COAL_FAILS_Q

    robot = load_robot("talos_upper_body")
    q, v = np.array(COAL_FAILS_Q), np.linspace(-0.5, 0.5, robot.nv)
    fast, slow = (geo.CollisionPairs(robot, self_pairs=[COAL_FAILS_PAIR]) for _ in range(2))
    kin = Kinematics(robot.model).update(q, v)
    for vv in (v, None):
        with pytest.warns(geo.CoalQueryWarning):
            got = fast.step_jets(kin, 0.0, vv, 0.06, True, True)
        with pytest.warns(geo.CoalQueryWarning):
            want = row_jets(*slow.terms_arrays(kin, 0.0, vv is not None, 0.06, cut=True), vv, True)
        assert got is not None and got.tobytes() == want.tobytes() and np.isfinite(got).all()
        assert fast.last_failed == ["coal:leg_left_3_link_0|wrist_left_ft_tool_link_0"]
        _same_state(fast, slow)
        assert fast.last_active[0] and fast.last_exact is not None and not fast.last_exact[0]
        fast._warned.clear(), slow._warned.clear()
