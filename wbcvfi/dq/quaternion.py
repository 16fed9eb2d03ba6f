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


# H+4(h)[i, j] = _SP[i, j] * h[_IP[i, j]] and H-4(h)[i, j] = _SM[i, j] * h[_IM[i, j]] (A.5)
_IP = np.array([[0, 1, 2, 3], [1, 0, 3, 2], [2, 3, 0, 1], [3, 2, 1, 0]])
_SP = np.array([[1.0, -1, -1, -1], [1, 1, -1, 1], [1, 1, 1, -1], [1, -1, 1, 1]])
_IM = _IP
_SM = np.array([[1.0, -1, -1, -1], [1, 1, 1, -1], [1, -1, 1, 1], [1, 1, -1, 1]])
_CONJ4 = np.array([1.0, -1, -1, -1])


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a b of quaternions (..., 4): vec4(ab) = H+4(a) vec4(b) (A.6)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return (a[..., _IP] * _SP @ b[..., None])[..., 0]


def qconj(h: np.ndarray) -> np.ndarray:
    """Conjugate h* = Re(h) - Im(h) (A.2)."""
    return np.asarray(h, dtype=float) * _CONJ4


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
    return np.asarray(h, dtype=float)[..., _IP] * _SP


def haminus4(h: np.ndarray) -> np.ndarray:
    """Hamilton operator H-4(h) (A.5), shape (..., 4, 4): vec4(a h) = H-4(h) vec4(a)."""
    return np.asarray(h, dtype=float)[..., _IM] * _SM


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


def _shepperd_map() -> np.ndarray:
    """Constant (16, 10) map from [vec(R), 1] to K = 4 q q^T (row-major), so that K is linear in R."""
    A = np.zeros((4, 4, 10))
    one = 9
    r = lambda i, j: 3 * i + j  # noqa: E731
    diag = [(+1, +1, +1), (+1, -1, -1), (-1, +1, -1), (-1, -1, +1)]
    for k, (a, b, c) in enumerate(diag):
        A[k, k, one] = 1.0
        A[k, k, r(0, 0)], A[k, k, r(1, 1)], A[k, k, r(2, 2)] = a, b, c
    off = {(0, 1): [(r(2, 1), 1), (r(1, 2), -1)], (0, 2): [(r(0, 2), 1), (r(2, 0), -1)],
           (0, 3): [(r(1, 0), 1), (r(0, 1), -1)], (1, 2): [(r(0, 1), 1), (r(1, 0), 1)],
           (1, 3): [(r(0, 2), 1), (r(2, 0), 1)], (2, 3): [(r(1, 2), 1), (r(2, 1), 1)]}
    for (i, j), terms in off.items():
        for idx, sgn in terms:
            A[i, j, idx] = A[j, i, idx] = sgn
    return A.reshape(16, 10)


_SHEPPERD = _shepperd_map()


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (..., 4) with non-negative real part from a rotation matrix (..., 3, 3).

    Shepperd's method, vectorised: K = 4 q q^T is linear in R; each sample takes the column of
    K with the largest diagonal pivot, which is numerically stable for every rotation.
    """
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3):
        raise ShapeError(f"rotation matrix must have shape (..., 3, 3), got {R.shape}")
    batch = R.shape[:-2]
    flat = np.concatenate([R.reshape(batch + (9,)), np.ones(batch + (1,))], axis=-1)
    K = (flat @ _SHEPPERD.T).reshape(batch + (4, 4))
    diag = np.diagonal(K, axis1=-2, axis2=-1)
    k = np.argmax(diag, axis=-1)
    col = np.take_along_axis(K, k[..., None, None], axis=-1)[..., 0]
    piv = np.take_along_axis(diag, k[..., None], axis=-1)
    q = col / (2.0 * np.sqrt(piv))
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def qrotate(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate 3-vectors v (..., 3) by unit quaternion r (..., 4): vec3(r v r*) (Ad, A.11)."""
    v = np.asarray(v, dtype=float)
    pv = np.concatenate([np.zeros(v.shape[:-1] + (1,)), v], axis=-1)
    return qmul(qmul(r, pv), qconj(r))[..., 1:]
