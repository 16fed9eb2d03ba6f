"""Coal-backed distance pairs against independent references: closed-form distances of
spheres/boxes/halfspaces with Pinocchio's frame placements and Jacobians, central finite
differences of coal's distance in q and t (first and second order), mesh distances for the
hull bound, and the collision model's own pair list for the SRDF filtering."""

from __future__ import annotations

import warnings

import coal
import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.errors import UnknownNameError, WbcvfiError
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi import geometry as geo
from wbcvfi.vfi.types import DistanceTerms

H1 = 1e-6  # FD step for first derivatives (rad, s)
H2 = 1e-4  # FD step for second derivatives
TOOL_BALL = 0.05  # m
TOOL_OFFSET = np.array([0.0, 0.0, 0.08])


# ----------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


@pytest.fixture(scope="module")
def ur5_ball(ur5):
    """UR5 with an extra sphere of radius TOOL_BALL at TOOL_OFFSET in frame tool0."""
    robot = ur5.copy()
    fid = robot.frame_id("tool0")
    frame = robot.model.frames[fid]
    placement = frame.placement * pin.SE3(np.eye(3), TOOL_OFFSET)
    robot.collision_model.addGeometryObject(
        pin.GeometryObject("tool_ball", frame.parentJoint, fid, placement, coal.Sphere(TOOL_BALL)))
    return robot


@pytest.fixture(scope="module")
def chain():
    return load_robot("chain", n=6)


@pytest.fixture(scope="module")
def talos():
    return load_robot("talos_upper_body")


def _ball_centre(robot, q):
    """World centre of the tool ball and its Pinocchio Jacobian/acceleration-free data (reference)."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    M = data.oMf[robot.frame_id("tool0")]
    return M.act(TOOL_OFFSET)


def _ball_jacobian(robot, q, v):
    """Linear Jacobian (3, nv) and classical acceleration J̇q̇ (3,) of the tool-ball centre (Pinocchio)."""
    model = robot.model.copy()
    fid = robot.frame_id("tool0")
    f = model.frames[fid]
    fid2 = model.addFrame(pin.Frame("ball_centre", f.parentJoint, fid, f.placement * pin.SE3(np.eye(3), TOOL_OFFSET),
                                    pin.FrameType.OP_FRAME))
    data = model.createData()
    pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
    pin.updateFramePlacements(model, data)
    J = pin.computeFrameJacobian(model, data, q, fid2, pin.LOCAL_WORLD_ALIGNED)[:3]
    acc = pin.getFrameClassicalAcceleration(model, data, fid2, pin.LOCAL_WORLD_ALIGNED).linear
    return J, np.asarray(acc)


def _rng_state(robot, seed, scale=0.3):
    rng = np.random.default_rng(seed)
    q = robot.q0 + scale * rng.uniform(-1, 1, robot.nq)
    v = rng.normal(size=robot.nv)
    a = rng.normal(size=robot.nv)
    return q, v / np.linalg.norm(v), a


def _traj(q, v, a):
    return lambda t: q + v * t + 0.5 * a * t * t


def _assert_first_order(pairs, robot, q, v, t=0.0, rel=1e-6):
    """ḋ = J q̇ + ζ against central differences of coal's distance along (q + v s, t + s)."""
    kin = Kinematics(robot.model).update(q, v)
    terms = pairs.distance_terms(kin, t=t, second_order=False).select(range(len(pairs)))  # the witness rows
    fd = (pairs.distances(q + H1 * v, t + H1) - pairs.distances(q - H1 * v, t - H1)) / (2 * H1)
    mine = terms.d_dot(v)
    err = np.abs(fd - mine)
    bad = err > rel * np.maximum(np.abs(mine), 1e-2)
    assert not bad.any(), [(pairs.names[i], fd[i], mine[i]) for i in np.flatnonzero(bad)]
    return err / np.maximum(np.abs(mine), 1e-2)


def _assert_second_order(pairs, robot, q, v, a, t=0.0, atol=2e-6, rel=1e-5):
    """d̈ = J q̈ + J̇q̇ + ζ̇ against second differences of coal's distance along (q(t), t)."""
    kin = Kinematics(robot.model).update(q, v)
    terms = pairs.distance_terms(kin, t=t).select(range(len(pairs)))  # the witness rows
    qt = _traj(q, v, a)
    fd = (pairs.distances(qt(H2), t + H2) - 2 * pairs.distances(qt(0.0), t)
          + pairs.distances(qt(-H2), t - H2)) / H2**2
    mine = terms.J @ a + terms.Jdot_qdot + terms.zeta_dot
    err = np.abs(fd - mine)
    bad = err > atol + rel * np.abs(fd)
    assert not bad.any(), [(pairs.names[i], fd[i], mine[i]) for i in np.flatnonzero(bad)]
    return err


