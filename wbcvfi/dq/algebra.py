"""Dual-quaternion algebra on numpy arrays shaped (..., 8) (thesis Appendix A.1.2).

h = h_P + eps h_D is stored as vec8(h) = [h1..h8] (Def. A.18), primary part first.
A unit DQ pose is x = r + eps (1/2) p r (rotation r, translation p, both quaternions).
All functions broadcast over leading dimensions.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from wbcvfi.errors import NotUnitError, ShapeError
from wbcvfi.dq.quaternion import (
    _IM,
    _IP,
    _SM,
    _SP,
    C4,
    haminus4,
    hamiplus4,
    qconj,
    qexp_pure,
    qlog_unit,
    qmul,
    quat_from_axis_angle,
    quat_from_matrix,
    quat_to_matrix,
)

__all__ = [
    "as_dq", "P", "D", "Re", "Im", "dq", "mul", "conj", "norm", "inv", "normalize",
    "is_unit", "check_unit", "hamiplus8", "haminus8", "C8", "cross", "dot", "crossmatrix8",
    "Ad", "log", "exp", "pow", "translation", "rotation", "from_rt", "from_translation",
    "from_rotation", "from_axis_angle", "from_matrix", "to_matrix", "from_se3", "to_se3",
    "vec3", "vec4", "vec6", "vec8", "pure3", "pure6", "identity", "E_",
]

C8 = np.block([[C4, np.zeros((4, 4))], [np.zeros((4, 4)), C4]])
"""Conjugating matrix (A.18): vec8(h*) = C8 vec8(h)."""

E_ = np.array([0.0, 0, 0, 0, 1, 0, 0, 0])
"""The dual unit eps as a DQ."""

_CONJ8 = np.diag(C8).copy()


def _block8(idx4: np.ndarray, sign4: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index/sign tables of H8 = [[H(P), 0], [H(D), H(P)]] so that H8(h) = h[idx] * sign."""
    idx = np.zeros((8, 8), dtype=int)
    sign = np.zeros((8, 8))
    idx[:4, :4] = idx4
    idx[4:, 4:] = idx4
    idx[4:, :4] = idx4 + 4
    sign[:4, :4] = sign4
    sign[4:, 4:] = sign4
    sign[4:, :4] = sign4
    return idx, sign


_IP8, _SP8 = _block8(_IP, _SP)
_IM8, _SM8 = _block8(_IM, _SM)


def as_dq(h: Any, name: str = "dual quaternion") -> np.ndarray:
    """Return ``h`` as a float array of shape (..., 8), raising :class:`ShapeError` otherwise."""
    a = np.asarray(h, dtype=float)
    if a.ndim == 0 or a.shape[-1] != 8:
        raise ShapeError(f"{name} must have shape (..., 8), got {a.shape}")
    return a


def identity(shape: tuple[int, ...] = ()) -> np.ndarray:
    """The unit DQ 1 (identity pose), broadcast to ``shape + (8,)``."""
    out = np.zeros(shape + (8,))
    out[..., 0] = 1.0
    return out


def P(h: np.ndarray) -> np.ndarray:
    """Primary part (a quaternion, shape (..., 4))."""
    return np.asarray(h)[..., :4]


def D(h: np.ndarray) -> np.ndarray:
    """Dual part (a quaternion, shape (..., 4))."""
    return np.asarray(h)[..., 4:]


def dq(primary: np.ndarray, dual: np.ndarray) -> np.ndarray:
    """Assemble h = primary + eps dual from two quaternions (..., 4)."""
    primary, dual = np.broadcast_arrays(np.asarray(primary, float), np.asarray(dual, float))
    return np.concatenate([primary, dual], axis=-1)


def Re(h: np.ndarray) -> np.ndarray:
    """Real part Re(h) = Re(h_P) + eps Re(h_D), as a DQ."""
    h = np.asarray(h, dtype=float)
    out = np.zeros_like(h)
    out[..., 0] = h[..., 0]
    out[..., 4] = h[..., 4]
    return out


