"""Per-step logging of a run: named arrays appended each step, stacked at the end."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["Recorder"]


class Recorder:
    """Collects one value per step for each named signal; ``arrays()`` stacks them as (T, ...)."""

    def __init__(self) -> None:
        self._data: dict[str, list[Any]] = {}
        self.steps = 0

    def record(self, **signals: Any) -> None:
        """Append one step; every call should give the same signal names (missing ones are an error)."""
        data = self._data
        if self.steps and signals.keys() != data.keys():
            missing = set(data) ^ set(signals)
            raise KeyError(f"signals differ from earlier steps: {sorted(missing)}")
        for k, val in signals.items():
            lst = data.get(k)
            if lst is None:
                lst = data[k] = []
            # scalars as Python floats (an array per scalar per step cost ~0.5 µs each), arrays copied
            lst.append(float(val) if isinstance(val, (float, int, np.floating, np.integer)) else
                       np.array(val, dtype=float, copy=True))
        self.steps += 1

    def arrays(self) -> dict[str, np.ndarray]:
        """Signals stacked along a new first axis (T, ...)."""
        return {k: np.array(v, dtype=float) if v and isinstance(v[0], float) else np.stack(v)
                for k, v in self._data.items()}

    @staticmethod
    def save_npz(path: str, cases: Mapping[str, Mapping[str, np.ndarray]]) -> None:
        """Write ``{case: {signal: array}}`` as one .npz with keys ``"<case>/<signal>"``."""
        flat = {f"{case}/{name}": arr for case, sig in cases.items() for name, arr in sig.items()}
        np.savez_compressed(path, **flat)