# ------------------------------------------------------------------------- closed-form values
def test_sphere_sphere_closed_form(ur5_ball):
    robot = ur5_ball
    ball = geo.sphere("ball", 0.1, [0.35, 0.25, 0.45])
    pairs = geo.CollisionPairs(robot, environment=[ball], environment_pairs=[("tool_ball", "ball")])
    assert pairs.names == ["coal:tool_ball|ball"]
    for seed in range(5):
        q, v, _ = _rng_state(robot, seed, 0.6)
        c1, c2 = _ball_centre(robot, q), np.array([0.35, 0.25, 0.45])
        dist = np.linalg.norm(c2 - c1)
        n = (c2 - c1) / dist
        kin = Kinematics(robot.model).update(q, v)
        T = pairs.distance_terms(kin)
        assert T.d[0] == pytest.approx(dist - 0.1 - TOOL_BALL, abs=1e-9)  # also negative (penetration)
        w = pairs.last
        np.testing.assert_allclose(w.n[0], n, atol=1e-8)
        np.testing.assert_allclose(w.p1[0], c1 + TOOL_BALL * n, atol=1e-8)
        np.testing.assert_allclose(w.p2[0], c2 - 0.1 * n, atol=1e-8)
        # Jacobian and second-order term against Pinocchio: d = |c2 - c1|, c2 static
        J, acc = _ball_jacobian(robot, q, v)
        np.testing.assert_allclose(T.J[0], -n @ J, atol=1e-10)
        vc = J @ v
        exact = -n @ acc + (vc @ vc - (n @ vc) ** 2) / dist
        assert T.Jdot_qdot[0] + T.zeta_dot[0] == pytest.approx(exact, abs=1e-9)


def test_sphere_halfspace_and_box_closed_form(ur5_ball):
    robot = ur5_ball
    table = geo.halfspace("table", [0, 0, 1], 0.05, pose=[0, 0, 0.1])  # solid below z = 0.15
    block = geo.box("block", [2.0, 2.0, 0.1], pose=[0.0, 0.0, -0.3])  # top face at z = -0.25
    pairs = geo.CollisionPairs(robot, environment=[table, block], environment_pairs=[("tool_ball", ["table", "block"])])
    for seed in range(4):
        q, v, a = _rng_state(robot, seed, 0.3)
        c = _ball_centre(robot, q)
        d = pairs.distances(q)
        assert d[0] == pytest.approx(c[2] - 0.15 - TOOL_BALL, abs=1e-9)
        assert d[1] == pytest.approx(c[2] + 0.25 - TOOL_BALL, abs=1e-9)
        _assert_first_order(pairs, robot, q, v)
        _assert_second_order(pairs, robot, q, v, a)
    # penetration of the halfspace gives a negative signed distance
    below = geo.CollisionPairs(robot, environment=[geo.halfspace("high", [0, 0, 1], 2.0)],
                               environment_pairs=[("tool_ball", "high")])
    assert below.distances(robot.q0)[0] == pytest.approx(_ball_centre(robot, robot.q0)[2] - 2.0 - TOOL_BALL, abs=1e-9)


def test_witness_points_and_row_names(ur5):
    ball = geo.sphere("ball", 0.1, [0.4, 0.2, 0.5])
    pairs = geo.CollisionPairs(ur5, self_pairs="all", environment=[ball])
    d = pairs.distances(ur5.q0)
    w = pairs.last
    np.testing.assert_allclose(w.p2 - w.p1, d[:, None] * w.n, atol=1e-8)
    np.testing.assert_allclose(np.linalg.norm(w.n, axis=1), 1.0, atol=1e-12)
    assert all(name.startswith("coal:") and "|" in name for name in pairs.names)
    assert pairs.names[len(pairs) - 1] == "coal:ee_link_0|ball"  # witness rows first, then the contact rows
    T = pairs.distance_terms(Kinematics(ur5.model).update(ur5.q0))
    assert isinstance(T, DistanceTerms) and T.names == pairs.names and not T.has_second_order


