"""The collision checker's broad phase (bounding spheres) skips only pairs that cannot be in collision."""

from __future__ import annotations

import numpy as np
import pytest

from wbcvfi.robots import load_robot
from wbcvfi.vfi import geometry as geo
from wbcvfi.vfi.geometry_collisions import _bounding_spheres


@pytest.fixture(scope="module")
def talos():
    return load_robot("talos_upper_body")


def _scene() -> list:
    return [geo.box("crate", [0.3, 0.4, 0.2], [0.45, 0.1, 0.9]), geo.sphere("ball", 0.12, [0.35, -0.3, 1.0]),
            geo.halfspace("floor", [0, 0, 1], 0.55), geo.plane("wall", [0, -1, 0], -0.6),
            geo.sphere("mover", 0.08, lambda t: np.array([0.3, 0.2, 0.7 + 0.4 * t]))]


def _all_pairs(checker: geo.CollisionChecker) -> geo.CollisionChecker:
    checker._view = None  # (no broad phase: coal queries every pair, as before it existed)
    return checker


@pytest.mark.parametrize("margin", [0.0, 0.02])
def test_broad_phase_finds_every_collision_of_the_full_query(talos, margin):
    broad = geo.CollisionChecker(talos, _scene(), margin=margin)
    full = _all_pairs(geo.CollisionChecker(talos, _scene(), margin=margin))
    hit_steps, queried = 0, []
    for seed in range(30):
        q = talos.random_configuration(seed)
        t = (seed % 5) / 4.0
        a = {(c.geom1, c.geom2, c.kind) for c in broad.check(q, t)}
        b = {(c.geom1, c.geom2, c.kind) for c in full.check(q, t)}
        assert a == b, seed
        hit_steps += bool(b)
        queried.append(broad.last_queried)
    assert hit_steps >= 5  # collisions were found (with and without the broad phase)
    assert np.median(queried) < 0.3 * len(broad)  # and most pairs were skipped
    assert full.last_queried == len(full)


def test_bounding_spheres_contain_every_mesh_vertex(talos):
    gm = talos.collision_model
    centre, radius = _bounding_spheres(gm)
    checked = 0
    ring = np.array([[np.cos(a), np.sin(a)] for a in np.linspace(0, 2 * np.pi, 73)])
    for i, obj in enumerate(gm.geometryObjects):
        g = obj.geometry
        kind = type(g).__name__
        if kind.startswith("BVHModel"):
            v = np.asarray(g.vertices())  # the mesh's own vertices
        elif kind == "Box":
            v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * np.asarray(g.halfSide)
        elif kind == "Cylinder":  # the rims of both caps
            v = np.vstack([np.c_[g.radius * ring, np.full(len(ring), z)] for z in (-g.halfLength, g.halfLength)])
        else:
            raise AssertionError(f"no vertex set for {kind}")
        assert np.linalg.norm(v - centre[i], axis=1).max() <= radius[i] + 1e-12, (obj.name, kind)
        checked += 1
    assert checked == len(gm.geometryObjects)


def test_unbounded_shapes_are_always_queried(talos):
    checker = geo.CollisionChecker(talos, [geo.halfspace("floor", [0, 0, 1], -5.0)], self_collision=False)
    _, radius = _bounding_spheres(checker.gm)
    assert np.isinf(radius[-1])
    assert not checker.check(talos.q0)  # five metres below: no collision, but the pairs were queried
    assert checker.last_queried == len(checker)
    lifted = geo.CollisionChecker(talos, [geo.halfspace("floor", [0, 0, 1], 0.9)], self_collision=False)
    assert lifted.check(talos.q0)
