"""Batched DQGP (Algorithm 5.1) for many states: M, C, g and tau with the sample axis innermost.

Same equations as :mod:`wbcvfi.dynamics.gauss` (5.15)-(5.20). For N states the work is arranged so
that every matrix product but the last has one constant operand (a single large GEMM instead of N
small ones) and every elementwise operation runs over contiguous blocks. Arrays are laid out as
(row, body, sample, column) with w = n + 1 columns (0: gravity, 1 + k: DOF k), so that each sample's
Jacobian is a BLAS matrix (unit column stride, leading dimension N w) without any transpose:

1. Body-frame Jacobian columns by recursion over the tree, in the joint-axis frames of
   :mod:`wbcvfi.kinematics.batch_factors`. Column k of K_i = Ad(X'_i*) [gamma | Xi] (the twist
   Jacobian of joint frame i, gravity column first) satisfies

       K_i = Ad(L'_i*) [K_par | 0] + e_axis e_(own column)^T,   Ad(L'_i*) = Ad(exp*) Ad(A'_i*),

   i.e. one GEMM with the constant Ad(A'_i*) over all samples and columns, then a rotation by -theta
   about z (or a shear for prismatic joints) of the x/y rows. The CoM sites' Jacobians are
   J_s = Ad(p'_s*) K_i (one GEMM each). Columns of DOFs that do not support a body stay exactly zero
   (the support mask), so they carry no cost in the algebra below.
2. Velocity terms in the body frames: J_dot[:, k] = -U_k x J[:, k], U_k = sum over strict descendants
   l of k of J[:, l] q_d_l, one product of (J q_d per column) with a constant 0/1 matrix over the
   columns. That matrix also sums every DOF into the gravity column, whose U is therefore the body
   twist V = J q_d (the gravity column's own velocity terms are never used); its angular part omega
   is repeated over the columns.
   P_C = S(omega, Psi) J + Psi J_dot (5.13), (5.16) from explicit 3-vector cross products:
   top = -lam (U_w x J_w) - (lam omega) x J_w,  bottom = m [(omega - U_w) x J_v - U_v x J_w].
3. M | g = J^T Psi J (with the gravity column) and C = J^T P_C: one small BLAS product per sample
   each, on strided views; tau = M q_dd + C q_d + g.

Inputs: q (N, nq), q_d, q_dd (N, n); evaluated in chunks of ``chunk`` samples.
"""

from __future__ import annotations

import numpy as np

from wbcvfi.dynamics.bodies import BodyInertias
from wbcvfi.errors import WbcvfiError
from wbcvfi.kinematics.batch import BatchKinematics
from wbcvfi.kinematics.batch_factors import JointFactors

__all__ = ["BatchedDQGP"]

_R1 = (1, 2, 0)
_R2 = (2, 0, 1)


