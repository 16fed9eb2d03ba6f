"""What a Dask worker runs: the cases of one resolved sample, headless, flattened to one row per case.

A row holds the sample's index, seed, accepted draw (``draw``, see the sweep file's ``accept``) and drawn values (``p:KEY`` for parameters, ``v:NAME`` for
vars), the outcome (``status`` ok / error / failed, ``error``), the metrics of ``wbcvfi run``
(README "metrics.json") reduced per constraint — ``margin:C`` = min over C's distance rows of
(min d − d_safe) [m] (outside rows of distance constraints only), ``max_violation:C`` [m or rad] and
``initial_violation:C`` (at t = 0, before any control) —,
the peak speed of each moving obstacle ``speed:O`` [m/s] over the run's time steps, step times
[µs] and which worker ran it. Nothing here writes a file, draws a figure or opens a viewer.
"""

from __future__ import annotations

import os
import socket
import time
import traceback
import warnings
from typing import Any

import numpy as np

__all__ = ["DISTANCE_TYPES", "run_sample", "case_row", "error_rows"]

#: Constraint types whose rows are distances [m] (their margin min d − d_safe is reported).
DISTANCE_TYPES = ("point_point", "point_plane", "point_line", "coal")


def _base_row(payload: dict[str, Any], case: str) -> dict[str, Any]:
    row: dict[str, Any] = {"sample": payload["index"], "seed": payload["seed"], "draw": payload.get("draw", 0),
                           "case": case}
    for name, value in payload["values"].items():
        row[("p:" if name in payload["parameters"] else "v:") + name] = value
    return row


def _peak_speeds(cfg: dict[str, Any]) -> dict[str, float]:
    """Peak obstacle speed [m/s] over the run's time grid, from the obstacle model itself."""
    from wbcvfi.vfi.obstacles import SinusoidalLinearObstacle

    out = {}
    dt, duration = cfg["time"]["dt"], cfg["time"]["duration"]
    t = np.arange(0.0, duration + 0.5 * dt, dt)
    for name, spec in (cfg.get("obstacles") or {}).items():
        m = spec["motion"]
        if m["type"] == "static":
            out[f"speed:{name}"] = 0.0
        elif m["type"] == "sinusoidal_linear":
            obs = SinusoidalLinearObstacle(m["start"], a=m["a"], b=m["b"], omega=m["omega"], axis=m["axis"])
            out[f"speed:{name}"] = float(max(np.linalg.norm(obs.position(float(tk))[1]) for tk in t))
    return out


def case_row(result: Any, cfg: dict[str, Any]) -> dict[str, Any]:
    """Metrics of one finished case (a :class:`wbcvfi.runner.CaseResult`) as flat columns."""
    m = result.metrics
    row: dict[str, Any] = {
        "status": "ok", "error": None, "steps": m["steps"], "collided": bool(m["collided"]),
        "first_collision_time": m["first_collision_time"],
        "collision_pair": next(iter(m.get("collision_pairs") or {}), None),
        "task_error_final": m["task_error_final"], "control_effort": m["control_effort"],
        "step_us_median": m["step_time_us"]["median"], "step_us_p90": m["step_time_us"]["p90"],
        "relaxed_steps": int(sum((m.get("relaxed_steps") or {}).values())),
        "relaxed_rows": ";".join(sorted(m.get("relaxed_steps") or {})) or None,
        "braking_steps": m.get("safety_braking_steps"),  # steps where the safety rows could not all hold
        "lemma_ok": all(m["lemma_4_1_ok"].values()) if m.get("lemma_4_1_ok") else None,
        "qp_fallback_steps": (m.get("qp") or {}).get("fallback_steps"),
    }
    constraints = cfg.get("constraints") or {}
    for name, rows in result.groups.items():
        spec = constraints.get(name, {})
        viol = [m["max_violation"][r] for r in rows if r in m["max_violation"]]
        row[f"max_violation:{name}"] = float(max(viol)) if viol else 0.0
        start = [float(result.signals[f"viol:{r}"][0]) for r in rows if f"viol:{r}" in result.signals]
        row[f"initial_violation:{name}"] = max(start) if start else None  # at t = 0: not the controller's doing
        if spec.get("type") in DISTANCE_TYPES and spec.get("side", "outside") == "outside":
            margins = [m["min_distance"][r] - result.row_bounds[r] for r in rows if r in m["min_distance"]]
            row[f"margin:{name}"] = float(min(margins)) if margins else None
    return row


def error_rows(payload: dict[str, Any], status: str, error: str) -> list[dict[str, Any]]:
    """One row per case of a sample that did not run (``status`` failed: its worker died, or similar)."""
    return [{**_base_row(payload, case), "status": status, "error": error, "worker": None, "pid": None}
            for case in payload["configs"]]


def run_sample(payload: dict[str, Any]) -> list[dict[str, Any]]:
    """Run every case of a resolved sample (``payload`` from :func:`wbcvfi.sweep.engine.payload`).

    A case that raises gives a row with ``status`` error and the exception; the others still run.
    """
    from wbcvfi.runner import run_case

    host = f"{socket.gethostname()}:{os.getpid()}"
    rows = []
    for case, cfg in payload["configs"].items():
        row = {**_base_row(payload, case), "worker": host, "pid": os.getpid()}
        row.update(_peak_speeds(cfg))
        tic = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:  # Lemma 4.1 warnings etc.: counted, not printed
            warnings.simplefilter("always")
            try:
                result = run_case(cfg, progress=None)
                row.update(case_row(result, cfg))
            except Exception as exc:  # noqa: BLE001 - recorded with the sample, the sweep goes on
                tb = traceback.extract_tb(exc.__traceback__)
                at = f" (at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
                row.update(status="error", error=f"{type(exc).__name__}: {exc}{at}")
        row["warnings"] = len(caught)
        row["wall_s"] = time.perf_counter() - tic
        rows.append(row)
    return rows
