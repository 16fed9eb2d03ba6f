"""The documentation site builds with warnings as errors, and the code on its pages runs."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _nav_pages(nav: list) -> list[str]:
    out = []
    for item in nav:
        value = next(iter(item.values())) if isinstance(item, dict) else item
        out += _nav_pages(value) if isinstance(value, list) else [value]
    return out


def test_every_page_is_in_the_nav() -> None:
    nav = _nav_pages(yaml.safe_load((ROOT / "mkdocs.yml").read_text())["nav"])
    pages = sorted(str(p.relative_to(DOCS)) for p in DOCS.rglob("*.md") if "_hooks" not in p.parts)
    assert sorted(nav) == pages


def test_site_builds_strict(tmp_path) -> None:
    pytest.importorskip("mkdocstrings_handlers.python")
    mkdocs = shutil.which("mkdocs", path=str(Path(sys.executable).parent)) or shutil.which("mkdocs")
    assert mkdocs, "mkdocs is in the test extra"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    proc = subprocess.run([mkdocs, "build", "--strict", "-f", str(ROOT / "mkdocs.yml"), "-d", str(tmp_path / "site")],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-4000:]
    site = tmp_path / "site"
    for page in ("install", "tutorial", "experiments-writing", "robots", "experiments", "dynamics", "PERFORMANCE",
                 "cli", "reference/vfi"):
        assert (site / page / "index.html").is_file(), page
    schema = (site / "schema" / "index.html").read_text(encoding="utf-8")
    assert "schema-table" not in schema  # the hook filled it in
    from wbcvfi.runner.config import experiment_json_schema

    for key in experiment_json_schema()["properties"]:  # every top-level key, from the runner's own schema
        assert f"<code>{key}</code>" in schema, key
    assert "<code>obstacles.NAME.motion.omega</code> (type: sinusoidal_linear)" in schema
    api = (site / "reference" / "kinematics" / "index.html").read_text(encoding="utf-8")
    assert "translation_jacobian" in api and "dqrobotics" in api  # generated from the docstrings


@pytest.mark.parametrize("page", ["tutorial.md", "robots.md"])
def test_code_on_the_page_runs(page) -> None:
    """The page's ```python blocks, concatenated, run in a fresh interpreter from the checkout root."""
    blocks = re.findall(r"```python\n(.*?)```", (DOCS / page).read_text(encoding="utf-8"), re.S)
    assert blocks
    proc = subprocess.run([sys.executable, "-c", "\n".join(blocks)], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)  # ~7 s with numba's cache warm; a cold cache compiles the engine's kernels
    assert proc.returncode == 0, proc.stderr[-3000:]


def test_files_the_pages_name_exist() -> None:
    text = "".join(p.read_text(encoding="utf-8") for p in DOCS.rglob("*.md"))
    for rel in set(re.findall(r"`((?:examples|experiments|models)/[\w./-]+\.(?:py|yaml|urdf))`", text)):
        assert (ROOT / rel).is_file(), rel
