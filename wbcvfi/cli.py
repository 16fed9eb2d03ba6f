"""Command line interface: ``wbcvfi SUBCOMMAND ...``.

Each subcommand is one ``register_*(subparsers)`` function that adds its parser and sets
``handler`` (a function ``Namespace -> exit code``); add new ones to :data:`SUBCOMMANDS`.
User errors (:class:`wbcvfi.errors.WbcvfiError`) are printed on stderr with exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from wbcvfi.cli_robots import _UNBOUNDED, Subparsers, register_info, register_robots
from wbcvfi.errors import WbcvfiError


def _int_at_least(minimum: int, what: str, bound: str = "") -> Any:
    """argparse type: an integer >= ``minimum`` (``what`` names it in the errors)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}{bound}, got {value}")
        return value

    return parse


_positive_int = _int_at_least(1, "a positive integer", " (>= 1)")  # e.g. a sample count
_nonnegative_int = _int_at_least(0, "an integer >= 0")  # e.g. a random seed


def _positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not (value > 0 and np.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text}")
    return value



# ------------------------------------------------------------------------------- wbcvfi run
def register_run(subparsers: Subparsers) -> None:
    """``wbcvfi run EXPERIMENT.yaml``: every case, metrics, figures, replay."""
    parser = subparsers.add_parser("run", help="run an experiment file (all its cases) and write its outputs")
    parser.add_argument("config", help="experiment YAML file (see experiments/)")
    parser.add_argument("--out", help="output directory (default runs/<experiment>/)")
    parser.add_argument("--case", action="append", help="run only this case (repeatable)")
    parser.add_argument("--view", action="store_true", help="stream the run live to a meshcat viewer")
    parser.add_argument("--no-replay", action="store_true", help="skip replay.html")
    parser.add_argument("--no-figures", action="store_true", help="skip the figures")
    parser.set_defaults(handler=cmd_run)


def cmd_run(args: argparse.Namespace) -> int:
    """Run the experiment and print a one-line summary per case."""
    from wbcvfi.runner import run_experiment

    metrics = run_experiment(args.config, out=args.out, cases=args.case, view=args.view,
                             figures=not args.no_figures, replay=not args.no_replay)
    out = args.out or f"runs/{metrics['experiment']}"
    for name, m in metrics["cases"].items():
        # violations the run caused (beyond those of the initial state); phases: rows count while enforced
        viol = m.get("caused_violation_enforced", m.get("caused_violation", m["max_violation"]))
        worst = max(viol.items(), key=lambda kv: kv[1], default=("-", 0.0))
        done = f"  task done={m['task_done']!s:5}" if "task_done" in m else ""
        print(f"{name:>20}: collided={m['collided']!s:5}{done}  task error={m['task_error_final']:.3g}  "
              f"effort={m['control_effort']:.4g}  worst violation={worst[1]:.3g} ({worst[0]})  "
              f"step={m['step_time_us']['median']:.0f} us")
        initial = {k: v for k, v in m.get("initial_violation", {}).items() if v > 0}
        if initial:
            print(f"{'':>22}violated at t = 0 (initial state): " + ", ".join(f"{k}: {v:.3g}" for k, v in initial.items()))
        if m.get("relaxed_steps"):
            print(f"{'':>22}relaxed rows (steps): " + ", ".join(f"{k}: {v}" for k, v in m["relaxed_steps"].items()))
    print(f"outputs in {out}/ ({', '.join(metrics.get('files', []))})")
    return 0


def register_check(subparsers: Subparsers) -> None:
    """``wbcvfi check EXPERIMENT.yaml``: validate and resolve, run nothing."""
    parser = subparsers.add_parser(
        "check", help="validate an experiment file and show what a run would enforce, running nothing",
        description="Validates and resolves an experiment (every case's scene is built as a run would), then "
        "prints the resolved configuration, per case the enforced and monitored rows with their values, "
        "bounds and violations at the initial state, the Lemma 4.1 check of every second-order row and "
        "coal's collision check at q0. Exit code 2 on a configuration error.")
    parser.add_argument("config", help="experiment YAML file (see experiments/)")
    parser.add_argument("--case", action="append", help="check only this case (repeatable)")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument("--no-config", action="store_true", help="do not print the resolved configuration")
    parser.add_argument("--all-rows", action="store_true",
                        help="one line per row (default: a constraint with > 12 rows is summarised in one line)")
    parser.add_argument("--strict", action="store_true",
                        help="exit code 1 when a row enforced from the start is violated or fails Lemma 4.1 "
                        "there, or the robot collides at q0")
    parser.set_defaults(handler=cmd_check)


