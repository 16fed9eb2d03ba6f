"""Jacobians of translation, rotation, lines and planes from a pose Jacobian, in DQ algebra.

Each function takes the unit DQ pose ``x`` (..., 8) and its pose Jacobian ``J_x`` (..., 8, n)
(vec8(x_dot) = J_x q_dot) and returns the Jacobian of the derived quantity; the ``*_derivative``
variants additionally take ``x_dot`` (..., 8) and ``J_x_dot`` (..., 8, n) and return the time
derivative of that Jacobian. These are the DQ Robotics formulas (Adorno 2011, 2017), used by the
thesis in (3.8)-(3.9), (4.21), (4.25), (4.27) and §5.2.1; all of them batch over leading axes.
"""

from __future__ import annotations

import numpy as np

from wbcvfi.dq.quaternion import C4, crossmatrix4, haminus4, hamiplus4, qconj, qmul
from wbcvfi.dq.primitives import AXES
from wbcvfi.errors import ShapeError
from wbcvfi.dq.algebra import conj, hamiplus8, translation

__all__ = [
    "translation_jacobian",
    "translation_jacobian_derivative",
    "rotation_jacobian",
    "rotation_jacobian_derivative",
    "line_jacobian",
    "line_jacobian_derivative",
    "plane_jacobian",
    "plane_jacobian_derivative",
    "twist_jacobian",
    "twist_jacobian_derivative",
    "TWIST_ROWS",
]

TWIST_ROWS = np.array([1, 2, 3, 5, 6, 7])
"""Rows of vec8 kept by the vec6 operator (the matrix I6 of §5.2.1)."""


