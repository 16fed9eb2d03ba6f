"""Compiled CDTS jets: the relative and absolute frames with their rates and accelerations in one call.

A *jet* of a DQ x(q(t)) is the array (8, 3 + n) of columns [x, ẋ, ẍ₀, J]: the value, its rate ẋ = J q̇, its
second derivative at q̈ = 0, ẍ₀ = J̇ q̇, and the n columns of the pose Jacobian J (vec8(ẋ) = J q̇). The CDTS
frames (thesis §4.5.1, Adorno 2011) are products, conjugates and one normalisation of the two sites' poses,

    x_r = x2* x1,   x_h = x_r^½ = r_h + ε ½ p_h r_h,   r_h = (1 + r_r)/||1 + r_r||,  p_h = p_r / 2,   x_a = x2 x_h,

so their jets follow from the sites' jets by the product rule, column by column (for c = a b:
c = a b, ċ = ȧ b + a ḃ, c̈₀ = ä₀ b + 2 ȧ ḃ + a b̈₀, ∂c = ∂a b + a ∂b) and, for the normalisation
r_h = s/ρ (s = 1 + r_r, ρ = ||s||), D = (I − r_h r_hᵀ)/ρ on the first-order columns and

    r̈_h = D s̈ − (2 ṙ_h (r_hᵀ ṡ) + r_h (ṙ_hᵀ ṡ)) / ρ                                      (d/dt of ṙ_h = D ṡ)

This is forward-mode differentiation of the same formulas whose Jacobians (CD.1)–(CD.4) the numpy module
:mod:`wbcvfi.engine.cdts` derives matrix by matrix; that module (``cooperative_rates``, ``half_pose_rates``) is
the test oracle (tests/test_cdts_jets.py, with central finite differences and Pinocchio's site velocities).
r_h = (1 + r_r)/||1 + r_r|| is the square root of r_r on the branch of exp(½ log r_r) (singular only at a half
turn, r_r = −1).

From x_a's jet, :func:`frame_point_jet` gives the jet (4, 3 + n) of a point of the frame (offset in the frame:
p = 2 D(x_a P) P(x_a P)*), :func:`frame_axis_jet` that of an axis direction l = r_a k r_a*, and
:func:`twist_jet` the body twist of x_r, ξ = 2 x_r* ẋ_r (5.2): J_ξ = 2 x_r* ∂x_r and J̇_ξ q̇ = 2 (ẋ_r* ẋ_r + x_r* ẍ_r0).
"""

from __future__ import annotations

import numba
import numpy as np

from wbcvfi.kinematics.cdts_compiled import flips_relative

__all__ = ["site_jets", "cdts_jets", "CompiledCooperativeJets", "frame_point_jet", "frame_axis_jet", "twist_jet"]

_JIT = {"cache": True, "nogil": True}

# numpy scalars, not Python constants, as helper arguments: a constant argument is typed Literal[int] /
# Literal[bool] and numba would compile a helper once per value (cold compile time, not run time)
_I0, _I1, _I2, _I4, _I8 = np.int64(0), np.int64(1), np.int64(2), np.int64(4), np.int64(8)
_FALSE, _TRUE = np.bool_(False), np.bool_(True)


@numba.njit(**_JIT)
def _q(A, r, c):  # noqa: ANN001, ANN202 - the quaternion in rows r..r+3 of column c
    return A[r, c], A[r + 1, c], A[r + 2, c], A[r + 3, c]


@numba.njit(**_JIT)
def _qm(a, b):  # noqa: ANN001, ANN202 - Hamilton product of two quaternion tuples
    return (a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3], a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
            a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1], a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0])


@numba.njit(**_JIT)
def _jet_qmul(A, ra, B, rb, C, rc, scale, add):  # noqa: ANN001, ANN202
    """C[rc:rc+4] (+)= scale · (A[ra:ra+4] B[rb:rb+4]) as jets (the product rule on the columns)."""
    m = A.shape[1]
    a0, b0 = _q(A, ra, _I0), _q(B, rb, _I0)
    for j in range(m):
        if j == 0:
            p = _qm(a0, b0)
        elif j == 2:
            p1, p2, p3 = _qm(_q(A, ra, _I2), b0), _qm(_q(A, ra, _I1), _q(B, rb, _I1)), _qm(a0, _q(B, rb, _I2))
            p = (p1[0] + 2.0 * p2[0] + p3[0], p1[1] + 2.0 * p2[1] + p3[1], p1[2] + 2.0 * p2[2] + p3[2],
                 p1[3] + 2.0 * p2[3] + p3[3])
        else:
            p1, p3 = _qm(_q(A, ra, j), b0), _qm(a0, _q(B, rb, j))
            p = (p1[0] + p3[0], p1[1] + p3[1], p1[2] + p3[2], p1[3] + p3[3])
        for i in range(4):
            C[rc + i, j] = scale * p[i] + (C[rc + i, j] if add else 0.0)


