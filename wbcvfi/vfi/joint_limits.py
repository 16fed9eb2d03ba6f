"""Joint limits: line-angle cones (thesis §4.2, Fig. 4.5 right, Fig. 4.6) and plain joint-space bounds ((3.3)-(3.4)).

Line-angle cones (Fig. 4.6). For a revolute joint i with unit axis u (joint frame), limits
[q_lo, q_hi], mid-range q_m = (q_lo + q_hi)/2 and half-range φ_safe = (q_hi - q_lo)/2:

- the *child* line l_z has direction w, a fixed unit vector ⊥ u in joint frame i ("a line along the
  link attached to the joint"): l_z = R_i(q) w;
- the *reference* line l is fixed to the joint's parent frame: the direction w takes when
  q_i = q_m ("a static line perpendicular to the joint axis in the middle of its range"; the thesis
  calls it static because it does not move with q_i — on a chain it moves with the parent body).

Both are rotated alike by the joints above i, and R_i(q) w = R_parent M_i exp(u q_i) w, so the angle
between them is exactly φ = |q_i - q_m| (for |q_i - q_m| ≤ π), and

    f = ||l_z - l||² = 2 - 2 cos(q_i - q_m),   f ≤ f_safe = 2 - 2 cos φ_safe  ⇔  q_lo ≤ q_i ≤ q_hi.

The bound is crossed exactly where the joint crosses its limit. Ranges ≥ 2π cannot be expressed
by a cone (Fig. 4.6: the widest is φ_safe = π, i.e. -π ≤ φ ≤ π) and are skipped, as are
non-revolute joints and joints without finite limits. The rows are margins f_safe - f (≥ 0 within
the limits), named ``joint_limit_<joint>``, computed in DQ algebra from the two sites' direction
Jacobians (J has one non-zero column, -2 sin(q_i - q_m), up to rounding).

Plain bounds. Position limits at velocity level, as a first-order VFI with gain η [1/s] on the
distances q - q_lo and q_hi - q: η (q_lo - q) ≤ q̇ ≤ η (q_hi - q), clipped to the velocity limits.
At acceleration level, the second-order version d̈ ≥ -η₁ ḋ - η₂ d (the SOVFI form (4.32)) on the same
distances, and the velocity-damping acceleration bounds (3.4) of the acceleration QP (3.3):

    γ_l = k (-1_n g(ẋ̃) - q̇),   γ_u = k (1_n g(ẋ̃) - q̇),   g(ẋ̃) = ||ẋ̃||² by default,

(the OCR of (3.4) is garbled; this reading gives γ_l = γ_u = -k q̇ when the task velocity is zero,
as the text below (3.4) states). All bounds are per velocity coordinate (nv,), ±inf where a
coordinate has no limit (e.g. a free-flyer).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from wbcvfi.dq import algebra as dqa
from wbcvfi.errors import ShapeError, UnknownNameError
from wbcvfi.kinematics import Kinematics, Site
from wbcvfi.vfi.angle import _angle_arrays, cone_bound
from wbcvfi.vfi.types import DistanceTerms

__all__ = [
    "JointCone",
    "joint_limit_cones",
    "joint_cone_sites",
    "scalar_joint_limits",
    "velocity_bounds",
    "position_acceleration_bounds",
    "acceleration_bounds",
]

_UNBOUNDED = 1e300  # Pinocchio marks "no limit" with ±DBL_MAX
_FULL_TURN = 2.0 * np.pi - 1e-9


@dataclass(frozen=True)
class JointCone:
    """The line pair of one joint-limit cone: ``child`` (on the joint) and ``reference`` (on its parent)
    sites, both using their z-axis, with half-angle ``phi_safe`` [rad] about mid-range ``q_mid`` [rad]."""

    joint: str
    joint_id: int
    idx_q: int
    idx_v: int
    child: Site
    reference: Site
    q_mid: float
    phi_safe: float


def _revolute_axis(model: pin.Model, data: pin.Data, jid: int) -> np.ndarray | None:
    """Unit rotation axis (3,) in the joint frame of a 1-DOF revolute joint, else ``None``."""
    jm = model.joints[jid]
    if jm.nq != 1 or jm.nv != 1:
        return None
    S = np.asarray(data.joints[jid].S).reshape(6, -1)[:, 0]
    if np.linalg.norm(S[:3]) > 1e-12 or abs(np.linalg.norm(S[3:]) - 1.0) > 1e-9:
        return None
    return S[3:].copy()


def _perpendicular_frame(u: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) with columns [u, w × u, w]: its z-axis w is a unit vector ⊥ u."""
    e = np.eye(3)[int(np.argmin(np.abs(u)))]
    w = e - (e @ u) * u
    w /= np.linalg.norm(w)
    return np.column_stack([u, np.cross(w, u), w])


