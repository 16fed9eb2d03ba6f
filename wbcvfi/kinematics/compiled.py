"""Compiled (numba) DQ kinematics of sites: points and directions with their Jacobians and rates, one pass.

The same DQ algebra as :mod:`wbcvfi.kinematics.model`, written as scalar loops and compiled once per
process (cached on disk), for the hot path of a control step. Pinocchio supplies only the model (joint
placements, motion subspaces, parents, inertias); no Pinocchio kinematics runs in the compiled path.

**Joint poses.** x_i = x_parent(i) P_i M_i(q) with P_i the joint placement and M_i(q) the joint's local
motion as a unit DQ, M = r + eps 1/2 p r (rotation quaternion r, translation p [m]) (App. A):

- revolute (RX/RY/RZ, unaligned; any constant unit axis u): M = exp(q xi / 2) = c + s u,
  (c, s) = (cos q/2, sin q/2); revolute unbounded (RUB*, q = (cos th, sin th), th = atan2(sin, cos));
- prismatic (PX/PY/PZ, unaligned; axis w): M = 1 + eps (q/2) w;
- helical (HX/HY/HZ, unaligned; pitch h [m/rad]): M = (c + s u)(1 + eps (q/2) h u);
  for these 1-DOF joints the factor P_i M_i = c A0 + s A1 + q (c A2 + s A3) is linear in a constant
  basis (revolute: c, s; prismatic: c = 1, s = 0), so one joint costs one DQ product;
- free-flyer: q = (p, quaternion x y z w) (Pinocchio's order), r = (w, x, y, z)/||.||;
- planar: q = (x, y, cos th, sin th): p = (x, y, 0), r = cos th/2 + sin th/2 k;
- spherical: q = quaternion (x y z w), p = 0; translation: q = p (3), r = 1.

The quaternions of q are normalised here. Joints whose motion subspace depends on q (SphericalZYX,
Universal, Ellipsoid), composite and mimic joints raise :class:`~wbcvfi.errors.WbcvfiError` — use
:class:`~wbcvfi.kinematics.Kinematics` for them.

**Axes, twists, rates.** For DOF k of joint i with constant local motion-subspace column S_k (Pinocchio's
[v; omega] stored as the pure DQ [omega; v]), the world axis is xi_k = Ad(x_i) S_k = x_i S_k x_i* (A.11).
The world (spatial) twists of the joint frames are T_i = T_parent + Delta_i, Delta_i = sum_k xi_k v_k, and
with v_dot = 0 their rates are T0_dot_i = T0_dot_parent + T_parent x Delta_i, because the axes move with
their frame, xi_k_dot = T_i x xi_k, and Delta_i x Delta_i = 0 (x is the cross product of twists,
[w1; u1] x [w2; u2] = [w1 x w2; w1 x u2 + u1 x w2], i.e. (a b - b a)/2 of pure DQs). For a free-flyer
(or planar, spherical) joint v is Pinocchio's local-frame velocity, so "q_dd = 0" means v_dot = 0 and
the q(t) of the rates is q(t) = integrate(q, v t).

**Sites.** For a site s on joint j with local pose P_s, x_s = x_j P_s, and

      point p = vec3(2 D(x_s) P(x_s)*):  dp/dv_k = omega_k x p + v_k,    p_dot = omega x p + v,
                                          p_ddot|v_dot=0 = omega_dot x p + omega x p_dot + v_dot,
      direction l = P(x_s) a P(x_s)*:    dl/dv_k = omega_k x l,          l_dot = omega x l,
                                          l_ddot|v_dot=0 = omega_dot x l + omega x l_dot,

with (omega, v) = T_j and (omega_dot, v_dot) = T0_dot_j, over the columns k of every DOF of every joint
that supports joint j (``support``).

Every primitive leaves as a *jet* (3, 3 + nv): column 0 the value, 1 its rate (J v), 2 its second
derivative at v_dot = 0 (J_dot v), 3: the Jacobian J (3, nv). Units: m, m/s, m/s^2 for points; 1, 1/s,
1/s^2 for directions. :func:`com_sites` gives one point site per body at its centre of mass, so the
centre-of-mass jet is the mass-weighted mean of their jets (:func:`com_jet`; in compiled code
:func:`weighted_jet`). Tests hold the jets against Pinocchio's frame placements, Jacobians and classical
accelerations, its centre of mass and CoM Jacobian, and against central finite differences along
q(t) = integrate(q, v t).
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np
import pinocchio as pin

from wbcvfi.address_table import JIT_NO_REFCOUNT
from wbcvfi.dq import algebra as dqa
from wbcvfi.errors import ShapeError, WbcvfiError
from wbcvfi.kinematics.model import Site

__all__ = ["CompiledSites", "POINT", "DIRECTION", "com_jet", "com_sites", "pose_matrix", "weighted_jet"]

POINT, DIRECTION = 0, 1
# joint types of the ``jtype`` table: 1-DOF screws (local factor linear in a constant basis), then multi-DOF
REVOLUTE, PRISMATIC, HELICAL, REVOLUTE_UNBOUNDED, FREE_FLYER, PLANAR, SPHERICAL, TRANSLATION = range(8)
_JIT = {"cache": True, "nogil": True, "fastmath": False}
# kernels that allocate nothing (their scratch from the caller): without numba's reference counting
# (wbcvfi.address_table.JIT_NO_REFCOUNT; the same expressions, the same results)
_JIT_NO_RC = {**JIT_NO_REFCOUNT, "fastmath": False}


# ------------------------------------------------------------------------------------------ DQ scalars
@numba.njit(**_JIT)
def _qmul(a0, a1, a2, a3, b0, b1, b2, b3):  # noqa: ANN001, ANN202 - Hamilton product of quaternions
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3, a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1, a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


@numba.njit(**_JIT_NO_RC)
def _dqmul(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out = a b for DQs (8,): P = Pa Pb, D = Pa Db + Da Pb."""
    p = _qmul(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3])
    d1 = _qmul(a[0], a[1], a[2], a[3], b[4], b[5], b[6], b[7])
    d2 = _qmul(a[4], a[5], a[6], a[7], b[0], b[1], b[2], b[3])
    for c in range(4):
        out[c] = p[c]
        out[4 + c] = d1[c] + d2[c]


