"""Property tests of every coal row type against central finite differences (issue 9 §2).

Rows: self pairs (UR5 hull–hull), robot vs box, vs sphere, vs a moving sphere and a moving,
spinning box (residuals ζ, ζ̇), first and second order, on random states and along smooth
trajectories; the near-parallel contact rows (vertex vs plane, static and moving table); the broad
phase; and the issue's history-dependent state.

References (independent of the rows' code):

- witness rows: coal's distance d(q(s), t + s) along q(s) = q + v s + ½ a s², by central
  differences: first (h = 1e-6) against J q̇ + ζ, second (h = 5e-4 and 1e-3, Richardson-extrapolated)
  against J q̈ + J̇q̇ + ζ̇;
- contact rows: the point-vs-plane distance d_v(s) = n(s)·(x(s) − v(s)) rebuilt from pinocchio's
  geometry placements (vertex fixed to its body, plane point and normal fixed to the other).

Feature switches: d is only piecewise smooth (vertex ↔ edge ↔ face, or one vertex to another),
and a difference quotient across a switch tests nothing. A pair-sample is skipped when the features
of its two sides (``CollisionPairs.feature_signatures``: a polytope's support-set vertex indices,
else the kind) at q(−h) or q(+h) differ from those at q(0) (h = 1e-3), or when coal's second
difference at 1e-3 differs from that at 5e-4 by more than 1e-3 (1 + |d̈|) (a kink makes it scale like 1/h), or when the extrapolated value differs from the
second difference at 2e-4 by more than the comparison tolerance (a micro-kink inside both stencils:
hull facets coplanar up to float32 rounding, merged into one face); penetrating pairs (d ≤ 0: EPA is accurate to
~1e-10 m only) are skipped too. Both are counted; switches must stay below 10 % of the samples.
"""

from __future__ import annotations

import os
import warnings

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.errors import WbcvfiError
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi import geometry as geo

H1, H2 = 1e-6, 5e-4  # (H2: coal's distances are exact to ~5e-14 m, so 1e-4 leaves ~5e-6 of noise)
SEED = int(os.environ.get("WBCVFI_TEST_SEED", "0"))  # (other seeds: a longer campaign)
ISSUE_Q = np.array([2.320291, 2.428389, 1.966393, -2.065706, 1.37195, -0.130035])
ISSUE_V = np.array([0.631675, -1.419844, -1.188805, -0.879478, 0.346227, 1.374801])
ISSUE_PAIR = "coal:shoulder_link_0|forearm_link_0"


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def _moving_ball(t: float) -> np.ndarray:
    return np.array([0.35 + 0.1 * np.sin(1.3 * t), 0.25, 0.45 + 0.05 * np.cos(0.7 * t)])


def _spinning_box(t: float) -> pin.SE3:
    return pin.SE3(pin.rpy.rpyToMatrix(0.2 * t, 0.1, 1.3 * t), np.array([0.45, -0.2, 0.35 + 0.05 * np.sin(2 * t)]))


SCENES = {
    "self": dict(self_pairs="all"),
    "box": dict(environment=[geo.box("crate", [0.2, 0.3, 0.25], pin.SE3(pin.rpy.rpyToMatrix(0.3, -0.2, 0.5),
                                                                         np.array([0.5, -0.3, 0.3])))]),
    "sphere": dict(environment=[geo.sphere("ball", 0.1, [0.35, 0.25, 0.45])]),
    "moving": dict(environment=[geo.sphere("obstacle", 0.1, _moving_ball), geo.box("spinner", [0.1, 0.2, 0.15],
                                                                                      _spinning_box)]),
}


def _pairs(robot, scene: str, **options) -> geo.CollisionPairs:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", geo.PairExcludedWarning)
        return geo.CollisionPairs(robot, **SCENES[scene], **options)


def _signatures(pairs, robot, q, v, t):
    pairs.distance_terms(Kinematics(robot.model).update(q, v), t=t, second_order=True)
    return pairs.feature_signatures()