def joint_cone_sites(model: pin.Model, *, joints: Sequence[str] | None = None) -> list[JointCone]:
    """The cone line pairs of Fig. 4.6 for ``joints`` (names; default: every eligible joint).

    Eligible: 1-DOF revolute, finite limits, range < 2π. A joint named explicitly that is not
    eligible raises :class:`UnknownNameError` listing the eligible ones.
    """
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    cones: dict[str, JointCone] = {}
    for jid in range(1, model.njoints):
        u = _revolute_axis(model, data, jid)
        if u is None:
            continue
        jm = model.joints[jid]
        lo, hi = float(model.lowerPositionLimit[jm.idx_q]), float(model.upperPositionLimit[jm.idx_q])
        if not (abs(lo) < _UNBOUNDED and abs(hi) < _UNBOUNDED and lo < hi and hi - lo < _FULL_TURN):
            continue
        q_mid, phi_safe = 0.5 * (lo + hi), 0.5 * (hi - lo)
        R_w = dqa.from_matrix(_perpendicular_frame(u))
        mid = dqa.mul(dqa.from_se3(model.jointPlacements[jid]), dqa.from_axis_angle(u, q_mid))
        name = model.names[jid]
        cones[name] = JointCone(
            name, jid, jm.idx_q, jm.idx_v,
            child=Site(f"joint_limit_child:{name}", jid, R_w),
            reference=Site(f"joint_limit_ref:{name}", int(model.parents[jid]), dqa.mul(mid, R_w)),
            q_mid=q_mid, phi_safe=phi_safe,
        )
    if joints is None:
        return list(cones.values())
    missing = [j for j in joints if j not in cones]
    if missing:
        raise UnknownNameError("joint with a representable limit cone", missing[0], cones, where="joint_limit_cones")
    return [cones[j] for j in joints]


def joint_limit_cones(
    kin: Kinematics,
    *,
    joints: Sequence[str] | None = None,
    cones: Sequence[JointCone] | None = None,
    second_order: bool = False,
) -> DistanceTerms:
    """Margins f_safe,i - ||l_z,i - l_i||² (≥ 0 within the limits) of the joint-limit cones (Fig. 4.6).

    ``cones`` (from :func:`joint_cone_sites`, to reuse across steps) overrides ``joints``.
    ``second_order`` needs ``kin.update(q, v)``. Rows ``joint_limit_<joint>``, dimensionless.
    """
    cones = list(cones) if cones is not None else joint_cone_sites(kin.model, joints=joints)
    if not cones:
        return DistanceTerms(np.zeros(0), np.zeros((0, kin.nv)), names=[])
    k = len(cones)
    sites, bound, names = _cone_constants(cones)
    # one batched evaluation: the child directions (rows :k) and the reference directions (rows k:)
    l, R, dot, R_dot = kin.primitive_rows(sites, "direction", "z", second_order=second_order)
    d, J, _, Jdq, zd = _angle_arrays(
        l[:k], R[:k], l[k:], Jb=R[k:], qdot=kin.v if second_order else None,
        adot=None if dot is None else dot[:k], Ja_dot=None if R_dot is None else R_dot[:k],
        bdot=None if dot is None else dot[k:], Jb_dot=None if R_dot is None else R_dot[k:],
        sign=-1.0, offset=bound,
    )  # the margins f_safe - f with all terms negated (upper_margin of line_angle_terms)
    return DistanceTerms(d, J, None, Jdq, zd, names)


_CONES: dict[tuple, tuple[tuple, list[Site], np.ndarray, list[str]]] = {}


def _cone_constants(cones: Sequence[JointCone]) -> tuple[list[Site], np.ndarray, list[str]]:
    """Sites (children, then references), bounds f_safe and row names of a cone list (cached by identity)."""
    key = tuple(map(id, cones))
    hit = _CONES.get(key)
    if hit is None:
        items = tuple(cones)
        sites = [c.child for c in items] + [c.reference for c in items]
        hit = (items, sites, cone_bound([c.phi_safe for c in items]), [f"joint_limit_{c.joint}" for c in items])
        if len(_CONES) > 256:
            _CONES.clear()
        _CONES[key] = hit
    return hit[1], hit[2], hit[3]


# ------------------------------------------------------------------------------------ plain bounds
_LIMITS: dict[int, tuple[Any, tuple]] = {}  # id(model) -> (model, tables): built once per model


