"""Compiled (numba) row assembly of :class:`~wbcvfi.vfi.geometry_pairs.CollisionPairs` (stage 2 of
:mod:`wbcvfi.vfi.geometry_compiled`): the jets of the body-fixed row points, ḋ = nᵀ(J_c2 − J_c1) q̇ + ζ, and at
second order J̇q̇ = nᵀ(A2 − A1) + κ with the normal-rate/sliding term κ of
:func:`~wbcvfi.vfi.geometry_features.curvature_terms` (its minimum-norm 4×4 solve by a Jacobi pseudo-inverse),
ζ̇ = nᵀ(a_env2 − a_env1) + κ_env, and for a contact row d̈_v = nᵀ(A2 − A1) + 2 (ω_B × n)ᵀ(V2 − V1)
(:mod:`wbcvfi.vfi.geometry_rows`); the compiled broad phase; :class:`CompiledPairRows`, the tables of one
scene and its query. The numpy modules are the test oracle (``tests/test_coal_compiled.py``).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from wbcvfi.address_table import JIT_NO_REFCOUNT, cview
from wbcvfi.vfi.compiled import world_point_jets
from wbcvfi.vfi.geometry_coherence import _world_centre
from wbcvfi.vfi.geometry_compiled import _G_FLAT, _classify, _flat_table, _geometry_kind, _reach
from wbcvfi.vfi.geometry_features import DEFAULT_NORMAL_TOL
from wbcvfi.vfi.geometry_results import failed_queries, finish_query  # (the failure checks; re-exported)
from wbcvfi.vfi.geometry_rows import contact_vertices

__all__ = ["CompiledPairRows", "failed_queries", "finish_query"]

_JIT = {"cache": True, "nogil": True}
_JIT_NO_RC = JIT_NO_REFCOUNT  # (no reference counting: kernels that allocate nothing; wbcvfi.address_table)


#: :func:`_assemble`'s ``clean`` for a fresh Jd: no flags, every row's J block written
_FRESH = np.zeros(0, np.bool_)


@numba.njit(**_JIT_NO_RC)
def _cross(a, b, out):  # noqa: ANN001, ANN202
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@numba.njit(**_JIT_NO_RC)
def _dot3(a, b):  # noqa: ANN001, ANN202
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@numba.njit(**_JIT)
def _pinv_sym(M, rcond, out):  # noqa: ANN001, ANN202
    """Pseudo-inverse of a small symmetric positive semi-definite M (m, m) into ``out``: cyclic Jacobi
    eigen-decomposition M = V diag(λ) Vᵀ (for such M the eigenvalues are the singular values), then
    V diag(1/λ for λ > rcond · max λ, else 0) Vᵀ — numpy.linalg.pinv's cut-off, without a LAPACK call."""
    m = M.shape[0]
    _pinv_sym_into(M, rcond, out, np.empty((m, m)), np.empty((m, m)))


@numba.njit(**_JIT_NO_RC)
def _pinv_sym_into(M, rcond, out, A, V):  # noqa: ANN001, ANN202
    """:func:`_pinv_sym` with its scratch A, V (m, m) given (overwritten)."""
    m = M.shape[0]
    for p in range(m):
        for q in range(m):
            A[p, q] = M[p, q]
            V[p, q] = 1.0 if p == q else 0.0
    for _ in range(60):
        off = 0.0
        for p in range(m):
            for q in range(p + 1, m):
                off += A[p, q] * A[p, q]
        scale = 0.0
        for p in range(m):
            scale += A[p, p] * A[p, p]
        if off <= 1e-32 * scale or off == 0.0:
            break
        for p in range(m):
            for q in range(p + 1, m):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
                c = 1.0 / np.sqrt(t * t + 1.0)
                sn = t * c
                for r in range(m):  # A ← Jᵀ A J
                    arp, arq = A[r, p], A[r, q]
                    A[r, p], A[r, q] = c * arp - sn * arq, sn * arp + c * arq
                for r in range(m):
                    apr, aqr = A[p, r], A[q, r]
                    A[p, r], A[q, r] = c * apr - sn * aqr, sn * apr + c * aqr
                for r in range(m):
                    vrp, vrq = V[r, p], V[r, q]
                    V[r, p], V[r, q] = c * vrp - sn * vrq, sn * vrp + c * vrq
    lmax = 0.0
    for p in range(m):
        lmax = max(lmax, abs(A[p, p]))
    out[:, :] = 0.0
    for p in range(m):
        lam = A[p, p]
        if lam > rcond * lmax and lam > 0.0:
            inv = 1.0 / lam
            for r in range(m):
                for c2 in range(m):
                    out[r, c2] += V[r, p] * inv * V[c2, p]


