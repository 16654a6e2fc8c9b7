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
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing.connection import wait
from typing import Any, Protocol

from morphdistill.errors import MorphdistillError
from morphdistill.names import EXECUTORS

log = logging.getLogger(__name__)

DEFAULT_CONNECT_TIMEOUT = 10.0  # seconds to reach a Dask scheduler (`--connect-timeout`)


class ExecutorError(MorphdistillError, RuntimeError):
    """The executor itself failed (an unreachable or lost Dask scheduler); one line, says why."""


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


def _worker_main(conn, announce: bool = False) -> None:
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
        if announce:  # the item's clock starts now: spawning and imports are not its time
            conn.send(_STARTED)
        conn.send(_call(fn, item))


# what a worker says when it has the item in hand (imports done), before it works on it
_STARTED = "started"
# how long a worker may take to spawn, import and take an item before it counts as hung; a
# busy machine (or a loaded cluster node) can take many seconds, none of them the item's
STARTUP_S = 120.0


class _Worker:
    """A spawned worker process; with `announce` it says `_STARTED` when it has an item in hand,
    before the item's result (the process pool times items from there; the playground's pool
    warms its workers up instead)."""

    def __init__(self, ctx, announce: bool = False) -> None:
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child, announce), daemon=True)
        self.proc.start()
        child.close()
        self.item: int | None = None
        self.started = 0.0  # when the item was sent, then when the worker began it
        self.running = False  # the worker has said it began the item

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
        self._pool: list[_Worker] = [_Worker(self._ctx, announce=True) for _ in range(workers)]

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
                    w.item, w.started, w.running = i, time.monotonic(), False
            busy = [w for w in self._pool if w.item is not None]
            wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout=0.2)
            for w in busy:
                i = w.item
                assert i is not None
                if w.conn.poll():
                    try:
                        msg = w.conn.recv()
                    except (EOFError, OSError):
                        pass  # died while sending: handled as a crash below
                    else:
                        if isinstance(msg, str) and msg == _STARTED:
                            w.started, w.running = time.monotonic(), True
                        else:
                            results[i] = msg
                            w.item = None
                        continue
                waited = time.monotonic() - w.started
                if not w.proc.is_alive() or w.conn.closed:
                    reason = f"worker crashed (exit code {w.proc.exitcode})"
                elif w.running and self.timeout is not None and waited > self.timeout:
                    reason = f"timed out after {self.timeout:g} s"
                elif not w.running and self.timeout is not None and waited > STARTUP_S:
                    reason = f"the worker did not start the item within {STARTUP_S:g} s"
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
        self._pool[self._pool.index(w)] = _Worker(self._ctx, announce=True)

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
        connect_timeout: float = 30.0,  # as before; the CLI's default (make_executor) is 10 s
    ) -> None:
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover
            raise ExecutorError("the dask executor needs `pip install dask distributed`") from exc
        self.retries = retries
        self.timeout = timeout
        self.connect_timeout = float(connect_timeout)
        self.address = address
        self._cluster = None
        if address:
            self.client = _connect(Client, address, self.connect_timeout)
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
        n_up = len(self.client.scheduler_info().get("workers", {}))
        self._had_workers = n_up > 0
        self.workers = max(1, n_up or workers)

    def run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> list[Outcome]:
        self._check_connected()
        try:
            futures = self.client.map(
                _call, [fn] * len(items), list(items), pure=False, retries=self.retries
            )
        except Exception as exc:
            raise self._lost(exc) from None
        out = [self._result(fut) for fut in futures]
        self._check_connected()  # failures seen while the client was noticing the loss
        return out

    # A scheduler that goes away mid-run must end the run with one line (the run keeps its last
    # checkpoint), not hang or turn every item into a failed evaluation: wait in short slices and
    # look at the client between them.
    _POLL = 1.0

    def _result(self, fut: Any) -> Outcome:
        t0 = time.monotonic()
        no_workers_since: float | None = None
        while True:
            wait_s = self._POLL
            if self.timeout is not None:
                wait_s = max(0.0, min(wait_s, self.timeout - (time.monotonic() - t0)))
            try:
                return fut.result(timeout=wait_s)
            except Exception as exc:  # lost workers beyond the retries, timeouts, a lost client
                if not self._connected():
                    raise self._lost(exc) from None
                if not _is_timeout(exc):
                    return Outcome(False, error=f"{type(exc).__name__}: {exc}")
                if self.timeout is not None and time.monotonic() - t0 >= self.timeout:
                    return Outcome(False, error=f"timed out after {self.timeout:g} s")
                # a scheduler whose workers are all gone (ended cluster jobs) would wait forever;
                # one whose workers have not come up yet (a queued SLURM job) is waited for
                now = time.monotonic()
                n = self._n_workers()
                self._had_workers = self._had_workers or n > 0
                if n == 0 and self._had_workers:
                    no_workers_since = no_workers_since or now
                    if now - no_workers_since >= self.connect_timeout:
                        raise ExecutorError(
                            f"the Dask scheduler at {self.address or 'the local cluster'} has had "
                            f"no workers for {self.connect_timeout:g} s (--connect-timeout)"
                        ) from None
                else:
                    no_workers_since = None

    def _n_workers(self) -> int:
        try:
            return len(self.client.scheduler_info().get("workers", {}))
        except Exception:  # the client noticing a lost scheduler: judged by _connected
            return -1

    def _connected(self) -> bool:
        return getattr(self.client, "status", "running") == "running"

    def _check_connected(self) -> None:
        if not self._connected():
            raise self._lost(None)

    def _lost(self, exc: BaseException | None) -> ExecutorError:
        where = self.address or "the local cluster"
        why = f": {_first_line(exc)}" if exc is not None else ""
        return ExecutorError(
            f"lost the Dask scheduler at {where} (client {self.client.status}){why}"
        )

    def close(self) -> None:
        try:
            self.client.close(timeout=self.connect_timeout)
        except Exception as exc:  # a scheduler already gone: nothing left to close
            log.debug("closing the Dask client: %s", exc)
        if self._cluster is not None:
            self._cluster.close()

    def __enter__(self) -> DaskExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _connect(client_cls: Any, address: str, timeout: float) -> Any:
    """A Dask client of the scheduler at `address`, or ExecutorError within about `timeout` s.

    A TCP address is probed with a plain socket first, so a refused or unroutable one fails fast
    and without leaving a half-built Client behind (whose finalizer would print a traceback).
    """
    import socket

    def fail(why: str) -> ExecutorError:
        return ExecutorError(
            f"cannot reach the Dask scheduler at --address {address} within {timeout:g} s "
            f"(--connect-timeout): {why}"
        )

    try:
        from distributed.comm.addressing import parse_address, parse_host_port

        scheme, loc = parse_address(address)
        host_port = parse_host_port(loc) if scheme in ("tcp", "tls") else None
    except Exception as exc:  # a malformed address
        raise fail(_first_line(exc)) from None
    if host_port is not None:  # retried until the deadline: a scheduler may still be starting
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            try:
                socket.create_connection(host_port, timeout=max(left, 0.1)).close()
                break
            except OSError as exc:
                if time.monotonic() + 0.25 >= deadline:
                    raise fail(exc.strerror or _first_line(exc)) from None
                time.sleep(0.25)

    class _Client(client_cls):  # a failed start leaves nothing that complains when collected
        def start(self, **kwargs: Any) -> Any:
            try:
                return super().start(**kwargs)
            except BaseException:
                self.status = "closed"
                try:
                    self._loop_runner.stop()
                except Exception:  # pragma: no cover - best effort
                    pass
                raise

    try:
        return _Client(address, timeout=f"{timeout:g}s", set_as_default=False)
    except Exception as exc:  # not a Dask scheduler there, or it did not answer in time
        raise fail(_first_line(exc)) from None


