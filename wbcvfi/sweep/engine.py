"""Running a sweep on Dask ``distributed``: an embedded LocalCluster by default, or any scheduler.

Every sample is resolved and validated first (nothing is submitted if one is bad). The samples not
yet recorded are then submitted through a bounded window (so a million-sample sweep does not flood
the scheduler), each as one task ``wbcvfi.sweep.worker.run_sample`` with ``retries=1`` (an exception
escaping the sample function is retried once). A sample whose worker dies is rescheduled by the
scheduler; the embedded cluster allows one such retry (``distributed.scheduler.allowed-failures``
= 1), after which the task ends with ``KilledWorker`` and the sample is recorded as failed. On an
existing cluster the scheduler's own ``allowed-failures`` applies. Rows are appended to the store
as each sample finishes.
"""

from __future__ import annotations

import importlib.util
import logging
import os
import sys
import time
import uuid
import warnings
from pathlib import Path
from typing import Any

import pandas as pd

from wbcvfi.errors import ConfigError, UnknownNameError, WbcvfiError
from wbcvfi.sweep.spec import Sample, SweepSpec, load_sweep
from wbcvfi.sweep.store import ResultStore
from wbcvfi.sweep.worker import error_rows, run_sample

__all__ = ["run", "payload", "local_cluster", "preflight", "connect", "CONNECT_TIMEOUT"]


def payload(spec: SweepSpec, sample: Sample) -> dict[str, Any]:
    """What a worker needs for one sample: plain data (the resolved case configurations), no files."""
    return {"index": sample.index, "seed": sample.seed, "draw": sample.draw, "values": sample.values,
            "parameters": list(spec.parameters), "configs": sample.configs}


def preflight(spec: SweepSpec, sample: Sample) -> None:
    """Build and step each case of ``sample`` once, here: names the schema cannot check (frames,
    obstacles, geometry) fail now with a ConfigError naming the sample and case, not on every worker.
    Anything else a sample raises is that sample's outcome and is left to the sweep to record."""
    import copy

    from wbcvfi.runner import run_case

    for case, cfg in sample.configs.items():
        one = copy.deepcopy(cfg)
        one["time"]["duration"] = one["time"]["dt"]  # one step
        try:
            with warnings.catch_warnings():  # Lemma 4.1 warnings etc. are the sample's, reported with it
                warnings.simplefilter("ignore")
                run_case(one, progress=None)
        except (ConfigError, UnknownNameError) as exc:
            raise ConfigError(f"{spec.file}: sample {sample.index} (case {case}): {exc}") from None
        except Exception:  # noqa: BLE001 - a run-time failure of this sample, recorded when it runs
            pass


def local_cluster(workers: int | None = None, *, dashboard_address: str | None = ":8787") -> Any:
    """An embedded LocalCluster: ``workers`` processes (default one per core), one thread each.

    Created with ``allowed-failures`` = 1: a task whose worker dies is retried once, then fails.
    """
    import dask
    from distributed import LocalCluster

    n = int(workers) if workers else (os.cpu_count() or 1)
    if n < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, silence_logs=logging.ERROR,
                            dashboard_address=dashboard_address if _has_bokeh() else None)


#: How long [s] ``--scheduler ADDRESS`` may take to answer before the sweep gives up (nothing written).
CONNECT_TIMEOUT = 5.0