@numba.njit(**_JIT_NO_RC)
def _kappa(n, D, u, om1, om2, T1, T2, face1, face2, W, same_pair):  # noqa: ANN001, ANN202
    """κ of one pair (geometry_features.curvature_terms): the minimum-norm sliding rates τ of
    GᵀG τ = −Gᵀu − [(ω1 × T1)ᵀw; (ω2 × T2)ᵀw], then κ = ṅᵀu + nᵀ(ω2 × T2σ2 − ω1 × T1σ1).
    W: scratch (:func:`_kappa_scratch`), overwritten; ``same_pair``: the last call was for the same T1, T2, so
    (GᵀG)⁺ in W is reused (κ_static and κ with the environment's motion of one row)."""
    G, w, b, cx, col, M, Mp, tau, wd, s1, s2, nd, c1, c2, A, V = W
    for a in range(3):
        G[a, 0], G[a, 1], G[a, 2], G[a, 3] = T1[a, 0], T1[a, 1], T2[a, 0], T2[a, 1]
    for a in range(3):
        w[a] = D * n[a]
    for c in range(4):
        for a in range(3):
            col[a] = G[a, c]
        _cross(col, w, cx)
        b[c] = -_dot3(col, u) - (_dot3(om1, cx) if c < 2 else _dot3(om2, cx))
    if not same_pair:
        for r in range(4):
            for c in range(4):
                M[r, c] = G[0, r] * G[0, c] + G[1, r] * G[1, c] + G[2, r] * G[2, c]
        _pinv_sym_into(M, 1e-10, Mp, A, V)
    for r in range(4):
        tau[r] = 0.0
    for r in range(4):
        for c in range(4):
            tau[r] += Mp[r, c] * b[c]
    for a in range(3):
        s1[a] = G[a, 0] * tau[0] + G[a, 1] * tau[1]
        s2[a] = G[a, 2] * tau[2] + G[a, 3] * tau[3]
        wd[a] = u[a] + s1[a] + s2[a]
    for a in range(3):
        nd[a] = 0.0
    if face1:
        _cross(om1, n, nd)
    elif face2:
        _cross(om2, n, nd)
    elif abs(D) > 1e-9:
        nw = _dot3(n, wd)
        for a in range(3):
            nd[a] = (wd[a] - nw * n[a]) / D
    _cross(om2, s2, c2)
    _cross(om1, s1, c1)
    return _dot3(nd, u) + _dot3(n, c2) + _dot3(n, c1)


#: the float64 size of :func:`_kappa_scratch`'s buffer
KAPPA_SCRATCH = 12 + 27 + 8 + 64


@numba.njit(inline="always", **_JIT)
def _kappa_scratch(w):  # noqa: ANN001, ANN202
    """The scratch arrays of :func:`_kappa`: views of the float64 buffer w (≥ :data:`KAPPA_SCRATCH`, 1-d)."""
    v3, v4, m4 = cview(w, 12, (9, 3)), cview(w, 39, (2, 4)), cview(w, 47, (4, 4, 4))
    return (cview(w, 0, (3, 4)), v3[0], v4[0], v3[1], v3[2], m4[0], m4[1], v4[1], v3[3], v3[4], v3[5], v3[6],
            v3[7], v3[8], m4[2], m4[3])


