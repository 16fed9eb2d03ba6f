"""Line-to-line angle distance and the conic (tilt) constraint (thesis §4.2, (4.24)-(4.36), §6.1).

The angle φ ∈ [0, π] between a robot line with unit direction l_z(q) (a frame axis, (4.24)) and a
reference line with unit direction l is controlled through the singularity-free distance

    f = ||l_z - l||² = 2 - 2 cos φ          (4.28)-(4.29), f ∈ [0, 4], dimensionless,

instead of φ = arccos <l_z, l> (4.26), whose derivative (4.27) is singular at φ = 0 and φ = π.
Only the line *directions* enter (the moments do not change the angle), so everything here
works on the primary parts of the Plücker lines: pure quaternions (..., 4), and direction
Jacobians (..., 4, n) (the first four rows of the line Jacobian (4.25)).

The reference direction may be exogenous and time-varying (l(t), l̇, l̈ given) and/or attached to
the robot (its own Jacobian J_ref), which covers the static vertical line of the tilt cone, moving
reference lines, and the joint-limit cones (two robot lines). With a = l_z, b = l,
ḃ = J_ref q̇ + ḃ_ext:

    ḟ = 2 (a - b)ᵀ (J_a - J_ref) q̇ - 2 (a - b)ᵀ ḃ_ext                     (4.30)
    J̇ q̇ = 2 (ȧ - ḃ)ᵀ (J_a - J_ref) q̇ + 2 (a - b)ᵀ (J̇_a - J̇_ref) q̇        (J̇: total time derivative)
    ζ = -2 (a - b)ᵀ ḃ_ext,   ζ̇ = -2 (ȧ - ḃ)ᵀ ḃ_ext - 2 (a - b)ᵀ b̈_ext,

which reduces to the thesis' J̇ = 2 [q̇ᵀ J_lᵀ J_l + vec4(l_z - l)ᵀ J̇_l] (after (4.36)) for a static l.
All terms are polynomial in the directions: finite and exact at φ = 0 and φ = π.

Tilt cone (§4.2, Fig. 4.5 left, §6.1.1): φ ≤ φ_safe ⇔ f ≤ f_safe = 2 - 2 cos φ_safe. Constraint
helpers of this module return the *margin* f_safe - f (≥ 0 inside the cone, i.e. safe), so that
every constraint-like :class:`DistanceTerms` of the library reads "d ≥ 0 is safe"; the keep-inside
VFI ḟ ≤ -η (f - f_safe) (4.31)/(4.33) is then the keep-away VFI ḋ ≥ -η d on the margin.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from wbcvfi.dq.primitives import AXES
from wbcvfi.errors import ShapeError
from wbcvfi.kinematics import Kinematics, Site, SiteSpec
from wbcvfi.vfi.types import DistanceTerms, matvec, vecdot

__all__ = [
    "as_direction",
    "angle_distance",
    "cone_bound",
    "site_directions",
    "line_angle_terms",
    "line_angle",
    "upper_margin",
    "tilt_cone",
]

_UNIT_TOL = 1e-6


def as_direction(v: Any, name: str = "direction", *, normalize: bool = False) -> np.ndarray:
    """Unit direction as a pure quaternion (..., 4) from (..., 3), (..., 4) pure, or a Plücker line (..., 8).

    With ``normalize=False`` (default) a non-unit direction raises :class:`ShapeError` (the angle
    distance (4.28) is only 2 - 2 cos φ for unit directions).
    """
    a = np.asarray(v, dtype=float)
    if a.shape[-1:] == (3,):
        a = np.concatenate([np.zeros(a.shape[:-1] + (1,)), a], axis=-1)
    elif a.shape[-1:] == (8,):
        a = a[..., :4]
    elif a.shape[-1:] != (4,):
        raise ShapeError(f"{name} must have shape (..., 3), (..., 4) or (..., 8), got {a.shape}")
    if np.any(np.abs(a[..., 0]) > _UNIT_TOL):
        raise ShapeError(f"{name} must be a pure quaternion (zero real part)")
    nrm = np.linalg.norm(a, axis=-1, keepdims=True)
    if normalize:
        if np.any(nrm < 1e-12):
            raise ShapeError(f"{name} must be non-zero")
        return a / nrm
    if np.any(np.abs(nrm - 1.0) > _UNIT_TOL):
        raise ShapeError(f"{name} must have unit norm, got norms {np.ravel(nrm)}")
    return a


def angle_distance(l_a: np.ndarray, l_b: np.ndarray) -> np.ndarray:
    """f = ||l_a - l_b||² = 2 - 2 cos φ (4.28)-(4.29) of unit directions (..., 4) (or (..., 3)); shape (...)."""
    diff = as_direction(l_a, "l_a") - as_direction(l_b, "l_b")
    return np.sum(diff * diff, axis=-1)


def cone_bound(phi_safe: float | np.ndarray) -> np.ndarray:
    """f_safe = 2 - 2 cos φ_safe for a cone half-angle φ_safe ∈ [0, π] rad (§4.2, (4.31))."""
    phi = np.asarray(phi_safe, dtype=float)
    if np.any(phi < 0.0) or np.any(phi > np.pi):
        raise ShapeError(f"cone half-angle must lie in [0, pi] rad, got {phi_safe}")
    # 2 - 2 cos φ = 4 sin²(φ/2): no cancellation for small φ
    return 4.0 * np.sin(0.5 * phi) ** 2


def site_directions(
    kin: Kinematics, sites: Sequence[SiteSpec], *, axis: str = "z", second_order: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """World directions l = r k r* (k, 4) of ``axis`` of each site, direction Jacobians (k, 4, n),
    and (with ``second_order``) their time derivatives (k, 4, n) at the last ``kin.update(q, v)``."""
    if axis not in AXES:
        raise ShapeError(f"unknown axis {axis!r}; valid choices: x, y, z")
    l_dir, rows, _, rows_dot = kin.primitive_rows(list(sites), "direction", axis, second_order=second_order)
    out = lambda a: None if a is None else np.ascontiguousarray(a.swapaxes(1, 2))  # noqa: E731 - fresh arrays
    return np.array(l_dir), out(rows), out(rows_dot)


def _batch(a: np.ndarray | None, ndim: int) -> np.ndarray | None:
    if a is None:
        return None
    a = np.asarray(a, dtype=float)
    return a[None] if a.ndim == ndim else a


def line_angle_terms(
    l: np.ndarray,
    J_l: np.ndarray,
    l_ref: np.ndarray,
    *,
    J_ref: np.ndarray | None = None,
    l_ref_dot: np.ndarray | None = None,
    l_ref_ddot: np.ndarray | None = None,
    qdot: np.ndarray | None = None,
    J_l_dot: np.ndarray | None = None,
    J_ref_dot: np.ndarray | None = None,
    names: Sequence[str] | None = None,
) -> DistanceTerms:
    """Angle distances f_i = ||l_i - l_ref,i||² (4.28) with Jacobian (4.30), residual and second-order terms.

    Args:
        l: robot line directions, unit pure quaternions (k, 4) or (4,).
        J_l: their direction Jacobians (k, 4, n): l̇ = J_l q̇.
        l_ref: reference directions (k, 4) or (4,) (broadcast), unit.
        J_ref: Jacobians (k, 4, n) of robot-attached reference directions (``None``: not on the robot).
        l_ref_dot, l_ref_ddot: exogenous rates of the reference directions [1/s, 1/s²] (``None``: 0).
        qdot: joint velocities (n,); with ``J_l_dot`` (and ``J_ref_dot`` if ``J_ref`` is given) it
            enables the second-order terms J̇ q̇ and ζ̇.
        J_l_dot, J_ref_dot: time derivatives of J_l and J_ref.
        names: k row names (default ``line_angle_<i>``).

    Returns:
        :class:`DistanceTerms` with d = f (dimensionless, in [0, 4]), ḟ = J q̇ + ζ.
    """
    a = _batch(as_direction(l, "l"), 1)
    Ja = _batch(J_l, 2)
    b = np.broadcast_to(as_direction(l_ref, "l_ref"), a.shape)
    if Ja.ndim != 3 or Ja.shape[:2] != (a.shape[0], 4):
        single = np.ndim(l) == 1
        want = "(4, n)" if single else f"({a.shape[0]}, 4, n)"
        hint = ""
        if np.shape(J_l)[-2:-1] == (8,):
            hint = (": 8 rows is the whole line Jacobian (direction and moment, line_jacobian); the angle needs the "
                    "direction part, its first 4 rows: J_l[..., :4, :]")
        raise ShapeError(f"J_l must have shape {want} (l_dot = J_l q_dot for the direction l"
                         f"{'' if single else ' of each of the ' + str(a.shape[0]) + ' lines'}), got {np.shape(J_l)}{hint}")
    Jrel = Ja if J_ref is None else Ja - np.broadcast_to(_batch(J_ref, 2), Ja.shape)
    diff = a - b
    f = np.einsum("ki,ki->k", diff, diff)
    J = 2.0 * np.einsum("ki,kin->kn", diff, Jrel)
    bd = None if l_ref_dot is None else np.broadcast_to(np.asarray(l_ref_dot, dtype=float), a.shape)
    zeta = None if bd is None else -2.0 * np.einsum("ki,ki->k", diff, bd)
    Jdq = zd = None
    if qdot is not None and J_l_dot is not None:
        if J_ref is not None and J_ref_dot is None:
            raise ShapeError("second-order terms of a robot-attached reference need J_ref_dot")
        qd = np.asarray(qdot, dtype=float)
        Jrel_dot = _batch(J_l_dot, 2)
        if J_ref is not None:
            Jrel_dot = Jrel_dot - np.broadcast_to(_batch(J_ref_dot, 2), Jrel_dot.shape)
        w = Jrel @ qd  # (J_a - J_ref) q̇ (k, 4)
        rate = w if bd is None else w - bd  # ȧ - ḃ
        Jdq = 2.0 * (np.einsum("ki,ki->k", rate, w) + np.einsum("ki,ki->k", diff, Jrel_dot @ qd))
        zd = np.zeros_like(f)
        if bd is not None:
            zd += -2.0 * np.einsum("ki,ki->k", rate, bd)
        if l_ref_ddot is not None:
            zd += -2.0 * np.einsum("ki,ki->k", diff, np.broadcast_to(np.asarray(l_ref_ddot, dtype=float), a.shape))
    names = list(names) if names is not None else [f"line_angle_{i}" for i in range(a.shape[0])]
    return DistanceTerms(f, J, zeta, Jdq, zd, names)


_BOUNDS: dict[float, float] = {}
_REFERENCES: dict[tuple, np.ndarray] = {}


def _cone_bound_cached(phi_safe: float) -> float:
    """cone_bound of a scalar half-angle, cached by value."""
    key = float(phi_safe)
    b = _BOUNDS.get(key)
    if b is None:
        b = float(cone_bound(key))
        if len(_BOUNDS) > 1024:
            _BOUNDS.clear()
        _BOUNDS[key] = b
    return b


def _reference_direction(reference: Any) -> np.ndarray:
    """as_direction(reference), cached for tuples (e.g. the default vertical)."""
    if isinstance(reference, tuple):
        try:
            key = tuple(float(x) for x in reference)
        except (TypeError, ValueError):
            return as_direction(reference, "reference")
        a = _REFERENCES.get(key)
        if a is None:
            a = as_direction(reference, "reference")
            if len(_REFERENCES) > 1024:
                _REFERENCES.clear()
            _REFERENCES[key] = a
        return a
    return as_direction(reference, "reference")


def _angle_arrays(
    a: np.ndarray, Ja: np.ndarray, b: np.ndarray, *, Jb: np.ndarray | None = None, bd: np.ndarray | None = None,
    bdd: np.ndarray | None = None, qdot: np.ndarray | None = None, adot: np.ndarray | None = None,
    Ja_dot: np.ndarray | None = None, bdot: np.ndarray | None = None, Jb_dot: np.ndarray | None = None,
    sign: float = 1.0, offset: Any = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """The arrays of :func:`line_angle_terms` from unit directions in the row layout (no checks).

    a (k, 4), Ja (k, n, 4) rows; b (k, 4) or (4,), Jb rows of a robot-attached reference; bd, bdd exogenous
    rates; second order with qdot, adot = J_a q̇, Ja_dot (and bdot = J_b q̇, Jb_dot). Returns
    (offset + sign f, sign J, sign ζ, sign J̇q̇, sign ζ̇) (ζ None without bd; second order None without qdot).
    """
    diff = a - b
    Jrel = Ja if Jb is None else Ja - Jb
    f = vecdot(diff, diff)
    J = matvec(Jrel, diff)
    J *= 2.0 * sign
    zeta = None if bd is None else (-2.0 * sign) * vecdot(diff, bd)
    Jdq = zd = None
    if qdot is not None:
        w = adot if bdot is None else adot - bdot  # (J_a - J_ref) q̇
        acc = qdot @ (Ja_dot if Jb_dot is None else Ja_dot - Jb_dot)  # (J̇_a - J̇_ref) q̇
        rate = w if bd is None else w - bd
        Jdq = (2.0 * sign) * (vecdot(rate, w) + vecdot(diff, acc))
        zd = np.zeros(f.shape)
        if bd is not None:
            zd += (-2.0 * sign) * vecdot(rate, bd)
        if bdd is not None:
            zd += (-2.0 * sign) * vecdot(diff, bdd)
    if offset is None:
        d = f if sign == 1.0 else -f
    else:
        d = offset + f if sign == 1.0 else offset - f  # (offset - f == offset + (-f) exactly)
    return d, J, zeta, Jdq, zd


def _is_site(ref: Any) -> bool:
    return isinstance(ref, (str, int, np.integer, Site))


def line_angle(
    kin: Kinematics,
    site: SiteSpec,
    reference: Any,
    *,
    axis: str = "z",
    reference_axis: str = "z",
    reference_dot: np.ndarray | None = None,
    reference_ddot: np.ndarray | None = None,
    second_order: bool = False,
    name: str | None = None,
) -> DistanceTerms:
    """Angle distance f = ||l_z - l||² (4.28) between ``axis`` of ``site`` and a reference line.

    ``reference`` is either a world direction ((3,), pure (4,) or a Plücker line (8,); unit), with
    optional exogenous rates ``reference_dot``/``reference_ddot`` (same shape, 1/s and 1/s²), or a
    robot site (frame name / id / :class:`Site`) whose ``reference_axis`` is the reference line.
    ``second_order`` needs ``kin.update(q, v)``. One row, named ``name`` (default
    ``line_angle_<site>``).
    """
    label = name or f"line_angle_{kin.site(site).name}"
    return DistanceTerms(*_line_angle_arrays(kin, site, reference, axis, reference_axis, reference_dot,
                                             reference_ddot, second_order, 1.0, None), [label])


def _line_angle_arrays(kin: Kinematics, site: SiteSpec, reference: Any, axis: str, reference_axis: str,
                       reference_dot: Any, reference_ddot: Any, second_order: bool, sign: float,
                       offset: Any) -> tuple:
    """Arrays of :func:`line_angle` (times ``sign``, plus ``offset``): directions from
    :meth:`Kinematics.primitive_rows` (unit by construction), the reference checked by :func:`as_direction`."""
    if axis not in AXES:
        raise ShapeError(f"unknown axis {axis!r}; valid choices: x, y, z")
    on_robot = _is_site(reference)
    if on_robot and (reference_dot is not None or reference_ddot is not None):
        raise ShapeError("reference_dot/reference_ddot apply to a world direction, not to a robot site")
    a, Ja, adot, Ja_dot = kin.primitive_rows([site], "direction", axis, second_order=second_order)
    Jb = bdot = Jb_dot = bd = bdd = None
    if on_robot:
        if reference_axis not in AXES:
            raise ShapeError(f"unknown axis {reference_axis!r}; valid choices: x, y, z")
        b, Jb, bdot, Jb_dot = kin.primitive_rows([reference], "direction", reference_axis, second_order=second_order)
    else:
        b = _reference_direction(reference)
        bd = None if reference_dot is None else _pure(reference_dot)
        bdd = None if reference_ddot is None else _pure(reference_ddot)
    return _angle_arrays(a, Ja, b, Jb=Jb, bd=bd, bdd=bdd, qdot=kin.v if second_order else None, adot=adot,
                         Ja_dot=Ja_dot, bdot=bdot, Jb_dot=Jb_dot, sign=sign, offset=offset)


def upper_margin(terms: DistanceTerms, bound: float | np.ndarray, *, names: Sequence[str] | None = None) -> DistanceTerms:
    """Margin ``bound - d`` (≥ 0 safe) of a keep-below constraint d ≤ bound, with all terms negated.

    ``bound`` (scalar or (k,)) is constant in time.
    """
    neg = lambda a: None if a is None else -a  # noqa: E731
    return DistanceTerms(
        np.asarray(bound, dtype=float) - terms.d, -terms.J, -terms.zeta, neg(terms.Jdot_qdot),
        neg(terms.zeta_dot), list(names) if names is not None else terms.names,
    )


def tilt_cone(
    kin: Kinematics,
    site: SiteSpec,
    *,
    phi_safe: float,
    axis: str = "z",
    reference: Any = (0.0, 0.0, 1.0),
    reference_dot: np.ndarray | None = None,
    reference_ddot: np.ndarray | None = None,
    second_order: bool = False,
    name: str | None = None,
) -> DistanceTerms:
    """Conic constraint φ ≤ φ_safe on the angle between ``axis`` of ``site`` and ``reference`` (§4.2, §6.1.1).

    Returns the margin d = f_safe - f = (2 - 2 cos φ_safe) - ||l_z - l||² (≥ 0 inside the cone),
    one row named ``name`` (default ``tilt_cone_<site>``). ``reference`` defaults to the world
    vertical (the cup-on-table experiment, φ_safe = 0.1 rad); it may also be a robot site, see
    :func:`line_angle`. The keep-away VFI on the margin, ḋ ≥ -η d, is (4.33); d̈ ≥ -η₁ ḋ - η₂ d is (4.34).
    """
    bound = _cone_bound_cached(phi_safe) if np.ndim(phi_safe) == 0 else cone_bound(phi_safe)
    arrays = _line_angle_arrays(kin, site, reference, axis, "z", reference_dot, reference_ddot, second_order,
                                -1.0, bound)  # the margin bound - f with all terms negated (upper_margin)
    return DistanceTerms(*arrays, [name or f"tilt_cone_{kin.site(site).name}"])


def _pure(v: Any) -> np.ndarray:
    """A rate of a direction as a pure quaternion (4,) from (3,), (4,) or the primary part of (8,)."""
    a = np.asarray(v, dtype=float)
    if a.shape[-1:] == (3,):
        return np.concatenate([np.zeros(a.shape[:-1] + (1,)), a], axis=-1)
    if a.shape[-1:] == (8,):
        return a[..., :4]
    if a.shape[-1:] == (4,):
        return a
    raise ShapeError(f"direction rate must have shape (3,), (4,) or (8,), got {a.shape}")
