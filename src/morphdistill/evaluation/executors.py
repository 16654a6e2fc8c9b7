"""Where evaluation work runs: serial, a fault-tolerant process pool, or a Dask cluster.

Every executor maps a module-level function over picklable items and returns one `Outcome` per
item, in order. A failure is reported with its reason, never as a silent value.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import wait
from typing import Any, Protocol

log = logging.getLogger(__name__)

EXECUTORS = ("serial", "process", "dask")


@dataclass
class Outcome:
    """The result of one item: `value` when ok, else `error` says why."""

    ok: bool
    value: Any = None
    error: str | None = None


class Executor(Protocol):
    """Runs fn(item) for every item; `workers` is the parallelism it offers."""

    name: str
    workers: int

    def run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> list[Outcome]: ...

    def close(self) -> None: ...


def _call(fn: Callable[[Any], Any], item: Any) -> Outcome:
    try:
        return Outcome(True, fn(item))
    except Exception as exc:  # reported per item, with its reason
        return Outcome(False, error=f"{type(exc).__name__}: {exc}")


class SerialExecutor:
    """In this process, one item after another."""

    name = "serial"
    workers = 1

    def run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> list[Outcome]:
        return [_call(fn, item) for item in items]

    def close(self) -> None:
        pass

    def __enter__(self) -> SerialExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _worker_main(conn) -> None:
    # One compute thread per worker: the pool is the parallelism (numba's and torch's own thread
    # pools would oversubscribe the cores). Set before either library is imported here.
    for var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    # Workers ignore Ctrl-C; the parent decides when to stop them.
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg is None:
            return
        fn, item = msg
        conn.send(_call(fn, item))


class _Worker:
    def __init__(self, ctx) -> None:
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child,), daemon=True)
        self.proc.start()
        child.close()
        self.item: int | None = None
        self.started = 0.0

    def stop(self, kill: bool = False) -> None:
        if kill:
            self.proc.kill()
        else:
            try:
                self.conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        self.proc.join(timeout=5)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()
        self.conn.close()


class ProcessExecutor:
    """A pool of spawned worker processes that survives crashes and hangs.

    Each worker runs one item at a time, so the parent always knows which item a dead or hung
    worker held. Such a worker is replaced and the item retried `retries` times; after that the
    item is reported as failed with the reason (crash exit code or timeout).
    """

    name = "process"

    def __init__(self, workers: int = 2, timeout: float | None = None, retries: int = 1) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1; got {workers}")
        self.workers = workers
        self.timeout = timeout
        self.retries = retries
        self._ctx = mp.get_context("spawn")
        self._pool: list[_Worker] = [_Worker(self._ctx) for _ in range(workers)]

    def worker_pids(self) -> list[int]:
        """PIDs of the current worker processes."""
        return [w.proc.pid for w in self._pool if w.proc.pid is not None]

    def run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> list[Outcome]:
        results: list[Outcome | None] = [None] * len(items)
        attempts = [0] * len(items)
        queue = deque(range(len(items)))
        while queue or any(w.item is not None for w in self._pool):
            for w in self._pool:
                if w.item is None and queue:
                    i = queue.popleft()
                    try:
                        w.conn.send((fn, items[i]))
                    except (BrokenPipeError, OSError):
                        queue.appendleft(i)
                        self._replace(w)
                        continue
                    w.item, w.started = i, time.monotonic()
            busy = [w for w in self._pool if w.item is not None]
            wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout=0.2)
            for w in busy:
                i = w.item
                assert i is not None
                if w.conn.poll():
                    try:
                        results[i] = w.conn.recv()
                        w.item = None
                        continue
                    except (EOFError, OSError):
                        pass  # died while sending: handled as a crash below
                if not w.proc.is_alive() or w.conn.closed:
                    reason = f"worker crashed (exit code {w.proc.exitcode})"
                elif self.timeout is not None and time.monotonic() - w.started > self.timeout:
                    reason = f"timed out after {self.timeout:g} s"
                else:
                    continue
                attempts[i] += 1
                log.warning("item %d: %s (attempt %d); replacing worker", i, reason, attempts[i])
                self._replace(w, kill=True)
                if attempts[i] <= self.retries:
                    queue.append(i)
                else:
                    results[i] = Outcome(False, error=f"{reason}, {attempts[i]} attempts")
        return [r if r is not None else Outcome(False, error="lost") for r in results]

    def _replace(self, w: _Worker, kill: bool = False) -> None:
        w.stop(kill=kill)
        self._pool[self._pool.index(w)] = _Worker(self._ctx)

    def close(self) -> None:
        for w in self._pool:
            w.stop()
        self._pool = []

    def __enter__(self) -> ProcessExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class DaskExecutor:
    """Items as Dask tasks, on a LocalCluster or on a running scheduler (`address`).

    For SLURM start the cluster with dask-jobqueue and pass its scheduler address (README).
    Dask reschedules the tasks of a lost worker itself; `retries` adds retries of failed tasks.
    """

    name = "dask"

    def __init__(
        self,
        workers: int = 2,
        address: str | None = None,
        retries: int = 1,
        timeout: float | None = None,
    ) -> None:
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover
            raise RuntimeError("the dask executor needs `pip install dask distributed`") from exc
        self.retries = retries
        self.timeout = timeout
        self._cluster = None
        if address:
            self.client = Client(address, timeout="30s")
        else:
            self._cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                host="127.0.0.1",
                env={"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"},
            )
            self.client = Client(self._cluster)
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})) or workers)

    def run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> list[Outcome]:
        futures = self.client.map(
            _call, [fn] * len(items), list(items), pure=False, retries=self.retries
        )
        out = []
        for fut in futures:
            try:
                out.append(fut.result(timeout=self.timeout))
            except Exception as exc:  # lost workers beyond the retries, timeouts
                out.append(Outcome(False, error=f"{type(exc).__name__}: {exc}"))
        return out

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()

    def __enter__(self) -> DaskExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def make_executor(
    name: str = "serial",
    workers: int | None = None,
    address: str | None = None,
    timeout: float | None = None,
) -> SerialExecutor | ProcessExecutor | DaskExecutor:
    """Build an executor by name: serial, process (spawned pool), or dask."""
    n = workers or os.cpu_count() or 1
    if name == "serial":
        return SerialExecutor()
    if name == "process":
        return ProcessExecutor(n, timeout=timeout)
    if name == "dask":
        return DaskExecutor(n, address=address, timeout=timeout)
    raise ValueError(f"unknown executor {name!r}; known: {', '.join(EXECUTORS)}")
