"""Compiled kinematics of the multi-contact items (thesis §4.4–§4.5, §5.2, §6.2): what the engine runs.

One compiled forward pass per step and model (:class:`ContactKinematics`, shared by every item of a
controller through its :class:`~wbcvfi.kinematics.Kinematics`, cached on (q, q̇)) gives the joint poses, world
axes and twists (:func:`~wbcvfi.kinematics.compiled.forward_pass`); each item then takes the *jets* of its own
sites (:func:`~wbcvfi.kinematics.compiled.site_jets`): a jet (…, W), W = 3 + n, holds a value, its rate J q̇, its
second derivative at q̈ = 0 (J̇ q̇) and its Jacobian J. Each row below is one compiled kernel that writes its
formula and the product and chain rules on the jets (value, rate, drift, Jacobian), first and second order at once:

- :func:`com_support_jets`: signed distances d = (e × w)/||e|| − margin of the CoM ground projection c to the
  support-polygon edges a → b (e = b − a, w = c − a), with the edges' motion (4.62) and its drift (4.62');
- :func:`area_jet`: the shoelace area A = ½ Σ p_i × p_{i+1} (4.41), J_A (4.54) and J̇_A q̇;
- :func:`plane_jets`: the compact plane rows [n; d = ⟨p, n⟩] of a frame axis (4.55)–(4.56), (4.61);
- :func:`body_twist_rows`: the body twist Jacobian J_ξ [ω; v] (5.2) of a frame and J̇_ξ q̇ ((4.58)–(4.60));
- :func:`pose_error_compiled`: [φ; Rᵀ(p − p_ref)] of a frame against a reference pose (its rate: the twist);
- :func:`point_distance_jet`: the Euclidean distance ||p − c|| of a robot point to a moving point (a reach task);
- :func:`convex_hull`: the support polygon's vertices (monotone chain).

The numpy functions of :mod:`wbcvfi.engine.contacts_numpy` compute the same quantities on the numpy
:class:`~wbcvfi.kinematics.Kinematics`; they are the test oracle (and the path of
:class:`~wbcvfi.engine.oracle.NumpyOracle`, inside :func:`numpy_path`).
"""

from __future__ import annotations

import contextlib
import contextvars
import weakref
from collections.abc import Iterator, Sequence
from typing import Any

import numba
import numpy as np

from wbcvfi.address_table import JIT_NO_REFCOUNT
from wbcvfi.control.controllers import Equality
from wbcvfi.kinematics.compiled import POINT, DIRECTION, _dqmul, com_sites, site_jets, weighted_jet
from wbcvfi.kinematics.model import Site

__all__ = ["ContactKinematics", "SiteJets", "area_jet", "baumgarte", "body_twist_rows", "com_support_jets", "convex_hull",
           "numpy_path", "point_distance_jet",
           "plane_jets", "pose_error_compiled", "row_space_equality", "use_numpy"]

_NUMPY = contextvars.ContextVar("wbcvfi_contacts_numpy", default=False)


@contextlib.contextmanager
def numpy_path() -> Iterator[None]:
    """Inside: the contact items evaluate their numpy oracle on the numpy Kinematics (the NumpyOracle's path)."""
    token = _NUMPY.set(True)
    try:
        yield
    finally:
        _NUMPY.reset(token)


def use_numpy() -> bool:
    """Whether the contact items run the numpy oracle (inside :func:`numpy_path`)."""
    return _NUMPY.get()


# ------------------------------------------------------------------------------------------ rows
_JIT = {"cache": True, "nogil": True, "fastmath": False}
#: the kernels below that allocate nothing (their scratch from the caller): without numba's reference counting
_JIT_NO_RC = {**JIT_NO_REFCOUNT, "fastmath": False}


@numba.njit(**_JIT_NO_RC)
def _before(pts, i, j):  # noqa: ANN001, ANN202
    """Whether point i sorts strictly before point j: by x, then y (each NaN last, numpy's float order)."""
    xi, xj = pts[i, 0], pts[j, 0]
    if xi < xj or (np.isnan(xj) and not np.isnan(xi)):
        return True
    if xj < xi or (np.isnan(xi) and not np.isnan(xj)):
        return False
    yi, yj = pts[i, 1], pts[j, 1]
    return yi < yj or (np.isnan(yj) and not np.isnan(yi))


