"""The moving §4.1 point's per-step fills (session 14): :func:`wbcvfi.vfi.compiled_world.fill_sinusoid` (a
RowProgram's world slot) and :func:`wbcvfi.vfi.geometry_place.place_sinusoid` (the coal step's translating
sphere), which compute p(t) = p₀ − (b sin²(ωt) + a t)·axis and its derivatives in the call from the obstacle's
parameters instead of reading ``SinusoidalLinearObstacle.state(t)``. Checked against

- the closed form written here in numpy (value), central finite differences of it (rate, acceleration);
- the general path's values, bit for bit (``state(t)`` through ``_set_world`` / ``place_point``: the commands
  of the experiments must not change), with and without the residual (frozen slot);
- the rows of a RowProgram and a coal constraint on the same scene with the obstacle wrapped in a
  :class:`~wbcvfi.vfi.obstacles.TrajectoryObstacle` (the general path: state(t) at each call), and numpy's
  :func:`~wbcvfi.vfi.distance_terms`;
- lines, planes and trajectory points still taking the general path; NaN/inf t and non-finite states still
  raising (or passing) exactly as ``state(t)`` does, with nothing written by the fill.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from trajectories import moving_line, moving_plane

from wbcvfi.engine import CoalConstraint
from wbcvfi.errors import ShapeError
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi import DistancePair, RobotPrimitive, distance_terms
from wbcvfi.vfi import geometry as geo
from wbcvfi.vfi.compiled import RowProgram
from wbcvfi.vfi.compiled_world import _set_world, fill_sinusoid
from wbcvfi.vfi.geometry_place import place_point, place_sinusoid
from wbcvfi.vfi.obstacles import SinusoidalLinearObstacle, TrajectoryObstacle

_SPECS = [((0.23, 0.24, 0.8), 0.1, 0.2, 0.6, (0.0, 0.0, 1.0)),  # the experiment's ball (sovfi_dynamic_obstacle)
          ((0.35, 0.15, 0.55), 0.05, 0.15, 1.3, (0.0, 0.4, 1.0)),
          ((-0.4, 1.1, 0.2), -0.3, 0.7, -2.1, (0.3, -0.2, 1.0))]


def _closed_form(spec: tuple, t: float) -> np.ndarray:
    """p(t) (3,) [m] of (4.1)'s moving point, written independently of the library."""
    p0, a, b, w, axis = spec
    u = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.asarray(p0, dtype=float) - (b * np.sin(w * t) ** 2 + a * t) * u