def connect(address: str, timeout: float = CONNECT_TIMEOUT) -> Any:
    """A ``distributed.Client`` of the scheduler at ``address`` (e.g. ``tcp://host:8786``), or a
    :class:`~wbcvfi.errors.WbcvfiError` (CLI exit code 2) naming the address if nothing answers there within
    ``timeout`` seconds [s], or what answers is not a Dask scheduler.

    The address is probed first with one comm connection (in its own thread and event loop): a
    ``Client`` that fails to connect lingers ~10 s more in its own shutdown, this probe does not."""
    import asyncio
    from concurrent.futures import ThreadPoolExecutor

    from distributed import Client
    from distributed.comm import connect as comm_connect

    async def probe() -> None:
        comm = await comm_connect(address, timeout=timeout)
        await comm.close()

    def fail(exc: BaseException) -> WbcvfiError:
        why = str(exc).strip() or type(exc).__name__
        return WbcvfiError(f"--scheduler {address}: no Dask scheduler there ({why}; connect timeout {timeout:g} s); "
                           "give the address of a running scheduler (e.g. tcp://host:8786), or omit --scheduler "
                           "to run on an embedded LocalCluster")

    try:
        with ThreadPoolExecutor(1) as pool:
            pool.submit(asyncio.run, probe()).result(timeout=timeout + 5.0)
        return Client(address, timeout=f"{timeout}s")
    except Exception as exc:  # noqa: BLE001 - refused, timed out, unknown scheme, not a scheduler: all the same answer
        raise fail(exc) from None


def _has_bokeh() -> bool:
    return importlib.util.find_spec("bokeh") is not None


class _Progress:
    """``done/total, failed, running, ETA`` on one line: rewritten in place on a terminal, else every ~5 s."""

    def __init__(self, name: str, total: int, already: int, stream: Any) -> None:
        self.name, self.total, self.already, self.stream = name, total, already, stream
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self.last = 0.0
        self.done = self.failed = self.running = 0

    def show(self, *, final: bool = False) -> None:
        if self.stream is None:
            return
        now = time.perf_counter()
        if not final and now - self.last < (0.5 if self.tty else 5.0):
            return
        self.last = now
        el = now - self.t0
        left = self.total - self.already - self.done
        eta = f"ETA {_hms(el / self.done * left)}" if self.done and left else ("done" if not left else "ETA ?")
        n = self.already + self.done
        fill = int(round(20 * n / max(self.total, 1)))
        text = (f"[{self.name}] [{'#' * fill}{'.' * (20 - fill)}] {n}/{self.total} done ({self.failed} failed), "
                f"{self.running} running, {_hms(el)} elapsed, {eta}")
        self.stream.write(("\r" + text + "   ") if self.tty else text + "\n")
        if final and self.tty:
            self.stream.write("\n")
        self.stream.flush()


