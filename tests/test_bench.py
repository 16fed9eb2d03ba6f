"""The benchmarks ship in the package (``wbcvfi bench`` from any working directory) and numba's
cache goes to the user's cache folder, not into the source tree."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from wbcvfi import numba_cache_dir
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
    assert out.strip() == str(tmp_path / "wbcvfi" / "numba")
    cached = list((tmp_path / "wbcvfi" / "numba").rglob("compiled.kkt_residual-*.nbi"))
    assert cached, sorted(p.name for p in (tmp_path / "wbcvfi" / "numba").rglob("*"))
    assert set((PACKAGE / "control" / "__pycache__").glob("*.nb*")) == before


def test_numba_imported_first_still_gets_the_cache_dir(tmp_path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "WBCVFI_NUMBA_CACHE_DIR")}
    env["WBCVFI_NUMBA_CACHE_DIR"] = str(tmp_path / "c")
    out = subprocess.run([sys.executable, "-c", "import numba, wbcvfi, numba.core.config as c; print(c.CACHE_DIR)"],
                         env=env, cwd=tmp_path, capture_output=True, text=True, timeout=60, check=True).stdout
    assert out.strip() == str(tmp_path / "c")
