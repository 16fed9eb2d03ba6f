"""Compiled (numba) CDTS frames: relative and absolute poses and Jacobians in one call.

The formulas of :mod:`wbcvfi.kinematics.cdts` (thesis §4.5.1, Adorno 2011), written out on quaternion
components so that :class:`~wbcvfi.kinematics.cdts.CooperativeFrames` costs a few µs a step instead of
~40 numpy calls:

    x_r = x2* x1,                        J_rel = H+8(x2*) J1 + H-8(x1) C8 J2,
    x_a = x2 x_r^(1/2),                  J_abs = H-8(x_r^(1/2)) J2 + H+8(x2) J_half,

with x_r^(1/2) = exp(log(x_r)/2) (Def. A.23) and J_half from the quaternion log/exp Jacobians
(:func:`~wbcvfi.kinematics.cdts.quaternion_log_jacobian`, :func:`~wbcvfi.kinematics.cdts.quaternion_exp_jacobian`).
The numpy functions stay as the oracle: ``tests/test_cdts.py`` compares both (and the numpy ones with
finite differences).
"""

from __future__ import annotations

import numba
import numpy as np

from wbcvfi.kinematics.compiled import _dqmul, _qmul

__all__ = ["cdts_frames", "flips_relative"]

_JIT = {"cache": True, "nogil": True}

# numpy scalars, not Python constants: a constant argument is typed Literal[int] / Literal[bool], and numba
# compiles _left, _right and _dq_right once per combination (4 + 4 + 2 specializations instead of 3)
_I0, _I4, _FALSE, _TRUE = np.int64(0), np.int64(4), np.bool_(False), np.bool_(True)


@numba.njit(**_JIT)
def _left(a, M, out, r0, add):  # noqa: ANN001, ANN202 - out[r0:r0+4] (+)= H+4(a) M (columns a m)
    for c in range(M.shape[1]):
        p = _qmul(a[0], a[1], a[2], a[3], M[0, c], M[1, c], M[2, c], M[3, c])
        for i in range(4):
            out[r0 + i, c] = p[i] + (out[r0 + i, c] if add else 0.0)


@numba.njit(**_JIT)
def _right(a, M, out, r0, add):  # noqa: ANN001, ANN202 - out[r0:r0+4] (+)= H-4(a) M (columns m a)
    for c in range(M.shape[1]):
        p = _qmul(M[0, c], M[1, c], M[2, c], M[3, c], a[0], a[1], a[2], a[3])
        for i in range(4):
            out[r0 + i, c] = p[i] + (out[r0 + i, c] if add else 0.0)


@numba.njit(**_JIT)
def _dq_left(x, J, out):  # noqa: ANN001, ANN202 - out = H+8(x) J: (x_P j_P, x_P j_D + x_D j_P)
    _left(x[:4], J[:4], out, _I0, _FALSE)
    _left(x[:4], J[4:], out, _I4, _FALSE)
    _left(x[4:], J[:4], out, _I4, _TRUE)


@numba.njit(**_JIT)
def _dq_right(x, J, out, add):  # noqa: ANN001, ANN202 - out (+)= H-8(x) J: (j_P x_P, j_P x_D + j_D x_P)
    _right(x[:4], J[:4], out, _I0, add)
    _right(x[4:], J[:4], out, _I4, add)
    _right(x[:4], J[4:], out, _I4, _TRUE)


@numba.njit(**_JIT)
def flips_relative(r1, r2):  # noqa: ANN001, ANN201
    """Whether x1 is to be negated for x_r = x2* x1 of non-negative real part: r2 · r1 < 0 on the first four
    entries (the rotations) of x1, x2 (:func:`~wbcvfi.kinematics.cdts.relative_sign`, its numpy form)."""
    return r1[0] * r2[0] + r1[1] * r2[1] + r1[2] * r2[2] + r1[3] * r2[3] < 0.0


