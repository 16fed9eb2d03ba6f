"""Single-sample DQGP (Algorithm 5.1): M, C, g and tau of one state in ~20 numpy calls.

Same equations as :mod:`wbcvfi.dynamics.gauss` (5.15)-(5.20); the arrangement is chosen for one
state, where every numpy call costs a few microseconds whatever its size:

1. Tree product in adjoint form, on "site frames": frame i is the CoM frame x_s = X'_i p'_s of the body
   on joint i (the joint-axis frame X'_i of :mod:`wbcvfi.kinematics.batch_factors` if it has no body),
   so x_i = x_par (p'_par* L'_i p'_i). With Ad(L'_i*) = C0 + cos(theta) C1 + sin(theta) C2 (theta instead
   of cos for prismatic joints), one product F @ Cb with F = [1, cos theta, sin theta] gives every local
   factor Ad(p'_i*) Ad(L'_i*) Ad(p'_par) (slot 0: the world, identity), and pointer doubling over the
   ancestors (ceil(log2 depth) rounds of one stacked 6x6 product) gives H_i = Ad(x_i*) for every frame.
2. World DOF axes Xi_k = Ad(X'_k) e_k = Ad(x_k) Ad(p'_k*) e_k = Pi H_k^T Pi xi_k: one product of a constant
   (w, 6 (n + 1)) table with the rows of H and one column permutation give the rows Xi_k^T of W^T, and the
   row of gamma = [0; -g] (gravity as a base acceleration) from the identity slot.
3. Site Jacobians JD = H_sites W: columns Ad(x_s*) Xi_k (the body-frame twist Jacobian (5.2) before the
   support mask) and Ad(x_s*) gamma. One broadcast product with a constant table then gives the
   masked J, Psi J (M and g columns) and four coefficient-scaled copies of J.
4. Velocity terms in the body frames: J_dot[:, k] = -U_k x J[:, k] with U_k = sum_{l strict descendant
   of k} J[:, l] q_d_l, V = J q_d and D = V - U, all from one product J @ [Strict q_d | 1 q_d | (1 - Strict) q_d].
   Then P_C = S(omega, Psi) J + Psi J_dot (5.16) has entries that are sums of exactly 4 products
   coef * (row of U, V or D) * (row of J) (cross products of 3-vectors): the products come from two
   gathers, the coefficients sit in the scaled copies of J, and the sum over the 4 terms is carried
   out by the final product C = sum_t (coef_t J)^T (L_t R_t).

The results are written as [C^T; M | g] into one array, so tau is one more matrix-vector product.

For models above ``_SMALL_MODEL`` DOFs the constant-size tricks stop paying (they are O(n^3) in work):
U becomes a suffix sum over the depth-first columns (J is masked, so the sum only runs over the
support path), and the four terms are summed explicitly before a single product J^T [Psi J | P_C].

Everything is exact algebra on the same quantities as the batched route; results agree with it and
with Pinocchio to rounding (tests). Inputs are one sample: q (nq,), q_d (n,), q_dd (n,) or None.
"""

from __future__ import annotations

import numpy as np

from wbcvfi.dynamics.bodies import BodyInertias
from wbcvfi.kinematics.batch import BatchKinematics
from wbcvfi.kinematics.batch_factors import SWAP, JointFactors, swap_transpose

__all__ = ["SingleSampleDQGP"]

_R1 = (1, 2, 0)
_R2 = (2, 0, 1)
_TERMS = 4
_SMALL_MODEL = 18  # DOFs up to which the O(n^3) shortcuts (block-diagonal GEMM, SO3, term tiles) pay off (measured)
_U, _V, _D = 0, 1, 2  # column blocks of A = J @ [Strict q_d | 1 q_d | (1 - Strict) q_d]


def _term_table() -> dict[int, list]:
    """Terms of P_C row r as (A row c, block U / V / D, J row, (coefficient kind, index), sign).

    top_i = -lam_i (U_w x J_w)_i - ((lam V_w) x J_w)_i,
    bot_i = m [D_w x J_v - U_v x J_w]_i with D = V - U,  (a x b)_i = a_i1 b_i2 - a_i2 b_i1.
    """
    T: dict[int, list] = {}
    for i in range(3):
        i1, i2 = _R1[i], _R2[i]
        T[i] = [(i1, _U, i2, ("lam", i), -1), (i2, _U, i1, ("lam", i), +1),
                (i1, _V, i2, ("lam", i1), -1), (i2, _V, i1, ("lam", i2), +1)]
        T[3 + i] = [(i1, _D, 3 + i2, ("m", 0), +1), (i2, _D, 3 + i1, ("m", 0), -1),
                    (3 + i1, _U, i2, ("m", 0), -1), (3 + i2, _U, i1, ("m", 0), +1)]
    return T


