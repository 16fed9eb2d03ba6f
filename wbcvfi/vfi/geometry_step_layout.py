"""The packed tables of the coal step (:class:`~wbcvfi.vfi.geometry_step.CoalStep`): the layouts of its three
arrays (AF float64, AI int64, AB bool: the pairs' static tables, the stages' scratch, the query's arrays, the
parameters, the forward pass's static tables and the rows' scratch), the offsets kept in ``dims`` and the compiled
views that unpack them (inline: no call, no copy; :func:`~wbcvfi.address_table.cview`: no meminfo, so they also
compile in the kernels without reference counting)."""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from wbcvfi.address_table import cview

__all__: list[str] = []

_JIT = {"cache": True, "nogil": True}


def _layouts(k: int, g: int, nr: int, nf: int, nc: int, nv: int) -> dict[str, list[tuple[str, tuple[int, ...]]]]:
    """The fields of the packed arrays, in order (the numba unpackers below take them in this order)."""
    return {
        "I": [("pg", (k, 2)), ("gk", (g,)), ("fv_start", (g,)), ("fv_count", (g,)), ("cv_start", (g,)),
              ("cv_count", (g,)), ("slot", (k,)), ("joints", (k, 2)), ("row_pair", (nr,)), ("env_of_row", (nr,)),
              ("kind", (g,)), ("geom_joint", (g,))],
        "F": [("grad", (g,)), ("ghl", (g,)), ("fv_reach", (g,)), ("cv_reach", (g,)), ("FV", (nf, 3)), ("CV", (nc, 3)),
              ("centre", (g, 3)), ("radius", (g,)), ("half", (g, 3)), ("plane", (g, 4)), ("box_half", (g, 3)),
              ("reach", (g,)), ("coh_margin", (2,))],
        "B": [("flat", (g,)), ("eligible", (k,))],
        "SF": [("P", (nr, 2, 3)), ("D", (k,)), ("T1", (k, 3, 2)), ("T2", (k, 3, 2)), ("d_row", (nr,)), ("gaps", (nr,)),
               ("env_v", (nr, 3)), ("env_a", (nr, 3)), ("env_om", (nr, 3)), ("zeta", (nr,)),
               ("acc", (nr,)), ("zeta_dot", (nr,))],
        "SI": [("kinds", (k, 2)), ("plane_side", (nr,))],
        "SB": [("face", (k, 2)), ("known", (k,)), ("ok", (nr,))],
        "QF": [("R", (g, 3, 3)), ("pos", (g, 3)), ("lb", (k,)), ("d", (k,)), ("p1", (k, 3)), ("n", (k, 3)),
               ("d0", (k,)), ("M0", (k, 2, 12))],
        "QB": [("active", (k,)), ("read", (k,)), ("bad", (k,)), ("measured", (k,))],
    }


#: the entries of the packed ``dims`` (int64) after (k, g, nr, nf, nc, extra, nv): the offsets of SF, QF, prm in
#: AF = [F | SF | QF | prm | KF], of SI in AI = [I | SI | KI], of SB, QB in AB = [B | SB | QB], of the broad phase's
#: fields in F and in I, whether shapes translate (1/0), the offsets of the forward pass's static tables KI (parent,
#: jtype, qidx, vidx, jnv) in AI and KF (basis, S_local) in AF (copies of the pass's ``kin_tables``), the number
#: of joints, the offsets of the temporal bound's fields in F (reach, coh_margin) and in QF (d0, M0) and whether the
#: step uses that bound (1/0, set by ``StepSetup._arm``; :mod:`wbcvfi.vfi.geometry_coherence`)
_OFFSETS = ("SF", "QF", "prm", "SI", "SB", "QB", "F_broad", "I_broad", "moving", "KI", "KF", "nj", "F_coh", "Q_coh",
            "coherent")


def _views(buf: np.ndarray, fields: list[tuple[str, tuple[int, ...]]]) -> dict[str, np.ndarray]:
    out, at = {}, 0
    for name, shape in fields:
        size = int(np.prod(shape))
        out[name] = buf[at:at + size].reshape(shape)
        at += size
    return out


def _pack(fields: list[tuple[str, tuple[int, ...]]], values: dict[str, np.ndarray], dtype: Any) -> np.ndarray:
    return np.concatenate([np.asarray(values[name], dtype=dtype).reshape(-1) for name, _ in fields]
                          + [np.zeros(0, dtype)])


@numba.njit(inline="always", **_JIT)
def _take(A, at, n):  # noqa: ANN001, ANN202
    return A[at:at + n], at + n


@numba.njit(inline="always", **_JIT)
def _unpack_static(I, F, B, k, g, nr, nf, nc):  # noqa: ANN001, ANN201, PLR0914
    """The static tables (the order of :func:`_layouts`' I, F, B)."""
    at = 0
    pg, at = _take(I, at, 2 * k)
    gk, at = _take(I, at, g)
    fv_start, at = _take(I, at, g)
    fv_count, at = _take(I, at, g)
    cv_start, at = _take(I, at, g)
    cv_count, at = _take(I, at, g)
    slot, at = _take(I, at, k)
    joints, at = _take(I, at, 2 * k)
    row_pair, at = _take(I, at, nr)
    env_of_row, at = _take(I, at, nr)
    at = 0
    grad, at = _take(F, at, g)
    ghl, at = _take(F, at, g)
    fv_reach, at = _take(F, at, g)
    cv_reach, at = _take(F, at, g)
    FV, at = _take(F, at, 3 * nf)
    CV, at = _take(F, at, 3 * nc)
    flat, eligible = B[:g], B[g:g + k]
    return (cview(pg, 0, (k, 2)), gk, fv_start, fv_count, cv_start, cv_count, slot, cview(joints, 0, (k, 2)), row_pair,
            env_of_row, grad, ghl, fv_reach, cv_reach, cview(FV, 0, (nf, 3)), cview(CV, 0, (nc, 3)), flat, eligible)


