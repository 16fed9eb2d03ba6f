"""The coal step's entry kernels without numba's reference counting (session 14): :func:`~wbcvfi.vfi.geometry_step.
_place_broad` and :func:`~wbcvfi.vfi.geometry_step._query_jets` and their callees compile with
:data:`~wbcvfi.address_table.JIT_NO_REFCOUNT`, read the argument table through views without a meminfo and take
every scratch from the caller (the forward pass's and the broad phase's at the start of the rows' scratch, the end
of AF). Against independent references:

- a step allocates nothing in numba's runtime (no meminfo for an array argument, no np.empty: NRT's allocation
  counters unchanged over :meth:`CoalStep.run`), on a scene with a translating ball, self pairs, a box and a floor,
  with and without q̇; nor does the collision checker's compiled broad phase
  (:class:`~wbcvfi.vfi.geometry_collisions.CollisionChecker`, which still finds coal's collisions);
- the placements written by the step's own forward pass (the pass's scratch poisoned with NaN before each call)
  equal Pinocchio's ``forwardKinematics`` + ``updateGeometryPlacements``;
- the compiled bounds (:func:`~wbcvfi.vfi.geometry_compiled_rows._lower_bounds`: centres and points as scalars, no
  scratch) equal the numpy broad phase (:meth:`~wbcvfi.vfi.geometry_rows.BroadPhase.lower_bounds`) where the
  bounding spheres' bound is not above the cutoff, the spheres' bound (numpy) where it is, and stay below coal's
  distances.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest
from numba.core.runtime import _nrt_python, rtsys

from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi import geometry as geo
from wbcvfi.vfi.geometry_collisions import CollisionChecker
from wbcvfi.vfi.geometry_compiled_rows import _lower_bounds
from wbcvfi.vfi.obstacles import SinusoidalLinearObstacle

# rounding of a chain of ~10 rigid-body products of O(1 m) transforms (test_step_placements.py's bound)
_ROUNDING = 1e-14


def _environment() -> list:
    ball = SinusoidalLinearObstacle([0.3, 0.2, 0.7], a=0.1, b=0.2, omega=0.6, axis=[0.0, 0.3, 1.0])
    return [geo.sphere("ball", 0.1, ball), geo.box("block", [0.3, 0.3, 0.1], [0.5, 0.0, 0.05]),
            geo.halfspace("floor", [0.0, 0.0, 1.0], -0.3)]


def _pairs(robot) -> geo.CollisionPairs:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", geo.PairExcludedWarning)
        return geo.CollisionPairs(robot, self_pairs="all", environment=_environment())


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def _states(robot, rng, n):
    for s in range(n):
        q = robot.q0 + rng.uniform(-1.0, 1.0, robot.nq)
        yield q, rng.uniform(-1.0, 1.0, robot.nv), 0.13 * s


def test_a_step_allocates_nothing_in_numbas_runtime(ur5):
    pairs = _pairs(ur5)
    kin = Kinematics(ur5.model)
    rng = np.random.default_rng(3)
    _nrt_python.memsys_enable_stats()
    fused = 0
    try:
        for i, (q, v, t) in enumerate(_states(ur5, rng, 12)):
            vv = v if i % 2 else None
            kin.update(q, vv, poses=False)
            if pairs.step_jets(kin, t, vv, 0.1, True, True) is None:  # (the first call: the views checked)
                continue
            step = pairs._step
            for _ in range(2):  # (a second call at the same state: the pass not run again)
                before = rtsys.get_allocation_stats()
                out = step.run(kin, t, vv)
                after = rtsys.get_allocation_stats()
                assert out is not None
                assert (after.alloc, after.mi_alloc) == (before.alloc, before.mi_alloc), (before, after)
                fused += 1
    finally:
        _nrt_python.memsys_disable_stats()
    assert fused >= 20


def test_the_collision_checkers_broad_phase_allocates_nothing_and_finds_coals_collisions(ur5):
    checker = CollisionChecker(ur5, _environment(), self_collision=True)
    full = CollisionChecker(ur5, _environment(), self_collision=True)
    full._view = None  # (no broad phase: every pair queried by coal)
    kin = Kinematics(ur5.model)
    rng = np.random.default_rng(9)
    _nrt_python.memsys_enable_stats()
    found = 0
    try:
        for q, _, t in _states(ur5, rng, 30):
            kin.update(q, None)
            checker.check(kin, t)  # (the first call checks the placements view)
            before = rtsys.get_allocation_stats()
            checker._broad_phase()
            after = rtsys.get_allocation_stats()
            assert (after.alloc, after.mi_alloc) == (before.alloc, before.mi_alloc), (before, after)
            got = sorted((c.geom1, c.geom2) for c in checker.check(kin, t))
            assert got == sorted((c.geom1, c.geom2) for c in full.check(kin, t))
            found += len(got)
    finally:
        _nrt_python.memsys_disable_stats()
    assert found > 0


def test_the_steps_own_pass_with_poisoned_scratch_places_as_pinocchio(ur5):
    pairs = _pairs(ur5)
    m = pairs._model
    kin = Kinematics(ur5.model)
    ref_gm = m.gm.copy()
    ref_gd = pin.GeometryData(ref_gm)
    data = ur5.model.createData()
    rng = np.random.default_rng(11)
    placed = 0
    for i, (q, v, t) in enumerate(_states(ur5, rng, 8)):
        kin.update(q, v, poses=False)
        step = getattr(pairs, "_step", None)
        if step is not None:
            step._fs[:] = np.nan  # (the pass's scratch, then the rows')
            step._cs.key = None  # (the step runs the pass itself)
        if pairs.step_jets(kin, t, v, 0.1, True, True) is None:
            continue
        pin.forwardKinematics(ur5.model, data, q)
        for gid, shape in m._moving:
            ref_gm.geometryObjects[gid].placement = shape.placement(t)
        pin.updateGeometryPlacements(ur5.model, data, ref_gm, ref_gd)
        for M, ref in zip(m.gd.oMg, ref_gd.oMg):
            H = ref.homogeneous
            np.testing.assert_allclose(M.rotation, H[:3, :3], rtol=0, atol=_ROUNDING)
            np.testing.assert_allclose(M.translation, H[:3, 3], rtol=0, atol=_ROUNDING)
        placed += step is not None
    assert placed >= 6


@pytest.mark.parametrize("cutoff", [np.inf, 0.1, -np.inf])
def test_bounds_against_numpy_and_coal(ur5, cutoff):
    pairs = _pairs(ur5)
    m, broad, cp = pairs._model, pairs._broad, pairs._compiled
    kin = Kinematics(ur5.model)
    g = m.pair_geoms
    rng = np.random.default_rng(5)
    above = raised = 0
    for s in range(10):
        q, t = ur5.q0 + rng.uniform(-1.2, 1.2, ur5.nq), 0.2 * s
        d = pairs.distances(q, t)
        kin.update(q, None, poses=False)
        m.update(kin.data, t)
        R, pos = (np.ascontiguousarray(a) for a in m.placements())
        lb = np.full(len(g), np.nan)
        _lower_bounds(R, pos, cp._centre, cp._radius, cp._kind, cp._half, cp._plane, cp._box_half, cp.pg, lb,
                      float(cutoff))
        c = np.einsum("gij,gj->gi", R, broad.centre) + pos
        spheres = np.linalg.norm(c[g[:, 0]] - c[g[:, 1]], axis=1) - broad.rsum
        spheres = np.where(np.isfinite(broad.rsum), spheres, -np.inf)
        full = broad.lower_bounds(R, pos)
        past = spheres > cutoff
        np.testing.assert_allclose(lb[~past], full[~past], atol=1e-12, rtol=0)
        np.testing.assert_allclose(lb[past], spheres[past], atol=1e-12, rtol=0)
        assert (lb <= d + 1e-9).all()
        above += int(past.sum())
        raised += int((full[~past] > spheres[~past] + 1e-6).sum())
    if cutoff == np.inf:
        assert above == 0 and raised > 10
    elif cutoff == -np.inf:
        assert above > 50
    else:
        assert above > 10 and raised > 5
