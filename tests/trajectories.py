"""Moving obstacles on closed-form trajectories for the row tests (their rates are the exact derivatives, so
finite differences in t check the rows' ζ and ζ̇): a line, a plane and a point, with states at time t [s]."""

from __future__ import annotations

import numpy as np

from wbcvfi.vfi.obstacles import line_state, plane_state, point_state


def moving_line(t: float):  # noqa: ANN201
    """A line translating along a sinusoid and rising, its direction turning about z at 0.4 rad/s."""
    w = 0.7
    p = np.array([0.4 + 0.1 * np.sin(w * t), 0.2, 0.3 * t])
    pd = np.array([0.1 * w * np.cos(w * t), 0.0, 0.3])
    pdd = np.array([-0.1 * w * w * np.sin(w * t), 0.0, 0.0])
    a = 0.4 * t
    d = np.array([np.cos(a), np.sin(a), 0.0])
    dd = 0.4 * np.array([-np.sin(a), np.cos(a), 0.0])
    return line_state(p, d, pd, pdd, dd, -0.16 * d)


def moving_plane(t: float):  # noqa: ANN201
    """A plane rising with constant acceleration, its normal tilting about y at 0.3 rad/s."""
    p = np.array([0.0, 0.0, 0.6 + 0.05 * t * t])
    pd, pdd = np.array([0.0, 0.0, 0.1 * t]), np.array([0.0, 0.0, 0.1])
    a = 0.3 * t
    nrm = np.array([np.sin(a), 0.0, np.cos(a)])
    nd = 0.3 * np.array([np.cos(a), 0.0, -np.sin(a)])
    return plane_state(p, nrm, pd, pdd, nd, -0.09 * nrm)


def moving_point(t: float):  # noqa: ANN201
    """A point on a rising circle of radius 0.3 m at 1.3 rad/s."""
    w = 1.3
    p = np.array([0.3 * np.cos(w * t), 0.3 * np.sin(w * t), 0.5 + 0.2 * t])
    pd = np.array([-0.3 * w * np.sin(w * t), 0.3 * w * np.cos(w * t), 0.2])
    return point_state(p, pd, -w * w * np.array([p[0], p[1], 0.0]))
