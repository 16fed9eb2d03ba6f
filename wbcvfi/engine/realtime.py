"""Python's cyclic garbage collector kept out of the control step.

CPython's collector runs when enough container objects have been allocated, inside whichever call allocates
the next one. On this project's machine a young-generation collection in the runner's loop costs ~0.05–0.6 ms
and a full one ~0.1 s. The engine's step frees about what it allocates, so few collections start inside it
(2 of 1,500 sovfi steps before this module; the logging between steps triggers the rest), but a full one
that does makes that step ~100 ms: the one thing the hard caps of the QP cannot bound.

:class:`CollectBetweenSteps` turns the automatic collector off for a loop and collects the young
generations between steps, where a real-time loop schedules such work:

    with CollectBetweenSteps() as gc_steps:
        for k in range(steps):
            u = ctrl.step(q, v, t)     # never interrupted by the collector
            ...                        # log, integrate
            gc_steps.between_steps()   # young generations, when as many objects are pending as CPython's
                                       # own threshold would have collected

Generations 0 and 1 are collected on CPython's own schedule (its thresholds); the oldest generation is not
collected inside the loop (its full pass is the 0.1 s one): the automatic collector, back on after the loop,
runs it when it is due (``full_on_exit=True`` runs it at once instead). Objects that only the full pass frees
(cycles that reach the oldest generation) therefore wait until after the loop; a full pass after a shipped run
finds ~200–250 such objects. Nothing else changes: reference counting frees every other object at once, as
always.
"""

from __future__ import annotations

import gc
import threading
from types import TracebackType

__all__ = ["CollectBetweenSteps"]

# the collector's switch is process-wide: loops in several threads (a multi-threaded Dask worker) share it, and
# the state from before the first of them is restored when the last one ends, whatever order they end in
_LOCK = threading.Lock()
_OPEN = [0, False]  # [loops inside, the collector's state before the first]


class CollectBetweenSteps:
    """Context manager: the automatic collector off inside, young generations collected by
    :meth:`between_steps`, the collector's previous state restored when the last open one exits (loops in
    several threads share the process-wide switch).

    Args:
        full_on_exit: also run one full collection when the loop ends (default False: the automatic collector
            runs it when due; a full pass costs ~0.07–0.14 s after a shipped run).
    """

    def __init__(self, *, full_on_exit: bool = False) -> None:
        self.full_on_exit = full_on_exit
        self.collections = [0, 0]  # young collections run by between_steps: generation 0 only, 0 and 1
        self._t0, self._t1 = 700, 10

    def __enter__(self) -> "CollectBetweenSteps":
        t0, t1, _ = gc.get_threshold()
        self._t0, self._t1 = max(int(t0), 1), max(int(t1), 1)
        with _LOCK:
            if _OPEN[0] == 0:
                _OPEN[1] = gc.isenabled()
                gc.disable()
            _OPEN[0] += 1
        return self

    def between_steps(self) -> int:
        """Collect generation 0 (and 1 when its own threshold is reached) if CPython would have by now;
        returns the generation collected, or -1 if none was due."""
        c0, c1, _ = gc.get_count()
        if c0 <= self._t0:
            return -1
        gen = 1 if c1 > self._t1 else 0  # (CPython's rule: a generation is due when its count passes its threshold)
        gc.collect(gen)
        self.collections[gen] += 1
        return gen

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        with _LOCK:
            _OPEN[0] -= 1
            if _OPEN[0] == 0 and _OPEN[1]:
                gc.enable()
        if self.full_on_exit and exc_type is None:
            gc.collect()