def _hms(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m{s % 60:02d}s" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def _say(stream: Any, text: str) -> None:
    if stream is not None:
        stream.write(text + "\n")
        stream.flush()


def run(spec: SweepSpec | str | Path, client: Any = None, *, out: str | Path | None = None, workers: int | None = None,
        scheduler: str | None = None, resume: bool = False, samples: int | None = None, report: bool = True,
        progress: Any = sys.stderr, dashboard_address: str | None = ":8787") -> pd.DataFrame:
    """Run a sweep and return its table (one row per sample and case, see :mod:`wbcvfi.sweep.worker`).

    ``spec``: a :class:`SweepSpec` or a sweep file. ``client``: a ``distributed.Client`` to use (else
    ``scheduler``'s address, else an embedded LocalCluster of ``workers`` processes). ``out``: the
    results directory (default ``runs/sweeps/<sweep>``), ``resume``: run only the samples not yet
    recorded there, ``samples``: override the sample count. ``report``: write report.md and figures.
    The embedded cluster starts worker processes: call this from a script under
    ``if __name__ == "__main__":`` (as for any multiprocessing program).
    """
    from distributed import Client

    if not isinstance(spec, SweepSpec):
        spec = load_sweep(spec)
    if samples is not None:
        spec = spec.with_samples(samples)
    out_dir = Path(out) if out is not None else Path("runs") / "sweeps" / spec.name
    if spec.accept and spec.accept.get("lemma_4_1"):
        _say(progress, f"sweep {spec.name}: drawing {spec.total} samples, each checked against Lemma 4.1 at t = 0 "
                       f"(case {spec.accept['lemma_4_1']}; rejected draws are redrawn)")
    resolved = [spec.resolve(i) for i in range(spec.total)]  # every sample validated before anything is written
    preflight(spec, resolved[0])
    remote = None
    if client is None and scheduler:  # reached (or refused) before anything is written
        client = remote = connect(scheduler)
    try:
        store = ResultStore(out_dir, spec, resume=resume)
    except BaseException:
        if remote is not None:
            remote.close()
        raise
    done = store.recorded()
    payloads = [payload(spec, s) for s in resolved if s.index not in done]
    todo = [p["index"] for p in payloads]
    _say(progress, f"sweep {spec.name}: {spec.total} samples x {len(spec.cases)} cases ({', '.join(spec.cases)}); "
                   f"{len(done)} already recorded, {len(todo)} to run; results in {out_dir}/")
    cluster = None
    own = remote
    try:
        if payloads:
            if client is None:
                cluster = local_cluster(workers, dashboard_address=dashboard_address)
                client = own = Client(cluster)
            _say(progress, _dashboard_text(client))
            _execute(client, payloads, store, _Progress(spec.name, spec.total, len(done), progress))
    finally:
        if own is not None:
            own.close()
        if cluster is not None:
            cluster.close()
    from wbcvfi.sweep.report import derive

    df = store.frame()
    df = derive(df[df["sample"] < spec.total].reset_index(drop=True), spec)  # a resumed run with fewer samples
    if len(df):
        store.export_parquet(df)
    if report and len(df):
        from wbcvfi.sweep.report import write_report

        path = write_report(spec, df, out_dir)
        _say(progress, f"report: {path}")
    return df


def _dashboard_text(client: Any) -> str:
    if not _has_bokeh():
        return "dashboard: unavailable (bokeh is not installed: pip install 'bokeh>=3.1')"
    try:
        return f"dashboard: {client.dashboard_link}"
    except Exception:  # noqa: BLE001 - a remote scheduler without a dashboard service
        return "dashboard: unavailable (the scheduler serves no dashboard)"


def _execute(client: Any, payloads: list[dict[str, Any]], store: ResultStore, bar: _Progress) -> None:
    """Submit through a window of 2 x threads + 2 tasks; record each sample as it finishes."""
    from distributed import as_completed

    threads = max(1, sum(client.nthreads().values()))
    window = 2 * threads + 2
    token = uuid.uuid4().hex[:8]
    pending = iter(payloads)
    inflight: dict[Any, tuple[Any, dict[str, Any]]] = {}
    ac = as_completed()

    def submit_next() -> None:
        p = next(pending, None)
        if p is not None:
            fut = client.submit(run_sample, p, key=f"wbcvfi-sample-{p['index']}-{token}", retries=1, pure=False)
            inflight[fut.key] = (fut, p)
            ac.add(fut)

    for _ in range(window):
        submit_next()
    last_poll = 0.0
    try:
        while inflight:
            batch = ac.next_batch(block=False)
            if not batch:
                if time.perf_counter() - last_poll > 1.0:
                    last_poll = time.perf_counter()
                    try:
                        mine = set(inflight)
                        bar.running = min(threads, sum(1 for keys in client.processing().values() for k in keys if k in mine))
                    except Exception:  # noqa: BLE001 - the count is cosmetic
                        pass
                bar.show()
                time.sleep(0.05)
                continue
            for fut in batch:
                p = inflight.pop(fut.key)[1]
                try:
                    rows = fut.result()
                except Exception as exc:  # noqa: BLE001 - KilledWorker after the retry, or an escaped error
                    rows = error_rows(p, "failed", f"{type(exc).__name__}: {exc}")
                store.append(rows)
                bar.done += 1
                bar.failed += any(r["status"] != "ok" for r in rows)
                fut.release()
                submit_next()
            bar.show()
    finally:
        if inflight:  # Ctrl-C / crash: nothing more runs; those samples stay unrecorded
            client.cancel([f for f, _ in inflight.values()], force=True)
    bar.running = 0
    bar.show(final=True)
