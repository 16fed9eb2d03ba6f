"""Quaternion algebra on numpy arrays shaped (..., 4) (thesis Appendix A.1.1).

A quaternion h = h1 + i h2 + j h3 + k h4 is stored as ``[h1, h2, h3, h4]`` (vec4, A.4).
All functions broadcast over leading dimensions, so batches come free.
"""

from __future__ import annotations

import numpy as np

from wbcvfi.errors import ShapeError

__all__ = [
    "as_quat",
    "qmul",
    "qconj",
    "qnorm",
    "qinv",
    "qnormalize",
    "haminus4",
    "hamiplus4",
    "C4",
    "qcross",
    "qdot",
    "crossmatrix4",
    "qexp_pure",
    "qlog_unit",
    "quat_from_axis_angle",
    "quat_from_matrix",
    "quat_to_matrix",
    "qrotate",
]

C4 = np.diag([1.0, -1.0, -1.0, -1.0])
"""Conjugating matrix (A.7): vec4(h*) = C4 vec4(h)."""


def as_quat(h: np.ndarray, name: str = "quaternion") -> np.ndarray:
    """Return ``h`` as a float array of shape (..., 4), raising :class:`ShapeError` otherwise."""
    a = np.asarray(h, dtype=float)
    if a.ndim == 0 or a.shape[-1] != 4:
        raise ShapeError(f"{name} must have shape (..., 4), got {a.shape}")
    return a


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a b of quaternions (..., 4)."""
    a0, a1, a2, a3 = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    b0, b1, b2, b3 = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack(
        [
            a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
        ],
        axis=-1,
    )


def qconj(h: np.ndarray) -> np.ndarray:
    """Conjugate h* = Re(h) - Im(h) (A.2)."""
    h = np.asarray(h, dtype=float)
    out = -h
    out[..., 0] = h[..., 0]
    return out


def qnorm(h: np.ndarray) -> np.ndarray:
    """Norm ||h|| = sqrt(h* h) (A.3); shape (...)."""
    return np.linalg.norm(np.asarray(h, dtype=float), axis=-1)


def qinv(h: np.ndarray) -> np.ndarray:
    """Inverse h^{-1} = h* / ||h||^2."""
    h = np.asarray(h, dtype=float)
    return qconj(h) / np.sum(h * h, axis=-1, keepdims=True)


def qnormalize(h: np.ndarray) -> np.ndarray:
    """h / ||h||."""
    h = np.asarray(h, dtype=float)
    return h / np.linalg.norm(h, axis=-1, keepdims=True)


def hamiplus4(h: np.ndarray) -> np.ndarray:
    """Hamilton operator H+4(h) (A.5), shape (..., 4, 4): vec4(h b) = H+4(h) vec4(b)."""
    h0, h1, h2, h3 = np.moveaxis(np.asarray(h, dtype=float), -1, 0)
    return np.stack(
        [
            np.stack([h0, -h1, -h2, -h3], -1),
            np.stack([h1, h0, -h3, h2], -1),
            np.stack([h2, h3, h0, -h1], -1),
            np.stack([h3, -h2, h1, h0], -1),
        ],
        axis=-2,
    )


def haminus4(h: np.ndarray) -> np.ndarray:
    """Hamilton operator H-4(h) (A.5), shape (..., 4, 4): vec4(a h) = H-4(h) vec4(a)."""
    h0, h1, h2, h3 = np.moveaxis(np.asarray(h, dtype=float), -1, 0)
    return np.stack(
        [
            np.stack([h0, -h1, -h2, -h3], -1),
            np.stack([h1, h0, h3, -h2], -1),
            np.stack([h2, -h3, h0, h1], -1),
            np.stack([h3, h2, -h1, h0], -1),
        ],
        axis=-2,
    )


def qcross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product a x b = (ab - ba)/2 (A.8); for pure quaternions the 3-D cross product."""
    return 0.5 * (qmul(a, b) - qmul(b, a))


def qdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Inner product <a, b> = -(ab + ba)/2 (A.9), returned as the real number vec4(a).vec4(b) for pure a, b.

    For general quaternions this returns the 4-D Euclidean inner product, which equals
    Re(a* b) and coincides with (A.9) on pure quaternions.
    """
    return np.sum(np.asarray(a, dtype=float) * np.asarray(b, dtype=float), axis=-1)


def crossmatrix4(a: np.ndarray) -> np.ndarray:
    """S(a) = (H+4(a) - H-4(a))/2 (A.10): vec4(a x b) = S(a) vec4(b)."""
    return 0.5 * (hamiplus4(a) - haminus4(a))


def qexp_pure(g: np.ndarray) -> np.ndarray:
    """exp of a pure quaternion g: cos||g|| + sin||g|| g/||g|| (Def. A.22, primary part)."""
    g = np.asarray(g, dtype=float)
    th = np.linalg.norm(g[..., 1:], axis=-1)
    # sinc(x) = sin(x)/x, safe at 0; numpy's sinc is sin(pi x)/(pi x)
    s = np.sinc(th / np.pi)
    out = g * s[..., None]
    out[..., 0] = np.cos(th)
    return out


def qlog_unit(r: np.ndarray) -> np.ndarray:
    """log of a unit quaternion r = cos(phi/2) + n sin(phi/2): the pure quaternion phi n / 2 (Def. A.21)."""
    r = np.asarray(r, dtype=float)
    v = r[..., 1:]
    sn = np.linalg.norm(v, axis=-1)
    half = np.arctan2(sn, r[..., 0])
    # half / sin(half) -> 1 as half -> 0 ; sn = sin(half)
    factor = np.where(sn > 1e-12, half / np.where(sn > 1e-12, sn, 1.0), 1.0 / np.maximum(r[..., 0], 1e-300))
    out = np.zeros_like(r)
    out[..., 1:] = v * factor[..., None]
    return out


def quat_from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Unit quaternion cos(angle/2) + n sin(angle/2); ``axis`` (..., 3) is normalised, ``angle`` in rad."""
    axis = np.asarray(axis, dtype=float)
    if axis.shape[-1] != 3:
        raise ShapeError(f"axis must have shape (..., 3), got {axis.shape}")
    n = np.linalg.norm(axis, axis=-1, keepdims=True)
    if np.any(n < 1e-15):
        raise ShapeError("axis must be non-zero")
    angle = np.asarray(angle, dtype=float)[..., None]
    return np.concatenate([np.cos(angle / 2), np.sin(angle / 2) * axis / n], axis=-1)


def quat_to_matrix(r: np.ndarray) -> np.ndarray:
    """Rotation matrix (..., 3, 3) of a unit quaternion (..., 4)."""
    w, x, y, z = np.moveaxis(np.asarray(r, dtype=float), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (..., 4) with non-negative real part from a rotation matrix (..., 3, 3).

    Shepperd's method, vectorised: of the four algebraically equivalent formulas, each
    sample uses the one with the largest pivot (numerically stable for every rotation).
    """
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3):
        raise ShapeError(f"rotation matrix must have shape (..., 3, 3), got {R.shape}")
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    piv = np.stack([tr, m00, m11, m22], axis=-1)
    k = np.argmax(piv, axis=-1)
    cands = np.empty(R.shape[:-2] + (4, 4))
    s0 = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2
    cands[..., 0, :] = np.stack(
        [0.25 * s0, (R[..., 2, 1] - R[..., 1, 2]) / s0, (R[..., 0, 2] - R[..., 2, 0]) / s0, (R[..., 1, 0] - R[..., 0, 1]) / s0], -1
    )
    s1 = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 1e-300)) * 2
    cands[..., 1, :] = np.stack(
        [(R[..., 2, 1] - R[..., 1, 2]) / s1, 0.25 * s1, (R[..., 0, 1] + R[..., 1, 0]) / s1, (R[..., 0, 2] + R[..., 2, 0]) / s1], -1
    )
    s2 = np.sqrt(np.maximum(1.0 - m00 + m11 - m22, 1e-300)) * 2
    cands[..., 2, :] = np.stack(
        [(R[..., 0, 2] - R[..., 2, 0]) / s2, (R[..., 0, 1] + R[..., 1, 0]) / s2, 0.25 * s2, (R[..., 1, 2] + R[..., 2, 1]) / s2], -1
    )
    s3 = np.sqrt(np.maximum(1.0 - m00 - m11 + m22, 1e-300)) * 2
    cands[..., 3, :] = np.stack(
        [(R[..., 1, 0] - R[..., 0, 1]) / s3, (R[..., 0, 2] + R[..., 2, 0]) / s3, (R[..., 1, 2] + R[..., 2, 1]) / s3, 0.25 * s3], -1
    )
    q = np.take_along_axis(cands, k[..., None, None], axis=-2)[..., 0, :]
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)
    return qnormalize(q)


def qrotate(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate 3-vectors v (..., 3) by unit quaternion r (..., 4): vec3(r v r*) (Ad, A.11)."""
    v = np.asarray(v, dtype=float)
    pv = np.concatenate([np.zeros(v.shape[:-1] + (1,)), v], axis=-1)
    return qmul(qmul(r, pv), qconj(r))[..., 1:]
