"""The coal step's glue (:class:`wbcvfi.vfi.geometry_step.CoalStep` ``bind`` / ``run``, the argument tables of
:mod:`wbcvfi.vfi.geometry_step_args`, the translating shapes written by
:func:`wbcvfi.vfi.geometry_place.place_point`), against independent references:

- :meth:`CoalConstraint.jets <wbcvfi.engine.items.CoalConstraint.jets>` (settings bound once per change) after
  d_safe, influence, side, use_residual or the pairs' ``skipped_distance`` change between steps, against the
  general compiled path ``row_jets(*terms_arrays(...))`` with the settings of that step and the numpy off rows
  ``(margin(d) > influence) | unused``, on an identical scene driven by the same calls;
- arrays returned by earlier steps (jets, off rows, ``last_exact``) against copies taken when they were returned;
- a translating ball's placement in coal's GeometryData (the bindings' ``oMg[i].homogeneous``) and its velocity and
  acceleration, against the shape's own ``placement(t)`` and ``uniform_motion(t)``, also after another caller
  placed the model at another time;
- a point-kinematics pass given after the first steps: its arrays hold the pass at the step's state (a fresh
  :class:`~wbcvfi.vfi.compiled.PointKinematics` run there);
- the argument table's arrays read back in compiled code against the arrays themselves.
"""

from __future__ import annotations

import warnings

import numba
import numpy as np
import pytest

from wbcvfi.engine import CoalConstraint
from wbcvfi.engine.items import row_jets
from wbcvfi.errors import ShapeError
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi import geometry as geo
from wbcvfi.vfi.compiled import PointKinematics
from wbcvfi.vfi.geometry_step import CoalStep
from wbcvfi.address_table import address_table, b1, f8, i8
from wbcvfi.vfi.obstacles import SinusoidalLinearObstacle


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def _ball():
    return SinusoidalLinearObstacle([0.35, 0.15, 0.55], a=0.05, b=0.15, omega=1.3, axis=[0.0, 0.4, 1.0])


def _environment():
    return [geo.sphere("ball", 0.08, _ball()), geo.box("block", [0.3, 0.3, 0.1], [0.45, 0.0, 0.05])]