@numba.njit(**_JIT_NO_RC)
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


@numba.njit(**_JIT)
def _cross(a0, a1, a2, b0, b1, b2):  # noqa: ANN001, ANN202 - 3-D cross product
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@numba.njit(**_JIT_NO_RC)
def pose_entries(x):  # noqa: ANN001, ANN201
    """:func:`pose_matrix`'s R (row by row) and p as 12 scalars (no arrays: for kernels without scratch)."""
    w, a, b, c = x[0], x[1], x[2], x[3]
    t = _qmul(x[4], x[5], x[6], x[7], w, -a, -b, -c)
    return (1.0 - 2.0 * (b * b + c * c), 2.0 * (a * b - w * c), 2.0 * (a * c + w * b),
            2.0 * (a * b + w * c), 1.0 - 2.0 * (a * a + c * c), 2.0 * (b * c - w * a),
            2.0 * (a * c - w * b), 2.0 * (b * c + w * a), 1.0 - 2.0 * (a * a + b * b),
            2.0 * t[1], 2.0 * t[2], 2.0 * t[3])


@numba.njit(**_JIT_NO_RC)
def pose_matrix(x: np.ndarray, R: np.ndarray, p: np.ndarray) -> None:
    """Rotation matrix R (3, 3) and translation p (3,) [m] of a unit DQ x = r + eps 1/2 p r (8,): R the matrix
    of Ad(r) u = r u r* (A.11), r = w + x i + y j + z k, and p = vec3(2 D(x) P(x)*) (:func:`pose_entries`)."""
    e = pose_entries(x)
    R[0, 0], R[0, 1], R[0, 2] = e[0], e[1], e[2]
    R[1, 0], R[1, 1], R[1, 2] = e[3], e[4], e[5]
    R[2, 0], R[2, 1], R[2, 2] = e[6], e[7], e[8]
    p[0], p[1], p[2] = e[9], e[10], e[11]


# ------------------------------------------------------------------------------------------ kernels
@numba.njit(**_JIT_NO_RC)
def _pose(r0, r1, r2, r3, p0, p1, p2, out):  # noqa: ANN001, ANN202 - out = r + eps 1/2 p r (unit r)
    d = _qmul(0.0, 0.5 * p0, 0.5 * p1, 0.5 * p2, r0, r1, r2, r3)
    out[0], out[1], out[2], out[3] = r0, r1, r2, r3
    out[4], out[5], out[6], out[7] = d[0], d[1], d[2], d[3]


