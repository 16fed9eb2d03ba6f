"""``wbcvfi check EXP.yaml``: validate and resolve an experiment, running nothing.

For every case it builds the scene exactly as a run would (robot, initial configuration, obstacles,
task, constraints, equalities, phases), evaluates every constraint at the initial state (t = 0, q0,
v = 0) and reports, per row: the monitored value (distance [m], tilt angle [rad], clearance to the
nearest joint limit [rad], ...), its bound, its violation (how far past the bound, >= 0), whether the
case enforces it, and, for second-order rows (torque control), the Lemma 4.1 check (4.9)-(4.19) of
:mod:`wbcvfi.vfi.lemma` at that state. It also runs coal's collision check of the real geometry at
q0. Nothing is simulated: no controller is stepped, no plant integrated, nothing is written.

Pieces used: :func:`~wbcvfi.runner.config.load_experiment`, :func:`~wbcvfi.runner.config.expand_cases`,
:func:`~wbcvfi.runner.scene.build_scene` (its ``Scene`` fields robot, kin, q0, constraints, shapes,
obstacles, support, equality_names), :class:`~wbcvfi.runner.phases.Schedule` for the phases' enforced
sets, and the run's own engine controller (``wbcvfi.runner.loop._controller``): one
:meth:`~wbcvfi.engine.Controller.build` at (q0, v = 0, t = 0) with every constraint enforced gives each
constraint's :class:`~wbcvfi.engine.Monitor` (``last_monitors``) and its QP rows' jets [d, ḋ, d̈₀, J]
(``last_row_jets``), from which the Lemma 4.1 terms are formed; the constraints' ``eta_d``, ``eta_p``,
``safe()``, ``side`` and ``kind``. The controller is built, never stepped.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import yaml


__all__ = ["check_experiment", "format_report", "lemma_at_start", "problems"]

_META = ("case", "label", "enforced", "phase_order", "source_file")


class _PlainDumper(yaml.SafeDumper):
    """YAML without anchors/aliases (shared default lists would otherwise print as &id001 / *id001)."""

    def ignore_aliases(self, data: Any) -> bool:  # noqa: ARG002
        return True


def _yaml(data: Any) -> str:
    return yaml.dump(data, Dumper=_PlainDumper, sort_keys=False, default_flow_style=None, width=110,
                     allow_unicode=True)


def _diff(base: Any, case: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted key paths whose value in ``case`` differs from ``base`` (what the case's ``set`` changed)."""
    if isinstance(base, dict) and isinstance(case, dict):
        out: dict[str, Any] = {}
        for k in case:
            if k in _META and not prefix:
                continue
            out.update(_diff(base.get(k), case[k], f"{prefix}{k}."))
        return out
    return {} if base == case else {prefix[:-1]: case}


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _lemma_rows(c: Any, terms: Any, v: np.ndarray, defaults: dict[str, float]) -> list[dict[str, Any]]:
    """Lemma 4.1 per row of one enforced second-order constraint at (q0, v): thesis and exact conditions."""
    from wbcvfi.vfi.lemma import check_terms

    eta_d = c.eta_d if c.eta_d is not None else defaults["vfi_eta_d"]
    eta_p = c.eta_p if c.eta_p is not None else defaults["vfi_eta_p"]
    chk = check_terms(terms, v, eta_d=eta_d, eta_p=eta_p, d_safe=c.safe(), side=c.side, warn=False)
    failing = np.flatnonzero(~chk.ok)  # check_lemma_4_1 writes one message per failing row, in row order
    reasons = {int(i): m.split(": ", 1)[1] for i, m in zip(failing, chk.messages)}
    return [{"ok": bool(chk.ok[i]), "exact_ok": bool(chk.exact_ok[i]), "eta_d": float(chk.eta_d[i]),
             "eta_p": float(chk.eta_p[i]), "d_tilde0": float(chk.d0[i]), "d_tilde_dot0": float(chk.d0_dot[i]),
             "eta_d_min": _finite(chk.eta_d_min[i]), "reason": reasons.get(i, "")}
            for i in range(len(chk.names))]


