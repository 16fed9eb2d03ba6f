"""Habits from dqrobotics that used to trip users (issue 12): swapped (J, x) arguments, the 8-row line
Jacobian given to the angle terms, non-unit lines. Each now gets a message naming the argument."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wbcvfi.dq.primitives import line_from_point_direction
from wbcvfi.errors import NotUnitError, ShapeError
from wbcvfi.kinematics import Kinematics
from wbcvfi.kinematics.jacobians import (
    line_jacobian, plane_jacobian, translation_jacobian, translation_jacobian_derivative, twist_jacobian,
)
from wbcvfi.robots import load_robot
from wbcvfi.vfi import distances as D
from wbcvfi.vfi.angle import line_angle_terms


@pytest.fixture(scope="module")
def ur5():
    robot = load_robot("ur5")
    q = np.array([0.3, -1.1, 1.4, -1.9, -1.2, 0.4])
    kin = Kinematics(robot.model).update(q)
    x, J = kin.pose_jacobians("tool0")
    return robot, q, np.asarray(x), np.asarray(J)


def test_translation_jacobian_in_its_order_matches_pinocchio(ur5) -> None:
    robot, q, x, J = ur5
    data = robot.model.createData()
    Jp = pin.computeFrameJacobian(robot.model, data, q, robot.model.getFrameId("tool0"), pin.LOCAL_WORLD_ALIGNED)[:3]
    assert np.allclose(translation_jacobian(x, J)[1:], Jp, atol=1e-10)


@pytest.mark.parametrize("fn", [translation_jacobian, line_jacobian, plane_jacobian, twist_jacobian])
def test_dqrobotics_argument_order_is_named(ur5, fn) -> None:
    _, _, x, J = ur5
    with pytest.raises(ShapeError, match=rf"{fn.__name__}: x has shape \(8, 6\) and J_x \(8,\): the arguments "
                                         r"are swapped \(dqrobotics' order is \(J, x\)\)"):
        fn(J, x)


def test_swap_is_detected_for_an_8_dof_jacobian_and_in_derivatives() -> None:
    rng = np.random.default_rng(0)
    x = np.zeros(8)
    x[0] = 1.0
    J = rng.normal(size=(8, 8))  # 8 joints: J is square, the 1-D pose still tells them apart
    assert translation_jacobian(x, J).shape == (4, 8)
    with pytest.raises(ShapeError, match="swapped"):
        translation_jacobian(J, x)
    with pytest.raises(ShapeError, match=r"translation_jacobian_derivative: x_dot has shape \(8, 8\).*swapped"):
        translation_jacobian_derivative(x, J, J, x)
    with pytest.raises(ShapeError, match=r"J_x must have shape \(\.\.\., 8, n\), its pose Jacobian; got x \(8,\), "
                                         r"J_x \(6, 6\)"):
        translation_jacobian(x, np.zeros((6, 6)))


def test_line_angle_terms_with_the_8_row_line_jacobian_says_which_rows(ur5) -> None:
    _, _, x, J = ur5
    J_line = line_jacobian(x, J)  # (8, 6): direction and moment
    from wbcvfi.dq.primitives import line_from_pose

    l = line_from_pose(x)[:4]
    with pytest.raises(ShapeError, match=r"J_l must have shape \(4, n\) .*got \(8, 6\): 8 rows is the whole line "
                                         r"Jacobian.*first 4 rows: J_l\[\.\.\., :4, :\]"):
        line_angle_terms(l, J_line, np.array([0.0, 0, 0, 1]))
    terms = line_angle_terms(l, J_line[:4], np.array([0.0, 0, 0, 1]))  # the direction part works
    assert terms.J.shape == (1, 6)


def test_line_to_line_rejects_a_non_unit_line() -> None:
    l1 = line_from_point_direction(np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]))
    l2 = line_from_point_direction(np.array([0.5, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    J = np.zeros((8, 3))
    assert D.line_to_line_squared_distance_jacobian(J, l1, l2).shape == (3,)
    assert D.line_to_line_squared_distance(l1, l2) == pytest.approx(0.25)  # skew lines 0.5 m apart
    with pytest.raises(NotUnitError, match=r"r \(robot line, l \+ eps m\) must be a unit dual quaternion.*\|P\| = 2"):
        D.line_to_line_squared_distance_jacobian(J, 2.0 * l1, l2)
    not_plucker = l2.copy()
    not_plucker[4:] += l2[:4]  # m no longer orthogonal to l
    with pytest.raises(NotUnitError, match=r"w \(other line.*<P, D> = 1"):
        D.line_to_line_squared_distance_jacobian(J, l1, not_plucker)
