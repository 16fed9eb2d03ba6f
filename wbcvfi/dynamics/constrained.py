"""Constrained Euler-Lagrange dynamics: the Udwadia-Kalaba fundamental equation (thesis §5.4,
(5.39)-(5.47)), its Lagrange-multiplier counterpart (Appendix B) and the differential-drive rolling
constraint (5.48).

For equality constraints A q_dd = b on the accelerations and Q = tau - C q_d - g, Gauss's principle
min (q_dd - a)^T M (q_dd - a) s.t. A q_dd = b (5.41) has the solution (5.44)

    q_dd = a + M^{-1/2} (A M^{-1/2})^+ (b - A a),    a = M^{-1} Q,

with ^+ the Moore-Penrose inverse (so redundant constraint rows are allowed). Written as (5.46)-(5.47)
with D = A M^{-1/2} and Omega = I - M^{1/2} D^+ A M^{-1}:

    M q_dd + Omega C q_d - M^{1/2} D^+ b = Omega (tau - g).

A velocity constraint A(q) q_d = 0 is enforced at the acceleration level, A q_dd = -A_dot q_d = b.
All functions batch over leading axes: M (..., n, n), Q (..., n), A (..., m, n), b (..., m).
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import pinocchio as pin

from wbcvfi.dynamics._batching import as_batch
from wbcvfi.dynamics.gauss import DQGP
from wbcvfi.errors import ShapeError

__all__ = [
    "spd_sqrt",
    "udwadia_kalaba",
    "lagrange_multipliers",
    "constrained_form",
    "planar_rolling_constraint",
    "constraint_function",
    "ConstrainedDQGP",
]

ConstraintFn = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
"""(q, v) (N, nq), (N, nv) -> (A (N, m, nv), b (N, m)) with A q_dd = b."""


def spd_sqrt(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """M^{1/2} and M^{-1/2} of symmetric positive definite matrices (..., n, n), by eigendecomposition."""
    w, U = np.linalg.eigh(M)
    if np.any(w <= 0):
        raise np.linalg.LinAlgError(f"matrix is not positive definite (smallest eigenvalue {w.min():.3g})")
    Ut = np.swapaxes(U, -1, -2)
    s = np.sqrt(w)
    return (U * s[..., None, :]) @ Ut, (U / s[..., None, :]) @ Ut


def _solve(M: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.solve(M, b[..., None])[..., 0]


def udwadia_kalaba(M: np.ndarray, Q: np.ndarray, A: np.ndarray, b: np.ndarray, *, rcond: float = 1e-10) -> np.ndarray:
    """Constrained accelerations (5.44): q_dd = M^-1 Q + M^-1/2 (A M^-1/2)^+ (b - A M^-1 Q)."""
    _, M_inv_half = spd_sqrt(M)
    a = _solve(M, Q)
    D = A @ M_inv_half
    corr = np.linalg.pinv(D, rcond=rcond) @ (b - (A @ a[..., None])[..., 0])[..., None]
    return a + (M_inv_half @ corr)[..., 0]


def lagrange_multipliers(M: np.ndarray, Q: np.ndarray, A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Appendix B: M q_dd = Q + A^T lam with lam = (A M^-1 A^T)^-1 (b - A M^-1 Q) (B.1)-(B.3).

    Needs A of full row rank. Returns (q_dd (..., n), lam (..., m)); lam is the constraint force.
    """
    At = np.swapaxes(A, -1, -2)
    a = _solve(M, Q)
    MiAt = np.linalg.solve(M, At)
    lam = _solve(A @ MiAt, b - (A @ a[..., None])[..., 0])
    return a + (MiAt @ lam[..., None])[..., 0], lam


