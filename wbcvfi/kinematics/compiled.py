"""Compiled (numba) DQ kinematics of sites: points and directions with their Jacobians and rates, one pass.

The same DQ algebra as :mod:`wbcvfi.kinematics.model`, written as scalar loops and compiled once per
process (cached on disk), for the hot path of a control step:

- joint poses x_i = x_parent(i) (c_i A_i + s_i B_i): the local factor x_placement exp(q_i xi_i / 2) is
  linear in (c, s) = (cos q_i/2, sin q_i/2) for a revolute joint, (1, q_i) for a prismatic one (App. A);
- world DOF axes xi_k = Ad(x_i) xi_k^loc = x_i xi_k^loc x_i* (A.11), pure DQs [omega; v];
- world twists of the joint frames T_i = T_parent + xi_i q_d_i and, with q_dd = 0, their rates
  T0_dot_i = T0_dot_parent + (T_parent x xi_i) q_d_i (the axes move with their frame: xi_dot = T x xi,
  the DQ cross product of pure DQs, (a b - b a)/2);
- for a site s on joint j with local pose P_s, x_s = x_j P_s, and

      point p = vec3(2 D(x_s) P(x_s)*):  dp/dq_d_k = omega_k x p + v_k,   p_dot = omega x p + v,
                                          p_ddot|q_dd=0 = omega_dot x p + omega x p_dot + v_dot,
      direction l = P(x_s) a P(x_s)*:    dl/dq_d_k = omega_k x l,         l_dot = omega x l,
                                          l_ddot|q_dd=0 = omega_dot x l + omega x l_dot,

  with (omega, v) = T_j and (omega_dot, v_dot) = T0_dot_j, columns k of the DOFs that move joint j only.

Every primitive leaves as a *jet* (3, 3 + n): column 0 the value, 1 its rate (J q_d), 2 its second
derivative at q_dd = 0 (J_dot q_d), 3: the Jacobian J (3, n). Units: m, m/s, m/s^2 for points; 1, 1/s,
1/s^2 for directions. Only models whose joints are all 1-DOF revolute or prismatic with constant axes
are supported (fixed-base arms, chains, trees); others raise :class:`~wbcvfi.errors.WbcvfiError` —
use :class:`~wbcvfi.kinematics.Kinematics` for them. Tests hold the jets against Pinocchio's frame
Jacobians and classical accelerations and against central finite differences.
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np
import pinocchio as pin

from wbcvfi.dq import algebra as dqa
from wbcvfi.errors import ShapeError, WbcvfiError
from wbcvfi.kinematics.model import Site

__all__ = ["CompiledSites", "POINT", "DIRECTION"]

POINT, DIRECTION = 0, 1
_JIT = {"cache": True, "nogil": True, "fastmath": False}


# ------------------------------------------------------------------------------------------ DQ scalars
@numba.njit(inline="always", **_JIT)
def _qmul(a0, a1, a2, a3, b0, b1, b2, b3):  # noqa: ANN001, ANN202 - Hamilton product of quaternions
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3, a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1, a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


@numba.njit(**_JIT)
def _dqmul(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out = a b for DQs (8,): P = Pa Pb, D = Pa Db + Da Pb."""
    p = _qmul(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3])
    d1 = _qmul(a[0], a[1], a[2], a[3], b[4], b[5], b[6], b[7])
    d2 = _qmul(a[4], a[5], a[6], a[7], b[0], b[1], b[2], b[3])
    for c in range(4):
        out[c] = p[c]
        out[4 + c] = d1[c] + d2[c]


@numba.njit(**_JIT)
def _adjoint(x: np.ndarray, h: np.ndarray, tmp: np.ndarray, out6: np.ndarray) -> None:
    """out6 = [omega; v] of Ad(x) h = x h x* for a pure DQ h (8,); tmp (3, 8) scratch."""
    _dqmul(x, h, tmp[0])
    xc = tmp[1]
    xc[0], xc[1], xc[2], xc[3] = x[0], -x[1], -x[2], -x[3]
    xc[4], xc[5], xc[6], xc[7] = x[4], -x[5], -x[6], -x[7]
    r = tmp[2]
    _dqmul(tmp[0], xc, r)
    out6[0], out6[1], out6[2] = r[1], r[2], r[3]
    out6[3], out6[4], out6[5] = r[5], r[6], r[7]


@numba.njit(inline="always", **_JIT)
def _cross(a0, a1, a2, b0, b1, b2):  # noqa: ANN001, ANN202 - 3-D cross product
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


