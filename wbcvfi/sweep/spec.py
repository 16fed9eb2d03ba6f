"""Sweep files: a base experiment, distributions over its dotted keys, a sample count and a seed.

A sweep file reads like this (see ``experiments/sweeps/``)::

    sweep: sovfi_random_obstacles
    base: ../sovfi_dynamic_obstacle.yaml        # relative to the sweep file
    cases: [no_vfi, static_assumption, sovfi]   # default: every case of the base
    samples: 1000
    seed: 7
    set: {time.duration: 2.0}                   # fixed overrides, as a case's set:
    vars:                                       # random helpers, not experiment keys
      ratio: {dist: uniform, low: 1.1, high: 2.0}
    parameters:                                 # dotted key -> distribution
      constraints.ee_ball.d_safe: {dist: uniform, low: 0.15, high: 0.3}
      constraints.ee_ball.eta_p: {dist: log_uniform, low: 2.0, high: 40.0}
      constraints.ee_ball.eta_d: {dist: derived, expr: "ratio * 2 * sqrt(constraints.ee_ball.eta_p)"}
    accept: {lemma_4_1: sovfi}                 # redraw a sample that starts outside Lemma 4.1 (optional)
    report: {tolerance: 0.001, speed_of: ball, gains: [constraints.ee_ball.eta_p]}

Distributions (``dist``): ``uniform`` (low, high; numbers or equal-length vectors), ``log_uniform``
(low, high > 0), ``normal`` (mean, std, optional low/high truncation), ``choice`` (values, optional
weights), ``grid`` (values, or low/high/num with optional log), ``unit_vector`` (uniform on the unit
sphere, size 3) and ``derived`` (expr, see :mod:`wbcvfi.sweep.expr`). Grid parameters span a
Cartesian product; ``samples`` is then the number of samples per grid point (grid points vary
fastest, so the first samples cover the whole grid once). Sample ``i`` draws its random values from
``numpy.random.default_rng(seed_i)`` with ``seed_i`` from ``SeedSequence([seed, i])``, in file order
(vars, then parameters): a sample is reproducible from the sweep file and its index alone.

``accept`` conditions a sample on the hypotheses of a theorem, by rejection: with ``lemma_4_1: CASE``, a draw
whose case CASE starts (t = 0, q0, v = 0) with an enforced second-order row outside Lemma 4.1's sufficient
conditions — d̃(0) > 0 and η_d > 2|ḋ̃(0)|/d̃(0) besides the gains' η_d² > 4η_p (thesis §4.1, (4.9)–(4.19); the
run's own check, :func:`wbcvfi.runner.check.lemma_at_start`) — is redrawn from ``SeedSequence([seed, i, k])``,
k = 1, 2, ... (draw 0 is the plain ``seed_i`` above, so accepted first draws are unchanged), at most
``max_draws`` times; the accepted draw's k is the sample's ``draw``. A sample that finds no accepted draw is
a ConfigError before anything runs.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from wbcvfi.errors import ConfigError
from wbcvfi.runner import expand_cases, load_experiment
from wbcvfi.runner.schema import Field, ListOf, MapOf, Number, Record, Variant, validate
from wbcvfi.sweep.expr import Expression

__all__ = ["SWEEP_SCHEMA", "Sample", "SweepSpec", "load_sweep", "set_dotted"]

POS = Number(minimum=0.0, exclusive_minimum=True)
NONNEG = Number(minimum=0.0)
SCALAR_OR_VECTOR = (int, float, list)
_NUM = Field(SCALAR_OR_VECTOR, doc="a number or a list of numbers")

DIST = Variant({
    "uniform": Record({"low": _NUM, "high": _NUM}),
    "log_uniform": Record({"low": _NUM, "high": _NUM}),
    "normal": Record({"mean": _NUM, "std": _NUM, "low": Field(SCALAR_OR_VECTOR, None), "high": Field(SCALAR_OR_VECTOR, None)}),
    "choice": Record({"values": Field(ListOf(Any, min_items=1)), "weights": Field(ListOf(NONNEG), None)}),
    "grid": Record({"values": Field(ListOf(Any, min_items=1), None), "low": Field(Number(), None),
                    "high": Field(Number(), None), "num": Field(Number(minimum=1, integer=True), None),
                    "log": Field(bool, False)}),
    "unit_vector": Record({}),
    "derived": Record({"expr": Field(str, doc="arithmetic over dotted keys and vars, e.g. 2.2 * sqrt(x.eta_p)")}),
}, key="dist")

HEATMAP = Record({
    "x": Field(str, doc="a grid parameter (dotted key) on the x axis"),
    "y": Field(str, doc="a grid parameter on the y axis"),
    "case": Field(str, doc="the case whose violation rate is mapped"),
    "boundary": Field(str, None, choices=("lemma_4_1",), doc="draw eta_d^2 = 4 eta_p (x: eta_p, y: eta_d)"),
})

REPORT = Record({
    "tolerance": Field(NONNEG, 1e-3, doc="a row violated by more than this counts [m or rad] (discretisation)"),
    "constraints": Field(ListOf(str), None, doc="constraints whose rows count for violations (default: all)"),
    "margin": Field(ListOf(str), None, doc="distance constraints whose margin min(d - d_safe) is reported "
                                           "(default: report.constraints)"),
    "speed_of": Field(str, None, doc="obstacle whose peak speed the margin is plotted against"),
    "gains": Field(ListOf(str), None, doc="dotted keys (parameters) the margin is plotted against"),
    "heatmap": Field(HEATMAP, None, doc="violation-rate map over two grid parameters"),
})

ACCEPT = Record({
    "lemma_4_1": Field(str, None, doc="a case: redraw a sample whose enforced second-order rows start outside "
                                      "Lemma 4.1's conditions in that case"),
    "max_draws": Field(Number(minimum=1, maximum=1000, integer=True), 50, doc="draws tried per sample"),
})

SWEEP_SCHEMA = Record({
    "sweep": Field(str, doc="name of the sweep"),
    "description": Field(str, ""),
    "base": Field(str, doc="the base experiment file (relative to the sweep file)"),
    "cases": Field(ListOf(str, min_items=1), None, doc="cases of the base run per sample (default: all)"),
    "samples": Field(Number(minimum=1, integer=True), doc="sample count (per grid point with grid parameters)"),
    "seed": Field(Number(minimum=0, integer=True)),
    "set": Field(dict, None, doc="fixed overrides: dotted key -> value"),
    "vars": Field(MapOf(DIST), None, doc="named random helpers used by derived expressions"),
    "parameters": Field(MapOf(DIST, min_items=1), doc="dotted key of the experiment -> distribution"),
    "accept": Field(ACCEPT, None, doc="conditions a sample must meet at t = 0 (else it is redrawn)"),
    "report": Field(REPORT, None),
})

#: Mappings of named entries in an experiment: a sweep may add an entry there (validated as any other).
NAMED_MAPS = ("constraints", "obstacles", "equalities", "phases")


def set_dotted(cfg: dict[str, Any], dotted: str, value: Any, *, where: str) -> None:
    """Set ``cfg[a][b][c] = value`` for ``dotted = "a.b.c"``; the key must exist (new names only in NAMED_MAPS)."""
    keys = dotted.split(".")
    node: Any = cfg
    for i, k in enumerate(keys[:-1]):
        if isinstance(node, dict) and node.get(k) is None and i == 0 and k in NAMED_MAPS:
            node[k] = {}
        if not isinstance(node, dict) or k not in node or not isinstance(node[k], dict):
            valid = f"; valid keys: {', '.join(sorted(node))}" if isinstance(node, dict) else ""
            raise ConfigError(f"{where}: {dotted!r}: no mapping at {'.'.join(keys[: i + 1])!r}{valid}")
        node = node[k]
    new_name = len(keys) == 2 and keys[0] in NAMED_MAPS
    if keys[-1] not in node and not new_name:
        raise ConfigError(f"{where}: {dotted!r}: unknown key {keys[-1]!r}; valid keys: {', '.join(sorted(node))}")
    node[keys[-1]] = copy.deepcopy(value)


def get_dotted(cfg: dict[str, Any], dotted: str) -> Any:
    """``cfg[a][b][c]`` for ``"a.b.c"`` (KeyError if absent)."""
    node: Any = cfg
    for k in dotted.split("."):
        if not isinstance(node, dict) or k not in node:
            raise KeyError(dotted)
        node = node[k]
    return node


def _vec(x: Any) -> np.ndarray:
    return np.asarray(x, dtype=float)


@dataclass
class Dist:
    """One validated distribution (``kind`` as in the file, ``args`` its keys)."""

    kind: str
    args: dict[str, Any]
    where: str
    expr: Expression | None = None

    def __post_init__(self) -> None:
        a, k = self.args, self.kind
        if k in ("uniform", "log_uniform", "normal"):
            lo_key, hi_key = ("low", "high") if k != "normal" else ("mean", "std")
            for key in (lo_key, hi_key, "low", "high"):
                v = a.get(key)
                if v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool)) and not (
                        isinstance(v, list) and v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
                    raise ConfigError(f"{self.where}.{key}: expected a number or a list of numbers, got {v!r}")
            sizes = {np.size(a[key]) for key in (lo_key, hi_key) if a.get(key) is not None}
            if len(sizes) > 1 and 1 not in sizes:
                raise ConfigError(f"{self.where}: {lo_key} and {hi_key} have different lengths")
        if k in ("uniform", "log_uniform") and np.any(_vec(a["low"]) > _vec(a["high"])):
            raise ConfigError(f"{self.where}: low must be <= high, got low={a['low']!r}, high={a['high']!r}")
        if k == "log_uniform" and np.any(_vec(a["low"]) <= 0):
            raise ConfigError(f"{self.where}.low: a log_uniform needs low > 0, got {a['low']!r}")
        if k == "normal" and np.any(_vec(a["std"]) < 0):
            raise ConfigError(f"{self.where}.std: must be >= 0, got {a['std']!r}")
        if k == "choice" and a.get("weights") is not None:
            if len(a["weights"]) != len(a["values"]) or sum(a["weights"]) <= 0:
                raise ConfigError(f"{self.where}.weights: needs one weight >= 0 per value "
                                  f"({len(a['values'])}), not all zero")
        if k == "grid":
            self.args["values"] = self._grid_values()
        if k == "derived":
            self.expr = Expression(a["expr"], where=self.where)

    def _grid_values(self) -> list[Any]:
        a = self.args
        if a.get("values") is not None:
            if any(a.get(k) is not None for k in ("low", "high", "num")):
                raise ConfigError(f"{self.where}: give either values or low/high/num, not both")
            return list(a["values"])
        missing = [k for k in ("low", "high", "num") if a.get(k) is None]
        if missing:
            raise ConfigError(f"{self.where}: a grid needs values, or low, high and num (missing: {', '.join(missing)})")
        if a["log"]:
            if a["low"] <= 0 or a["high"] <= 0:
                raise ConfigError(f"{self.where}: a log grid needs low, high > 0")
            return [float(f"{x:.12g}") for x in np.geomspace(a["low"], a["high"], a["num"])]
        return [float(f"{x:.12g}") for x in np.linspace(a["low"], a["high"], a["num"])]

    def draw(self, rng: np.random.Generator) -> Any:
        """A random value (float or list of floats, or a choice's value as written)."""
        a, k = self.args, self.kind
        if k == "uniform":
            out = rng.uniform(_vec(a["low"]), _vec(a["high"]))
        elif k == "log_uniform":
            out = np.exp(rng.uniform(np.log(_vec(a["low"])), np.log(_vec(a["high"]))))
        elif k == "normal":
            out = self._truncated_normal(rng)
        elif k == "choice":
            w = None if a.get("weights") is None else _vec(a["weights"]) / np.sum(a["weights"])
            return copy.deepcopy(a["values"][int(rng.choice(len(a["values"]), p=w))])
        elif k == "unit_vector":
            v = rng.standard_normal(3)
            out = v / np.linalg.norm(v)
        else:  # grid and derived values are not drawn
            raise AssertionError(k)
        return float(out) if np.ndim(out) == 0 else [float(x) for x in out]

    def _truncated_normal(self, rng: np.random.Generator) -> np.ndarray:
        a = self.args
        mean, std = _vec(a["mean"]), _vec(a["std"])
        lo = _vec(a["low"]) if a.get("low") is not None else -np.inf
        hi = _vec(a["high"]) if a.get("high") is not None else np.inf
        for _ in range(1000):  # rejection: exact truncation, the draw count is part of the seed's stream
            out = rng.normal(mean, std)
            if np.all((out >= lo) & (out <= hi)):
                return out
        raise ConfigError(f"{self.where}: no draw inside [low, high] in 1000 tries (mean {a['mean']}, std {a['std']})")


@dataclass
class Sample:
    """One resolved sample: its index, seed, drawn values and the validated configuration of each case."""

    index: int
    seed: int
    values: dict[str, Any]
    configs: dict[str, dict[str, Any]]
    draw: int = 0  # the accepted draw (see ``accept``): 0 unless earlier draws were rejected


@dataclass
class SweepSpec:
    """A validated sweep file (see the module docstring). Build it with :func:`load_sweep`."""

    name: str
    file: str
    base_file: str
    description: str
    base: dict[str, Any]  # the base experiment with the sweep's fixed set: applied
    cases: list[str]
    samples: int
    seed: int
    vars: dict[str, Dist]
    parameters: dict[str, Dist]
    report: dict[str, Any]
    raw: dict[str, Any] = field(default_factory=dict)
    accept: dict[str, Any] | None = None

    @property
    def grid(self) -> list[tuple[str, list[Any]]]:
        """The grid parameters (name, values) in file order."""
        return [(k, d.args["values"]) for k, d in {**self.vars, **self.parameters}.items() if d.kind == "grid"]

    @property
    def grid_size(self) -> int:
        return int(np.prod([len(v) for _, v in self.grid])) if self.grid else 1

    @property
    def total(self) -> int:
        """Number of samples: ``samples`` (per grid point) x grid points."""
        return self.samples * self.grid_size

    def with_samples(self, n: int) -> SweepSpec:
        """The same sweep with another sample count (per grid point)."""
        if int(n) < 1:
            raise ConfigError(f"{self.file}: samples must be >= 1, got {n}")
        return SweepSpec(**{**self.__dict__, "samples": int(n)})

    def fingerprint(self) -> str:
        """Hash of everything that defines sample i except the sample count (so a sweep can be extended)."""
        text = json.dumps({k: v for k, v in self.raw.items() if k not in ("samples", "report", "description")}
                          | {"base": {k: v for k, v in self.base.items() if not k.startswith("_")}},
                          sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def sample_seed(self, index: int, draw: int = 0) -> int:
        key = [self.seed, int(index)] + ([int(draw)] if draw else [])
        return int(np.random.SeedSequence(key).generate_state(1)[0])

    def resolve(self, index: int, *, accept: bool = True) -> Sample:
        """Draw sample ``index`` and validate each case's configuration (ConfigError names the key). With
        the file's ``accept`` conditions (and ``accept=True``), rejected draws are redrawn (module docstring)."""
        if not 0 <= index < self.total:
            raise ConfigError(f"{self.file}: sample {index} out of range 0..{self.total - 1}")
        if not accept or not self.accept or not self.accept.get("lemma_4_1"):
            return self._draw(index, 0)
        from wbcvfi.runner.check import lemma_at_start

        case = self.accept["lemma_4_1"]
        failing: list[str] = []
        for k in range(int(self.accept["max_draws"])):
            sample = self._draw(index, k)
            failing = lemma_at_start(sample.configs[case])
            if not failing:
                return sample
        raise ConfigError(f"{self.file}: sample {index}: no draw of {self.accept['max_draws']} meets accept.lemma_4_1 "
                          f"(case {case}); the last fails at {', '.join(failing[:5])}")

    def _draw(self, index: int, draw: int) -> Sample:
        where = f"{self.file}: sample {index}" + (f" (draw {draw})" if draw else "")
        seed = self.sample_seed(index, draw)
        rng = np.random.default_rng(seed)
        dists = {**{f"vars.{k}": d for k, d in self.vars.items()}, **{f"parameters.{k}": d for k, d in self.parameters.items()}}
        values: dict[str, Any] = {}
        cell = index % self.grid_size
        grid = self.grid
        if grid:
            point = list(itertools.product(*[v for _, v in grid]))[cell]
            values.update({name: copy.deepcopy(v) for (name, _), v in zip(grid, point)})
        for label, d in dists.items():
            name = label.split(".", 1)[1]
            if d.kind not in ("grid", "derived"):
                values[name] = d.draw(rng)
        cfg = copy.deepcopy(self.base)
        resolving: list[str] = []

        def lookup(name: str) -> Any:
            if name in values:
                return values[name]
            label = f"vars.{name}" if name in self.vars else f"parameters.{name}"
            if label in dists:
                if name in resolving:
                    raise ConfigError(f"{where}: derived values depend on each other in a cycle: "
                                      f"{' -> '.join(resolving + [name])}")
                resolving.append(name)
                values[name] = dists[label].expr.evaluate(lookup)  # type: ignore[union-attr]
                resolving.pop()
                return values[name]
            try:
                return get_dotted(cfg, name)
            except KeyError:
                raise ConfigError(f"{where}: derived value reads {name!r}: not a var, a parameter or a key of the "
                                  f"experiment; vars: {', '.join(self.vars) or '-'}") from None

        for label, d in dists.items():
            if d.kind == "derived":
                lookup(label.split(".", 1)[1])
        for key in self.parameters:
            set_dotted(cfg, key, values[key], where=f"{where}: parameters")
        cfg["cases"] = {c: cfg["cases"][c] for c in self.cases}
        configs = expand_cases(cfg, file=where)
        for c in configs.values():  # plain data only: the workers need nothing but the package
            c["source_file"] = f"{self.file} sample {index}"
        return Sample(index, seed, values, configs, draw)


def _fix_header(exc: ConfigError) -> ConfigError:
    return ConfigError(str(exc).replace("invalid experiment configuration", "invalid sweep file", 1))


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file; ConfigError names the file, the key path and the valid choices."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"sweep file not found: {p}")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML: {exc}") from None
    try:
        spec = validate(data, SWEEP_SCHEMA, file=str(p))
    except ConfigError as exc:
        raise _fix_header(exc) from None
    base_path = (p.parent / spec["base"]).resolve() if not Path(spec["base"]).is_absolute() else Path(spec["base"])
    if not base_path.is_file():
        raise ConfigError(f"{p}: base: experiment file not found: {spec['base']} (looked for {base_path})")
    base = load_experiment(base_path)
    for key, value in (spec["set"] or {}).items():
        set_dotted(base, str(key), value, where=f"{p}: set")
    cases = spec["cases"] or list(base["cases"])
    bad = [c for c in cases if c not in base["cases"]]
    if bad:
        raise ConfigError(f"{p}: cases: unknown case(s) {bad} of {base_path.name}; valid choices: {', '.join(base['cases'])}")
    vars_ = {k: Dist(d["dist"], d, f"{p}: vars.{k}") for k, d in (spec["vars"] or {}).items()}
    params = {str(k): Dist(d["dist"], d, f"{p}: parameters.{k}") for k, d in spec["parameters"].items()}
    clash = sorted(set(vars_) & set(params))
    if clash:
        raise ConfigError(f"{p}: vars: {clash} also named as parameters")
    for label, d in [*[(f"vars.{k}", d) for k, d in vars_.items()], *[(f"parameters.{k}", d) for k, d in params.items()]]:
        for name in d.expr.names if d.expr is not None else []:  # names a derived value reads exist
            if name not in vars_ and name not in params and not _has(base, name):
                raise ConfigError(f"{p}: {label}: expr reads {name!r}: not a var, a parameter or a key of the experiment; "
                                  f"vars: {', '.join(vars_) or '-'}; parameters: {', '.join(params)}")
    probe = copy.deepcopy(base)
    for key in params:  # each parameter names an existing key (before anything is drawn)
        set_dotted(probe, key, get_dotted(probe, key) if _has(probe, key) else 0.0, where=f"{p}: parameters")
    report = spec["report"] or validate({}, REPORT, file=str(p))
    _check_report(report, params, vars_, base, cases, p)
    accept = spec["accept"]
    if accept is not None and accept["lemma_4_1"] is not None and accept["lemma_4_1"] not in cases:
        raise ConfigError(f"{p}: accept.lemma_4_1: unknown case {accept['lemma_4_1']!r}; valid choices: {', '.join(cases)}")
    return SweepSpec(spec["sweep"], str(p), str(base_path), spec["description"], base, cases, int(spec["samples"]),
                     int(spec["seed"]), vars_, params, report, raw=data, accept=accept)


def _has(cfg: dict[str, Any], key: str) -> bool:
    try:
        get_dotted(cfg, key)
        return True
    except KeyError:
        return False


def _check_report(report: dict[str, Any], params: dict[str, Dist], vars_: dict[str, Dist], base: dict[str, Any],
                  cases: list[str], p: Path) -> None:
    names = list(base.get("constraints") or {})
    for key in ("constraints", "margin"):
        bad = [c for c in report[key] or [] if c not in names]
        if bad:
            raise ConfigError(f"{p}: report.{key}: unknown constraint(s) {bad}; valid choices: {', '.join(names)}")
    obstacles = list(base.get("obstacles") or {})
    if report["speed_of"] is not None and report["speed_of"] not in obstacles:
        raise ConfigError(f"{p}: report.speed_of: unknown obstacle {report['speed_of']!r}; valid choices: "
                          f"{', '.join(obstacles)}")
    bad = [g for g in report["gains"] or [] if g not in params]
    if bad:
        raise ConfigError(f"{p}: report.gains: {bad} are not parameters; valid choices: {', '.join(params)}")
    hm = report["heatmap"]
    if hm is not None:
        grid = [k for k, d in {**vars_, **params}.items() if d.kind == "grid"]
        for axis in ("x", "y"):
            if hm[axis] not in grid:
                raise ConfigError(f"{p}: report.heatmap.{axis}: {hm[axis]!r} is not a grid parameter; valid choices: "
                                  f"{', '.join(grid) or '(none: add a dist: grid parameter)'}")
        if hm["case"] not in cases:
            raise ConfigError(f"{p}: report.heatmap.case: unknown case {hm['case']!r}; valid choices: {', '.join(cases)}")
