"""Python's cyclic collector is kept out of the control step (wbcvfi.engine.realtime, the runner's loop)."""

from __future__ import annotations

import gc
from pathlib import Path

import pytest

from wbcvfi.engine import Controller
from wbcvfi.engine.realtime import CollectBetweenSteps
from wbcvfi.runner.config import expand_cases, load_experiment
from wbcvfi.runner.loop import run_case

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


@pytest.fixture
def low_threshold():
    """A generation-0 threshold of 20 objects: automatic collections then land in nearly every step."""
    old, enabled = gc.get_threshold(), gc.isenabled()
    gc.set_threshold(20, 10, 10)
    gc.enable()
    yield
    gc.set_threshold(*old)
    if not enabled:
        gc.disable()


def test_between_steps_collects_young_generations_on_cpythons_schedule(low_threshold):
    keep = []
    with CollectBetweenSteps(full_on_exit=False) as steps:
        assert not gc.isenabled()
        gc.collect()  # (counts from zero)
        assert steps.between_steps() == -1  # nothing pending
        keep += [[i] for i in range(25)]  # 25 new containers > the threshold of 20
        assert gc.get_count()[0] > 20
        assert steps.between_steps() == 0
        assert gc.get_count()[0] < 5
        for _ in range(12):  # generation 1 is due once more than 10 young collections have run
            keep += [[i] for i in range(25)]
            steps.between_steps()
        assert steps.collections[1] >= 1 and steps.collections[0] >= 10
    assert gc.isenabled()


def test_the_collector_state_is_restored_when_it_was_off():
    gc.disable()
    try:
        with CollectBetweenSteps(full_on_exit=True):
            pass
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_interleaved_loops_restore_the_collector_when_the_last_ends():
    """Two loops (threads of one worker) that end in the other order than they began: the collector stays off
    until both have ended, then is on again (a per-loop saved state would leave it off for good)."""
    assert gc.isenabled()
    a, b = CollectBetweenSteps(), CollectBetweenSteps()
    a.__enter__()
    b.__enter__()
    a.__exit__(None, None, None)
    assert not gc.isenabled()
    b.__exit__(None, None, None)
    assert gc.isenabled()


def test_no_collection_inside_a_runner_step(low_threshold):
    """With the collector due every few objects, the runner's steps (after the warm-up) run without one, and the
    collections happen between them. The engine's step frees about what it allocates, so each step here also keeps
    a few new objects (as a controller that keeps a history would): without CollectBetweenSteps, a collection
    then starts inside every few steps."""
    path = EXPERIMENTS / "cup_on_table_velocity.yaml"
    cfg = expand_cases(load_experiment(path), file=str(path))["cqp"]
    cfg["time"]["duration"] = 0.3
    calls, in_step, counts, kept = [0], [False], {"in": 0, "out": 0}, []
    original = Controller.step

    def step(self, *args, **kwargs):
        calls[0] += 1
        in_step[0] = calls[0] > 1  # (the first call is warm_up's: it compiles, outside the timed loop)
        try:
            kept.extend([i] for i in range(60))
            return original(self, *args, **kwargs)
        finally:
            in_step[0] = False

    def callback(phase, info):
        if phase == "start":
            counts["in" if in_step[0] else "out"] += 1

    Controller.step = step
    gc.callbacks.append(callback)
    try:
        res = run_case(cfg, progress=None)
    finally:
        gc.callbacks.remove(callback)
        Controller.step = original
    assert len(res.signals["step_us"]) >= 20
    assert counts["in"] == 0, counts
    assert counts["out"] >= 10, counts  # the young generations were collected, between the steps