def cmd_check(args: argparse.Namespace) -> int:
    import json

    from wbcvfi.runner.check import check_experiment, format_report, problems

    report = check_experiment(args.config, cases=args.case)
    rows = 10**9 if args.all_rows else 12
    print(json.dumps(report, indent=2) if args.json else format_report(report, config=not args.no_config, max_rows=rows))
    return 1 if args.strict and problems(report) else 0


def register_schema(subparsers: Subparsers) -> None:
    """``wbcvfi schema``: the experiment-file schema as JSON Schema (draft 2020-12)."""
    parser = subparsers.add_parser(
        "schema", help="print the experiment-file schema as JSON Schema (for editors)",
        description="Prints the JSON Schema (draft 2020-12) of experiment files, generated from the schema the "
        "runner validates with: every key's type, unit (x-unit), default, range and choices. Point an editor at "
        "it, e.g. for the YAML language server: '# yaml-language-server: $schema=wbcvfi-experiment.schema.json'.")
    parser.add_argument("-o", "--output", help="write it to this file instead of standard output")
    parser.set_defaults(handler=cmd_schema)


def cmd_schema(args: argparse.Namespace) -> int:
    import json

    from wbcvfi.runner.config import experiment_json_schema

    text = json.dumps(experiment_json_schema(), indent=2) + "\n"
    if args.output:
        try:
            with open(args.output, "w", encoding="utf-8") as fh:
                fh.write(text)
        except OSError as exc:
            raise WbcvfiError(f"schema --output {args.output}: {exc.strerror or exc}") from None
    else:
        sys.stdout.write(text)
    return 0


#: Experiments whose figures are kept in figures/ (regenerated by ``wbcvfi reproduce``).
REFERENCE_EXPERIMENTS = ("sovfi_dynamic_obstacle", "cup_on_table_velocity", "cup_on_table_torque", "bimanual_cdts",
                         "mobile_bimanual", "multicontact_table", "multicontact_wall")


def register_reproduce(subparsers: Subparsers) -> None:
    """``wbcvfi reproduce``: run the reference experiments and refresh figures/."""
    parser = subparsers.add_parser("reproduce", help="run the reference experiments and refresh figures/")
    parser.add_argument("--experiments", default="experiments", help="folder of the experiment files")
    parser.add_argument("--runs", default="runs", help="where the run folders go")
    parser.add_argument("--figures", default="figures", help="where the reference figures go")
    parser.set_defaults(handler=cmd_reproduce)


def cmd_reproduce(args: argparse.Namespace) -> int:
    import shutil
    from pathlib import Path

    from wbcvfi.runner import run_experiment

    fig_dir = Path(args.figures)
    fig_dir.mkdir(parents=True, exist_ok=True)
    lines = ["# Reference figures", "", "Regenerated by `wbcvfi reproduce` (runs every case of each experiment).", ""]
    for name in REFERENCE_EXPERIMENTS:
        out = Path(args.runs) / name
        metrics = run_experiment(Path(args.experiments) / f"{name}.yaml", out=out)
        for png in metrics.get("figures", []):
            shutil.copy(out / png, fig_dir / f"{name}_{png}")
        shutil.copy(out / "summary.md", fig_dir / f"{name}_summary.md")
        lines.append(f"- {name}: " + ", ".join(f"[{p}]({name}_{p})" for p in metrics.get("figures", [])))
        print(f"{name}: figures copied to {fig_dir}/")
    (fig_dir / "README.md").write_text("\n".join(lines) + "\n")
    return 0