def _pairs(robot, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", geo.PairExcludedWarning)
        return geo.CollisionPairs(robot, self_pairs="all", environment=_environment(), environment_pairs="all", **kw)


def _states(robot, n, seed):
    rng = np.random.default_rng(seed)
    for s in range(n):
        q = np.clip(robot.q0 + rng.uniform(-0.6, 0.6, robot.nq), robot.model.lowerPositionLimit,
                    robot.model.upperPositionLimit)
        yield s, q, rng.uniform(-1.0, 1.0, robot.nv), 0.05 * s


# (d_safe, influence, side, use_residual, skipped_distance) per step: each entry changes one of them
_SETTINGS = [(0.02, 0.1, "outside", True, "bound"), (0.02, 0.1, "outside", True, "bound"),
             (0.02, 0.3, "outside", True, "bound"), (0.05, 0.3, "outside", True, "bound"),
             (0.05, 0.3, "outside", False, "bound"), (0.05, 0.3, "inside", False, "bound"),
             (0.05, None, "outside", True, "bound"), (0.05, 0.3, "outside", True, "exact"),
             (0.02, 0.1, "outside", True, "exact"), (0.02, 0.1, "outside", True, "bound")]


def _spy_compiled(monkeypatch) -> list:  # noqa: ANN001
    """A list that records, per CoalStep.run or .steady call, whether it returned jets (the compiled step's)."""
    compiled = []
    for name in ("run", "steady"):
        def spy(self, *a, _f=getattr(CoalStep, name)):  # noqa: ANN001, ANN002, ANN202
            out = _f(self, *a)
            compiled.append(out is not None)
            return out
        monkeypatch.setattr(CoalStep, name, spy)
    return compiled


def test_changed_settings_take_effect_at_the_next_step(ur5, monkeypatch):
    """The constraint's jets and off rows after each change of d_safe, influence, side, use_residual or the pairs'
    skipped_distance equal the general path's with that step's settings (fresh thresholds, cut, residual). (The
    step's own broad phase off: CoalStep.temporal_bound, the general path's bounds bit for bit.)"""
    monkeypatch.setattr(CoalStep, "temporal_bound", False)
    compiled = _spy_compiled(monkeypatch)
    fast, slow = _pairs(ur5), _pairs(ur5)
    c = CoalConstraint("coal", fast, d_safe=0.02, influence=0.1)
    kin = Kinematics(ur5.model)
    fused = differs = 0
    last = None
    for (s, q, v, t), (d_safe, influence, side, residual, skipped) in zip(_states(ur5, 10, 5), _SETTINGS):
        c.d_safe, c.influence, c.side, c.use_residual = d_safe, influence, side, residual
        fast.skipped_distance = slow.skipped_distance = skipped
        kin.update(q, v, poses=False)
        compiled.clear()
        got = c.jets(kin, t, v)
        within = None if influence is None else d_safe + influence
        cut = side == "outside" and within is not None
        want = row_jets(*slow.terms_arrays(kin, t, True, within, cut=cut), v, residual)
        assert got.tobytes() == want.tobytes()
        off = ~slow.last_active if influence is None else (c.margin(want[:, 0]) > influence) | ~slow.last_active
        np.testing.assert_array_equal(c.off_rows(got[:, 0]), off)
        np.testing.assert_array_equal(fast.last_active, slow.last_active)
        assert (fast.last_exact is None) == (slow.last_exact is None)
        if slow.last_exact is not None:
            np.testing.assert_array_equal(fast.last_exact, slow.last_exact)
        fused += any(compiled) and fast._step.off is not None
        if last is not None and last != (d_safe, influence, side, residual, skipped):  # (the change matters here:
            # the last step's settings at this state give other jets or other off rows)
            d0, i0, side0, r0, skipped0 = last
            other = _pairs(ur5, skipped_distance=skipped0)
            w0 = None if i0 is None else d0 + i0
            before = row_jets(*other.terms_arrays(kin, t, True, w0, cut=side0 == "outside" and w0 is not None), v, r0)
            off0 = ~other.last_active
            if i0 is not None:
                off0 |= (1.0 if side0 == "outside" else -1.0) * (before[:, 0] - d0) > i0
            differs += not (np.array_equal(before, want) and np.array_equal(off0, off))
        last = (d_safe, influence, side, residual, skipped)
    assert fused >= 8 and differs >= 6


def test_settings_bound_by_another_caller_are_replaced(ur5, monkeypatch):
    """A direct ``step_jets`` call with other settings between the constraint's steps: the constraint's next jets
    are again those of its own settings (general path on an identical scene driven by the same calls; the step's
    own broad phase off: CoalStep.temporal_bound, the general path's bounds bit for bit)."""
    monkeypatch.setattr(CoalStep, "temporal_bound", False)
    fast, slow = _pairs(ur5), _pairs(ur5)
    c = CoalConstraint("coal", fast, d_safe=0.02, influence=0.1)
    kin = Kinematics(ur5.model)
    for s, q, v, t in _states(ur5, 6, 21):
        kin.update(q, v, poses=False)
        got = c.jets(kin, t, v)
        want = row_jets(*slow.terms_arrays(kin, t, True, 0.12, cut=True), v, True)
        assert got.tobytes() == want.tobytes()
        np.testing.assert_array_equal(c.off_rows(got[:, 0]), (c.margin(want[:, 0]) > 0.1) | ~slow.last_active)
        other = fast.step_jets(kin, t, None, 0.5, False, False)  # (another caller: first order, other threshold)
        ref = row_jets(*slow.terms_arrays(kin, t, False, 0.5, cut=False), None, False)
        assert other is None or other.tobytes() == ref.tobytes()
        # (and the same call's settings with the pairs' skipped_distance changed in between)
        fast.skipped_distance = slow.skipped_distance = "exact" if s % 2 else "bound"
        other = fast.step_jets(kin, t, None, 0.5, False, False)
        ref = row_jets(*slow.terms_arrays(kin, t, False, 0.5, cut=False), None, False)
        assert other.tobytes() == ref.tobytes()
        assert (fast.last_exact is None) == (slow.last_exact is None)
        fast.skipped_distance = slow.skipped_distance = "bound"


def test_returned_arrays_keep_their_values(ur5):
    """Jets, off rows and last_exact returned at a step keep their values through later steps at other states
    (the step rewrites only its own arrays)."""
    pairs = _pairs(ur5)
    c = CoalConstraint("coal", pairs, d_safe=0.02, influence=0.1)
    kin = Kinematics(ur5.model)
    held = []
    for s, q, v, t in _states(ur5, 8, 9):
        kin.update(q, v, poses=False)
        jets = c.jets(kin, t, v)
        off = c.off_rows(jets[:, 0])
        exact = pairs.last_exact
        held.append((jets, jets.copy(), off, off.copy(), exact, None if exact is None else exact.copy()))
    assert sum(e is not None for *_, e, _ in held) >= 4  # (pairs skipped by the broad phase at most steps)
    for jets, jets0, off, off0, exact, exact0 in held:
        assert jets.tobytes() == jets0.tobytes()
        np.testing.assert_array_equal(off, off0)
        if exact is not None:
            np.testing.assert_array_equal(exact, exact0)


def test_translating_ball_is_placed_at_the_step_time(ur5):
    """The ball's placement in coal's GeometryData and its motion after each step equal the shape's own, also
    when another caller placed the model at another time in between."""
    pairs = _pairs(ur5)
    c = CoalConstraint("coal", pairs, d_safe=0.02, influence=0.2)
    kin = Kinematics(ur5.model)
    m = pairs._model
    gid = m._index["ball"]
    shape = pairs.environment[0]
    checked = 0
    for s, q, v, t in _states(ur5, 8, 3):
        kin.update(q, v, poses=False)
        c.jets(kin, t, v)
        if s >= 5:  # (another caller places the model at another time, e.g. a monitor's query; then a step at t)
            m.place_moving(t + 0.7)
            c.jets(kin, t, v)
        H = m.gd.oMg[gid].homogeneous
        M = shape.placement(t)
        np.testing.assert_array_equal(H[:3, 3], M.translation)
        np.testing.assert_array_equal(H[:3, :3], M.rotation)
        u = shape.uniform_motion(t)
        np.testing.assert_array_equal(pairs._step._env_u[0], np.array([u[0], u[1]]))
        checked += 1
    assert checked == 8 and pairs._step._points  # (the compiled writes were used)


def test_a_pass_given_later_is_the_one_run(ur5):
    """A point-kinematics pass given to the pairs after some steps holds, after the next step, the pass at that
    step's state (the step's argument table points at its arrays), and the jets are those of an identical scene."""
    fast, slow = _pairs(ur5), _pairs(ur5)
    c, ref = CoalConstraint("coal", fast, d_safe=0.02, influence=0.2), CoalConstraint("c", slow, d_safe=0.02,
                                                                                     influence=0.2)
    kin = Kinematics(ur5.model)
    given = None
    for s, q, v, t in _states(ur5, 6, 13):
        kin.update(q, v, poses=False)
        if s == 3:
            given = fast.point_kinematics = PointKinematics(ur5.model)  # (not the shared one)
        got = c.jets(kin, t, v)
        slow.point_kinematics = PointKinematics.shared(ur5.model)
        slow.point_kinematics._cs.key = None  # (its own pass at this state)
        assert got.tobytes() == ref.jets(kin, t, v).tobytes()
        if given is not None:
            fresh = PointKinematics(ur5.model).forward(q, v)
            for name in ("X", "axes", "T", "Tdot"):
                np.testing.assert_array_equal(getattr(given._cs, name), getattr(fresh, name))
            assert given._cs.key == (q.tobytes(), v.tobytes())


@numba.njit(cache=False)
def _read_back(P, nf, ni, nb):  # noqa: ANN001, ANN202
    a, b, m = f8(P, 0, nf), i8(P, 1, ni), b1(P, 2, nb)
    out = (a.copy(), b.copy(), m.copy(), P[3])
    a[1] = -7.5  # (written through the table)
    return out


def test_argument_table_reads_back_its_arrays():
    """The arrays of an argument table read in compiled code are the arrays themselves (values and writes);
    arrays that cannot be read back at their address (strided, other dtype, read-only) are refused."""
    rng = np.random.default_rng(1)
    a, b, m = rng.normal(size=(4, 3)), rng.integers(-9, 9, 7), rng.uniform(size=5) < 0.5
    P = address_table([a, b, m], [42])
    a0 = a.copy()
    ra, rb, rm, x = _read_back(P, 12, 7, 5)
    assert ra.tobytes() == a0.reshape(-1).tobytes() and x == 42
    np.testing.assert_array_equal(rb, b)
    np.testing.assert_array_equal(rm, m)
    assert a[0, 1] == -7.5
    with pytest.raises(ShapeError):
        address_table([a[:, :2]])
    with pytest.raises(ShapeError):
        address_table([a.astype(np.float32)])
    ro = a.copy()
    ro.flags.writeable = False
    with pytest.raises(ShapeError):
        address_table([ro])


def test_exact_distances_between_steps_leave_the_steps_activation(ur5, monkeypatch):
    """A log's exact distances of the skipped pairs between two steps (``CoalConstraint.exact_monitor``) leave the
    pairs active in coal's GeometryData (the bindings' ``activeCollisionPairs``) as the step set them, so the next
    step switches none when its set is the same; the distances and the later steps' jets equal those of an identical
    scene whose exact query leaves its own activation (PairModel.compute, driven by the same calls). (The step's
    temporal bound off: with it a repeated state skips the pairs its last query found beyond the threshold.)"""
    monkeypatch.setattr(CoalStep, "temporal_bound", False)
    fast, slow = _pairs(ur5), _pairs(ur5)
    c, ref = CoalConstraint("coal", fast, d_safe=0.02, influence=0.05), CoalConstraint("c", slow, d_safe=0.02,
                                                                                       influence=0.05)
    kin = Kinematics(ur5.model)
    switched = []
    activate = fast._model._activate
    fast._model._activate = lambda active: switched.append(1) or activate(active)
    queried = 0
    q0 = None
    for s, q, v, t in _states(ur5, 8, 17):
        if s % 2:  # (every other step at the last state: the same active set)
            q, v = q0
        q0 = (q, v)
        kin.update(q, v, poses=False)
        n = len(switched)
        got, want = c.jets(kin, t, v), ref.jets(kin, t, v)
        assert got.tobytes() == want.tobytes()
        if s % 2:
            assert len(switched) == n  # (the step's set as the last step's: no switch)
        idx = np.flatnonzero(~fast.last_exact) if fast.last_exact is not None else np.zeros(0, int)
        if len(idx):
            active = list(fast._model.gd.activeCollisionPairs)
            d = fast.exact_distances(kin, t, idx)
            assert list(fast._model.gd.activeCollisionPairs) == active
            np.testing.assert_array_equal(fast._model.mask, active)
            sel = np.zeros(len(slow.pairs), bool)
            sel[idx] = True
            slow._placed(kin, t)
            d_ref = slow._model.compute(None, t, sel, placed=True, witness=np.zeros(len(sel), bool))[0][idx]
            assert d.tobytes() == d_ref.tobytes()
            queried += len(idx)
    assert queried > 10


def test_unchanged_settings_bind_once_and_the_monitors_share_one_bound(ur5):
    """With settings unchanged, the constraint binds its CoalStep once (no bind per step) and its monitors share one
    read-only bound array d_safe (k,) across steps, also when every step's monitor is read (as the runner's logs
    read them): the bound and the bound settings are two attributes, not one."""
    from wbcvfi.vfi.geometry_step import CoalStep

    pairs = _pairs(ur5)
    c = CoalConstraint("coal", pairs, d_safe=0.02, influence=0.1)
    kin = Kinematics(ur5.model)
    binds = []
    bind = CoalStep.bind

    def counted(self, *args, **kwargs):
        binds.append(args)
        return bind(self, *args, **kwargs)

    bounds = []
    CoalStep.bind = counted
    try:
        for s, q, v, t in _states(ur5, 8, 3):
            kin.update(q, v, poses=False)
            jets = c.jets(kin, t, v)
            mon = c.monitor(jets[:, 0], q)
            bounds.append(mon.bound)
    finally:
        CoalStep.bind = bind
    assert len(binds) == 1, binds
    assert all(b is bounds[0] for b in bounds) and not bounds[0].flags.writeable
    np.testing.assert_array_equal(bounds[0], np.full(c.k_pairs, 0.02))