@numba.njit(**_JIT_NO_RC)
def _multi_dof_factor(jt, q, i, out):  # noqa: ANN001, ANN202
    """Local motion M(q) (8,) of a free-flyer, planar, spherical or translation joint with q at index i."""
    if jt == TRANSLATION:
        _pose(1.0, 0.0, 0.0, 0.0, q[i], q[i + 1], q[i + 2], out)
    elif jt == PLANAR:
        h = 0.5 * np.arctan2(q[i + 3], q[i + 2])
        _pose(np.cos(h), 0.0, 0.0, np.sin(h), q[i], q[i + 1], 0.0, out)
    else:  # free-flyer (p, x y z w) or spherical (x y z w)
        j = i + 3 if jt == FREE_FLYER else i
        n = 1.0 / np.sqrt(q[j] ** 2 + q[j + 1] ** 2 + q[j + 2] ** 2 + q[j + 3] ** 2)
        r0, r1, r2, r3 = q[j + 3] * n, q[j] * n, q[j + 1] * n, q[j + 2] * n
        if jt == FREE_FLYER:
            _pose(r0, r1, r2, r3, q[i], q[i + 1], q[i + 2], out)
        else:
            _pose(r0, r1, r2, r3, 0.0, 0.0, 0.0, out)


@numba.njit(**_JIT)
def forward_pass(q, v, parent, jtype, qidx, vidx, jnv, basis, S_local, X, axes, T, Tdot):  # noqa: ANN001, ANN201
    """Joint poses X (nj, 8), world axes (nv, 6), twists T (nj, 6) and rates T0_dot (nj, 6) (v_dot = 0).

    ``basis`` (nj, 4, 8): for 1-DOF joints the factor P_i M_i(q) = c b0 + s b1 + q (c b2 + s b3); for the
    others b0 = P_i. ``S_local`` (nv, 8): the local motion-subspace columns as pure DQs [omega; v].
    (:func:`forward_pass_into` with its scratch allocated here.)
    """
    forward_pass_into(q, v, parent, jtype, qidx, vidx, jnv, basis, S_local, X, axes, T, Tdot, np.empty((5, 8)))


@numba.njit(**_JIT_NO_RC)
def forward_pass_into(q, v, parent, jtype, qidx, vidx, jnv, basis, S_local, X, axes, T, Tdot,
                      W):  # noqa: ANN001, ANN201, PLR0913
    """:func:`forward_pass` with the caller's scratch W (5, 8) (any values: rows 0-2 the adjoint's scratch, 3 the
    factor P_i M_i, 4 M_i of a multi-DOF joint, each written before it is read); allocates nothing."""
    nj = parent.shape[0]
    X[0, :] = 0.0
    X[0, 0] = 1.0
    T[0, :] = 0.0
    Tdot[0, :] = 0.0
    F, M, tmp = W[3], W[4], W[:3]
    for i in range(1, nj):
        jt = jtype[i]
        if jt == PRISMATIC:
            th = q[qidx[i]]
            for m in range(8):
                F[m] = basis[i, 0, m] + th * basis[i, 2, m]
        elif jt <= REVOLUTE_UNBOUNDED:
            iq = qidx[i]
            th = np.arctan2(q[iq + 1], q[iq]) if jt == REVOLUTE_UNBOUNDED else q[iq]
            c, s = np.cos(0.5 * th), np.sin(0.5 * th)
            if jt == HELICAL:
                for m in range(8):
                    F[m] = c * basis[i, 0, m] + s * basis[i, 1, m] + th * (c * basis[i, 2, m] + s * basis[i, 3, m])
            else:
                for m in range(8):
                    F[m] = c * basis[i, 0, m] + s * basis[i, 1, m]
        else:
            _multi_dof_factor(jt, q, qidx[i], M)
            _dqmul(basis[i, 0], M, F)
        p = parent[i]
        _dqmul(X[p], F, X[i])
        k = vidx[i]  # Delta_i = sum_k xi_k v_k
        a = axes[k]
        _adjoint(X[i], S_local[k], tmp, a)
        vk = v[k]
        d0, d1, d2, d3, d4, d5 = a[0] * vk, a[1] * vk, a[2] * vk, a[3] * vk, a[4] * vk, a[5] * vk
        for k in range(vidx[i] + 1, vidx[i] + jnv[i]):
            a = axes[k]
            _adjoint(X[i], S_local[k], tmp, a)
            vk = v[k]
            d0, d1, d2 = d0 + a[0] * vk, d1 + a[1] * vk, d2 + a[2] * vk
            d3, d4, d5 = d3 + a[3] * vk, d4 + a[4] * vk, d5 + a[5] * vk
        w0, w1, w2 = T[p, 0], T[p, 1], T[p, 2]
        c0, c1, c2 = _cross(w0, w1, w2, d0, d1, d2)
        e0, e1, e2 = _cross(w0, w1, w2, d3, d4, d5)
        f0, f1, f2 = _cross(T[p, 3], T[p, 4], T[p, 5], d0, d1, d2)
        T[i, 0], T[i, 1], T[i, 2] = T[p, 0] + d0, T[p, 1] + d1, T[p, 2] + d2
        T[i, 3], T[i, 4], T[i, 5] = T[p, 3] + d3, T[p, 4] + d4, T[p, 5] + d5
        Tdot[i, 0] = Tdot[p, 0] + c0
        Tdot[i, 1] = Tdot[p, 1] + c1
        Tdot[i, 2] = Tdot[p, 2] + c2
        Tdot[i, 3] = Tdot[p, 3] + e0 + f0
        Tdot[i, 4] = Tdot[p, 4] + e1 + f1
        Tdot[i, 5] = Tdot[p, 5] + e2 + f2