@numba.njit(**_JIT_NO_RC)
def _assemble(axes, Tw, Tdot, support, joints, pair, P, n, ok, plane_side, env_rows, env_v, env_a, env_om,
              second, curvature, moving_env, D, T1, T2, face, known, same_tol, d_row, d, unused_offset,
              Jd, jc, zeta, acc, zeta_dot, fs, ks, clean):  # noqa: ANN001, ANN201
    """Row Jacobians Jd[:, jc:jc + nv] (Jd (rows, ≥ jc + nv), C-contiguous: e.g. the jets' J block, jc = 3, written
    in place), ζ, J̇q̇ and ζ̇ (rows,) from the row points P (rows, 2, 3) (module docstring);
    contact rows that move like their witness row are switched off (ok, d_row, plane_side updated).
    fs (float64, ≥ 3 (3 + nv) + 12 + 18 rows + :data:`KAPPA_SCRATCH`), ks (int64, ≥ 1): the caller's scratch,
    1-d, C-contiguous (:meth:`CompiledPairRows.scratch_sizes`), overwritten. Compiled without numba's reference counting (``_nrt=False``, as :func:`_classify`).
    ``clean`` (bool, (rows,) or empty): for a Jd that the caller keeps from call to call, whether row r's J block
    is all zeros; such a row without derivatives is not written again (the humanoid's 522 rows x 34 columns: 142 KB
    of zeros a step); updated here. Empty: every block written (a fresh Jd)."""
    nr, nv = P.shape[0], axes.shape[0]
    k = D.shape[0]
    nj = 3 * (3 + nv)
    jet = cview(fs, 0, (1, 3, 3 + nv))  # (views of the caller's scratch: no allocation)
    vec = cview(fs, nj, (4, 3))
    pt, cx, u, uf = vec[0:1], vec[1], vec[2], vec[3]
    jn = ks[0:1]
    VAO = cview(fs, nj + 12, (3, nr, 2, 3))  # (the body points' velocities, accelerations, angular velocities:
    V, A, Om = VAO[0], VAO[1], VAO[2]  # read at ok rows only, zeroed there: a world side stays at rest)
    W = _kappa_scratch(fs[nj + 12 + 18 * nr:])
    flags = clean.shape[0] == nr and nr > 0
    for r in range(nr):
        if not ok[r]:
            if not (flags and clean[r]):  # (a kept Jd's block already zero: not written again)
                Jd[r, jc:jc + nv] = 0.0
                if flags:
                    clean[r] = True
            continue
        Jd[r, jc:jc + nv] = 0.0  # (a slice fill: ~3x faster than an element loop at a column offset)
        if flags:
            clean[r] = False
        V[r] = 0.0
        A[r] = 0.0
        Om[r] = 0.0
        i = pair[r]
        for side in range(2):
            j = joints[i, side]
            if j <= 0:
                continue
            sg = 1.0 if side == 1 else -1.0
            if not second:  # only J: world_point_jets' columns dp/dq̇_c = ω_c × p + v_c (c supported, else 0),
                # projected on n as below (the same expressions: bit-identical), without its rates
                n0, n1, n2 = n[i, 0], n[i, 1], n[i, 2]
                p0, p1, p2 = P[r, side, 0], P[r, side, 1], P[r, side, 2]
                zc = sg * (n0 * 0.0 + n1 * 0.0 + n2 * 0.0)
                for c in range(nv):
                    if support[j, c]:
                        ax = axes[c]
                        J0 = ax[1] * p2 - ax[2] * p1 + ax[3]
                        J1 = ax[2] * p0 - ax[0] * p2 + ax[4]
                        J2 = ax[0] * p1 - ax[1] * p0 + ax[5]
                        Jd[r, jc + c] += sg * (n0 * J0 + n1 * J1 + n2 * J2)
                    else:
                        Jd[r, jc + c] += zc
                continue
            for a in range(3):  # (element loops, not slice copies: cheaper to compile)
                pt[0, a] = P[r, side, a]
            jn[0] = j
            world_point_jets(axes, Tw, Tdot, support, jn, pt, jet)
            for c in range(nv):
                Jd[r, jc + c] += sg * (n[i, 0] * jet[0, 0, 3 + c] + n[i, 1] * jet[0, 1, 3 + c] + n[i, 2] * jet[0, 2, 3 + c])
            for a in range(3):
                V[r, side, a] = jet[0, a, 1]
                A[r, side, a] = jet[0, a, 2]
                Om[r, side, a] = Tw[j, a]
    for r in range(k, nr):  # a contact row moving like its witness row adds nothing (and degrades the QP)
        if ok[r]:
            dev = 0.0
            for c in range(nv):
                dev = max(dev, abs(Jd[r, jc + c] - Jd[pair[r], jc + c]))
            if dev <= same_tol:
                ok[r] = False
                Jd[r, jc:jc + nv] = 0.0
                if flags:
                    clean[r] = True
                d_row[r] = d[pair[r]] + unused_offset
                plane_side[r] = -1
    zeta[:] = 0.0
    acc[:] = 0.0
    zeta_dot[:] = 0.0
    for r in range(nr):
        if not ok[r]:
            continue
        i = pair[r]
        nn = n[i]
        env = env_rows[r] >= 0
        if env:
            zeta[r] = _dot3(nn, env_v[r])
        if not second:
            continue
        acc[r] = nn[0] * (A[r, 1, 0] - A[r, 0, 0]) + nn[1] * (A[r, 1, 1] - A[r, 0, 1]) + nn[2] * (A[r, 1, 2] - A[r, 0, 2])
        if env:
            zeta_dot[r] = _dot3(nn, env_a[r])
        for a in range(3):
            u[a] = V[r, 1, a] - V[r, 0, a]
            uf[a] = u[a] + (env_v[r, a] if env else 0.0)
        om1 = Om[r, 0]
        om2 = Om[r, 1]  # the environment side at rest
        om2_full = env_om[r] if env else Om[r, 1]
        if r < k:
            if curvature and known[r]:
                ks = _kappa(nn, D[r], u, om1, om2, T1[r], T2[r], face[r, 0], face[r, 1], W, False)
                acc[r] += ks
                if moving_env:
                    zeta_dot[r] += _kappa(nn, D[r], uf, om1, om2_full, T1[r], T2[r], face[r, 0], face[r, 1], W,
                                          True) - ks
        elif plane_side[r] >= 0:
            _cross(om1 if plane_side[r] == 0 else om2, nn, cx)
            ks = 2.0 * _dot3(cx, u)
            acc[r] += ks
            if moving_env:
                _cross(om1 if plane_side[r] == 0 else om2_full, nn, cx)
                zeta_dot[r] += 2.0 * _dot3(cx, uf) - ks