def _times(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.concatenate([[0.0, 0.002, 1.0, 6.0], rng.uniform(0.0, 12.0, 40), rng.uniform(-50.0, 50.0, 10)])


@pytest.mark.parametrize("spec", _SPECS, ids=["thesis", "tilted", "negative"])
def test_slot_fill_against_closed_form_and_finite_differences(spec: tuple) -> None:
    """The slot [vector part, xyz, (value, rate, acc)]: value = p(t), rate = ṗ, acc = p̈ (central differences of
    the closed form), part 2 zero; frozen: the value alone, rates and accelerations zero."""
    obs = SinusoidalLinearObstacle(spec[0], a=spec[1], b=spec[2], omega=spec[3], axis=spec[4])
    par = obs.fill_params()
    assert par is not None
    h1, h2 = 1e-5, 1e-4
    for t in _times(1):
        slot, still = np.full((2, 3, 3), 9.0), np.full((2, 3, 3), 9.0)
        assert fill_sinusoid(slot, float(t), par, False) and fill_sinusoid(still, float(t), par, True)
        p = _closed_form(spec, t)
        rate = (_closed_form(spec, t + h1) - _closed_form(spec, t - h1)) / (2 * h1)
        acc = (_closed_form(spec, t + h2) - 2 * p + _closed_form(spec, t - h2)) / h2**2
        np.testing.assert_allclose(slot[0, :, 0], p, rtol=0, atol=1e-13 * max(1.0, abs(t)))
        np.testing.assert_allclose(slot[0, :, 1], rate, rtol=0, atol=1e-8)
        np.testing.assert_allclose(slot[0, :, 2], acc, rtol=0, atol=1e-5)
        assert np.all(slot[1] == 0.0)
        np.testing.assert_array_equal(still[0, :, 0], slot[0, :, 0])
        assert np.all(still[0, :, 1:] == 0.0) and np.all(still[1] == 0.0)


@pytest.mark.parametrize("spec", _SPECS, ids=["thesis", "tilted", "negative"])
def test_fills_equal_the_state_path_bit_for_bit(spec: tuple) -> None:
    """fill_sinusoid's slot equals _set_world(state(t)) and place_sinusoid's arrays equal place_point(state(t))'s,
    bit for bit, with and without the residual, over many t (the experiments' commands unchanged)."""
    obs = SinusoidalLinearObstacle(spec[0], a=spec[1], b=spec[2], omega=spec[3], axis=spec[4])
    par = obs.fill_params()
    for t in _times(2):
        st = obs.state(float(t))
        for frozen in (False, True):
            fast, general = np.full((2, 3, 3), 5.0), np.full((2, 3, 3), 5.0)
            assert fill_sinusoid(fast, float(t), par, frozen)
            _set_world(general, st, frozen)
            assert fast.tobytes() == general.tobytes()
        arrays = [(np.full((3, 2, 3), 4.0), np.full((4, 12), 3.0), np.full(12, 2.0)) for _ in range(2)]
        assert place_sinusoid(float(t), par, 1, 2, *arrays[0])
        place_point(st.value, st.dot, st.ddot, 1, 2, *arrays[1])
        for x, y in zip(*arrays):
            assert x.tobytes() == y.tobytes()


def test_non_finite_time_or_state_writes_nothing() -> None:
    """NaN/inf t, or a state that overflows (b ω² cos(2ωt) or a t not finite): the fills return False and write
    nothing (their callers then read state(t), which raises or returns the non-finite state as before)."""
    cases = [(SinusoidalLinearObstacle(), t) for t in (math.nan, math.inf, -math.inf)]
    cases += [(SinusoidalLinearObstacle(a=1e300), 1e10), (SinusoidalLinearObstacle(omega=2.0), 1e308)]
    for obs, t in cases:
        slot = np.full((2, 3, 3), 5.0)
        u, local, view = np.full((1, 2, 3), 4.0), np.full((1, 12), 3.0), np.full(12, 2.0)
        for frozen in (False, True):
            assert not fill_sinusoid(slot, t, obs.fill_params(), frozen)
        assert not place_sinusoid(t, obs.fill_params(), 0, 0, u, local, view)
        assert np.all(slot == 5.0) and np.all(u == 4.0) and np.all(local == 3.0) and np.all(view == 2.0)


def test_fill_params_only_where_state_is_the_closed_form() -> None:
    """A batch of obstacles or a subclass with its own state(t) has no parameters (general path)."""
    assert SinusoidalLinearObstacle().fill_params() is not None
    assert SinusoidalLinearObstacle(np.zeros((2, 3))).fill_params() is None
    assert SinusoidalLinearObstacle(a=np.array([0.1, 0.2])).fill_params() is None

    class Shifted(SinusoidalLinearObstacle):
        def state(self, t: float):  # noqa: ANN201
            return super().state(t + 1.0)

    assert Shifted().fill_params() is None


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def _ball() -> SinusoidalLinearObstacle:
    return SinusoidalLinearObstacle([0.35, 0.15, 0.55], a=0.05, b=0.15, omega=1.3, axis=[0.0, 0.4, 1.0])


def _states(robot, n: int, seed: int):  # noqa: ANN001, ANN202
    rng = np.random.default_rng(seed)
    for s in range(n):
        yield (robot.q0 + rng.uniform(-0.5, 0.5, robot.nq), rng.uniform(-1.0, 1.0, robot.nv), 0.37 * s + 0.01)


def test_program_rows_equal_the_general_path_and_numpy(ur5) -> None:
    """A RowProgram on the §4.1 ball (fast fill) and one on the same ball wrapped in a TrajectoryObstacle (state(t)
    per call; also a moving line and plane): the same rows bit for bit, with and without the residual and
    without_residual, at first and second order; and numpy's distance_terms' values."""
    kin = Kinematics(ur5.model)
    ball = _ball()
    wrapped = TrajectoryObstacle("point", ball.state)
    line, plane = TrajectoryObstacle("line", moving_line), TrajectoryObstacle("plane", moving_plane)

    def pairs(obs):  # noqa: ANN001, ANN202
        return [DistancePair("ee_ball", RobotPrimitive("point", "tool0"), obs),
                DistancePair("wrist_ball", RobotPrimitive("point", "wrist_2_link", offset=[0.0, 0.05, 0.0]), obs),
                DistancePair("tool_line", RobotPrimitive("point", "tool0"), line),
                DistancePair("wrist_plane", RobotPrimitive("point", "wrist_2_link"), plane)]

    for kw in ({}, {"use_residual": False}, {"without_residual": True}):
        fast, general = RowProgram(kin).add_pairs(pairs(ball), **kw), RowProgram(kin).add_pairs(pairs(wrapped), **kw)
        fast.jets(ur5.q0, None, 0.0)
        general.jets(ur5.q0, None, 0.0)
        assert [m[3] is not None for m in fast._moving] == [True, False, False]  # (the ball; the line, the plane)
        assert all(m[3] is None for m in general._moving)
        for q, v, t in _states(ur5, 5, 7):
            for vv in (v, None):
                got = fast.jets(q, vv, t).copy()
                assert got.tobytes() == general.jets(q, vv, t).tobytes()
            if not kw:
                ref = distance_terms(kin.update(q, v), pairs(ball), t=t, second_order=True)
                terms = fast.terms(q, v, t)
                np.testing.assert_allclose(terms.d, ref.d, rtol=0, atol=1e-12)
                np.testing.assert_allclose(terms.zeta, ref.zeta, rtol=0, atol=1e-12)
                np.testing.assert_allclose(terms.Jdot_qdot + terms.zeta_dot, ref.Jdot_qdot + ref.zeta_dot, rtol=0,
                                           atol=1e-11)


def test_program_non_finite_time_raises_as_state_does(ur5) -> None:
    """jets at NaN/inf t raise state(t)'s error and leave the slot as it was; a finite t whose state overflows
    gives the general path's rows (the same non-finite values)."""
    kin = Kinematics(ur5.model)
    for frozen in (True, False):
        prog = RowProgram(kin).add_pairs([DistancePair("ee", RobotPrimitive("point", "tool0"), _ball())],
                                         use_residual=not frozen)
        prog.jets(ur5.q0, None, 0.3)
        slot = prog._moving[0][0]
        before = slot.copy()
        for t in (math.nan, math.inf, -math.inf):
            with pytest.raises(ShapeError, match="NaN or inf"), np.errstate(invalid="ignore"):
                _ball().state(t)
            with pytest.raises(ShapeError, match="NaN or inf"), np.errstate(invalid="ignore"):
                prog.jets(ur5.q0, None, t)
            assert slot.tobytes() == before.tobytes()
    big = SinusoidalLinearObstacle(a=1e300)
    rows = [RowProgram(kin).add_pairs([DistancePair("ee", RobotPrimitive("point", "tool0"), o)])
            for o in (big, TrajectoryObstacle("point", big.state))]
    got, want = (r.jets(ur5.q0, np.ones(ur5.nv), 1e10) for r in rows)
    assert not np.all(np.isfinite(got)) and got.tobytes() == want.tobytes()


def _coal(robot, obs):  # noqa: ANN001, ANN202
    env = [geo.sphere("ball", 0.08, obs), geo.box("block", [0.3, 0.3, 0.1], [0.45, 0.0, 0.05])]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", geo.PairExcludedWarning)
        pairs = geo.CollisionPairs(robot, self_pairs=[], environment=env, environment_pairs="all")
    return pairs, CoalConstraint("coal", pairs, d_safe=0.02, influence=0.3)


def test_coal_step_sphere_equals_the_general_path(ur5) -> None:
    """The coal constraint's jets on the §4.1 ball (place_sinusoid) equal those on the ball wrapped in a
    TrajectoryObstacle (state(t), place_point) bit for bit, with and without the residual; the ball's placement in
    coal's GeometryData is the closed form's p(t); NaN t raises as state(t) does."""
    ball = _ball()
    (fast, c_fast), (slow, c_slow) = _coal(ur5, ball), _coal(ur5, TrajectoryObstacle("point", ball.state))
    kin = Kinematics(ur5.model)
    spec = ((0.35, 0.15, 0.55), 0.05, 0.15, 1.3, (0.0, 0.4, 1.0))
    for i, (q, v, t) in enumerate(_states(ur5, 8, 11)):
        kin.update(q, v, poses=False)
        c_fast.use_residual = c_slow.use_residual = i % 3 != 2
        got = c_fast.jets(kin, t, v).copy()
        assert got.tobytes() == c_slow.jets(kin, t, v).tobytes()
        m = fast._model
        np.testing.assert_allclose(m.gd.oMg[m._index["ball"]].translation, _closed_form(spec, t), rtol=0, atol=1e-14)
    assert fast._step._points and fast._step._points[0][4] is not None  # (the compiled fill was used ...)
    assert slow._step._points and slow._step._points[0][4] is None  # (... and not for the trajectory)
    with pytest.raises(ShapeError, match="NaN or inf"), np.errstate(invalid="ignore"):
        c_fast.jets(kin, math.nan, v)