@numba.njit(**JIT_NO_REFCOUNT)
def site_jets(X, axes, T, Tdot, support, site_joint, site_placement, site_kind, site_axis, out):  # noqa: ANN001, ANN201
    """Jets (S, 3, 3 + n) of the site primitives (points or directions) after :func:`forward_pass` (allocates
    nothing: compiled without reference counting, callable from the kernels that are)."""
    n = axes.shape[0]
    for s in range(site_joint.shape[0]):
        j = site_joint[s]
        xa, xb = X[j], site_placement[s]  # x = xa xb (:func:`_dqmul` on scalars): P = Pa Pb, D = Pa Db + Da Pb
        p = _qmul(xa[0], xa[1], xa[2], xa[3], xb[0], xb[1], xb[2], xb[3])
        d1 = _qmul(xa[0], xa[1], xa[2], xa[3], xb[4], xb[5], xb[6], xb[7])
        d2 = _qmul(xa[4], xa[5], xa[6], xa[7], xb[0], xb[1], xb[2], xb[3])
        x0, x1, x2, x3 = p[0], p[1], p[2], p[3]
        x4, x5, x6, x7 = d1[0] + d2[0], d1[1] + d2[1], d1[2] + d2[2], d1[3] + d2[3]
        J = out[s]
        J[:, :] = 0.0
        if site_kind[s] == POINT:  # p = 2 D P*  (vector part)
            t = _qmul(x4, x5, x6, x7, x0, -x1, -x2, -x3)
            v0, v1, v2 = 2.0 * t[1], 2.0 * t[2], 2.0 * t[3]
        else:  # l = P a P*
            a0, a1, a2 = site_axis[s, 0], site_axis[s, 1], site_axis[s, 2]
            t = _qmul(x0, x1, x2, x3, 0.0, a0, a1, a2)
            r = _qmul(t[0], t[1], t[2], t[3], x0, -x1, -x2, -x3)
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
_SCREWS = {"RX": REVOLUTE, "RY": REVOLUTE, "RZ": REVOLUTE, "RevoluteUnaligned": REVOLUTE,
           "PX": PRISMATIC, "PY": PRISMATIC, "PZ": PRISMATIC, "PrismaticUnaligned": PRISMATIC,
           "HX": HELICAL, "HY": HELICAL, "HZ": HELICAL, "HelicalUnaligned": HELICAL,
           "RUBX": REVOLUTE_UNBOUNDED, "RUBY": REVOLUTE_UNBOUNDED, "RUBZ": REVOLUTE_UNBOUNDED,
           "RevoluteUnboundedUnaligned": REVOLUTE_UNBOUNDED}
_MULTI = {"FreeFlyer": FREE_FLYER, "Planar": PLANAR, "Spherical": SPHERICAL, "Translation": TRANSLATION}
# (nq, nv) of each type, checked against the model
_SHAPE = {REVOLUTE: (1, 1), PRISMATIC: (1, 1), HELICAL: (1, 1), REVOLUTE_UNBOUNDED: (2, 1), FREE_FLYER: (7, 6),
          PLANAR: (4, 3), SPHERICAL: (4, 3), TRANSLATION: (3, 3)}