def scalar_joint_limits(model: pin.Model) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Position limits per velocity coordinate: (idx_q (m,), idx_v (m,), lower (nv,), upper (nv,)).

    Only 1-DOF joints with nq == nv == 1 (revolute, prismatic) map a velocity coordinate to one
    configuration coordinate; the others (free-flyer, spherical, ...) get ±inf. ±DBL_MAX → ±inf.
    Built once per model (the arrays are read-only; a model whose limits change needs a new model).
    """
    hit = _LIMITS.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1]
    out = _scalar_joint_limits(model)
    for a in out:
        a.flags.writeable = False
    _LIMITS[id(model)] = (model, out)
    return out


def _scalar_joint_limits(model: pin.Model) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    lo, hi = np.full(model.nv, -np.inf), np.full(model.nv, np.inf)
    iq, iv = [], []
    for jid in range(1, model.njoints):
        jm = model.joints[jid]
        if jm.nq == 1 and jm.nv == 1:
            iq.append(jm.idx_q)
            iv.append(jm.idx_v)
    iq_a, iv_a = np.array(iq, dtype=int), np.array(iv, dtype=int)
    for arr, lim in ((lo, model.lowerPositionLimit), (hi, model.upperPositionLimit)):
        vals = np.asarray(lim, dtype=float)[iq_a]
        arr[iv_a] = np.where(np.abs(vals) < _UNBOUNDED, vals, arr[iv_a])
    return iq_a, iv_a, lo, hi


def _velocity_limit(model: pin.Model) -> np.ndarray:
    vmax = np.asarray(model.velocityLimit, dtype=float).copy()
    vmax[~(np.abs(vmax) < _UNBOUNDED) | (vmax <= 0.0)] = np.inf
    return vmax


def _distances(model: pin.Model, q: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """(q - q_lo - margin, q_hi - margin - q) per velocity coordinate (nv,), +inf where unbounded."""
    q = np.asarray(q, dtype=float)
    if q.shape != (model.nq,):
        raise ShapeError(f"q must have shape ({model.nq},), got {q.shape}")
    iq, iv, lo, hi = scalar_joint_limits(model)
    qv = np.zeros(model.nv)
    qv[iv] = q[iq]
    with np.errstate(invalid="ignore"):
        return qv - lo - margin, hi - margin - qv


def velocity_bounds(
    model: pin.Model, q: np.ndarray, *, gain: float, margin: float = 0.0, use_velocity_limits: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Box (lower, upper) (nv,) on q̇ [rad/s or m/s] from position limits, as a first-order VFI.

    η (q_lo + margin - q) ≤ q̇ ≤ η (q_hi - margin - q) with η = ``gain`` [1/s]; with
    ``use_velocity_limits`` both sides are clipped to [-v_max, v_max] (model.velocityLimit), which
    keeps lower ≤ upper even if q is outside its limits. Unbounded coordinates get ±inf.
    """
    if gain <= 0:
        raise ShapeError(f"gain must be positive, got {gain}")
    d_lo, d_hi = _distances(model, q, margin)
    lower, upper = -gain * d_lo, gain * d_hi
    if use_velocity_limits:
        vmax = _velocity_limit(model)
        lower, upper = np.clip(lower, -vmax, vmax), np.clip(upper, -vmax, vmax)
    return lower, upper


def position_acceleration_bounds(
    model: pin.Model, q: np.ndarray, qdot: np.ndarray, *, eta1: float, eta2: float, margin: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Box (lower, upper) (nv,) on q̈ [rad/s²] from position limits, as a second-order VFI.

    On d = q - q_lo - margin (ḋ = q̇) and d = q_hi - margin - q (ḋ = -q̇), d̈ ≥ -η₁ ḋ - η₂ d gives
    -η₁ q̇ - η₂ (q - q_lo - margin) ≤ q̈ ≤ -η₁ q̇ + η₂ (q_hi - margin - q); η₁ [1/s], η₂ [1/s²].
    """
    if eta1 < 0 or eta2 <= 0:
        raise ShapeError(f"need eta1 >= 0 and eta2 > 0, got {eta1}, {eta2}")
    qdot = np.asarray(qdot, dtype=float)
    if qdot.shape != (model.nv,):
        raise ShapeError(f"qdot must have shape ({model.nv},), got {qdot.shape}")
    d_lo, d_hi = _distances(model, q, margin)
    return -eta1 * qdot - eta2 * d_lo, -eta1 * qdot + eta2 * d_hi


def acceleration_bounds(
    qdot: np.ndarray,
    task_error_dot: np.ndarray,
    *,
    k: float,
    g: Callable[[np.ndarray], float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Velocity-damping acceleration bounds (3.4): γ_l = k(-1 g(ẋ̃) - q̇), γ_u = k(1 g(ẋ̃) - q̇) (nv,).

    ``k`` [1/s] ≥ 0 scales the feasible region; ``g`` maps the task-error velocity ẋ̃ to [0, ∞)
    (positive definite, non-decreasing; default ||ẋ̃||²). When ẋ̃ = 0 the box collapses to
    q̈ = -k q̇, so the joints stop exponentially once the task is fulfilled (Fig. 3.1).
    """
    if k < 0:
        raise ShapeError(f"k must be non-negative, got {k}")
    qdot = np.asarray(qdot, dtype=float)
    e = np.asarray(task_error_dot, dtype=float)
    width = float(np.dot(e.ravel(), e.ravel())) if g is None else float(g(e))
    if width < 0:
        raise ShapeError(f"g must be non-negative, got {width}")
    return k * (-width - qdot), k * (width - qdot)