class _Tally:
    """Counts of compared and skipped (feature switch) pair-samples."""

    def __init__(self) -> None:
        self.compared = self.skipped = self.penetrating = 0

    def check(self) -> None:
        assert self.compared >= 30, (self.compared, self.skipped, self.penetrating)
        switches = self.skipped - self.penetrating
        assert switches <= 0.1 * (self.compared + switches), (switches, self.compared)


def _tol2(d2: np.ndarray) -> np.ndarray:
    """Tolerance of second-order comparisons [m/s²]."""
    return 2e-6 + 1e-5 * np.abs(d2)


def _second_difference(pairs, qt, t: float, h: float) -> np.ndarray:
    return (pairs.distances(qt(h), t + h) - 2 * pairs.distances(qt(0.0), t) + pairs.distances(qt(-h), t - h)) / h**2


def _check_state(pairs, robot, q, v, a, t, tally: _Tally) -> None:
    """Witness rows at one state: first and second order against central differences of coal."""
    k = len(pairs)
    qt = lambda s: q + v * s + 0.5 * a * s * s  # noqa: E731
    kin = Kinematics(robot.model).update(q, v)
    first = pairs.distance_terms(kin, t=t, second_order=False).select(range(k))
    second = pairs.distance_terms(kin, t=t, second_order=True).select(range(k))
    k0, sig0 = list(pairs.last_features), pairs.feature_signatures()
    stable = np.ones(k, bool)
    for s in (-2 * H2, 2 * H2):  # the widest step decides
        stable &= np.array([a_ == b_ for a_, b_ in zip(_signatures(pairs, robot, qt(s), v + a * s, t + s), sig0)])
    d1 = (pairs.distances(qt(H1), t + H1) - pairs.distances(qt(-H1), t - H1)) / (2 * H1)
    d2_h, d2_2h = _second_difference(pairs, qt, t, H2), _second_difference(pairs, qt, t, 2 * H2)
    d2 = (4.0 * d2_h - d2_2h) / 3.0  # Richardson: the O(h²) truncation error cancels
    # a kink between q(-2h) and q(2h) (a switch between two features of the same kind, e.g. two
    # vertices) makes the second difference scale like 1/h; a smooth d gives the same value at 2h
    stable &= np.abs(d2_2h - d2_h) <= 1e-3 * (1.0 + np.abs(d2))
    # a micro-kink inside both stencils (hull facets coplanar up to float32 rounding, which the
    # classification rightly merges into one face) shows as a disagreement with a smaller step
    stable &= np.abs(_second_difference(pairs, qt, t, 0.4 * H2) - d2) <= _tol2(d2)
    inside = second.d <= 0  # penetration: EPA is accurate to ~1e-10 m only (tested in test_vfi_geometry)
    tally.penetrating += int((inside & stable).sum())
    stable &= ~inside
    for terms in (first, second):  # J q̇ + ζ, both orders
        mine = terms.d_dot(v)
        bad = stable & (np.abs(d1 - mine) > 1e-6 * np.maximum(np.abs(mine), 1e-2))
        assert not bad.any(), [(pairs.names[i], d1[i], mine[i], k0[i]) for i in np.flatnonzero(bad)]
    mine2 = second.J @ a + second.Jdot_qdot + second.zeta_dot
    bad = stable & (np.abs(d2 - mine2) > _tol2(d2))
    assert not bad.any(), [(pairs.names[i], d2[i], mine2[i], k0[i]) for i in np.flatnonzero(bad)]
    tally.compared += int(stable.sum())
    tally.skipped += int((~stable).sum())  # feature switches and penetrating pairs


def _random_campaign(ur5, scene: str, states: int, seed: int) -> None:
    pairs = _pairs(ur5, scene)
    rng = np.random.default_rng(seed)
    tally = _Tally()
    for _ in range(states):
        q = ur5.q0 + rng.uniform(-2.0, 2.0, ur5.nq)
        v, a = rng.normal(size=ur5.nv), rng.normal(size=ur5.nv)
        _check_state(pairs, ur5, q, v, a, float(rng.uniform(0, 3)), tally)
    tally.check()


