"""``wbcvfi schema`` (issue 12, "One schema"): the JSON Schema (draft 2020-12) generated from the runner's own
schema objects. Every shipped experiment validates against it with the independent ``jsonschema`` package,
known-bad files fail it (and the runner's validator), and every key carries its documentation, numbers
their unit."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any, Iterator

import jsonschema
import pytest

from wbcvfi.cli import main
from wbcvfi.errors import ConfigError
from wbcvfi.runner.config import EXPERIMENT_SCHEMA, experiment_json_schema
from wbcvfi.runner.schema import validate
from wbcvfi.runner.yaml_loader import read_yaml

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = sorted((ROOT / "experiments").glob("*.yaml"))
SCHEMA = experiment_json_schema()
VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)


def test_cli_prints_a_valid_draft_2020_12_schema(capsys, tmp_path):
    assert main(["schema"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == SCHEMA
    assert printed["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    jsonschema.Draft202012Validator.check_schema(printed)  # a valid schema by the metaschema
    assert main(["schema", "-o", str(tmp_path / "s.json")]) == 0
    assert json.loads((tmp_path / "s.json").read_text()) == SCHEMA


@pytest.mark.parametrize("path", EXPERIMENTS, ids=[p.stem for p in EXPERIMENTS])
def test_shipped_experiments_validate_against_the_json_schema(path):
    data = read_yaml(path)
    errors = sorted(VALIDATOR.iter_errors(data), key=lambda e: list(e.absolute_path))
    assert not errors, [f"{'.'.join(map(str, e.absolute_path))}: {e.message}" for e in errors[:5]]
    validate(data, EXPERIMENT_SCHEMA, file=str(path))  # the runner agrees


def _bad_variants() -> list[tuple[str, Any]]:
    base = read_yaml(ROOT / "experiments" / "sovfi_dynamic_obstacle.yaml")

    def edit(f: Any) -> dict:
        cfg = copy.deepcopy(base)
        f(cfg)
        return cfg

    return [
        ("misspelled top-level key", edit(lambda c: c.update(controler=c.pop("controller")))),
        ("unknown controller type", edit(lambda c: c["controller"].update(type="magic"))),
        ("unknown key of the torque controller", edit(lambda c: c["controller"].update(eta=1.0))),
        ("missing task target", edit(lambda c: c["task"].pop("target"))),
        ("negative dt", edit(lambda c: c["time"].update(dt=-0.01))),
        ("a string for d_safe", edit(lambda c: c["constraints"]["ee_ball"].update(d_safe="far"))),
        ("a 2-vector target", edit(lambda c: c["task"].update(target=[0.1, 0.2]))),
        ("side not in its choices", edit(lambda c: c["constraints"]["ee_ball"].update(side="above"))),
        ("unknown constraint type", edit(lambda c: c["constraints"]["ee_ball"].update(type="sphere"))),
        ("no cases", edit(lambda c: c.update(cases={}))),
        ("an inline plane without normal", edit(lambda c: c["constraints"].update(
            floor={"type": "point_plane", "robot": {"frame": "tool0"}, "plane": {"point": [0, 0, 0]}}))),
    ]


BAD = _bad_variants()


@pytest.mark.parametrize("data", [b[1] for b in BAD], ids=[b[0] for b in BAD])
def test_known_bad_files_fail_the_json_schema_and_the_runner(data):
    assert not VALIDATOR.is_valid(data)
    with pytest.raises(ConfigError):
        validate(data, EXPERIMENT_SCHEMA, file="bad.yaml")


def test_known_bad_file_from_disk_fails(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text((ROOT / "experiments" / "sovfi_dynamic_obstacle.yaml").read_text().replace("type: torque", "type: torq"))
    assert not VALIDATOR.is_valid(read_yaml(p))


def _properties(node: Any, path: str = "") -> Iterator[tuple[str, dict]]:
    """Every (key path, property schema) of the JSON Schema, through anyOf/allOf/then/items/maps."""
    if isinstance(node, dict):
        for name, sub in (node.get("properties") or {}).items():
            yield f"{path}.{name}" if path else name, sub
            yield from _properties(sub, f"{path}.{name}" if path else name)
        for key in ("anyOf", "allOf", "oneOf"):
            for sub in node.get(key, []):
                yield from _properties(sub, path)
        for key in ("then", "items"):
            if isinstance(node.get(key), dict):
                yield from _properties(node[key], path + ("[]" if key == "items" else ""))
        if isinstance(node.get("additionalProperties"), dict):
            yield from _properties(node["additionalProperties"], path + ".<name>")


def _is_number(prop: dict) -> bool:
    kinds = [prop] + prop.get("anyOf", [])
    return any(k.get("type") in ("number", "integer") or (k.get("type") == "array" and k.get("items", {}).get("type") == "number")
               for k in kinds)


def test_every_key_is_documented_and_every_number_has_a_unit():
    props = list(_properties(SCHEMA))
    assert len(props) > 150
    undocumented = sorted({p for p, s in props if not s.get("description") and "const" not in s})
    assert not undocumented, undocumented
    no_unit = sorted({p for p, s in props if _is_number(s) and not s.get("x-unit")})
    assert not no_unit, no_unit


def test_the_json_schema_carries_defaults_ranges_and_choices():
    torque = next(b["then"] for b in SCHEMA["properties"]["controller"]["allOf"]
                  if b["then"]["properties"]["type"] == {"const": "torque"})
    kp = torque["properties"]["kp"]
    assert kp["type"] == "number" and kp["exclusiveMinimum"] == 0.0 and kp["x-unit"] == "1/s^2"
    assert torque["required"] == ["kp", "kd"]
    assert torque["properties"]["dynamics"]["enum"] == ["pinocchio", "dqgp"]
    assert torque["properties"]["vfi_eta_d"]["default"] == 2.0
    influence = dict(_properties(SCHEMA))["constraints.<name>.influence"]
    assert "inactive" in influence["description"] and influence["x-unit"] == "m"
    kind = dict(_properties(SCHEMA))["obstacles.<name>.kind"]
    assert kind["enum"] == ["point", "plane"] and "plane" in kind["description"]
    assert "glob" in dict(_properties(SCHEMA))["constraints.<name>.self_pairs"]["description"]
    offset = dict(_properties(SCHEMA))["task.offset"]
    assert "frame's own axes" in offset["description"]
