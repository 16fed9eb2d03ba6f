"""A wheel installed outside the checkout works: ``wbcvfi compile`` (on a cold cache), ``wbcvfi check``, a
benchmark and a short main job run from a temporary directory, with numba's cache outside the installed package.

Method. The wheel is built from a copy of the sources (pyproject.toml, README.md, wbcvfi/) with
``pip wheel --no-deps --no-build-isolation`` (nothing fetched, nothing written into the checkout). It is
installed with ``--no-deps`` into a fresh venv created *without* system site-packages. The run-time
dependencies (Pinocchio, coal, ProxSuite, numba, ...) are not downloaded again: a ``.pth`` file in the
fresh venv runs a small module that appends this environment's site-packages to ``sys.path`` and
processes its ``.pth`` files (Pinocchio's cmeel prefix needs them) *except* the editable-install hook of
wbcvfi, so the only wbcvfi the fresh venv can import is the wheel's (checked: ``wbcvfi.__file__``).
The commands run with a temporary working directory, so nothing in the checkout is reachable.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
import yaml

from wbcvfi import kernel_fingerprint

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow

DEPS_MODULE = '''"""Test helper: this venv borrows the run-time dependencies of {site!r} (not its editable wbcvfi)."""
import os, site, sys
_DIR = {site!r}
if _DIR not in sys.path:
    sys.path.append(_DIR)
    _known = set(sys.path)
    for _name in sorted(os.listdir(_DIR)):
        if _name.endswith(".pth") and not (_name.startswith("__editable__") and "wbcvfi" in _name):
            site.addpackage(_DIR, _name, _known)
'''


def _run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{cmd}: {proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    return proc


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict:
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    shutil.copytree(ROOT / "wbcvfi", src / "wbcvfi", ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR", "WBCVFI_NUMBA_CACHE_DIR")}
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp / "dist"),
          str(src)], tmp, env, timeout=180)
    wheel = next((tmp / "dist").glob("wbcvfi-*.whl"))
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp, env, timeout=60)
    python = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps", "--no-index", str(wheel)],
         tmp, env, timeout=120)
    purelib = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                  capture_output=True, text=True, timeout=30, check=True).stdout.strip())
    ours = sysconfig.get_paths()["purelib"]
    (purelib / "_wbcvfi_test_deps.py").write_text(DEPS_MODULE.format(site=ours))
    (purelib / "_wbcvfi_test_deps.pth").write_text("import _wbcvfi_test_deps\n")
    work = tmp / "work"
    work.mkdir()
    env["XDG_CACHE_HOME"] = str(tmp / "cache")
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    return {"venv": venv, "python": python, "purelib": purelib, "work": work, "env": env, "cache": tmp / "cache"}


def test_the_wheel_is_what_gets_imported(installed) -> None:
    out = _run([str(installed["python"]), "-c", "import wbcvfi, pinocchio, numba.core.config as c; "
                "print(wbcvfi.__file__); print(c.CACHE_DIR); print(wbcvfi.kernel_fingerprint())"], installed["work"],
               installed["env"], 60).stdout.split()
    assert Path(out[0]).resolve().is_relative_to(installed["purelib"].resolve())
    assert not Path(out[0]).resolve().is_relative_to(ROOT)
    # (the folder of this version of the kernels' sources: the wheel's modules are the checkout's)
    assert out[1] == str(installed["cache"] / "wbcvfi" / "numba" / f"src-{out[2]}")
    assert out[2] == kernel_fingerprint()


def test_check_bench_and_a_short_run_from_the_wheel(installed) -> None:
    work, env = installed["work"], installed["env"]
    wbcvfi = str(installed["venv"] / "bin" / "wbcvfi")
    spec = yaml.safe_load((ROOT / "experiments" / "sovfi_dynamic_obstacle.yaml").read_text())
    spec["time"]["duration"] = 0.1  # 50 steps
    (work / "exp.yaml").write_text(yaml.safe_dump(spec))
    nofiles = subprocess.run([wbcvfi, "compile"], cwd=work, env=env, capture_output=True, text=True, timeout=120)
    assert nofiles.returncode == 2 and "give the experiment files" in nofiles.stderr, nofiles.stderr
    assert not (installed["cache"] / "wbcvfi" / "numba").exists()  # cold: nothing compiled yet
    out = _run([wbcvfi, "compile", "exp.yaml"], work, env, 900).stdout  # (~1–2 min of numba on a cold cache)
    assert "exp.yaml: 3 case(s)" in out
    assert list((installed["cache"] / "wbcvfi" / "numba").rglob("*.nbi"))
    out = _run([wbcvfi, "check", "exp.yaml", "--no-config"], work, env, 120).stdout
    assert "valid, 3 case(s)" in out and "ee_ball" in out
    _run([wbcvfi, "bench", "qp", "--steps", "40", "--out", "bench/qp.json"], work, env, 120)
    assert json.loads((work / "bench" / "qp.json").read_text())["steps"] == 40
    _run([wbcvfi, "run", "exp.yaml", "--case", "sovfi", "--no-replay", "--no-figures"], work, env, 300)
    metrics = json.loads((work / "runs" / "sovfi_dynamic_obstacle" / "metrics.json").read_text())
    assert metrics["cases"]["sovfi"]["steps"] == 50
    package = installed["purelib"] / "wbcvfi"
    assert not list(package.rglob("*.nbi")) and not list(package.rglob("*.nbc"))  # numba's cache stays outside
    assert list((installed["cache"] / "wbcvfi" / "numba").rglob("*.nbi"))
