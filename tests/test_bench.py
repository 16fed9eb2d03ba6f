"""The benchmarks ship in the package (``wbcvfi bench`` from any working directory) and numba's
cache goes to the user's cache folder, not into the source tree."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from wbcvfi import kernel_fingerprint, numba_cache_dir
from wbcvfi.benchmarks import BENCHMARKS, load_benchmark
from wbcvfi.cli import main
from wbcvfi.errors import UnknownNameError

PACKAGE = Path(__file__).resolve().parents[1] / "wbcvfi"


@pytest.mark.parametrize("name", sorted(BENCHMARKS))
def test_every_benchmark_is_a_package_module_with_run_and_main(name: str) -> None:
    mod = load_benchmark(name)
    assert Path(mod.__file__).resolve().parent == PACKAGE / "benchmarks"
    assert callable(mod.run) and callable(mod.main)


def test_unknown_benchmark_names_the_choices() -> None:
    with pytest.raises(UnknownNameError, match="valid choices: control, dynamics, geometry, qp"):
        load_benchmark("nope")
    with pytest.raises(UnknownNameError, match="did you mean 'qp'\\? valid choices: qp, control, dynamics, geometry"):
        load_benchmark("qpp")


def test_bench_cli_runs_from_another_directory_and_passes_options(tmp_path, monkeypatch, capsys) -> None:
    """`wbcvfi bench qp --steps 40` in an empty cwd: JSON in runs/bench/qp.json of that cwd."""
    monkeypatch.chdir(tmp_path)
    assert main(["bench", "qp", "--steps", "40"]) == 0
    data = json.loads((tmp_path / "runs" / "bench" / "qp.json").read_text())
    assert data["steps"] == 40 and data["9x15"]["proxqp"]["median"] > 0
    assert main(["bench", "qp", "--out", "x/q.json", "--steps", "30"]) == 0
    assert json.loads((tmp_path / "x" / "q.json").read_text())["steps"] == 30
    capsys.readouterr()
    assert main(["bench", "qp", "--stepz", "3"]) == 2  # the benchmark's own usage error
    assert "unrecognized arguments: --stepz" in capsys.readouterr().err
    assert main(["bench"]) == 2
    assert "give a benchmark name, one of: qp, dynamics" in capsys.readouterr().err


def test_numba_cache_dir_precedence(tmp_path) -> None:
    home = Path.home()
    assert numba_cache_dir({}) in (home / ".cache" / "wbcvfi" / "numba", home / "Library/Caches/wbcvfi/numba")
    assert numba_cache_dir({"XDG_CACHE_HOME": str(tmp_path)}) == tmp_path / "wbcvfi" / "numba"
    assert numba_cache_dir({"XDG_CACHE_HOME": "/a", "NUMBA_CACHE_DIR": "/b"}) == Path("/b")
    assert numba_cache_dir({"NUMBA_CACHE_DIR": "/b", "WBCVFI_NUMBA_CACHE_DIR": "/c"}) == Path("/c")


def test_numba_writes_its_cache_to_the_user_cache_dir(tmp_path) -> None:
    """A fresh process with XDG_CACHE_HOME=tmp compiles a cached kernel: the index file lands under
    tmp/wbcvfi/numba and no new file appears in the package's __pycache__."""
    code = (
        "import numpy as np, wbcvfi, numba.core.config as c\n"
        "from wbcvfi.control.compiled import kkt_residual\n"
        "print(c.CACHE_DIR)\n"
        "kkt_residual(np.eye(2), np.zeros(2), np.zeros((2, 1)), np.zeros(1), np.zeros(2), np.zeros(1))\n"
    )
    before = set((PACKAGE / "control" / "__pycache__").glob("*.nb*"))
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "WBCVFI_NUMBA_CACHE_DIR")}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True,
                         timeout=120, check=True).stdout
    assert out.strip() == str(tmp_path / "wbcvfi" / "numba" / f"src-{kernel_fingerprint()}")
    cached = list((tmp_path / "wbcvfi" / "numba").rglob("compiled.kkt_residual-*.nbi"))
    assert cached, sorted(p.name for p in (tmp_path / "wbcvfi" / "numba").rglob("*"))
    assert set((PACKAGE / "control" / "__pycache__").glob("*.nb*")) == before


def test_numba_imported_first_still_gets_the_cache_dir(tmp_path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "WBCVFI_NUMBA_CACHE_DIR")}
    env["WBCVFI_NUMBA_CACHE_DIR"] = str(tmp_path / "c")
    code = ("import numba, wbcvfi, numba.core.config as c, os, subprocess, sys; print(c.CACHE_DIR); "
            "print(subprocess.run([sys.executable, '-c', 'import wbcvfi, os; print(os.environ[\"NUMBA_CACHE_DIR\"])'], "
            "capture_output=True, text=True, env={**os.environ, 'WBCVFI_NUMBA_CACHE_DIR': ''}).stdout)")
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True,
                         timeout=60, check=True).stdout.split()
    leaf = tmp_path / "c" / f"src-{kernel_fingerprint()}"
    assert out == [str(leaf), str(leaf)]  # (a subprocess inherits the folder, not one more level of it)


def test_each_version_of_the_kernels_sources_gets_its_own_cache_folder(tmp_path) -> None:
    """numba checks a cached kernel against its own file's time stamp only, so a caller of an edited kernel in another
    module would load stale machine code: the fingerprint of the cache folder changes with the content of any module
    that uses numba (an edit, a renamed file), not with other modules nor with time stamps."""
    import shutil

    copy = tmp_path / "pkg"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    base = kernel_fingerprint(copy)
    assert base == kernel_fingerprint(PACKAGE) and len(base) == 16
    os.utime(copy / "vfi" / "geometry_compiled_select.py", (1, 1))  # (a time stamp alone)
    (copy / "errors.py").write_text((copy / "errors.py").read_text() + "\n# a comment\n")  # (no numba there)
    assert "numba" not in (copy / "errors.py").read_text()
    assert kernel_fingerprint(copy) == base
    sel = copy / "vfi" / "geometry_compiled_select.py"
    sel.write_text(sel.read_text() + "\n# an edit of a module with kernels\n")
    edited = kernel_fingerprint(copy)
    assert edited != base
    sel.rename(copy / "vfi" / "geometry_compiled_select2.py")
    assert kernel_fingerprint(copy) not in (base, edited)