def register_view(subparsers: Subparsers) -> None:
    """``wbcvfi view RUN_DIR``: replay a finished run in a live meshcat viewer."""
    parser = subparsers.add_parser("view", help="replay a run directory in a live meshcat viewer")
    parser.add_argument("run_dir", help="directory written by `wbcvfi run`")
    parser.add_argument("--speed", type=_positive_float, default=1.0, help="playback speed factor (> 0)")
    parser.add_argument("--loop", action="store_true", help="replay until interrupted")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address the viewer server listens on (default 127.0.0.1; 0.0.0.0: every interface)")
    parser.set_defaults(handler=cmd_view)


def cmd_view(args: argparse.Namespace) -> int:
    from wbcvfi.runner.outputs import check_run_dir
    from wbcvfi.viz.live import view_run

    check_run_dir(args.run_dir)  # a missing, corrupt or incomplete run is a clear error

    view_run(args.run_dir, speed=args.speed, loop=args.loop, host=args.host)
    return 0


# ------------------------------------------------------------------ wbcvfi accuracy / validate-sim / bench
#: DQGP reports: command -> (help, module, function, default output folder).
REPORTS = {
    "accuracy": ("DQGP vs RNEA accuracy report (thesis §6.3.1)", "wbcvfi.reports.accuracy", "run_accuracy", "runs/accuracy"),
    "validate-sim": ("DQGP accelerations vs a MuJoCo simulation (Table 6.4)", "wbcvfi.reports.validate_sim",
                     "run_validate_sim", "runs/validate_sim"),
    "cost": ("DQGP cost model (Tables 5.2-5.4) and scaling over chains n = 2..50", "wbcvfi.reports.cost", "run_cost",
             "runs/cost"),
}


def register_reports(subparsers: Subparsers) -> None:
    """``wbcvfi accuracy [--robot R] [--samples N] [--seed S]``, ``wbcvfi validate-sim``, ``wbcvfi cost``."""
    for name, (text, _, _, out) in REPORTS.items():
        parser = subparsers.add_parser(name, help=text)
        if name == "accuracy":
            parser.add_argument("--robot", default="panda")
            parser.add_argument("--samples", type=_positive_int, default=10000)
            parser.add_argument("--seed", type=_nonnegative_int, default=0)
        if name == "validate-sim":
            parser.add_argument("--duration", type=float, default=3.0, help="logged seconds per model (default 3)")
        parser.add_argument("--out", default=out)
        parser.set_defaults(handler=cmd_report, report=name)


def _check_sampled_robot(name: str) -> None:
    """The accuracy report samples q_dot within the velocity limits: every joint needs a bounded one."""
    from wbcvfi.robots import load_robot

    robot = load_robot(name)
    model = robot.model
    bad = [model.names[j] for j in range(1, model.njoints) if model.joints[j].nv
           and not np.all(np.abs(robot.velocity_limit[model.joints[j].idx_v:model.joints[j].idx_v + model.joints[j].nv])
                          < _UNBOUNDED)]
    if bad:
        raise WbcvfiError(f"accuracy --robot {name}: joint(s) {', '.join(bad)} have no velocity limit (e.g. a floating "
                          "base), and the report samples joint velocities within the limits; choose a fixed-base robot "
                          "(see wbcvfi robots, e.g. panda, ur5)")


def cmd_report(args: argparse.Namespace) -> int:
    """Run one of :data:`REPORTS` (report.md, report.json and figures in --out)."""
    import importlib

    _, module, func, _ = REPORTS[args.report]
    options = {k: getattr(args, k) for k in ("robot", "samples", "seed", "duration") if hasattr(args, k)}
    if args.report == "accuracy":
        _check_sampled_robot(args.robot)
    getattr(importlib.import_module(module), func)(out=args.out, **options)
    print(f"report in {args.out}/ (report.md, report.json, figures)")
    return 0


def register_bench(subparsers: Subparsers) -> None:
    """``wbcvfi bench NAME [OPTIONS]``: a benchmark of :mod:`wbcvfi.benchmarks` (medians next to a baseline)."""
    from wbcvfi.benchmarks import BENCHMARKS

    parser = subparsers.add_parser(
        "bench", help="run a benchmark (prints and writes JSON medians)",
        description="Benchmarks: " + "; ".join(f"{k}: {v}" for k, v in BENCHMARKS.items())
        + ". Options after NAME go to the benchmark (e.g. --out FILE, default runs/bench/NAME.json; "
        "wbcvfi bench NAME --help lists them).")
    parser.add_argument("name", nargs="?", help=f"one of: {', '.join(BENCHMARKS)}")
    parser.add_argument("options", nargs=argparse.REMAINDER, help="the benchmark's options (--out FILE, ...)")
    parser.set_defaults(handler=cmd_bench)


