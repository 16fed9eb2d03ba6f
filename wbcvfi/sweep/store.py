"""The results of a sweep, kept as they finish: ``DIR/results.jsonl`` (one JSON row per sample and case).

Each finished sample's rows are appended in one write, flushed and fsync'ed, so a crash or Ctrl-C
loses at most the samples in flight. A sample counts as recorded when rows for all its cases are
there; on ``resume`` the file is first rewritten (atomically) without the rows of incomplete samples
or a torn last line, so that re-running them leaves no duplicates. ``DIR/sweep.json`` identifies the
sweep (its fingerprint, see :meth:`SweepSpec.fingerprint`): resuming a different sweep into the
same directory is refused. ``results.parquet`` is the same table, rewritten at the end of a run.
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from pathlib import Path
from typing import Any

import pandas as pd

from wbcvfi.errors import ConfigError
from wbcvfi.sweep.spec import SweepSpec

__all__ = ["ResultStore", "read_rows"]


def _json_default(x: Any) -> Any:
    if hasattr(x, "tolist"):
        return x.tolist()
    if hasattr(x, "item"):
        return x.item()
    return str(x)


def _clean(x: Any) -> Any:
    """NaN/inf -> None, so the file is strict JSON."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, list):
        return [_clean(v) for v in x]
    return x


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a results.jsonl file; a torn (unparsable) line is skipped."""
    rows = []
    if not path.is_file():
        return rows
    with path.open("r", encoding="utf-8") as fh:
        for line in fh:
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return rows


class ResultStore:
    """Append-only results of one sweep in ``out_dir`` (see the module docstring)."""

    def __init__(self, out_dir: str | Path, spec: SweepSpec, *, resume: bool = False) -> None:
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.path = self.dir / "results.jsonl"
        self.meta_path = self.dir / "sweep.json"
        self.cases = list(spec.cases)
        rows = read_rows(self.path)
        if rows:
            if not resume:
                raise ConfigError(f"{self.dir} already holds results of {len({r['sample'] for r in rows})} sample(s); "
                                  "use --resume to run only the missing samples, or another --out")
            meta = json.loads(self.meta_path.read_text()) if self.meta_path.is_file() else {}
            if meta.get("fingerprint") != spec.fingerprint():
                raise ConfigError(f"{self.dir} holds results of another sweep ({meta.get('sweep', '?')} from "
                                  f"{meta.get('file', '?')}, fingerprint {meta.get('fingerprint')}); this one is "
                                  f"{spec.name} ({spec.fingerprint()}): resume it with the same sweep file, or use another --out")
            self._compact(rows)
        elif self.path.exists():
            self.path.unlink()
        self.meta_path.write_text(json.dumps({"sweep": spec.name, "file": spec.file, "base": spec.base_file,
                                              "fingerprint": spec.fingerprint(), "cases": self.cases,
                                              "seed": spec.seed}, indent=2))

    def _complete(self, rows: list[dict[str, Any]]) -> set[int]:
        have: dict[int, set[str]] = {}
        for r in rows:
            have.setdefault(int(r["sample"]), set()).add(r["case"])
        return {i for i, cs in have.items() if set(self.cases) <= cs}

    def _compact(self, rows: list[dict[str, Any]]) -> None:
        """Rewrite the file with complete samples only, one row per (sample, case) (atomic replace)."""
        done = self._complete(rows)
        seen: set[tuple[int, str]] = set()
        tmp = self.path.with_suffix(".jsonl.tmp")
        with tmp.open("w", encoding="utf-8") as fh:
            for r in rows:
                key = (int(r["sample"]), r["case"])
                if key[0] in done and key not in seen:
                    seen.add(key)
                    fh.write(json.dumps(r, default=_json_default) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.path)

    def recorded(self) -> set[int]:
        """Indices of the samples with rows for all cases."""
        return self._complete(read_rows(self.path))

    def append(self, rows: list[dict[str, Any]]) -> None:
        """Append one sample's rows (one write, flushed and fsync'ed)."""
        text = "".join(json.dumps({k: _clean(v) for k, v in r.items()}, default=_json_default) + "\n" for r in rows)
        with self.path.open("a", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())

    def frame(self) -> pd.DataFrame:
        """All recorded rows as a DataFrame, sorted by sample and case order."""
        rows = read_rows(self.path)
        if not rows:
            return pd.DataFrame(columns=["sample", "seed", "case", "status", "error"])
        df = pd.DataFrame(rows).drop_duplicates(subset=["sample", "case"], keep="last")
        order = {c: i for i, c in enumerate(self.cases)}
        df = df.assign(_o=df["case"].map(order)).sort_values(["sample", "_o"]).drop(columns="_o")
        return df.reset_index(drop=True)

    def counts(self) -> Counter[str]:
        """Per status, the number of recorded samples whose worst case has it (failed > error > ok)."""
        worst: dict[int, str] = {}
        rank = {"ok": 0, "error": 1, "failed": 2}
        for r in read_rows(self.path):
            i = int(r["sample"])
            if rank.get(r["status"], 2) >= rank.get(worst.get(i, "ok"), 0):
                worst[i] = r["status"]
        return Counter(worst.values())

    def export_parquet(self, df: pd.DataFrame) -> Path:
        """``results.parquet`` (list-valued columns kept as lists)."""
        out = self.dir / "results.parquet"
        tmp = out.with_suffix(".parquet.tmp")
        df.to_parquet(tmp, index=False)
        os.replace(tmp, out)
        return out