# ------------------------------------------------------------------------------------------ kernels
@numba.njit(**_JIT)
def forward_pass(q, v, parent, A, B, prismatic, qidx, vidx, xi_local, X, axes, T, Tdot):  # noqa: ANN001, ANN201
    """Joint poses X (nj, 8), world axes (nv, 6), twists T (nj, 6) and rates T0_dot (nj, 6) (q_dd = 0)."""
    nj = parent.shape[0]
    X[0, :] = 0.0
    X[0, 0] = 1.0
    T[0, :] = 0.0
    Tdot[0, :] = 0.0
    F = np.empty(8)
    tmp = np.empty((3, 8))
    for i in range(1, nj):
        th = q[qidx[i]]
        if prismatic[i]:
            c, s = 1.0, th
        else:
            c, s = np.cos(0.5 * th), np.sin(0.5 * th)
        for m in range(8):
            F[m] = c * A[i, m] + s * B[i, m]
        _dqmul(X[parent[i]], F, X[i])
        k = vidx[i]
        _adjoint(X[i], xi_local[i], tmp, axes[k])
        p = parent[i]
        qd = v[k]
        w0, w1, w2 = T[p, 0], T[p, 1], T[p, 2]
        u0, u1, u2 = T[p, 3], T[p, 4], T[p, 5]
        a = axes[k]
        c0, c1, c2 = _cross(w0, w1, w2, a[0], a[1], a[2])
        e0, e1, e2 = _cross(w0, w1, w2, a[3], a[4], a[5])
        f0, f1, f2 = _cross(u0, u1, u2, a[0], a[1], a[2])
        for m in range(6):
            T[i, m] = T[p, m] + a[m] * qd
        Tdot[i, 0] = Tdot[p, 0] + c0 * qd
        Tdot[i, 1] = Tdot[p, 1] + c1 * qd
        Tdot[i, 2] = Tdot[p, 2] + c2 * qd
        Tdot[i, 3] = Tdot[p, 3] + (e0 + f0) * qd
        Tdot[i, 4] = Tdot[p, 4] + (e1 + f1) * qd
        Tdot[i, 5] = Tdot[p, 5] + (e2 + f2) * qd


@numba.njit(**_JIT)
def site_jets(X, axes, T, Tdot, support, site_joint, site_placement, site_kind, site_axis, out):  # noqa: ANN001, ANN201
    """Jets (S, 3, 3 + n) of the site primitives (points or directions) after :func:`forward_pass`."""
    n = axes.shape[0]
    x = np.empty(8)
    for s in range(site_joint.shape[0]):
        j = site_joint[s]
        _dqmul(X[j], site_placement[s], x)
        J = out[s]
        J[:, :] = 0.0
        if site_kind[s] == POINT:  # p = 2 D P*  (vector part)
            t = _qmul(x[4], x[5], x[6], x[7], x[0], -x[1], -x[2], -x[3])
            v0, v1, v2 = 2.0 * t[1], 2.0 * t[2], 2.0 * t[3]
        else:  # l = P a P*
            a0, a1, a2 = site_axis[s, 0], site_axis[s, 1], site_axis[s, 2]
            t = _qmul(x[0], x[1], x[2], x[3], 0.0, a0, a1, a2)
            r = _qmul(t[0], t[1], t[2], t[3], x[0], -x[1], -x[2], -x[3])
            v0, v1, v2 = r[1], r[2], r[3]
        J[0, 0], J[1, 0], J[2, 0] = v0, v1, v2
        point = site_kind[s] == POINT
        for k in range(n):
            if support[j, k]:
                a = axes[k]
                c0, c1, c2 = _cross(a[0], a[1], a[2], v0, v1, v2)
                if point:
                    c0, c1, c2 = c0 + a[3], c1 + a[4], c2 + a[5]
                J[0, 3 + k], J[1, 3 + k], J[2, 3 + k] = c0, c1, c2
        w0, w1, w2 = T[j, 0], T[j, 1], T[j, 2]
        r0, r1, r2 = _cross(w0, w1, w2, v0, v1, v2)
        if point:
            r0, r1, r2 = r0 + T[j, 3], r1 + T[j, 4], r2 + T[j, 5]
        J[0, 1], J[1, 1], J[2, 1] = r0, r1, r2
        g0, g1, g2 = _cross(Tdot[j, 0], Tdot[j, 1], Tdot[j, 2], v0, v1, v2)
        h0, h1, h2 = _cross(w0, w1, w2, r0, r1, r2)
        g0, g1, g2 = g0 + h0, g1 + h1, g2 + h2
        if point:
            g0, g1, g2 = g0 + Tdot[j, 3], g1 + Tdot[j, 4], g2 + Tdot[j, 5]
        J[0, 2], J[1, 2], J[2, 2] = g0, g1, g2