@numba.njit(**_JIT)
def _jet_dqmul(A, B, C):  # noqa: ANN001, ANN202 - C = A B for DQ jets (8, m): P = Pa Pb, D = Pa Db + Da Pb
    _jet_qmul(A, _I0, B, _I0, C, _I0, 1.0, _FALSE)
    _jet_qmul(A, _I0, B, _I4, C, _I4, 1.0, _FALSE)
    _jet_qmul(A, _I4, B, _I0, C, _I4, 1.0, _TRUE)


@numba.njit(**_JIT)
def _jet_conj(A, out, rows):  # noqa: ANN001, ANN202 - conjugate of the first ``rows`` (8: a DQ, 4: a quaternion)
    for i in range(rows):
        s = 1.0 if i % 4 == 0 else -1.0
        for j in range(A.shape[1]):
            out[i, j] = s * A[i, j]


@numba.njit(**_JIT)
def _cdts_jets(X1, X2, XR, XA):  # noqa: ANN001, ANN202 - see cdts_jets
    m = X1.shape[1]
    if flips_relative(X1[:4, 0], X2[:4, 0]):
        X1 = -X1  # x_r of non-negative real part (wbcvfi.kinematics.cdts.relative_sign)
    X2c = np.empty((8, m))
    _jet_conj(X2, X2c, _I8)
    _jet_dqmul(X2c, X1, XR)  # x_r = x2* x1
    # r_h = s / ρ, s = 1 + r_r
    XH = np.empty((8, m))
    s0 = (XR[0, 0] + 1.0, XR[1, 0], XR[2, 0], XR[3, 0])
    rho = np.sqrt(s0[0] ** 2 + s0[1] ** 2 + s0[2] ** 2 + s0[3] ** 2)
    rh = (s0[0] / rho, s0[1] / rho, s0[2] / rho, s0[3] / rho)
    for i in range(4):
        XH[i, 0] = rh[i]
    for j in range(1, m):
        if j == 2:
            continue
        dot = rh[0] * XR[0, j] + rh[1] * XR[1, j] + rh[2] * XR[2, j] + rh[3] * XR[3, j]
        for i in range(4):
            XH[i, j] = (XR[i, j] - rh[i] * dot) / rho  # D s_j
    sd_dot = rh[0] * XR[0, 1] + rh[1] * XR[1, 1] + rh[2] * XR[2, 1] + rh[3] * XR[3, 1]  # r_hᵀ ṡ
    rd_sd = XH[0, 1] * XR[0, 1] + XH[1, 1] * XR[1, 1] + XH[2, 1] * XR[2, 1] + XH[3, 1] * XR[3, 1]  # ṙ_hᵀ ṡ
    sdd = rh[0] * XR[0, 2] + rh[1] * XR[1, 2] + rh[2] * XR[2, 2] + rh[3] * XR[3, 2]
    for i in range(4):
        XH[i, 2] = (XR[i, 2] - rh[i] * sdd) / rho - (2.0 * XH[i, 1] * sd_dot + rh[i] * rd_sd) / rho
    # p_r = 2 D(x_r) P(x_r)*;  D(x_h) = ½ p_h r_h = ¼ p_r r_h
    Pr = np.empty((4, m))
    _times_rotation_conj(XR, _I4, XR, 2.0, Pr)
    _jet_qmul(Pr, _I0, XH, _I0, XH, _I4, 0.25, _FALSE)
    _jet_dqmul(X2, XH, XA)  # x_a = x2 x_h


@numba.njit(**_JIT)
def _pure_times(w0, w1, w2, u0, u1, u2, x, scale, out, c):  # noqa: ANN001, ANN202
    """out[:, c] = scale · ξ x for the pure DQ ξ = (ω, u) = (0, w) + ε (0, u) and the DQ x (8,)."""
    p = _qm((0.0, w0, w1, w2), (x[0], x[1], x[2], x[3]))
    d1 = _qm((0.0, w0, w1, w2), (x[4], x[5], x[6], x[7]))
    d2 = _qm((0.0, u0, u1, u2), (x[0], x[1], x[2], x[3]))
    for i in range(4):
        out[i, c] = scale * p[i]
        out[4 + i, c] = scale * (d1[i] + d2[i])