def _collisions(cfg: dict[str, Any], scene: Any) -> list[list[str]] | None:
    """Colliding geometry pairs at q0 (coal, real geometry), as the run's per-step check sees them."""
    from wbcvfi.vfi.geometry import CollisionChecker

    coll = cfg.get("collision") or {"self": True, "environment": True}
    touched = {n for n, (_, spec) in scene.obstacles.items() if not spec.get("collision", True)}
    checked = [sh for sh in scene.shapes if getattr(sh, "name", None) not in touched]
    checker = CollisionChecker(scene.robot, checked if coll["environment"] else (), self_collision=coll["self"])
    if not len(checker):
        return None
    return [[h.geom1, h.geom2] for h in checker.check(scene.kin, 0.0)]


def _check_case(cfg: dict[str, Any]) -> dict[str, Any]:
    from wbcvfi.runner.phases import Schedule
    from wbcvfi.runner.scene import build_scene

    scene = build_scene(cfg)
    schedule = Schedule(cfg, scene)  # validates the phases (names, gains, contacts) as a run would
    ctrl = cfg["controller"]
    torque = ctrl["type"] != "velocity"
    first = schedule.phases[0]
    if scene.support is not None:
        scene.support.activate(first.contacts)
    from wbcvfi.runner.loop import _controller
    from wbcvfi.vfi.types import DistanceTerms

    v0 = np.zeros(scene.robot.nv)
    engine, _ = _controller(cfg, scene)  # the run's own controller: every row evaluated as the run would
    engine.set_task(first.task)
    engine.enforced = {c.name for c in scene.constraints}  # evaluate every constraint's QP rows at q0
    engine.active_equalities = first.equalities
    engine.build(scene.q0, v0 if torque else None, 0.0)
    scene.kin.update(scene.q0, v0 if torque else None)
    defaults = dict(engine.defaults)
    phases = [{"name": p.name, "enforced": [c.name for c in scene.constraints if c.name in p.enforced],
               "equalities": [scene.equality_names[i] for i in p.equalities], "contacts": list(p.contacts),
               "max_duration": p.max_duration, "until_error": p.until_error, "goal": p.goal}
              for p in schedule.phases]
    rows: list[dict[str, Any]] = []
    types = {n: spec["type"] for n, spec in (cfg.get("constraints") or {}).items()}  # as written in the file
    for c, mon in zip(scene.constraints, engine.last_monitors):
        if hasattr(c, "exact_monitor"):  # far coal pairs: coal's exact distances, not the broad-phase bounds
            mon = c.exact_monitor(mon, scene.kin, 0.0)
        jets = engine.last_row_jets.get(c.name)
        enforced_in = [p.name for p in schedule.phases if c.name in p.enforced]
        lemma = [None] * len(mon.names)
        if torque and c.name in first.enforced and jets is not None and jets.shape[0] >= len(mon.names):
            jets = jets[: len(mon.names)]  # (coal: the witness rows, one per pair, come first)
            J = jets[:, 3:]
            terms = DistanceTerms(jets[:, 0], J, jets[:, 1] - J @ v0, jets[:, 2], np.zeros(jets.shape[0]),
                                  list(mon.names))
            lemma = _lemma_rows(c, terms, v0, defaults)
        if len(lemma) != len(mon.names):  # a monitor that reduces its rows (the CoM's min): no per-row check
            lemma = [None] * len(mon.names)
        for i, nm in enumerate(mon.names):
            rows.append({"constraint": c.name, "row": nm, "type": types.get(c.name, c.kind), "unit": mon.unit,
                         "value": float(mon.value[i]), "bound": float(mon.bound[i]), "side": c.side,
                         "violation": float(mon.violation[i]), "enforced": bool(enforced_in),
                         "enforced_at_start": c.name in first.enforced,
                         "enforced_in": enforced_in if schedule.phased else None,
                         "order": 2 if torque else 1, "lemma_4_1": lemma[i]})
    return {"label": cfg["label"], "controller": ctrl["type"], "dt": cfg["time"]["dt"],
            "steps": schedule.max_steps(cfg["time"]["dt"]), "phases": phases if schedule.phased else None,
            "equalities": list(scene.equality_names), "rows": rows, "collisions_at_q0": _collisions(cfg, scene),
            "q0": [float(x) for x in scene.q0]}