@numba.njit(**_JIT_NO_RC)
def _hull_kernel(pts, out, order, chain):  # noqa: ANN001, ANN202
    """Monotone chain: writes the hull's point indices counter-clockwise into out (k + 1,), returns their count
    (collinear points dropped: a turn must exceed 1e-12); ``order`` (k,), ``chain`` (2k + 1,) int64 scratch."""
    k = pts.shape[0]
    # order: by x, then y, then index: a stable insertion sort (k is a few points;
    for t in range(k):  # the order of two stable numpy argsorts, by y then by x, without numba's sort to compile)
        h = t
        while h > 0 and _before(pts, t, order[h - 1]):
            order[h] = order[h - 1]
            h -= 1
        order[h] = t
    h = 0
    for sweep in range(2):
        start = h
        for t in range(k):
            i = order[t] if sweep == 0 else order[k - 1 - t]
            while h - start >= 2:
                a, b = chain[h - 2], chain[h - 1]
                turn = (pts[b, 0] - pts[a, 0]) * (pts[i, 1] - pts[a, 1]) - (pts[b, 1] - pts[a, 1]) * (pts[i, 0] - pts[a, 0])
                if turn > 1e-12:
                    break
                h -= 1
            chain[h] = i
            h += 1
        h -= 1  # each half's last point starts the other half
    for j in range(h):
        out[j] = chain[j]
    return h


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Indices of the convex hull of 2-D points (k, 2), counter-clockwise from the lowest-x point (compiled
    monotone chain; collinear points dropped)."""
    pts = np.ascontiguousarray(points, dtype=float)
    k = pts.shape[0]
    out, order, chain = (np.empty(k + 1, dtype=np.int64), np.empty(k, dtype=np.int64),
                         np.empty(2 * k + 1, dtype=np.int64))
    return out[:_hull_kernel(pts, out, order, chain)]


@numba.njit(**_JIT_NO_RC)
def _com_rows(V, C, margin, out, tmp):  # noqa: ANN001, ANN202
    """out (m, W): jets of d = (e × w) / ||e|| − margin per edge a → b of V (m, 2, W), e = b − a, w = c − a;
    ``tmp`` (4, W) scratch."""
    m, W = V.shape[0], V.shape[2]
    ex, ey, wx, wy = tmp[0], tmp[1], tmp[2], tmp[3]
    for i in range(m):
        j = (i + 1) % m
        for k in range(W):
            ex[k] = V[j, 0, k] - V[i, 0, k]
            ey[k] = V[j, 1, k] - V[i, 1, k]
            wx[k] = C[0, k] - V[i, 0, k]
            wy[k] = C[1, k] - V[i, 1, k]
        # f = e × w (value, rate, drift; the Jacobian below)
        f0 = ex[0] * wy[0] - ey[0] * wx[0]
        f1 = ex[1] * wy[0] + ex[0] * wy[1] - ey[1] * wx[0] - ey[0] * wx[1]
        f2 = (ex[2] * wy[0] + 2.0 * ex[1] * wy[1] + ex[0] * wy[2]) - (ey[2] * wx[0] + 2.0 * ey[1] * wx[1] + ey[0] * wx[2])
        # s = e·e, g = s^(-1/2) = 1 / ||e||: g' = -s^(-3/2) / 2, g'' = 3 s^(-5/2) / 4
        s0 = ex[0] * ex[0] + ey[0] * ey[0]
        s1 = 2.0 * (ex[0] * ex[1] + ey[0] * ey[1])
        s2 = 2.0 * (ex[0] * ex[2] + ex[1] * ex[1] + ey[0] * ey[2] + ey[1] * ey[1])
        g0 = 1.0 / np.sqrt(s0)
        dg, ddg = -0.5 * g0 / s0, 0.75 * g0 / (s0 * s0)
        g1, g2 = dg * s1, dg * s2 + ddg * s1 * s1
        # d = f g
        out[i, 0] = f0 * g0 - margin
        out[i, 1] = f1 * g0 + f0 * g1
        out[i, 2] = f2 * g0 + 2.0 * f1 * g1 + f0 * g2
        for k in range(3, W):
            fJ = wy[0] * ex[k] + ex[0] * wy[k] - wx[0] * ey[k] - ey[0] * wx[k]
            sJ = 2.0 * (ex[0] * ex[k] + ey[0] * ey[k])
            out[i, k] = g0 * fJ + f0 * dg * sJ


def com_support_jets(vertices: np.ndarray, com: np.ndarray, margin: float) -> np.ndarray:
    """Row jets (m, W) of the CoM-in-support-polygon constraint (4.62) with the moving edges (4.62').

    ``vertices`` (m, 2, W): the hull vertices' x-y jets, counter-clockwise (fixed corners: value only);
    ``com`` (2, W): the CoM's x-y jet. Edge a → b, e = b − a, w = c − a, f = e × w, s = e·e:

        d = f s^(−1/2) − margin [m]  (≥ 0 inside the polygon shrunk by ``margin``)                  (4.62)

    and by the chain rule on the jets (value, rate ˙, drift ¨₀ = J̇ q̇, Jacobian J):
    ḟ = ė × w + e × ẇ, f̈₀ = ë₀ × w + 2 ė × ẇ + e × ẅ₀, J_f = w_y J_ex + e_x J_wy − w_x J_ey − e_y J_wx;
    g = s^(−1/2): ġ = g' ṡ, g̈₀ = g' s̈₀ + g'' ṡ², J_g = g' J_s; d̈₀ = f̈₀ g + 2 ḟ ġ + f g̈₀        (4.62')
    — the motion of both vertices of an edge enters the row (a sliding hand moves its edges)."""
    out = np.empty((vertices.shape[0], vertices.shape[2]))
    _com_rows(np.ascontiguousarray(vertices), np.ascontiguousarray(com), float(margin), out,
              np.empty((4, vertices.shape[2])))
    return out


@numba.njit(**_JIT_NO_RC)
def _area(V, out):  # noqa: ANN001, ANN202
    """out (W,): jet of ½ Σ_i (x_i y_{i+1} − x_{i+1} y_i) over V (m, 2, W)."""
    m, W = V.shape[0], V.shape[2]
    out[:] = 0.0
    for i in range(m):
        j = (i + 1) % m
        x, y, X, Y = V[i, 0], V[i, 1], V[j, 0], V[j, 1]
        out[0] += 0.5 * (x[0] * Y[0] - X[0] * y[0])
        out[1] += 0.5 * (x[1] * Y[0] + x[0] * Y[1] - X[1] * y[0] - X[0] * y[1])
        out[2] += 0.5 * (x[2] * Y[0] + 2.0 * x[1] * Y[1] + x[0] * Y[2] - X[2] * y[0] - 2.0 * X[1] * y[1] - X[0] * y[2])
        for k in range(3, W):
            out[k] += 0.5 * (Y[0] * x[k] + x[0] * Y[k] - y[0] * X[k] - X[0] * y[k])


def area_jet(vertices: np.ndarray) -> np.ndarray:
    """Jet (W,) of the support-polygon area A = ½ Σ_i p_i × p_{i+1} [m²] (the shoelace form of (4.41); its
    Jacobian is J_A of (4.54), its drift J̇_A q̇ by the product rule) over the vertices' x-y jets (m, 2, W) in
    counter-clockwise order."""
    out = np.empty(vertices.shape[2])
    _area(np.ascontiguousarray(vertices), out)
    return out


@numba.njit(**_JIT_NO_RC)
def _plane(p, n, out):  # noqa: ANN001, ANN202
    """out (4, W) = jets of [n; ⟨p, n⟩] from the jets p, n (3, W)."""
    W = p.shape[1]
    for k in range(W):  # (element loops, not slice copies: cheaper to compile)
        out[0, k], out[1, k], out[2, k], out[3, k] = n[0, k], n[1, k], n[2, k], 0.0
    for r in range(3):
        out[3, 0] += p[r, 0] * n[r, 0]
        out[3, 1] += p[r, 1] * n[r, 0] + p[r, 0] * n[r, 1]
        out[3, 2] += p[r, 2] * n[r, 0] + 2.0 * p[r, 1] * n[r, 1] + p[r, 0] * n[r, 2]
        for k in range(3, W):
            out[3, k] += n[r, 0] * p[r, k] + p[r, 0] * n[r, k]


def plane_jets(origin: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Jets (4, W) of the compact plane rows [n_x, n_y, n_z, d] of π = n + ε d, d = ⟨p, n⟩ [m] (4.55), the plane
    through the frame origin p (jet (3, W)) normal to the frame axis n (jet (3, W)); J_π of (4.56) and J̇_π q̇."""
    out = np.empty((4, origin.shape[-1]))
    _plane(np.ascontiguousarray(origin), np.ascontiguousarray(normal), out)
    return out


