"""coal's geometry placements from the compiled DQ forward pass, written straight into ``GeometryData.oMg``.

``pinocchio.updateGeometryPlacements`` needs Pinocchio's own forward pass (``data.oMi``), a second pass over the
robot per control step besides the compiled one (:func:`~wbcvfi.kinematics.compiled.forward_pass`, whose joint
poses x_j the rows read anyway). Here the compiled pass's x_j give the placements, in the form Pinocchio uses
(oMg = oMi[j] · M_g): for geometry g on joint j with object placement M_g = (R_g, p_g) (constant for the robot's
geometries; a moving shape's set once per t, :meth:`~wbcvfi.vfi.geometry_model.PairModel.place_moving`),

    (R_j, p_j) = the rotation matrix and translation of x_j (:func:`~wbcvfi.kinematics.compiled.pose_matrix`),
    R = R_j R_g,   p = R_j p_g + p_j,      and on joint 0 (the world) (R, p) = (R_g, p_g) exactly.

Written through the zero-copy view of ``oMg`` (:func:`~wbcvfi.vfi.geometry_raw.placement_view`: rotation
column-major, then the translation) and into R (g, 3, 3), pos (g, 3) for the rows. They equal Pinocchio's to
rounding (~1e-15; ``tests/test_step_placements.py``).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from wbcvfi.address_table import JIT_NO_REFCOUNT
from wbcvfi.kinematics.compiled import forward_pass_into, pose_entries
from wbcvfi.vfi.compiled_world import sinusoid_point

__all__ = ["compiled_placements", "forward_placements", "place_geometries", "place_point", "place_sinusoid"]

_JIT = {"cache": True, "nogil": True}


@numba.njit(**JIT_NO_REFCOUNT)
def place_geometries(X, geom_joint, local, raw, R, pos):  # noqa: ANN001, ANN201
    """Placements of the geometries (see the module docstring) from the joint poses X (nj, 8) (unit DQs), the
    parent joints ``geom_joint`` (g,) and the object placements ``local`` (g, 12) into the view ``raw`` (g, 12)
    and R (g, 3, 3), pos (g, 3) [m]. Allocates nothing (the joint's pose as scalars,
    :func:`~wbcvfi.kinematics.compiled.pose_entries`; no reference counting)."""
    for i in range(geom_joint.shape[0]):
        j = geom_joint[i]
        M = local[i]
        if j == 0:
            for c in range(3):
                for r in range(3):
                    R[i, r, c] = M[3 * c + r]
                pos[i, c] = M[9 + c]
        else:
            e = pose_entries(X[j])
            for r in range(3):
                a0, a1, a2 = e[3 * r], e[3 * r + 1], e[3 * r + 2]
                for c in range(3):
                    R[i, r, c] = a0 * M[3 * c] + a1 * M[3 * c + 1] + a2 * M[3 * c + 2]
                pos[i, r] = a0 * M[9] + a1 * M[10] + a2 * M[11] + e[9 + r]
        out = raw[i]
        for c in range(3):
            for r in range(3):
                out[3 * c + r] = R[i, r, c]
            out[9 + c] = pos[i, c]


@numba.njit(**JIT_NO_REFCOUNT)
def forward_placements(forward, q, v, parent, jtype, qidx, vidx, jnv, basis, S_local, X, axes, T, Tdot,
                       geom_joint, local, raw, R, pos, W):  # noqa: ANN001, ANN201, PLR0913
    """The compiled forward pass at (q, v) into X, axes, T, Tdot if ``forward`` (else X is already at q;
    :func:`~wbcvfi.kinematics.compiled.forward_pass_into` with the caller's scratch W (5, 8), overwritten), then
    :func:`place_geometries`. Allocates nothing (no reference counting)."""
    if forward:
        forward_pass_into(q, v, parent, jtype, qidx, vidx, jnv, basis, S_local, X, axes, T, Tdot, W)
    place_geometries(X, geom_joint, local, raw, R, pos)


@numba.njit(**JIT_NO_REFCOUNT)
def place_point(value, dot, ddot, e, gid, env_u, local, view):  # noqa: ANN001, ANN201
    """A translating point shape at one time from its state (value, ṗ, p̈: pure quaternions (4,) [m, m/s, m/s²]):
    its velocity and acceleration into ``env_u[e]`` (2, 3) and its position into its object placement, the row
    ``local[gid]`` (12,) and the placement view ``view`` (12,) (translation entries 9:12; the rotation, the
    identity, stays as written: :meth:`~wbcvfi.vfi.geometry_model.PairModel.place_moving`). Allocates nothing (no
    reference counting)."""
    for a in range(3):
        env_u[e, 0, a] = dot[1 + a]
        env_u[e, 1, a] = ddot[1 + a]
        local[gid, 9 + a] = value[1 + a]
        view[9 + a] = value[1 + a]


@numba.njit(**JIT_NO_REFCOUNT)
def place_sinusoid(t, par, e, gid, env_u, local, view):  # noqa: ANN001, ANN201
    """:func:`place_point` of the §4.1 point at time t [s] computed in the call from its parameters par (9,)
    (:func:`~wbcvfi.vfi.compiled_world.sinusoid_point`: the values of ``SinusoidalLinearObstacle.state(t)``, bit for
    bit), without its state's arrays. Returns False, writing nothing, if t or the state is not finite (the caller
    then reads ``state(t)``)."""
    ok, px, py, pz, vx, vy, vz, ux, uy, uz = sinusoid_point(t, par)
    if not ok:
        return False
    env_u[e, 0, 0], env_u[e, 0, 1], env_u[e, 0, 2] = vx, vy, vz
    env_u[e, 1, 0], env_u[e, 1, 1], env_u[e, 1, 2] = ux, uy, uz
    local[gid, 9], local[gid, 10], local[gid, 11] = px, py, pz
    view[9], view[10], view[11] = px, py, pz
    return True


def compiled_placements(m: Any, pk: Any, q: np.ndarray, v: np.ndarray | None,
                        t: float) -> tuple[np.ndarray, np.ndarray]:
    """The placements of :class:`~wbcvfi.vfi.geometry_model.PairModel` ``m`` (its checked view) at q (nq,) and
    time t [s] from the pass of ``pk`` (:class:`~wbcvfi.vfi.compiled.PointKinematics`; run at (q, v) unless it holds
    this q: the joint poses depend on q only); returns (R (g, 3, 3), pos (g, 3) [m]), fresh."""
    cs = pk._cs
    if cs.key is None or cs.key[0] != q.tobytes():
        pk.forward(q, v)
    m.place_moving(t)
    g = len(m.geom_joint)
    R, pos = np.empty((g, 3, 3)), np.empty((g, 3))
    place_geometries(cs.X, m.geom_joint, m.local, m._raw_oMg, R, pos)
    return R, pos