# ------------------------------------------------------------------------- first order vs FD
def test_hull_jacobians_against_fd(ur5):
    """UR5 link hulls vs environment sphere, box and capsule, and UR5 self pairs (hull-hull)."""
    env = [geo.sphere("ball", 0.1, [0.35, 0.25, 0.45]),
           geo.box("crate", [0.2, 0.3, 0.25], pin.SE3(pin.rpy.rpyToMatrix(0.3, -0.2, 0.5), np.array([0.5, -0.3, 0.3]))),
           geo.capsule("pole", 0.04, 0.8, pin.SE3(pin.rpy.rpyToMatrix(1.2, 0.1, 0.0), np.array([-0.3, 0.4, 0.5])))]
    pairs = geo.CollisionPairs(ur5, self_pairs="all", environment=env)
    worst = 0.0
    for seed in range(6):
        q, v, _ = _rng_state(ur5, seed)
        worst = max(worst, _assert_first_order(pairs, ur5, q, v).max())
    assert worst < 1e-6


def test_capsule_pairs_against_fd(chain):
    """Chain capsules: self pairs (segment-segment) and a capsule/sphere environment."""
    env = [geo.capsule("bar", 0.03, 0.5, pin.SE3(pin.rpy.rpyToMatrix(0.4, 1.1, 0.0), np.array([0.3, 0.15, 0.1]))),
           geo.sphere("ball", 0.05, [0.25, -0.1, 0.05])]
    pairs = geo.CollisionPairs(chain, self_pairs="all", environment=env)
    assert len(pairs) > 10
    for seed in range(4):
        q, v, a = _rng_state(chain, seed, 0.8)
        _assert_first_order(pairs, chain, q, v)
        _assert_second_order(pairs, chain, q, v, a)
    kinds = {k for pair in pairs.last_features for k in pair}
    assert {"line", "centre"} <= kinds  # interior segment points were exercised


# ------------------------------------------------------------------------ second order vs FD
def test_hull_second_order_against_fd(ur5):
    """Polytope features (vertex, edge, face) with the normal-rate term: d̈ matches FD."""
    env = [geo.sphere("ball", 0.1, [0.35, 0.25, 0.45]),
           geo.box("crate", [0.2, 0.3, 0.25], pin.SE3(pin.rpy.rpyToMatrix(0.3, -0.2, 0.5), np.array([0.5, -0.3, 0.3])))]
    pairs = geo.CollisionPairs(ur5, self_pairs="all", environment=env)
    kinds = set()
    for seed in range(4):
        q, v, a = _rng_state(ur5, seed)
        _assert_second_order(pairs, ur5, q, v, a)
        kinds |= {k for pair in pairs.last_features for k in pair}
    assert {"vertex", "edge", "face", "centre"} <= kinds


def test_attached_approximation_is_worse(ur5):
    """The 'attached' model (normal rate neglected) misses the curvature term κ."""
    ball = geo.sphere("ball", 0.1, [0.35, 0.25, 0.45])
    exact = geo.CollisionPairs(ur5, environment=[ball])
    attached = geo.CollisionPairs(ur5, environment=[ball], second_order="attached")
    q, v, a = _rng_state(ur5, 0)
    err_exact = _assert_second_order(exact, ur5, q, v, a)
    kin = Kinematics(ur5.model).update(q, v)
    T = attached.distance_terms(kin)
    np.testing.assert_allclose(T.J, exact.distance_terms(kin).J, atol=1e-12)
    qt = _traj(q, v, a)
    fd = (attached.distances(qt(H2)) - 2 * attached.distances(q) + attached.distances(qt(-H2))) / H2**2
    err_att = np.abs(fd - (T.J @ a + T.Jdot_qdot))
    assert err_att.max() > 100 * err_exact.max()


# ---------------------------------------------------------------------- moving environment
def _obstacle_pose(t):
    """sovfi_dynamic_obstacle-like motion: p(t) = p0 - (b sin²(ωt) + a t) axis."""
    axis = np.array([0.0, 1.0, 0.0])
    return np.array([0.23, 0.24, 0.8]) - (0.2 * np.sin(0.6 * t) ** 2 + 0.1 * t) * axis


def _spinning_box_pose(t):
    return pin.SE3(pin.rpy.rpyToMatrix(0.2 * t, 0.0, 1.3 * t), np.array([0.45, -0.2, 0.35 + 0.05 * np.sin(2 * t)]))


