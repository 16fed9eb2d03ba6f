"""Suite set-up: the engine's kernels are compiled once, before the pytest-xdist workers start.

Without this, each worker, each Dask worker of the sweep tests and each command-line subprocess that starts
before a kernel is in numba's cache compiles it again (on a fresh clone the suite spent ~2.5 min of its wall
time compiling). ``wbcvfi compile --jobs N`` (:mod:`wbcvfi.warmup`) fills the cache first: ~1.5 min on 2 cores
when the cache is cold, ~13 s when it is warm. Only the xdist controller does it, only with 2 or more workers;
``WBCVFI_TEST_COMPILE=0`` skips it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest


def pytest_sessionstart(session) -> None:  # noqa: ANN001
    config = session.config
    if hasattr(config, "workerinput") or os.environ.get("WBCVFI_TEST_COMPILE", "1") == "0":
        return
    workers = getattr(config.option, "numprocesses", None)
    if not isinstance(workers, int) or workers < 2:
        return
    jobs = min(workers, os.cpu_count() or 1)
    tic = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "wbcvfi.cli", "compile", "--jobs", str(jobs)], text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=1200)
    except subprocess.TimeoutExpired:  # (bounded: its whole process group goes, the tests compile what they need)
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
    except BaseException:  # Ctrl-C: the compile's own session does not get the terminal's SIGINT
        os.killpg(proc.pid, signal.SIGKILL)
        raise
    reporter = config.pluginmanager.get_plugin("terminalreporter")
    text = (f"wbcvfi compile --jobs {jobs}: {time.perf_counter() - tic:.0f} s" if proc.returncode == 0 else
            f"wbcvfi compile --jobs {jobs} failed (exit {proc.returncode}); the tests compile what they need:\n"
            + out[-2000:])
    if reporter is not None:
        reporter.write_line(text)


def pytest_collection_modifyitems(config, items) -> None:  # noqa: ANN001
    """The tests marked ``slow`` first (a stable sort, so the order is otherwise the files' own).

    pytest-xdist hands the tests out in this order (after the ``xdist_group`` groups): the long ones (the wheel
    install, the sweeps, whole experiments) then start early and the short ones fill the gaps, instead of one
    of them starting last and ending the run on one worker while the other idles."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


@pytest.fixture(autouse=True)
def _pinocchio_seeded() -> None:
    """Pinocchio's own generator (``pinocchio.randomConfiguration``) seeded at the start of every test, so that a
    test's random states are the same on every run and in every worker (numpy draws use their own seeded
    ``default_rng``)."""
    import pinocchio as pin

    pin.seed(20261218)
