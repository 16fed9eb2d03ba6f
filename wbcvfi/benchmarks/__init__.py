"""The benchmarks of ``wbcvfi bench NAME``, shipped inside the package so that they run from a wheel.

One module per benchmark, each with ``run(out=None, **settings) -> dict`` (prints a summary, writes
JSON to ``out``, default ``runs/bench/NAME.json`` under the working directory) and
``main(argv=None, prog=None)`` (the command line: ``--out FILE`` and the benchmark's own options).
Run one with ``wbcvfi bench NAME [OPTIONS]`` or ``python -m wbcvfi.benchmarks.NAME [OPTIONS]``.
To add one, write ``wbcvfi/benchmarks/NAME.py`` with these two functions and list it in
:data:`BENCHMARKS`.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from types import ModuleType

from wbcvfi.errors import UnknownNameError

__all__ = ["BENCHMARKS", "load_benchmark", "run_benchmark"]

#: Benchmark name -> one-line description (the module is ``wbcvfi.benchmarks.<name>``).
BENCHMARKS: dict[str, str] = {
    "qp": "ProxQP and quadprog on control-like QP sequences, through QPSolver and bare",
    "dynamics": "DQGP (compiled and numpy routes) next to Pinocchio's RNEA/CRBA/ABA on the Panda",
    "geometry": "coal mesh/hull distances and the collision checker on example-robot-data models",
    "control": "one full control step (kinematics, 15 VFI rows, verified QP) on talos_upper_body",
    "runner": "every shipped experiment's control loop on the engine, the numpy oracle timed beside it",
    "scenes": "two heavy scenes on the engine: Talos 48 coal pairs; Talos 34 DOF feet held, hand task, CoM",
}


def load_benchmark(name: str) -> ModuleType:
    """The module of benchmark ``name``; :class:`~wbcvfi.errors.UnknownNameError` for an unknown name."""
    if name not in BENCHMARKS:
        raise UnknownNameError("benchmark", name, BENCHMARKS)
    return importlib.import_module(f"wbcvfi.benchmarks.{name}")


def run_benchmark(name: str, argv: Sequence[str] | None = None) -> None:
    """Run benchmark ``name`` with command-line options ``argv`` (as ``wbcvfi bench NAME ARGV...``)."""
    load_benchmark(name).main(list(argv or []), prog=f"wbcvfi bench {name}")