@pytest.mark.parametrize("scene", list(SCENES))
def test_witness_rows_random_states(ur5, scene):
    _random_campaign(ur5, scene, 6, SEED + list(SCENES).index(scene))


@pytest.mark.slow
@pytest.mark.parametrize("scene", list(SCENES))
def test_witness_rows_many_random_states(ur5, scene):
    _random_campaign(ur5, scene, 30, 1000 + SEED + list(SCENES).index(scene))


@pytest.mark.parametrize("scene", ["self", "moving"])
def test_witness_rows_along_a_trajectory(ur5, scene):
    """States (q(t), q̇(t), q̈(t)) of one smooth motion, the obstacles moving with the same t."""
    pairs = _pairs(ur5, scene)
    amp, freq, phase = 0.8 * np.ones(ur5.nv), np.linspace(0.7, 1.9, ur5.nv), np.linspace(0.0, 2.5, ur5.nv)
    tally = _Tally()
    for t in np.linspace(0.0, 3.0, 8):
        q = ur5.q0 + amp * np.sin(freq * t + phase)
        v = amp * freq * np.cos(freq * t + phase)
        a = -amp * freq**2 * np.sin(freq * t + phase)
        _check_state(pairs, ur5, q, v, a, float(t), tally)
    tally.check()


def test_issue_state_is_history_independent(ur5):
    """The issue's state, queried after different previous queries: the same rows, J q̇ = FD."""
    pairs = _pairs(ur5, "self")
    i = pairs.names.index(ISSUE_PAIR)
    fd = (pairs.distances(ISSUE_Q + H1 * ISSUE_V)[i] - pairs.distances(ISSUE_Q - H1 * ISSUE_V)[i]) / (2 * H1)
    rng = np.random.default_rng(3)
    previous = [ISSUE_Q, ISSUE_Q, ur5.q0] + [ur5.q0 + rng.uniform(-3, 3, ur5.nq) for _ in range(5)]
    results = []
    for qp in previous:
        pairs.distances(qp)  # the previous query (the same state twice was the worst case)
        T = pairs.distance_terms(Kinematics(ur5.model).update(ISSUE_Q, ISSUE_V), second_order=True)
        results.append((T.d.copy(), T.J.copy(), T.Jdot_qdot.copy(), list(pairs.last_features)))
        assert abs(T.J[i] @ ISSUE_V - fd) <= 1e-6 * abs(fd), (T.J[i] @ ISSUE_V, fd)
    assert results[0][3][i] == ("vertex", "face")
    for d, J, Jdq, kinds in results[1:]:
        assert kinds == results[0][3]
        np.testing.assert_array_equal(d, results[0][0])
        np.testing.assert_array_equal(J, results[0][1])
        np.testing.assert_array_equal(Jdq, results[0][2])


def test_random_states_are_history_independent(ur5):
    """Every row at random states is bit-identical whatever was queried before."""
    pairs = _pairs(ur5, "box")
    rng = np.random.default_rng(SEED + 17)
    for _ in range(5):
        q, v = ur5.q0 + rng.uniform(-2, 2, ur5.nq), rng.normal(size=ur5.nv)
        out = []
        for previous in (q, ur5.q0 + rng.uniform(-3, 3, ur5.nq), q + 1e-3):
            pairs.distances(previous)
            T = pairs.distance_terms(Kinematics(ur5.model).update(q, v), second_order=True)
            out.append((T.d, T.J, T.Jdot_qdot, pairs.last_features))
        for d, J, Jdq, kinds in out[1:]:
            np.testing.assert_array_equal(d, out[0][0])
            np.testing.assert_array_equal(J, out[0][1])
            np.testing.assert_array_equal(Jdq, out[0][2])
            assert kinds == out[0][3]