def _joint_type(model: pin.Model, i: int) -> int:
    short = model.joints[i].shortname()
    jt = {**_SCREWS, **_MULTI}.get(short.removeprefix("JointModel"))
    jm = model.joints[i]
    if jt is None or _SHAPE[jt] != (jm.nq, jm.nv):
        valid = ", ".join(sorted(f"JointModel{k}" for k in {**_SCREWS, **_MULTI}))
        raise WbcvfiError(f"compiled kinematics: joint {model.names[i]!r} is {short}, which is not supported "
                          f"(a configuration-dependent motion subspace, composite or mimic joint); valid "
                          f"choices: {valid} (use wbcvfi.kinematics.Kinematics for the others)")
    return jt


def _motion_subspaces(model: pin.Model) -> list[np.ndarray]:
    """Local motion subspaces S_i (6, nv_i) [v; omega] of every joint, checked constant in q."""
    data = model.createData()
    out: list[np.ndarray] = []
    for trial in range(2):
        q = pin.neutral(model) if trial == 0 else pin.randomConfiguration(model, -np.ones(model.nq),
                                                                        np.ones(model.nq))
        pin.forwardKinematics(model, data, q)
        Ss = [np.zeros((6, 0))] + [np.array(data.joints[i].S).reshape(6, -1) for i in range(1, model.njoints)]
        if trial == 0:
            out = Ss
        for i in range(1, model.njoints):
            if not np.allclose(Ss[i], out[i], atol=1e-12):
                raise WbcvfiError(f"compiled kinematics: joint {model.names[i]!r} ({model.joints[i].shortname()}) "
                                  "has a configuration-dependent motion subspace (use wbcvfi.kinematics.Kinematics)")
    return out


def _screw_basis(name: str, S: np.ndarray, P: np.ndarray, jt: int) -> np.ndarray:
    """Basis (4, 8) of P M(q) = c b0 + s b1 + q (c b2 + s b3) for a 1-DOF screw S = [w; u] (6,)."""
    lin, ang = S[:3], S[3:]
    if jt == PRISMATIC:
        ok, u, h = np.linalg.norm(ang) < 1e-14 and np.linalg.norm(lin) > 1e-12, np.zeros(3), 0.0
    else:
        h = float(lin @ ang)
        ok = abs(np.linalg.norm(ang) - 1.0) < 1e-12 and np.allclose(lin, h * ang, atol=1e-12)
        ok = ok and (jt == HELICAL or abs(h) < 1e-14)
        u = ang
    if not ok:
        raise WbcvfiError(f"compiled kinematics: joint {name!r} has the motion subspace {S.tolist()}, which is "
                          "not a rotation about, translation along or screw on a constant axis")
    w = lin if jt == PRISMATIC else h * u
    b = np.zeros((4, 8))
    b[0] = P
    b[1] = dqa.mul(P, np.r_[0.0, u, 0.0, 0.0, 0.0, 0.0])
    b[2] = dqa.mul(P, np.r_[0.0, 0.0, 0.0, 0.0, 0.0, 0.5 * w])  # eps w/2
    b[3] = dqa.mul(P, np.r_[0.0, 0.0, 0.0, 0.0, -0.5 * h, 0.0, 0.0, 0.0])  # eps (-h/2): (w/2) u = -h/2
    return b


