"""One compiled call per multi-contact item and step (thesis §4.4–§4.5, §5.2): the fused kernels the items of
:mod:`wbcvfi.engine.contacts` run on a :class:`~wbcvfi.engine.contacts_compiled.ContactKinematics` forward pass.

Each kernel chains the building blocks of :mod:`wbcvfi.engine.contacts_compiled` (site jets, body twist rows,
plane jets, pose error, hull, CoM rows) inside one numba call, so that an item costs one dispatch instead of
a handful of small numpy and numba calls:

- :func:`held_frame_rows`: J_ξ (5.2) and b of a held frame, J_ξ u = b ((4.58)–(4.60); velocity level
  b = −g e, acceleration level b = −J̇_ξ q̇ − 2 g J_ξ q̇ − g² e with e = [φ; Rᵀ(p − p_ref)]);
- :func:`sliding_plane_rows`: the compact plane rows J_π (4.56) of (4.61) on an orthonormal basis of their row
  space (pivoted Gram–Schmidt, :func:`row_space`) with the least-squares right-hand side;
- :func:`contact_equality_rows`: the rows of all of a step's held frames and sliding planes stacked into one
  (E, f) in one call (one site-jets pass for all their frames);
- :func:`support_vertices`: the support polygon's hull vertices as x-y jets (fixed sole corners, moving contact
  sites), :func:`com_support_rows`: the CoM rows (4.62)/(4.62') on them in the same call;
- the tasks' jets in one call each: :func:`plane_task_rows` (4.55)–(4.56), :func:`support_area_row` (4.41)/(4.54),
  :func:`point_distance_row` (a reach task ||p − c|| − target);
- :func:`base_map`: the unactuated-base torque map P and force map F of
  :func:`~wbcvfi.engine.contacts.unactuated_base_map`.

The QP's equality elimination is :mod:`wbcvfi.control.null_space`. The tests hold every kernel against the numpy oracle (:mod:`wbcvfi.engine.contacts_numpy`, numpy's SVD and
least squares), Pinocchio and central finite differences (tests/test_contacts_compiled.py,
tests/test_contacts_kernels.py).
"""

from __future__ import annotations

import numba
import numpy as np

from wbcvfi.address_table import JIT_NO_REFCOUNT, cview
from wbcvfi.control.active_set import spd_solve
from wbcvfi.engine.contacts_compiled import _area, _com_rows, _distance, _hull_kernel, _plane, _pose_error, _twist
from wbcvfi.kinematics.compiled import _dqmul, site_jets, weighted_jet

__all__ = ["HELD", "SLIDING", "base_map", "com_support_rows", "contact_equality_rows", "equality_scratch",
           "held_frame_rows", "plane_task_rows", "point_distance_row", "support_area_row", "row_space",
           "sliding_plane_rows", "support_scratch", "support_vertices"]

_JIT = {"cache": True, "nogil": True, "fastmath": False}
_JIT_NO_RC = {**JIT_NO_REFCOUNT, "fastmath": False}  # (kernels that allocate nothing: no reference counting)


def equality_scratch(nv: int) -> np.ndarray:
    """The float scratch (one item at a time) of :func:`contact_equality_rows`, :func:`held_frame_rows` and
    :func:`sliding_plane_rows` for nv velocity coordinates (W = 3 + nv): a held frame's J̇ q̇, e, pose (20), a
    plane's jets P (4, W) and right-hand side (4), :func:`_row_space`'s work (4 rows). Its contents on entry do not
    matter (every part is written before it is read)."""
    return np.empty(20 + 4 * (3 + nv) + 4 + _row_space_size(4, nv))


def support_scratch(points: int, nv: int) -> tuple[np.ndarray, np.ndarray]:
    """(float, int64) scratch of :func:`support_vertices`, :func:`com_support_rows` and :func:`support_area_row`
    for ``points`` candidate vertices (fixed points and contact sites) and nv velocity coordinates: the points'
    x-y (points, 2) and :func:`~wbcvfi.engine.contacts_compiled._com_rows`'s edge jets (4, W); the hull's index
    buffers (4 points + 2). Its contents on entry do not matter."""
    return np.empty(2 * points + 4 * (3 + nv)), np.empty(4 * points + 2, dtype=np.int64)