def test_warm_started_coal_falls_back_to_the_attached_model(ur5):
    """With ``gjk_cache`` coal's normal depends on the previous query (issue 9); the classification
    then never attaches the row far from the witness point: an inconsistent side is "unknown"."""
    pairs = _pairs(ur5, "self", gjk_cache=True)
    i = pairs.names.index(ISSUE_PAIR)
    fd = (pairs.distances(ISSUE_Q + H1 * ISSUE_V)[i] - pairs.distances(ISSUE_Q - H1 * ISSUE_V)[i]) / (2 * H1)
    for _ in range(3):
        pairs.distances(ISSUE_Q)
        T = pairs.distance_terms(Kinematics(ur5.model).update(ISSUE_Q, ISSUE_V), second_order=True)
        assert pairs.last_features[i][1] in ("face", "unknown")
        assert abs(T.J[i] @ ISSUE_V - fd) <= 1e-4 * abs(fd)  # coal's own normal error, ~4e-5 rad


# ------------------------------------------------------------------------------ contact rows
UR5_Q0 = np.array([0.3, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
TABLE_R = pin.rpy.rpyToMatrix(np.radians(180.8), np.radians(0.4), 0.0)  # local +z about 0.9° off straight up


def _table_pose(t: float) -> pin.SE3:
    return pin.SE3(pin.rpy.rpyToMatrix(0.02 * np.sin(t), 0.01 * t, 0.0) @ TABLE_R,
                   np.array([0.43 + 0.02 * t, 0.25, 0.352 + 0.01 * np.sin(2 * t)]))


def _body_pose(pairs, robot, gid, q, t, env) -> pin.SE3:
    """World pose of geometry gid's body at (q, t): its joint frame, or the table's pose function."""
    joint = pairs._model.gm.geometryObjects[int(gid)].parentJoint
    if not joint:
        return env(t)
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    return data.oMi[joint]


def _contact_specs(pairs, robot, q, t, env):
    """Body-fixed vertex, plane point and normal of every contact row in use at (q, t)."""
    w, specs = pairs.last, []
    for r, vr in pairs.last_contacts:
        i = pairs.row_pair[r]
        ga, gb = pairs._model.pair_geoms[i, vr.vertex_side], pairs._model.pair_geoms[i, 1 - vr.vertex_side]
        Ma, Mb = _body_pose(pairs, robot, ga, q, t, env), _body_pose(pairs, robot, gb, q, t, env)
        x = w.p2[i] if vr.vertex_side == 0 else w.p1[i]  # the plane passes through B's witness point
        specs.append((r, vr.vertex_side, ga, gb, Ma.actInv(vr.point), Mb.actInv(x), Mb.rotation.T @ w.n[i]))
    return specs


def _row_value(pairs, robot, spec, q, t, env) -> float:
    """d_v at (q, t): n·(x − v) for a vertex of body 1, n·(v − x) for one of body 2."""
    _, side, ga, gb, v_loc, x_loc, n_loc = spec
    Ma, Mb = _body_pose(pairs, robot, ga, q, t, env), _body_pose(pairs, robot, gb, q, t, env)
    v, x, n = Ma.act(v_loc), Mb.act(x_loc), Mb.rotation @ n_loc
    return float(n @ (x - v) if side == 0 else n @ (v - x))


@pytest.mark.parametrize("moving", [False, True])
def test_contact_rows_against_their_point_plane_distance(ur5, moving):
    env = _table_pose if moving else (lambda t: _table_pose(0.0))
    table = geo.box("table", [0.8, 0.8, 0.1], env if moving else env(0.0))
    pairs = geo.CollisionPairs(ur5, environment=[table], environment_pairs=[
        (["wrist_2_link", "wrist_3_link", "ee_link"], ["table"])])
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(6):
        q = UR5_Q0 + 0.01 * rng.normal(size=6)
        v, a, t = rng.normal(size=6), rng.normal(size=6), float(rng.uniform(0, 2))
        T = pairs.distance_terms(Kinematics(ur5.model).update(q, v), t=t, second_order=True)
        qt = lambda s: q + v * s + 0.5 * a * s * s  # noqa: E731
        for spec in _contact_specs(pairs, ur5, q, t, env):
            r = spec[0]
            val = lambda s: _row_value(pairs, ur5, spec, qt(s), t + s, env)  # noqa: E731
            assert abs(val(0.0) - T.d[r]) < 1e-12
            d1 = (val(H1) - val(-H1)) / (2 * H1)
            d2 = (val(H2) - 2 * val(0.0) + val(-H2)) / H2**2
            assert abs(T.J[r] @ v + T.zeta[r] - d1) < 1e-8 + 1e-6 * abs(d1), (pairs.names[r], d1)
            mine2 = T.J[r] @ a + T.Jdot_qdot[r] + T.zeta_dot[r]
            assert abs(mine2 - d2) < 2e-6 + 1e-5 * abs(d2), (pairs.names[r], d2, mine2)
            assert T.d[r] >= T.d[pairs.row_pair[r]]  # never below the pair's distance
            checked += 1
        unused = [r for r in range(len(pairs), pairs.n_rows) if not pairs.last_active[r]]
        assert all(not T.J[r].any() and T.d[r] > T.d[pairs.row_pair[r]] for r in unused)
    assert checked >= 12  # the scene does produce contact rows


# ------------------------------------------------------------------------------- broad phase
def test_broad_phase_skips_far_pairs_and_never_overstates(ur5):
    pairs = _pairs(ur5, "moving")
    ref = _pairs(ur5, "moving")
    rng = np.random.default_rng(11)
    skipped = 0
    for _ in range(10):
        q, v, t = ur5.q0 + rng.uniform(-2, 2, 6), rng.normal(size=6), float(rng.uniform(0, 3))
        kin = Kinematics(ur5.model).update(q, v)
        for second in (False, True):
            full = ref.distance_terms(kin, t=t, second_order=second)
            T = pairs.distance_terms(kin, t=t, second_order=second, active_within=0.15)
            act = pairs.last_active[: len(pairs)]
            true = ref.distances(q, t)
            assert np.all(T.d[: len(pairs)] <= true + 1e-12)  # a lower bound where skipped, exact elsewhere
            assert np.all(act | (T.d[: len(pairs)] > 0.15)) and np.all(act[true <= 0.15])
            np.testing.assert_array_equal(T.d[: len(pairs)][act], full.d[: len(pairs)][act])
            np.testing.assert_allclose(T.J[: len(pairs)][act], full.J[: len(pairs)][act], atol=1e-14)
            assert not T.J[: len(pairs)][~act].any() and not T.zeta[: len(pairs)][~act].any()
            if second:
                assert not T.Jdot_qdot[: len(pairs)][~act].any()
            skipped += int((~act).sum())
    assert skipped > 0


def test_broad_phase_exact_distances_for_monitors(ur5):
    """``skipped_distance="exact"``: skipped pairs report coal's distance, still with zero derivatives."""
    pairs = _pairs(ur5, "box", skipped_distance="exact")
    rng = np.random.default_rng(12)
    skipped = 0
    for _ in range(5):
        q, v = ur5.q0 + rng.uniform(-2, 2, 6), rng.normal(size=6)
        T = pairs.distance_terms(Kinematics(ur5.model).update(q, v), second_order=True, active_within=0.1)
        act = pairs.last_active[: len(pairs)]
        np.testing.assert_array_equal(T.d[: len(pairs)], pairs.distances(q))
        assert not T.J[: len(pairs)][~act].any() and not T.Jdot_qdot[: len(pairs)][~act].any()
        skipped += int((~act).sum())
    assert skipped > 0


def test_inside_rows_have_no_contact_rows(ur5):
    """Contact rows are for keeping away: an "inside" constraint gets one row per pair."""
    table = geo.box("table", [0.8, 0.8, 0.1], _table_pose(0.0))
    outside = geo.CollisionPairs(ur5, environment=[table], environment_pairs=[(["wrist_3_link"], ["table"])])
    inside = geo.CollisionPairs(ur5, environment=[table], environment_pairs=[(["wrist_3_link"], ["table"])],
                                side="inside")
    assert outside.n_rows == 3 and inside.n_rows == len(inside) == 1
    with pytest.raises(WbcvfiError, match="side"):
        geo.CollisionPairs(ur5, environment=[table], side="upwards")
