"""The runner's row log (wbcvfi.runner.rowlog) against the per-row dictionary log it replaced (the oracle below:
one entry per row and step, as wbcvfi.runner.loop wrote them through the Recorder before)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from wbcvfi.engine.items import Monitor
from wbcvfi.runner.rowlog import RowLog
from wbcvfi.sim import Recorder


def _oracle(constraints, steps):
    """The former loop: per step a dict row:/dist:/viol:/von: per row (later names overwrite earlier ones),
    units and bounds per row and step, groups from the first step."""
    rec, units, bounds, groups = Recorder(), {}, {}, {}
    for k, (mons, enforced) in enumerate(steps):
        if k == 0:
            groups = {c.name: list(m.names) for c, m in zip(constraints, mons)}
        rowvals = {}
        for c, mon in zip(constraints, mons):
            on = c.name in enforced
            for i, nm in enumerate(mon.names):
                viol = float(mon.violation[i])
                rowvals[f"row:{nm}"], rowvals[f"dist:{nm}"] = float(mon.value[i]), float(mon.distance[i])
                rowvals[f"viol:{nm}"] = viol
                rowvals[f"von:{nm}"] = viol if on else 0.0
                units[nm] = mon.unit
                bounds[nm] = float(mon.bound[i])
        rec.record(**rowvals)
    return rec.arrays(), list(units), units, bounds, groups


def _steps(rng, constraints, sizes, T):
    out = []
    for k in range(T):
        mons = []
        for c, (names, unit) in zip(constraints, sizes):
            n = len(names)
            value = rng.normal(size=n)
            dist = None if k % 3 == 0 else rng.normal(size=n)  # None: the distance is the value (Monitor)
            viol = np.maximum(rng.normal(size=n), 0.0)
            if n:
                viol[0] = -0.0 if k % 2 else 0.0  # signed zeros kept as the oracle keeps them
            mons.append(Monitor(list(names), value, rng.normal(size=n) + k, viol, unit, dist))
        enforced = {c.name for j, c in enumerate(constraints) if (k + j) % 2 == 0}
        out.append((mons, enforced))
    return out


def test_the_row_log_gives_the_per_row_log_exactly():
    rng = np.random.default_rng(7)
    constraints = [SimpleNamespace(name=n) for n in ("coal", "empty", "joints", "tilt")]
    sizes = [(("coal:a|b", "coal:c|d", "shared"), "m"), ((), "m"), (("q1", "q2", "shared", "q1"), "rad"),
             (("tilt",), "rad")]  # "shared" in two constraints, "q1" twice in one: the first place, the last value
    steps = _steps(rng, constraints, sizes, 9)
    log = RowLog(constraints)
    for mons, enforced in steps:
        log.append(mons, enforced)
    sig, names, units, bounds, groups = _oracle(constraints, steps)
    got = log.signals()
    assert list(got) == list(sig)
    for key in sig:
        assert got[key].dtype == sig[key].dtype and got[key].shape == sig[key].shape
        assert np.array_equal(np.signbit(got[key]), np.signbit(sig[key])) and np.array_equal(got[key], sig[key]), key
    gu, gb = log.units_bounds()
    assert log.row_names() == names and gu == units and list(gu) == list(units) and gb == bounds
    assert list(gb) == list(bounds) and log.groups() == groups


def test_the_row_log_refuses_rows_that_change_between_steps():
    constraints = [SimpleNamespace(name="c")]
    log = RowLog(constraints)
    log.append([Monitor(["a", "b"], np.zeros(2), np.zeros(2), np.zeros(2), "m")], {"c"})
    with pytest.raises(KeyError, match="'b'.*'c'|'c'.*'b'"):
        log.append([Monitor(["a", "c"], np.zeros(2), np.zeros(2), np.zeros(2), "m")], {"c"})
    with pytest.raises(KeyError):
        log.append([Monitor(["a"], np.zeros(1), np.zeros(1), np.zeros(1), "m")], {"c"})


def test_no_step_logs_no_rows():
    log = RowLog([SimpleNamespace(name="c")])
    assert log.signals() == {} and log.row_names() == [] and log.groups() == {} and log.units_bounds() == ({}, {})
