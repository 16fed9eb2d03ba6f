"""The coal step's temporal lower bound (:mod:`wbcvfi.vfi.geometry_coherence`) against independent references:

- the reaches against a brute-force maximum over the vertices (hulls of Talos and UR5) and over dense surface
  samples of the primitives;
- the bound d0 − δ_A − δ_B − margin against coal's exact distances (tolerance 1e-12) of real hull pairs (Talos legs,
  UR5 links) after random rigid displacements of both bodies, small and large, pure rotations about far points
  included: never above; for a zero displacement exactly d0 − margin; a broken bound (no rotation term) is caught;
- the step (:class:`~wbcvfi.vfi.geometry_step.CoalStep`) against the sphere-only broad phase of the general path
  (``row_jets(*terms_arrays(..., cut=True))``) on an identical scene driven by the same calls along a smooth Talos
  trajectory with state jumps, and on a replayed multicontact_table trajectory: the same rows on, those rows equal
  in every column, the off rows' d ≤ the sphere-only d and past the threshold, fewer exact queries, and every
  skipped pair's reported d ≤ coal's exact distance.
"""

from __future__ import annotations

import warnings

import coal
import numpy as np
import pytest

from wbcvfi.engine.items import row_jets
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi import geometry as geo
from wbcvfi.vfi.geometry_coherence import coherence_margin, geometry_reach, reaches, remember_all, temporal_bounds
from wbcvfi.vfi.geometry_rows import bounding_sphere, polytope_vertices