@numba.njit(**_JIT)
def _site_pose_jet(X, axes, T, Tdot, support, j, P, out):  # noqa: ANN001, ANN202
    """Jet (8, 3 + n) of the site pose x = X_j P on joint j from the compiled forward pass (world axes ξ_k and
    twists T, Ṫ₀ as [ω; v]): ∂x/∂v_k = ½ ξ_k x (k supporting j), ẋ = ½ T_j x, ẍ₀ = ½ Ṫ₀_j x + ½ T_j ẋ. The joint
    pose's sign is that of :class:`~wbcvfi.kinematics.Kinematics` (real part ≥ 0; x and −x are one pose, but the
    CDTS half pose x_r^½ depends on the sign of x_r)."""
    n = axes.shape[0]
    x = np.empty(8)
    xj = X[j]
    sg = 1.0 if xj[0] >= 0.0 else -1.0
    pq = _qm((xj[0], xj[1], xj[2], xj[3]), (P[0], P[1], P[2], P[3]))
    d1 = _qm((xj[0], xj[1], xj[2], xj[3]), (P[4], P[5], P[6], P[7]))
    d2 = _qm((xj[4], xj[5], xj[6], xj[7]), (P[0], P[1], P[2], P[3]))
    for i in range(4):
        x[i], x[4 + i] = sg * pq[i], sg * (d1[i] + d2[i])
    for i in range(8):
        out[i, 0] = x[i]
    for k in range(n):
        if support[j, k]:
            a = axes[k]
            _pure_times(a[0], a[1], a[2], a[3], a[4], a[5], x, 0.5, out, k + np.int64(3))
        else:
            for i in range(8):
                out[i, 3 + k] = 0.0
    t = T[j]
    _pure_times(t[0], t[1], t[2], t[3], t[4], t[5], x, 0.5, out, _I1)
    xd = np.empty(8)
    for i in range(8):
        xd[i] = out[i, 1]
    td = Tdot[j]
    _pure_times(td[0], td[1], td[2], td[3], td[4], td[5], x, 0.5, out, _I2)
    tmp = np.empty((8, 1))
    _pure_times(t[0], t[1], t[2], t[3], t[4], t[5], xd, 0.5, tmp, _I0)
    for i in range(8):
        out[i, 2] += tmp[i, 0]


@numba.njit(**_JIT)
def _times_constant(A, ra, b, rb, C, rc, add):  # noqa: ANN001, ANN202
    """C[rc:rc+4] (+)= A[ra:ra+4] b[rb:rb+4] for the jet A and a constant quaternion b: column by column (the
    product rule's terms in the derivatives of b vanish)."""
    bq = (b[rb], b[rb + 1], b[rb + 2], b[rb + 3])
    for j in range(A.shape[1]):
        p = _qm(_q(A, ra, j), bq)
        for i in range(4):
            C[rc + i, j] = p[i] + (C[rc + i, j] if add else 0.0)


@numba.njit(**_JIT)
def _times_rotation_conj(Y, ry, X, scale, out):  # noqa: ANN001, ANN202 - out = scale · Y[ry:ry+4] P(X)* (jets)
    Rc = np.empty((4, X.shape[1]))
    _jet_conj(X, Rc, _I4)
    _jet_qmul(Y, ry, Rc, _I0, out, _I0, scale, _FALSE)


@numba.njit(**_JIT)
def _point(XA, P, out):  # noqa: ANN001, ANN202 - see frame_point_jet: p = 2 D(x_a P) P(x_a P)*
    XP = np.empty((8, XA.shape[1]))
    _times_constant(XA, _I0, P, _I0, XP, _I0, _FALSE)  # x_a P: (P_a P_P, P_a P_D + D_a P_P)
    _times_constant(XA, _I0, P, _I4, XP, _I4, _FALSE)
    _times_constant(XA, _I4, P, _I0, XP, _I4, _TRUE)
    _times_rotation_conj(XP, _I4, XP, 2.0, out)


@numba.njit(**_JIT)
def _axis(XA, k, out):  # noqa: ANN001, ANN202 - see frame_axis_jet: l = r_a k r_a*
    T = np.empty((4, XA.shape[1]))
    _times_constant(XA, _I0, k, _I0, T, _I0, _FALSE)
    _times_rotation_conj(T, _I0, XA, 1.0, out)


