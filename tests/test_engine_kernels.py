"""The engine's small compiled kernels against their numpy references (issue 8, per-step speed).

- :meth:`JointLimits.box` (:func:`~wbcvfi.engine.limits.box_kernel`) against :meth:`JointLimits.velocity_box` /
  :meth:`JointLimits.acceleration_box` + :func:`~wbcvfi.engine.limits.merge_box` (the numpy formulas (4.1), (4.6));
- :func:`~wbcvfi.control.compiled.stack_rows` against the rows written out in numpy (VFI rows, box, general rows);
- :func:`~wbcvfi.vfi.geometry_compiled_rows.failed_queries` against the numpy mask of failed coal queries.
"""

from __future__ import annotations

import numpy as np
import pytest

from wbcvfi.control.compiled import stack_rows
from wbcvfi.engine.limits import JointLimits, merge_box
from wbcvfi.robots import load_robot
from wbcvfi.vfi.geometry_compiled_rows import failed_queries


@pytest.mark.parametrize("robot", ["ur5", "talos_upper_body", "talos"])
def test_box_kernel_matches_numpy_limits(robot: str) -> None:
    """Bit-identical boxes at random states (inside and past the limits, fast joints), with and without the
    user's bounds and an acceleration / velocity limit, crossing sides included; free-flyer coordinates free."""
    m = load_robot(robot).model
    rng = np.random.default_rng(3)
    lo_q = np.where(np.abs(m.lowerPositionLimit) < 1e10, m.lowerPositionLimit, -1.0)
    hi_q = np.where(np.abs(m.upperPositionLimit) < 1e10, m.upperPositionLimit, 1.0)
    crossed = 0
    for limits in (JointLimits(), JointLimits(velocity=False), JointLimits(position=False),
                   JointLimits(gain=2.0, eta_d=5.0, eta_p=3.0, velocity_gain=7.0)):
        for i in range(60):
            q = rng.uniform(lo_q, hi_q) + rng.normal(scale=0.3, size=m.nq) * (i % 4 == 0)
            v = rng.normal(scale=4.0, size=m.nv)
            for order in (1, 2):
                for a_max in (None, 1.5, 40.0):
                    lu = rng.normal(size=m.nv) - 2.0 if i % 3 == 0 else None
                    hu = rng.normal(size=m.nv) + 2.0 if i % 5 == 0 else None
                    l2, h2 = (limits.velocity_box(m, q) if order == 1 else limits.acceleration_box(m, q, v))
                    ref = merge_box(lu, hu, l2, h2, a_max)
                    got = limits.box(m, order, q, v, lu, hu, a_max)
                    np.testing.assert_array_equal(got[0], ref[0])
                    np.testing.assert_array_equal(got[1], ref[1])
                    assert np.all(got[0] <= got[1])
                    crossed += int(np.sum((l2 > h2) | (lu is not None and np.any(lu > h2))))
    assert crossed > 0  # the midpoint branch was exercised


def test_stack_rows_matches_numpy_rows() -> None:
    """VFI rows (switched-off ones left out), finite box sides and general rows, in that order."""
    rng = np.random.default_rng(5)
    n = 7
    for case in range(50):
        k, r = int(rng.integers(0, 6)), int(rng.integers(0, 4))
        Cq, bq = rng.normal(size=(n, k)), rng.normal(size=k)
        live = rng.random(k) > 0.3
        lower = np.where(rng.random(n) > 0.4, rng.normal(size=n) - 1, -np.inf)
        upper = np.where(rng.random(n) > 0.4, rng.normal(size=n) + 1, np.inf)
        C, c = rng.normal(size=(r, n)), rng.normal(size=r)
        il, iu = np.flatnonzero(np.isfinite(lower)), np.flatnonzero(np.isfinite(upper))
        ref_C = np.hstack([Cq[:, live], np.eye(n)[:, il], -np.eye(n)[:, iu], -C.T])
        ref_b = np.concatenate([bq[live], lower[il], -upper[iu], -c])
        no_box = case % 4 == 0
        got_C, got_b, finite = stack_rows(Cq, bq, live, np.zeros(0) if no_box else lower,
                                          np.zeros(0) if no_box else upper, C, c)
        if no_box:
            ref_C, ref_b = np.hstack([Cq[:, live], -C.T]), np.concatenate([bq[live], -c])
        np.testing.assert_array_equal(got_C, ref_C)
        np.testing.assert_array_equal(got_b, ref_b)
        assert finite
    bq[0] = np.nan if bq.size else 0.0
    if bq.size:
        live[:] = True
        assert not stack_rows(Cq, bq, live, lower, upper, C, c)[2]  # a NaN bound is reported
        bq[0] = 4.5e299  # (finite, but its square overflows: refused like the numpy check bqᵀbq)
        assert not stack_rows(Cq, bq, live, lower, upper, C, c)[2]


def test_failed_queries_matches_numpy_mask() -> None:
    """Pairs read with a non-finite or absurd distance, or (where witnesses are read) non-finite p1 or n."""
    rng = np.random.default_rng(7)
    for _ in range(100):
        k = int(rng.integers(1, 12))
        d = rng.normal(size=k)
        d[rng.random(k) < 0.2] = np.nan
        d[rng.random(k) < 0.2] = -1.8e308
        d[rng.random(k) < 0.1] = np.inf
        p1, nrm = rng.normal(size=(k, 3)), rng.normal(size=(k, 3))
        p1[rng.random((k, 3)) < 0.05] = np.nan
        nrm[rng.random((k, 3)) < 0.05] = np.inf
        read, witness = rng.random(k) > 0.3, rng.random(k) > 0.3
        ref = read & ~(np.abs(d) <= 1e6)
        out = np.empty(k, bool)
        assert failed_queries(d, None, None, read, None, 1e6, out) == bool(ref.any())
        np.testing.assert_array_equal(out, ref)
        ref = ref | (witness & ~(np.isfinite(p1).all(axis=1) & np.isfinite(nrm).all(axis=1)))
        assert failed_queries(d, p1, nrm, read, witness, 1e6, out) == bool(ref.any())
        np.testing.assert_array_equal(out, ref)
