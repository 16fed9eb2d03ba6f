"""A RowProgram's moving §4.1 points filled inside its compiled call (:func:`~wbcvfi.vfi.compiled_table.row_jets_table`
at t, session 16) against the same program filling them from Python before the call (``fill_sinusoid`` per slot,
``state(t)`` where that fails, as before): the jets bit for bit at many times, first and second order, frozen
(no residual) or not, several points; the overflowing and non-finite cases handled as ``state(t)`` handles them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wbcvfi.errors import ShapeError
from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi import DistancePair, RobotPrimitive
from wbcvfi.vfi.compiled import RowProgram
from wbcvfi.vfi.obstacles import SinusoidalLinearObstacle, StaticObstacle


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def _programs(kin, obstacles, use_residual):
    progs = []
    for _ in range(2):
        pairs = [DistancePair(f"p{i}", RobotPrimitive("point", fr), o)
                 for i, (fr, o) in enumerate(zip(("tool0", "wrist_2_link", "forearm_link"), obstacles))]
        progs.append(RowProgram(kin).add_pairs(pairs, use_residual=use_residual))
    return progs


@pytest.mark.parametrize("use_residual", [True, False])
def test_points_filled_in_the_call_give_the_python_fills_rows(ur5, use_residual):
    kin = Kinematics(ur5.model)
    obstacles = [SinusoidalLinearObstacle([0.35, 0.15, 0.55], a=0.05, b=0.15, omega=1.3, axis=[0.0, 0.4, 1.0]),
                 StaticObstacle("point", [0.0, 0.1, 0.4, 0.3]),
                 SinusoidalLinearObstacle([0.23, 0.24, 0.8], a=0.1, b=0.2, omega=0.6, axis=[0.0, 0.0, 1.0])]
    inside, outside = _programs(kin, obstacles, use_residual)
    inside.jets(ur5.q0, None, 0.0)
    outside.jets(ur5.q0, None, 0.0)
    assert inside._points_in_call and len(inside._points) == 2
    outside._points_in_call = False  # (the reference: the slots filled from Python before each call)
    rng = np.random.default_rng(4)
    for t in np.r_[0.0, 0.002, 6.0, rng.uniform(-20.0, 20.0, 30)]:
        q = ur5.q0 + rng.normal(scale=0.4, size=ur5.nq)
        v = rng.normal(size=ur5.nv)
        for vv in (v, None):
            a, b = inside.jets(q, vv, t).copy(), outside.jets(q, vv, t)
            assert a.tobytes() == b.tobytes()


def test_points_not_finite_take_the_python_path(ur5):
    """A state that overflows at a finite t (a = 1e300): the call returns −1, the slots are filled from state(t)
    and the rows are those of the Python fill; NaN and inf t raise state(t)'s ShapeError with nothing written."""
    kin = Kinematics(ur5.model)
    big = [SinusoidalLinearObstacle(a=1e300), SinusoidalLinearObstacle(a=1e300), SinusoidalLinearObstacle(a=1e300)]
    inside, outside = _programs(kin, big, True)
    inside.jets(ur5.q0, None, 0.0)
    outside.jets(ur5.q0, None, 0.0)
    outside._points_in_call = False
    a, b = inside.jets(ur5.q0, np.ones(ur5.nv), 1e10).copy(), outside.jets(ur5.q0, np.ones(ur5.nv), 1e10)
    assert not np.all(np.isfinite(a)) and a.tobytes() == b.tobytes()
    slot = inside._moving[0][0]
    before = slot.copy()
    for t in (math.nan, math.inf, -math.inf):
        with pytest.raises(ShapeError, match="NaN or inf"), np.errstate(invalid="ignore"):
            inside.jets(ur5.q0, None, t)
        assert slot.tobytes() == before.tobytes()
