"""Floating-base DQGP (thesis §5.4.1-5.4.3, (5.49)-(5.59)): a humanoid with generalized coordinates
z = [theta; vec8(x_p)] (joint angles theta (n) and the unit DQ pose x_p of the root/pelvis frame),
velocities z_d = [theta_d; vec8(x_p_dot)] (n + 8), and the unit-norm constraint on x_p.

Twist Jacobians (5.50)-(5.54): with y_i = x_p^{-1} x_ci the CoM pose relative to the pelvis (from the
relative DQ kinematics), x_ci = x_p y_i and the body-frame twist of body i is

    xi_i = Ad(y_i*) (2 x_p* x_p_dot) + J^p_i theta_d,
    J_i = [J^p_i,  B_i],   B_i = 2 Ad6(y_i*) I6 H+8(x_p*)                        (6 x 8)
    J_i_dot = [J^p_i_dot,  -ad(xi^rel_i) B_i + 2 Ad6(y_i*) I6 H+8(x_p_dot*)]

(xi^rel_i = J^p_i theta_d; I6 Ad8 = Ad6 I6 because Ad maps dual-number parts to themselves).
M, C and g then follow from (5.15)-(5.19) exactly as for a fixed base (one shared assembly).

Unit norm (5.55)-(5.59): x_p* x_p = 1 gives P(x_p) vec8(x_p_dot) = 0 with
P(x) = H-8(x) C8 + H+8(x*), and at acceleration level P(x_p) vec8(x_p_dd) = -P(x_p_dot) vec8(x_p_dot),
i.e. A = [0, P(x_p)], b = -P(x_p_dot) x_p_dot. Only rows 0 and 4 of P are non-zero (the primary and
dual real parts of x* x_dot + x_dot* x); the Moore-Penrose inverse of (5.44) copes with the others.

Choice where the thesis is silent: M is singular here (rank n + 6 of n + 8): the real parts of
x_p* x_p_dd do not move any body, so B_i annihilates them. (5.44) needs M^{-1/2}, so the forward
dynamics uses the standard augmentation for singular mass matrices, M~ = M + alpha A^T A and
Q~ = Q + alpha A^T b (alpha = trace(M)/(n+8)): adding alpha A^T (A z_dd - b) = 0 to the equations
changes no solution, and M~ is positive definite because A covers exactly the null space of M.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from wbcvfi.dq import algebra as dqa
from wbcvfi.dq.quaternion import qconj, qmul
from wbcvfi.dynamics._batching import as_batch
from wbcvfi.dynamics.bodies import BodyInertias
from wbcvfi.dynamics.constrained import udwadia_kalaba
from wbcvfi.dynamics.gauss import DynamicsTerms, assemble_terms
from wbcvfi.kinematics.batch import BatchKinematics, ad6, inverse_adjoint6

__all__ = ["FloatingBaseDQGP", "unit_norm_constraint"]

_TWIST = np.array([1, 2, 3, 5, 6, 7])
_REAL_ROWS = np.array([0, 4])


def _p_matrix(x: np.ndarray) -> np.ndarray:
    """P(x) = H-8(x) C8 + H+8(x*) (5.57), (..., 8, 8)."""
    return dqa.haminus8(x) @ dqa.C8 + dqa.hamiplus8(dqa.conj(x))


def unit_norm_constraint(x: np.ndarray, x_dot: np.ndarray, *, independent: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """P(x) (..., 8, 8) and b = -P(x_dot) vec8(x_dot) (..., 8) of (5.57)-(5.58).

    With ``independent`` only the two non-trivial rows (0: primary real part, 4: dual real part)
    are returned, (..., 2, 8) and (..., 2), as needed by the Lagrange-multiplier form.
    """
    P = _p_matrix(x)
    b = -(_p_matrix(x_dot) @ x_dot[..., None])[..., 0]
    if independent:
        return P[..., _REAL_ROWS, :], b[..., _REAL_ROWS]
    return P, b


class FloatingBaseDQGP:
    """DQGP of a model whose joint 1 is a free flyer, in the coordinates z = [theta; vec8(x_p)].

    ``n`` joint DOFs (``model.nv - 6``); ``size = n + 8`` generalized coordinates.
    """

    def __init__(self, model: pin.Model) -> None:
        self.model = model
        self.kin = BatchKinematics(model, floating_root=True)
        self.bodies = BodyInertias.from_model(model)
        self.n = self.kin.nv
        self.size = self.n + 8
        self._table = self.kin.site_table(self.bodies.sites)
        self._root_placement = dqa.from_se3(model.jointPlacements[1])
        self._weight = self.bodies.mass[:, None] * self.bodies.gravity  # (nb, 3)

    # ---------------------------------------------------------------- coordinates
    def coordinates(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pinocchio (q (nq), v (nv)) -> (z, z_d) (n + 8); batched over a leading axis too.

        Pinocchio's free-flyer q[:7] = [p, quaternion (x, y, z, w)], v[:6] = [v; omega] in the root
        frame (body twist), so x_p = X_placement (r + eps p r / 2) and x_p_dot = x_p xi / 2 with
        xi = omega + eps v.
        """
        (q, v), single = as_batch([("q", q, self.model.nq), ("v", v, self.model.nv)])
        x_p = self._root_pose(q)
        xi = np.zeros(q.shape[:-1] + (8,))
        xi[..., 1:4], xi[..., 5:8] = v[..., 3:6], v[..., 0:3]
        x_dot = 0.5 * dqa.mul(x_p, xi)
        z = np.concatenate([q[..., 7:], x_p], axis=-1)
        zd = np.concatenate([v[..., 6:], x_dot], axis=-1)
        return (z[0], zd[0]) if single else (z, zd)

    def _root_pose(self, q: np.ndarray) -> np.ndarray:
        r = np.concatenate([q[..., 6:7], q[..., 3:6]], axis=-1)  # (w, x, y, z)
        return dqa.mul(self._root_placement, dqa.from_rt(r, q[..., :3]))

    def accelerations(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Pinocchio accelerations a (nv) -> z_dd = [theta_dd; vec8(x_p_dd)], x_p_dd = (x_p_dot xi + x_p xi_dot)/2."""
        (q, v, a), single = as_batch([("q", q, self.model.nq), ("v", v, self.model.nv), ("a", a, self.model.nv)])
        z, zd = self.coordinates(q, v)
        xi = np.zeros(q.shape[:-1] + (8,))
        xi_d = np.zeros(q.shape[:-1] + (8,))
        xi[..., 1:4], xi[..., 5:8] = v[..., 3:6], v[..., 0:3]
        xi_d[..., 1:4], xi_d[..., 5:8] = a[..., 3:6], a[..., 0:3]
        x_dd = 0.5 * (dqa.mul(zd[..., self.n:], xi) + dqa.mul(z[..., self.n:], xi_d))
        zdd = np.concatenate([a[..., 6:], x_dd], axis=-1)
        return zdd[0] if single else zdd

    # --------------------------------------------------------------------- model
    def terms(self, z: np.ndarray, zd: np.ndarray, a: np.ndarray | None = None) -> DynamicsTerms:
        """M, C (n+8, n+8), g (n+8) and, with accelerations ``a``, tau = M a + C z_d + g."""
        (z, zd, a), single = as_batch([("z", z, self.size), ("zd", zd, self.size), ("a", a, self.size)])
        n = self.n
        theta, x_p = z[:, :n], z[:, n:]
        theta_d, x_p_dot = zd[:, :n], zd[:, n:]
        st = self.kin.motion(theta, theta_d)
        adc = inverse_adjoint6(self.kin.site_poses(st, self._table))  # Ad6(y_i*) (N, nb, 6, 6)
        JDp = self.kin.adjoint_axes(adc, st, self._table)  # [J^p | D^p], J^p_dot = D^p - ad(V_rel) J^p
        Hp = 2.0 * dqa.hamiplus8(dqa.conj(x_p))[:, None, _TWIST, :]  # 2 I6 H+8(x_p*) (N, 1, 6, 8)
        Hp_dot = 2.0 * dqa.hamiplus8(dqa.conj(x_p_dot))[:, None, _TWIST, :]
        B = adc @ Hp  # (N, nb, 6, 8)
        # J_dot = [D^p - ad(V_rel) J^p, adc Hp_dot - ad(V_rel) B] = [D^p, adc Hp_dot] - ad(V_rel) J, and
        # ad(V) J = ad(V_rel) J + ad(Ad(y*) xi_p) J: the second part is added to D so that
        # J_dot = D - ad(V) J with the full body twist V, as assemble_terms expects
        J = np.concatenate([JDp[..., :n], B], axis=-1)
        V = (J @ zd[:, None, :, None])[..., 0]
        Vbase = V - (JDp[..., :n] @ theta_d[:, None, :, None])[..., 0]
        D = np.concatenate([JDp[..., n:], adc @ Hp_dot], axis=-1) + ad6(Vbase) @ J
        JJ = np.concatenate([J, D], axis=-1)
        # world weight rotated into the pelvis frame, then into each CoM frame
        r = x_p[:, :4]
        g_pelvis = qmul(qmul(qconj(r), np.concatenate([[0.0], self.bodies.gravity])), r)[:, 1:]  # (N, 3)
        weight_body = self.bodies.mass[:, None] * (adc[..., :3, :3] @ g_pelvis[:, None, :, None])[..., 0]
        out = assemble_terms(JJ, V, weight_body, self.bodies, zd, a)
        return DynamicsTerms(*(o[0] for o in out)) if single else DynamicsTerms(*out)

    def constraint(self, z: np.ndarray, zd: np.ndarray, *, independent: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """A (…, 8 or 2, n+8) = [0, P(x_p)] and b (…, 8 or 2) of the unit-norm constraint (5.59)."""
        z, zd = np.asarray(z, dtype=float), np.asarray(zd, dtype=float)
        P, b = unit_norm_constraint(z[..., self.n:], zd[..., self.n:], independent=independent)
        A = np.concatenate([np.zeros(P.shape[:-1] + (self.n,)), P], axis=-1)
        return A, b

    def augmented(self, M: np.ndarray, Q: np.ndarray, A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """M~ = M + alpha A^T A, Q~ = Q + alpha A^T b (module docstring), alpha = trace(M) / (n + 8)."""
        alpha = np.trace(M, axis1=-2, axis2=-1)[..., None, None] / self.size
        At = A.swapaxes(-1, -2)
        return M + alpha * (At @ A), Q + alpha[..., 0] * (At @ b[..., None])[..., 0]

    def forward_dynamics(self, z: np.ndarray, zd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """z_dd (n+8) for joint efforts tau (n) [N m] and no external forces (root unactuated).

        Udwadia-Kalaba (5.44)/(5.47) with A = [0, P(x_p)], b = -P(x_p_dot) x_p_dot, on the
        augmented mass matrix (module docstring).
        """
        (z, zd, tau), single = as_batch([("z", z, self.size), ("zd", zd, self.size), ("tau", tau, self.n)])
        t = self.terms(z, zd)
        gen = np.concatenate([tau, np.zeros((tau.shape[0], 8))], axis=-1)
        Q = gen - t.g - (t.C @ zd[..., None])[..., 0]
        A, b = self.constraint(z, zd)
        Mt, Qt = self.augmented(t.M, Q, A, b)
        zdd = udwadia_kalaba(Mt, Qt, A, b)
        return zdd[0] if single else zdd
