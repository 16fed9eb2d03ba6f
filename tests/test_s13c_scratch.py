"""The coal rows' compiled stages with the caller's scratch (session 13): :func:`~wbcvfi.vfi.geometry_compiled._classify`
and :func:`~wbcvfi.vfi.geometry_compiled_rows._assemble` take their scratch arrays from the caller (packed at the end
of :class:`~wbcvfi.vfi.geometry_step.CoalStep`'s AF, AI; :meth:`CompiledPairRows.scratch`) and run without numba's
reference counting. Their outcomes must not depend on what the scratch held before (every scratch entry read is
written first in the same call), and they must stay inside the sizes of
:meth:`~wbcvfi.vfi.geometry_compiled_rows.CompiledPairRows.scratch_sizes`:

- the fused step with its scratch poisoned (NaN, and indices 0 / the largest one) before every call, and the stage
  arrays each call rewrites (row points, features' D, T1, T2, kinds, face flags, known, row distances, gaps, plane
  sides, ok: with features, stage 1 no longer fills known, face, kinds, T1, T2 before its pair loop, which writes
  them for every pair; the jets of rows without derivatives are set, not summed, for a finite q̇), gives exactly
  the general path's jets (``row_jets(*terms_arrays(...))``, itself checked against the numpy oracle and finite
  differences in ``test_coal_compiled.py``), with the same ``last_*`` state, on scenes with curvature features,
  contact rows, far pairs and a translating ball;
- the general path's stages, given scratch arrays of exactly those sizes inside larger guarded buffers, write
  some of the scratch and nothing past it, and give the same rows as with fresh scratch.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

from test_coal_closed_loop import _tilted_box
from test_coal_step import _random_q, _same_state, _translating_environment

from wbcvfi.engine.items import row_jets
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi import geometry as geo


def _pairs(robot, environment, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", geo.PairExcludedWarning)
        return geo.CollisionPairs(robot, self_pairs="all", environment=environment, **kw)


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def _near_parallel(ur5):
    """UR5's flange 4 mm from a slightly tilted box face (contact rows, faces, edges: test_coal_compiled's scene)."""
    q0 = np.array([0.3, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
    data = ur5.model.createData()
    pin.framesForwardKinematics(ur5.model, data, q0)
    axis = data.oMf[ur5.frame_id("tool0")].rotation[:, 2]
    table = _tilted_box(ur5, q0, ["wrist_3_link_0", "ee_link_0"], axis, (0.3, -0.2), 0.004, "table")
    return q0, [table], {"environment_pairs": [(["forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link",
                                                  "ee_link"], ["table"])]}


#: the stage arrays every call of stage 1 writes in full (poisoned with these values before each call)
STAGE_POISON = {"P": np.nan, "D": np.nan, "T1": np.nan, "T2": np.nan, "d_row": np.nan, "gaps": np.nan, "kinds": 99,
                "plane_side": 7, "face": True, "known": True, "ok": True}


def _poison(step, rng):
    """The step's scratch and the stage arrays that each call rewrites, overwritten with values no call leaves."""
    step._fs[:] = np.nan
    step._ks[:] = 0 if rng.uniform() < 0.5 else step._ks.size - 1
    for name, value in STAGE_POISON.items():
        step.stage[name][...] = value


@pytest.mark.parametrize("scene", ["near_parallel", "translating"])
def test_fused_step_ignores_what_its_scratch_held(ur5, scene, monkeypatch):
    """(The step's temporal bound off, as in test_coal_step's comparisons: the general path has the sphere-only
    broad phase; with the bound the off rows of the pairs it skips carry another lower bound,
    test_s13a_temporal_bound.py.)"""
    from wbcvfi.vfi.geometry_step import CoalStep

    monkeypatch.setattr(CoalStep, "temporal_bound", False)
    if scene == "near_parallel":
        q0, env, kw = _near_parallel(ur5)
        scale = 1e-3
        make = lambda: _pairs(ur5, env, **kw)  # noqa: E731
    else:
        q0, scale = ur5.q0, 0.9
        make = lambda: _pairs(ur5, _translating_environment())  # noqa: E731
    fast, slow = make(), make()
    rng = np.random.default_rng(4)
    kin = Kinematics(ur5.model)
    fused = contacts = known = 0
    for s in range(10):
        q = q0 + (0.0 if s == 0 else scale) * rng.uniform(-1.0, 1.0, ur5.nq)
        v = rng.uniform(-1.0, 1.0, ur5.nv)
        t = 0.3 * s
        for vv in (v, None):
            kin.update(q, vv, poses=False)
            for within, cut, residual in ((0.08, True, True), (None, False, True)):
                step = getattr(fast, "_step", None)
                if step is not None:
                    _poison(step, rng)
                got = fast.step_jets(kin, t, vv, within, cut, residual)
                want = row_jets(*slow.terms_arrays(kin, t, vv is not None, within, cut=cut), vv, residual)
                if got is None:  # (the first query of a scene: before its results view is checked)
                    got = row_jets(*fast.terms_arrays(kin, t, vv is not None, within, cut=cut), vv, residual)
                else:
                    fused += 1
                assert got.tobytes() == want.tobytes()
                _same_state(fast, slow)
                if step is not None and got is not None:  # (and the stage arrays, also those no output reads)
                    for name in STAGE_POISON:
                        assert step.stage[name].tobytes() == slow._compiled._stage[name].tobytes(), name
                contacts += len(fast.last_contacts)
                if vv is not None:
                    known += sum(f[0] != "unknown" and f[1] != "unknown" for f in fast.last_features)
    assert fused >= 30 and known > 10
    if scene == "near_parallel":
        assert contacts > 10  # (the contact-row selection ran with the poisoned scratch)


