"""Shared helpers of the dynamics reports: output folders, JSON, a periodic status line, timing,
single-threaded BLAS for small-matrix timing, and the coefficient of multiple correlation."""

from __future__ import annotations

import contextlib
import ctypes
import glob
import json
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

__all__ = ["prepare_out", "write_json", "Status", "time_calls", "stats", "single_threaded_blas", "cmc", "pyplot"]


def prepare_out(out: str | os.PathLike) -> Path:
    """Create (if needed) and return the output folder."""
    path = Path(out)
    path.mkdir(parents=True, exist_ok=True)
    return path


def _plain(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (np.floating, float)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def write_json(path: Path, data: dict) -> dict:
    """Write ``data`` (numpy scalars/arrays converted; NaN/inf as null) and return the plain dict."""
    plain = _plain(data)
    path.write_text(json.dumps(plain, indent=2) + "\n")
    return plain


class Status:
    """Periodic status line on stderr (at most every ``every`` seconds, plus the final one)."""

    def __init__(self, label: str, total: int, every: float = 1.0, stream: Any = None) -> None:
        self.label, self.total, self.every = label, max(int(total), 1), every
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = self.last = time.perf_counter()

    def update(self, done: int, extra: str = "") -> None:
        now = time.perf_counter()
        if now - self.last < self.every and done < self.total:
            return
        self.last = now
        frac = min(done / self.total, 1.0)
        bar = "#" * int(20 * frac) + "-" * (20 - int(20 * frac))
        msg = f"[{self.label}] [{bar}] {done}/{self.total} {now - self.t0:6.1f} s {extra}"
        print(msg, file=self.stream, flush=True)


def save_report(data: dict, out: str | os.PathLike | None, default: str | os.PathLike, *, quiet: bool = False) -> Path:
    """Write a benchmark's JSON to ``out`` (``default`` if None), creating the folder; prints the path."""
    path = Path(out) if out is not None else Path(default)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, data)
    if not quiet:
        print(f"wrote {path}")
    return path


def time_calls(fn: Callable[[], Any], count: int, warmup: int = 20) -> np.ndarray:
    """Wall time of ``count`` calls of ``fn`` [us], after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    out = np.empty(count)
    clock = time.perf_counter
    for k in range(count):
        t0 = clock()
        fn()
        out[k] = clock() - t0
    return out * 1e6


def stats(t: np.ndarray) -> dict[str, float]:
    """mean, std, median and p90 of timings."""
    return {"mean": float(np.mean(t)), "std": float(np.std(t)), "median": float(np.median(t)),
            "p90": float(np.percentile(t, 90))}


def _openblas_threads() -> tuple[Callable[[int], None] | None, Callable[[], int] | None]:
    import numpy

    base = os.path.join(os.path.dirname(numpy.__file__), os.pardir, "numpy.libs")
    for lib_path in glob.glob(os.path.join(base, "*openblas*")):
        try:
            lib = ctypes.CDLL(lib_path)
        except OSError:
            continue
        for setter, getter in (("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
                               ("openblas_set_num_threads64_", "openblas_get_num_threads64_"),
                               ("openblas_set_num_threads", "openblas_get_num_threads")):
            if hasattr(lib, setter) and hasattr(lib, getter):
                return getattr(lib, setter), getattr(lib, getter)
    return None, None


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[bool]:
    """Run numpy's OpenBLAS on one thread inside the block (restored after); yields whether it could.

    The DQGP's products are small (tens of rows); BLAS threads only add synchronisation there,
    and on a shared 2-core machine they made timings 2-3x slower and erratic.
    """
    setter, getter = _openblas_threads()
    if setter is None or getter is None:
        yield False
        return
    before = int(getter())
    setter(1)
    try:
        yield True
    finally:
        setter(before)


def cmc(a: np.ndarray, b: np.ndarray) -> float:
    """Coefficient of multiple correlation of two waveforms (Ferrari et al. 2010), in [0, 1].

    With G = 2 waveforms y_g over F frames, ybar_f the mean at frame f and ybar the grand mean:
    CMC = sqrt(1 - [sum (y_gf - ybar_f)^2 / (F (G - 1))] / [sum (y_gf - ybar)^2 / (G F - 1)]).
    A ratio above 1 (waveforms less alike than noise around their mean) gives 0; two constant,
    identical waveforms give 1.
    """
    y = np.stack([np.asarray(a, dtype=float), np.asarray(b, dtype=float)])
    G, F = y.shape
    within = np.sum((y - y.mean(axis=0)) ** 2) / (F * (G - 1))
    total = np.sum((y - y.mean()) ** 2) / (G * F - 1)
    if total <= 0.0:
        return 1.0 if within <= 0.0 else 0.0
    ratio = within / total
    return float(np.sqrt(1.0 - ratio)) if ratio < 1.0 else 0.0


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt
