"""coal's distance queries as :class:`~wbcvfi.vfi.geometry_model.PairModel` sets them up (GJK's bounding-box initial
guess, :func:`~wbcvfi.vfi.geometry_model.initial_guess`; ``gjk_tolerance`` 1e-9) hold their accuracy on random
states of real robot pairs: UR5's self pairs with a box and a ball, Talos's legs and arms (the multicontact_table
``legs`` pairs), all convex hulls of the example-robot-data meshes.

Two references, neither the queries under test:

- coal with strict settings on a fresh GeometryData at every state (the fixed default guess, ``gjk_tolerance``
  1e-13, no query history): the distance to ~1e-13 m on polytopes;
- a certificate from the bodies' vertices and faces alone (numpy, placements from Pinocchio): for any unit n the
  slab ``min_{v∈B2} n·v − max_{v∈B1} n·v`` is a lower bound of the distance, and witness points p1 ∈ B1, p2 ∈ B2
  with ``p2 − p1 = d n`` make d an upper bound; p1 and p2 on the supporting planes of n then certify them as
  closest points — including where the closest features are not unique (parallel faces), where the bounding-box
  guess and the default guess may return different points of the same closest sets.

Claims checked (``docs/PERFORMANCE.md``, session 9): |d − d_ref| ≤ tol (1 + d) (coal's default stopping rule:
‖x*‖ ≥ α and it stops at ‖x_k‖ − α ≤ tol (1 + ‖x_k‖)); the normal within sin θ ≤ √((2d + ε) ε) / d, ε = tol (1 + d),
of the reference (‖x_k − x*‖² ≤ ‖x_k‖² − ‖x*‖² for the minimum-norm point x* of the Minkowski difference);
the witness points in their bodies and on the supporting planes, and the slab, to 1e-6 m.
"""

from __future__ import annotations

import os
import warnings

import coal
import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.robots import load_robot
from wbcvfi.vfi import geometry as geo
from wbcvfi.vfi.geometry_model import initial_guess

SEED = int(os.environ.get("WBCVFI_TEST_SEED", "0"))
TOL = 1e-9  # gjk_tolerance of the pair models [m]
INSIDE = 1e-9  # a witness point's largest excursion outside its body's faces [m]
SUPPORT = 1e-6  # witness points off their supporting planes, and d above the slab of its normal [m]
LEGS = [(["leg_left_*"], ["leg_right_*"]), (["arm_*_[3-7]_link"], ["leg_*_[3-4]_link"]),
        (["gripper_*_base_link"], ["leg_*_[3-4]_link"])]


def _body(shape):
    """(vertices (m, 3), face planes (f, 4): a·x ≤ b outward, or None for a ball, radius) in the shape's frame."""
    if isinstance(shape, coal.Sphere):
        return np.zeros((1, 3)), None, shape.radius
    if isinstance(shape, coal.Box):
        h = np.asarray(shape.halfSide)
        V = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
        A = np.vstack([np.eye(3), -np.eye(3)])
        return V, np.c_[A, np.r_[h, h]], 0.0
    V = np.asarray(shape.points())
    T = np.array([[shape.polygons(i)[j] for j in range(3)] for i in range(shape.num_polygons)])
    a, b, c = V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]
    N = np.cross(b - a, c - a)
    keep = np.linalg.norm(N, axis=1) > 1e-14
    N = N[keep] / np.linalg.norm(N[keep], axis=1)[:, None]
    off = np.einsum("ij,ij->i", N, a[keep])
    flip = N @ V.mean(axis=0) > off  # (outward: the centroid is inside)
    N[flip], off[flip] = -N[flip], -off[flip]
    return V, np.c_[N, off], 0.0


def _certificate(body1, M1, body2, M2, d, p1, n):
    """(largest excursion of p1, p2 outside their bodies, largest gap of p1, p2 to their supporting planes of n,
    d − slab(n)) [m], from the bodies' vertices and faces placed at M1, M2 (pin.SE3)."""
    p2 = p1 + d * n
    out, gap = 0.0, 0.0
    lo_hi = []
    for (V, F, r), M, p, s in ((body1, M1, p1, 1.0), (body2, M2, p2, -1.0)):
        W = V @ M.rotation.T + M.translation
        x = M.rotation.T @ (p - M.translation)  # (p in the body's frame)
        out = max(out, float(np.linalg.norm(x) - r) if F is None else float((F[:, :3] @ x - F[:, 3]).max()))
        extreme = float((s * W @ n).max()) + r  # max n·v on body 1, max −n·v on body 2
        gap = max(gap, extreme - s * float(n @ p))
        lo_hi.append(extreme)
    slab = -lo_hi[1] - lo_hi[0]  # min n·v on body 2 − max n·v on body 1
    return out, gap, d - slab


def _reference(gm):
    gd = pin.GeometryData(gm)
    for req in gd.distanceRequests:
        req.gjk_tolerance, req.enable_signed_distance = 1e-13, True
        req.gjk_initial_guess = coal.GJKInitialGuess.DefaultGuess
    return gd


def _check(robot, pairs, states):
    """Every separated pair at every state (queried in order on one model, as in a control loop)."""
    m = pairs._model
    gm = m.gm
    shapes = [o.geometry for o in gm.geometryObjects]
    bodies = [_body(s) for s in shapes]
    data = robot.model.createData()
    worst = {"d": 0.0, "angle": 0.0, "out": 0.0, "gap": 0.0, "slab": 0.0}
    checked = moved = 0
    for q in states:
        pin.forwardKinematics(robot.model, data, q)
        d, p1, n = m.compute(data)
        ref = _reference(gm)
        pin.updateGeometryPlacements(robot.model, data, gm, ref)
        pin.computeDistances(gm, ref)
        for i, (g1, g2) in enumerate(m.pair_geoms):
            r = ref.distanceResults[i]
            d_ref = r.min_distance
            if not d_ref > 1e-6:  # (penetration: EPA, not GJK's stopping rule)
                continue
            checked += 1
            eps = TOL * (1 + d_ref)
            assert abs(d[i] - d_ref) <= eps + 1e-12, (pairs.pairs[i], d[i], d_ref)
            sin = np.linalg.norm(np.cross(n[i], r.normal))
            assert sin <= np.sqrt((2 * d_ref + eps) * eps) / d_ref + 1e-12, (pairs.pairs[i], sin, d_ref)
            out, gap, slab = _certificate(bodies[g1], m._oMg[g1], bodies[g2], m._oMg[g2], d[i], p1[i], n[i])
            assert out <= INSIDE and gap <= SUPPORT and -INSIDE <= slab <= SUPPORT, (pairs.pairs[i], out, gap, slab)
            moved += np.linalg.norm(p1[i] - r.getNearestPoint1()) > 1e-6
            for key, x in (("d", abs(d[i] - d_ref)), ("angle", sin), ("out", out), ("gap", gap), ("slab", slab)):
                worst[key] = max(worst[key], x)
    return checked, moved, worst


def _pairs(robot, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", geo.PairExcludedWarning)
        return geo.CollisionPairs(robot, **kw)


def test_the_pair_models_use_the_bounding_box_guess_where_it_applies():
    """Hull, box and ball pairs take coal's bounding-box guess; halfspace and mesh (BVH) pairs keep the default."""
    ur5 = load_robot("ur5")
    pairs = _pairs(ur5, self_pairs="all", environment=[geo.box("crate", [0.2, 0.3, 0.25], [0.5, -0.3, 0.3]),
                                                      geo.halfspace("floor", [0, 0, 1], -0.05)])
    shapes = [o.geometry for o in pairs._model.gm.geometryObjects]
    guesses = {(type(shapes[a]).__name__, type(shapes[b]).__name__): req.gjk_initial_guess
               for req, (a, b) in zip(pairs._model.gd.distanceRequests, pairs._model.pair_geoms)}
    assert guesses[("Convex", "Convex")] == coal.GJKInitialGuess.BoundingVolumeGuess
    assert guesses[("Convex", "Box")] == coal.GJKInitialGuess.BoundingVolumeGuess
    assert guesses[("Convex", "Halfspace")] == coal.GJKInitialGuess.DefaultGuess
    mesh = ur5.collision_model.geometryObjects[0].geometry
    assert isinstance(mesh, coal.BVHModelBase)
    assert initial_guess(mesh, shapes[0]) == coal.GJKInitialGuess.DefaultGuess
    assert initial_guess(coal.Sphere(0.1), shapes[0]) == coal.GJKInitialGuess.BoundingVolumeGuess


def test_ur5_queries_hold_their_accuracy_on_random_states():
    ur5 = load_robot("ur5")
    pairs = _pairs(ur5, self_pairs="all", environment=[
        geo.box("crate", [0.2, 0.3, 0.25], pin.SE3(pin.rpy.rpyToMatrix(0.3, -0.2, 0.5), np.array([0.5, -0.3, 0.3]))),
        geo.sphere("ball", 0.1, [0.35, 0.25, 0.45])])
    rng = np.random.default_rng(SEED)
    states = rng.uniform(-np.pi, np.pi, (150, ur5.nq))
    checked, moved, worst = _check(ur5, pairs, states)
    assert checked > 1500, checked


def test_talos_legs_queries_hold_their_accuracy_on_random_states():
    """The multicontact_table ``legs`` self pairs (hulls of 37–953 vertices) about the half-sitting posture, the
    base anywhere: the arms moved, the legs either moved as well or within 1e-7–1e-6 rad of the posture, where the
    soles are nearly parallel 3.6 cm apart (as with the feet held in the experiment: the pair whose witness points
    the guess moves there, and GJK's hardest case, d to ~1e-9 m and n to ~3e-6 rad at tol 1e-9)."""
    talos = load_robot("talos")
    pairs = _pairs(talos, self_pairs=LEGS)
    rng = np.random.default_rng(SEED)
    lo, hi = talos.model.lowerPositionLimit, talos.model.upperPositionLimit
    states = []
    for k in range(45):
        q = talos.q0.copy()
        dq = rng.normal(scale=0.3, size=talos.nq - 7)
        dq[:12] *= (1e-7 / 0.3, 1e-6 / 0.3, 1.0)[k % 3]  # (the legs' 12 joints)
        q[7:] = np.clip(q[7:] + dq, lo[7:], hi[7:])
        q[:3] += rng.normal(scale=0.5, size=3)
        q[3:7] = pin.Quaternion(pin.exp3(rng.normal(scale=0.5, size=3))).coeffs()
        states.append(q)
    checked, moved, worst = _check(talos, pairs, states)
    assert checked > 3000 and moved >= 5, (checked, moved)  # (non-unique closest points among them, certified)