# ------------------------------------------------------------------------------------------ tables
class CompiledSites:
    """Jets of a fixed list of site primitives of ``model``, one compiled pass per call.

    ``sites`` are :class:`~wbcvfi.kinematics.Site` objects (e.g. from ``Kinematics.site(frame, offset)``)
    and ``kinds`` are ``"point"`` or ``"direction"`` with ``axes`` the unit direction (3,) in the site
    frame for directions (ignored for points). :meth:`__call__` returns the jets (S, 3, 3 + nv); the
    array is reused by the next call.
    """

    def __init__(self, model: pin.Model, sites: Sequence[Site], kinds: Sequence[str],
                 axes: Sequence[Sequence[float] | None] | None = None) -> None:
        self.model = model
        self.nv = model.nv
        nj = model.njoints
        if len(sites) != len(kinds):
            raise ShapeError(f"{len(sites)} sites but {len(kinds)} kinds")
        self.parent = np.array([max(int(p), 0) for p in model.parents], dtype=np.int64)
        self.A, self.B = np.zeros((nj, 8)), np.zeros((nj, 8))
        self.prismatic = np.zeros(nj, dtype=np.bool_)
        self.qidx, self.vidx = np.zeros(nj, dtype=np.int64), np.zeros(nj, dtype=np.int64)
        self.xi_local = np.zeros((nj, 8))
        data = model.createData()
        pin.forwardKinematics(model, data, pin.neutral(model))
        for i in range(1, nj):
            self._joint_factor(model, data, i)
        self.support = np.zeros((nj, self.nv), dtype=np.bool_)
        for i in range(1, nj):
            for j in model.supports[i]:
                if j > 0:
                    self.support[i, model.joints[j].idx_v] = True
        valid = {"point": POINT, "direction": DIRECTION}
        bad = [k for k in kinds if k not in valid]
        if bad:
            raise ShapeError(f"unknown site primitive kind {bad[0]!r}; valid choices: direction, point")
        self.sites = list(sites)
        self.site_joint = np.array([s.joint for s in sites], dtype=np.int64)
        self.site_placement = np.ascontiguousarray(np.array([s.placement for s in sites], dtype=float).reshape(-1, 8))
        self.site_kind = np.array([valid[k] for k in kinds], dtype=np.int64)
        ax = np.zeros((len(sites), 3))
        for s, kind in enumerate(kinds):
            if kind == "direction":
                a = np.asarray(axes[s] if axes is not None else None, dtype=float)
                if a.shape != (3,) or abs(np.linalg.norm(a) - 1.0) > 1e-9:
                    raise ShapeError(f"site {sites[s].name!r}: a direction needs a unit axis (3,), got {a}")
                ax[s] = a
        self.site_axis = ax
        self.X, self.T, self.Tdot = np.zeros((nj, 8)), np.zeros((nj, 6)), np.zeros((nj, 6))
        self.axes = np.zeros((self.nv, 6))
        self.jets = np.zeros((len(sites), 3, 3 + self.nv))
        self._zero_v = np.zeros(self.nv)

    def _joint_factor(self, model: pin.Model, data: pin.Data, i: int) -> None:
        jm = model.joints[i]
        if jm.nq != 1 or jm.nv != 1:
            raise WbcvfiError(f"compiled kinematics needs 1-DOF revolute or prismatic joints; joint "
                              f"{model.names[i]!r} is {jm.shortname()} (use wbcvfi.kinematics.Kinematics)")
        S = np.array(data.joints[i].S).reshape(6)
        lin, ang = S[:3], S[3:]
        u = np.zeros(8)
        if np.linalg.norm(lin) < 1e-14 and abs(np.linalg.norm(ang) - 1.0) < 1e-12:
            u[1:4] = ang  # exp(q xi / 2) = cos(q/2) + sin(q/2) u
        elif np.linalg.norm(ang) < 1e-14 and abs(np.linalg.norm(lin) - 1.0) < 1e-12:
            u[5:8] = 0.5 * lin  # exp(q xi / 2) = 1 + eps (q/2) lin
            self.prismatic[i] = True
        else:
            raise WbcvfiError(f"compiled kinematics: joint {model.names[i]!r} ({jm.shortname()}) is neither "
                              "a pure rotation nor a pure translation about a unit axis")
        P = dqa.from_se3(model.jointPlacements[i])
        self.A[i], self.B[i] = P, dqa.mul(P, u)
        self.qidx[i], self.vidx[i] = jm.idx_q, jm.idx_v
        self.xi_local[i, 1:4], self.xi_local[i, 5:8] = ang, lin

    def forward(self, q: np.ndarray, v: np.ndarray | None = None) -> None:
        """Joint poses, world axes and twists at (q, v) (v = None: zero velocity)."""
        forward_pass(q, self._zero_v if v is None else v, self.parent, self.A, self.B, self.prismatic,
                     self.qidx, self.vidx, self.xi_local, self.X, self.axes, self.T, self.Tdot)

    def __call__(self, q: np.ndarray, v: np.ndarray | None = None) -> np.ndarray:
        """Jets (S, 3, 3 + nv) at (q, v): value, rate, second derivative at q_dd = 0, Jacobian."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,):
            raise ShapeError(f"q must have shape ({self.model.nq},), got {q.shape}")
        if v is not None:
            v = np.asarray(v, dtype=float)
            if v.shape != (self.nv,):
                raise ShapeError(f"v must have shape ({self.nv},), got {v.shape}")
        self.forward(q, v)
        site_jets(self.X, self.axes, self.T, self.Tdot, self.support, self.site_joint, self.site_placement,
                  self.site_kind, self.site_axis, self.jets)
        return self.jets
