"""The numpy oracle of the multi-contact items (thesis §4.4–§4.5, §5.2): the same rows as
:mod:`wbcvfi.engine.contacts_compiled` computed on the numpy :class:`~wbcvfi.kinematics.Kinematics` (DQ pose
Jacobians and their derivatives, :mod:`wbcvfi.kinematics.jacobians`), written apart from the compiled jets.

Used by the tests and by :class:`~wbcvfi.engine.oracle.NumpyOracle` (inside
:func:`~wbcvfi.engine.contacts_compiled.numpy_path`); the engine runs the compiled path.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from wbcvfi.control.controllers import Equality
from wbcvfi.control.tasks import TaskTerms
from wbcvfi.dq import algebra as dqa
from wbcvfi.dq.primitives import plane_from_pose
from wbcvfi.dq.quaternion import qlog_unit
from wbcvfi.engine.contacts_compiled import baumgarte, row_space_equality
from wbcvfi.kinematics import Kinematics
from wbcvfi.kinematics.jacobians import (
    translation_jacobian, translation_jacobian_derivative, twist_jacobian, twist_jacobian_derivative,
)
from wbcvfi.vfi.plane_task import plane_task
from wbcvfi.vfi.types import DistanceTerms

__all__ = ["com_terms", "fixed_frame_equality", "plane_task_terms", "pose_error", "sliding_plane_equality"]


def com_terms(kin: Kinematics, verts: Sequence[Any], margin: float, name: str,
              second_order: bool = False) -> DistanceTerms:
    """Signed distances [m] of the CoM ground projection c to the hull edges (``verts``: fixed points (3,) and
    :class:`Site` objects, counter-clockwise), shrunk by ``margin`` (≥ 0 inside), with the edges' own motion in
    the Jacobian (4.62) (a sliding hand moves its edges).

    Edge a → b (counter-clockwise), e = b − a, w = c − a, L = ||e||, f = e × w = e_x w_y − e_y w_x:

        d = f / L − margin,   ∂d/∂c = n = S e / L (inward normal),
        ∂d/∂b = ((w_y, −w_x) − (d + margin) e / L) / L,   ∂d/∂a = −∂d/∂b − n,
        J_d = ∂d/∂c J_c,xy + ∂d/∂a J_a,xy + ∂d/∂b J_b,xy (fixed corners: J = 0).            (4.62)

    Second order (``second_order``, after ``kin.update(q, v)``; the thesis's rows are first order):
    d̈ = J_d q̈ + J̇_d q̇ with J̇_d q̇ = d̈ at q̈ = 0. With ȧ = J_a q̇ and the drift ä₀ = J̇_a q̇ (likewise
    b, c; ė = ḃ − ȧ, ẇ = ċ − ȧ, ë₀ = b̈₀ − ä₀, ẅ₀ = c̈₀ − ä₀):

        ḟ = ė × w + e × ẇ,            f̈₀ = ë₀ × w + 2 ė × ẇ + e × ẅ₀,
        L̇ = e·ė / L,                 L̈₀ = (ė·ė + e·ë₀) / L − (e·ė)² / L³,
        J̇_d q̇ = f̈₀ / L − 2 ḟ L̇ / L² − f L̈₀ / L² + 2 f L̇² / L³.                          (4.62')

    ζ = ζ̇ = 0: the edges move only with q (their motion is in J and J̇).
    """
    m, n = len(verts), kin.nv
    P, J = np.zeros((m, 2)), np.zeros((m, 2, n))
    A0 = np.zeros((m, 2))  # the vertices' drift accelerations J̇ q̇ (second order)
    sites = [i for i, v in enumerate(verts) if hasattr(v, "placement")]
    for i in set(range(m)) - set(sites):
        P[i] = np.asarray(verts[i], dtype=float)[:2]
    if sites:
        if second_order:
            x, Jx, xd, Jxd = kin.pose_jacobian_derivatives([verts[i] for i in sites])
            A0[sites] = translation_jacobian_derivative(x, Jx, xd, Jxd)[:, 1:3, :] @ kin.v
        else:
            x, Jx = kin.pose_jacobians([verts[i] for i in sites])
        P[sites] = dqa.translation(x)[:, 1:3]
        J[sites] = translation_jacobian(x, Jx)[:, 1:3, :]
    com, Jc = kin.com_jacobian()
    c, Jc = com[:2], Jc[:2]
    a, b = P, np.roll(P, -1, axis=0)
    Ja, Jb = J, np.roll(J, -1, axis=0)
    e, w = b - a, c[None, :] - a
    L = np.linalg.norm(e, axis=1)
    f = _cross2(e, w)
    d = f / L
    nrm = np.column_stack([-e[:, 1], e[:, 0]]) / L[:, None]
    db = (np.column_stack([w[:, 1], -w[:, 0]]) - d[:, None] * e / L[:, None]) / L[:, None]
    da = -db - nrm
    Jd = nrm @ Jc + np.einsum("ki,kin->kn", da, Ja) + np.einsum("ki,kin->kn", db, Jb)
    names = [f"{name}[{i}]" for i in range(m)]
    if not second_order:
        return DistanceTerms(d - margin, Jd, np.zeros(m), names=names)
    v = kin.v
    va = J @ v
    ve, vw = np.roll(va, -1, axis=0) - va, (Jc @ v)[None, :] - va
    ae, aw = np.roll(A0, -1, axis=0) - A0, (kin.com_jacobian_derivative()[:2] @ v)[None, :] - A0
    f_dot = _cross2(ve, w) + _cross2(e, vw)
    f_dd = _cross2(ae, w) + 2.0 * _cross2(ve, vw) + _cross2(e, aw)
    ee = np.sum(e * ve, axis=1)
    L_dot = ee / L
    L_dd = (np.sum(ve * ve, axis=1) + np.sum(e * ae, axis=1)) / L - ee ** 2 / L ** 3
    acc = f_dd / L - 2.0 * f_dot * L_dot / L ** 2 - f * L_dd / L ** 2 + 2.0 * f * L_dot ** 2 / L ** 3  # (4.62')
    return DistanceTerms(d - margin, Jd, np.zeros(m), acc, np.zeros(m), names)


def _cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise 2-D cross product a_x b_y − a_y b_x of (m, 2) arrays."""
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]


def plane_task_terms(kin: Kinematics, frame: Any, axis: str, target: np.ndarray, name: str = "task",
                     second_order: bool = False) -> TaskTerms:
    """The plane-plane contact task (4.55): e = compact rows of π(q) − π_d, J = J_π (J̇_π q̇ at second order)."""
    t = plane_task(kin, frame, target, axis=axis, name=name, second_order=second_order)
    return TaskTerms(t.d, t.J, None, t.Jdot_qdot, None, name=name)


def pose_error(x: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """[φ; Rᵀ(p − p_ref)] (6,) [rad, m] of a unit DQ pose x against ``reference``: φ the rotation vector of
    r_ref* r, R the rotation of x; to first order its rate is the body twist [ω; v] of (5.2)."""
    err = dqa.mul(dqa.conj(reference), x)  # the pose error, seen from the reference frame
    phi = 2.0 * qlog_unit(err[:4] * np.sign(err[0] if err[0] != 0 else 1.0))[1:]
    p_err = dqa.translation(x)[1:] - dqa.translation(reference)[1:]
    R = dqa.to_matrix(x)[:3, :3]
    return np.concatenate([phi, R.T @ p_err])


def fixed_frame_equality(kin: Kinematics, frame: Any, name: str, reference: np.ndarray | None = None,
                         gain: float = 0.0, second_order: bool = False) -> Equality:
    """J_ξ u = b (6 rows), the frame's body twist [ω; v] zero ((4.58)–(4.60)) from the DQ twist Jacobian (5.2)
    (see :func:`wbcvfi.engine.contacts.fixed_frame_equality`)."""
    e = np.zeros(6)
    if second_order:
        x, J, xd, Jd = kin.pose_jacobian_derivatives(frame)
    else:
        x, J = kin.pose_jacobians(frame)
    if reference is not None and gain > 0:
        e = pose_error(x, reference)
    J_xi = twist_jacobian(x, J)
    if not second_order:
        return Equality(J_xi, -gain * e, name)
    return Equality(J_xi, baumgarte(J_xi, twist_jacobian_derivative(x, J, xd, Jd) @ kin.v, kin.v, e, gain), name)


def sliding_plane_equality(kin: Kinematics, frame: Any, axis: str, name: str, reference: np.ndarray | None = None,
                           gain: float = 0.0, second_order: bool = False) -> Equality:
    """J_π u = b (4.61) on the frame's plane from the DQ plane Jacobian (see
    :func:`wbcvfi.engine.contacts.sliding_plane_equality`)."""
    t = plane_task(kin, frame, plane_from_pose(kin.poses(frame), axis) if reference is None else reference,
                   axis=axis, second_order=second_order)
    e = t.d if (reference is not None and gain > 0) else np.zeros(t.d.shape[0])
    return row_space_equality(t.J, t.Jdot_qdot, kin.v, e, gain, second_order, name)
