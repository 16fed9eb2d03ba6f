"""Constant tables and small batched helpers of :mod:`wbcvfi.kinematics.model` (index/sign tables of
the Hamilton and cross-product operators, the adjoint tensor, per-site and per-primitive tables)."""

from __future__ import annotations

from typing import Any, NamedTuple, Sequence

import numpy as np

from wbcvfi.dq import algebra as dqa

_CROSS_I1 = np.array([2, 3, 1, 6, 7, 5])
_CROSS_I2 = np.array([3, 1, 2, 7, 5, 6])
_IP8, _SP8, _IM8, _SM8 = dqa._IP8, dqa._SP8, dqa._IM8, dqa._SM8
_HSP8 = 0.5 * _SP8  # 1/2 H+8 (exact: scaling by a power of two)
_TABLE_CACHE = 256  # site tables kept per Kinematics (the cache is cleared when full)


def _cross6_tensor() -> np.ndarray:
    """E (64, 8): _cross6(a, b) = vec(a b^T) @ E (only the imaginary parts of a and b enter)."""
    E = np.zeros((8, 8, 8))
    eye = np.eye(8)
    for a in (1, 2, 3, 5, 6, 7):
        for b in (1, 2, 3, 5, 6, 7):
            E[a, b] = _cross6(eye[a], eye[b])
    return E.reshape(64, 8)


def _adjoint_tensor(h: np.ndarray) -> np.ndarray:
    """T (64, 8) with vec8(x h x*) = vec(x x^T) @ T (the quadratic form B(e_a, e_b) = e_a h e_b*)."""
    eye = np.eye(8)
    return dqa.mul(dqa.mul(eye[:, None, :], h), dqa.conj(eye[None, :, :])).reshape(64, 8)


def _gather_tables(fn: Any, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(idx, sign) with fn(a) = a[..., idx] * sign for a linear map fn whose entries are signed components."""
    eye = np.eye(m)
    cols = np.stack([fn(eye[c]) for c in range(m)], axis=-1)  # (..., m): coefficient of a_c in each entry
    if (np.count_nonzero(cols, axis=-1) > 1).any():
        raise AssertionError("not a signed gather")
    idx = np.argmax(np.abs(cols), axis=-1)
    return idx, np.take_along_axis(cols, idx[..., None], axis=-1)[..., 0]


# Primitives of a site s on joint j (value quadratic in the joint pose x_j, one contraction per site):
#   point p = translation(x_j P_s), line L = (x_j P_s) k (x_j P_s)* (Plücker line along axis k),
#   direction l = primary part of L (depends on P(x_j) only).
# Jacobian rows (one per DOF k, world axis xi_k = omega_k + eps v_k):
#   point: omega_k x p + v_k,   direction: omega_k x l,   line: xi_k x L (DQ cross product),
# all linear in the primitive: value @ C, with C built once per update from the cross-product matrices S8(xi_k).
def _polarised(Q: Any, m_in: int) -> np.ndarray:
    """T (m_in, m_in, m) with Q(x) = sum_ab x_a x_b T[a, b] for a quadratic map Q of x (m_in,)."""
    eye = np.eye(m_in)
    U = eye[:, None, :] + eye[None, :, :]
    W = eye[:, None, :] - eye[None, :, :]
    return 0.25 * (Q(U) - Q(W))


def _primary_outer(T: np.ndarray) -> np.ndarray:
    """A symmetric quadratic form T (8, 8, m) without dual-dual terms on the 32 products P(x)_a x_b: (32, m)."""
    if np.abs(T[4:, 4:]).max() > 1e-14:
        raise AssertionError("quadratic form has dual-dual terms")
    out = T[:4].copy()
    out[:, 4:] += np.swapaxes(T[4:, :4], 0, 1)
    return out.reshape(32, -1)


class _Batch(NamedTuple):
    """Constants of a batch of sites evaluated together (one query, or every query of the last step): joint
    indices (K,), quadratic forms (K, 32, 9) of the primitives (points and directions padded to 8 components)
    on the 32 products P(x_j) (x) x_j, DOF masks (K, n, 8) and (K, 2n, 8), the point flags (K,) (a 1 in
    component 8 adds the axis velocity v_k; None: no points) and the rows of each query."""

    joints: np.ndarray
    tensor: np.ndarray
    mask: np.ndarray
    mask2: np.ndarray
    point: Any
    index: dict  # query key -> (start, stop, m)


class _PrimTable(NamedTuple):
    """One primitive query (sites kept alive: the key holds their ids) and its batch constants."""

    key: tuple
    sites: tuple
    kind: str
    batch: _Batch


def _concat_batches(tabs: Sequence[_PrimTable]) -> _Batch:
    bs = [t.batch for t in tabs]
    index, start = {}, 0
    for t in tabs:
        k = len(t.batch.joints)
        index[t.key] = (start, start + k, 8 if t.kind == "line" else 4)
        start += k
    kinds = {t.kind for t in tabs}
    point = None if "point" not in kinds else np.concatenate([np.full(len(t.batch.joints), float(t.kind == "point")) for t in tabs])
    return _Batch(np.concatenate([b.joints for b in bs]), np.ascontiguousarray(np.concatenate([b.tensor for b in bs])),
                  np.concatenate([b.mask for b in bs]), np.concatenate([b.mask2 for b in bs]), point, index)


_FUSE_MAX_SITES = 512  # a step's queries are evaluated together up to this many sites
_FIRST_ROWS: dict[int, np.ndarray] = {}


def _first_rows(n: int) -> np.ndarray:
    """Rows value, 0, rows of a second-order slab of width n."""
    if n not in _FIRST_ROWS:
        _FIRST_ROWS[n] = np.r_[0, 1, 4:4 + n]
    return _FIRST_ROWS[n]


_S8_IDX, _S8_SGN = _gather_tables(dqa.crossmatrix8, 8)
# C[b, k, a] = S8(xi_k)[a, b], gathered from the rows [Xi; Xi_dot] transposed: xi^T[_C8_IDX] * _C8_SGN
_C8_IDX, _C8_SGN = _S8_IDX.T.copy(), _S8_SGN.T.copy()


class _SiteTable(NamedTuple):
    """Constants of one site list: the sites (kept alive: the cache key is their ids), joint indices,
    H-8 of the placements (vec8(x_joint p) = right @ vec8(x_joint)), half the support mask."""

    sites: tuple
    resolved: list
    joints: np.ndarray
    right: np.ndarray
    hmask: np.ndarray


def _cross6(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """DQ cross product of pure DQs (..., 8): omega_a x omega_b + eps (omega_a x v_b + v_a x omega_b)."""
    # index form of the 3-D cross product, per block: (u x w)_i = u_{i+1} w_{i+2} - u_{i+2} w_{i+1}
    i1, i2 = _CROSS_I1, _CROSS_I2
    ap, bp = a[..., i1], b[..., i2]
    am, bm = a[..., i2], b[..., i1]
    out = np.zeros(np.broadcast_shapes(a.shape, b.shape))
    out[..., 1:4] = ap[..., :3] * bp[..., :3] - am[..., :3] * bm[..., :3]
    out[..., 5:8] = (ap[..., :3] * bp[..., 3:] - am[..., :3] * bm[..., 3:]) + (ap[..., 3:] * bp[..., :3] - am[..., 3:] * bm[..., :3])
    return out