def lemma_at_start(cfg: dict[str, Any]) -> list[str]:
    """The rows of a resolved case configuration ``cfg`` (one entry of :func:`~wbcvfi.runner.expand_cases`)
    enforced at t = 0 as second-order rows whose initial state (q0, v = 0) fails Lemma 4.1's sufficient
    conditions (thesis §4.1: d̃(0) > 0, η_d² > 4η_p, η_d > 2|ḋ̃(0)|/d̃(0)), evaluated by the run's own controller
    as ``wbcvfi check`` does; empty when every such row meets them (or the case has none)."""
    entry = _check_case(cfg)
    return [r["row"] for r in entry["rows"] if r["enforced_at_start"] and r["lemma_4_1"] is not None
            and not r["lemma_4_1"]["ok"]]


def check_experiment(path: str | Path, *, cases: list[str] | None = None) -> dict[str, Any]:
    """Validate and resolve experiment ``path`` without running it; returns a JSON-ready report.

    ``{"experiment", "file", "config": the validated top-level config (defaults filled in),
    "cases": {CASE: {"label", "controller", "dt", "steps", "phases", "overrides": {dotted path: value},
    "rows": [{"constraint", "row", "type", "unit", "value", "bound", "violation", "enforced",
    "enforced_in", "order", "lemma_4_1": None | {"ok", "exact_ok", "eta_d", "eta_p", "d_tilde0",
    "d_tilde_dot0", "eta_d_min", "reason"}}], "collisions_at_q0": [[geom1, geom2]] | None, "q0"}}}``.
    Values are at t = 0, q0 and v = 0. Raises :class:`~wbcvfi.errors.ConfigError` (naming the file
    and key path) or :class:`~wbcvfi.errors.UnknownNameError` for bad input, as ``wbcvfi run`` would.
    """
    from wbcvfi.runner.config import load_cases

    cfg, expanded = load_cases(path, cases)  # initial joints inside their limits, known joint names
    base = copy.deepcopy({k: v for k, v in cfg.items() if not k.startswith("_")})
    report: dict[str, Any] = {"experiment": cfg["experiment"], "file": str(path), "config": base, "cases": {}}
    for name, case_cfg in expanded.items():
        entry = _check_case(case_cfg)
        entry["overrides"] = _diff({k: v for k, v in base.items() if k != "cases"}, case_cfg)
        report["cases"][name] = entry
    return report


def _num(x: float | None, unit: str = "") -> str:
    return "-" if x is None else f"{x:.4g}{(' ' + unit) if unit else ''}"


def _lemma_text(r: dict[str, Any] | None, order: int, enforced: bool) -> str:
    if order == 1:
        return "n/a (1st order)"
    if r is None:
        return "-" if not enforced else "n/a (not at t=0)"
    if r["ok"]:
        return f"ok (eta_d {r['eta_d']:g} > {r['eta_d_min']:.3g})"
    if r["exact_ok"]:
        return f"exact ok; thesis conditions fail: {r['reason']}"
    return f"FAILS: {r['reason']}"


def _enforced_text(r: dict[str, Any]) -> str:
    if not r["enforced"]:
        return "monitored"
    if r["enforced_in"] is None:
        return "yes"
    phases = list(dict.fromkeys(r["enforced_in"]))
    return "all phases" if len(r["enforced_in"]) == r["_phases"] else ",".join(phases)


def _row_cells(r: dict[str, Any]) -> tuple[str, ...]:
    rel = "<=" if r["side"] == "inside" or r["type"] == "tilt_cone" else ">="
    viol = "-" if r["violation"] == 0.0 else f"VIOLATED by {r['violation']:.3g} {r['unit']}"
    return (r["row"], r["type"], _enforced_text(r), _num(r["value"], r["unit"]), f"{rel} {_num(r['bound'])}", viol,
            _lemma_text(r["lemma_4_1"], r["order"], r["enforced"]))


def _group_cells(group: list[dict[str, Any]]) -> tuple[str, ...]:
    """One line for a constraint with many rows: its closest row, worst violation and Lemma 4.1 count."""
    closest = min(group, key=lambda r: r["value"] - r["bound"] if r["side"] == "outside" else r["bound"] - r["value"])
    worst = max(group, key=lambda r: r["violation"])
    viol = "-" if worst["violation"] == 0.0 else (
        f"{sum(r['violation'] > 0 for r in group)} VIOLATED, worst {worst['violation']:.3g} {worst['unit']} "
        f"({worst['row']})")
    lemmas = [r["lemma_4_1"] for r in group if r["lemma_4_1"] is not None]
    if group[0]["order"] == 1:
        lemma = "n/a (1st order)"
    elif not lemmas:
        lemma = "-"
    else:
        failing = [r for r in lemmas if not r["ok"]]
        lemma = f"ok ({len(lemmas)} rows)" if not failing else f"{len(failing)} of {len(lemmas)} FAIL (see --json)"
    return (f"{group[0]['constraint']} ({len(group)} rows; closest {closest['row']})", group[0]["type"],
            _enforced_text(group[0]), _num(closest["value"], closest["unit"]), f">= {_num(closest['bound'])}"
            if closest["side"] == "outside" else f"<= {_num(closest['bound'])}", viol, lemma)


