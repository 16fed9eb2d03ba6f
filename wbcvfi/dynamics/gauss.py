"""Euler-Lagrange model from Gauss's principle of least constraint in DQ algebra (DQGP, Algorithm 5.1).

For every body i (a frame at its centre of mass, see :mod:`wbcvfi.dynamics.bodies`):

- pose x_i (unit DQ) and body-frame twist Jacobian J_i = J_xi (5.2), rows [omega; v] in the CoM
  frame, and its time derivative J_i_dot (5.61), from the batched DQ kinematics;
- constrained acceleration a_i = J_i q_dd + J_i_dot q_d (5.3); Gauss's function
  G = sum_i 1/2 (a_i - a_u,i)^T Psi_i (a_i - a_u,i) (5.1), Psi_i = blkdiag(I_i, m_i I3) (5.6);
- its optimality condition gives M q_dd + C q_d = tau (5.14) with

      M = sum_i J_i^T Psi_i J_i                                    (5.15)
      C = sum_i J_i^T (S(omega_i, Psi_i) J_i + Psi_i J_i_dot)      (5.16)
      g = -sum_i J_v,i^T vec3(Ad(r_i*) f_i),  f_i = m_i g_world    (5.19), g = -tau_g
      tau = M q_dd + C q_d + g                                     (5.20)

  with S(omega, Psi) = blkdiag(-S(I omega), m S(omega)) (5.13) and J_v,i the last three rows
  of J_i; Ad(r_i*) f rotates the world force into the CoM frame (taken from the primary block
  of the inverse adjoint Ad(x_i*) that the twist Jacobian already needs).

No Pinocchio dynamics or Jacobian routine is called: Pinocchio only supplies the model
(placements, axes, inertias, gravity). All entry points take one sample (n,) or a batch (N, n).

Evaluation routes (same equations, results equal to rounding; tests check each against Pinocchio):

- ``route="compiled"`` (the default): :mod:`wbcvfi.dynamics.gauss_compiled`, numba kernels (plain loops
  over joints, support paths and bodies; compiled on first use and cached) for one sample and for
  batches;
- ``route="numpy"``: one sample by :mod:`wbcvfi.dynamics.gauss_single` (world-frame adjoints, tree
  product by pointer doubling, about 20 numpy calls), a batch by :mod:`wbcvfi.dynamics.gauss_batched`
  (recursion of the body-frame Jacobian columns over the tree, one GEMM per joint for all samples,
  sample axis innermost), chunk-wise;
- :func:`assemble_terms` and ``DQGP._reference_terms``: the direct form on stacked per-body arrays
  (used by the floating-base model, and kept as an independent cross-check in the tests).

Units: q in rad / m, q_d in rad/s / m/s, q_dd in rad/s^2 / m/s^2, tau in N m / N.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from wbcvfi.address_table import c_array
from wbcvfi.dynamics._batching import DEFAULT_CHUNK, as_batch, chunked, unbatch
from wbcvfi.dynamics.bodies import BodyInertias, FixedBaseRoute, skew
from wbcvfi.dynamics.gauss_batched import BatchedDQGP
from wbcvfi.dynamics.gauss_compiled import CompiledDQGP
from wbcvfi.dynamics.gauss_single import SingleSampleDQGP
from wbcvfi.errors import UnknownNameError
from wbcvfi.kinematics.batch import inverse_adjoint6

__all__ = ["DQGP", "DynamicsTerms", "ROUTES", "assemble_terms"]

ROUTES = ("compiled", "numpy")
"""Evaluation routes of :class:`DQGP` (module docstring)."""


@dataclass
class DynamicsTerms:
    """M (..., n, n), C (..., n, n), g (..., n) and, when accelerations were given, tau (..., n)."""

    M: np.ndarray
    C: np.ndarray
    g: np.ndarray
    tau: np.ndarray | None = None


# S(a)_ij = _SKEW_SIGN_ij a_k with k = _SKEW_K_ij (k = the index other than i, j; 0 on the diagonal)
_SKEW_K = np.array([[0, 2, 1], [2, 0, 0], [1, 0, 0]])
_SKEW_SIGN = np.array([[0.0, -1, 1], [1, 0, -1], [-1, 1, 0]])
_G_INDEX = np.concatenate([_SKEW_K, _SKEW_K + 3]).ravel()  # rows of G read omega (top) and v (bottom)


def _g_coefficients(bodies: BodyInertias) -> np.ndarray:
    """Coefficients (nb, 6, 3) of G = S(omega, Psi) - Psi ad(V) for diagonal I = diag(lam):
    top G_ij = -sign_ij (lam_k + lam_i) omega_k, bottom G_ij = -m sign_ij v_k (see assemble_terms)."""
    cached = getattr(bodies, "_g_coef", None)
    if cached is None:
        lam = np.diagonal(bodies.inertia, axis1=-2, axis2=-1)  # (nb, 3)
        top = -_SKEW_SIGN * (lam[:, _SKEW_K] + lam[:, :, None])
        bottom = -bodies.mass[:, None, None] * _SKEW_SIGN
        cached = np.concatenate([top, bottom], axis=1)
        object.__setattr__(bodies, "_g_coef", cached)
    return cached


def assemble_terms(JD: np.ndarray, V: np.ndarray, weight_body: np.ndarray, bodies: BodyInertias,
                   v: np.ndarray, a: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """M, C, g (and tau if ``a`` is given) of (5.15), (5.16), (5.19), (5.20) from per-body data.

    JD (N, nb, 6, 2n) = [J_i | D_i] with J_i the body-frame twist Jacobians and D_i = Ad(x_i*) Xi_dot,
    so that J_i_dot = D_i - ad(V_i) J_i; V (N, nb, 6) body twists [omega; v]; weight_body (N, nb, 3)
    = m_i R_i^T g [N], the weight in each CoM frame; v, a (N, n).

    With J_dot = D - ad(V) J, (5.16) becomes C = sum_i J^T (Psi D + G J), G = S(omega, Psi) - Psi ad(V)
    = [[-S(I omega) - I S(omega), 0], [-m S(v), 0]], which acts on the angular rows J_w only. One
    batched product J^T [Psi J | Psi D + G J | s_g] then gives M, C and g together, with the
    gravity wrench column s_g = [0; -m R^T g] (so g = -tau_g).
    """
    N, nb, _, n2 = JD.shape
    n = n2 // 2
    J = JD[..., :n]
    I, m = bodies.inertia, bodies.mass[:, None, None]
    w, lin = V[..., :3], V[..., 3:]
    P = np.empty((N, nb, 6, n2 + 1))
    psi_d = bodies.psi_diagonal
    if psi_d is not None:  # principal-axis CoM frames: Psi = diag(...)
        P[..., :n2] = psi_d * JD
    else:  # Psi = blkdiag(I, m I3) (5.6)
        P[..., :3, :n2] = I @ JD[..., :3, :]
        P[..., 3:, :n2] = m * JD[..., 3:, :]
    if psi_d is not None:  # G = coefficient table * V[index table]: one gather, one product
        G = V.take(_G_INDEX, axis=-1).reshape(N, nb, 6, 3) * _g_coefficients(bodies)
    else:
        G = np.empty((N, nb, 6, 3))
        G[..., :3, :] = -(skew((I @ w[..., None])[..., 0]) + I @ skew(w))
        G[..., 3:, :] = -m * skew(lin)
    Jw = J[..., :3, :]
    P[..., n:n2] += G[..., 0:1] * Jw[..., 0:1, :] + G[..., 1:2] * Jw[..., 1:2, :] + G[..., 2:3] * Jw[..., 2:3, :]
    P[..., :3, n2] = 0.0
    P[..., 3:, n2] = -weight_body  # (5.19)
    MCg = (J.reshape(N, nb * 6, n)).swapaxes(-1, -2) @ P.reshape(N, nb * 6, n2 + 1)
    M, C, g = MCg[..., :n], MCg[..., n:n2], MCg[..., n2]
    if a is None:
        return M, C, g
    tau = (MCg @ np.concatenate([a, v, np.ones((N, 1))], axis=-1)[..., None])[..., 0]  # (5.20)
    return M, C, g, tau


_F64 = np.dtype(np.float64)
_SINGLE_BELOW = 3
"""Batches of fewer samples are evaluated sample by sample on the single-sample route."""
_CHUNK_ELEMENTS = 1 << 21
"""Upper bound on the elements of one (6, bodies, chunk, n + 1) work array of the batched route."""


class DQGP(FixedBaseRoute):
    """DQGP dynamics of a fixed-base ``pinocchio.Model`` (chains and trees, revolute / prismatic).

    >>> dyn = DQGP(model)
    >>> terms = dyn.terms(q, v, a)         # M, C, g, tau; q, v, a of shape (n,) or (N, n)
    >>> qdd = dyn.forward_dynamics(q, v, tau)   # (6.6)

    ``route``: ``"compiled"`` (numba kernels, the default) or ``"numpy"`` (see the module docstring).
    ``chunk``: most samples per vectorised block of the numpy batched route (fewer for large models,
    so that the work arrays stay within a few MB).
    """

    def __init__(self, model: pin.Model, *, chunk: int = DEFAULT_CHUNK, route: str = "compiled") -> None:
        if route not in ROUTES:
            raise UnknownNameError("route", route, ROUTES, where="DQGP")
        super().__init__(model, chunk=chunk)
        self.route = route
        self._table = self.kin.site_table(self.bodies.sites)
        # R^T g is linear in the 36 entries of Ad6(x*): one GEMM for all bodies and samples
        self._g_map = np.zeros((36, 3))
        for r in range(3):
            for c in range(3):
                self._g_map[6 * r + c, r] = self.bodies.gravity[c]
        self._single = SingleSampleDQGP(self.kin, self.bodies)
        self._q_shape, self._v_shape = (self.kin.nq,), (self.n,)
        self._direct_angles = bool(self._single.factors._direct)
        self._batched = BatchedDQGP(self.kin, self.bodies)
        per_sample = 6 * len(self.bodies.sites) * (self.n + 1)
        self._chunk_cap = max(8, _CHUNK_ELEMENTS // max(per_sample, 1))
        self._compiled = CompiledDQGP(self._single.factors, self.bodies) if route == "compiled" else None
        self._one = self._single if self._compiled is None else self._compiled  # the single-sample evaluator

    # ------------------------------------------------------------- public API
    def terms(self, q: np.ndarray, v: np.ndarray, a: np.ndarray | None = None) -> DynamicsTerms:
        """M (5.15), C (5.16), g (5.19) and, if ``a`` is given, tau (5.20); batched over samples."""
        # one float64 C-contiguous sample of the right shapes, all finite: straight to the single-sample route
        if (type(q) is np.ndarray and type(v) is np.ndarray and q.shape == self._q_shape
                and v.shape == self._v_shape and q.dtype is _F64 and v.dtype is _F64
                and (a is None or (type(a) is np.ndarray and a.shape == self._v_shape and a.dtype is _F64))
                and q.flags.carray and v.flags.carray and (a is None or a.flags.carray)):
            if self._compiled is not None:
                out = self._compiled.terms(q, v, a)  # None if an input is not finite (then: errors below)
                if out is not None:
                    return DynamicsTerms(*out)
            elif self._direct_angles and math.isfinite(
                    sum(q.tolist()) + sum(v.tolist()) + (0.0 if a is None else sum(a.tolist()))):
                return DynamicsTerms(*self._single.terms(q, v, a))
        one = self._one_sample(q, v, a)
        if one is not None:
            return DynamicsTerms(*self._one.terms(*one))
        (q, v, a), single = as_batch([("q", q, self.kin.nq), ("v", v, self.n), ("a", a, self.n)])
        out = unbatch(self._evaluate(q, v, a), single)
        return DynamicsTerms(*out) if a is not None else DynamicsTerms(*out, tau=None)

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """tau = M q_dd + C q_d + g (5.20), shape (n,) or (N, n)."""
        return self.terms(q, v, a).tau  # type: ignore[return-value]

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) (5.15), shape (n, n) or (N, n, n)."""
        (q,), single = as_batch([("q", q, self.kin.nq)])
        return unbatch(self._evaluate(q, np.zeros((q.shape[0], self.n)), None), single)[0]

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q) = -tau_g (5.19), shape (n,) or (N, n)."""
        (q,), single = as_batch([("q", q, self.kin.nq)])
        return unbatch(self._evaluate(q, np.zeros((q.shape[0], self.n)), None), single)[2]

    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q_dd = M^-1 (tau - C q_d - g) (6.6), shape (n,) or (N, n)."""
        t = self.terms(q, v)
        rhs = np.asarray(tau, dtype=float) - (t.C @ np.asarray(v, dtype=float)[..., None])[..., 0] - t.g
        return np.linalg.solve(t.M, rhs[..., None])[..., 0]

    # ---------------------------------------------------------------- routes
    def _one_sample(self, q, v, a) -> tuple[np.ndarray, ...] | None:
        """(q, v, a) as float64 arrays if they are one finite sample, else None (the batch route then
        validates them and raises the errors of :func:`as_batch`)."""
        if not (isinstance(q, np.ndarray) and isinstance(v, np.ndarray) and q.ndim == 1 and v.ndim == 1
                and q.shape[0] == self.kin.nq and v.shape[0] == self.n):
            return None
        if a is not None and not (isinstance(a, np.ndarray) and a.shape == (self.n,)):
            return None
        q, v = c_array(q), c_array(v)  # float64, C-contiguous, writeable (one compiled specialisation)
        a = None if a is None else c_array(a)
        values = q.tolist() + v.tolist() + ([] if a is None else a.tolist())
        if not math.isfinite(sum(values)):  # a NaN / inf, or only an overflow of the sum: check exactly
            if not all(np.isfinite(x).all() for x in (q, v, a) if x is not None):
                return None
        return q, v, a

    def _evaluate(self, q: np.ndarray, v: np.ndarray, a: np.ndarray | None) -> tuple[np.ndarray, ...]:
        """M, C, g (and tau) for validated batches (N, ·)."""
        if self._compiled is not None:
            return self._compiled.batch(q, v, a)
        N = q.shape[0]
        if 0 < N < _SINGLE_BELOW:
            parts = [self._single.terms(q[k], v[k], None if a is None else a[k]) for k in range(N)]
            return tuple(np.stack(p) for p in zip(*parts))
        return self._batched.terms(q, v, a, max(1, min(self.chunk, self._chunk_cap)))

    # --------------------------------------------------- reference (direct) form
    def _weight_in_bodies(self, adc: np.ndarray) -> np.ndarray:
        """m_i R_i^T g (N, nb, 3) [N] from the inverse adjoints (primary block = R_i^T)."""
        N, nb = adc.shape[:2]
        return (adc.reshape(N * nb, 36) @ self._g_map).reshape(N, nb, 3) * self.bodies.mass[:, None]

    def _reference_chunk(self, q: np.ndarray, v: np.ndarray, a: np.ndarray | None) -> tuple[np.ndarray, ...]:
        st = self.kin.motion(q, v)
        adc = inverse_adjoint6(self.kin.site_poses(st, self._table))
        JD = self.kin.adjoint_axes(adc, st, self._table)
        N, nb = JD.shape[:2]
        V = (JD[..., :self.n].reshape(N, nb * 6, self.n) @ v[:, :, None]).reshape(N, nb, 6)
        weight_body = self._weight_in_bodies(adc)
        return assemble_terms(JD, V, weight_body, self.bodies, v, a)

    def _reference_terms(self, q: np.ndarray, v: np.ndarray, a: np.ndarray | None = None) -> DynamicsTerms:
        """M, C, g (, tau) by the direct form :func:`assemble_terms` on stacked per-body arrays (batches)."""
        (q, v, a), single = as_batch([("q", q, self.kin.nq), ("v", v, self.n), ("a", a, self.n)])
        out = unbatch(chunked(self._reference_chunk, [q, v, a], self.chunk), single)
        return DynamicsTerms(*out) if a is not None else DynamicsTerms(*out, tau=None)