def test_general_path_stays_inside_its_scratch_sizes(ur5):
    q0, env, kw = _near_parallel(ur5)
    guarded, plain = _pairs(ur5, env, **kw), _pairs(ur5, env, **kw)
    cp = guarded._compiled
    n_fs, n_ks = cp.scratch_sizes(ur5.nv)
    pad = 64
    fbuf, kbuf = np.full(n_fs + pad, -12345.5), np.full(n_ks + pad, -777, np.int64)
    cbuf = np.full(cp.scratch_sizes(0)[0] + pad, -12345.5)
    cp._fs_terms, cp._ks, cp._fs_classify = fbuf[:n_fs], kbuf[:n_ks], cbuf[:cbuf.size - pad]
    rng = np.random.default_rng(8)
    kin = Kinematics(ur5.model)
    contacts = 0
    for s in range(10):
        q = q0 + (0.0 if s == 0 else 1e-3) * rng.uniform(-1.0, 1.0, ur5.nq)
        v = rng.uniform(-1.0, 1.0, ur5.nv)
        kin.update(q, v, poses=False)
        for second in (True, False):
            a = guarded.terms_arrays(kin, 0.0, second, 0.05)
            b = plain.terms_arrays(kin, 0.0, second, 0.05)
            for x, y in zip(a, b):
                assert (x is None and y is None) or x.tobytes() == y.tobytes()
            contacts += len(guarded.last_contacts)
    assert contacts > 10
    assert (fbuf[n_fs:] == -12345.5).all() and (kbuf[n_ks:] == -777).all() and (cbuf[-pad:] == -12345.5).all()
    assert (fbuf[:n_fs] != -12345.5).any() and (kbuf[:n_ks] != -777).any() and (cbuf[:-pad] != -12345.5).any()


def test_rows_without_derivatives_with_a_non_finite_velocity(ur5, monkeypatch):
    """The shortcut for the jets of rows without derivatives (ḋ = d̈₀ = 0 set, not summed) must not apply for a
    q̇ with an inf entry: there J q̇ of a zero row is NaN (0 · inf), as on the general path (temporal bound off, as
    above)."""
    from wbcvfi.vfi.geometry_step import CoalStep

    monkeypatch.setattr(CoalStep, "temporal_bound", False)
    fast, slow = _pairs(ur5, _translating_environment()), _pairs(ur5, _translating_environment())
    rng = np.random.default_rng(6)
    kin = Kinematics(ur5.model)
    checked = 0
    for s in range(4):
        q = _random_q(ur5, rng, 0.9)
        v = rng.uniform(-1.0, 1.0, ur5.nv)
        kin.update(q, v, poses=False)
        fast.step_jets(kin, 0.1 * s, v, 0.08, True, True)  # (the first query checks the results view)
        slow.terms_arrays(kin, 0.1 * s, True, 0.08, cut=True)
        bad = v.copy()
        bad[s % ur5.nv] = np.inf
        got = fast.step_jets(kin, 0.1 * s, bad, 0.08, True, True)
        want = row_jets(*slow.terms_arrays(kin, 0.1 * s, True, 0.08, cut=True), bad, True)
        assert got is not None
        off = ~fast.last_active
        assert off.any() and np.isnan(want[off, 1]).all()
        np.testing.assert_array_equal(got, want)
        checked += 1
    assert checked == 4
