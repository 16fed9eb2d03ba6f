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
import subprocess
import sys
import time
import warnings
from collections.abc import Sequence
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
    paths = [Path(f) for f in files] if files else shipped_experiments()
    plans = {str(p): _short_cases(p, steps) for p in paths}  # every file validated before anything runs
    jobs = min(jobs, len(paths))
    if jobs > 1:
        return _in_processes([str(p) for p in paths], jobs, steps, stream)
    from wbcvfi.reports._common import single_threaded_blas
    from wbcvfi.runner.loop import run_case

    seconds: dict[str, float] = {}
    with single_threaded_blas(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (a few steps of each case: their warnings say nothing here)
        for name, cases in plans.items():
            tic = time.perf_counter()
            for cfg in cases.values():
                run_case(cfg, progress=None)
            seconds[name] = time.perf_counter() - tic
            if stream is not None:
                stream.write(f"  {Path(name).name}: {len(cases)} case(s), {seconds[name]:.1f} s\n")
                stream.flush()
    return seconds


def _in_processes(files: list[str], jobs: int, steps: int, stream: Any) -> dict[str, float]:
    """:func:`compile_kernels` of contiguous chunks of ``files`` in ``jobs`` subprocesses at once."""
    size = -(-len(files) // jobs)
    chunks = [files[i:i + size] for i in range(0, len(files), size)]
    procs = [subprocess.Popen([sys.executable, "-m", "wbcvfi.cli", "compile", "--jobs", "1", "--steps", str(steps),
                               *chunk], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for chunk in chunks]
    seconds: dict[str, float] = {}
    failed = []
    for chunk, proc in zip(chunks, procs):
        out, _ = proc.communicate()
        if stream is not None:  # (the per-file lines; the child's own summary line is not repeated)
            stream.write("".join(line + "\n" for line in out.splitlines() if not line.startswith("compiled ")))
            stream.flush()
        if proc.returncode != 0:
            failed.append((chunk, proc.returncode, out.strip().splitlines()[-1:] or [""]))
        for line in out.splitlines():
            if line.startswith("  ") and line.rstrip().endswith(" s") and ": " in line:
                name, _, rest = line.strip().partition(": ")
                seconds[next((f for f in chunk if Path(f).name == name), name)] = float(rest.split(", ")[-1][:-2])
    if failed:
        from wbcvfi.errors import WbcvfiError

        raise WbcvfiError("compile: " + "; ".join(f"{', '.join(Path(f).name for f in c)}: exit {rc} ({last[0]})"
                                                  for c, rc, last in failed))
    return seconds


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