@numba.njit(**_JIT_NO_RC)
def _twist(F, second, J, Jdq):  # noqa: ANN001, ANN202
    """J (6, n), Jdq (6,) of the body twist from the frame jets F (4, 3, W): origin, l_x, l_y, l_z."""
    W = F.shape[2]
    for r in range(6):  # row r: ⟨f, ġ⟩ with (f, g) = (l_z, l_y), (l_x, l_z), (l_y, l_x), (l_x, p), (l_y, p), (l_z, p)
        if r < 3:
            fi, gi = (3, 1, 2)[r], (2, 3, 1)[r]
        else:
            fi, gi = r - 2, 0
        acc = 0.0
        for c in range(3):
            f0 = F[fi, c, 0]
            if second:
                acc += F[fi, c, 1] * F[gi, c, 1] + f0 * F[gi, c, 2]
        Jdq[r] = acc
        for k in range(3, W):
            t = 0.0
            for c in range(3):
                t += F[fi, c, 0] * F[gi, c, k]
            J[r, k - 3] = t


def body_twist_rows(frame: np.ndarray, v: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(J_ξ (6, n), J̇_ξ q̇ (6,)) of a frame's body twist [ω; v] (5.2) from the jets (4, 3, W) of its origin p and
    of its axes l_x, l_y, l_z (rows 1–3; R = [l_x l_y l_z]).

    ω_x = ⟨l_z, l̇_y⟩, ω_y = ⟨l_x, l̇_z⟩, ω_z = ⟨l_y, l̇_x⟩ (l̇_i = ω_w × l_i, ⟨l_j, ω_w × l_i⟩ = ⟨ω_w, l_i × l_j⟩)
    and v = Rᵀ ṗ; each a product ⟨f, ġ⟩, so at q̈ = 0 d/dt = ⟨ḟ, ġ⟩ + ⟨f, g̈₀⟩ (g̈₀ = J̇_g q̇ from the jets).
    ``v`` None: J̇_ξ q̇ = 0 (first order)."""
    n = frame.shape[2] - 3
    J, Jdq = np.empty((6, n)), np.empty(6)
    _twist(np.ascontiguousarray(frame), v is not None, J, Jdq)
    return J, Jdq


@numba.njit(**_JIT_NO_RC)
def _distance(p, c, out):  # noqa: ANN001, ANN202
    """out (W,): jet of ||p − c|| for the point jet p (3, W) and the moving point c (3, 3): value, rate, drift."""
    W = p.shape[1]
    s0 = s1 = s2 = 0.0
    for r in range(3):
        w0, w1, w2 = p[r, 0] - c[r, 0], p[r, 1] - c[r, 1], p[r, 2] - c[r, 2]
        s0 += w0 * w0
        s1 += 2.0 * w0 * w1
        s2 += 2.0 * (w0 * w2 + w1 * w1)
    d0 = np.sqrt(max(s0, 1e-24))
    dd, ddd = 0.5 / d0, -0.25 / (d0 * d0 * d0)  # d = √s: d' = 1/(2d), d'' = −1/(4d³)
    out[0], out[1], out[2] = d0, dd * s1, dd * s2 + ddd * s1 * s1
    for k in range(3, W):
        sJ = 0.0
        for r in range(3):
            sJ += 2.0 * (p[r, 0] - c[r, 0]) * p[r, k]
        out[k] = dd * sJ


def point_distance_jet(point: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Jet (W,) of the Euclidean distance d = ||p − c|| [m] between a robot point (jet (3, W)) and a point c
    moving with time (``other`` (3, 3): columns c, ċ, c̈): the rate is the total ḋ = J q̇ + ζ and the drift the
    total d̈ at q̈ = 0 (J̇ q̇ + ζ̇), J = (p − c)ᵀ J_p / d; the square root of the point-point D = ||p − c||² (4.9)
    that a task drives without the vanishing gradient of D."""
    out = np.empty(point.shape[1])
    _distance(np.ascontiguousarray(point), np.ascontiguousarray(other), out)
    return out


@numba.njit(**_JIT)
def _pose_error(x: np.ndarray, ref: np.ndarray, out: np.ndarray) -> None:
    """out (6,) = [φ; Rᵀ(p − p_ref)]: φ = 2 log(±r_ref* r) (the shorter way), p = 2 D P* (unit DQs)."""
    a0, a1, a2, a3 = ref[0], -ref[1], -ref[2], -ref[3]  # r_ref*
    b0, b1, b2, b3 = x[0], x[1], x[2], x[3]
    w = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    e1 = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    e2 = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    e3 = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
    if w < 0.0:
        w, e1, e2, e3 = -w, -e1, -e2, -e3
    sn = np.sqrt(e1 * e1 + e2 * e2 + e3 * e3)
    factor = np.arctan2(sn, w) / sn if sn > 1e-12 else 1.0 / max(w, 1e-300)
    out[0], out[1], out[2] = 2.0 * factor * e1, 2.0 * factor * e2, 2.0 * factor * e3
    dp0 = dp1 = dp2 = 0.0  # (scalars, no scratch array: the function allocates nothing)
    for c in range(2):  # p = 2 D P* (vector part) of x, then of ref
        y = x if c == 0 else ref
        s = 1.0 if c == 0 else -1.0
        P0, P1, P2, P3, D0, D1, D2, D3 = y[0], y[1], y[2], y[3], y[4], y[5], y[6], y[7]
        t1 = -D0 * P1 + D1 * P0 - D2 * P3 + D3 * P2
        t2 = -D0 * P2 + D1 * P3 + D2 * P0 - D3 * P1
        t3 = -D0 * P3 - D1 * P2 + D2 * P1 + D3 * P0
        if c == 0:
            dp0, dp1, dp2 = 2.0 * t1, 2.0 * t2, 2.0 * t3
        else:
            dp0, dp1, dp2 = dp0 + s * 2.0 * t1, dp1 + s * 2.0 * t2, dp2 + s * 2.0 * t3
    # Rᵀ dp = r* dp r (vector part), r = P(x)
    r0, r1, r2, r3 = x[0], x[1], x[2], x[3]
    u0 = r1 * dp0 + r2 * dp1 + r3 * dp2  # r* dp = (u0, u)
    u1 = r0 * dp0 - r2 * dp2 + r3 * dp1
    u2 = r0 * dp1 - r3 * dp0 + r1 * dp2
    u3 = r0 * dp2 - r1 * dp1 + r2 * dp0
    out[3] = u0 * r1 + u1 * r0 + u2 * r3 - u3 * r2
    out[4] = u0 * r2 - u1 * r3 + u2 * r0 + u3 * r1
    out[5] = u0 * r3 + u1 * r2 - u2 * r1 + u3 * r0


def pose_error_compiled(x: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """[φ; Rᵀ(p − p_ref)] (6,) [rad, m] of a unit DQ pose x against ``reference`` (compiled; the numpy oracle
    is :func:`wbcvfi.engine.contacts_numpy.pose_error`); to first order its rate is the body twist of (5.2)."""
    out = np.empty(6)
    _pose_error(np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(reference, dtype=float), out)
    return out


# ------------------------------------------------------------------------------------------ equalities
def baumgarte(J: np.ndarray, J_dot_v: np.ndarray, v: np.ndarray, e: np.ndarray, gain: float) -> np.ndarray:
    """b of J q̈ = b holding J q̇ = 0 at acceleration level with a critically damped Baumgarte term:
    b = −J̇ q̇ − 2 g J q̇ − g² e, g [1/s] (e the held quantity's drift; g = 0: J q̈ + J̇ q̇ = 0)."""
    return -J_dot_v - 2.0 * gain * (J @ v) - gain ** 2 * e


def row_space_equality(J: np.ndarray, J_dot_v: np.ndarray | None, v: np.ndarray | None, e: np.ndarray, gain: float,
                       second_order: bool, name: str) -> Equality:
    """J u = b on the row space of a rank-deficient J (the 4 compact plane rows of (4.61) have rank 3): with the
    SVD J = U S Vᵀ (singular values above 1e-9 of the largest), the orthonormal rows Vᵀ_r u = S_r⁻¹ U_rᵀ b have
    the same solutions.
    Velocity level: b = −g e; acceleration level: b = :func:`baumgarte` with J̇ q̇."""
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    rank = int(np.count_nonzero(s > 1e-9 * max(s.max(initial=0.0), 1e-300)))
    U, s, Vt = U[:, :rank], s[:rank], Vt[:rank]
    if not second_order:
        return Equality(Vt, -gain * (U.T @ e) / s, name)
    return Equality(Vt, (U.T @ baumgarte(J, J_dot_v, v, e, gain)) / s, name)


# ------------------------------------------------------------------------------------------ kinematics
class SiteJets:
    """The jets (S, 3, W) of a fixed list of site primitives on a :class:`ContactKinematics`' forward pass."""

    def __init__(self, ck: ContactKinematics, sites: Sequence[Site], kinds: Sequence[int],
                 axes: np.ndarray | None = None) -> None:
        self.ck = ck
        self.joint = np.array([s.joint for s in sites], dtype=np.int64)
        self.placement = np.ascontiguousarray(np.array([s.placement for s in sites], dtype=float).reshape(-1, 8))
        self.kind = np.asarray(kinds, dtype=np.int64)
        self.axis = np.zeros((len(sites), 3)) if axes is None else np.ascontiguousarray(axes, dtype=float)
        self.out = np.zeros((len(sites), 3, 3 + ck.nv))

    def __call__(self) -> np.ndarray:
        """Jets at the state of the last :meth:`ContactKinematics.at` (a buffer, overwritten by the next call)."""
        cs = self.ck.cs
        site_jets(cs.X, cs.axes, cs.T, cs.Tdot, cs.support, self.joint, self.placement, self.kind, self.axis, self.out)
        return self.out


_FRAME_AXES = np.eye(3)


class ContactKinematics:
    """One compiled forward pass (joint poses, axes, twists) per (q, q̇) for a model, and the CoM jet.

    ``ContactKinematics.of(kin)`` returns the instance shared by every item evaluated on the numpy
    :class:`~wbcvfi.kinematics.Kinematics` ``kin`` (the state read from ``kin.q``, ``kin.v``)."""

    _shared: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

    def __init__(self, model: Any) -> None:
        from wbcvfi.vfi.compiled import PointKinematics

        self._pk = PointKinematics.shared(model)  # the forward pass shared with the model's coal rows
        self.cs = self._pk._cs
        self.nv = model.nv
        sites, masses = com_sites(model)
        self._com_sites = SiteJets(self, sites, [POINT] * len(sites))
        self._com_w = masses / masses.sum()
        self._com = np.zeros((3, 3 + self.nv))
        self._q: np.ndarray | None = None
        self._v: np.ndarray | None = None
        self._key: tuple | None = None
        self.zero_v = np.zeros(self.nv)
        #: the forward pass's tables, the first arguments of :func:`~wbcvfi.kinematics.compiled.site_jets` and of
        #: the fused kernels of :mod:`wbcvfi.engine.contacts_kernels`
        self.tables = (self.cs.X, self.cs.axes, self.cs.T, self.cs.Tdot, self.cs.support)
        self._com_step = -1
        self._groups: dict[tuple, SiteJets] = {}
        #: the items' tables made once per compiled kinematics (e.g. a list of contact equalities' stack), by key
        self.plans: dict[Any, Any] = {}
        self.step = 0  # counts the states (a new (q, v))

    @classmethod
    def of(cls, kin: Any) -> ContactKinematics:
        """The instance of ``kin``, brought to ``kin``'s current state (q, v)."""
        ck = cls._shared.get(kin)
        if ck is None:
            ck = cls._shared[kin] = cls(kin.model)
        return ck.at(kin.q, kin.v)

    def at(self, q: np.ndarray, v: np.ndarray | None) -> ContactKinematics:
        """Bring the forward pass to (q, v) (v None: zero velocity). The pass is the model's
        :class:`~wbcvfi.vfi.compiled.PointKinematics` (:meth:`~wbcvfi.vfi.compiled.PointKinematics.shared`), which the coal
        rows of the same model read: it runs only if neither ran it at this state (compared bytewise: −0.0
        against 0.0 only costs a pass); :attr:`step` counts this instance's new states."""
        q = np.ascontiguousarray(q, dtype=float)
        if v is not None:
            v = np.ascontiguousarray(v, dtype=float)
        self._pk.forward(q, v)
        key = self._pk._key  # (q bytes, v bytes or None) of the pass now in self.cs
        if key != self._key or self._q is None:
            self._key = key
            self._q = np.array(q)
            self._v = None if v is None else np.array(v)
            self.step += 1
        return self

    @property
    def v(self) -> np.ndarray | None:
        return self._v

    @property
    def q_bytes(self) -> bytes:
        """The current configuration's bytes (float64, contiguous)."""
        return self._key[0]

    def com(self) -> np.ndarray:
        """Centre-of-mass jet (3, W) [m, m/s, m/s², m] at the current state (mass-weighted body CoM points)."""
        if self._com_step != self.step:
            weighted_jet(self._com_sites(), 0, self._com_w, self._com)
            self._com_step = self.step
        return self._com

    def frame_group(self, site: Site) -> SiteJets:
        """The :class:`SiteJets` of a frame (made once): its origin (point) and its x, y, z axes (directions)."""
        key = ("frame", site.joint, np.asarray(site.placement).tobytes())
        g = self._groups.get(key)
        if g is None:
            g = self._groups[key] = SiteJets(self, [site] * 4, [POINT, DIRECTION, DIRECTION, DIRECTION],
                                             np.vstack([np.zeros(3), _FRAME_AXES]))
        return g

    def frame_jets(self, site: Site) -> np.ndarray:
        """Jets (4, 3, W) of a frame at the current state: its origin (point) and its x, y, z axes (directions)."""
        return self.frame_group(site)()

    def point_group(self, sites: Sequence[Site]) -> SiteJets:
        """The :class:`SiteJets` of points at the sites' origins (made once per list of sites)."""
        key = ("points",) + tuple((s.joint, np.asarray(s.placement).tobytes()) for s in sites)
        g = self._groups.get(key)
        if g is None:
            g = self._groups[key] = SiteJets(self, list(sites), [POINT] * len(sites))
        return g

    def point_jets(self, sites: Sequence[Site]) -> np.ndarray:
        """Jets (S, 3, W) of points at the sites' origins at the current state."""
        return self.point_group(sites)()

    @property
    def com_group(self) -> tuple[SiteJets, np.ndarray]:
        """(the body CoM sites' :class:`SiteJets`, their weights m_i / M) of :meth:`com`."""
        return self._com_sites, self._com_w

    def pose(self, site: Site) -> np.ndarray:
        """Unit DQ pose (8,) of a site at the current state (sign as the product gives it; compiled DQ product)."""
        out = np.empty(8)
        _dqmul(self.cs.X[site.joint], np.ascontiguousarray(site.placement, dtype=float), out)
        return out