def Im(h: np.ndarray) -> np.ndarray:
    """Imaginary part Im(h) = h - Re(h), as a DQ."""
    h = np.array(h, dtype=float)
    h[..., 0] = 0.0
    h[..., 4] = 0.0
    return h


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """DQ product a b = a_P b_P + eps (a_P b_D + a_D b_P): vec8(ab) = H+8(a) vec8(b) (A.17)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return (a[..., _IP8] * _SP8 @ b[..., None])[..., 0]


def conj(h: np.ndarray) -> np.ndarray:
    """Conjugate h* = h_P* + eps h_D* (A.16)."""
    return np.asarray(h, dtype=float) * _CONJ8


def norm(h: np.ndarray) -> np.ndarray:
    """Norm ||h|| = sqrt(h* h) (Def. A.17), a dual number returned as a DQ [|h_P|,0,0,0, <h_P,h_D>/|h_P|,0,0,0]."""
    h = np.asarray(h, dtype=float)
    n0 = np.linalg.norm(h[..., :4], axis=-1)
    out = np.zeros_like(h)
    out[..., 0] = n0
    out[..., 4] = np.sum(h[..., :4] * h[..., 4:], axis=-1) / n0
    return out


def inv(h: np.ndarray) -> np.ndarray:
    """Inverse h^{-1} = h* (h h*)^{-1}; requires a non-zero primary part."""
    h = np.asarray(h, dtype=float)
    n2 = np.sum(h[..., :4] ** 2, axis=-1)  # primary of ||h||^2
    d2 = 2.0 * np.sum(h[..., :4] * h[..., 4:], axis=-1)  # dual of ||h||^2
    c = conj(h)
    a = 1.0 / n2
    b = -d2 / n2**2
    # (c_P + eps c_D)(a + eps b) = a c_P + eps (a c_D + b c_P)
    return dq(c[..., :4] * a[..., None], c[..., 4:] * a[..., None] + c[..., :4] * b[..., None])


def normalize(h: np.ndarray) -> np.ndarray:
    """h ||h||^{-1}: the closest unit DQ (primary normalised, dual made orthogonal to it)."""
    h = np.asarray(h, dtype=float)
    n0 = np.linalg.norm(h[..., :4], axis=-1, keepdims=True)
    p = h[..., :4] / n0
    d = h[..., 4:] / n0
    d = d - p * np.sum(p * d, axis=-1, keepdims=True)
    return np.concatenate([p, d], axis=-1)


def is_unit(h: np.ndarray, *, tol: float = 1e-9) -> np.ndarray:
    """True where ||h|| = 1 within ``tol`` (|h_P| = 1 and <h_P, h_D> = 0)."""
    h = np.asarray(h, dtype=float)
    return (np.abs(np.linalg.norm(h[..., :4], axis=-1) - 1.0) <= tol) & (
        np.abs(np.sum(h[..., :4] * h[..., 4:], axis=-1)) <= tol
    )


def check_unit(h: Any, name: str = "pose", *, tol: float = 1e-8) -> np.ndarray:
    """Return ``h`` as an (..., 8) array, raising :class:`NotUnitError` naming ``name`` if it is not unit."""
    a = as_dq(h, name)
    ok = is_unit(a, tol=tol)
    if not np.all(ok):
        bad = a[~ok] if a.ndim > 1 else a
        bad = np.atleast_2d(bad)[0]
        raise NotUnitError(
            f"{name} must be a unit dual quaternion (|P| = 1, <P, D> = 0 within {tol:g}); "
            f"got |P| = {np.linalg.norm(bad[:4]):.6g}, <P, D> = {np.dot(bad[:4], bad[4:]):.3g}"
        )
    return a


def hamiplus8(h: np.ndarray) -> np.ndarray:
    """H+8(h) (A.17), shape (..., 8, 8): vec8(h b) = H+8(h) vec8(b)."""
    return np.asarray(h, dtype=float)[..., _IP8] * _SP8


def haminus8(h: np.ndarray) -> np.ndarray:
    """H-8(h) (A.17), shape (..., 8, 8): vec8(a h) = H-8(h) vec8(a)."""
    return np.asarray(h, dtype=float)[..., _IM8] * _SM8


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """DQ cross product a x b = (ab - ba)/2."""
    return 0.5 * (mul(a, b) - mul(b, a))


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """DQ inner product <a, b> = -(ab + ba)/2; for pure a, b a dual number (returned as a DQ)."""
    return -0.5 * (mul(a, b) + mul(b, a))


def crossmatrix8(a: np.ndarray) -> np.ndarray:
    """S8(a) = (H+8(a) - H-8(a))/2: vec8(a x b) = S8(a) vec8(b)."""
    return 0.5 * (hamiplus8(a) - haminus8(a))


def Ad(x: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Adjoint transformation Ad(x) h = x h x* (A.11, A.25) for unit x."""
    return mul(mul(x, h), conj(x))


def translation(x: np.ndarray) -> np.ndarray:
    """Translation p = 2 D(x) P(x)* of a unit DQ, as a pure quaternion (..., 4)."""
    x = np.asarray(x, dtype=float)
    return 2.0 * qmul(x[..., 4:], qconj(x[..., :4]))


def rotation(x: np.ndarray) -> np.ndarray:
    """Rotation r = P(x) of a unit DQ, a unit quaternion (..., 4)."""
    return np.asarray(x, dtype=float)[..., :4]