def format_report(report: dict[str, Any], *, config: bool = True, max_rows: int = 12) -> str:
    """Plain-text form of :func:`check_experiment`'s report (what ``wbcvfi check`` prints).

    A constraint with more than ``max_rows`` rows (coal pairs, joint-limit cones) is one line: its
    closest row, the number of violated rows and the worst, and the Lemma 4.1 count.
    """
    from wbcvfi.cli_robots import _table

    out = [f"experiment {report['experiment']} ({report['file']}): valid, {len(report['cases'])} case(s)"]
    if config:
        out += ["", "resolved configuration (defaults filled in; cases' overrides below):", "",
                _yaml(report["config"]).rstrip()]
    for name, case in report["cases"].items():
        rows = [{**r, "_phases": len(case["phases"] or [])} for r in case["rows"]]
        n_on = sum(r["enforced"] for r in rows)
        out += ["", f"case {name} ({case['label']}): {case['controller']} control, {case['steps']} steps of "
                f"{case['dt']:g} s; {n_on} enforced / {len(rows)} monitored rows"]
        if case["overrides"]:
            out.append("  overrides: " + ", ".join(f"{k} = {v!r}" for k, v in case["overrides"].items()))
        if case["phases"]:
            for p in case["phases"]:
                until = f"until ||e|| <= {p['until_error']:g}" if p["until_error"] is not None else "runs"
                goal = ", goal" if p["goal"] else ""
                out.append(f"  phase {p['name']}{goal}: {until}, at most {p['max_duration']:g} s; enforces "
                           f"{', '.join(p['enforced']) or 'nothing'}"
                           + (f"; holds {', '.join(p['equalities'])}" if p["equalities"] else "")
                           + (f"; contacts {', '.join(p['contacts'])}" if p["contacts"] else ""))
        elif case["equalities"]:
            out.append(f"  equalities held: {', '.join(case['equalities'])}")
        table = []
        groups: dict[str, list[dict[str, Any]]] = {}
        for r in rows:
            groups.setdefault(r["constraint"], []).append(r)
        for group in groups.values():
            if len(group) <= max_rows:
                table += [_row_cells(r) for r in group]
            else:
                table.append(_group_cells(group))
        if table:
            out.append(_table(table, ("row", "type", "enforced", "value at q0", "bound", "violation", "Lemma 4.1")))
        hits = case["collisions_at_q0"]
        if hits is None:
            out.append("  collision check at q0: nothing to check")
        else:
            out.append(f"  collision check at q0 (coal, real geometry): {len(hits)} colliding pair(s)"
                       + ("".join(f"\n    {a} | {b}" for a, b in hits[:20])))
    bad = problems(report)
    out += ["", (f"{len(bad)} problem(s) at the start: " + "; ".join(bad[:10]) + (" ..." if len(bad) > 10 else ""))
            if bad else "at the start every enforced row holds (and Lemma 4.1 where it applies), nothing collides"]
    return "\n".join(out)


def problems(report: dict[str, Any]) -> list[str]:
    """What is wrong at the initial state: rows enforced from t = 0 that are violated or fail Lemma 4.1's
    (thesis) conditions, and colliding pairs; one text per problem, ``CASE: ...``."""
    out = []
    for name, case in report["cases"].items():
        for r in case["rows"]:
            if not r["enforced_at_start"]:
                continue
            if r["violation"] > 0:
                out.append(f"{name}: {r['row']} violated by {r['violation']:.3g} {r['unit']}")
            if r["lemma_4_1"] is not None and not r["lemma_4_1"]["ok"]:
                out.append(f"{name}: {r['row']} fails Lemma 4.1")
        for a, b in case["collisions_at_q0"] or []:
            out.append(f"{name}: {a} and {b} collide")
    return out
