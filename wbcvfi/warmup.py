"""``wbcvfi compile``: compile the control engine's kernels into numba's cache before the first run.

The engine's kernels are compiled by numba on their first use (``cache=True``) and stored in the user's
cache folder (:func:`wbcvfi.numba_cache_dir`); every later process loads them in a fraction of a second.
The first compilation takes ~1.5–2.5 min of CPU on a 2-core machine for all the shipped experiments, and it
lands in the first ``wbcvfi run``, the first test or each of a sweep's fresh workers. :func:`compile_kernels`
pays it ahead: it runs every case of each experiment file for a few control steps *in each phase* (so that the
kernels of every phase's tasks and rows are compiled), writes nothing but the cache, and with ``jobs > 1``
splits the files over that many processes (numba compiles one function at a time per process).

Bad input (a file that is not a valid experiment) is reported before anything runs (:func:`~wbcvfi.runner.config.
load_experiment`: a ConfigError, exit code 2 on the command line).
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time
import warnings
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

__all__ = ["compile_kernels", "shipped_experiments"]


def shipped_experiments() -> list[Path]:
    """The shipped experiment files (``experiments/*.yaml`` of the checkout or of the installed package)."""
    from wbcvfi.benchmarks.runner import experiments_dir

    try:
        return sorted(experiments_dir().glob("*.yaml"))
    except FileNotFoundError:
        from wbcvfi.errors import ConfigError

        raise ConfigError("compile: no shipped experiments/ folder next to the package (installed from a wheel?): "
                          "give the experiment files, e.g. wbcvfi compile my_experiment.yaml") from None


def _short_cases(path: Path, steps: int) -> dict[str, dict[str, Any]]:
    """Every case of ``path``, validated, cut to ``steps`` control steps in each of its phases."""
    from wbcvfi.runner.config import expand_cases, load_experiment

    cases = expand_cases(load_experiment(path), file=str(path))
    for cfg in cases.values():
        dt = cfg["time"]["dt"]
        cfg["time"]["duration"] = min(cfg["time"]["duration"], steps * dt)
        for phase in (cfg.get("phases") or {}).values():
            phase["max_duration"] = min(phase["max_duration"], steps * dt)
            # every phase runs its steps (its kernels compile too): a goal phase that fails moves on, any other
            # phase without an error threshold is done and moves on (runner.phases.Schedule.after_step)
            phase["until_error"] = -1.0 if phase.get("goal") else None
            phase["stall"] = None
    return cases


def compile_kernels(files: Sequence[str | Path] | None = None, *, jobs: int = 1, steps: int = 2,
                    stream: Any = sys.stderr) -> dict[str, float]:
    """Compile (or load) the kernels that the experiments in ``files`` use; returns seconds per file.

    Args:
        files: experiment YAML files; None: the shipped experiments (:func:`shipped_experiments`).
        jobs: processes to split the files over (contiguous chunks of the list; >= 1).
        steps: control steps per phase of every case (>= 1).
        stream: where a line per file goes (None: silent).
    """
    if jobs < 1 or steps < 1:
        from wbcvfi.errors import ConfigError

        raise ConfigError(f"compile: jobs and steps must be >= 1, got jobs={jobs}, steps={steps}")
    paths = [str(f) for f in files] if files else [str(p) for p in shipped_experiments()]
    for p in paths:  # every file validated before anything runs
        _short_cases(Path(p), steps)
    jobs = min(jobs, len(paths))
    if jobs == 1:
        return {name: sec for name, (_, sec) in _compile_files(paths, steps, stream).items()}
    size = -(-len(paths) // jobs)  # contiguous chunks, one per process (spawned: numba's state is per process)
    chunks = [paths[i:i + size] for i in range(0, len(paths), size)]
    seconds: dict[str, float] = {}
    with ProcessPoolExecutor(len(chunks), mp_context=multiprocessing.get_context("spawn")) as pool:
        for done in [pool.submit(_compile_files, chunk, steps, None) for chunk in chunks]:
            part = done.result()
            if stream is not None:
                stream.write("".join(_line(name, n, sec) for name, (n, sec) in part.items()))
                stream.flush()
            seconds.update({name: sec for name, (n, sec) in part.items()})
    return seconds


def _line(name: str, cases: int, sec: float) -> str:
    return f"  {Path(name).name}: {cases} case(s), {sec:.1f} s\n"


def _compile_files(paths: list[str], steps: int, stream: Any) -> dict[str, tuple[int, float]]:
    """Run each file's short cases (:func:`_short_cases`) in this process: (number of cases, seconds) per file; a
    line per file on ``stream`` (None: silent)."""
    from wbcvfi.reports._common import single_threaded_blas
    from wbcvfi.runner.loop import run_case

    out: dict[str, tuple[int, float]] = {}
    with single_threaded_blas(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (a few steps of each case: their warnings say nothing here)
        for name in paths:
            cases = _short_cases(Path(name), steps)
            tic = time.perf_counter()
            for cfg in cases.values():
                run_case(cfg, progress=None)
            out[name] = (len(cases), time.perf_counter() - tic)
            if stream is not None:
                stream.write(_line(name, *out[name]))
                stream.flush()
    return out


def register(subparsers: Any) -> None:
    """``wbcvfi compile [EXPERIMENT.yaml ...] [--jobs N]``."""
    parser = subparsers.add_parser(
        "compile", help="compile the control kernels into numba's cache (before a first run, a sweep or the tests)",
        description="Runs every case of each experiment for a few steps per phase (nothing written but numba's "
                    "cache). Without files: the shipped experiments.")
    parser.add_argument("files", nargs="*", help="experiment YAML files (default: the shipped experiments)")
    parser.add_argument("--jobs", type=int, default=1, help="processes to split the files over (default 1)")
    parser.add_argument("--steps", type=int, default=2, help="control steps per phase of each case (default 2)")
    parser.set_defaults(handler=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    from wbcvfi import numba_cache_dir

    tic = time.perf_counter()
    seconds = compile_kernels(args.files or None, jobs=args.jobs, steps=args.steps, stream=sys.stdout)
    print(f"compiled the kernels of {len(seconds)} experiment file(s) in {time.perf_counter() - tic:.1f} s "
          f"(cache: {numba_cache_dir()})")
    return 0
