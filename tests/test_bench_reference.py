"""The benchmarks' machine yardstick (``wbcvfi.benchmarks.reference``): each workload computes what it says,
checked against numpy and a closed-form bracket, and the report's contract. No timing is asserted."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wbcvfi.benchmarks import reference as R


def test_the_workloads_compute_what_they_claim():
    rng = np.random.default_rng(3)
    ab = rng.normal(size=(50, 2))
    items = [R._Item(float(a), float(b)) for a, b in ab]
    expected = np.where(ab[:, 0] > 0, ab[:, 0] * ab[:, 1], np.abs(ab[:, 1])).sum()
    assert math.isclose(R._python(items), expected, rel_tol=1e-12)
    v, M = rng.normal(size=6), rng.normal(size=(6, 6))
    assert math.isclose(R._numpy(v, M), float(np.sum((M @ v + v) ** 2)), rel_tol=1e-12)
    V, s = rng.normal(size=(300, 3)), np.array([0.48, 0.6, 0.64])
    top, hmax = R._scan(V, s)
    assert top == int(np.argmax(V @ s)) and math.isclose(hmax, float(np.max(V @ s)), rel_tol=1e-12)


def test_the_coal_workload_is_a_200_vertex_hull_against_a_ball():
    P = R.hull_points()
    axes = np.array(R.HULL_AXES)
    assert np.allclose(np.sum((P / axes) ** 2, axis=1), 1.0, rtol=0, atol=1e-12)  # on the ellipsoid's surface
    assert R.hull().num_points == 200  # every point a vertex of the workload's hull
    d = R._workloads()["coal"]()
    # the hull lies in the box |x| <= axes and holds its vertices: the ball (centre c, radius 0.05 m) is farther
    # than the box and nearer than the nearest vertex
    c = np.array([0.25, 0.05, 0.02])
    box = float(np.linalg.norm(np.maximum(np.abs(c) - axes, 0.0)))
    nearest_vertex = float(np.min(np.linalg.norm(P - c, axis=1)))
    assert box - 0.05 + 1e-3 < d <= nearest_vertex - 0.05 + 1e-9  # (+1 mm: the hull is inside its box; 1e-9: GJK)


def test_reference_reports_every_part_and_their_total():
    ref = R.reference(rounds=10)
    assert set(ref) == {*R.REFERENCE_PARTS, "total"}
    assert all(math.isfinite(x) and x > 0 for x in ref.values())
    assert math.isclose(ref["total"], sum(ref[k] for k in R.REFERENCE_PARTS), rel_tol=1e-12)
    state = R.machine_state()
    assert set(state) == {"load_average", "reference_us"}
    assert state["load_average"] is None or len(state["load_average"]) == 3
    with pytest.raises(ValueError, match="rounds must be >= 10"):
        R.reference(rounds=3)
