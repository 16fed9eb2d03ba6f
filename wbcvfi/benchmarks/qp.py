"""Benchmark of the QP layer: ProxQP (update + solve on a re-used object) vs quadprog (not a test).

Control-like QPs of the velocity QP (3.1): H = JᵀJ + λI (λ ~ 1e-4…1e-2), g = Jᵀe, VFI-like
one-sided rows (chain structure: row i depends on the first k_i joints), two-sided
joint-limit-like rows and a velocity box, with some rows active at the optimum; the problems
vary slowly from step to step with occasional abrupt jumps (new scene or new target).
The generators here are also used by tests/test_qp.py.

    python -m wbcvfi.benchmarks.qp [--out runs/bench/qp.json] [--steps 2000]

Prints and writes JSON {"9x15": {name: {"median", "p90", ... [µs]}}, "18x30": ...} for name in
proxqp / quadprog (through :class:`~wbcvfi.control.qp.QPSolver`, checks included) and
proxqp_bare / quadprog_bare (the library call alone, same data); see :func:`run`.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wbcvfi.control.qp import QPProblem, QPSolver
from wbcvfi.reports._common import save_report

SIZES: tuple[tuple[int, int], ...] = ((9, 15), (18, 30))
DEFAULT_OUT = Path("runs/bench/qp.json")


@dataclass
class _Scene:
    """Random parameters of one slowly varying problem family."""

    J0: np.ndarray
    dJ: np.ndarray
    e0: np.ndarray
    de: np.ndarray
    lam: float
    C0: np.ndarray
    dC: np.ndarray
    kind: np.ndarray  # 0 upper only, 1 lower only, 2 two-sided, 3 equality row (l = u)
    margin: np.ndarray  # (m, 2) base margins of the lower / upper side at x_f
    wiggle: np.ndarray  # (m,) amplitude of the margin variation
    phase: np.ndarray
    omega: float
    vmax: np.ndarray
    x_f: np.ndarray  # a feasible point
    A: np.ndarray
    copies: list[tuple[int, int, float]]  # (target row, source row, scale): degenerate duplicates


def _scene(rng: np.random.Generator, n: int, m: int, n_eq: int, degenerate: bool) -> _Scene:
    mt = 2 * n // 3
    J0 = 0.5 * rng.standard_normal((mt, n))
    e0 = rng.standard_normal(mt)
    lam = 10.0 ** rng.uniform(-4, -2)
    reach = rng.integers(2, n + 1, size=m)
    scale = 10.0 ** rng.uniform(-1, 0.5, size=(m, 1))
    mask = np.arange(n)[None, :] < reach[:, None]
    C0 = scale * rng.standard_normal((m, n)) * mask
    kind = rng.choice(4 if degenerate else 3, size=m, p=[0.45, 0.2, 0.25, 0.1] if degenerate else [0.5, 0.2, 0.3])
    vmax = rng.uniform(0.3, 2.0, size=n)
    x_f = np.zeros(n) if rng.random() < 0.3 else rng.uniform(-0.5, 0.5, size=n) * vmax
    H = J0.T @ J0 + lam * np.eye(n)
    s = C0 @ (np.linalg.solve(H, -J0.T @ e0) - x_f)  # where the unconstrained optimum lies
    cut = rng.uniform(0, 1, size=m) * np.abs(s)
    free = np.abs(rng.standard_normal(m)) * 0.3 * scale[:, 0]
    margin = np.stack([np.where(s < 0, cut, free), np.where(s > 0, cut, free)], axis=1)
    margin[rng.random(m) < 0.1] = 0.0  # weakly active at x_f
    copies: list[tuple[int, int, float]] = []
    if degenerate:
        for target in rng.choice(m, size=max(1, m // 5), replace=False):
            source = int(rng.integers(m))
            if source != target:
                copies.append((int(target), source, float(rng.choice([1.0, 1.0, 2.0, -0.5, 0.0]))))
    return _Scene(
        J0=J0, dJ=0.5 * rng.standard_normal((mt, n)), e0=e0, de=0.5 * rng.standard_normal(mt), lam=lam, C0=C0,
        dC=0.3 * scale * rng.standard_normal((m, n)) * mask, kind=kind, margin=margin,
        wiggle=0.3 * margin.mean(axis=1) + 0.02 * scale[:, 0], phase=rng.uniform(0, 2 * np.pi, size=m),
        omega=float(rng.uniform(0.01, 0.05)), vmax=vmax, x_f=x_f, A=0.5 * rng.standard_normal((n_eq, n)), copies=copies,
    )


def _problem(sc: _Scene, k: int, e: np.ndarray) -> QPProblem:
    """Step k of a scene: smooth sinusoidal variation of J, e, C and the margins."""
    c = np.sin(sc.omega * k)
    J = sc.J0 + 0.05 * c * sc.dJ
    C = sc.C0 + 0.05 * c * sc.dC
    wig = np.maximum(sc.margin + (sc.wiggle * np.sin(sc.omega * k + sc.phase))[:, None], 0.0)
    cx = C @ sc.x_f
    l = np.where((sc.kind == 1) | (sc.kind == 2), cx - wig[:, 0], -np.inf)
    u = np.where((sc.kind == 0) | (sc.kind == 2), cx + wig[:, 1], np.inf)
    eq = sc.kind == 3
    l[eq] = u[eq] = cx[eq]
    for target, source, alpha in sc.copies:
        if alpha == 0.0:  # zero row (a VFI at a singular configuration), bound exactly active
            C[target], l[target], u[target] = 0.0, -np.inf, 0.0
        else:
            C[target] = alpha * C[source]
            lo, hi = alpha * l[source], alpha * u[source]
            l[target], u[target] = min(lo, hi), max(lo, hi)
    lb = np.minimum(-sc.vmax, sc.x_f)
    ub = np.maximum(sc.vmax, sc.x_f)
    H = J.T @ J + sc.lam * np.eye(J.shape[1])
    return QPProblem(H=H, g=J.T @ (e + 0.3 * c * sc.de), C=C, l=l, u=u, A=sc.A, b=sc.A @ sc.x_f, lb=lb, ub=ub)


def control_qp_sequence(
    rng: np.random.Generator, n: int, m: int, steps: int, *, jumps: int = 0, n_eq: int = 0, degenerate: bool = False,
) -> list[QPProblem]:
    """``steps`` feasible control-like QPs, slowly varying, with ``jumps`` abrupt changes.

    A jump is either a new scene (every matrix changes) or a new task target e.
    """
    sc = _scene(rng, n, m, n_eq, degenerate)
    e = sc.e0
    at = set(rng.choice(np.arange(1, steps), size=min(jumps, steps - 1), replace=False).tolist()) if jumps else set()
    out = []
    for k in range(steps):
        if k in at:
            if rng.random() < 0.5:
                sc = _scene(rng, n, m, n_eq, degenerate)
                e = sc.e0
            else:
                e = 3.0 * rng.standard_normal(e.shape)
        out.append(_problem(sc, k, e))
    return out


def _time(solve: Callable[[QPProblem], Any], problems: list[QPProblem], warmup: int) -> np.ndarray:
    """Wall time [µs] of each solve after ``warmup`` solves (the sequence is replayed from its start)."""
    for p in problems[:warmup]:
        solve(p)
    times = np.empty(len(problems))
    for i, p in enumerate(problems):
        t = time.perf_counter()
        solve(p)
        times[i] = (time.perf_counter() - t) * 1e6
    return times


def _bare_proxqp(solver: QPSolver, problems: list[QPProblem]) -> Callable[[QPProblem], Any]:
    """The bare proxsuite loop (same settings, update + solve, no checks) to expose the wrapper's cost."""
    from proxsuite import proxqp

    p0 = problems[0]
    qp = proxqp.dense.QP(p0.n, p0.n_eq, p0.n_in, True)
    for key, value in solver.proxqp_settings.items():
        setattr(qp.settings, key, value)
    qp.init(p0.H, p0.g, None, None, p0.C, p0.l, p0.u, p0.lb, p0.ub)
    qp.settings.initial_guess = proxqp.InitialGuess.COLD_START_WITH_PREVIOUS_RESULT

    def solve(p: QPProblem) -> int:
        qp.update(p.H, p.g, None, None, p.C, p.l, p.u, p.lb, p.ub, update_preconditioner=True)
        qp.solve()
        return int(qp.results.info.iter)

    return solve


