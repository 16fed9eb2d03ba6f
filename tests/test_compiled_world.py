"""RowProgram's moving world primitives (the compiled world-slot fill, vfi/compiled.py ``_fill_world``) against
the numpy path: a moving line and a moving plane (Plücker line l + ε m, plane n + ε d with time derivatives,
§3.2, (4.24)), with and without the residual (use_residual=False: the obstacle frozen at its pose, β_res = 0 of
(4.6)), at first and second order, over several times t."""

from __future__ import annotations

import numpy as np
from trajectories import moving_line, moving_plane

from wbcvfi.kinematics import Kinematics
from wbcvfi.robots import load_robot
from wbcvfi.vfi import DistancePair, RobotPrimitive, distance_terms
from wbcvfi.vfi.compiled import RowProgram
from wbcvfi.vfi.obstacles import TrajectoryObstacle


def test_moving_line_and_plane_rows_match_numpy_with_and_without_residual() -> None:
    robot = load_robot("ur5")
    m = robot.model
    kin = Kinematics(m)
    line, plane = TrajectoryObstacle("line", moving_line), TrajectoryObstacle("plane", moving_plane)
    pairs = [DistancePair("tool_line", RobotPrimitive("point", "tool0"), line),
             DistancePair("wrist_plane", RobotPrimitive("point", "wrist_2_link"), plane)]
    live = RowProgram(kin).add_pairs(pairs)
    frozen = RowProgram(kin).add_pairs(pairs, use_residual=False)
    rng = np.random.default_rng(1)
    for trial in range(5):
        q = robot.q0 + rng.uniform(-0.5, 0.5, m.nq)
        v = rng.uniform(-1.0, 1.0, m.nv)
        t = 0.45 * trial + 0.1
        still = [DistancePair(p.name, p.robot, p.other.state(t).frozen()) for p in pairs]
        for prog, ref_pairs in ((live, pairs), (frozen, still)):
            ref = distance_terms(kin.update(q, v), ref_pairs, t=t, second_order=True)
            got = prog.terms(q, v, t)
            assert np.allclose(got.d, ref.d, atol=1e-12) and np.allclose(got.J, ref.J, atol=1e-12)
            assert np.allclose(got.zeta, ref.zeta, atol=1e-12)
            assert np.allclose(got.Jdot_qdot + got.zeta_dot, ref.Jdot_qdot + ref.zeta_dot, atol=1e-11)
            ref1 = distance_terms(kin.update(q), ref_pairs, t=t, second_order=False)
            first = prog.terms(q, None, t)
            assert np.allclose(first.d, ref1.d, atol=1e-12) and np.allclose(first.zeta, ref1.zeta, atol=1e-12)
        assert np.any(np.abs(live.terms(q, None, t).zeta) > 1e-3)  # the motion is seen (ζ ≠ 0) ...
        assert np.all(frozen.terms(q, None, t).zeta == 0.0)  # ... and dropped when frozen
