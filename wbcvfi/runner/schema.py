"""A small validator for experiment YAML files: every error names the file, the key path and,
where there is a finite set, the valid choices — never a traceback from deep inside.

Schemas are plain data: a :class:`Record` (mapping of known keys to :class:`Field`), a
:class:`Variant` (a record chosen by its ``type`` key), :class:`ListOf` and :class:`MapOf`.
The same objects give the JSON Schema (draft 2020-12) of ``wbcvfi schema`` (:func:`to_json_schema`),
so the reference an editor validates with is the one the runner validates with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

from wbcvfi.errors import ConfigError

__all__ = ["Field", "Record", "Variant", "ListOf", "MapOf", "Either", "Enum", "Number", "Vector", "validate",
           "to_json_schema", "MISSING"]

#: Tolerance on the norm of a unit vector (``Vector(unit=True)``): |‖v‖ − 1| <= UNIT_TOL.
UNIT_TOL = 1e-3


class _Missing:
    def __repr__(self) -> str:
        return "MISSING"


MISSING: Any = _Missing()


@dataclass(frozen=True)
class Number:
    """A finite real number (int or float, not bool) with optional bounds; NaN is never accepted,
    ±inf only where ``allow_inf`` says so."""

    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    integer: bool = False
    allow_inf: bool = False


@dataclass(frozen=True)
class Vector:
    """A list of ``size`` finite numbers (any size if None); ``unit``: its norm must be 1 (± :data:`UNIT_TOL`)."""

    size: int | None = None
    unit: bool = False


@dataclass(frozen=True)
class Field:
    """One key: its kind (a Python type, Number, Vector, Record, Variant, ListOf, MapOf), default, choices."""

    kind: Any
    default: Any = MISSING
    choices: tuple[Any, ...] | None = None
    doc: str = ""
    check: Callable[[Any], str | None] | None = None  # returns an error text or None
    unit: str = ""  # SI unit of a number or vector ("m", "rad/s", "1" for dimensionless)


@dataclass(frozen=True)
class Record:
    fields: dict[str, Field]
    open: bool = False  # open records accept unknown keys (kept as they are)


@dataclass(frozen=True)
class Variant:
    """A record selected by ``data[key]`` among ``options`` (the key itself is kept)."""

    options: dict[str, Record]
    key: str = "type"
    default: str | None = None


@dataclass(frozen=True)
class ListOf:
    item: Any
    min_items: int = 0


@dataclass(frozen=True)
class MapOf:
    """A mapping name -> item (names are strings)."""

    item: Any
    min_items: int = 0


@dataclass(frozen=True)
class Either:
    """One of several kinds (e.g. an obstacle name or an inline plane record), chosen by the value's
    Python type, or by ``pick(value) -> index`` where two options take the same type."""

    options: tuple[Any, ...]
    pick: Callable[[Any], int] | None = None


@dataclass(frozen=True)
class Enum:
    """One of a fixed set of values, e.g. ``Either((Enum(("all", "none")), ListOf(str)))``."""

    values: tuple[Any, ...]


def _accepts(kind: Any, value: Any) -> bool:
    """Whether ``value`` has the Python type that ``kind`` reads (its content is checked later)."""
    if isinstance(kind, Enum):
        return any(type(value) is type(v) for v in kind.values)
    if isinstance(kind, (Record, Variant, MapOf)):
        return isinstance(value, dict)
    if isinstance(kind, (ListOf, Vector)):
        return isinstance(value, list)
    if isinstance(kind, Number):
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind is Any:
        return True
    types = kind if isinstance(kind, tuple) else (kind,)
    return isinstance(value, types) and (bool in types or not isinstance(value, bool))


def _kind_name(kind: Any) -> str:
    if isinstance(kind, Enum):
        return " or ".join(map(str, kind.values))
    if isinstance(kind, (Record, Variant, MapOf)):
        return "a mapping"
    if isinstance(kind, (ListOf, Vector)):
        return "a list"
    if isinstance(kind, Number):
        return "a number"
    types = kind if isinstance(kind, tuple) else (kind,)
    return " or ".join(_type_name(t()) for t in types)


@dataclass
class _Ctx:
    file: str
    errors: list[str] = field(default_factory=list)

    def fail(self, path: str, msg: str) -> None:
        self.errors.append(f"{self.file}: {path or '<top>'}: {msg}")


def _join(path: str, key: Any) -> str:
    return f"{path}.{key}" if path else str(key)


def _type_name(x: Any) -> str:
    return {dict: "a mapping", list: "a list", str: "a string", bool: "a boolean", int: "an integer",
            float: "a number", type(None): "null"}.get(type(x), type(x).__name__)


def _check(kind: Any, value: Any, path: str, ctx: _Ctx) -> Any:
    if isinstance(kind, Record):
        return _record(kind, value, path, ctx)
    if isinstance(kind, Variant):
        return _variant(kind, value, path, ctx)
    if isinstance(kind, Enum):
        if not any(type(value) is type(v) and value == v for v in kind.values):
            ctx.fail(path, f"invalid value {value!r}; valid choices: {', '.join(map(str, kind.values))}")
        return value
    if isinstance(kind, Either):
        if kind.pick is not None:
            return _check(kind.options[kind.pick(value)], value, path, ctx)
        for option in kind.options:
            if _accepts(option, value):
                return _check(option, value, path, ctx)
        ctx.fail(path, f"expected {' or '.join(_kind_name(o) for o in kind.options)}, got {_type_name(value)} {value!r}")
        return value
    if isinstance(kind, ListOf):
        if not isinstance(value, list):
            ctx.fail(path, f"expected a list, got {_type_name(value)}")
            return value
        if len(value) < kind.min_items:
            ctx.fail(path, f"needs at least {kind.min_items} item(s)")
        return [_check(kind.item, v, _join(path, i), ctx) for i, v in enumerate(value)]
    if isinstance(kind, MapOf):
        if not isinstance(value, dict):
            ctx.fail(path, f"expected a mapping of names, got {_type_name(value)}")
            return value
        if len(value) < kind.min_items:
            ctx.fail(path, f"needs at least {kind.min_items} entr{'y' if kind.min_items == 1 else 'ies'}")
        return {str(k): _check(kind.item, v, _join(path, k), ctx) for k, v in value.items()}
    if isinstance(kind, Number):
        if isinstance(value, str):  # YAML 1.1 reads 1.0e6 (no sign in the exponent) as a string
            try:
                value = float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            ctx.fail(path, f"expected a number, got {_type_name(value)} {value!r}")
            return value
        if math.isnan(value) or (math.isinf(value) and not kind.allow_inf):
            ctx.fail(path, f"expected a finite number, got {value!r}")
            return value
        if kind.integer and not float(value).is_integer():
            ctx.fail(path, f"expected an integer, got {value!r}")
        lo = kind.minimum
        if lo is not None and (value < lo or (kind.exclusive_minimum and value <= lo)):
            ctx.fail(path, f"must be {'>' if kind.exclusive_minimum else '>='} {lo}, got {value!r}")
        if kind.maximum is not None and value > kind.maximum:
            ctx.fail(path, f"must be <= {kind.maximum}, got {value!r}")
        return int(value) if kind.integer else float(value)
    if isinstance(kind, Vector):
        ok = isinstance(value, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        if not ok or (kind.size is not None and len(value) != kind.size):
            want = f"a list of {kind.size} numbers" if kind.size else "a list of numbers"
            got = f"{len(value)} items {value!r}" if isinstance(value, list) else f"{_type_name(value)} {value!r}"
            ctx.fail(path, f"expected {want}, got {got}")
            return value
        if not all(math.isfinite(v) for v in value):
            ctx.fail(path, f"expected finite numbers, got {value!r}")
            return value
        if kind.unit:
            norm = math.sqrt(sum(float(v) ** 2 for v in value))
            if abs(norm - 1.0) > UNIT_TOL:
                hint = f"; normalised: [{', '.join(f'{v / norm:.6g}' for v in value)}]" if norm > 0 else ""
                ctx.fail(path, f"expected a unit vector (norm 1), got {value!r} of norm {norm:.6g}{hint}")
                return value
        return [float(v) for v in value]
    if kind is Any:
        return value
    if isinstance(kind, tuple):
        if not isinstance(value, kind) or (bool not in kind and isinstance(value, bool)):
            ctx.fail(path, f"expected one of {[k.__name__ for k in kind]}, got {_type_name(value)} {value!r}")
        return value
    if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
        ctx.fail(path, f"expected {_type_name(kind())}, got {_type_name(value)} {value!r}")
    return value


def _record(rec: Record, value: Any, path: str, ctx: _Ctx, skip: tuple[str, ...] = ()) -> Any:
    if not isinstance(value, dict):
        ctx.fail(path, f"expected a mapping, got {_type_name(value)}")
        return value
    out: dict[str, Any] = {k: value[k] for k in skip if k in value}
    for k in value:
        if k not in rec.fields and k not in skip and not rec.open:
            ctx.fail(_join(path, k), f"unknown key; valid keys: {', '.join(sorted(rec.fields))}")
    for name, f in rec.fields.items():
        p = _join(path, name)
        if name not in value:
            if f.default is MISSING:
                ctx.fail(p, "missing required key" + (f" ({f.doc})" if f.doc else ""))
            else:
                out[name] = f.default() if callable(f.default) else f.default
            continue
        if value[name] is None and f.default is None:  # optional key explicitly left empty
            out[name] = None
            continue
        v = _check(f.kind, value[name], p, ctx)
        if f.choices is not None and v not in f.choices:
            ctx.fail(p, f"invalid value {v!r}; valid choices: {', '.join(map(str, f.choices))}")
        if f.check is not None and not ctx.errors:
            msg = f.check(v)
            if msg:
                ctx.fail(p, msg)
        out[name] = v
    if rec.open:
        out.update({k: v for k, v in value.items() if k not in out})
    return out


def _variant(var: Variant, value: Any, path: str, ctx: _Ctx) -> Any:
    if not isinstance(value, dict):
        ctx.fail(path, f"expected a mapping with a {var.key!r} key, got {_type_name(value)}")
        return value
    kind = value.get(var.key, var.default)
    if kind is None:
        ctx.fail(_join(path, var.key), f"missing required key; valid choices: {', '.join(sorted(var.options))}")
        return value
    if kind not in var.options:
        ctx.fail(_join(path, var.key), f"unknown {var.key} {kind!r}; valid choices: {', '.join(sorted(var.options))}")
        return value
    out = _record(var.options[kind], value, path, ctx, skip=(var.key,))
    if isinstance(out, dict):
        out[var.key] = kind
    return out


def validate(data: Any, schema: Any, *, file: str = "<config>") -> Any:
    """Validate ``data`` against ``schema``; returns the data with defaults filled in.

    Raises :class:`~wbcvfi.errors.ConfigError` listing every problem found (file: key.path: message).
    """
    ctx = _Ctx(file)
    out = _check(schema, data, "", ctx)
    if ctx.errors:
        raise ConfigError("invalid experiment configuration:\n  " + "\n  ".join(ctx.errors))
    return out


# ------------------------------------------------------------------------------ JSON Schema
_JSON_TYPES = {str: "string", bool: "boolean", int: "integer", float: "number", dict: "object", list: "array",
               type(None): "null"}


def _json_kind(kind: Any) -> dict[str, Any]:
    """The JSON Schema (2020-12) of one kind (without the field's own description/default)."""
    if isinstance(kind, Record):
        props = {name: _json_field(f) for name, f in kind.fields.items()}
        out: dict[str, Any] = {"type": "object", "properties": props}
        req = [name for name, f in kind.fields.items() if f.default is MISSING]
        if req:
            out["required"] = req
        if not kind.open:
            out["additionalProperties"] = False
        return out
    if isinstance(kind, Variant):
        return _json_variant(kind)
    if isinstance(kind, Either):
        return {"anyOf": [_json_kind(o) for o in kind.options]}
    if isinstance(kind, Enum):
        return {"enum": list(kind.values)}
    if isinstance(kind, ListOf):
        out = {"type": "array", "items": _json_kind(kind.item)}
        if kind.min_items:
            out["minItems"] = kind.min_items
        return out
    if isinstance(kind, MapOf):
        out = {"type": "object", "additionalProperties": _json_kind(kind.item)}
        if kind.min_items:
            out["minProperties"] = kind.min_items
        return out
    if isinstance(kind, Number):
        out = {"type": "integer" if kind.integer else "number"}
        if kind.minimum is not None:
            out["exclusiveMinimum" if kind.exclusive_minimum else "minimum"] = kind.minimum
        if kind.maximum is not None:
            out["maximum"] = kind.maximum
        return out
    if isinstance(kind, Vector):
        out = {"type": "array", "items": {"type": "number"}}
        if kind.size is not None:
            out["minItems"] = out["maxItems"] = kind.size
        return out
    if kind is Any:
        return {}
    if isinstance(kind, tuple):
        return {"type": [_JSON_TYPES[k] for k in kind]}
    return {"type": _JSON_TYPES[kind]}


def _json_variant(var: Variant) -> dict[str, Any]:
    """One ``if``/``then`` per option on the selector key (so an editor reports the option's own keys)."""
    branches = []
    for name, rec in var.options.items():
        then = _json_kind(rec)
        then["properties"] = {var.key: {"const": name}, **then["properties"]}
        cond: dict[str, Any] = {"properties": {var.key: {"const": name}}, "required": [var.key]}
        if name == var.default:  # the selector may be left out for the default option
            cond = {"anyOf": [cond, {"not": {"required": [var.key]}}]}
        branches.append({"if": cond, "then": then})
    sel: dict[str, Any] = {"enum": sorted(var.options), "description": f"selects the kind; one of {', '.join(sorted(var.options))}"}
    if var.default is not None:
        sel["default"] = var.default
    out: dict[str, Any] = {"type": "object", "properties": {var.key: sel}, "allOf": branches}
    if var.default is None:
        out["required"] = [var.key]
    return out


def _describe(f: Field) -> str:
    """The field's documentation line: text, unit, unit-vector and finiteness notes."""
    text = f.doc
    if isinstance(f.kind, Vector) and f.kind.unit:
        text += f" (a unit vector: norm 1 within {UNIT_TOL:g}, not normalised for you)"
    elif f.unit == "1":
        text += " (dimensionless)"
    elif f.unit and f"[{f.unit}]" not in text:
        text = f"{text} [{f.unit}]".strip()
    if isinstance(f.kind, Number) and f.kind.allow_inf:
        text += " (.inf allowed)"
    return text


def _json_field(f: Field) -> dict[str, Any]:
    out = _json_kind(f.kind)
    if f.choices is not None:
        out["enum"] = list(f.choices)
    if f.default is None:  # optional: null or absent means "not given"
        out = {"anyOf": [out, {"type": "null"}]}
    desc = _describe(f)
    if desc:
        out["description"] = desc
    if f.unit:
        out["x-unit"] = f.unit
    if f.default is not MISSING and not callable(f.default):
        out["default"] = f.default
    return out


def to_json_schema(schema: Any, *, title: str = "", description: str = "") -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of ``schema``: types, ranges, choices, defaults, units (``x-unit``)
    and each key's documentation (``description``). NaN and inf cannot be written in JSON, so the
    finiteness checks of :class:`Number` have no JSON counterpart (the runner still applies them)."""
    out: dict[str, Any] = {"$schema": "https://json-schema.org/draft/2020-12/schema"}
    if title:
        out["title"] = title
    if description:
        out["description"] = description
    out.update(_json_kind(schema))
    return out