@numba.njit(**_JIT)
def held_frame_rows(X, axes, T, Tdot, support, joint, placement, kind, axis, F, second, v, ref, gain, J, b,  # noqa: ANN001, ANN201
                    work):
    """J (6, n) and b (6,) of a held frame (one site on ``joint[0]``, ``placement[0]``; F (4, 3, W) its frame jets:
    origin, x, y, z axes, filled here). ``ref`` (8,): the reference pose (e = [φ; Rᵀ(p − p_ref)] with ``gain``
    [1/s] > 0), or an empty array (e = 0). ``second``: acceleration level, b = −J̇ q̇ − 2 g J q̇ − g² e at ``v``;
    else b = −g e. ``work``: :func:`equality_scratch`."""
    site_jets(X, axes, T, Tdot, support, joint, placement, kind, axis, F)
    _held_from_jets(X[joint[0]], placement[0], F, second, v, ref, gain, J, b, work)


@numba.njit(**_JIT_NO_RC)
def _held_from_jets(Xj, placement, F, second, v, ref, gain, J, b, work):  # noqa: ANN001, ANN202
    """:func:`held_frame_rows` after its site jets: ``Xj`` the joint's pose, ``placement`` the site's (8,);
    ``work`` (≥ 20,) scratch (J̇ q̇, e, the pose)."""
    Jdq, e, x = work[0:6], work[6:12], work[12:20]
    _twist(F, second, J, Jdq)
    e[:] = 0.0
    if gain > 0.0 and ref.shape[0] == 8:
        _dqmul(Xj, placement, x)
        _pose_error(x, ref, e)
    n = J.shape[1]
    for r in range(6):
        if second:
            jv = 0.0
            for k in range(n):
                jv += J[r, k] * v[k]
            b[r] = -Jdq[r] - 2.0 * gain * jv - gain * gain * e[r]
        else:
            b[r] = -gain * e[r]


@numba.njit(**_JIT)
def row_space(J, c, A, b):  # noqa: ANN001, ANN201
    """Rows A[:r] u = b[:r] with the solutions of J u = c in the least-squares sense, A orthonormal; returns r.

    Pivoted modified Gram–Schmidt on the rows of J (m, n): J = R Q with Q (r, n) orthonormal, rows whose
    remainder is below 1e-9 of the largest row norm dropped (rank r); then Q u = R⁺ c, R = J Qᵀ (m, r), by the
    normal equations RᵀR y = Rᵀ c (Cholesky): Qᵀ R⁺ = J⁺, the SVD's Vᵀ_r u = S_r⁻¹ U_rᵀ c
    (:func:`_row_space` on a fresh scratch)."""
    m, n = J.shape
    return _row_space(J, c, A, b, np.empty(_row_space_size(m, n)))


@numba.njit(**_JIT)
def _row_space_size(m, n):  # noqa: ANN001, ANN202
    """The scratch size of :func:`_row_space` for J (m, n): its copy, the row norms and flags, R (m, ≤ m),
    RᵀR and its right-hand side."""
    return m * n + 2 * m + m * m + m * m + m


