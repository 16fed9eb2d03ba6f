"""Constant DQ tensors and small twist helpers of the batched kinematics (:mod:`wbcvfi.kinematics.batch`).

Every tensor here is obtained by evaluating DQ products on basis elements, so the products
with them are DQ algebra written as matrix products:

- adjoint tensors: vec6(Ad(x) h) = reshape(outer(x) @ T, (6, 6)) @ vec6(h) for pure h, with
  outer(x) = P(x) (x) x (32 products; Ad has no dual-dual terms);
- the DQ cross product a x b = (ab - ba)/2 of pure DQs as a bilinear form on vec6;
- ad6(V): the matrix of h -> V x h.

vec6 of a pure DQ h = [h2 h3 h4 h6 h7 h8] = [omega; v] (DESIGN.md conventions).
"""

from __future__ import annotations

import math

import numpy as np

from wbcvfi.dq import algebra as dqa

__all__ = ["TWIST", "adjoint_tensor", "outer", "inverse_adjoint6", "motion_cross", "ad6", "embed_twist",
           "AD", "AD_CONJ", "CROSS_E"]

TWIST = np.array([1, 2, 3, 5, 6, 7])


def adjoint_tensor(conjugate: bool) -> np.ndarray:
    """Tensor T (64, 36) with vec6(Ad(x) h) = reshape((x (x) x) @ T, (6, 6)) @ vec6(h) for pure h.

    Ad(x) h = x h x* is a quadratic form in the coefficients of x; T holds its symmetrised
    coefficients, obtained by evaluating DQ products on basis elements. With ``conjugate`` the
    map is Ad(x*) h = x* h x.
    """
    E = np.eye(8)
    Hs = np.zeros((6, 8))
    Hs[np.arange(6), TWIST] = 1.0
    a = E[:, None, None, :]  # (8, 1, 1, 8)
    b = E[None, :, None, :]  # (1, 8, 1, 8)
    h = Hs[None, None, :, :]  # (1, 1, 6, 8)
    if conjugate:
        ab = dqa.mul(dqa.mul(dqa.conj(a), h), b)
        ba = dqa.mul(dqa.mul(dqa.conj(b), h), a)
    else:
        ab = dqa.mul(dqa.mul(a, h), dqa.conj(b))
        ba = dqa.mul(dqa.mul(b, h), dqa.conj(a))
    T = 0.5 * (ab + ba)[..., TWIST]  # (8, 8, 6 inputs, 6 outputs)
    return np.ascontiguousarray(T.swapaxes(-1, -2).reshape(64, 36))


def _primary_outer_tensor(T64: np.ndarray) -> np.ndarray:
    """Rewrite a symmetric quadratic form in x (64 rows, x_k x_l) on the 32 products P(x)_k x_l.

    Every entry of Ad(x) is bilinear in (P(x), x): primary block P P, dual block P D (no D D terms).
    """
    T = T64.reshape(8, 8, -1)
    if np.abs(T[4:, 4:]).max() > 1e-15:
        raise AssertionError("quadratic form has dual-dual terms")
    out = T[:4].copy()  # r_k x_l for l < 4: both (k, l) and (l, k) appear among the 32 products
    out[:, 4:] += T[4:, :4].swapaxes(0, 1)  # r_k d_l collects (k, l) and (l, k)
    return np.ascontiguousarray(out.reshape(32, -1))


AD = _primary_outer_tensor(adjoint_tensor(False))  # (32, 36)
AD_CONJ = _primary_outer_tensor(adjoint_tensor(True))


def outer(x: np.ndarray) -> np.ndarray:
    """P(x) (x) x flattened: (..., 32), the products the adjoint tensors act on."""
    return (x[..., :4, None] * x[..., None, :]).reshape(x.shape[:-1] + (32,))


def inverse_adjoint6(x: np.ndarray) -> np.ndarray:
    """6x6 matrices (..., 6, 6) of h -> Ad(x*) h = x* h x on pure DQs (vec6 = [primary; dual])."""
    return (outer(x).reshape(-1, 32) @ AD_CONJ).reshape(x.shape[:-1] + (6, 6))


_I1 = np.array([1, 2, 0])
_I2 = np.array([2, 0, 1])


def _cross_tensor() -> np.ndarray:
    """E (6, 36): (a x b)_r = E[r] . vec(a b^T) for vec6 twists, from the DQ product of basis elements."""
    B = np.zeros((6, 8))
    B[np.arange(6), TWIST] = 1.0
    c = 0.5 * (dqa.mul(B[:, None, :], B[None, :, :]) - dqa.mul(B[None, :, :], B[:, None, :]))  # (6, 6, 8)
    return np.ascontiguousarray(np.moveaxis(c[..., TWIST], -1, 0).reshape(6, 36))


CROSS_E = _cross_tensor()


def motion_cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """DQ cross product a x b = (ab - ba)/2 of pure DQs stored as vec6 along axis -2.

    a, b (..., 6, m): rows [omega; v]; result [w_a x w_b; w_a x v_b + v_a x w_b] (..., 6, m).
    Small arrays use the bilinear form E vec(a b^T) (two numpy calls); large ones the index form.
    """
    shape = np.broadcast_shapes(a.shape, b.shape)
    if math.prod(shape) <= 512:
        ab = (a[..., :, None, :] * b[..., None, :, :]).reshape(shape[:-2] + (36, shape[-1]))
        return CROSS_E @ ab
    wa, va, wb, vb = a[..., :3, :], a[..., 3:, :], b[..., :3, :], b[..., 3:, :]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    wa1, wa2 = wa[..., _I1, :], wa[..., _I2, :]
    out[..., :3, :] = wa1 * wb[..., _I2, :] - wa2 * wb[..., _I1, :]
    out[..., 3:, :] = (wa1 * vb[..., _I2, :] - wa2 * vb[..., _I1, :]) + (
        va[..., _I1, :] * wb[..., _I2, :] - va[..., _I2, :] * wb[..., _I1, :]
    )
    return out


_AD6_IDX = np.array([
    [0, 3, 2, 0, 0, 0], [3, 0, 1, 0, 0, 0], [2, 1, 0, 0, 0, 0],
    [0, 6, 5, 0, 3, 2], [6, 0, 4, 3, 0, 1], [5, 4, 0, 2, 1, 0]])
_AD6_SIGN = np.array([
    [0.0, -1, 1, 0, 0, 0], [1, 0, -1, 0, 0, 0], [-1, 1, 0, 0, 0, 0],
    [0, -1, 1, 0, -1, 1], [1, 0, -1, 1, 0, -1], [-1, 1, 0, -1, 1, 0]])


def ad6(V: np.ndarray) -> np.ndarray:
    """Matrix (..., 6, 6) of h -> V x h (DQ cross product) for twists V = [omega; v] (..., 6):
    [[S(omega), 0], [S(v), S(omega)]]."""
    packed = np.concatenate([np.zeros(V.shape[:-1] + (1,)), V], axis=-1)
    return packed[..., _AD6_IDX] * _AD6_SIGN


def embed_twist(t6: np.ndarray) -> np.ndarray:
    """vec6 [omega; v] (..., 6) -> pure DQ (..., 8)."""
    out = np.zeros(t6.shape[:-1] + (8,))
    out[..., TWIST] = t6
    return out
