"""MkDocs hook: fills ``docs/schema.md`` with the experiment-file keys, rendered at build time from
``wbcvfi.runner.config.experiment_json_schema()`` (the schema the runner validates with, as
``wbcvfi schema`` prints it), so the page cannot drift from the code."""

from __future__ import annotations

import json
from typing import Any

MARKER = "<!-- schema-table -->"


def _type(node: dict[str, Any]) -> tuple[str, bool]:
    """A short type name and whether null is allowed."""
    options = node.get("anyOf", [node])
    nullable = any(o.get("type") == "null" for o in options)
    names = []
    for o in options:
        t = o.get("type")
        if t == "null":
            continue
        if "enum" in o:
            names.append("one of " + ", ".join(f"`{v}`" for v in o["enum"]))
        elif "const" in o:
            names.append(f"`{o['const']}`")
        elif t == "array":
            n = o.get("minItems") if o.get("minItems") == o.get("maxItems") else None
            item = _type(o.get("items", {}))[0] if o.get("items") else "any"
            names.append(f"list of {n} {item}" if n else f"list of {item}")
        elif t == "object" and "additionalProperties" in o and isinstance(o["additionalProperties"], dict):
            names.append("mapping NAME → …")
        else:
            names.append(str(t or "any"))
    return " or ".join(dict.fromkeys(names)) or "any", nullable


def _range(node: dict[str, Any]) -> str:
    for o in node.get("anyOf", [node]):
        parts = []
        for key, sym in (("minimum", "≥"), ("exclusiveMinimum", ">"), ("maximum", "≤"), ("exclusiveMaximum", "<")):
            if key in o:
                parts.append(f"{sym} {o[key]:g}")
        if parts:
            return ", ".join(parts)
    return ""


def _text(s: str) -> str:
    """Table-cell text: pipes and brackets escaped (``[m]`` is a unit, not a Markdown reference)."""
    return s.replace("|", "\\|").replace("[", "\\[").replace("]", "\\]")


def _rows(node: dict[str, Any], path: str, out: list[tuple[str, ...]], required: bool = False,
          variant: str = "") -> None:
    if path:
        t, nullable = _type(node)
        default = "" if "default" not in node else f"`{json.dumps(node['default'])}`"
        out.append((f"`{path}`" + (f" ({variant})" if variant else ""), t + (" or null" if nullable else ""),
                    _text(node.get("x-unit", "")), "required" if required and not default else default,
                    _range(node), _text(node.get("description", ""))))
    for o in node.get("anyOf", [node]):
        if o.get("type") != "object":
            continue
        req = set(o.get("required", []))
        for key, child in o.get("properties", {}).items():
            if key == "type" and "allOf" in o:
                continue  # the variant selector: listed with each variant below
            _rows(child, f"{path}.{key}" if path else key, out, key in req, variant)
        if isinstance(o.get("additionalProperties"), dict):
            _rows(o["additionalProperties"], f"{path}.NAME", out, False, variant)
        for branch in o.get("allOf", []):
            kind = branch["if"]["properties"]["type"]["const"]
            then = branch["then"]
            req = set(then.get("required", []))
            for key, child in then.get("properties", {}).items():
                if key != "type":
                    _rows(child, f"{path}.{key}", out, key in req, f"type: {kind}")


def schema_table() -> str:
    from wbcvfi.runner.config import experiment_json_schema

    out: list[tuple[str, ...]] = []
    _rows(experiment_json_schema(), "", out)
    lines = ["| key | type | unit | default | range | what |", "|---|---|---|---|---|---|"]
    lines += ["| " + " | ".join(r) + " |" for r in out]
    return "\n".join(lines)


def on_page_markdown(markdown: str, page: Any, **_: Any) -> str:
    if MARKER in markdown:
        return markdown.replace(MARKER, schema_table())
    return markdown
