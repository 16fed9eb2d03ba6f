"""Run folders that cannot mislead: checked before a run, written atomically after it.

- :func:`check_output_dir` refuses, before anything runs, an output folder that is a file, lies under
  a file, cannot be created (``/proc``, read-only), or is an existing folder that is not a run folder
  (it would be replaced).
- :class:`OutputStaging` is a temporary sibling ``.<name>.partial-XXXX`` that the outputs are written
  into; :meth:`OutputStaging.commit` renames it into place once every file is written, replacing an
  older run only then (the old folder is first moved aside, then removed), so old and new files never
  mix and an interrupted run leaves no folder that looks complete. ``metrics.json`` says
  ``"complete": true`` only in a committed run. (A run killed while writing leaves a hidden
  ``.<name>.partial-*``; the next committed run of that name removes it once an hour old.)
- :func:`split_violations` separates the violation a row already had at t = 0 (the initial state's,
  not the controller's) from the violation the run caused.
- :func:`check_run_dir` reads a run folder's ``metrics.json`` with a clear error when it is corrupt or
  incomplete (``wbcvfi view``).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from wbcvfi.errors import WbcvfiError

__all__ = ["OutputError", "check_output_dir", "OutputStaging", "split_violations", "check_run_dir", "RUN_MARKERS"]

#: Files whose presence marks a folder as a wbcvfi run folder (which a new run may replace).
RUN_MARKERS = ("metrics.json", "timeseries.npz")
#: Leftover ``.NAME.partial-*`` / ``.NAME.old-*`` siblings (a run killed while writing) older than this [s]
#: are removed when a run of the same NAME is committed; younger ones may belong to a run still writing.
STALE_AFTER_S = 3600.0


class OutputError(WbcvfiError):
    """The output folder cannot be used (a file, under a file, not creatable, not a run folder)."""


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_output_dir(out_dir: str | os.PathLike[str]) -> Path:
    """Check that ``out_dir`` can receive a run; returns its absolute path. Leaves nothing behind.

    Raises :class:`OutputError` when it is a file, lies under a file, is an existing folder that is
    neither empty nor a run folder (one with metrics.json or timeseries.npz), or when no folder can be
    created where it should go (tried for real: a temporary folder is made and removed at once).
    """
    target = Path(os.path.abspath(out_dir))
    if target.exists() and not target.is_dir():
        raise OutputError(f"output folder (--out) {out_dir}: is a file, not a folder")
    if target.is_dir():
        entries = list(target.iterdir())
        if entries and not any((target / m).is_file() for m in RUN_MARKERS):
            raise OutputError(f"output folder (--out) {out_dir}: exists and is not a wbcvfi run folder (no "
                              f"{' or '.join(RUN_MARKERS)}); it would be replaced: choose a new or empty folder")
    base = _nearest_existing(target.parent)
    if not base.is_dir():
        raise OutputError(f"output folder (--out) {out_dir}: lies under {base}, which is a file")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=f".{target.name}.check-", dir=base))
    except OSError as exc:
        raise OutputError(f"output folder (--out) {out_dir}: cannot create folders in {base}: "
                          f"{exc.strerror or exc}") from None
    return target


class OutputStaging:
    """A temporary sibling folder of ``target`` that becomes ``target`` on :meth:`commit`.

    Use as a context manager: leaving it without a commit (an error, Ctrl-C) removes the partial
    folder and any parent folder it created.
    """

    def __init__(self, target: str | os.PathLike[str]) -> None:
        self.target = check_output_dir(target)
        self._made: list[Path] = []
        p = self.target.parent
        while not p.exists():
            self._made.append(p)
            p = p.parent
        try:
            self.target.parent.mkdir(parents=True, exist_ok=True)
            self.path: Path | None = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.partial-",
                                                           dir=self.target.parent))
        except OSError as exc:
            self._remove_made()
            raise OutputError(f"output folder {target}: cannot be created: {exc.strerror or exc}") from None

    def __enter__(self) -> "OutputStaging":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.discard()

    def commit(self) -> Path:
        """Rename the staged folder into place (an older run is moved aside first, then removed)."""
        if self.path is None:
            raise OutputError("output folder: nothing staged (already committed or discarded)")
        old = None
        if self.target.exists() or self.target.is_symlink():
            old = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.old-", dir=self.target.parent))
            os.rmdir(old)
            os.rename(self.target, old)
        os.rename(self.path, self.target)
        self.path = None
        self._made = []
        if old is not None:
            if old.is_symlink():
                old.unlink()
            else:
                shutil.rmtree(old, ignore_errors=True)
        self._remove_stale()
        return self.target

    def _remove_stale(self) -> None:
        """Remove leftovers of killed runs into the same folder (older than :data:`STALE_AFTER_S`)."""
        now = time.time()
        for pattern in (f".{self.target.name}.partial-*", f".{self.target.name}.old-*"):
            for p in self.target.parent.glob(pattern):
                try:
                    if p.is_dir() and not p.is_symlink() and now - p.stat().st_mtime > STALE_AFTER_S:
                        shutil.rmtree(p, ignore_errors=True)
                except OSError:
                    pass

    def discard(self) -> None:
        """Remove the staged folder (no-op after :meth:`commit`)."""
        if self.path is not None:
            shutil.rmtree(self.path, ignore_errors=True)
            self.path = None
            self._remove_made()

    def _remove_made(self) -> None:
        for p in self._made:  # deepest first
            try:
                p.rmdir()
            except OSError:
                break
        self._made = []


def split_violations(signals: dict[str, np.ndarray], rows: list[str], key: str = "viol") -> dict[str, dict[str, float]]:
    """Per row: ``initial`` (the violation at t = 0, inherited from the initial state) and ``caused``
    (the worst violation beyond it). Units are the row's (m or rad), violations are >= 0.

    An inherited violation is discounted only until the row first clears (violation 0); after that,
    every violation counts as caused. ``key``: the signal prefix (``viol``; ``von`` counts only while
    enforced). Before the first clearing, only growth past the initial violation counts.
    """
    out: dict[str, dict[str, float]] = {"initial": {}, "caused": {}}
    for nm in rows:
        v = np.asarray(signals[f"viol:{nm}"], dtype=float)
        w = np.asarray(signals[f"{key}:{nm}"], dtype=float)
        if v.size == 0:
            out["initial"][nm] = out["caused"][nm] = 0.0
            continue
        clear = np.flatnonzero(v <= 0.0)
        first_clear = int(clear[0]) if clear.size else v.size
        inherited = np.where(np.arange(v.size) < first_clear, v[0], 0.0)
        out["initial"][nm] = float(v[0])
        out["caused"][nm] = float(max(0.0, float((w - inherited).max())))
    return out


def check_run_dir(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The parsed ``metrics.json`` of a run folder; a clear error when the folder, its metrics.json or its
    timeseries.npz is missing, corrupt, or from a run that did not complete (``"complete": false``)."""
    d = Path(run_dir)
    if not d.is_dir():
        raise OutputError(f"run folder {run_dir}: not found (or not a folder); it needs timeseries.npz and metrics.json")
    npz = d / "timeseries.npz"
    if not npz.is_file():
        raise OutputError(f"run folder {run_dir}: {npz} not found: a run folder needs timeseries.npz")
    try:
        with zipfile.ZipFile(npz) as z:
            bad = z.testzip()
    except (zipfile.BadZipFile, OSError) as exc:
        raise OutputError(f"run folder {run_dir}: timeseries.npz is corrupt ({exc}); rerun the experiment") from None
    if bad is not None:
        raise OutputError(f"run folder {run_dir}: timeseries.npz is corrupt (member {bad}); rerun the experiment")
    mpath = d / "metrics.json"
    if not mpath.is_file():
        return {}
    try:
        metrics = json.loads(mpath.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise OutputError(f"run folder {run_dir}: metrics.json is corrupt ({exc}); rerun the experiment") from None
    if not isinstance(metrics, dict):
        raise OutputError(f"run folder {run_dir}: metrics.json is not a JSON object; rerun the experiment")
    if metrics.get("complete") is False:
        raise OutputError(f"run folder {run_dir}: metrics.json says the run did not complete; rerun the experiment")
    return metrics