@numba.njit(**_JIT)
def _twist(XR, J, acc):  # noqa: ANN001, ANN202 - see twist_jet
    m = XR.shape[1]
    xc = (XR[0, 0], -XR[1, 0], -XR[2, 0], -XR[3, 0])
    xcd = (XR[4, 0], -XR[5, 0], -XR[6, 0], -XR[7, 0])
    rows = (1, 2, 3, 5, 6, 7)
    for j in range(2, m):
        a = _qm(xc, _q(XR, _I0, j))
        b1, b2 = _qm(xc, _q(XR, _I4, j)), _qm(xcd, _q(XR, _I0, j))
        v = (a[0], a[1], a[2], a[3], b1[0] + b2[0], b1[1] + b2[1], b1[2] + b2[2], b1[3] + b2[3])
        if j == 2:  # 2 x* ẍ₀ (+ 2 ẋ* ẋ below)
            for i in range(6):
                acc[i] = 2.0 * v[rows[i]]
            continue
        for i in range(6):
            J[i, j - 3] = 2.0 * v[rows[i]]
    dc = (XR[0, 1], -XR[1, 1], -XR[2, 1], -XR[3, 1])
    dcd = (XR[4, 1], -XR[5, 1], -XR[6, 1], -XR[7, 1])
    a = _qm(dc, _q(XR, _I0, _I1))
    b1, b2 = _qm(dc, _q(XR, _I4, _I1)), _qm(dcd, _q(XR, _I0, _I1))
    v = (a[0], a[1], a[2], a[3], b1[0] + b2[0], b1[1] + b2[1], b1[2] + b2[2], b1[3] + b2[3])
    for i in range(6):
        acc[i] += 2.0 * v[rows[i]]


# ------------------------------------------------------------------------------------------ Python API
def site_jets(x: np.ndarray, J: np.ndarray, v: np.ndarray | None = None, J_dot: np.ndarray | None = None) -> np.ndarray:
    """The jet (8, 3 + n) [x, J q̇, J̇ q̇, J] of a site pose x (8,) with pose Jacobian J (8, n) (rates 0 without v)."""
    n = J.shape[1]
    X = np.empty((8, 3 + n))
    X[:, 0] = x
    X[:, 3:] = J
    if v is None:
        X[:, 1:3] = 0.0
    else:
        X[:, 1] = J @ v
        X[:, 2] = 0.0 if J_dot is None else J_dot @ v
    return X


def cdts_jets(X1: np.ndarray, X2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jets (8, 3 + n) of the relative pose x_r = x2* x1 (of non-negative real part:
    :func:`~wbcvfi.kinematics.cdts.relative_sign`) and the absolute pose x_a = x2 x_r^½ from the sites' jets
    X1, X2 (8, 3 + n) (module docstring)."""
    X1, X2 = np.ascontiguousarray(X1, dtype=float), np.ascontiguousarray(X2, dtype=float)
    XR, XA = np.empty_like(X1), np.empty_like(X1)
    _cdts_jets(X1, X2, XR, XA)
    return XR, XA


class CompiledCooperativeJets:
    """The tables of the compiled forward pass (:class:`~wbcvfi.kinematics.compiled.CompiledSites`) for the CDTS
    jets of two sites, read by the engine's CDTS step (:mod:`wbcvfi.engine.cdts_rows`: forward pass,
    :func:`_site_pose_jet` of each site and :func:`_cdts_jets` in one compiled call). ``sites``: the two
    :class:`~wbcvfi.kinematics.Site` objects (joint, placement). Raises WbcvfiError for joints the pass does not
    cover."""

    def __init__(self, model: object, sites: list) -> None:
        from wbcvfi.kinematics.compiled import CompiledSites

        self.tables = CompiledSites(model, sites, ["point", "point"])  # (kinds unused: the forward pass only)
        self.joints = np.array([s.joint for s in sites], dtype=np.int64)
        self.placements = np.ascontiguousarray(np.array([s.placement for s in sites], dtype=float).reshape(2, 8))
        self.nj = np.int64(self.tables.X.shape[0])  # joints of the model (the forward pass's tables)


def frame_point_jet(XA: np.ndarray, offset_dq: np.ndarray) -> np.ndarray:
    """Jet (4, 3 + n) of the point p = translation(x_a P) (pure quaternion, m) of the frame with jet XA, P the
    unit DQ of the offset (a translation in the frame)."""
    out = np.empty((4, XA.shape[1]))
    _point(np.ascontiguousarray(XA), np.ascontiguousarray(offset_dq, dtype=float), out)
    return out


def frame_axis_jet(XA: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Jet (4, 3 + n) of the direction l = r_a k r_a* of the unit axis k (pure quaternion) of the frame."""
    out = np.empty((4, XA.shape[1]))
    _axis(np.ascontiguousarray(XA), np.ascontiguousarray(k, dtype=float), out)
    return out


def twist_jet(XR: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(J_ξ (6, n), J̇_ξ q̇ (6,)) of the body twist ξ = 2 x* ẋ (rows [ω; v], (5.2)) of the frame with jet XR."""
    n = XR.shape[1] - 3
    J, acc = np.empty((6, n)), np.empty(6)
    _twist(np.ascontiguousarray(XR), J, acc)
    return J, acc