def _rotation(rng: np.random.Generator, angle: float | None = None) -> np.ndarray:
    """A random rotation (uniform, or by ``angle`` [rad] about a random axis)."""
    if angle is None:
        Q, Rr = np.linalg.qr(rng.normal(size=(3, 3)))
        Q = Q * np.sign(np.diag(Rr))
        return Q if np.linalg.det(Q) > 0 else -Q
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _legs_pairs(robot, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", geo.PairExcludedWarning)
        return geo.CollisionPairs(robot, self_pairs=[(["leg_left_*"], ["leg_right_*"]), (["arm_*"], ["leg_*"])],
                                  environment=[geo.box("table_top", [0.6, 1.0, 0.04], [0.65, 0.0, 0.7])], **kw)


def _ur5_pairs(**kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", geo.PairExcludedWarning)
        return geo.CollisionPairs(load_robot("ur5"), self_pairs="all",
                                  environment=[geo.sphere("ball", 0.1, [0.4, 0.1, 0.5]),
                                               geo.halfspace("floor", [0.0, 0.0, 1.0], -0.3)], **kw)


@pytest.fixture(scope="module")
def talos():
    return load_robot("talos")


@pytest.fixture(scope="module")
def scenes(talos):
    return {"talos": _legs_pairs(talos), "ur5": _ur5_pairs()}


# ------------------------------------------------------------------------------------------ reaches
def test_reaches_equal_the_brute_force_maximum(scenes):
    """Hull and box reaches: the maximum vertex distance from the bounding sphere's centre (rounded up by at most
    1e-11 m); a primitive's: at least the maximum over dense surface samples and at most 1e-3 above it; a plane
    and a halfspace: infinite."""
    checked = 0
    for pairs in scenes.values():
        shapes = [o.geometry for o in pairs._model.gm.geometryObjects]
        rho = reaches(shapes, pairs._compiled._centre)
        for g, shape in enumerate(shapes):
            V = polytope_vertices(shape)
            if V is None:
                continue
            brute = max(float(np.linalg.norm(v - pairs._compiled._centre[g])) for v in V)
            assert brute <= rho[g] <= brute + 1e-11
            checked += 1
    assert checked > 20
    rng = np.random.default_rng(0)
    u = rng.normal(size=(20000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    samples = {  # (shape, surface points in its frame)
        "sphere": (coal.Sphere(0.07), 0.07 * u),
        "capsule": (coal.Capsule(0.05, 0.3), 0.05 * u + np.c_[0 * u[:, :2], 0.15 * np.sign(u[:, 2])]),
        "cylinder": (coal.Cylinder(0.04, 0.2), np.c_[0.04 * u[:, :2] / np.linalg.norm(u[:, :2], axis=1)[:, None],
                                                     0.1 * np.sign(u[:, 2])]),
        "cone": (coal.Cone(0.04, 0.2), np.c_[0.04 * u[:, :2] / np.linalg.norm(u[:, :2], axis=1)[:, None],
                                             np.full(len(u), -0.1)]),
        "ellipsoid": (coal.Ellipsoid(0.1, 0.2, 0.05), u * [0.1, 0.2, 0.05]),
    }
    for name, (shape, X) in samples.items():
        for centre in (np.zeros(3), np.array([0.01, -0.02, 0.03])):
            brute = float(np.linalg.norm(X - centre, axis=1).max())
            r = geometry_reach(shape, centre)
            slack = 1e-3 + 2 * np.linalg.norm(centre)  # (about an offset centre: reach about 0 + |centre|)
            assert brute <= r <= brute + slack, name
    for shape in (coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.1), coal.Plane(np.array([0.0, 1.0, 0.0]), 0.0)):
        assert geometry_reach(shape, np.zeros(3)) == np.inf


# ------------------------------------------------------------------------------------------ the bound
def _distance(g1, M1, g2, M2, tol):
    req = coal.DistanceRequest()
    req.gjk_tolerance = tol
    req.epa_tolerance = tol
    res = coal.DistanceResult()
    return coal.distance(g1, coal.Transform3s(M1[0], M1[1]), g2, coal.Transform3s(M2[0], M2[1]), req, res)


def _displacement(rng, kind, centre_world):
    """(R_delta, p_delta) applied as x -> R_delta x + p_delta to a body's world placement."""
    if kind == "none":
        return np.eye(3), np.zeros(3)
    if kind == "small":
        return _rotation(rng, rng.uniform(0, 0.01)), rng.normal(scale=0.003, size=3)
    if kind == "spin":  # (about its own centre: only the rotation term sees it)
        R = _rotation(rng, rng.uniform(0.1, 1.0))
        return R, centre_world - R @ centre_world
    if kind == "rotation about a far point":  # (a pure rotation: moves the body a lot)
        R = _rotation(rng, rng.uniform(0.05, 0.6))
        pivot = centre_world + rng.normal(scale=0.5, size=3)
        return R, pivot - R @ pivot
    return _rotation(rng), rng.normal(scale=0.5, size=3)  # (a large jump)


def _bound_cases(pairs, rng, n_pairs, trials):
    """(bound, exact distance, kind) of random displacements of separated hull pairs of ``pairs``."""
    m = pairs._model
    shapes = [o.geometry for o in m.gm.geometryObjects]
    centre = pairs._compiled._centre
    rho = reaches(shapes, centre)
    margin = coherence_margin(pairs._tol)
    pg = np.ascontiguousarray(m.pair_geoms, dtype=np.int64)
    hulls = [i for i, (a, b) in enumerate(pg) if np.isfinite(rho[a]) and np.isfinite(rho[b])]
    out = []
    for i in rng.choice(hulls, size=min(n_pairs, len(hulls)), replace=False):
        a, b = pg[i]
        for _ in range(trials):
            R = np.stack([_rotation(rng) for _ in range(len(shapes))])
            pos = rng.normal(scale=0.02, size=(len(shapes), 3))
            pos[b] = pos[a] + rng.normal(scale=0.15, size=3)
            d0 = _distance(shapes[a], (R[a], pos[a]), shapes[b], (R[b], pos[b]), pairs._tol)
            if not d0 > 1e-4:
                continue
            d0s, M0 = np.zeros(len(pg)), np.zeros((len(pg), 2, 12))
            measured = np.zeros(len(pg), np.bool_)
            measured[i] = True
            dd = np.full(len(pg), np.nan)
            dd[i] = d0
            remember_all(R, pos, centre, pg, dd, measured, d0s, M0)
            for kind in ("none", "small", "spin", "rotation about a far point", "jump"):
                R2, pos2 = R.copy(), pos.copy()
                for g in (a, b):
                    Rd, pd = _displacement(rng, kind, R[g] @ centre[g] + pos[g])
                    R2[g], pos2[g] = Rd @ R[g], Rd @ pos[g] + pd
                lb = np.empty(len(pg))
                temporal_bounds(R2, pos2, centre, rho, margin, pg, d0s, M0, lb)
                half = np.empty(len(pg))  # (a broken bound: the rotation term left out)
                temporal_bounds(R2, pos2, centre, np.where(np.isfinite(rho), 0.0, np.inf), margin, pg, d0s, M0, half)
                exact = _distance(shapes[a], (R2[a], pos2[a]), shapes[b], (R2[b], pos2[b]), 1e-12)
                out.append((lb[i], half[i], exact, d0, margin[0] + margin[1] * (1 + d0), kind))
            assert np.isneginf(np.delete(lb, i)).all()  # (no bound for the pairs never measured)
    return out


@pytest.mark.parametrize("scene", ["talos", "ur5"])
def test_bound_is_below_coal_exact_distance(scenes, scene):
    """On random displacements of real hull pairs: bound ≤ coal's exact distance (tolerance 1e-12), equal to
    d0 − margin for no displacement, informative (> 0) after small ones; without the rotation term it fails."""
    cases = _bound_cases(scenes[scene], np.random.default_rng(4), 25, 4)
    assert len(cases) > 75
    broken = useful = 0
    for lb, half, exact, d0, margin, kind in cases:
        assert lb <= exact, (kind, lb, exact)
        if kind == "none":
            assert lb == d0 - margin
        if kind == "small":
            useful += lb > 0.0
        broken += half > exact
    assert useful > 0.5 * len(cases) / 5 and broken > 5


def test_remember_keeps_the_last_separated_query():
    """remember: a measured separated pair's d0 and placements are stored; a measured touching or NaN pair loses its
    bound; an unmeasured pair keeps its own; ``measured`` is cleared."""
    rng = np.random.default_rng(1)
    R, pos, centre = np.stack([_rotation(rng) for _ in range(3)]), rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    pg = np.array([[0, 1], [1, 2], [0, 2]], np.int64)
    d0, M0 = np.array([0.5, 0.5, 0.5]), np.zeros((3, 2, 12))
    measured = np.array([True, True, False])
    remember_all(R, pos, centre, pg, np.array([0.2, np.nan, 0.3]), measured, d0, M0)
    np.testing.assert_array_equal(d0, [0.2, 0.0, 0.5])
    assert not measured.any()  # (cleared: read once)
    np.testing.assert_array_equal(M0[0, 1, :9], R[1].reshape(-1))
    np.testing.assert_allclose(M0[0, 1, 9:], R[1] @ centre[1] + pos[1], rtol=0, atol=1e-15)
    assert not M0[2].any()


# ------------------------------------------------------------------------------------------ the step
def _compare(fast, slow, kin, t, v, within, mon):
    """One step of both: the rows on and their values equal, the off rows' d ≤ the sphere-only d and past the
    threshold; returns (pairs queried by the step, by the sphere-only broad phase)."""
    got = fast.step_jets(kin, t, v, within, True, True, mon)
    want = row_jets(*slow.terms_arrays(kin, t, v is not None, within, cut=True), v, True)
    assert got is not None
    off = fast._step.off.copy()
    want_off = ~np.asarray(slow.last_active, bool) | (want[:, 0] - mon[0] > mon[2])
    np.testing.assert_array_equal(off, want_off)
    assert got[~off].tobytes() == want[~off].tobytes()
    np.testing.assert_array_equal(got[off, 1:], want[off, 1:])  # (J = 0, ζ, J̇q̇: those of an unused row)
    assert (got[off, 0] <= want[off, 0]).all() and (got[off, 0] > within).all()
    np.testing.assert_array_equal(fast.last_active, slow.last_active)
    k = len(fast.pairs)
    exact = np.ones(k, bool) if fast.last_exact is None else fast.last_exact
    skipped = np.flatnonzero(~exact)
    if len(skipped):  # (the reported bounds of the pairs not queried: ≤ coal's distances)
        assert (got[skipped, 0] <= slow.exact_distances(kin, t, skipped)).all()
    return int(fast._step._active.sum()), int(slow._compiled.broad_phase(*slow._placed(kin, t), within)[1].sum())


def test_step_equals_the_sphere_only_rows_and_queries_fewer_pairs(talos):
    """A smooth Talos trajectory (1 ms steps), then jumps far away and back: the step's rows equal the general path's
    (sphere-only broad phase) wherever on; it queries fewer pairs on the smooth part, and a jump is handled."""
    fast, slow = _legs_pairs(talos), _legs_pairs(talos)
    kin = Kinematics(talos.model)
    rng = np.random.default_rng(6)
    q0 = talos.q0.copy()
    w = rng.uniform(0.5, 2.0, talos.nv - 6)
    amp = rng.uniform(0.05, 0.25, talos.nv - 6)
    within, mon = 0.06, np.array([0.01, 1.0, 0.05])
    counts = []
    for s in range(120):
        t = 1e-3 * s if s < 100 else 1e-3 * s + 0.5 * (s % 2)  # (the last steps jump back and forth)
        q = q0.copy()
        q[7:] += amp * np.sin(w * t) + (0.4 * rng.uniform(-1, 1, talos.nv - 6) if s >= 100 else 0.0)
        q = np.clip(q, talos.model.lowerPositionLimit, talos.model.upperPositionLimit)
        v = np.r_[np.zeros(6), amp * w * np.cos(w * t)]
        kin.update(q, v, poses=False)
        counts.append(_compare(fast, slow, kin, t, v if s % 3 else None, within, mon))
    counts = np.array(counts)
    assert counts[:, 0].sum() < counts[:, 1].sum() - 50  # (fewer exact queries)
    assert (counts[:, 0] <= counts[:, 1]).all()


@pytest.mark.slow
def test_replayed_multicontact_queries_fewer_pairs_with_the_same_rows():
    """multicontact_table contact_area_task: the legs constraint's pairs (two identical scenes) on 80 of the
    controller's states: the same rows as the sphere-only broad phase, fewer exact queries (about 22 for 29)."""
    from cases import first_phase
    from wbcvfi.engine.items import CoalConstraint
    from wbcvfi.runner import scene as scn

    cfg, _, ctrl, mode, plant = first_phase("experiments/multicontact_table.yaml", "contact_area_task")
    states = []
    for _ in range(80):
        s = plant.state
        v = s.v if mode == "torque" else None
        states.append((s.q.copy(), None if v is None else v.copy(), s.t))
        plant.step(ctrl.step(s.q.copy(), v, s.t))
    legs = [c for c in scn.build_scene(cfg).constraints + scn.build_scene(cfg).constraints
            if isinstance(c, CoalConstraint) and c.name == "legs"]
    fast, slow = legs[0].pairs, legs[1].pairs
    within = legs[0].d_safe + legs[0].influence
    mon = np.array([legs[0].d_safe, 1.0, legs[0].influence])
    kin = Kinematics(fast.robot.model)
    counts = []
    for q, v, t in states:
        kin.update(q, v, poses=False)
        counts.append(_compare(fast, slow, kin, t, v, within, mon))
    counts = np.array(counts[1:])
    assert np.median(counts[:, 0]) < np.median(counts[:, 1]) - 3