class CompiledSites:
    """Jets of a fixed list of site primitives of ``model``, one compiled pass per call.

    ``sites`` are :class:`~wbcvfi.kinematics.Site` objects (e.g. from ``Kinematics.site(frame, offset)``)
    and ``kinds`` are ``"point"`` or ``"direction"`` with ``axes`` the unit direction (3,) in the site
    frame for directions (ignored for points). :meth:`__call__` returns the jets (S, 3, 3 + nv); the
    array is reused by the next call. ``kin_tables`` holds the joint tables in the order of
    :func:`forward_pass`'s arguments after (q, v); ``support[j, k]`` is True if DOF k moves joint j.
    """

    def __init__(self, model: pin.Model, sites: Sequence[Site], kinds: Sequence[str],
                 axes: Sequence[Sequence[float] | None] | None = None) -> None:
        self.model = model
        self.nv = model.nv
        nj = model.njoints
        if len(sites) != len(kinds):
            raise ShapeError(f"{len(sites)} sites but {len(kinds)} kinds")
        self.parent = np.array([max(int(p), 0) for p in model.parents], dtype=np.int64)
        self.jtype = np.zeros(nj, dtype=np.int64)
        self.qidx, self.vidx = np.zeros(nj, dtype=np.int64), np.zeros(nj, dtype=np.int64)
        self.jnv = np.zeros(nj, dtype=np.int64)
        self.basis = np.zeros((nj, 4, 8))
        self.S_local = np.zeros((self.nv, 8))
        jtypes = [_joint_type(model, i) for i in range(1, nj)]
        subspaces = _motion_subspaces(model)
        for i in range(1, nj):
            jm, jt, S = model.joints[i], jtypes[i - 1], subspaces[i]
            self.jtype[i], self.qidx[i], self.vidx[i], self.jnv[i] = jt, jm.idx_q, jm.idx_v, jm.nv
            P = dqa.from_se3(model.jointPlacements[i])
            if jt <= REVOLUTE_UNBOUNDED:
                self.basis[i] = _screw_basis(model.names[i], S[:, 0], P, jt)
            else:
                self.basis[i, 0] = P
            for c in range(jm.nv):
                self.S_local[jm.idx_v + c, 1:4] = S[3:, c]
                self.S_local[jm.idx_v + c, 5:8] = S[:3, c]
        self.kin_tables = (self.parent, self.jtype, self.qidx, self.vidx, self.jnv, self.basis, self.S_local)
        self.support = np.zeros((nj, self.nv), dtype=np.bool_)
        for i in range(1, nj):
            for j in model.supports[i]:
                if j > 0:
                    self.support[i, model.joints[j].idx_v : model.joints[j].idx_v + model.joints[j].nv] = True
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
        #: the state (q.tobytes(), v.tobytes() or None: zero v) that X, axes, T, Tdot hold, set by the caller that
        #: ran the pass and knows it (PointKinematics, RowProgram.jets); None: unknown (every pass here resets it)
        self.key: tuple | None = None

    def forward(self, q: np.ndarray, v: np.ndarray | None = None) -> None:
        """Joint poses, world axes and twists at (q, v) (v = None: zero velocity)."""
        self.key = None
        forward_pass(q, self._zero_v if v is None else v, *self.kin_tables, self.X, self.axes, self.T, self.Tdot)

    def __call__(self, q: np.ndarray, v: np.ndarray | None = None) -> np.ndarray:
        """Jets (S, 3, 3 + nv) at (q, v): value, rate, second derivative at v_dot = 0, Jacobian."""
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


# ------------------------------------------------------------------------------------------ centre of mass
def com_sites(model: pin.Model) -> tuple[list[Site], np.ndarray]:
    """One point site per body with mass at its centre of mass, and the masses (k,) [kg].

    Body i's site sits on joint i at the lever c_i of ``model.inertias[i]``; as in ``pinocchio.centerOfMass``,
    the universe's inertia (joint 0, a fixed base link) is left out. With the point jets j_i (3, 3 + nv) of
    these sites (kind ``"point"``), the centre of mass c = sum m_i p_i / sum m_i has the jet :func:`com_jet`
    (value [m], rate, second derivative at v_dot = 0, Jacobian).
    """
    sites, masses = [], []
    for i in range(1, model.njoints):
        inertia = model.inertias[i]
        if inertia.mass > 0.0:
            sites.append(Site(f"com:{model.names[i]}", i, dqa.from_translation(np.asarray(inertia.lever))))
            masses.append(float(inertia.mass))
    if not sites:
        raise WbcvfiError("com_sites: the model has no body with a positive mass")
    return sites, np.array(masses)


@numba.njit(**_JIT)
def weighted_jet(jets, first, weights, out):  # noqa: ANN001, ANN201
    """out (3, W) = sum_i weights[i] jets[first + i]: with weights m_i / M over :func:`com_sites`'s point
    jets, the centre-of-mass jet (the jet is linear in the body points, so every column is that mean)."""
    out[:, :] = 0.0
    for i in range(weights.shape[0]):
        w = weights[i]
        J = jets[first + i]
        for r in range(3):
            for c in range(out.shape[1]):
                out[r, c] += w * J[r, c]


def com_jet(jets: np.ndarray, masses: np.ndarray, out: np.ndarray | None = None, first: int = 0) -> np.ndarray:
    """Centre-of-mass jet (3, 3 + nv) = sum_i m_i jets[first + i] / sum_i m_i [m, m/s, m/s^2, m] from the
    point jets (S, 3, 3 + nv) whose block ``first : first + len(masses)`` holds :func:`com_sites`'s sites."""
    w = np.asarray(masses, dtype=float)
    if jets.ndim != 3 or jets.shape[1] != 3 or not 0 <= first <= jets.shape[0] - w.shape[0]:
        raise ShapeError(f"com_jet: {w.shape[0]} masses from site {first} for jets of shape {jets.shape}")
    if out is None:
        out = np.empty((3, jets.shape[2]))
    weighted_jet(jets, first, w / w.sum(), out)
    return out
