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
import queue
import signal
import threading
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import replace
from types import TracebackType
from typing import Any

from sar_viz.sweeps.engine import Outcome, Task, guarded, one_line

WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""One BLAS thread per worker: the tick's matrices are small, and a threaded BLAS on busy
cores is ~10x slower (docs/speed.md); also keeps a run's arithmetic the same everywhere."""
RETRIES = 2
"""Dask `retries=` per run: reruns a task whose attempt raised outside the run itself (the
run's own exceptions are caught by `engine.guarded` and become its row's error)."""
CONNECT_TIMEOUT_S = 15.0
STOP_POLL_S = 0.25
"""How soon a stop signal is noticed while waiting for runs [s]."""
LOCAL_CONFIG = {
    # one run per worker thread at a time, none queued behind it: runs take seconds, and a
    # run queued on a busy worker while another worker idles costs more than the round trip
    "distributed.scheduler.worker-saturation": 1.0,
    # fewer housekeeping wake-ups: with Dask's defaults (20 ms event-loop tick, 500 ms system
    # monitor, 10 ms profiler, 100 ms memory monitor) an idle worker process and the client
    # process (scheduler and nannies) each used ~3 % of a core on the loaded 2-core machine;
    # with these ~1 - 1.5 %
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.profile.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
    # Dask's nanny sets MALLOC_TRIM_THRESHOLD_=65536 in its workers: glibc then hands freed
    # memory back to the OS at once and the tick's many small numpy arrays fault it in again;
    # a paper_default run took 19 % more CPU than in a plain process (median of 5 paired runs;
    # 4 % without it: the worker thread)
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
}
"""Dask configuration of the LocalCluster (a remote cluster keeps its own; docs/sweeps.md)."""


@contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Worker processes started meanwhile ignore SIGINT: a Ctrl-C reaches the whole process
    group, and the client, not each worker, decides how the sweep stops (else every worker
    prints a KeyboardInterrupt traceback as it dies). An ignored signal stays ignored across
    exec, and Python then installs no KeyboardInterrupt handler."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def on_worker(fn: Callable[[Task], Any], task: Task) -> Outcome:
    """What a Dask worker runs: the guarded run, stamped with the worker's address."""
    outcome = guarded(fn, task)
    try:
        from distributed import get_worker

        return replace(outcome, worker=str(get_worker().address))
    except ValueError:  # not on a worker (called directly)
        return outcome


class DaskBackend:
    """An `engine.Backend` on a Dask cluster; a context manager that starts / connects and
    closes what it started."""

    def __init__(self, scheduler: str = "local", workers: int | None = None) -> None:
        """`scheduler`: "local" (a LocalCluster of `workers` processes, default: the cores)
        or a scheduler address such as tcp://HOST:8786."""
        self.scheduler = scheduler
        self.n_workers = workers or os.cpu_count() or 1
        self._cluster: Any = None
        self._client: Any = None
        self._config: Any = None

    def __enter__(self) -> DaskBackend:
        import dask
        from distributed import Client, LocalCluster

        if self.scheduler == "local":
            self._config = dask.config.set(LOCAL_CONFIG)
            self._config.__enter__()
            with _sigint_ignored():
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
        if self._config is not None:
            self._config.__exit__(None, None, None)
            self._config = None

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
        finished: queue.Queue[Any] = queue.Queue()

        def feed() -> None:  # blocks on the cluster so that the caller's thread need not
            for future in as_completed(futures):  # type: ignore[no-untyped-call]
                finished.put(future)

        threading.Thread(target=feed, name="sar-viz-sweep-results", daemon=True).start()
        try:
            while pending:
                if stop.is_set():
                    return
                try:  # a timeout, so that a stop signal is seen within STOP_POLL_S
                    future = finished.get(timeout=STOP_POLL_S)
                except queue.Empty:
                    continue
                pending.discard(future)
                yield self._outcome(future, task_of[future.key])
        finally:
            if pending:
                self.client.cancel(list(pending))

    @staticmethod
    def _outcome(future: Any, task: Task) -> Outcome:
        if future.status == "finished":
            outcome: Outcome = future.result()
        else:  # KilledWorker after repeated worker deaths, a lost scheduler, ...
            try:
                exc = future.exception()
            except BaseException as lost:  # noqa: BLE001 - cancelled: there is no result
                exc = lost
            outcome = Outcome(key=task.key, result=None,
                              error=one_line(exc) if exc else str(future.status), worker="",
                              run_s=float("nan"))
        future.release()
        return outcome