def test_moving_environment_residuals(ur5):
    env = [geo.sphere("obstacle", 0.1, _obstacle_pose), geo.box("spinner", [0.1, 0.2, 0.15], _spinning_box_pose)]
    pairs = geo.CollisionPairs(ur5, environment=env)
    for t in (0.3, 1.7):
        q, v, a = _rng_state(ur5, int(10 * t))
        kin = Kinematics(ur5.model).update(q, v)
        T = pairs.distance_terms(kin, t=t).select(range(len(pairs)))  # the witness rows
        # ζ alone: FD in t at fixed q
        fd_t = (pairs.distances(q, t + H1) - pairs.distances(q, t - H1)) / (2 * H1)
        np.testing.assert_allclose(T.zeta, fd_t, atol=1e-8, rtol=1e-6)
        assert np.abs(T.zeta).max() > 1e-2
        _assert_first_order(pairs, ur5, q, v, t)
        _assert_second_order(pairs, ur5, q, v, a, t)


# ---------------------------------------------------------------------------- hulls vs meshes
def _mesh_distances(robot, pairs, q):
    gm = robot.collision_model.copy()
    gm.removeAllCollisionPairs()
    for a, b in pairs:
        gm.addCollisionPair(pin.CollisionPair(gm.getGeometryId(a), gm.getGeometryId(b)))
    gd = pin.GeometryData(gm)
    pin.computeDistances(robot.model, robot.model.createData(), gm, gd, q)
    return np.array([r.min_distance for r in gd.distanceResults])


def test_hull_distance_bounds_mesh_distance(ur5, talos):
    arm_torso = [(["base_link", "torso_1_link", "torso_2_link"], ["arm_left_*", "wrist_left_*", "gripper_left_*"])]
    for robot, spec, seeds in ((ur5, "all", range(4)), (talos, arm_torso, range(2))):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", geo.PairExcludedWarning)
            pairs = geo.CollisionPairs(robot, self_pairs=spec)
        for seed in seeds:
            q = robot.q0 if seed == 0 else robot.random_configuration(seed)
            hull = pairs.distances(q)
            mesh = _mesh_distances(robot, pairs.pairs, q)
            apart = mesh > 0
            assert np.all(hull[apart] <= mesh[apart] + 1e-9)


@pytest.mark.parametrize("name", ["ur5", "panda", "talos_upper_body", "talos_bimanual"])
def test_hulls_no_false_collision_at_reference(name):
    robot = load_robot(name)
    with warnings.catch_warnings():
        warnings.simplefilter("error", geo.PairExcludedWarning)
        pairs = geo.CollisionPairs(robot, self_pairs="all")
    assert not pairs.excluded
    assert len(pairs) == len(robot.collision_model.collisionPairs)
    assert pairs.distances(robot.q0).min() > 0


# ------------------------------------------------------------------------ pair selection rules
def test_srdf_disabled_pairs_absent_and_never_silently_dropped(ur5, talos):
    pairs = geo.CollisionPairs(ur5, self_pairs="all")
    assert {frozenset(p) for p in pairs.pairs} == {frozenset(p) for p in ur5.collision_pair_names()}
    assert frozenset(("shoulder_link_0", "upper_arm_link_0")) not in {frozenset(p) for p in pairs.pairs}
    with pytest.raises(geo.InactivePairError, match="SRDF"):
        geo.CollisionPairs(ur5, self_pairs=[("shoulder_link_0", "upper_arm_link_0")])
    with pytest.raises(geo.InactivePairError, match="same joint"):
        geo.CollisionPairs(ur5, self_pairs=[("wrist_3_link_0", "ee_link_0")])
    # group requests: inactive pairs are reported, with a warning
    with pytest.warns(geo.PairExcludedWarning, match="arm_left_1_link_0"):
        grp = geo.CollisionPairs(talos, self_pairs=[("torso_2_link", "arm_left_*")])
    assert ("torso_2_link_0", "arm_left_1_link_0") in grp.excluded
    assert all(frozenset(p) in {frozenset(x) for x in talos.collision_pair_names()} for p in grp.pairs)


