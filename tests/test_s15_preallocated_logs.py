"""The run logs write into preallocated rows (wbcvfi.sim.log.Chunks): the same arrays as the list-of-copies logs
they replaced (the oracle below), shape errors at the step that breaks them, and no memory kept per step
(tracemalloc: the heap does not grow with the number of steps once a block is allocated)."""

from __future__ import annotations

import tracemalloc
from types import SimpleNamespace

import numpy as np
import pytest

from wbcvfi.engine.items import Monitor
from wbcvfi.runner.rowlog import RowLog
from wbcvfi.sim import Recorder
from wbcvfi.sim.log import Chunks


def _list_oracle(values):
    """The former Recorder's arrays: each step's value copied as float, stacked at the end."""
    if isinstance(values[0], (float, int, np.floating, np.integer)):
        return np.array([float(v) for v in values], dtype=float)
    return np.stack([np.array(v, dtype=float, copy=True) for v in values])


@pytest.mark.parametrize("expect", [1, 7, 1024, 100000])
@pytest.mark.parametrize("n", [1, 6, 2048 + 8193])
def test_chunks_hold_every_row_across_blocks(expect, n):
    rng = np.random.default_rng(n + expect)
    rows = rng.normal(size=(n, 2, 3))
    rows[::7] = -0.0  # signed zeros kept
    c = Chunks((2, 3), expect=expect)
    for r in rows:
        c.append(r)
    got = c.array()
    assert got.shape == (n, 2, 3) and got.dtype == np.float64 and len(c) == n
    assert np.array_equal(got, rows) and np.array_equal(np.signbit(got), np.signbit(rows))
    for k in {0, n // 2, n - 1}:
        assert np.array_equal(c.row(k), rows[k])
    c.row(n - 1)[:] = 5.0  # rows are writeable views (the after-loop replacement)
    assert np.all(c.array()[-1] == 5.0)
    with pytest.raises(IndexError):
        c.row(n)
    got[0] = 99.0  # array() is a copy
    assert not np.any(c.array()[0] == 99.0)


def test_chunks_next_row_and_bool_rows():
    c = Chunks((3,), expect=2)
    for k in range(5):
        c.next_row()[:] = k
    assert np.array_equal(c.array(), np.repeat(np.arange(5.0), 3).reshape(5, 3))
    b = Chunks((), bool, expect=3)
    flags = [True, False, True, True, False]
    for f in flags:
        b.append(f)
    assert b.array().dtype == bool and b.array().tolist() == flags
    assert Chunks((4,)).array().shape == (0, 4)


def test_recorder_gives_the_former_arrays_exactly():
    rng = np.random.default_rng(3)
    steps = [dict(t=0.01 * k, q=rng.normal(size=6), flag=bool(k % 2), i=k, f32=np.float32(k) / 3,
                  m=rng.normal(size=(2, 2)), b=np.array([k % 2 == 0, True])) for k in range(2500)]
    rec = Recorder(expect=100)
    for s in steps:
        rec.record(**s)
    got = rec.arrays()
    assert list(got) == list(steps[0])
    for key in steps[0]:
        want = _list_oracle([s[key] for s in steps])
        assert got[key].dtype == want.dtype and got[key].shape == want.shape, key
        assert np.array_equal(got[key], want), key


def test_recorder_refuses_a_signal_that_changes_shape():
    rec = Recorder()
    rec.record(t=0.0, q=np.zeros(3))
    with pytest.raises(ValueError, match="'q'.*shape"):
        rec.record(t=1.0, q=np.zeros(4))
    with pytest.raises(ValueError, match="'q'"):
        rec.record(t=1.0, q=2.0)  # (a scalar would broadcast into the row silently)
    with pytest.raises(ValueError, match="'t'"):
        rec.record(t=np.zeros(2), q=np.zeros(3))
    with pytest.raises(KeyError):
        rec.record(t=1.0)
    assert rec.arrays()["q"].shape == (1, 3)


def _growth(fn, warm: int, more: int) -> int:
    """Traced memory growth [bytes] over ``more`` calls of ``fn`` after ``warm`` calls."""
    for _ in range(warm):
        fn()
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for _ in range(more):
            fn()
        return tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()


def test_the_logs_keep_nothing_per_step():
    """1,500 steps after the first block: the heap grows by less than 2 kB (the list-of-copies logs kept ~130 B per
    array and step: ~0.8 MB here for the Recorder alone)."""
    q = np.ones(7)
    rec = Recorder(expect=4000)
    assert _growth(lambda: rec.record(t=0.5, q=q, v=q, u=q, e=q[:3], phase=1.0), 10, 1500) < 2000
    mons = [Monitor(["a", "b", "c"], np.ones(3), np.zeros(3), np.zeros(3), "m"),
            Monitor(["j"], np.ones(1), np.zeros(1), np.zeros(1), "rad")]
    log = RowLog([SimpleNamespace(name="c"), SimpleNamespace(name="j")], expect=4000)
    assert _growth(lambda: log.append(mons, {"c"}), 10, 1500) < 2000
    c = Chunks((), expect=4000)
    assert _growth(lambda: c.append(1.5), 10, 1500) < 2000


def test_the_row_log_reads_back_a_logged_step():
    log = RowLog([SimpleNamespace(name="c")], expect=2)
    for k in range(5):
        log.append([Monitor(["a", "b"], np.array([k, -k], float), np.zeros(2), np.array([0.0, k]), "m",
                            np.array([2.0 * k, 1.0]))], {"c"})
    assert len(log) == 5
    assert np.array_equal(log.logged(3, 0), [[3.0, -3.0], [6.0, 1.0], [0.0, 3.0]])
    assert log.last(0).value.tolist() == [4.0, -4.0]