@numba.njit(**_JIT_NO_RC)
def _box_separation(R, box_half, g1, g2, dc0, dc1, dc2):  # noqa: ANN001, ANN202
    """The largest separation [m] of the oriented bounding boxes of geometries g1, g2 (centre line dc = c2 − c1 [m],
    by components) along the centre line and the 6 box axes (BroadPhase): |a·dc| − Σ h1_i |a·e1_i| − Σ h2_i |a·e2_i|
    (the axis a as scalars: no scratch)."""
    length = np.sqrt(dc0 * dc0 + dc1 * dc1 + dc2 * dc2)
    best = -np.inf
    for axis in range(7):
        if axis == 0:
            if not length > 0.0:
                continue
            a0, a1, a2 = dc0 / length, dc1 / length, dc2 / length
        else:
            g = g1 if axis < 4 else g2
            col = (axis - 1) % 3
            a0, a1, a2 = R[g, 0, col], R[g, 1, col], R[g, 2, col]
        sep = abs(a0 * dc0 + a1 * dc1 + a2 * dc2)
        for g in (g1, g2):
            for j in range(3):
                sep -= box_half[g, j] * abs(a0 * R[g, 0, j] + a1 * R[g, 1, j] + a2 * R[g, 2, j])
        best = max(best, sep)
    return best


@numba.njit(inline="always", **_JIT)
def _in_frame(R, pos, g, a, o0, o1, o2):  # noqa: ANN001, ANN202
    """Component a of the point o [m] in geometry g's frame: (Rᵀ (o − p))_a."""
    return R[g, 0, a] * (o0 - pos[g, 0]) + R[g, 1, a] * (o1 - pos[g, 1]) + R[g, 2, a] * (o2 - pos[g, 2])


@numba.njit(**_JIT_NO_RC)
def _lower_bounds(R, pos, centre, radius, kind, half, plane, box_half, pg, out, cutoff=np.inf):  # noqa: ANN001, ANN201
    """Lower bounds (k,) of the pair distances (BroadPhase): bounding spheres |c1 − c2| − r1 − r2 (−inf if
    unbounded), raised to the signed distance of one side's sphere to the other side where that is a box (kind 1,
    its SDF) or a halfspace (kind 2, n·x − offset) minus the sphere's radius, and to the separation of the two
    oriented bounding boxes (:func:`_box_separation`) where both are bounded (box_half ≥ 0). A pair whose spheres'
    bound is above ``cutoff`` [m] keeps it (not raised: the coal step's broad phase, which only needs to know that
    the bound is past its threshold). Allocates nothing (the centres and points as scalars; no reference
    counting)."""
    for i in range(pg.shape[0]):
        g1, g2 = pg[i, 0], pg[i, 1]
        c00, c01, c02 = (_world_centre(R, pos, centre, g1, 0), _world_centre(R, pos, centre, g1, 1),
                         _world_centre(R, pos, centre, g1, 2))
        c10, c11, c12 = (_world_centre(R, pos, centre, g2, 0), _world_centre(R, pos, centre, g2, 1),
                         _world_centre(R, pos, centre, g2, 2))
        rs = radius[g1] + radius[g2]
        if np.isfinite(rs):
            dd = 0.0
            dd += (c00 - c10) ** 2
            dd += (c01 - c11) ** 2
            dd += (c02 - c12) ** 2
            lb = np.sqrt(dd) - rs
        else:
            lb = -np.inf
        if lb > cutoff:
            out[i] = lb
            continue
        for s in range(2):
            g, o = pg[i, s], pg[i, 1 - s]
            if kind[g] == 0 or not np.isfinite(radius[o]):
                continue
            o0, o1, o2 = (c10, c11, c12) if s == 0 else (c00, c01, c02)  # the other sphere's centre, in g's frame:
            x0, x1, x2 = (_in_frame(R, pos, g, 0, o0, o1, o2), _in_frame(R, pos, g, 1, o0, o1, o2),
                          _in_frame(R, pos, g, 2, o0, o1, o2))
            if kind[g] == 1:
                out_sq = 0.0
                emax = -np.inf
                for a in range(3):
                    e = abs(x0 if a == 0 else (x1 if a == 1 else x2)) - half[g, a]
                    emax = max(emax, e)
                    if e > 0.0:
                        out_sq += e * e
                sdf = np.sqrt(out_sq) + min(emax, 0.0)
            else:
                sdf = x0 * plane[g, 0] + x1 * plane[g, 1] + x2 * plane[g, 2] - plane[g, 3]
            lb = max(lb, sdf - radius[o])
        if box_half[g1, 0] >= 0.0 and box_half[g2, 0] >= 0.0:
            lb = max(lb, _box_separation(R, box_half, g1, g2, c10 - c00, c11 - c01, c12 - c02))
        out[i] = lb


@numba.njit(**_JIT_NO_RC)
def _broad_active(R, pos, centre, radius, kind, half, plane, box_half, pg, within, lb, active):  # noqa: ANN001, ANN201
    """The broad phase of one step: lower bounds lb (k,) (:func:`_lower_bounds`) and active = not (lb > within)."""
    _lower_bounds(R, pos, centre, radius, kind, half, plane, box_half, pg, lb)
    for i in range(lb.shape[0]):
        active[i] = not (lb[i] > within)