def _pose_args(fn: str, x: np.ndarray, J_x: np.ndarray, rate: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``x`` (..., 8) and ``J_x`` (..., 8, n) as arrays, or a :class:`ShapeError` naming the wrong argument.

    The order here is (pose, Jacobian); dqrobotics' ``translation_jacobian(J, x)`` and the distance helpers
    of :mod:`wbcvfi.vfi.distances` take the Jacobian first, so swapped arguments get their own message.
    """
    x, J_x = np.asarray(x, dtype=float), np.asarray(J_x, dtype=float)
    names = ("x_dot", "J_x_dot") if rate else ("x", "J_x")
    if x.shape[-1:] == (8,) and J_x.ndim >= 2 and J_x.shape[-2] == 8:
        return x, J_x
    if J_x.shape[-1:] == (8,) and x.ndim == J_x.ndim + 1 and x.shape[-2] == 8:
        raise ShapeError(
            f"{fn}: {names[0]} has shape {x.shape} and {names[1]} {J_x.shape}: the arguments are swapped "
            f"(dqrobotics' order is (J, x)); here the pose comes first: {fn}(x, J_x"
            + (", x_dot, J_x_dot)" if fn.endswith("_derivative") else ")"))
    bad = names[0] if x.shape[-1:] != (8,) else names[1]
    want = "(..., 8), a unit DQ pose" if bad == names[0] else "(..., 8, n), its pose Jacobian"
    raise ShapeError(f"{fn}: {bad} must have shape {want}; got {names[0]} {x.shape}, {names[1]} {J_x.shape}")


def translation_jacobian(x: np.ndarray, J_x: np.ndarray) -> np.ndarray:
    """J_t (..., 4, n) with vec4(p_dot) = J_t q_dot, p = 2 D(x) P(x)*.

    J_t = 2 H-4(P(x)*) J_D + 2 H+4(D(x)) C4 J_P.

    The pose comes first, as everywhere in this module; dqrobotics' ``translation_jacobian(J, x)``
    takes them the other way round, and swapped arguments raise a :class:`~wbcvfi.errors.ShapeError`
    that says so.
    """
    x, J_x = _pose_args("translation_jacobian", x, J_x)
    return 2.0 * (haminus4(qconj(x[..., :4])) @ J_x[..., 4:, :] + hamiplus4(x[..., 4:]) @ (C4 @ J_x[..., :4, :]))


def translation_jacobian_derivative(
    x: np.ndarray, J_x: np.ndarray, x_dot: np.ndarray, J_x_dot: np.ndarray
) -> np.ndarray:
    """Time derivative of :func:`translation_jacobian` (product rule on both terms)."""
    x, J_x = _pose_args("translation_jacobian_derivative", x, J_x)
    x_dot, J_x_dot = _pose_args("translation_jacobian_derivative", x_dot, J_x_dot, rate=True)
    return 2.0 * (
        haminus4(qconj(x_dot[..., :4])) @ J_x[..., 4:, :]
        + haminus4(qconj(x[..., :4])) @ J_x_dot[..., 4:, :]
        + hamiplus4(x_dot[..., 4:]) @ (C4 @ J_x[..., :4, :])
        + hamiplus4(x[..., 4:]) @ (C4 @ J_x_dot[..., :4, :])
    )


def rotation_jacobian(J_x: np.ndarray) -> np.ndarray:
    """J_r (..., 4, n) with vec4(r_dot) = J_r q_dot: the primary rows of J_x."""
    return J_x[..., :4, :]


def rotation_jacobian_derivative(J_x_dot: np.ndarray) -> np.ndarray:
    """Time derivative of J_r: the primary rows of J_x_dot."""
    return J_x_dot[..., :4, :]


def _axis_quat(axis: str) -> np.ndarray:
    if axis not in AXES:
        raise ShapeError(f"unknown axis {axis!r}; valid choices: x, y, z")
    return AXES[axis]


def _direction_jacobian(r: np.ndarray, J_r: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Jacobian of l = r k r*: (H-4(k r*) + H+4(r k) C4) J_r."""
    return (haminus4(qmul(k, qconj(r))) + hamiplus4(qmul(r, k)) @ C4) @ J_r


def _direction_jacobian_derivative(
    r: np.ndarray, J_r: np.ndarray, r_dot: np.ndarray, J_r_dot: np.ndarray, k: np.ndarray
) -> np.ndarray:
    A = haminus4(qmul(k, qconj(r))) + hamiplus4(qmul(r, k)) @ C4
    A_dot = haminus4(qmul(k, qconj(r_dot))) + hamiplus4(qmul(r_dot, k)) @ C4
    return A_dot @ J_r + A @ J_r_dot


def line_jacobian(x: np.ndarray, J_x: np.ndarray, axis: str = "z") -> np.ndarray:
    """J_l (..., 8, n) of the Plücker line l + eps m along ``axis`` of the frame x (4.25).

    l = r k r*, m = p x l: J_m = S(l)^T J_t + S(p) J_rl, with S the cross matrix (A.10).
    """
    x, J_x = _pose_args("line_jacobian", x, J_x)
    k = _axis_quat(axis)
    r = x[..., :4]
    p = translation(x)
    l_dir = qmul(qmul(r, k), qconj(r))
    J_l = _direction_jacobian(r, J_x[..., :4, :], k)
    J_t = translation_jacobian(x, J_x)
    J_m = np.swapaxes(crossmatrix4(l_dir), -1, -2) @ J_t + crossmatrix4(p) @ J_l
    return np.concatenate([J_l, J_m], axis=-2)


def _axis_terms_derivative(
    x: np.ndarray, J_x: np.ndarray, x_dot: np.ndarray, J_x_dot: np.ndarray, axis: str
) -> tuple[np.ndarray, ...]:
    """Shared part of the line and plane Jacobian derivatives: the frame axis u = r k r* and origin p,
    their rates (recovered from x_dot: p_dot = 2(D(x_dot) P(x)* + D(x) P(x_dot)*)), the Jacobians J_u, J_t
    and their time derivatives."""
    k = _axis_quat(axis)
    r, r_dot = x[..., :4], x_dot[..., :4]
    p = translation(x)
    p_dot = 2.0 * (qmul(x_dot[..., 4:], qconj(r)) + qmul(x[..., 4:], qconj(r_dot)))
    u = qmul(qmul(r, k), qconj(r))
    u_dot = qmul(qmul(r_dot, k), qconj(r)) + qmul(qmul(r, k), qconj(r_dot))
    J_u = _direction_jacobian(r, J_x[..., :4, :], k)
    J_u_dot = _direction_jacobian_derivative(r, J_x[..., :4, :], r_dot, J_x_dot[..., :4, :], k)
    J_t = translation_jacobian(x, J_x)
    J_t_dot = translation_jacobian_derivative(x, J_x, x_dot, J_x_dot)
    return p, p_dot, u, u_dot, J_u, J_u_dot, J_t, J_t_dot


def line_jacobian_derivative(
    x: np.ndarray, J_x: np.ndarray, x_dot: np.ndarray, J_x_dot: np.ndarray, axis: str = "z"
) -> np.ndarray:
    """Time derivative of :func:`line_jacobian`."""
    x, J_x = _pose_args("line_jacobian_derivative", x, J_x)
    x_dot, J_x_dot = _pose_args("line_jacobian_derivative", x_dot, J_x_dot, rate=True)
    p, p_dot, l_dir, l_dot, J_l, J_l_dot, J_t, J_t_dot = _axis_terms_derivative(x, J_x, x_dot, J_x_dot, axis)
    ST = np.swapaxes(crossmatrix4(l_dir), -1, -2)
    ST_dot = np.swapaxes(crossmatrix4(l_dot), -1, -2)
    J_m_dot = ST_dot @ J_t + ST @ J_t_dot + crossmatrix4(p_dot) @ J_l + crossmatrix4(p) @ J_l_dot
    return np.concatenate([J_l_dot, J_m_dot], axis=-2)


def plane_jacobian(x: np.ndarray, J_x: np.ndarray, axis: str = "z") -> np.ndarray:
    """J_pi (..., 8, n) of the plane n + eps d normal to ``axis`` of frame x, through its origin.

    n = r k r*, d = <p, n>: J_d = vec4(n)^T J_t + vec4(p)^T J_n (row 4 of the result).
    """
    x, J_x = _pose_args("plane_jacobian", x, J_x)
    k = _axis_quat(axis)
    r = x[..., :4]
    p = translation(x)
    n = qmul(qmul(r, k), qconj(r))
    J_n = _direction_jacobian(r, J_x[..., :4, :], k)
    J_t = translation_jacobian(x, J_x)
    J_d = n[..., None, :] @ J_t + p[..., None, :] @ J_n
    out = np.zeros(J_x.shape)
    out[..., :4, :] = J_n
    out[..., 4:5, :] = J_d
    return out


def plane_jacobian_derivative(
    x: np.ndarray, J_x: np.ndarray, x_dot: np.ndarray, J_x_dot: np.ndarray, axis: str = "z"
) -> np.ndarray:
    """Time derivative of :func:`plane_jacobian`."""
    x, J_x = _pose_args("plane_jacobian_derivative", x, J_x)
    x_dot, J_x_dot = _pose_args("plane_jacobian_derivative", x_dot, J_x_dot, rate=True)
    p, p_dot, n, n_dot, J_n, J_n_dot, J_t, J_t_dot = _axis_terms_derivative(x, J_x, x_dot, J_x_dot, axis)
    J_d_dot = n_dot[..., None, :] @ J_t + n[..., None, :] @ J_t_dot + p_dot[..., None, :] @ J_n + p[..., None, :] @ J_n_dot
    out = np.zeros(J_x.shape)
    out[..., :4, :] = J_n_dot
    out[..., 4:5, :] = J_d_dot
    return out


def twist_jacobian(x: np.ndarray, J_x: np.ndarray) -> np.ndarray:
    """Body-frame twist Jacobian J_xi (..., 6, n) of (5.2): vec6(xi^c) = J_xi q_dot.

    xi^c = 2 x* x_dot, so J_xi = 2 I6 H+8(x*) J_x; rows are [omega; v] in the frame itself
    (rad/s and m/s per unit joint velocity).
    """
    x, J_x = _pose_args("twist_jacobian", x, J_x)
    return 2.0 * (hamiplus8(conj(x)) @ J_x)[..., TWIST_ROWS, :]


def twist_jacobian_derivative(x: np.ndarray, J_x: np.ndarray, x_dot: np.ndarray, J_x_dot: np.ndarray) -> np.ndarray:
    """Time derivative of :func:`twist_jacobian`: 2 I6 (H+8(x_dot*) J_x + H+8(x*) J_x_dot)."""
    x, J_x = _pose_args("twist_jacobian_derivative", x, J_x)
    x_dot, J_x_dot = _pose_args("twist_jacobian_derivative", x_dot, J_x_dot, rate=True)
    return 2.0 * (hamiplus8(conj(x_dot)) @ J_x + hamiplus8(conj(x)) @ J_x_dot)[..., TWIST_ROWS, :]