class BatchedDQGP:
    """Constants and the batched evaluation of M, C, g, tau (module docstring)."""

    def __init__(self, kin: BatchKinematics, bodies: BodyInertias) -> None:
        if bodies.psi_diagonal is None:
            raise ValueError("BatchedDQGP needs principal-axis CoM frames (diagonal Psi)")
        F = JointFactors(kin, bodies.sites)
        self.factors = F
        n = F.n
        nb = len(bodies.sites)
        w = n + 1
        self.n, self.nb, self.w = n, nb, w
        self._parent = [int(p) for p in F.parent]
        self._revolute = [bool(r) for r in F.revolute]
        self._row = [int(r) for r in F.axis_row]
        self._AdA = F.constant
        gamma = np.concatenate([np.zeros(3), -np.asarray(bodies.gravity, dtype=float)])  # base acceleration
        self._Ag = F.constant @ gamma  # (n, 6): Ad(A'_i*) gamma for the joints on the world
        self._site_of: dict[int, int] = {}
        for s, c in enumerate(F.site_joint):
            if int(c) in self._site_of:
                raise WbcvfiError("BatchedDQGP: at most one body site per joint")
            self._site_of[int(c)] = s
        self._Adp = F.site_adjoint
        lam = np.diagonal(bodies.inertia, axis1=-2, axis2=-1)  # (nb, 3) principal moments
        mass = bodies.mass
        self._lam = [np.ascontiguousarray(lam[:, i, None, None]) for i in range(3)]  # (nb, 1, 1)
        self._lam3 = np.ascontiguousarray(lam.T[:, :, None, None])  # (3, nb, 1, 1)
        self._mass = mass[:, None, None]
        psi = np.concatenate([lam, np.repeat(mass[:, None], 3, axis=1)], axis=1)  # (nb, 6) = diag(Psi)
        self._psi6 = np.ascontiguousarray(psi.T[:, :, None, None])  # (6, nb, 1, 1)
        jm = kin._joint_mask[F.joints]  # (n, n): [l, k] = 1 if DOF k supports the frame of DOF l
        SU = np.zeros((w, w))  # U[:, k] = sum_l Jv[:, l] SU[l, k]: l strict descendant of k
        SU[1:, 1:] = jm - np.eye(n)
        SU[1:, 0] = 1.0  # the gravity column collects every DOF: U[:, 0] = J q_d = V (its outputs are unused)
        self._SU = SU

    def terms(self, q: np.ndarray, v: np.ndarray, a: np.ndarray | None, chunk: int) -> tuple[np.ndarray, ...]:
        """(M (N, n, n), C (N, n, n), g (N, n)) and tau (N, n) if ``a`` is given."""
        N = q.shape[0]
        if N <= chunk:
            return self._chunk(q, v, a)
        parts = [self._chunk(q[s:s + chunk], v[s:s + chunk], None if a is None else a[s:s + chunk])
                 for s in range(0, N, chunk)]
        return tuple(np.concatenate([p[k] for p in parts]) for k in range(len(parts[0])))

    def jacobians(self, q: np.ndarray) -> np.ndarray:
        """Site Jacobians (6, nb, N, w): rows [omega; v] in the CoM frames, column 0 = Ad(x_s*) gamma
        (gamma = [0; -g]), column 1 + k = the body-frame twist Jacobian column of DOF k (5.2)."""
        N = q.shape[0]
        n, nb, w = self.n, self.nb, self.w
        theta = self.factors.angles(q)  # (N, n)
        cth = np.repeat(np.cos(theta).T[:, :, None], w, axis=2)  # (n, N, w)
        sth = np.repeat(np.sin(theta).T[:, :, None], w, axis=2)
        J = np.zeros((6, nb, N, w))
        frames: list[np.ndarray] = []
        t = np.empty((2, N, w))
        for c in range(n):
            p = self._parent[c]
            if p < 0:
                Y = np.zeros((6, N, w))
                Y[:, :, 0] = self._Ag[c][:, None]
            else:
                Y = np.dot(self._AdA[c], frames[p].reshape(6, N * w)).reshape(6, N, w)
            K = np.empty((6, N, w))
            if self._revolute[c]:  # rotation by -theta about z of (omega, v): x' = c x + s y, y' = c y - s x
                Yx, Yy, Kx, Ky = Y[0::3], Y[1::3], K[0::3], K[1::3]
                cc, ss = cth[c], sth[c]
                np.multiply(Yx, cc, out=Kx)
                np.multiply(Yy, ss, out=t)
                Kx += t
                np.multiply(Yy, cc, out=Ky)
                np.multiply(Yx, ss, out=t)
                Ky -= t
                K[2::3] = Y[2::3]
            else:  # translation by -theta along z: v_x += theta omega_y, v_y -= theta omega_x
                d = np.repeat(theta[:, c, None], w, axis=1)
                K[:3] = Y[:3]
                K[5] = Y[5]
                np.multiply(Y[1], d, out=K[3])
                K[3] += Y[3]
                np.multiply(Y[0], d, out=K[4])
                np.subtract(Y[4], K[4], out=K[4])
            K[:, :, 1 + c] = 0.0
            K[self._row[c], :, 1 + c] = 1.0
            frames.append(K)
            s = self._site_of.get(c)
            if s is not None:
                np.matmul(self._Adp[s], K.reshape(6, N * w), out=J[:, s].reshape(6, N * w))
        return J

    def _chunk(self, q: np.ndarray, v: np.ndarray, a: np.ndarray | None) -> tuple[np.ndarray, ...]:
        N = q.shape[0]
        nb, w = self.nb, self.w
        J = self.jacobians(q)
        vz = np.zeros((N, w))
        vz[:, 1:] = v
        Jv = (J * vz).reshape(-1, w)
        U = np.dot(Jv, self._SU).reshape(6, nb, N, w)
        Vw = np.repeat(U[:3, :, :, :1], w, axis=3)  # omega (= U[:3, :, :, 0]) in every column
        PM = np.multiply(J, self._psi6)
        PC = np.empty((6, nb, N, w))
        LV = self._lam3 * Vw
        D = Vw - U[:3]
        t1 = np.empty((nb, N, w))
        t2 = np.empty((nb, N, w))
        for i in range(3):  # top = -lam (U_w x J_w) - (lam omega) x J_w; bottom = m [D x J_v - U_v x J_w]
            i1, i2 = _R1[i], _R2[i]
            li = self._lam[i]
            np.multiply(U[i2], li, out=t1)
            t1 += LV[i2]
            np.multiply(U[i1], li, out=t2)
            t2 += LV[i1]
            top = PC[i]
            np.multiply(J[i1], t1, out=top)
            t2 *= J[i2]
            top -= t2
            bot = PC[3 + i]
            np.multiply(J[3 + i2], D[i1], out=bot)
            np.multiply(J[3 + i1], D[i2], out=t1)
            bot -= t1
            np.multiply(J[i1], U[3 + i2], out=t1)
            bot += t1
            np.multiply(J[i2], U[3 + i1], out=t1)
            bot -= t1
            bot *= self._mass
        # per-sample (6 nb, w) matrices as strided views: row (r, s) at stride N w, unit column stride
        strides = (w * 8, N * w * 8, 8)
        view = np.lib.stride_tricks.as_strided
        JT = view(J, (N, 6 * nb, w), strides).swapaxes(-1, -2)
        Mg = np.matmul(JT, view(PM, (N, 6 * nb, w), strides))
        C = np.matmul(JT, view(PC, (N, 6 * nb, w), strides))
        M, g, C = Mg[:, 1:, 1:], Mg[:, 1:, 0], C[:, 1:, 1:]
        if a is None:
            return M, C, g
        tau = np.einsum("nij,nj->ni", M, a) + np.einsum("nij,nj->ni", C, v) + g
        return M, C, g, tau