def cmd_bench(args: argparse.Namespace) -> int:
    from wbcvfi.benchmarks import BENCHMARKS, run_benchmark

    if args.name is None:
        raise WbcvfiError(f"bench: give a benchmark name, one of: {', '.join(BENCHMARKS)}")
    try:
        run_benchmark(args.name, args.options)
    except SystemExit as exc:  # the benchmark's own argparse: a usage error (2) or --help (0)
        return int(exc.code or 0)
    return 0


# ----------------------------------------------------------------------------- wbcvfi sweep
def register_sweep(subparsers: Subparsers) -> None:
    """``wbcvfi sweep SWEEP.yaml``: a Monte-Carlo sweep of an experiment on Dask, then report.md."""
    parser = subparsers.add_parser("sweep", help="run a Monte-Carlo sweep of an experiment on Dask (report.md)")
    parser.add_argument("config", help="sweep YAML file (see experiments/sweeps/)")
    parser.add_argument("--out", help="results directory (default runs/sweeps/<sweep>/)")
    parser.add_argument("--workers", type=int, help="worker processes of the embedded LocalCluster (default: one per core)")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. tcp://host:8786")
    parser.add_argument("--resume", action="store_true", help="run only the samples not yet recorded in --out")
    parser.add_argument("--samples", type=int, help="override the sweep's sample count (per grid point)")
    parser.set_defaults(handler=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run the sweep; print the rates per case. Ctrl-C keeps what finished (exit 130, --resume goes on)."""
    from wbcvfi.sweep import run, summarise
    from wbcvfi.sweep.spec import load_sweep

    spec = load_sweep(args.config)
    if args.samples is not None:
        spec = spec.with_samples(args.samples)
    if args.workers is not None and args.workers < 1:
        raise WbcvfiError(f"--workers must be >= 1, got {args.workers}")
    try:
        df = run(spec, out=args.out, workers=args.workers, scheduler=args.scheduler, resume=args.resume)
    except KeyboardInterrupt:
        print("\ninterrupted: finished samples are recorded; rerun with --resume to run the rest", file=sys.stderr)
        return 130
    for case, c in summarise(df, spec)["cases"].items():
        rates = "  ".join(f"{k}={c[k]['k']}/{c[k]['n']}" for k in ("violation", "collision", "relaxed") if k in c)
        print(f"{case:>20}: ran={c['ran']} error={c['error']} failed={c['failed']}  {rates}")
    print(f"outputs in {args.out or f'runs/sweeps/{spec.name}'}/ (results.jsonl, results.parquet, report.md, *.png)")
    return 0


def register_compile(subparsers: Subparsers) -> None:
    """``wbcvfi compile [EXPERIMENT.yaml ...]``: the engine's kernels into numba's cache (:mod:`wbcvfi.warmup`)."""
    from wbcvfi.warmup import register

    register(subparsers)


# ------------------------------------------------------------------------------------ main
#: Subcommand registrars, in help order. Add ``register_<name>`` functions here.
SUBCOMMANDS: list[Callable[[Subparsers], None]] = [
    register_robots, register_info, register_check, register_schema, register_run, register_reproduce, register_view, register_reports, register_bench,
    register_sweep, register_compile,
]


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand of :data:`SUBCOMMANDS`."""
    parser = argparse.ArgumentParser(
        prog="wbcvfi", description="Whole-body control with vector field inequalities and DQ dynamics.")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for register in SUBCOMMANDS:
        register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``wbcvfi`` console script; returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse reports usage errors (code 2) and --help (code 0)
        return int(exc.code or 0)
    if getattr(args, "handler", None) is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.handler(args))
    except WbcvfiError as exc:
        print(f"wbcvfi: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file the command had to read or write (a folder it could not create, a full disk)
        where = f": {exc.filename}" if exc.filename else ""
        print(f"wbcvfi: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: one line, the shell's code for SIGINT; a run writes no partial output
        print("wbcvfi: interrupted (Ctrl-C)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
