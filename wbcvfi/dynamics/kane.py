"""Kane's equations in DQ algebra (thesis §5.3.2, (5.30)-(5.37)), with u = q_dot.

Partial velocities are the columns of the body-frame twist Jacobian, taken here literally from
(5.2) and (5.61) through the 8x8 Hamilton operators of the CoM pose and its pose Jacobian:

    J_i = 2 I6 H+8(x_i*) J_x,i,     J_i_dot = 2 I6 (H+8(x_i_dot*) J_x,i + H+8(x_i*) J_x,i_dot)

(:func:`wbcvfi.kinematics.twist_jacobian` / :func:`twist_jacobian_derivative`), whereas the GPLC
route uses the adjoint form of the same quantities. Each body's Newton-Euler equations (5.31)-(5.33)
in its CoM frame give the inertia wrench

    T*_i = -(I_i omega_d + omega x I_i omega),    R*_i = -m_i (v_d + omega x v)

with [omega_d; v_d] = J_i q_dd + J_i_dot q_d (5.3) and [omega; v] = J_i q_d; the generalized inertia
forces are F*_r = sum_i v_{i,r} . [T*_i; R*_i] (5.35) and the generalized active forces of gravity
F_r = sum_i v_{i,r} . [0; m_i r_i* g r_i] (the world weight rotated into the CoM frame by
quaternion products). Kane's equations F + F* + tau = 0 (5.30) give tau = -(F* + F).

The matrices (5.36) are the coefficients of F*: column s of M is -F* for the unit acceleration
q_dd = e_s at rest; column s of C is -F* produced by the s-th partial velocity and partial
acceleration, sum_i J_i^T (Psi_i J_i_dot e_s + [-(I_i omega) x J_w,i e_s; m_i omega x J_v,i e_s]),
evaluated with explicit cross products on all columns at once.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from wbcvfi.dq.quaternion import qconj, qmul
from wbcvfi.dynamics._batching import DEFAULT_CHUNK
from wbcvfi.dynamics.bodies import FixedBaseRoute
from wbcvfi.dynamics.gauss import DynamicsTerms
from wbcvfi.kinematics.jacobians import twist_jacobian, twist_jacobian_derivative

__all__ = ["Kane"]


def _cross_cols(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Column-wise 3-D cross product of (..., 3, m) arrays (a broadcasts over columns)."""
    return np.swapaxes(np.cross(np.swapaxes(a, -1, -2), np.swapaxes(b, -1, -2)), -1, -2)


class Kane(FixedBaseRoute):
    """Kane's method for a fixed-base model: generalized inertia / active forces and M, C, g, tau."""

    def __init__(self, model: pin.Model, *, chunk: int = DEFAULT_CHUNK) -> None:
        super().__init__(model, chunk=chunk)

    def _partial_velocities(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, ...]:
        """CoM poses x (N, nb, 8), partial velocities J (N, nb, 6, n) and their derivatives."""
        x, J_x, x_dot, J_x_dot = self.kin.pose_jacobian_derivatives(q, v, self.bodies.sites)
        return x, twist_jacobian(x, J_x), twist_jacobian_derivative(x, J_x, x_dot, J_x_dot)

    def _inertia_wrench(self, acc: np.ndarray, omega: np.ndarray | None, vel: np.ndarray | None) -> np.ndarray:
        """Minus the Newton-Euler inertia wrench [I w_d + w x I w; m (v_d + w x v)] for columns of ``acc``.

        acc (N, nb, 6, m); omega, vel (N, nb, 3, 1) or None (velocity terms dropped).
        """
        b = self.bodies
        out = np.empty(acc.shape)
        out[..., :3, :] = b.inertia @ acc[..., :3, :]
        out[..., 3:, :] = b.mass[:, None, None] * acc[..., 3:, :]
        if omega is not None and vel is not None:
            out[..., :3, :] += _cross_cols(omega, b.inertia @ omega)
            out[..., 3:, :] += b.mass[:, None, None] * _cross_cols(omega, vel)
        return out

    def _project(self, J: np.ndarray, wrench: np.ndarray) -> np.ndarray:
        """sum_i J_i^T wrench_i: (N, nb, 6, n), (N, nb, 6, m) -> (N, n, m)."""
        return np.sum(np.swapaxes(J, -1, -2) @ wrench, axis=1)

    def _active_gravity(self, x: np.ndarray, J: np.ndarray) -> np.ndarray:
        """F_r = sum_i v_{i,r} . [0; m_i r_i* g r_i] (N, n)."""
        r = x[..., :4]
        g4 = np.concatenate([[0.0], self.bodies.gravity])
        g_body = qmul(qmul(qconj(r), g4), r)[..., 1:]  # (N, nb, 3)
        wrench = np.zeros(J.shape[:-1] + (1,))
        wrench[..., 3:, 0] = self.bodies.mass[:, None] * g_body
        return self._project(J, wrench)[..., 0]

    def _forces_chunk(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, J, J_dot = self._partial_velocities(q, v)
        tw = J @ v[:, None, :, None]  # body twists (N, nb, 6, 1)
        acc = J @ a[:, None, :, None] + J_dot @ v[:, None, :, None]  # (5.3)
        F_star = -self._project(J, self._inertia_wrench(acc, tw[..., :3, :], tw[..., 3:, :]))[..., 0]
        return F_star, self._active_gravity(x, J)

    def generalized_forces(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Generalized inertia forces F* (5.35) and active gravity forces F, each (n,) or (N, n)."""
        return self.batched(self._forces_chunk, q, v, a)  # type: ignore[return-value]

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """tau = -(F* + F) from Kane's equations F + F* + tau = 0 (5.30)."""
        F_star, F = self.generalized_forces(q, v, a)
        return -(F_star + F)

    def _terms_chunk(self, q: np.ndarray, v: np.ndarray, a: np.ndarray | None) -> tuple[np.ndarray, ...]:
        x, J, J_dot = self._partial_velocities(q, v)
        b = self.bodies
        M = self._project(J, self._inertia_wrench(J, None, None))
        tw = J @ v[:, None, :, None]
        omega = tw[..., :3, :]
        vel_terms = self._inertia_wrench(J_dot, None, None)
        vel_terms[..., :3, :] -= _cross_cols(b.inertia @ omega, J[..., :3, :])
        vel_terms[..., 3:, :] += b.mass[:, None, None] * _cross_cols(omega, J[..., 3:, :])
        C = self._project(J, vel_terms)
        g = -self._active_gravity(x, J)
        return self.with_torque(M, C, g, v, a)

    def terms(self, q: np.ndarray, v: np.ndarray, a: np.ndarray | None = None) -> DynamicsTerms:
        """M, C (5.36), g = -F and, with ``a``, tau (5.37)."""
        return DynamicsTerms(*self.batched(self._terms_chunk, q, v, a))
