"""Sample-axis helpers shared by the dynamics routes: (n,) or (N, n) inputs, chunked evaluation."""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from wbcvfi.errors import ShapeError

DEFAULT_CHUNK = 256
"""Samples per vectorised chunk: keeps the (chunk, bodies, 6, n) work arrays cache-sized."""


def as_batch(arrays: Sequence[tuple[str, np.ndarray | None, int]]) -> tuple[list[np.ndarray | None], bool]:
    """Bring (name, array, size) inputs to (N, size); all non-None arrays must agree on N.

    Returns the arrays and whether the inputs were single samples (1-D).
    """
    out: list[np.ndarray | None] = []
    dims = set()
    count = set()
    for name, a, size in arrays:
        if a is None:
            out.append(None)
            continue
        a = np.asarray(a, dtype=float)
        if a.ndim not in (1, 2) or a.shape[-1] != size:
            raise ShapeError(f"{name} must have shape ({size},) or (N, {size}), got {a.shape}")
        if not np.isfinite(a).all():
            raise ShapeError(f"{name} contains NaN or inf")
        dims.add(a.ndim)
        a2 = a[None] if a.ndim == 1 else a
        count.add(a2.shape[0])
        out.append(a2)
    if len(dims) > 1 or len(count) > 1:
        raise ShapeError("inputs must be all single samples (n,) or all batches (N, n) of the same N")
    return out, dims == {1}


def chunked(fn: Callable[..., tuple[np.ndarray, ...]], arrays: list[np.ndarray | None],
            chunk: int = DEFAULT_CHUNK) -> tuple[np.ndarray, ...]:
    """Evaluate ``fn`` on slices of at most ``chunk`` samples and concatenate its outputs."""
    n = next(a.shape[0] for a in arrays if a is not None)
    if n <= chunk:
        return fn(*arrays)
    parts = [fn(*(None if a is None else a[s:s + chunk] for a in arrays)) for s in range(0, n, chunk)]
    return tuple(np.concatenate([p[k] for p in parts], axis=0) for k in range(len(parts[0])))


def unbatch(out: tuple[np.ndarray, ...], single: bool) -> tuple[np.ndarray, ...]:
    """Drop the sample axis of every output when the inputs were single samples."""
    return tuple(o[0] for o in out) if single else out