@numba.njit(**_JIT)
def _row_space(J, c, A, b, work):  # noqa: ANN001, ANN202
    """:func:`row_space` with its scratch ``work`` (:func:`_row_space_size`; contents on entry do not matter)."""
    m, n = J.shape
    W = cview(work, 0, (m, n))
    for i in range(m):
        for k in range(n):
            W[i, k] = J[i, k]
    o = m * n
    norms, used = work[o:o + m], work[o + m:o + 2 * m]  # (used: 1.0 for a row taken)
    o += 2 * m
    top = 0.0
    for i in range(m):
        s = 0.0
        for k in range(n):
            s += J[i, k] * J[i, k]
        top = max(top, np.sqrt(s))
    tol = 1e-9 * max(top, 1e-300)
    used[:] = 0.0
    r = 0
    for _ in range(m):
        best, bi = -1.0, -1
        for i in range(m):
            if used[i] == 0.0:
                s = 0.0
                for k in range(n):
                    s += W[i, k] * W[i, k]
                norms[i] = np.sqrt(s)
                if norms[i] > best:
                    best, bi = norms[i], i
        if bi < 0 or best <= tol:
            break
        used[bi] = 1.0
        for k in range(n):
            A[r, k] = W[bi, k] / best
        for i in range(m):
            if used[i] == 0.0:
                p = 0.0
                for k in range(n):
                    p += W[i, k] * A[r, k]
                for k in range(n):
                    W[i, k] -= p * A[r, k]
        r += 1
    R = cview(work, o, (m, r))
    o += m * r
    for i in range(m):
        for j in range(r):
            s = 0.0
            for k in range(n):
                s += J[i, k] * A[j, k]
            R[i, j] = s
    G, y = cview(work, o, (r, r)), work[o + r * r:o + r * r + r]  # RᵀR y = Rᵀ c
    G[:, :] = 0.0
    y[:] = 0.0
    for a in range(r):
        for i in range(m):
            y[a] += R[i, a] * c[i]
            for j in range(r):
                G[a, j] += R[i, a] * R[i, j]
    spd_solve(G, y)  # G y = Rᵀ c
    for a in range(r):
        b[a] = y[a]
    return r


@numba.njit(**_JIT)
def sliding_plane_rows(X, axes, T, Tdot, support, joint, placement, kind, axis, F, ax, second, v, ref, gain, A, b,  # noqa: ANN001, ANN201
                       work):
    """Rows A[:r] u = b[:r] (returns r) of the sliding-plane equality (4.61): the compact plane rows [n; d] of the
    frame axis ``ax`` (1, 2, 3: x, y, z) through the frame origin (F (4, 3, W) filled here), J_π of (4.56), on
    their row space (:func:`row_space`). Velocity level c = −g e, acceleration level c = −J̇_π q̇ − 2 g J_π q̇ −
    g² e, with e = π − π_ref against ``ref`` (4,) (empty: e = 0). ``work``: :func:`equality_scratch`."""
    site_jets(X, axes, T, Tdot, support, joint, placement, kind, axis, F)
    return _sliding_from_jets(F, ax, second, v, ref, gain, A, b, work)


@numba.njit(**_JIT)
def _sliding_from_jets(F, ax, second, v, ref, gain, A, b, work):  # noqa: ANN001, ANN202
    """:func:`sliding_plane_rows` after its site jets F (4, 3, W); ``work``: :func:`equality_scratch`."""
    W = F.shape[2]
    P = cview(work, 20, (4, W))
    _plane(F[0], F[ax], P)
    o = 20 + 4 * W
    c = work[o:o + 4]
    for i in range(4):
        e = P[i, 0] - ref[i] if (gain > 0.0 and ref.shape[0] == 4) else 0.0
        if second:
            jv = 0.0
            for k in range(3, W):
                jv += P[i, k] * v[k - 3]
            c[i] = -P[i, 2] - 2.0 * gain * jv - gain * gain * e
        else:
            c[i] = -gain * e
    return _row_space(P[:, 3:], c, A, b, work[o + 4:])


HELD, SLIDING = 0, 1  # the kinds of :func:`contact_equality_rows`'s items


@numba.njit(**_JIT)
def contact_equality_rows(X, axes, T, Tdot, support, joint, placement, kind, axis, F, spec, gains, refs, second, v,  # noqa: ANN001, ANN201
                          E, f, counts, work):
    """The rows of k contact equalities stacked in order into E, f (returns their total; counts (k,) each one's):
    item i's frame jets are F[4i:4i + 4] (origin, x, y, z axes of its site, all filled by one site-jets pass);
    ``spec[i]`` = (kind, plane axis 1–3, has a reference): :data:`HELD` → :func:`held_frame_rows`'s 6 rows
    (reference pose refs[i] (8,)), :data:`SLIDING` → :func:`sliding_plane_rows`'s rows on the plane's row space
    (reference compact rows refs[i, :4]); ``gains`` (k,) [1/s]. E needs 6 rows per held frame, 4 per plane.
    ``work``: :func:`equality_scratch` (the caller's, reused from step to step)."""
    site_jets(X, axes, T, Tdot, support, joint, placement, kind, axis, F)
    r = 0
    for i in range(spec.shape[0]):
        s0 = 4 * i
        Fi = F[s0:s0 + 4]
        if spec[i, 0] == HELD:
            ref = refs[i, :8] if spec[i, 2] else refs[i, :0]
            _held_from_jets(X[joint[s0]], placement[s0], Fi, second, v, ref, gains[i], E[r:r + 6], f[r:r + 6], work)
            c = 6
        else:
            ref = refs[i, :4] if spec[i, 2] else refs[i, :0]
            c = _sliding_from_jets(Fi, spec[i, 1], second, v, ref, gains[i], E[r:r + 4], f[r:r + 4], work)
        counts[i] = c
        r += c
    return r