def _bare_quadprog(problems: list[QPProblem]) -> Callable[[QPProblem], Any]:
    """quadprog.solve_qp alone, on rows built beforehand (as :func:`_bare_proxqp` gets its arrays)."""
    import quadprog

    from wbcvfi.control.qp import _Quadprog

    built = {id(p): _Quadprog.rows(p)[:3] for p in problems}

    def solve(p: QPProblem) -> int:
        N, r, meq = built[id(p)]
        return int(quadprog.solve_qp(p.H, -p.g, N.T.copy(), r, meq)[3][0])

    return solve


def run(out: str | Path | None = None, *, steps: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Time proxqp and quadprog through QPSolver and bare (the library call alone) on the same sequences.

    One sequence of ``steps`` problems per size in :data:`SIZES` (smooth, with steps // 200 jumps),
    replayed after a warm-up of 200 solves. Returns and writes (to ``out``, default
    runs/bench/qp.json) {"NxM": {name: {"median", "p90", "mean", "max" [µs], "iterations_mean"}},
    "loadavg", "proxqp_settings", ...}; name in proxqp, proxqp_bare, quadprog, quadprog_bare.
    """
    rng = np.random.default_rng(seed)
    report: dict[str, Any] = {"steps": steps, "seed": seed, "loadavg": list(os.getloadavg()),
                              "proxqp_settings": QPSolver(1).proxqp_settings}
    for n, m in SIZES:
        problems = control_qp_sequence(rng, n, m, steps, jumps=steps // 200)
        entry: dict[str, Any] = {}
        for name in ("proxqp", "proxqp_bare", "quadprog", "quadprog_bare"):
            solver = QPSolver(n, 0, m, backend="quadprog" if name.startswith("quadprog") else "proxqp")
            bare = _bare_proxqp(solver, problems) if name == "proxqp_bare" else (
                _bare_quadprog(problems) if name == "quadprog_bare" else None)
            iterations: list[int] = []

            def solve(p: QPProblem) -> None:
                iterations.append(bare(p) if bare is not None else solver.solve(p).iterations)

            times = _time(solve, problems, warmup=min(200, steps))
            entry[name] = {
                "median": float(np.median(times)), "p90": float(np.percentile(times, 90)), "mean": float(times.mean()),
                "max": float(times.max()), "iterations_mean": float(np.mean(iterations[-steps:])),
            }
        report[f"{n}x{m}"] = entry
        cells = (f"{b} median {v['median']:.1f} us p90 {v['p90']:.1f} us" for b, v in entry.items())
        print(f"{n:2d} x {m:2d}: " + ", ".join(cells))
    save_report(report, out, DEFAULT_OUT)
    return report


def main(argv: list[str] | None = None, prog: str | None = None) -> None:
    """Command line: ``--out FILE`` and the settings of :func:`run`."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="JSON output path (default %(default)s)")
    parser.add_argument("--steps", type=int, default=2000, help="problems per sequence (default %(default)s)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    run(args.out, steps=args.steps, seed=args.seed)


if __name__ == "__main__":
    main()
