"""Gibbs-Appell equations in DQ algebra (thesis §5.3.1, (5.22)-(5.29)), with u = q_dot.

This route does not use the body-frame twist Jacobian of the GPLC route. It writes the Gibbs
function (the "energy of acceleration") of each body with the CoM acceleration in the inertial
frame, obtained from the DQ translation Jacobian of the CoM pose, and the angular acceleration
in the body frame, obtained from the rotation quaternion r of the CoM pose:

    p_dd_i    = J_t,i q_dd + J_t,i_dot q_d,       J_t = 2 H-4(P(x)*) J_D + 2 H+4(D(x)) C4 J_P  (world)
    omega_i   = J_w,i q_d,                          J_w = 2 vec3(H+4(r*) J_r)                  (body)
    omega_d_i = J_w,i q_dd + J_w,i_dot q_d,         J_w_dot = 2 vec3(H+4(r_dot*) J_r + H+4(r*) J_r_dot)

    S(q, q_d, q_dd) = sum_i 1/2 m_i |p_dd_i|^2 + 1/2 omega_d_i^T I_i omega_d_i
                      + omega_d_i^T (omega_i x I_i omega_i)                              (5.24)

(terms free of q_dd dropped). Its gradient dS/dq_dd = M q_dd + C q_d (5.26) gives

    M = sum_i m_i J_t^T J_t + J_w^T I_i J_w                        (the Hessian of S)
    C = sum_i m_i J_t^T J_t_dot + J_w^T (I_i J_w_dot - S(I_i omega_i) J_w)

and the generalized active force of gravity (5.28) is tau_g = sum_i m_i J_t^T g_world, g = -tau_g.

Why C equals the GPLC C (5.16) as a matrix, not only C q_d: with the body-frame linear
Jacobian J_v = R^T J_t one has R^T J_t_dot = S(omega) J_v + J_v_dot, so
m J_t^T J_t_dot = m J_v^T (S(omega) J_v + J_v_dot), which is the translational block of
J^T (S(omega, Psi) J + Psi J_dot); the rotational blocks coincide term by term.
The OCR of (5.24) is garbled; this is the classical Gibbs function of a rigid body, which in the
body-frame variables of (5.24) reads 1/2 a^T Psi a + a^T S(omega, Psi) v up to q_dd-free terms.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from wbcvfi.dq.quaternion import hamiplus4, qconj
from wbcvfi.dynamics._batching import DEFAULT_CHUNK
from wbcvfi.dynamics.bodies import FixedBaseRoute, skew
from wbcvfi.dynamics.gauss import DynamicsTerms
from wbcvfi.kinematics.jacobians import translation_jacobian, translation_jacobian_derivative

__all__ = ["GibbsAppell"]


class GibbsAppell(FixedBaseRoute):
    """Gibbs-Appell dynamics of a fixed-base model: :meth:`gibbs_function` and :meth:`terms`."""

    def __init__(self, model: pin.Model, *, chunk: int = DEFAULT_CHUNK) -> None:
        super().__init__(model, chunk=chunk)

    def _jacobians(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, ...]:
        """J_t, J_t_dot (N, nb, 3, n) in the world frame; J_w, J_w_dot (N, nb, 3, n) in the body frame."""
        x, J_x, x_dot, J_x_dot = self.kin.pose_jacobian_derivatives(q, v, self.bodies.sites)
        J_t = translation_jacobian(x, J_x)[..., 1:, :]
        J_t_dot = translation_jacobian_derivative(x, J_x, x_dot, J_x_dot)[..., 1:, :]
        r_conj, r_dot_conj = qconj(x[..., :4]), qconj(x_dot[..., :4])
        J_w = 2.0 * (hamiplus4(r_conj) @ J_x[..., :4, :])[..., 1:, :]
        J_w_dot = 2.0 * (hamiplus4(r_dot_conj) @ J_x[..., :4, :] + hamiplus4(r_conj) @ J_x_dot[..., :4, :])[..., 1:, :]
        return J_t, J_t_dot, J_w, J_w_dot

    def _gibbs_chunk(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> tuple[np.ndarray]:
        J_t, J_t_dot, J_w, J_w_dot = self._jacobians(q, v)
        b = self.bodies
        p_dd = J_t @ a[:, None, :, None] + J_t_dot @ v[:, None, :, None]  # (N, nb, 3, 1)
        w = J_w @ v[:, None, :, None]
        w_d = J_w @ a[:, None, :, None] + J_w_dot @ v[:, None, :, None]
        Iw = b.inertia @ w
        Iwd = b.inertia @ w_d
        gyro = np.cross(w[..., 0], Iw[..., 0])[..., None]
        per_body = (0.5 * b.mass * np.sum(p_dd * p_dd, axis=(-2, -1))
                    + 0.5 * np.sum(w_d * Iwd, axis=(-2, -1)) + np.sum(w_d * gyro, axis=(-2, -1)))
        return (per_body.sum(axis=-1),)

    def gibbs_function(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """The Gibbs function S(q, q_d, q_dd) (5.24) [J/s^2 = kg m^2/s^4], shape () or (N,)."""
        return self.batched(self._gibbs_chunk, q, v, a)[0]

    def _terms_chunk(self, q: np.ndarray, v: np.ndarray, a: np.ndarray | None) -> tuple[np.ndarray, ...]:
        J_t, J_t_dot, J_w, J_w_dot = self._jacobians(q, v)
        b = self.bodies
        m = b.mass[:, None, None]
        J_tT, J_wT = np.swapaxes(J_t, -1, -2), np.swapaxes(J_w, -1, -2)
        M = np.sum(m * (J_tT @ J_t) + J_wT @ (b.inertia @ J_w), axis=1)
        s = b.inertia @ (J_w @ v[:, None, :, None])  # I omega (N, nb, 3, 1)
        C = np.sum(m * (J_tT @ J_t_dot) + J_wT @ (b.inertia @ J_w_dot - skew(s[..., 0]) @ J_w), axis=1)
        g = -np.sum(J_tT @ (b.mass[:, None] * b.gravity)[..., None], axis=1)[..., 0]
        return self.with_torque(M, C, g, v, a)

    def terms(self, q: np.ndarray, v: np.ndarray, a: np.ndarray | None = None) -> DynamicsTerms:
        """M (Hessian of S), C (5.26), g = -tau_g (5.28) and, with ``a``, tau (5.29)."""
        return DynamicsTerms(*self.batched(self._terms_chunk, q, v, a))

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """tau = dS/dq_dd + g (5.25)-(5.29), shape (n,) or (N, n)."""
        return self.terms(q, v, a).tau  # type: ignore[return-value]
