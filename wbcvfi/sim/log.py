"""Per-step logging of a run: named values written each step into preallocated blocks, stacked at the end.

A control loop that logs should not allocate for its logs at every step. Arrays kept per step make the heap grow
through the whole run, and every page it grows into is a page fault and a cache line the next control step
misses (``docs/PERFORMANCE.md``, session 15: the SOVFI arm's first run in a process took ~7,200 minor page
faults in its 1,500-step loop and ran ~4 µs a step slower than a second run in the same process, which reuses the
freed memory). :class:`Chunks` writes each step's row into blocks of rows allocated, and written once (so their
pages are mapped), before the rows are needed; nothing else is kept.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["Chunks", "Recorder"]

_SCALARS = (float, int, np.floating, np.integer)


class Chunks:
    """Rows of one shape and dtype appended into blocks of preallocated rows.

    Args:
        shape: the shape of one row (``()`` for scalars).
        dtype: the rows' dtype (values are converted as numpy's assignment converts them).
        expect: the number of rows expected (the first block's size, at most 8192; later blocks hold 2048).
    """

    def __init__(self, shape: tuple[int, ...] = (), dtype: Any = float, *, expect: int = 1024) -> None:
        self.shape, self.dtype = tuple(int(s) for s in shape), np.dtype(dtype)
        self._first = max(1, min(int(expect), 8192))
        self._blocks: list[np.ndarray] = []
        self._block: np.ndarray | None = None
        self._j = self._cap = 0  # next row of the current block, its number of rows
        self.n = 0

    def _grow(self) -> None:
        rows = self._first if not self._blocks else 2048
        fill = np.nan if self.dtype.kind in "fc" else 0
        self._block = np.full((rows, *self.shape), fill, dtype=self.dtype)  # (written: its pages mapped now)
        self._blocks.append(self._block)
        self._j, self._cap = 0, rows

    def next_row(self) -> np.ndarray:
        """A view of the next row, to be written by the caller (counted as appended)."""
        if self._j == self._cap:
            self._grow()
        row = self._block[self._j]  # type: ignore[index]
        self._j += 1
        self.n += 1
        return row

    def append(self, value: Any) -> None:
        """Append one row (a scalar, or an array of ``shape``; numpy's assignment rules otherwise)."""
        if self._j == self._cap:
            self._grow()
        self._block[self._j] = value  # type: ignore[index]
        self._j += 1
        self.n += 1

    def __len__(self) -> int:
        return self.n

    def row(self, k: int) -> np.ndarray:
        """A view of row ``k`` (0 ≤ k < len), writeable."""
        if not 0 <= k < self.n:
            raise IndexError(f"row {k} of {self.n}")
        first = self._first
        if k < first:
            return self._blocks[0][k]
        b, j = divmod(k - first, 2048)
        return self._blocks[1 + b][j]

    def array(self) -> np.ndarray:
        """The rows appended so far, (len, *shape), a new array."""
        if not self._blocks:
            return np.empty((0, *self.shape), dtype=self.dtype)
        return np.concatenate([*self._blocks[:-1], self._blocks[-1][: self._j]])  # (the last block's rows written)


class Recorder:
    """Collects one value per step for each named signal; ``arrays()`` stacks them as (T, ...) float arrays.

    Args:
        expect: the number of steps expected (the size of the first preallocated block, :class:`Chunks`).
    """

    def __init__(self, *, expect: int = 1024) -> None:
        self._data: dict[str, Chunks] = {}
        self._expect = expect
        self.steps = 0

    def record(self, **signals: Any) -> None:
        """Append one step; every call should give the same signal names (missing ones are an error) and each
        signal the shape of its first step (a ValueError otherwise)."""
        data = self._data
        if self.steps and signals.keys() != data.keys():
            missing = set(data) ^ set(signals)
            raise KeyError(f"signals differ from earlier steps: {sorted(missing)}")
        for k, val in signals.items():
            shape = val.shape if type(val) is np.ndarray else (() if isinstance(val, _SCALARS) else np.shape(val))
            rows = data.get(k)
            if rows is None:
                rows = data[k] = Chunks(shape, float, expect=self._expect)
            elif shape != rows.shape:
                raise ValueError(f"signal {k!r}: shape {shape}, earlier steps {rows.shape}")
            rows.append(val)
        self.steps += 1

    def arrays(self) -> dict[str, np.ndarray]:
        """Signals stacked along a new first axis (T, ...)."""
        return {k: c.array() for k, c in self._data.items()}

    @staticmethod
    def save_npz(path: str, cases: Mapping[str, Mapping[str, np.ndarray]]) -> None:
        """Write ``{case: {signal: array}}`` as one .npz with keys ``"<case>/<signal>"``."""
        flat = {f"{case}/{name}": arr for case, sig in cases.items() for name, arr in sig.items()}
        np.savez_compressed(path, **flat)