@numba.njit(inline="always", **_JIT)
def _unpack_stage(SF, SI, SB, k, nr, nv):  # noqa: ANN001, ANN201
    """The per-step arrays (the order of :func:`_layouts`' SF, SI, SB)."""
    at = 0
    P, at = _take(SF, at, 6 * nr)
    D, at = _take(SF, at, k)
    T1, at = _take(SF, at, 6 * k)
    T2, at = _take(SF, at, 6 * k)
    d_row, at = _take(SF, at, nr)
    gaps, at = _take(SF, at, nr)
    env_v, at = _take(SF, at, 3 * nr)
    env_a, at = _take(SF, at, 3 * nr)
    env_om, at = _take(SF, at, 3 * nr)
    zeta, at = _take(SF, at, nr)
    acc, at = _take(SF, at, nr)
    zeta_dot, at = _take(SF, at, nr)
    return (cview(P, 0, (nr, 2, 3)), D, cview(T1, 0, (k, 3, 2)), cview(T2, 0, (k, 3, 2)), d_row, gaps,
            cview(env_v, 0, (nr, 3)), cview(env_a, 0, (nr, 3)), cview(env_om, 0, (nr, 3)), zeta, acc,
            zeta_dot, cview(SI, 0, (k, 2)), SI[2 * k:2 * k + nr], cview(SB, 0, (k, 2)), SB[2 * k:3 * k],
            SB[3 * k:3 * k + nr])


@numba.njit(inline="always", **_JIT)
def _split(AF, AI, AB, dims):  # noqa: ANN001, ANN202
    """(F, SF, QF, prm, I, SI, B, SB, QB) of the packed arrays (the offsets in ``dims``, :data:`_OFFSETS`)."""
    oSF, oQF, oP, oSI, oSB, oQB, oKI, oKF = dims[7], dims[8], dims[9], dims[10], dims[11], dims[12], dims[16], dims[17]
    return AF[:oSF], AF[oSF:oQF], AF[oQF:oP], AF[oP:oKF], AI[:oSI], AI[oSI:oKI], AB[:oSB], AB[oSB:oQB], AB[oQB:]


@numba.njit(inline="always", **_JIT)
def _unpack_query(QF, QB, k, g):  # noqa: ANN001, ANN202
    """The query's arrays (the order of :func:`_layouts`' QF, QB): R, pos, lb, d, p1, n, active, read, bad,
    measured."""
    at = 0
    R, at = _take(QF, at, 9 * g)
    pos, at = _take(QF, at, 3 * g)
    lb, at = _take(QF, at, k)
    d, at = _take(QF, at, k)
    p1, at = _take(QF, at, 3 * k)
    n, at = _take(QF, at, 3 * k)
    return (cview(R, 0, (g, 3, 3)), cview(pos, 0, (g, 3)), lb, d, cview(p1, 0, (k, 3)), cview(n, 0, (k, 3)), QB[:k],
            QB[k:2 * k], QB[2 * k:3 * k], QB[3 * k:4 * k])


@numba.njit(inline="always", **_JIT)
def _unpack_broad(F, I, dims):  # noqa: ANN001, ANN202
    """The broad phase's tables (the last fields of :func:`_layouts`' F and I): centre, radius, kind, half, plane,
    box_half, pg, and geom_joint."""
    g, at, ai = dims[1], dims[13], dims[14]
    centre, at = _take(F, at, 3 * g)
    radius, at = _take(F, at, g)
    half, at = _take(F, at, 3 * g)
    plane, at = _take(F, at, 4 * g)
    box_half, at = _take(F, at, 3 * g)
    return (cview(centre, 0, (g, 3)), radius, I[ai:ai + g], cview(half, 0, (g, 3)), cview(plane, 0, (g, 4)),
            cview(box_half, 0, (g, 3)), cview(I, 0, (dims[0], 2)), I[ai + g:ai + 2 * g])


@numba.njit(inline="always", **_JIT)
def _unpack_kin(AI, AF, dims):  # noqa: ANN001, ANN202
    """The forward pass's static tables (parent, jtype, qidx, vidx, jnv, basis, S_local) packed in KI and KF."""
    nv, ki, kf, nj = dims[6], dims[16], dims[17], dims[18]
    basis = cview(AF, kf, (nj, 4, 8))
    S_local = cview(AF, kf + 32 * nj, (nv, 8))
    return (AI[ki:ki + nj], AI[ki + nj:ki + 2 * nj], AI[ki + 2 * nj:ki + 3 * nj], AI[ki + 3 * nj:ki + 4 * nj],
            AI[ki + 4 * nj:ki + 5 * nj], basis, S_local)


@numba.njit(inline="always", **_JIT)
def _unpack_scratch(AF, AI, dims):  # noqa: ANN001, ANN202
    """The scratch of :func:`_rows_jets` (float64, int64): the ends of AF and AI, after KF and KI."""
    nv, ki, kf, nj = dims[6], dims[16], dims[17], dims[18]
    return AF[kf + 32 * nj + 8 * nv:], AI[ki + 5 * nj:]
