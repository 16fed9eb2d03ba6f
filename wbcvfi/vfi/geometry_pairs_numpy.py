"""The numpy rows of :class:`~wbcvfi.vfi.geometry_pairs.CollisionPairs` (``compiled=False``): the oracle.

The same rows as :mod:`wbcvfi.vfi.geometry_compiled` / :mod:`wbcvfi.vfi.geometry_compiled_rows`, from the numpy
modules — the polytope features of :mod:`wbcvfi.vfi.geometry_features`, the contact rows of
:mod:`wbcvfi.vfi.geometry_rows`, the witness points' Jacobians from the numpy
:class:`~wbcvfi.kinematics.Kinematics` (or the compiled ``point_kinematics`` hook) — checked against closed forms
and central finite differences in ``tests/test_vfi_geometry.py`` and ``tests/test_coal_properties.py``, and
against the compiled path in ``tests/test_coal_compiled.py``. The formulas are derived in the module docstring
of :mod:`wbcvfi.vfi.geometry_pairs`.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np

from wbcvfi.dq import algebra as dqa
from wbcvfi.dq.quaternion import qconj, qmul
from wbcvfi.kinematics import Kinematics, Site, translation_jacobian, translation_jacobian_derivative
from wbcvfi.vfi.geometry_features import curvature_terms
from wbcvfi.vfi.types import DistanceTerms

__all__ = ["numpy_query", "numpy_rows", "fill_skipped"]

#: d offset (m) of an unused contact row (J = 0): it can never bind, and never reads below the pair's d.
_UNUSED_ROW_OFFSET = 1.0
#: A contact row whose Jacobian differs from its witness row's by at most this (m/rad) is left unused.
_SAME_ROW_TOL = 1e-6


def numpy_rows(pairs: Any, kin: Kinematics, t: float, second_order: bool, within: float | None, R: np.ndarray,
               pos: np.ndarray, d: np.ndarray, n: np.ndarray, active: np.ndarray | None, w: Any) -> DistanceTerms:
    """The rows of :meth:`CollisionPairs.distance_terms` from coal's results with the numpy modules (the test
    oracle of :mod:`wbcvfi.vfi.geometry_compiled`; ``CollisionPairs(..., compiled=False)``)."""
    nv, k, nr = kin.nv, len(pairs.pairs), len(pairs.names)
    feats = _features(pairs, w, R, pos, active) if second_order and pairs.second_order == "curvature" else None
    c1, c2 = (w.p1, w.p2) if feats is None else (feats["c1"], feats["c2"])
    # rows: the k witness rows, then the contact rows (unused ones stay inactive)
    ok = np.r_[np.ones(k, bool) if active is None else active, np.zeros(nr - k, bool)]
    P = np.zeros((nr, 2, 3))
    P[:k, 0], P[:k, 1] = c1, c2
    d_row = np.r_[d, d[pairs.row_pair[k:]] + _UNUSED_ROW_OFFSET]
    plane_side = np.full(nr, -1)
    pairs.last_contacts = []
    limit = pairs.contact_within if within is None else within  # the rows' influence zone when known
    near = np.array([i for i in pairs._slot_of if (active is None or active[i]) and d[i] < limit], int)
    for i in pairs._contact.screen(near, R, pos, n):
        first = pairs._slot_of[int(i)]
        for j, vr in enumerate(pairs._contact.select(i, R, pos, w.p1[i], w.p2[i], n[i])):
            r = first + j
            P[r] = vr.point
            d_row[r], plane_side[r], ok[r] = d[i] + vr.gap, 1 - vr.vertex_side, True
            pairs.last_contacts.append((r, vr))
    pairs.last_active = ok
    pair = pairs.row_pair
    n_row, joints = n[pair], pairs._joint[pair]
    robot = (joints > 0) & ok[:, None]
    J = np.zeros((nr, 2, 3, nv))
    v_pts, a_pts, omega = np.zeros((nr, 2, 3)), np.zeros((nr, 2, 3)), np.zeros((nr, 2, 3))
    if robot.any() and pairs.point_kinematics is not None:  # compiled witness-point jets (same formulas)
        jets, om = pairs.point_kinematics(kin.q, kin.v if second_order else None, P[robot], joints[robot])
        J[robot] = jets[:, :, 3:]
        if second_order:
            v_pts[robot], a_pts[robot], omega[robot] = jets[:, :, 1], jets[:, :, 2], om
    elif robot.any():
        sites = _sites(pairs, kin, P[robot], joints[robot])
        if second_order:
            x, Jx, xd, Jxd = kin.pose_jacobian_derivatives(sites)
            J[robot] = translation_jacobian(x, Jx)[:, 1:, :]
            a_pts[robot] = translation_jacobian_derivative(x, Jx, xd, Jxd)[:, 1:, :] @ kin.v
            v_pts[robot] = J[robot] @ kin.v
            omega[robot] = kin.site_twists(sites)[:, 1:4]
        else:
            x, Jx = kin.pose_jacobians(sites)
            J[robot] = translation_jacobian(x, Jx)[:, 1:, :]
    env_v, env_a = _environment_motion(pairs, t, P[:, 1], omega, np.where(ok, pairs._env_of_pair[pair], -1))
    Jd = np.einsum("ki,kin->kn", n_row, J[:, 1] - J[:, 0])
    if nr > k:  # a contact row moving like its witness row adds nothing (and degrades the QP)
        same = np.flatnonzero(ok[k:] & (np.abs(Jd[k:] - Jd[pair[k:]]).max(axis=1) <= _SAME_ROW_TOL)) + k
        pairs.last_contacts = [(r, vr) for r, vr in pairs.last_contacts if r not in set(same.tolist())]
        ok[same], Jd[same], d_row[same], plane_side[same] = False, 0.0, d[pair[same]] + _UNUSED_ROW_OFFSET, -1
        J[same] = 0.0
        v_pts[same], a_pts[same] = 0.0, 0.0
    env_v[~ok], env_a[~ok] = 0.0, 0.0
    zeta = np.sum(n_row * env_v, axis=1)
    if not second_order:
        return DistanceTerms(d_row, Jd, zeta, names=pairs.names)
    acc = np.sum(n_row * (a_pts[:, 1] - a_pts[:, 0]), axis=1)
    zeta_dot = np.sum(n_row * env_a, axis=1)
    u_robot = v_pts[:, 1] - v_pts[:, 0]
    omega_robot = omega.copy()
    omega_robot[pairs._env_of_pair[pair] >= 0, 1] = 0.0  # environment side at rest
    if feats is not None:
        kappa = partial(curvature_terms, n, feats["D"], T1=feats["T1"], T2=feats["T2"], face1=feats["face1"],
                        face2=feats["face2"], known=feats["known"])
        k_static = kappa(u_robot[:k], omega_robot[:k, 0], omega_robot[:k, 1])[0]
        acc[:k] += k_static
        if pairs._moving_env:  # the part of κ due to the environment's motion is a residual
            zeta_dot[:k] += kappa(u_robot[:k] + env_v[:k], omega[:k, 0], omega[:k, 1])[0] - k_static
        pairs.last_features = feats["kinds"]
    # contact rows: d̈_v = nᵀ(A2 − A1) + 2 (ω_B × n)ᵀ (V2 − V1) at the vertex (geometry_rows)
    cr = np.flatnonzero(plane_side >= 0)
    if cr.size:
        om_b = omega_robot[cr, plane_side[cr]]
        k_static = 2.0 * np.sum(np.cross(om_b, n_row[cr]) * u_robot[cr], axis=1)
        acc[cr] += k_static
        if pairs._moving_env:
            om_full = omega[cr, plane_side[cr]]
            k_full = 2.0 * np.sum(np.cross(om_full, n_row[cr]) * (u_robot[cr] + env_v[cr]), axis=1)
            zeta_dot[cr] += k_full - k_static
    inactive = ~ok
    acc[inactive], zeta_dot[inactive] = 0.0, 0.0
    return DistanceTerms(d_row, Jd, zeta, acc, zeta_dot, pairs.names)


def numpy_query(pairs: Any, data: Any, t: float, within: float | None, R: np.ndarray, pos: np.ndarray) -> tuple:
    """``CollisionPairs._query`` of the oracle (``compiled=False``): the numpy broad phase, coal's queries, the
    failure check; skipped pairs get the centre-line witnesses. Returns (R, pos, d, p1, n, active)."""
    m = pairs._model
    active = lb = None
    if within is not None:
        lb = pairs._broad.lower_bounds(R, pos)
        active = ~(lb > within)
    exact = pairs.skipped_distance == "exact"
    d, p1, n = m.compute(data, t, None if exact else active, placed=True)
    read = pairs._all_pairs if active is None or exact else active
    failed = pairs._failures(d, p1, n, read, read if active is None else active, lb)
    if active is not None and not exact and not active.all():
        fill_skipped(pairs, ~active, lb, R, pos, d, p1, n)
    measured = read & ~failed  # pairs with coal's exact distance
    pairs.last_exact = None if measured.all() else measured
    pairs._set_last(p1, d, n)
    return R, pos, d, p1, n, active


def fill_skipped(pairs: Any, skip: np.ndarray, lb: np.ndarray, R: np.ndarray, pos: np.ndarray, d: np.ndarray,
                  p1: np.ndarray, n: np.ndarray) -> None:
    """Witnesses of broad-phase-skipped pairs: d = lower bound, n along the sphere centres."""
    g = pairs._model.pair_geoms[skip]
    c = np.einsum("gij,gj->gi", R, pairs._broad.centre) + pos
    u = c[g[:, 1]] - c[g[:, 0]]
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-300)
    d[skip] = lb[skip]
    n[skip] = u
    p1[skip] = c[g[:, 0]] + pairs._broad.radius[g[:, 0], None] * u


def _sites(pairs: Any, kin: Kinematics, points: np.ndarray, joints: np.ndarray) -> list[Site]:
    """Body-fixed sites at world ``points`` (s, 3) on ``joints`` (s,)."""
    X = kin.joint_poses()[joints]
    r = X[:, :4]
    rel = np.zeros((len(points), 4))
    rel[:, 1:] = points
    rel = rel - dqa.translation(X)
    local = qmul(qmul(qconj(r), rel), r)[:, 1:]
    placements = dqa.from_translation(local)
    return [Site("coal-witness", int(j), placements[i]) for i, j in enumerate(joints)]


def _environment_motion(pairs: Any, t: float, points: np.ndarray, omega: np.ndarray,
                        env_of_row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Velocities/accelerations (rows, 3) of the environment side's material points at ``points``
    (environment index per row in ``env_of_row``, −1: none); fills ω of side 2."""
    k = len(points)
    v, a = np.zeros((k, 3)), np.zeros((k, 3))
    for e, shape in enumerate(pairs.environment):
        rows = np.flatnonzero(env_of_row == e)
        if rows.size == 0 or not shape.moving:
            continue
        v[rows], a[rows], om = shape.motion(t, points[rows])
        omega[rows, 1] = om
    return v, a


def _features(pairs: Any, w: Any, R: np.ndarray, p: np.ndarray, active: np.ndarray | None = None) -> dict[str, Any]:
    """Local features of both sides of every (``active``) pair (see :mod:`wbcvfi.vfi.geometry_features`)."""
    f1, f2 = pairs._features_of.features(R, p, w.p1, w.p2, w.n, active)
    return {"c1": f1.core, "c2": f2.core, "T1": f1.T, "T2": f2.T, "D": w.d + f1.rho + f2.rho,
            "face1": f1.face, "face2": f2.face, "known": f1.known & f2.known,
            "kinds": list(zip(f1.kind, f2.kind))}