@numba.njit(**_JIT)
def support_vertices(X, axes, T, Tdot, support, joint, placement, kind, axis, M, fixed, V,  # noqa: ANN001, ANN201
                     fw, iw):
    """The hull vertices' x-y jets V[:m] (m, 2, W) counter-clockwise (returns m) of the fixed points ``fixed``
    (f, 3) (value only) and of the contact sites (``joint`` … ``axis``, their point jets into M (c, 3, W));
    ``fw``, ``iw``: :func:`support_scratch`."""
    nf, nc = fixed.shape[0], joint.shape[0]
    if nc:
        site_jets(X, axes, T, Tdot, support, joint, placement, kind, axis, M)
    k = nf + nc
    pts = cview(fw, 0, (k, 2))
    for i in range(nf):
        pts[i, 0], pts[i, 1] = fixed[i, 0], fixed[i, 1]
    for i in range(nc):
        pts[nf + i, 0], pts[nf + i, 1] = M[i, 0, 0], M[i, 1, 0]
    order = iw[:k + 1]
    m = _hull_kernel(pts, order, iw[k + 1:2 * k + 1], iw[2 * k + 1:4 * k + 2])
    for i in range(m):
        k = order[i]
        for a in range(2):  # (element loops, not slice copies: cheaper to compile)
            for w in range(V.shape[2]):
                V[i, a, w] = 0.0 if k < nf else M[k - nf, a, w]
        if k < nf:
            V[i, 0, 0], V[i, 1, 0] = fixed[k, 0], fixed[k, 1]
    return m


@numba.njit(**_JIT)
def com_support_rows(X, axes, T, Tdot, support, joint, placement, kind, axis, M, fixed, V, fw, iw,  # noqa: ANN001, ANN201
                     cjoint, cplacement, ckind, caxis, CJ, weights, C, margin, out):
    """The CoM rows (4.62)/(4.62') out[:m] (m, W) on the hull of :func:`support_vertices` (returns m; V, fw, iw
    its buffers): the CoM jet C (3, W) = Σ weights_i CJ_i over the body CoM sites (``cjoint`` … ``caxis``, jets
    into CJ)."""
    m = support_vertices(X, axes, T, Tdot, support, joint, placement, kind, axis, M, fixed, V, fw, iw)
    site_jets(X, axes, T, Tdot, support, cjoint, cplacement, ckind, caxis, CJ)
    weighted_jet(CJ, np.int64(0), weights, C)  # (an int64, not the literal 0: one specialization)
    W = V.shape[2]
    _com_rows(V[:m], C[:2], margin, out[:m], cview(fw, 2 * (fixed.shape[0] + joint.shape[0]), (4, W)))
    return m


@numba.njit(**_JIT)
def support_area_row(X, axes, T, Tdot, support, joint, placement, kind, axis, M, fixed, V, fw, iw,  # noqa: ANN001, ANN201
                     out):
    """The support-polygon area's jet out (W,) [A, Ȧ, J̇_A q̇, J_A] (the shoelace form of (4.41), J_A (4.54)) on
    the hull of :func:`support_vertices` (V, fw, iw its buffers); returns the hull's vertex count."""
    m = support_vertices(X, axes, T, Tdot, support, joint, placement, kind, axis, M, fixed, V, fw, iw)
    _area(V[:m], out)
    return m