@contextmanager
def connect_timeout_default(seconds: float | None) -> Iterator[None]:
    """Within the block, `make_executor` calls without `connect_timeout` use `seconds` (None: keep).

    For stage code that builds its executor itself (distill): the CLI's `--connect-timeout`
    reaches it without threading the value through every function.
    """
    global DEFAULT_CONNECT_TIMEOUT
    old = DEFAULT_CONNECT_TIMEOUT
    if seconds is not None:
        DEFAULT_CONNECT_TIMEOUT = float(seconds)
    try:
        yield
    finally:
        DEFAULT_CONNECT_TIMEOUT = old


def _first_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text[:300]


def _is_timeout(exc: BaseException) -> bool:
    return isinstance(exc, TimeoutError) or type(exc).__name__ == "TimeoutError"


def make_executor(
    name: str = "serial",
    workers: int | None = None,
    address: str | None = None,
    timeout: float | None = None,
    connect_timeout: float | None = None,
) -> SerialExecutor | ProcessExecutor | DaskExecutor:
    """Build an executor by name: serial, process (spawned pool), or dask.

    Args:
        workers: pool size (default: the CPU count); must be >= 1.
        address: a running Dask scheduler (default: a LocalCluster).
        timeout: seconds per item before it counts as hung (process, dask).
        connect_timeout: seconds to reach the Dask scheduler (default 10).

    Raises:
        ExecutorError: an unreachable Dask scheduler.
        ValueError: an unknown name or a bad number (the CLIs validate these first).
    """
    if workers is not None and (isinstance(workers, bool) or int(workers) < 1):
        raise ValueError(f"workers must be >= 1; got {workers}")
    if timeout is not None and not timeout > 0:
        raise ValueError(f"timeout must be > 0 seconds; got {timeout}")
    n = workers or os.cpu_count() or 1
    if name == "serial":
        return SerialExecutor()
    if name == "process":
        return ProcessExecutor(n, timeout=timeout)
    if name == "dask":
        ct = DEFAULT_CONNECT_TIMEOUT if connect_timeout is None else float(connect_timeout)
        return DaskExecutor(n, address=address, timeout=timeout, connect_timeout=ct)
    raise ValueError(f"unknown executor {name!r}; known: {', '.join(EXECUTORS)}")


def open_executor(
    spec: str | Executor,
    workers: int | None = None,
    address: str | None = None,
    connect_timeout: float | None = None,
) -> tuple[Executor, bool]:
    """`spec` as an executor and whether the caller owns it (closes it when done).

    A name is built by `make_executor` (owned); an executor already open is used as it is (its
    opener closes it), so one pool can serve many runs without a pool start-up per run."""
    if not isinstance(spec, str):
        return spec, False
    return make_executor(spec, workers, address, connect_timeout=connect_timeout), True