def test_unknown_names_raise_with_choices(ur5):
    ball = geo.sphere("ball", 0.1, [0.4, 0.2, 0.5])
    with pytest.raises(UnknownNameError) as info:
        geo.CollisionPairs(ur5, self_pairs=[("forearm", "base_link_0")])
    assert "forearm_link_0" in info.value.choices and "forearm_link" in info.value.choices
    with pytest.raises(UnknownNameError, match="ball"):
        geo.CollisionPairs(ur5, environment=[ball], environment_pairs=[("forearm_link", "bal")])
    with pytest.raises(UnknownNameError):
        geo.CollisionPairs(ur5, self_pairs=[("no_such_*", "base_link")])
    with pytest.raises(WbcvfiError, match="unique"):
        geo.CollisionPairs(ur5, environment=[ball, geo.sphere("ball", 0.2)])
    with pytest.raises(UnknownNameError):
        geo.shape_from_spec({"name": "x", "type": "torus"})


def test_link_names_expand_and_environment_default(ur5):
    crate = geo.shape_from_spec({"name": "crate", "type": "box", "size": [0.1, 0.1, 0.1], "position": [0.5, 0, 0.2]})
    pairs = geo.CollisionPairs(ur5, environment=[crate])
    robot_side = [a for a, _ in pairs.pairs]
    # "all": every geometry on a moving joint (the fixed base_link_0 is not paired)
    assert "base_link_0" not in robot_side and len(robot_side) == ur5.collision_model.ngeoms - 1
    sel = geo.CollisionPairs(ur5, self_pairs=[("base_link", ["wrist_1_link", "wrist_2_link"])])
    assert sel.pairs == [("base_link_0", "wrist_1_link_0"), ("base_link_0", "wrist_2_link_0")]


# --------------------------------------------------------------------------- collision checks
def test_check_collisions_self_against_mesh_distances(ur5, talos):
    for robot, seeds in ((ur5, range(40)), (talos, range(25))):
        checker = geo.CollisionChecker(robot)
        pairs = robot.collision_pair_names()
        found = 0
        for seed in seeds:
            q = robot.random_configuration(seed)
            hits = {(c.geom1, c.geom2) for c in checker.check(q)}
            mesh = _mesh_distances(robot, pairs, q)
            expected = {p for p, d in zip(pairs, mesh) if d <= 0}
            assert hits == expected
            found += bool(hits)
        assert found > 0  # some configurations did collide
        assert not checker.check(robot.q0)