def constrained_form(M: np.ndarray, A: np.ndarray, b: np.ndarray, *, rcond: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Omega = I - M^{1/2} D^+ A M^{-1} and d = M^{1/2} D^+ b of (5.46)-(5.47), D = A M^{-1/2}.

    The constrained model reads M q_dd + Omega C q_d - d = Omega (tau - g).
    """
    M_half, M_inv_half = spd_sqrt(M)
    Dp = np.linalg.pinv(A @ M_inv_half, rcond=rcond)
    n = M.shape[-1]
    Omega = np.eye(n) - M_half @ Dp @ A @ np.linalg.inv(M)
    return Omega, (M_half @ Dp @ b[..., None])[..., 0]


def planar_rolling_constraint(q: np.ndarray, v: np.ndarray, *, x_v: int, y_v: int, yaw_q: int, yaw_v: int,
                              nv: int) -> tuple[np.ndarray, np.ndarray]:
    """Differential-drive no-slip constraint (5.48) [-sin(phi) cos(phi) 0 ...] q_d = 0, batched.

    q (N, nq), v (N, nv) -> A (N, 1, nv) [1], b = -A_dot q_d (N, 1) [m/s^2].
    """
    phi, phi_d = q[:, yaw_q], v[:, yaw_v]
    s, c = np.sin(phi), np.cos(phi)
    A = np.zeros((q.shape[0], 1, nv))
    A[:, 0, x_v], A[:, 0, y_v] = -s, c
    b = phi_d * (c * v[:, x_v] + s * v[:, y_v])  # -A_dot q_d with A_dot = phi_d [-cos, -sin, 0 ...]
    return A, b[:, None]


def constraint_function(constraint: Any) -> ConstraintFn:
    """A batched (q, v) -> (A, b) function from a callable, or from a velocity constraint object.

    Objects with ``matrix(q)`` / ``matrix_dot(q, v)`` (e.g. ``Robot.constraint``) are evaluated
    sample by sample (b = -A_dot v); a differential-drive ``RollingConstraint`` (fields x_v, y_v,
    yaw_q, yaw_v, nv) is mapped to the vectorised :func:`planar_rolling_constraint`.
    """
    if all(hasattr(constraint, f) for f in ("x_v", "y_v", "yaw_q", "yaw_v", "nv")):
        kw = {f: int(getattr(constraint, f)) for f in ("x_v", "y_v", "yaw_q", "yaw_v", "nv")}
        return lambda q, v: planar_rolling_constraint(q, v, **kw)
    if hasattr(constraint, "matrix") and hasattr(constraint, "matrix_dot"):
        def per_sample(q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            A = np.stack([constraint.matrix(qi) for qi in q])
            b = np.stack([-(constraint.matrix_dot(qi, vi) @ vi) for qi, vi in zip(q, v)])
            return A, b
        return per_sample
    if callable(constraint):
        return constraint
    raise ShapeError("constraint must be a callable (q, v) -> (A, b) or have matrix(q) and matrix_dot(q, v)")


class ConstrainedDQGP:
    """DQGP of a fixed-base model under A(q) q_dd = b(q, q_d) (e.g. a rolling mobile base).

    ``forward_dynamics`` is (6.7): q_dd = M^-1 (Omega (tau - g - C q_d) + M^{1/2} D^+ b).
    """

    def __init__(self, model: pin.Model, constraint: Any, *, rcond: float = 1e-10) -> None:
        self.dqgp = DQGP(model)
        self.constraint = constraint_function(constraint)
        self.rcond = rcond
        self.n = self.dqgp.n

    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Constrained accelerations (N, n) or (n,) for joint efforts tau [N m or N]."""
        (q, v, tau), single = as_batch([("q", q, self.dqgp.kin.nq), ("v", v, self.n), ("tau", tau, self.n)])
        t = self.dqgp.terms(q, v)
        A, b = self.constraint(q, v)
        Omega, d = constrained_form(t.M, A, b, rcond=self.rcond)
        rhs = (Omega @ (tau - t.g - (t.C @ v[..., None])[..., 0])[..., None])[..., 0] + d
        qdd = _solve(t.M, rhs)
        return qdd[0] if single else qdd