@numba.njit(**_JIT)
def plane_task_rows(X, axes, T, Tdot, support, joint, placement, kind, axis, F, ax, target, first, out):  # noqa: ANN001, ANN201
    """The plane-plane task's jets out (4, W) [e, ė, ë₀, J]: the compact rows [n; d] of the frame axis ``ax`` (1, 2,
    3: x, y, z) through the frame origin (F (4, 3, W) its frame jets, filled here) minus ``target`` (4,) (the
    target plane's compact rows): π̃ = π(q) − π_d (4.55), J_π (4.56); ``first``: ė = ë₀ = 0 (velocity level)."""
    site_jets(X, axes, T, Tdot, support, joint, placement, kind, axis, F)
    _plane(F[0], F[ax], out)
    for i in range(4):
        out[i, 0] -= target[i]
        if first:
            out[i, 1] = 0.0
            out[i, 2] = 0.0


@numba.njit(**_JIT)
def point_distance_row(X, axes, T, Tdot, support, joint, placement, kind, axis, P, value, dot, ddot, target, out):  # noqa: ANN001, ANN201
    """The jet out (W,) of e = ||p − c|| − ``target`` [m] for the robot point of the site (P (1, 3, W) its jets,
    filled here) and the moving point c given as pure quaternions (4,): ``value``, ``dot``, ``ddot`` (c, ċ, c̈):
    value, total rate ė = J q̇ + ρ, total drift, J (:func:`~wbcvfi.engine.contacts_compiled.point_distance_jet`)."""
    site_jets(X, axes, T, Tdot, support, joint, placement, kind, axis, P)
    c = np.empty((3, 3))
    for r in range(3):
        c[r, 0], c[r, 1], c[r, 2] = value[1 + r], dot[1 + r], ddot[1 + r]
    _distance(P[0], c, out)
    out[0] -= target


@numba.njit(**_JIT)
def base_map(E, n_base, w, regularization, P, F):  # noqa: ANN001, ANN201
    """P (n, n) and F (m, n) of :func:`~wbcvfi.engine.contacts.unactuated_base_map` for contact rows E (m, n),
    weights w (n − n_base,); returns the rank of the base columns E_b (P, F unset if it is below n_base).

    KKT [[AᵀA + ε tr(AᵀA)/m I, E_b], [E_bᵀ, 0]] [F; μ] = [[0, Aᵀ W], [I, 0]], A = W E_jᵀ; P = I − Eᵀ F."""
    m, n = E.shape
    Eb = np.ascontiguousarray(E[:, :n_base].T)  # (n_base, m): its rank by the pivoted Gram–Schmidt
    Q, y = np.zeros((n_base, m)), np.zeros(n_base)
    rank = row_space(Eb, np.zeros(n_base), Q, y)
    if rank < n_base:
        return rank
    nj = n - n_base
    G = np.zeros((m, m))  # AᵀA = E_j W² E_jᵀ
    for a in range(m):
        for c in range(a, m):
            s = 0.0
            for k in range(nj):
                s += E[a, n_base + k] * E[c, n_base + k] * w[k] * w[k]
            G[a, c] = s
            G[c, a] = s
    tr = 0.0
    for a in range(m):
        tr += G[a, a]
    K = np.zeros((m + n_base, m + n_base))
    for a in range(m):
        for c in range(m):
            K[a, c] = G[a, c]
    for a in range(m):
        K[a, a] += regularization * tr / m
        for j in range(n_base):
            K[a, m + j] = E[a, j]
            K[m + j, a] = E[a, j]
    rhs = np.zeros((m + n_base, n))
    for a in range(m):
        for k in range(nj):
            rhs[a, n_base + k] = E[a, n_base + k] * w[k] * w[k]
    for j in range(n_base):
        rhs[m + j, j] = 1.0
    sol = np.linalg.solve(K, rhs)
    for a in range(m):
        for k in range(n):
            F[a, k] = sol[a, k]
    for i in range(n):  # P = I − Eᵀ F by rows: each entry's sum over a in order, the row's entries independent
        for j in range(n):
            P[i, j] = 0.0
        P[i, i] = 1.0
        for a in range(m):
            eai = E[a, i]
            for j in range(n):
                P[i, j] -= eai * F[a, j]
    return rank
