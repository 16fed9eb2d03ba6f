"""Task terms for the controllers: error, Jacobian, residual and second-order terms.

A task has an error e(q, t) (m rows) with ė = J q̇ + ρ (ρ: residual from a moving target) and,
at second order, ë = J q̈ + J̇ q̇ + ρ̇. The velocity QP (3.1) drives ė = -η e, the acceleration QP
(3.3) drives ë = -k_d ė - k_p e.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wbcvfi.dq import algebra as dqa
from wbcvfi.errors import ShapeError
from wbcvfi.kinematics import Kinematics, SiteSpec, translation_jacobian, translation_jacobian_derivative
from wbcvfi.vfi.types import DistanceTerms

__all__ = ["TaskTerms", "position_task", "pose_task", "distance_task"]


@dataclass
class TaskTerms:
    """Error e (m,), Jacobian J (m, n), residual rho (m,), optional J̇ q̇ (m,) and ρ̇ (m,); a name."""

    e: np.ndarray
    J: np.ndarray
    rho: np.ndarray | None = None
    Jdot_qdot: np.ndarray | None = None
    rho_dot: np.ndarray | None = None
    name: str = "task"

    def __post_init__(self) -> None:
        self.e = np.atleast_1d(np.asarray(self.e, dtype=float))
        self.J = np.asarray(self.J, dtype=float).reshape(self.e.shape[0], -1)
        m = self.e.shape[0]
        self.rho = np.zeros(m) if self.rho is None else np.asarray(self.rho, dtype=float).reshape(m)
        if self.Jdot_qdot is not None:
            self.Jdot_qdot = np.asarray(self.Jdot_qdot, dtype=float).reshape(m)
        self.rho_dot = np.zeros(m) if self.rho_dot is None else np.asarray(self.rho_dot, dtype=float).reshape(m)
        if not math.isfinite(np.vdot(self.e, self.e) + np.vdot(self.J, self.J) + np.vdot(self.rho, self.rho)):  # exact if not
            for k, a in (("e", self.e), ("J", self.J), ("rho", self.rho)):
                if not np.all(np.isfinite(a)):
                    raise ShapeError(f"task {self.name!r}: {k} contains NaN or inf")

    @property
    def n(self) -> int:
        return self.J.shape[1]

    def error_rate(self, v: np.ndarray) -> np.ndarray:
        """ė = J q̇ + ρ."""
        return self.J @ v + self.rho

    def need_second_order(self) -> np.ndarray:
        if self.Jdot_qdot is None:
            raise ShapeError(f"task {self.name!r} has no second-order terms (J̇ q̇): build it with velocities")
        return self.Jdot_qdot


def position_task(
    kin: Kinematics,
    site: SiteSpec,
    target: np.ndarray,
    *,
    target_velocity: np.ndarray | None = None,
    target_acceleration: np.ndarray | None = None,
    second_order: bool = False,
) -> TaskTerms:
    """e = p(q) - p_d(t) (3,) [m] of a site; J = rows x, y, z of the translation Jacobian (3.8-style)."""
    pd = np.asarray(target, dtype=float).reshape(3)
    vd = np.zeros(3) if target_velocity is None else np.asarray(target_velocity, dtype=float).reshape(3)
    ad = np.zeros(3) if target_acceleration is None else np.asarray(target_acceleration, dtype=float).reshape(3)
    if second_order:
        x, J, xd, Jd = kin.pose_jacobian_derivatives(site)
        Jt = translation_jacobian(x, J)[1:]
        jdq = translation_jacobian_derivative(x, J, xd, Jd)[1:] @ kin.v
    else:
        x, J = kin.pose_jacobians(site)
        Jt, jdq = translation_jacobian(x, J)[1:], None
    p = dqa.translation(x)[1:]
    return TaskTerms(p - pd, Jt, -vd, jdq, -ad, name=f"position:{getattr(site, 'name', site)}")


def pose_task(kin: Kinematics, site: SiteSpec, target: np.ndarray, *, second_order: bool = False) -> TaskTerms:
    """e = vec8(x - x_d) (8,) of a site with a constant desired unit DQ pose x_d; J = J_x."""
    xd_ = dqa.check_unit(target, "pose target")
    if second_order:
        x, J, xdot, Jd = kin.pose_jacobian_derivatives(site)
        return TaskTerms(x - xd_, J, None, Jd @ kin.v, None, name=f"pose:{getattr(site, 'name', site)}")
    x, J = kin.pose_jacobians(site)
    return TaskTerms(x - xd_, J, name=f"pose:{getattr(site, 'name', site)}")


def distance_task(terms: DistanceTerms, target: float | np.ndarray = 0.0, *, name: str | None = None) -> TaskTerms:
    """Drive distance functions to ``target``: e = d - target (e.g. the hand-table point-plane distance)."""
    return TaskTerms(
        terms.d - np.asarray(target, dtype=float),
        terms.J,
        terms.zeta,
        terms.Jdot_qdot,
        terms.zeta_dot,
        name=name or ",".join(terms.names),
    )
