"""A small validator for experiment YAML files: every error names the file, the key path and,
where there is a finite set, the valid choices — never a traceback from deep inside.

Schemas are plain data: a :class:`Record` (mapping of known keys to :class:`Field`), a
:class:`Variant` (a record chosen by its ``type`` key), :class:`ListOf` and :class:`MapOf`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

from wbcvfi.errors import ConfigError

__all__ = ["Field", "Record", "Variant", "ListOf", "MapOf", "Number", "Vector", "validate", "MISSING"]


class _Missing:
    def __repr__(self) -> str:
        return "MISSING"


MISSING: Any = _Missing()


@dataclass(frozen=True)
class Number:
    """A real number (int or float, not bool) with optional bounds."""

    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    integer: bool = False


@dataclass(frozen=True)
class Vector:
    """A list of ``size`` numbers (any size if None)."""

    size: int | None = None


@dataclass(frozen=True)
class Field:
    """One key: its kind (a Python type, Number, Vector, Record, Variant, ListOf, MapOf), default, choices."""

    kind: Any
    default: Any = MISSING
    choices: tuple[Any, ...] | None = None
    doc: str = ""
    check: Callable[[Any], str | None] | None = None  # returns an error text or None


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
            ctx.fail(path, f"expected {want}, got {value!r}")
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