def test_check_collisions_environment(ur5):
    data = ur5.model.createData()
    pin.framesForwardKinematics(ur5.model, data, ur5.q0)
    forearm = ur5.collision_model.geometryObjects[ur5.collision_model.getGeometryId("forearm_link_0")]
    pin.updateGeometryPlacements(ur5.model, data, ur5.collision_model, gd := ur5.collision_data())
    surface = gd.oMg[ur5.collision_model.getGeometryId("forearm_link_0")].act(forearm.geometry.vertices()[0])
    elbow = data.oMi[3].translation  # forearm joint origin
    inside = geo.sphere("inside", 0.02, surface)  # crosses the mesh surface
    far = geo.sphere("far", 0.05, [2.0, 2.0, 2.0])
    cube = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float) * 0.05
    tris = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                     [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    block = geo.mesh("block", (cube, tris), pose=elbow + np.array([0.0, 0.0, 0.03]))
    hits = geo.check_collisions(ur5, ur5.q0, [inside, far, block])
    names = {(c.geom2, c.kind) for c in hits}
    assert ("inside", "environment") in names and ("block", "environment") in names
    assert all(c.geom2 != "far" for c in hits)
    # a moving shape: collides only while it crosses the forearm surface
    moving = geo.sphere("mover", 0.02, lambda t: surface + np.array([0.0, 0.0, t]))
    checker = geo.CollisionChecker(ur5, [moving], self_collision=False)
    assert checker.check(ur5.q0, t=0.0) and not checker.check(ur5.q0, t=1.0)
    # meshes are surfaces: a small ball strictly inside a link is only caught by the hull check
    buried = geo.sphere("buried", 0.005, elbow)
    assert not geo.check_collisions(ur5, ur5.q0, [buried], self_collision=False)
    assert geo.check_collisions(ur5, ur5.q0, [buried], self_collision=False, geometry="hull")


def test_distance_terms_require_velocities_for_second_order(ur5):
    pairs = geo.CollisionPairs(ur5, self_pairs="all")
    kin = Kinematics(ur5.model).update(ur5.q0)
    with pytest.raises(WbcvfiError, match="velocities"):
        pairs.distance_terms(kin, second_order=True)
    kin.update(ur5.q0, np.zeros(ur5.nv))
    T = pairs.distance_terms(kin)
    assert T.has_second_order and np.allclose(T.Jdot_qdot, 0.0) and np.allclose(T.zeta, 0.0)


def test_point_obstacle_pose_gives_analytic_motion(ur5):
    """A shape carried by a wbcvfi.vfi.obstacles point obstacle (§4.1 motion) matches the FD path."""
    from wbcvfi.vfi.obstacles import SinusoidalLinearObstacle

    obstacle = SinusoidalLinearObstacle((0.23, 0.24, 0.8), axis=(0.0, 1.0, 0.0))
    analytic = geo.CollisionPairs(ur5, environment=[geo.sphere("obs", 0.1, obstacle)])
    by_fd = geo.CollisionPairs(ur5, environment=[geo.sphere("obs", 0.1, lambda t: obstacle.position(t)[0])])
    q, v, a = _rng_state(ur5, 3)
    kin = Kinematics(ur5.model).update(q, v)
    A, F = analytic.distance_terms(kin, t=0.8), by_fd.distance_terms(kin, t=0.8)
    np.testing.assert_allclose(A.d, F.d, atol=1e-12)
    np.testing.assert_allclose(A.zeta, F.zeta, atol=1e-9)
    np.testing.assert_allclose(A.zeta_dot + A.Jdot_qdot, F.zeta_dot + F.Jdot_qdot, atol=1e-6)
    _assert_second_order(analytic, ur5, q, v, a, t=0.8)


def test_penetration_signed_distance_derivatives(ur5):
    """Hull vs sphere/box overlapping the elbow: negative distances (coal EPA) with exact derivatives."""
    data = ur5.model.createData()
    pin.forwardKinematics(ur5.model, data, ur5.q0)
    elbow = data.oMi[3].translation
    env = [geo.sphere("ball", 0.1, elbow + np.array([0.0, 0.08, 0.0])),
           geo.box("crate", [0.1, 0.1, 0.1], elbow + np.array([0.0, 0.0, 0.09]))]
    pairs = geo.CollisionPairs(ur5, environment=env,
                               environment_pairs=[(["forearm_link", "upper_arm_link"], ["ball", "crate"])])
    for seed in range(3):
        q, v, a = _rng_state(ur5, seed, 0.02)
        assert (pairs.distances(q) < 0).sum() >= 3
        _assert_first_order(pairs, ur5, q, v)
        _assert_second_order(pairs, ur5, q, v, a)



def test_cylinder_side_and_cap_second_order(ur5_ball):
    """Robot sphere vs environment cylinders (side: line core with radius; cap: face)."""
    robot = ur5_ball
    c = _ball_centre(robot, robot.q0)
    post = geo.cylinder("post", 0.04, 0.6, c + np.array([0.15, 0.05, 0.0]))  # vertical, beside the ball
    disk = geo.cylinder("disk", 0.3, 0.02, c - np.array([0.02, 0.01, 0.2]))  # flat, below the ball
    pairs = geo.CollisionPairs(robot, environment=[post, disk], environment_pairs=[("tool_ball", ["post", "disk"])])
    for seed in range(3):
        q, v, a = _rng_state(robot, seed, 0.05)
        _assert_first_order(pairs, robot, q, v)
        _assert_second_order(pairs, robot, q, v, a)
        assert pairs.last_features == [("centre", "line"), ("centre", "face")]


def test_moving_environment_split_matches_static_scene(ur5):
    """J and J̇q̇ of a moving scene equal those of the same scene frozen at t; the motion is in ζ, ζ̇."""
    moving = geo.CollisionPairs(ur5, environment=[geo.sphere("o", 0.1, _obstacle_pose),
                                                  geo.box("s", [0.1, 0.2, 0.15], _spinning_box_pose)])
    t = 0.9
    frozen = geo.CollisionPairs(ur5, environment=[geo.sphere("o", 0.1, _obstacle_pose(t)),
                                                  geo.box("s", [0.1, 0.2, 0.15], _spinning_box_pose(t))])
    q, v, _ = _rng_state(ur5, 4)
    kin = Kinematics(ur5.model).update(q, v)
    M, F = moving.distance_terms(kin, t=t), frozen.distance_terms(kin)
    np.testing.assert_allclose(M.d, F.d, atol=1e-12)
    np.testing.assert_allclose(M.J, F.J, atol=1e-12)
    np.testing.assert_allclose(M.Jdot_qdot, F.Jdot_qdot, atol=1e-10)
    assert np.allclose(F.zeta, 0) and np.allclose(F.zeta_dot, 0) and np.abs(M.zeta_dot).max() > 1e-3