class CompiledPairRows:
    """The compiled tables of one :class:`~wbcvfi.vfi.geometry_pairs.CollisionPairs` (built once) and its query."""

    def __init__(self, shapes: list[Any], pair_geoms: np.ndarray, joints: np.ndarray, contact: Any,
                 slot_of: dict[int, int], n_rows: int, feature_tol: float, broad: Any) -> None:
        kinds = [_geometry_kind(g) for g in shapes]
        self.gk = np.array([c[0] for c in kinds], np.int64)
        self.grad = np.array([c[1] for c in kinds], float)
        self.ghl = np.array([c[2] for c in kinds], float)
        self.FV, self.fv_start, self.fv_count = _flat_table([c[3] for c in kinds])
        self.CV, self.cv_start, self.cv_count = _flat_table([contact_vertices(g) for g in shapes])
        self.fv_reach = _reach(self.FV, self.fv_start, self.fv_count)
        self.cv_reach = _reach(self.CV, self.cv_start, self.cv_count)
        self.flat = np.array([c[0] == _G_FLAT for c in kinds], np.bool_)
        self.pg = np.ascontiguousarray(pair_geoms, dtype=np.int64).reshape(-1, 2)
        self.joints = np.ascontiguousarray(joints, dtype=np.int64).reshape(-1, 2)
        k = len(self.pg)
        self.eligible = np.ascontiguousarray(contact.eligible, dtype=np.bool_).reshape(k)
        self.slot = np.full(k, -1, np.int64)
        for i, s in slot_of.items():
            self.slot[i] = s
        self.extra, self.margin, self.spacing = int(contact.extra), float(contact.margin), float(contact.spacing)
        self.tol, self.ntol = float(feature_tol), float(DEFAULT_NORMAL_TOL)
        self.n_rows = int(n_rows)
        self._centre = np.ascontiguousarray(broad.centre, dtype=float)
        self._radius = np.ascontiguousarray(broad.radius, dtype=float)
        self._kind = np.ascontiguousarray(broad.kind, dtype=np.int64)
        self._half = np.ascontiguousarray(broad.half, dtype=float)
        self._plane = np.ascontiguousarray(broad.plane, dtype=float)
        self._box_half = np.ascontiguousarray(broad.box_half, dtype=float)
        self._stage: dict[str, np.ndarray] | None = None  # the stage-1 arrays of :meth:`terms` (reused)
        self._fs_classify, self._ks = self.scratch(0)  # (the scratch of :meth:`classify`; ks also of :meth:`terms`)
        self._fs_terms: np.ndarray | None = None  # (the float64 scratch of :meth:`terms`' _assemble)
        self._env_masks: dict[int, np.ndarray] = {}  # rows of each moving environment shape

    def scratch_sizes(self, nv: int) -> tuple[int, int]:
        """(float64, int64) sizes of the scratch of :func:`_classify` and, with nv > 0 velocities, also of
        :func:`_assemble` (the same arrays serve both: the stages run one after the other; their docstrings give
        the sizes)."""
        m = max(1, self.extra, int(np.max(self.fv_count, initial=0)), 2 * int(np.max(self.cv_count, initial=0)))
        n_fs = 42 + 8 * m + 4 * max(self.extra, 1)
        if nv > 0:
            n_fs = max(n_fs, 3 * (3 + nv) + 12 + 18 * self.n_rows + KAPPA_SCRATCH)
        return n_fs, 10 * m

    def scratch(self, nv: int) -> tuple[np.ndarray, np.ndarray]:
        """Fresh scratch arrays (float64, int64) of :meth:`scratch_sizes`."""
        n_fs, n_ks = self.scratch_sizes(nv)
        return np.empty(n_fs), np.empty(n_ks, np.int64)

    def broad_phase(self, R: np.ndarray, pos: np.ndarray, within: float) -> tuple[np.ndarray, np.ndarray]:
        """(lower bounds (k,) [m], active (k,) bool: bound ≤ ``within`` [m]) of the broad phase (R, pos contiguous)."""
        lb, active = np.empty(len(self.pg)), np.empty(len(self.pg), np.bool_)
        _broad_active(R, pos, self._centre, self._radius, self._kind, self._half, self._plane, self._box_half, self.pg,
                      float(within), lb, active)
        return lb, active

    def lower_bounds(self, R: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """The broad phase's lower bounds (k,) [m] (:meth:`~wbcvfi.vfi.geometry_rows.BroadPhase.lower_bounds`)."""
        out = np.empty(len(self.pg))
        _lower_bounds(np.ascontiguousarray(R), np.ascontiguousarray(pos), self._centre, self._radius, self._kind,
                      self._half, self._plane, self._box_half, self.pg, out)
        return out

    def stage_arrays(self) -> dict[str, np.ndarray]:
        """Fresh (uninitialised) arrays of stage 1 (:func:`_classify`): row points P, core distances D, tangent bases
        T1, T2, face flags, known, kinds, row distances d_row, plane sides, ok, contact gaps."""
        k, nr = len(self.pg), self.n_rows
        return {"P": np.empty((nr, 2, 3)), "D": np.empty(k), "T1": np.empty((k, 3, 2)), "T2": np.empty((k, 3, 2)),
                "face": np.empty((k, 2), np.bool_), "known": np.empty(k, np.bool_), "kinds": np.empty((k, 2), np.int64),
                "d_row": np.empty(nr), "plane_side": np.empty(nr, np.int64), "ok": np.empty(nr, np.bool_),
                "gaps": np.zeros(nr)}

    def classify(self, R: np.ndarray, pos: np.ndarray, d: np.ndarray, p1: np.ndarray, n: np.ndarray,
                 active: np.ndarray, features: bool, contact_limit: float, unused_offset: float,
                 out: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """Stage 1 (:func:`_classify`): row points, features and contact rows, into ``out`` (default: fresh
        :meth:`stage_arrays`)."""
        if out is None:
            out = self.stage_arrays()
        out["gaps"].fill(0.0)
        _classify(self.pg, self.gk, self.grad, self.ghl, self.FV, self.fv_start, self.fv_count, self.fv_reach,
                  self.CV, self.cv_start, self.cv_count, self.cv_reach, self.flat, self.eligible, self.slot,
                  np.ascontiguousarray(R), np.ascontiguousarray(pos), d, p1, n, active, features,
                  float(contact_limit), self.tol, self.ntol, self.margin, self.spacing, self.extra,
                  out["P"], out["D"], out["T1"], out["T2"], out["face"], out["known"], out["kinds"], out["d_row"],
                  out["plane_side"], out["ok"], out["gaps"], float(unused_offset), self._fs_classify, self._ks)
        return out

    def terms(self, pk: Any, q: np.ndarray, v: np.ndarray | None, t: float, R: np.ndarray, pos: np.ndarray,
              d: np.ndarray, p1: np.ndarray, n: np.ndarray, active: np.ndarray, *, features: bool,
              contact_limit: float, moving: list[tuple[int, Any]], env_of_row: np.ndarray, row_pair: np.ndarray,
              unused_offset: float, same_tol: float) -> tuple[dict[str, np.ndarray], tuple]:
        """All rows from coal's results (d, p1, n) of the ``active`` pairs: stage 1, the environment's motion at
        the row points (``moving``: (environment index, shape) of the moving shapes; one motion per shape and
        step), stage 2. ``pk``: the :class:`~wbcvfi.vfi.compiled.PointKinematics` of the robot. Returns (stage-1
        arrays, reused by the next call; (d_row, Jd, ζ, J̇q̇, ζ̇), fresh)."""
        second = v is not None
        if self._stage is None:
            self._stage = self.stage_arrays()
            self._env_motion = np.zeros((3, self.n_rows, 3))  # v, a, ω of the environment at each row's point
        st = self.classify(R, pos, d, p1, n, active, features and second, contact_limit, unused_offset, self._stage)
        ok = st["ok"]
        nr = self.n_rows
        if not ok.any():  # no row with derivatives (every pair far): J = 0, ζ = J̇q̇ = ζ̇ = 0
            z = np.zeros(nr)
            return st, (st["d_row"].copy(), np.zeros((nr, pk.n)), z, z.copy() if second else None,
                        z.copy() if second else None)
        env_v, env_a, env_om = self._env_motion  # (the rows of static shapes stay zero; rows not ok are not read)
        for e, shape in moving:
            rows = self._env_masks.get(e)
            if rows is None:
                rows = self._env_masks[e] = np.flatnonzero(env_of_row == e)
            uniform = shape.uniform_motion(t)  # (a translating point obstacle: the same for every point)
            if uniform is not None:  # (ω = 0: these rows' env_om stays zero)
                env_v[rows], env_a[rows] = uniform[0], uniform[1]
            else:
                idx = rows[ok[rows]]
                env_v[idx], env_a[idx], env_om[idx] = shape.motion(t, st["P"][idx, 1])
        cs = pk.forward(q, v)
        nv = cs.axes.shape[0]
        if self._fs_terms is None or self._fs_terms.size < self.scratch_sizes(nv)[0]:
            self._fs_terms = self.scratch(nv)[0]
        Jd = np.empty((nr, nv))
        zeta, acc, zeta_dot = np.empty(nr), np.empty(nr), np.empty(nr)
        # (with a moving shape the split κ = κ_static + κ_env is formed on every row: exactly 0 on the others)
        _assemble(cs.axes, cs.T, cs.Tdot, cs.support, self.joints, row_pair, st["P"], n, ok, st["plane_side"],
                  env_of_row, env_v, env_a, env_om, second, features, bool(moving), st["D"], st["T1"], st["T2"],
                  st["face"], st["known"], float(same_tol), st["d_row"], d, float(unused_offset), Jd, 0, zeta, acc,
                  zeta_dot, self._fs_terms, self._ks, _FRESH)
        return st, (st["d_row"].copy(), Jd, zeta, acc if second else None, zeta_dot if second else None)
