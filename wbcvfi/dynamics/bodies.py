"""Inertial parameters of the bodies of a Pinocchio model, the generalized inertia tensor Psi_i (5.6)
and the matrix S(omega, Psi) of (5.13).

Each body i is represented by a frame at its centre of mass, fixed to the body, in which its inertia
tensor I_i [kg m^2] about the CoM is constant, so Psi_i is constant. By default the frame's axes are
the principal axes of inertia (I_i diagonal, eigenvalues ascending, right-handed), which the thesis'
derivation allows (any body-fixed CoM frame) and which makes Psi_i diagonal and the products with it
cheap; ``principal=False`` keeps the joint frame's axes (the CoM sites of :mod:`wbcvfi.kinematics.batch`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from wbcvfi.dq import algebra as dqa
from wbcvfi.kinematics.batch import com_sites
from wbcvfi.kinematics.model import Site

__all__ = ["BodyInertias", "generalized_inertia", "skew", "s_omega_psi"]

_SKEW_IDX = np.array([[0, 3, 2], [3, 0, 1], [2, 1, 0]])
_SKEW_SIGN = np.array([[0.0, -1, 1], [1, 0, -1], [-1, 1, 0]])
# blkdiag(S(a), S(b)) from [0, a1, a2, a3, b1, b2, b3]
_SKEW6_IDX = np.zeros((6, 6), dtype=int)
_SKEW6_IDX[:3, :3] = _SKEW_IDX
_SKEW6_IDX[3:, 3:] = np.where(_SKEW_IDX > 0, _SKEW_IDX + 3, 0)
_SKEW6_SIGN = np.zeros((6, 6))
_SKEW6_SIGN[:3, :3] = _SKEW_SIGN
_SKEW6_SIGN[3:, 3:] = _SKEW_SIGN


def skew(a: np.ndarray) -> np.ndarray:
    """Cross-product matrix S(a) (..., 3, 3) of a (..., 3): S(a) b = a x b."""
    a = np.asarray(a, dtype=float)
    padded = np.concatenate([np.zeros(a.shape[:-1] + (1,)), a], axis=-1)
    return padded[..., _SKEW_IDX] * _SKEW_SIGN


def generalized_inertia(inertia: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """Psi_i = blkdiag(I_i, m_i I3) (5.6): inertia (..., 3, 3) [kg m^2], mass (...) [kg] -> (..., 6, 6)."""
    inertia = np.asarray(inertia, dtype=float)
    mass = np.asarray(mass, dtype=float)
    out = np.zeros(inertia.shape[:-2] + (6, 6))
    out[..., :3, :3] = inertia
    out[..., 3:, 3:] = mass[..., None, None] * np.eye(3)
    return out


def s_omega_psi(omega: np.ndarray, inertia: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """S(omega, Psi) = blkdiag(-S(s), m S(omega)) with s = I omega (5.11), (5.13).

    omega (..., 3) [rad/s] is the body angular velocity in the CoM frame; inertia (..., 3, 3),
    mass (...). The result (..., 6, 6) is skew-symmetric, which gives property (5.21).
    """
    s = (inertia @ omega[..., None])[..., 0]
    packed = np.concatenate([np.zeros(omega.shape[:-1] + (1,)), -s, mass[..., None] * omega], axis=-1)
    return packed[..., _SKEW6_IDX] * _SKEW6_SIGN


@dataclass(frozen=True)
class BodyInertias:
    """Per-body inertial data of a model (nb bodies with non-zero mass).

    sites: CoM sites (joint id + placement); mass (nb,) [kg]; inertia (nb, 3, 3) [kg m^2] about
    the CoM in the CoM frame; psi (nb, 6, 6) = Psi_i (5.6); gravity (3,) [m/s^2] in the world frame
    (``model.gravity.linear``).
    """

    sites: list[Site]
    mass: np.ndarray
    inertia: np.ndarray
    psi: np.ndarray
    gravity: np.ndarray

    @classmethod
    def from_model(cls, model: pin.Model, *, principal: bool = True) -> "BodyInertias":
        """Collect the inertias of all bodies with non-zero mass (CoM frames on principal axes by default)."""
        sites = com_sites(model)
        mass = np.array([model.inertias[s.joint].mass for s in sites])
        inertia = np.array([np.asarray(model.inertias[s.joint].inertia) for s in sites]).reshape(-1, 3, 3)
        if principal:
            lam, U = np.linalg.eigh(inertia)
            U[:, :, 2] *= np.sign(np.linalg.det(U))[:, None]  # right-handed
            sites = [Site(s.name, s.joint, dqa.mul(s.placement, dqa.from_matrix(Uk))) for s, Uk in zip(sites, U)]
            inertia = lam[:, :, None] * np.eye(3)
        return cls(sites, mass, inertia, generalized_inertia(inertia, mass), np.array(model.gravity.linear, dtype=float))

    def __post_init__(self) -> None:
        d = np.diagonal(self.psi, axis1=-2, axis2=-1)
        diag = d[:, :, None].copy() if np.array_equal(self.psi, d[:, :, None] * np.eye(6)) else None
        object.__setattr__(self, "_psi_diagonal", diag)

    @property
    def psi_diagonal(self) -> np.ndarray | None:
        """diag(Psi_i) (nb, 6, 1) when every Psi_i is diagonal, else None."""
        return self._psi_diagonal  # type: ignore[attr-defined]

    @property
    def joints(self) -> np.ndarray:
        """Joint id of each body (nb,)."""
        return np.array([s.joint for s in self.sites], dtype=int)


class FixedBaseRoute:
    """What every dynamics route of a fixed-base model starts from: the model, its batched DQ kinematics,
    the bodies' CoM sites and inertias, the DOF ``n`` and the samples per vectorised block ``chunk``."""

    def __init__(self, model: pin.Model, *, chunk: int) -> None:
        from wbcvfi.kinematics.batch import BatchKinematics

        self.model = model
        self.kin = BatchKinematics(model)
        self.bodies = BodyInertias.from_model(model)
        self.n = self.kin.nv
        self.chunk = int(chunk)

    @staticmethod
    def with_torque(M: np.ndarray, C: np.ndarray, g: np.ndarray, v: np.ndarray,
                    a: np.ndarray | None) -> tuple[np.ndarray, ...]:
        """(M, C, g) and, when accelerations ``a`` are given, τ = M a + C v + g (5.20) appended."""
        if a is None:
            return M, C, g
        return M, C, g, (M @ a[..., None] + C @ v[..., None])[..., 0] + g

    def batched(self, fn: Any, q: np.ndarray, v: np.ndarray, a: np.ndarray | None) -> tuple[np.ndarray, ...]:
        """``fn(q, v, a)`` of (N, ·) blocks over a sample (n,) or a batch (N, n), chunk-wise; shapes as given."""
        from wbcvfi.dynamics._batching import as_batch, chunked, unbatch

        (q, v, a), single = as_batch([("q", q, self.kin.nq), ("v", v, self.n), ("a", a, self.n)])
        return unbatch(chunked(fn, [q, v, a], self.chunk), single)
