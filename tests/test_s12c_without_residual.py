"""The row program's rows with β_res = 0 of (4.6) (``RowProgram.add_pairs(without_residual=True)``, formed in its
one compiled call, :func:`~wbcvfi.vfi.compiled_rows._without_residual`) on moving obstacles, against references
made apart from it:

- central finite differences in q and t of the distance d(q, t) evaluated by the numpy path (``distance_terms``,
  values only): J = ∂d/∂q, ḋ = J q̇ and d̈₀ = J̇ q̇ with the total J̇ = d/dt J(q(t), t), i.e.
  J̇ q̇ = q̇ᵀ f_qq q̇ + f_qt q̇ (second order), and ḋ = 0 at q̇ = 0 (first order);
- the numpy path's terms with the residual dropped (``jets.row_jets(use_residual=False)``: ḋ = J q̇, d̈₀ = J̇ q̇);
- the numpy combination of three passes (``jets.without_residual``: full, frozen, at rest), the engine's former path.

Point–point (the sovfi ball), point–line, point–plane and the swapped plane–point and line–point orders.
"""

from __future__ import annotations

import numpy as np
from trajectories import moving_line, moving_plane, moving_point

from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi import DistancePair, RobotPrimitive, SinusoidalLinearObstacle, distance_terms
from wbcvfi.vfi.compiled import RowProgram
from wbcvfi.vfi.jets import row_jets, without_residual
from wbcvfi.vfi.obstacles import TrajectoryObstacle


def _scene():
    robot = load_robot("ur5")
    ball = SinusoidalLinearObstacle([0.23, 0.24, 0.8], a=0.1, b=0.2, omega=0.6, axis=[0.0, 0.6, 0.8])
    line, plane, point = (TrajectoryObstacle("line", moving_line), TrajectoryObstacle("plane", moving_plane),
                          TrajectoryObstacle("point", moving_point))
    pairs = [DistancePair("tool_ball", RobotPrimitive("point", "tool0"), ball),
             DistancePair("wrist_line", RobotPrimitive("point", "wrist_2_link"), line),
             DistancePair("elbow_plane", RobotPrimitive("point", "forearm_link", [0.1, 0.0, 0.05]), plane),
             DistancePair("flange_plane_point", RobotPrimitive("plane", "wrist_3_link", axis="y"), point),
             DistancePair("forearm_line_point", RobotPrimitive("line", "forearm_link", axis="z"), ball)]
    return robot, pairs


def _d(kin: Kinematics, pairs: list, q: np.ndarray, t: float) -> np.ndarray:
    return distance_terms(kin.update(q), pairs, t=t, second_order=False).d


def _reference(kin: Kinematics, pairs: list, q: np.ndarray, v: np.ndarray, t: float) -> tuple:
    """(d, J, J q̇, J̇ q̇) by central differences of the numpy path's d(q, t) (UR5: revolute joints, q ∈ ℝⁿ)."""
    h = 1e-4
    n = q.shape[0]
    J = np.stack([(_d(kin, pairs, q + h * e, t) - _d(kin, pairs, q - h * e, t)) / (2 * h) for e in np.eye(n)], 1)
    d0 = _d(kin, pairs, q, t)
    dp, dm = _d(kin, pairs, q + h * v, t), _d(kin, pairs, q - h * v, t)
    jv = (dp - dm) / (2 * h)
    vqqv = (dp - 2 * d0 + dm) / (h * h)  # q̇ᵀ f_qq q̇
    fqt_v = (_d(kin, pairs, q + h * v, t + h) - _d(kin, pairs, q + h * v, t - h)
             - _d(kin, pairs, q - h * v, t + h) + _d(kin, pairs, q - h * v, t - h)) / (4 * h * h)  # f_qt q̇
    return d0, J, jv, vqqv + fqt_v


def test_rows_without_residual_match_finite_differences_and_the_numpy_paths() -> None:
    robot, pairs = _scene()
    m = robot.model
    kin = Kinematics(m)
    prog = RowProgram(kin).add_pairs(pairs, without_residual=True)
    full = RowProgram(kin).add_pairs(pairs)
    frozen = RowProgram(kin).add_pairs(pairs, use_residual=False)
    rng = np.random.default_rng(7)
    for trial in range(6):
        q = robot.q0 + rng.uniform(-0.6, 0.6, m.nq)
        v = rng.uniform(-1.5, 1.5, m.nv)
        t = 0.37 * trial + 0.2
        got = prog.jets(q, v, t).copy()
        d, J, jv, jdqd = _reference(kin, pairs, q, v, t)
        scale = 1.0 + np.abs(jdqd)
        assert np.allclose(got[:, 0], d, atol=1e-12)
        assert np.allclose(got[:, 3:], J, atol=1e-7)
        assert np.allclose(got[:, 1], jv, atol=1e-7)
        assert np.all(np.abs(got[:, 2] - jdqd) < 2e-5 * scale), (got[:, 2], jdqd)
        # the numpy path with the residual dropped: ḋ = J q̇, d̈₀ = J̇ q̇ (its own total J̇)
        terms = distance_terms(kin.update(q, v), pairs, t=t, second_order=True)
        ref = row_jets(terms.d, terms.J, terms.zeta, terms.Jdot_qdot, terms.zeta_dot, v, use_residual=False)
        assert np.allclose(got, ref, atol=1e-11)
        # the three-pass combination (the engine's former path), from the program's full/frozen/at-rest jets
        three = without_residual(full.jets(q, v, t).copy(), frozen.jets(q, v, t).copy(), full.jets(q, None, t).copy())
        assert np.allclose(got, three, atol=1e-12)
        assert np.any(np.abs(terms.zeta) > 1e-2) and np.any(np.abs(terms.zeta_dot) > 1e-2)  # (the motion is seen)
        # first order: ḋ at q̇ = 0 without ζ (0), d and J as the full rows'
        first = prog.jets(q, None, t)
        f_full = full.jets(q, None, t)
        assert np.all(first[:, 1] == 0.0) and np.all(first[:, 2] == 0.0)
        assert np.array_equal(prog.jets(q, None, t)[:, [0, *range(3, 3 + m.nv)]], f_full[:, [0, *range(3, 3 + m.nv)]])


def test_robot_robot_rows_and_the_closest_row_with_beta_res_zero() -> None:
    """A robot–robot row has no residual (ζ = ζ̇ = 0: the numpy path's rows), and the program's closest row of a
    range of rows with β_res = 0 is the combined row of least d."""
    robot, pairs = _scene()
    kin = Kinematics(robot.model)
    rr = DistancePair("tool_elbow", RobotPrimitive("point", "tool0"), RobotPrimitive("point", "forearm_link"))
    prog = RowProgram(kin).add_pairs([rr, *pairs[:3]], without_residual=True)
    g = prog.add_closest(1, 4)
    rng = np.random.default_rng(3)
    for _ in range(4):
        q, v, t = robot.q0 + rng.uniform(-0.6, 0.6, 6), rng.uniform(-1.0, 1.0, 6), rng.uniform(0.0, 3.0)
        got = prog.jets(q, v, t)
        terms = distance_terms(kin.update(q, v), [rr, *pairs[:3]], t=t, second_order=True)
        ref = row_jets(terms.d, terms.J, terms.zeta, terms.Jdot_qdot, terms.zeta_dot, v, use_residual=False)
        assert np.allclose(got, ref, atol=1e-11)
        assert np.array_equal(prog.closest_rows[g], got[1 + int(np.argmin(got[1:4, 0]))])
