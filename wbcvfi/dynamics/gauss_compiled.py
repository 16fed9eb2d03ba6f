"""Compiled DQGP (Algorithm 5.1): M, C, g and tau by numba kernels, one state or a batch.

Same equations and the same adjoint formulation as :mod:`wbcvfi.dynamics.gauss_batched`, written as
plain loops over joints, path positions and bodies so that the zero columns of the twist Jacobians
(column k of body i is zero unless DOF k supports body i) cost nothing:

1. Joint-axis frames of :mod:`wbcvfi.kinematics.batch_factors`, in tree order. The body-frame
   Jacobian K_c = Ad(X'_c*) [gamma | Xi] of joint frame c has non-zero columns only for the gravity
   column and the DOFs on the path from the root to c; with the path of c = path of its parent + [c],

       K_c[:, j] = Ad(exp(theta_c k / 2)*) Ad(A'_c*) K_par[:, j]   (j over gamma and the parent's path),
       K_c[:, own] = e_axis,

   where Ad(A'_c*) = [[R, 0], [P, R]] is a constant of the model (27 products per column) and
   Ad(exp*) is a rotation by -theta about z of both 3-blocks (revolute) or the shear
   v -> v - theta e_z x omega (prismatic). For a root joint K_par = [gamma], gamma = [0; -g].
2. Each CoM site s on joint c: J_s = Ad(p'_s*) K_c (the body-frame twist Jacobian (5.2) on the path
   columns, and Ad(x_s*) gamma).
3. Velocity terms in the CoM frame: U_j = sum of J[:, l] q_d_l over the path positions l > j (the
   strict descendants of DOF j on the path), V = J q_d, omega = V_w; J_dot[:, j] = -U_j x J[:, j] and
   P_C = S(omega, Psi) J + Psi J_dot (5.13), (5.16) column by column:
   top = -lam (U_w x J_w) - (lam omega) x J_w, bottom = m [(omega - U_w) x J_v - U_v x J_w].
4. M += J^T Psi J (5.15), C += J^T P_C (5.16), g += J^T Psi J_gamma (5.19) over the path pairs;
   tau = M q_dd + C q_d + g (5.20).

The constant tables (:class:`CompiledDQGP`) are built once per model in Python from
:class:`~wbcvfi.kinematics.batch_factors.JointFactors` (DQ algebra on the model's joint placements,
axes and CoM placements) and :class:`~wbcvfi.dynamics.bodies.BodyInertias`. No Pinocchio routine is
called. The kernels are compiled on first use (``cache=True``: later processes load them from the
numba cache). Inputs: q (nq,) or (N, nq) (angles of unbounded joints from (cos, sin)), q_d, q_dd (n,)
or (N, n), C-contiguous writeable float64 (:func:`~wbcvfi.address_table.c_array`), so that one specialisation is compiled;
the single-state kernel also checks that they are finite (the caller then raises).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from wbcvfi.address_table import c_array
from wbcvfi.dynamics.bodies import BodyInertias
from wbcvfi.kinematics.batch_factors import JointFactors

__all__ = ["CompiledDQGP"]

# columns of the joint table
_PARENT, _PRISMATIC, _ROW, _QIDX, _UNBOUNDED = range(5)


@numba.njit(cache=True, inline="always")
def _apply_adjoint(A, y, out):
    """out = A y for A = [[R, 0], [P, R]] (6, 6) (the top-right block of an adjoint Ad(x*) is zero)."""
    y0, y1, y2, y3, y4, y5 = y[0], y[1], y[2], y[3], y[4], y[5]
    for r in range(3):
        out[r] = A[r, 0] * y0 + A[r, 1] * y1 + A[r, 2] * y2
        out[3 + r] = (A[3 + r, 0] * y0 + A[3 + r, 1] * y1 + A[3 + r, 2] * y2
                      + A[3 + r, 3] * y3 + A[3 + r, 4] * y4 + A[3 + r, 5] * y5)


@numba.njit(cache=True)
def _frames(q, joints, path_start, AdA, gamma, K, y):
    """Joint-axis-frame Jacobians K (n, depth + 1, 6): column 0 gravity, column 1 + j path position j."""
    n = joints.shape[0]
    for c in range(n):
        p = joints[c, _PARENT]
        qi = joints[c, _QIDX]
        th = math.atan2(q[qi + 1], q[qi]) if joints[c, _UNBOUNDED] else q[qi]
        d = path_start[c + 1] - path_start[c]  # path length including c: columns 0 .. d - 1 come from the parent
        prismatic = joints[c, _PRISMATIC]
        cs, sn = math.cos(th), math.sin(th)
        A = AdA[c]
        for j in range(d):
            if p < 0:
                _apply_adjoint(A, gamma, y)
            else:
                _apply_adjoint(A, K[p, j], y)
            out = K[c, j]
            if prismatic:  # translation by -theta along z: v_x += theta omega_y, v_y -= theta omega_x
                out[0], out[1], out[2] = y[0], y[1], y[2]
                out[3] = y[3] + th * y[1]
                out[4] = y[4] - th * y[0]
                out[5] = y[5]
            else:  # rotation by -theta about z of omega and v: x' = c x + s y, y' = c y - s x
                out[0] = cs * y[0] + sn * y[1]
                out[1] = cs * y[1] - sn * y[0]
                out[2] = y[2]
                out[3] = cs * y[3] + sn * y[4]
                out[4] = cs * y[4] - sn * y[3]
                out[5] = y[5]
        for r in range(6):
            K[c, d, r] = 0.0
        K[c, d, joints[c, _ROW]] = 1.0


@numba.njit(cache=True)
def _sample(q, v, a, has_a, joints, path_start, path_cols, site_joint, AdA, Adp, psi, gamma,
            K, J, PC, y, M, C, g, tau):
    """M, C, g (and tau if ``has_a``) of one state into the zeroed M, C, g (module docstring)."""
    n = joints.shape[0]
    _frames(q, joints, path_start, AdA, gamma, K, y)
    for s in range(site_joint.shape[0]):
        c = site_joint[s]
        p0 = path_start[c]
        d = path_start[c + 1] - p0
        for j in range(d + 1):
            _apply_adjoint(Adp[s], K[c, j], J[j])
        l0, l1, l2, m = psi[s, 0], psi[s, 1], psi[s, 2], psi[s, 3]
        w0 = w1 = w2 = 0.0  # omega = V_w = J_w q_d
        for j in range(d):
            qd = v[path_cols[p0 + j]]
            w0 += J[1 + j, 0] * qd
            w1 += J[1 + j, 1] * qd
            w2 += J[1 + j, 2] * qd
        lw0, lw1, lw2 = l0 * w0, l1 * w1, l2 * w2
        u0 = u1 = u2 = u3 = u4 = u5 = 0.0  # U_j: strict descendants of path position j
        for j in range(d - 1, -1, -1):
            a0, a1, a2 = J[1 + j, 0], J[1 + j, 1], J[1 + j, 2]
            b0, b1, b2 = J[1 + j, 3], J[1 + j, 4], J[1 + j, 5]
            # top = -lam (U_w x J_w) - (lam omega) x J_w
            PC[j, 0] = -l0 * (u1 * a2 - u2 * a1) - (lw1 * a2 - lw2 * a1)
            PC[j, 1] = -l1 * (u2 * a0 - u0 * a2) - (lw2 * a0 - lw0 * a2)
            PC[j, 2] = -l2 * (u0 * a1 - u1 * a0) - (lw0 * a1 - lw1 * a0)
            # bottom = m [(omega - U_w) x J_v - U_v x J_w]
            e0, e1, e2 = w0 - u0, w1 - u1, w2 - u2
            PC[j, 3] = m * ((e1 * b2 - e2 * b1) - (u4 * a2 - u5 * a1))
            PC[j, 4] = m * ((e2 * b0 - e0 * b2) - (u5 * a0 - u3 * a2))
            PC[j, 5] = m * ((e0 * b1 - e1 * b0) - (u3 * a1 - u4 * a0))
            qd = v[path_cols[p0 + j]]
            u0 += a0 * qd
            u1 += a1 * qd
            u2 += a2 * qd
            u3 += b0 * qd
            u4 += b1 * qd
            u5 += b2 * qd
        for j1 in range(d):
            k1 = path_cols[p0 + j1]
            r1 = J[1 + j1]
            c0, c1, c2, c3, c4, c5 = r1[0], r1[1], r1[2], r1[3], r1[4], r1[5]
            m0, m1, m2, m3, m4, m5 = l0 * c0, l1 * c1, l2 * c2, m * c3, m * c4, m * c5  # Psi J[:, j1]
            r2 = J[0]
            g[k1] += m0 * r2[0] + m1 * r2[1] + m2 * r2[2] + m3 * r2[3] + m4 * r2[4] + m5 * r2[5]
            for j2 in range(j1 + 1):  # lower triangle (path position j2 <= j1: DOF index k2 <= k1)
                r2 = J[1 + j2]
                M[k1, path_cols[p0 + j2]] += (m0 * r2[0] + m1 * r2[1] + m2 * r2[2]
                                              + m3 * r2[3] + m4 * r2[4] + m5 * r2[5])
            for j2 in range(d):
                r2 = PC[j2]
                C[k1, path_cols[p0 + j2]] += (c0 * r2[0] + c1 * r2[1] + c2 * r2[2]
                                              + c3 * r2[3] + c4 * r2[4] + c5 * r2[5])
    for i in range(n):
        for k in range(i):
            M[k, i] = M[i, k]
    if has_a:
        for i in range(n):
            acc = g[i]
            for k in range(n):
                acc += M[i, k] * a[k] + C[i, k] * v[k]
            tau[i] = acc


@numba.njit(cache=True)
def _unpack(ints, floats):
    """The constant tables from their two packed arrays, and the work arrays of one sample.

    ints = [n, nb, width | joints (n, 5) | path_start (n + 1) | path_cols | site_joint (nb)],
    floats = [Ad(A'_c*) (n, 6, 6) | Ad(p'_s*) (nb, 6, 6) | diag(Psi_s) (nb, 6) | gamma (6)]
    (two arrays instead of eight: numba's dispatch costs ~0.2 us per argument).
    """
    n, nb, width = ints[0], ints[1], ints[2]
    o = 3
    joints = ints[o:o + 5 * n].reshape(n, 5)
    o += 5 * n
    path_start = ints[o:o + n + 1]
    o += n + 1
    path_cols = ints[o:o + path_start[n]]
    site_joint = ints[o + path_start[n]:o + path_start[n] + nb]
    AdA = floats[:36 * n].reshape(n, 6, 6)
    Adp = floats[36 * n:36 * (n + nb)].reshape(nb, 6, 6)
    psi = floats[36 * (n + nb):36 * (n + nb) + 6 * nb].reshape(nb, 6)
    gamma = floats[36 * (n + nb) + 6 * nb:36 * (n + nb) + 6 * nb + 6]
    K = np.empty((n, width, 6))
    J, PC, y = np.empty((width, 6)), np.empty((width, 6)), np.empty(6)
    return joints, path_start, path_cols, site_joint, AdA, Adp, psi, gamma, K, J, PC, y


@numba.njit(cache=True)
def _terms_one(q, v, a, has_a, ints, floats, X):
    """One state into X (2 n + 2, n) = [M; C; g; tau]; False (X untouched) if q, v or a is not finite."""
    for x in (q, v, a):
        for i in range(x.shape[0]):
            if not math.isfinite(x[i]):
                return False
    n = ints[0]
    X[:] = 0.0
    _sample(q, v, a, has_a, *_unpack(ints, floats), X[:n], X[n:2 * n], X[2 * n], X[2 * n + 1])
    return True


@numba.njit(cache=True)
def _terms_many(q, v, a, has_a, ints, floats, M, C, g, tau):
    """N states into M, C (N, n, n), g (N, n) and, if ``has_a``, tau (N, n) (else tau is (1, n) scratch)."""
    tables = _unpack(ints, floats)
    for i in range(q.shape[0]):
        M[i] = 0.0
        C[i] = 0.0
        g[i] = 0.0
        row = i if has_a else 0
        _sample(q[i], v[i], a[row], has_a, *tables, M[i], C[i], g[i], tau[row])


class CompiledDQGP:
    """Constant tables of a fixed-base model and the compiled evaluation of M, C, g, tau (module docstring)."""

    def __init__(self, factors: JointFactors, bodies: BodyInertias) -> None:
        if bodies.psi_diagonal is None:
            raise ValueError("CompiledDQGP needs principal-axis CoM frames (diagonal Psi)")
        F = factors
        n = F.n
        self.n = n
        joints = np.zeros((n, 5), dtype=np.int64)
        joints[:, _PARENT] = F.parent
        joints[:, _PRISMATIC] = ~F.revolute
        joints[:, _ROW] = F.axis_row
        joints[:, _QIDX] = F._qidx
        joints[:, _UNBOUNDED] = F._unbounded
        paths: list[list[int]] = []
        for c in range(n):  # parents come before their children (Pinocchio's joint order)
            p = int(F.parent[c])
            if p >= c:
                raise ValueError("CompiledDQGP: joints must be in tree order (parent before child)")
            paths.append((paths[p] if p >= 0 else []) + [c])
        nb = len(F.site_joint)
        width = 1 + max(len(p) for p in paths)
        path_start = np.cumsum([0] + [len(p) for p in paths])
        self._ints = np.concatenate([[n, nb, width], joints.ravel(), path_start, [k for p in paths for k in p],
                                     F.site_joint]).astype(np.int64)
        lam = np.diagonal(bodies.inertia, axis1=-2, axis2=-1)
        psi = np.concatenate([lam, np.repeat(bodies.mass[:, None], 3, axis=1)], axis=1)  # diag(Psi) (nb, 6)
        gamma = np.concatenate([np.zeros(3), -np.asarray(bodies.gravity, dtype=float)])  # [0; -g]
        self._floats = np.concatenate([self._block_lower(F.constant).ravel(), self._block_lower(F.site_adjoint).ravel(),
                                       psi.ravel(), gamma])
        self._out_shape = (2 * n + 2, n)

    @staticmethod
    def _block_lower(A: np.ndarray) -> np.ndarray:
        """Adjoints Ad(x*) (k, 6, 6) = [[R, 0], [P, R]]: the kernels skip the top-right block (zero to rounding)."""
        A = np.asarray(A, dtype=float)
        if A.size and np.abs(A[:, :3, 3:]).max() > 1e-12:
            raise ValueError("CompiledDQGP: expected adjoints [[R, 0], [P, R]]")
        return A

    def terms(self, q: np.ndarray, v: np.ndarray, a: np.ndarray | None) -> tuple[np.ndarray, ...] | None:
        """One state: (M (n, n), C (n, n), g (n,)) and tau (n,) if ``a`` is given, as views of one
        (2 n + 2, n) array; None if an input is not finite. q (nq,), v, a (n,) as :func:`~wbcvfi.address_table.c_array` gives
        them, of the right sizes (the kernel does not check them)."""
        n = self.n
        X = np.empty(self._out_shape)
        if not _terms_one(q, v, v if a is None else a, a is not None, self._ints, self._floats, X):
            return None
        if a is None:
            return X[:n], X[n:2 * n], X[2 * n]
        return X[:n], X[n:2 * n], X[2 * n], X[2 * n + 1]

    def batch(self, q: np.ndarray, v: np.ndarray, a: np.ndarray | None) -> tuple[np.ndarray, ...]:
        """A batch q (N, nq), v, a (N, n): (M, C, g) and tau (N, n) if ``a`` is given."""
        N, n = q.shape[0], self.n
        q, v = c_array(q), c_array(v)
        M, C, g = np.empty((N, n, n)), np.empty((N, n, n)), np.empty((N, n))
        if a is None:
            _terms_many(q, v, v, False, self._ints, self._floats, M, C, g, np.empty((1, n)))
            return M, C, g
        tau = np.empty((N, n))
        _terms_many(q, v, c_array(a), True, self._ints, self._floats, M, C, g, tau)
        return M, C, g, tau