def from_rt(r: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Unit DQ x = r + eps (1/2) p r from rotation r (..., 4) and translation p (..., 3) [m] or pure (..., 4)."""
    r = np.asarray(r, dtype=float)
    p = np.asarray(p, dtype=float)
    if p.shape[-1] == 3:
        p = pure3(p)
    if p.shape[-1] != 4 or r.shape[-1] != 4:
        raise ShapeError(f"from_rt: r must be (..., 4) and p (..., 3) or (..., 4); got {r.shape}, {p.shape}")
    return dq(r, 0.5 * qmul(p, r))


def from_translation(p: np.ndarray) -> np.ndarray:
    """Pure translation 1 + eps p/2, p in m (..., 3)."""
    p = np.asarray(p, dtype=float)
    return from_rt(np.broadcast_to(np.array([1.0, 0, 0, 0]), p.shape[:-1] + (4,)), p)


def from_rotation(r: np.ndarray) -> np.ndarray:
    """Pure rotation r (..., 4) as a DQ."""
    r = np.asarray(r, dtype=float)
    return dq(r, np.zeros_like(r))


def from_axis_angle(axis: np.ndarray, angle: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
    """Pose with rotation ``angle`` [rad] about ``axis`` (..., 3), then translation ``p`` [m]."""
    r = quat_from_axis_angle(axis, angle)
    return from_rt(r, np.zeros(r.shape[:-1] + (3,)) if p is None else p)


def from_matrix(R: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
    """Pose from rotation matrix R (..., 3, 3) and translation p (..., 3), or from a 4x4 homogeneous matrix."""
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] == (4, 4) and p is None:
        R, p = R[..., :3, :3], R[..., :3, 3]
    r = quat_from_matrix(R)
    return from_rt(r, np.zeros(r.shape[:-1] + (3,)) if p is None else p)


def to_matrix(x: np.ndarray) -> np.ndarray:
    """Homogeneous transform (..., 4, 4) of a unit DQ."""
    x = np.asarray(x, dtype=float)
    out = np.zeros(x.shape[:-1] + (4, 4))
    out[..., :3, :3] = quat_to_matrix(x[..., :4])
    out[..., :3, 3] = translation(x)[..., 1:]
    out[..., 3, 3] = 1.0
    return out


def from_se3(M: Any) -> np.ndarray:
    """Unit DQ (8,) from a ``pinocchio.SE3`` (or anything with ``.rotation`` and ``.translation``)."""
    return from_matrix(np.asarray(M.rotation), np.asarray(M.translation))


def to_se3(x: np.ndarray) -> Any:
    """``pinocchio.SE3`` of a single unit DQ."""
    import pinocchio as pin

    T = to_matrix(check_unit(x))
    return pin.SE3(T[:3, :3].copy(), T[:3, 3].copy())


def log(x: np.ndarray) -> np.ndarray:
    """log x = phi n / 2 + eps p / 2 (Def. A.21) of a unit DQ: a pure DQ (..., 8)."""
    x = np.asarray(x, dtype=float)
    return dq(qlog_unit(x[..., :4]), 0.5 * translation(x))


def exp(g: np.ndarray) -> np.ndarray:
    """exp g = P(exp g) + eps D(g) P(exp g) (Def. A.22) of a pure DQ g."""
    g = np.asarray(g, dtype=float)
    pe = qexp_pure(g[..., :4])
    return dq(pe, qmul(g[..., 4:], pe))


def pow(x: np.ndarray, lam: float | np.ndarray) -> np.ndarray:  # noqa: A001 - named as in the thesis
    """x^lambda = exp(lambda log x) (Def. A.23)."""
    lam = np.asarray(lam, dtype=float)
    return exp(log(x) * lam[..., None] if lam.ndim else log(x) * lam)


def pure3(v: np.ndarray) -> np.ndarray:
    """Pure quaternion (..., 4) from a 3-vector (..., 3)."""
    v = np.asarray(v, dtype=float)
    if v.shape[-1] != 3:
        raise ShapeError(f"expected a 3-vector (..., 3), got {v.shape}")
    return np.concatenate([np.zeros(v.shape[:-1] + (1,)), v], axis=-1)


def pure6(v: np.ndarray) -> np.ndarray:
    """Pure DQ (..., 8) from a 6-vector [primary xyz, dual xyz] (..., 6)."""
    v = np.asarray(v, dtype=float)
    if v.shape[-1] != 6:
        raise ShapeError(f"expected a 6-vector (..., 6), got {v.shape}")
    z = np.zeros(v.shape[:-1] + (1,))
    return np.concatenate([z, v[..., :3], z, v[..., 3:]], axis=-1)


def vec3(h: np.ndarray) -> np.ndarray:
    """Imaginary part of a quaternion (..., 4) -> (..., 3)."""
    return np.asarray(h)[..., 1:4]


def vec4(h: np.ndarray) -> np.ndarray:
    """vec4 of a quaternion (identity on (..., 4)); of a DQ, its primary part."""
    return np.asarray(h)[..., :4]


def vec6(h: np.ndarray) -> np.ndarray:
    """vec6 of a pure DQ: [h2, h3, h4, h6, h7, h8]."""
    h = np.asarray(h)
    return np.concatenate([h[..., 1:4], h[..., 5:8]], axis=-1)


def vec8(h: np.ndarray) -> np.ndarray:
    """vec8 (identity on (..., 8) arrays)."""
    return np.asarray(h)