@numba.njit(**_JIT)
def cdts_frames(x1, J1, x2, J2, xr, Jr, xa, Ja):  # noqa: ANN001, ANN201
    """Relative pose xr (8,) (of non-negative real part: :func:`~wbcvfi.kinematics.cdts.relative_sign`), J_rel
    (8, n), absolute pose xa (8,), J_abs (8, n) of poses x1, x2 (8,) with pose Jacobians J1, J2 (8, n) (module
    docstring; outputs written in place)."""
    n = J1.shape[1]
    if flips_relative(x1, x2):
        x1, J1 = -x1, -J1  # x_r of non-negative real part (wbcvfi.kinematics.cdts.relative_sign)
    x2c = np.empty(8)
    x2c[0], x2c[4] = x2[0], x2[4]
    for i in (1, 2, 3):
        x2c[i], x2c[4 + i] = -x2[i], -x2[4 + i]
    _dqmul(x2c, x1, xr)
    C8J2 = J2.copy()
    for i in (1, 2, 3, 5, 6, 7):
        for c in range(n):
            C8J2[i, c] = -C8J2[i, c]
    _dq_left(x2c, J1, Jr)
    _dq_right(x1, C8J2, Jr, _TRUE)
    # x_r^(1/2): g = log(r)/2 (pure), e = exp(g); dual part g_D e with g_D = p_r / 4
    r0, r1, r2, r3 = xr[0], xr[1], xr[2], xr[3]
    sn = np.sqrt(r1 * r1 + r2 * r2 + r3 * r3)
    half = np.arctan2(sn, r0)
    factor = half / sn if sn > 1e-12 else 1.0 / max(r0, 1e-300)
    g1, g2, g3 = 0.5 * r1 * factor, 0.5 * r2 * factor, 0.5 * r3 * factor
    th = np.sqrt(g1 * g1 + g2 * g2 + g3 * g3)
    sc = np.sin(th) / th if th != 0.0 else 1.0
    e = np.array([np.cos(th), g1 * sc, g2 * sc, g3 * sc])
    pr = _qmul(xr[4], xr[5], xr[6], xr[7], r0, -r1, -r2, -r3)  # D P* = p_r / 2
    gd = (0.0, 0.5 * pr[1], 0.5 * pr[2], 0.5 * pr[3])  # the dual part of log(x_r)/2: p_r / 4
    xh = np.empty(8)
    for i in range(4):
        xh[i] = e[i]
    dh = _qmul(gd[0], gd[1], gd[2], gd[3], e[0], e[1], e[2], e[3])
    for i in range(4):
        xh[4 + i] = dh[i]
    # J_rot_half = Qexp(g) (0.5 Qlog(r)) J_r[:4]
    Ql = np.zeros((4, 4))
    if sn < 1e-6:
        a = 1.0 / (r0 if abs(r0) > 0 else 1.0)
        b = -2.0 / 3.0
    else:
        a = half / sn
        b = (r0 * sn - half) / sn**3
    v = (r1, r2, r3)
    for i in range(3):
        Ql[1 + i, 0] = -v[i]
        for j in range(3):
            Ql[1 + i, 1 + j] = (a if i == j else 0.0) + b * v[i] * v[j]
    Qe = np.zeros((4, 4))
    wv = (g1, g2, g3)
    if th < 1e-6:
        sinc, dsinc = 1.0 - th * th / 6.0, -1.0 / 3.0
    else:
        sinc, dsinc = np.sin(th) / th, (th * np.cos(th) - np.sin(th)) / th**3
    for i in range(3):
        Qe[0, 1 + i] = -sinc * wv[i]
        for j in range(3):
            Qe[1 + i, 1 + j] = (sinc if i == j else 0.0) + dsinc * wv[i] * wv[j]
    QQ = np.empty((4, 4))  # 0.5 Qe Ql
    for i in range(4):
        for j in range(4):
            acc = 0.0
            for k in range(4):
                acc += Qe[i, k] * Ql[k, j]
            QQ[i, j] = 0.5 * acc
    Jh = np.empty((8, n))
    for i in range(4):
        for c in range(n):
            acc = 0.0
            for k in range(4):
                acc += QQ[i, k] * Jr[k, c]
            Jh[i, c] = acc
    # J_p_half = 0.5 J_t(x_r) = H-4(r*) J_D + H+4(D) C4 J_P
    rc = np.array([r0, -r1, -r2, -r3])
    Jp = np.empty((4, n))
    _right(rc, Jr[4:], Jp, _I0, _FALSE)
    C4JP = Jr[:4].copy()
    for i in (1, 2, 3):
        for c in range(n):
            C4JP[i, c] = -C4JP[i, c]
    _left(xr[4:], C4JP, Jp, _I0, _TRUE)
    # J_dual = 0.5 (H-4(r_h) J_p_half + H+4(p_h) J_rot_half), p_h = p_r / 2
    ph = np.array([0.0, pr[1], pr[2], pr[3]])  # p_h = p_r / 2 = D P* (pr)
    tmp = np.empty((4, n))
    _right(e, Jp, tmp, _I0, _FALSE)
    _left(ph, Jh[:4], tmp, _I0, _TRUE)
    for i in range(4):
        for c in range(n):
            Jh[4 + i, c] = 0.5 * tmp[i, c]
    _dqmul(x2, xh, xa)
    _dq_right(xh, J2, Ja, _FALSE)
    tmp8 = np.empty((8, n))
    _dq_left(x2, Jh, tmp8)
    for i in range(8):
        for c in range(n):
            Ja[i, c] += tmp8[i, c]