class SingleSampleDQGP:
    """Constants and the single-sample evaluation of M, C, g, tau (module docstring)."""

    def __init__(self, kin: BatchKinematics, bodies: BodyInertias) -> None:
        if bodies.psi_diagonal is None:
            raise ValueError("SingleSampleDQGP needs principal-axis CoM frames (diagonal Psi)")
        F = JointFactors(kin, bodies.sites)
        self.factors = F
        n = F.n
        nb = len(bodies.sites)
        w = n + 1  # columns: DOFs 0..n-1, gravity n
        self.n, self.nb, self.w = n, nb, w
        # 1. local factors Ad(p'_i*) Ad(L'_i*) Ad(p'_par) of the site frames, slots 0 (world) .. n
        Pc = np.repeat(np.eye(6)[None], n, axis=0)  # Ad(p'_i*), identity for joints without a body
        Pc[F.site_joint] = F.site_adjoint
        Pp = np.array([swap_transpose(Pc[p]) if p >= 0 else np.eye(6) for p in F.parent])  # Ad(p'_par)
        coef3 = Pc[:, None] @ F.coefficients @ Pp[:, None]  # (n, 3, 6, 6)
        Cb = np.zeros((2 * n + 1, n + 1, 36))
        Cb[0, 0] = np.eye(6).ravel()
        Cb[0, 1:] = coef3[:, 0].reshape(n, 36)
        Cb[1 + np.arange(n), 1 + np.arange(n)] = coef3[:, 1].reshape(n, 36)
        Cb[1 + n + np.arange(n), 1 + np.arange(n)] = coef3[:, 2].reshape(n, 36)
        self._Cb = Cb.reshape(2 * n + 1, (n + 1) * 36)
        anc = np.concatenate([[0], F.parent + 1])
        self._rounds: list[np.ndarray] = []
        while (anc[1:] != 0).any():
            self._rounds.append(anc.copy())
            anc = anc[anc]
        self._revolute = F.revolute
        self._all_revolute = bool(F.revolute.all())
        # 2. W^T rows: Xi_k^T = (eta_k^T H_k)[SWAP] with eta_k = Pi Ad(p'_k*) e_row_k, and gamma^T from the
        #    identity slot: W^T = (E @ H_flat)[:, SWAP] with a constant E
        g = np.asarray(bodies.gravity, dtype=float)
        gamma = np.concatenate([np.zeros(3), -g])  # [0; -g]
        E = np.zeros((w, n + 1, 6))
        xi = Pc[np.arange(n), :, F.axis_row]  # Ad(p'_k*) e_row (n, 6)
        E[np.arange(n), 1 + np.arange(n)] = xi[:, SWAP]
        E[n, 0] = gamma[SWAP]
        self._E = E.reshape(w, (n + 1) * 6)
        # 3. sites: the frames of their joints
        sj = F.site_joint + 1
        self._site_slice = bool(np.array_equal(sj, np.arange(1, n + 1)))
        self._site_slots = sj
        self._small = n <= _SMALL_MODEL
        jm = kin._joint_mask[F.joints]  # (n, n): [k, l] = 1 if DOF l supports the frame of DOF k
        mask = np.zeros((nb, w))
        mask[:, :n] = jm[F.site_joint]
        lam = np.diagonal(bodies.inertia, axis1=-2, axis2=-1)
        mass = bodies.mass
        psi = np.concatenate([lam, np.repeat(mass[:, None], 3, axis=1)], axis=1)  # (nb, 6)
        # 4. term tables: rows ordered (term j, body s, row r)
        L = np.zeros((_TERMS, nb, 6), dtype=np.intp)
        R = np.zeros((_TERMS, nb, 6), dtype=np.intp)
        coef = np.zeros((_TERMS, nb, 6))
        for r, terms in _term_table().items():
            for j, (c, uv, rr, (kind, ci), sign) in enumerate(terms):
                L[j, :, r] = (np.arange(nb) * 6 + c) * 3 + uv
                R[j, :, r] = np.arange(nb) * 6 + rr
                coef[j, :, r] = sign * (lam[:, ci] if kind == "lam" else mass)
        self._L, self._R = L.ravel(), R.ravel()
        variants = np.zeros((2 + _TERMS, nb, 6, w))
        variants[0] = mask[:, None, :]
        variants[1:1 + _TERMS] = coef[..., None] * mask[None, :, None, :]
        variants[1 + _TERMS] = psi[:, :, None] * mask[:, None, :]
        variants[1 + _TERMS, :, :, n] = psi
        self._variants = variants.reshape(2 + _TERMS, nb * 6, w)
        if not self._small:  # large models: only J and Psi J; the term sum is formed explicitly
            self._variants = np.ascontiguousarray(self._variants[[0, 1 + _TERMS]])
            self._coef = np.ascontiguousarray(np.repeat(coef.reshape(_TERMS, nb * 6, 1), w, axis=2))
        # A = J @ (SO * q_d) = [U | V | D]: U_k = sum_{l strict descendant of k} J_l q_d_l, V = J q_d (every
        # column), D = V - U; row n (the gravity column of J, masked to 0) is unused. SO3 @ q_d = SO * q_d.
        SO = np.zeros((w, 3 * w))
        SO[:n, :n] = jm - np.eye(n)
        SO[:n, w:w + n] = 1.0
        SO[:n, 2 * w:2 * w + n] = 1.0 - (jm - np.eye(n))
        if self._small:
            SO3 = np.zeros((w, 3 * w, n))
            SO3[np.arange(n), :, np.arange(n)] = SO[:n]
            self._SO3 = SO3.reshape(w * 3 * w, n)
        # per-call buffer template [1, cos theta (n), sin theta (n) | v (n), 0 | a (n), 1]
        self._buf = np.zeros(4 * n + 3)
        self._buf[0] = 1.0
        self._buf[4 * n + 2] = 1.0

    def terms(self, q: np.ndarray, v: np.ndarray, a: np.ndarray | None) -> tuple[np.ndarray, ...]:
        """(M (n, n), C (n, n), g (n,)) and tau (n,) if ``a`` is given; q (nq,), v, a (n,) float arrays."""
        n, nb, w = self.n, self.nb, self.w
        theta = q if self.factors._direct else self.factors.angles(q[None])[0]
        B = self._buf.copy()
        if self._all_revolute:
            np.cos(theta, out=B[1:n + 1])
        else:
            B[1:n + 1] = np.where(self._revolute, np.cos(theta), theta)
        np.sin(theta, out=B[n + 1:2 * n + 1])  # prismatic: multiplies C2 = 0
        H = np.dot(B[:2 * n + 1], self._Cb).reshape(n + 1, 6, 6)
        for anc in self._rounds:
            H = H @ H.take(anc, axis=0)
        WT = np.dot(self._E, H.reshape((n + 1) * 6, 6)).take(SWAP, axis=1)  # rows Xi_k^T, gamma^T
        Hs = H[1:] if self._site_slice else H.take(self._site_slots, axis=0)
        V = np.dot(Hs.reshape(nb * 6, 6), WT.T) * self._variants  # (2 + T, nb*6, w): J, coef_t J, Psi J
        J = V[0]
        if self._small:
            A = np.dot(J, np.dot(self._SO3, v).reshape(w, 3 * w))
        else:  # U as a suffix sum over the depth-first columns (J is masked): O(n^2) instead of O(n^3)
            Jv = J[:, :n] * v
            S = np.cumsum(Jv[:, ::-1], axis=1)[:, ::-1]  # S[:, k] = sum_{l >= k} Jv[:, l]
            A = np.zeros((nb * 6, 3, w))
            np.subtract(S, Jv, out=A[:, _U, :n])
            A[:, _V, :n] = S[:, :1]
            np.subtract(A[:, _V, :n], A[:, _U, :n], out=A[:, _D, :n])
        prod = A.reshape(nb * 18, w).take(self._L, axis=0)
        prod *= J.take(self._R, axis=0)
        # X = [C^T; (M | g)^T]: C^T = prod^T (coef J) (the sum over the 4 terms inside the product), M | g
        # rows from (Psi J)^T J; then tau = X^T [q_d, 0, q_dd, 1] (column n of C is 0: J's gravity
        # column is masked)
        X = np.empty((2 * w, w))
        if self._small:
            np.dot(prod.T, V[1:1 + _TERMS].reshape(_TERMS * nb * 6, w), out=X[:w])
            np.dot(V[1 + _TERMS].T, J, out=X[w:])
        else:
            prod *= self._coef.reshape(_TERMS * nb * 6, w)
            np.dot(prod.reshape(_TERMS, nb * 6, w).sum(axis=0).T, J, out=X[:w])
            np.dot(V[1].T, J, out=X[w:])
        M, C, g = X[w:w + n, :n], X[:n, :n].T, X[w + n, :n]
        if a is None:
            return M, C, g
        B[2 * n + 1:3 * n + 1] = v
        B[3 * n + 2:4 * n + 2] = a
        tau = np.dot(X.T[:n], B[2 * n + 1:])
        return M, C, g, tau
