"""The sweep engine's Dask backend: everything that knows about `dask.distributed` is here.

`DaskBackend("local", workers=N)` starts a `LocalCluster` of N worker processes with one
thread each (the tick is single-threaded numpy / CasADi) bound to 127.0.0.1;
`DaskBackend("tcp://HOST:8786")` submits to a running scheduler (`dask scheduler` /
`dask worker`, or `dask-jobqueue`). Runs are submitted all at once, with `retries`; a worker
that dies mid-run has its run rescheduled on another worker by the scheduler (up to its
`distributed.scheduler.allowed-failures`, then the run's row says `KilledWorker`).
"""

from __future__ import annotations

import importlib.util
import logging
import os
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import replace
from types import TracebackType
from typing import Any

from sar_viz.sweep import Outcome, Task, guarded, one_line

WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""One BLAS thread per worker: the tick's matrices are small, and a threaded BLAS on busy
cores is ~10x slower (README, Speed); also keeps a run's arithmetic the same everywhere."""
RETRIES = 2
"""Dask `retries=` per run: reruns a task whose attempt raised outside the run itself (the
run's own exceptions are caught by `sweep.guarded` and become its row's error)."""
CONNECT_TIMEOUT_S = 15.0


def on_worker(fn: Callable[[Task], Any], task: Task) -> Outcome:
    """What a Dask worker runs: the guarded run, stamped with the worker's address."""
    outcome = guarded(fn, task)
    try:
        from distributed import get_worker

        return replace(outcome, worker=str(get_worker().address))
    except ValueError:  # not on a worker (called directly)
        return outcome


class DaskBackend:
    """A `sweep.Backend` on a Dask cluster; a context manager that starts / connects and
    closes what it started."""

    def __init__(self, scheduler: str = "local", workers: int | None = None) -> None:
        """`scheduler`: "local" (a LocalCluster of `workers` processes, default: the cores)
        or a scheduler address such as tcp://HOST:8786."""
        self.scheduler = scheduler
        self.n_workers = workers or os.cpu_count() or 1
        self._cluster: Any = None
        self._client: Any = None

    def __enter__(self) -> DaskBackend:
        from distributed import Client, LocalCluster

        if self.scheduler == "local":
            self._cluster = LocalCluster(
                n_workers=self.n_workers, threads_per_worker=1, processes=True,
                host="127.0.0.1", dashboard_address="127.0.0.1:0", env=WORKER_ENV,
                silence_logs=logging.ERROR,
            )  # type: ignore[no-untyped-call]
            self._client = Client(self._cluster)  # type: ignore[no-untyped-call]
        else:
            try:
                self._client = Client(  # type: ignore[no-untyped-call]
                    self.scheduler, timeout=CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError) as exc:
                raise OSError(f"cannot reach the Dask scheduler at {self.scheduler}: "
                              f"{one_line(exc)}") from None
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    @property
    def client(self) -> Any:
        if self._client is None:
            raise RuntimeError("DaskBackend used outside its `with` block")
        return self._client

    def workers(self) -> int:
        return len(self.client.scheduler_info().get("workers", {}))

    def dashboard(self) -> str:
        """The dashboard's address, or why there is none."""
        try:
            link = str(self.client.dashboard_link)
        except (KeyError, AttributeError):
            return "dashboard unavailable"
        if importlib.util.find_spec("bokeh") is None:
            base = link.rsplit("/", 1)[0]
            return (f"dashboard unavailable (bokeh is not installed; worker pages at "
                    f"{base}/info/main/workers.html)")
        return f"dashboard {link}"

    def describe(self) -> str:
        where = (f"Dask LocalCluster, {self.n_workers} workers x 1 thread"
                 if self.scheduler == "local" else f"Dask scheduler {self.scheduler}")
        n = self.workers()
        if self.scheduler != "local":
            where += f", {n} workers now" + (" (waiting for `dask worker`s)" if n == 0 else "")
        return f"{where}; {self.dashboard()}"

    def run(self, fn: Callable[[Task], Any], tasks: Sequence[Task],
            stop: threading.Event) -> Iterator[Outcome]:
        from distributed import as_completed

        if not tasks:
            return
        token = uuid.uuid4().hex[:8]
        keys = [f"sar-viz-run-{token}-{i}" for i in range(len(tasks))]
        task_of = dict(zip(keys, tasks, strict=True))
        futures = self.client.map(on_worker, [fn] * len(tasks), list(tasks), key=keys,
                                  retries=RETRIES, pure=False)
        pending = set(futures)
        done = as_completed(futures)  # type: ignore[no-untyped-call]
        try:
            while pending:
                if stop.is_set():
                    return
                batch = done.next_batch(block=False)  # type: ignore[no-untyped-call]
                if not batch:
                    time.sleep(0.05)  # polls so that a stop signal is seen within 50 ms
                    continue
                for future in batch:
                    pending.discard(future)
                    task = task_of[future.key]
                    if future.status == "finished":
                        outcome = future.result()
                    else:  # KilledWorker after repeated worker deaths, a lost scheduler, ...
                        try:
                            exc = future.exception()
                        except BaseException as lost:  # noqa: BLE001 - cancelled: no result
                            exc = lost
                        outcome = Outcome(key=task.key, result=None,
                                          error=one_line(exc) if exc else future.status,
                                          worker="", run_s=float("nan"))
                    future.release()
                    yield outcome
        finally:
            if pending:
                self.client.cancel(list(pending))
