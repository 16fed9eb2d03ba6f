"""Reading experiment YAML files strictly: duplicate keys are errors, binary files are named as such.

PyYAML's ``safe_load`` keeps the last of two equal keys silently (a second ``sovfi: {constraints: none}``
would replace the first case without a word) and reads ``1.0e6`` (no sign in the exponent) as a string,
as YAML 1.1 says. :func:`read_yaml` composes the document first, rejects a key repeated in any mapping
at any depth (naming its key path and both lines), and reads floats as YAML 1.2 does.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from wbcvfi.errors import ConfigError

__all__ = ["ExperimentLoader", "read_yaml", "parse_yaml"]


class ExperimentLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that also reads YAML 1.2 floats such as ``1e6`` and ``1.0e6`` as numbers."""


ExperimentLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:\.[0-9]+|[0-9][0-9_]*(?:\.[0-9_]*)?)[eE][-+]?[0-9]+$"),
    list("-+.0123456789"),
)


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _check_duplicates(node: Node, path: str, where: str, seen_nodes: set[int]) -> None:
    """Raise ConfigError at the first mapping key that repeats an earlier key of the same mapping."""
    if id(node) in seen_nodes:  # an alias: already checked (and guards against recursive aliases)
        return
    seen_nodes.add(id(node))
    if isinstance(node, MappingNode):
        first: dict[tuple[str, str], int] = {}
        for key, value in node.value:
            name = key.value if isinstance(key, ScalarNode) else "<complex key>"
            line = key.start_mark.line + 1
            if isinstance(key, ScalarNode) and key.tag != "tag:yaml.org,2002:merge":
                ident = (key.tag, key.value)
                if ident in first:
                    raise ConfigError(f"{where}: {_join(path, name)}: duplicate key (line {line}; first given on line "
                                      f"{first[ident]}); each key may appear once")
                first[ident] = line
            _check_duplicates(value, _join(path, name), where, seen_nodes)
    elif isinstance(node, SequenceNode):
        for i, item in enumerate(node.value):
            _check_duplicates(item, _join(path, str(i)), where, seen_nodes)


def parse_yaml(text: str, *, where: str = "<yaml>") -> Any:
    """Parse YAML text with :class:`ExperimentLoader`; duplicate keys and syntax errors raise ConfigError."""
    loader = ExperimentLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_duplicates(node, "", where, set())
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{where}: not valid YAML: {exc}") from None
    finally:
        loader.dispose()


def read_yaml(path: str | Path) -> Any:
    """Read a YAML file as text (UTF-8) and parse it with :func:`parse_yaml`."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"experiment file not found: {p}" + (" (a directory)" if p.is_dir() else ""))
    raw = p.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not a text file (invalid UTF-8 at byte {exc.start}); an experiment file is YAML text") from None
    if "\x00" in text:
        raise ConfigError(f"{p}: not a text file (contains NUL bytes); an experiment file is YAML text")
    return parse_yaml(text, where=str(p))
