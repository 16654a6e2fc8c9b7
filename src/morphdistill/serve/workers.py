"""A bounded pool of simulation worker processes for an asyncio server.

Each worker is the evaluation pool's worker process (`evaluation.executors`: spawned, one compute
thread, one item at a time). A request waits for an idle worker, at most `queue` requests wait at
once (more are refused at once: `PoolBusy`), and a job that runs past `timeout` seconds, or whose
request is cancelled (the client went away), has its worker killed and replaced, so no request
holds a worker longer than it is wanted. A replacement is warmed up before it takes work.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing as mp
import time
from collections.abc import Callable
from typing import Any

log = logging.getLogger("morphdistill.serve")


class PoolBusy(RuntimeError):
    """Every worker is busy and the waiting line is full."""


class JobTimeout(RuntimeError):
    """A job ran past the pool's time limit (its worker was replaced)."""


class JobFailed(RuntimeError):
    """A job raised, or its worker died; the message says why."""


class WorkerPool:
    """`workers` processes, `queue` waiting requests at most, `timeout` seconds per job.

    Args:
        workers: worker processes (simulations at once).
        queue: requests that may wait for a worker; one more is refused with `PoolBusy`.
        timeout: seconds a job may run before its worker is killed and replaced.
        warm_up: (fn, item) each new worker runs before it takes work, or None.
    """

    def __init__(
        self,
        workers: int = 2,
        queue: int = 8,
        timeout: float = 60.0,
        warm_up: tuple[Callable[[Any], Any], Any] | None = None,
    ) -> None:
        if workers < 1 or queue < 0 or timeout <= 0:
            raise ValueError(
                f"need workers >= 1, queue >= 0, timeout > 0; got {workers}, {queue}, {timeout}"
            )
        self.workers, self.queue, self.timeout = workers, queue, timeout
        self._warm_up = warm_up
        self._ctx = mp.get_context("spawn")
        self._idle: asyncio.Queue | None = None
        self._all: list[Any] = []
        self._waiting = 0
        self._busy = 0
        self._replaced = 0
        self._jobs = 0
        self._tasks: set[asyncio.Task] = set()
        self._closed = False

    async def start(self) -> None:
        """Spawn the workers; they join the pool as soon as each is warmed up."""
        self._idle = asyncio.Queue()
        for _ in range(self.workers):
            self._spawn()

    async def ready(self, timeout: float | None = None) -> None:
        """Wait until every worker is warmed up and idle (tests, start-up logs)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while self._idle is None or self._idle.qsize() + self._busy < self.workers:
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError("the workers did not start in time")
            await asyncio.sleep(0.05)

    def status(self) -> dict[str, Any]:
        """Counts for `GET /api/status`: workers, idle, busy, waiting, replaced, jobs done."""
        return {
            "workers": self.workers,
            "idle": self._idle.qsize() if self._idle is not None else 0,
            "busy": self._busy,
            "waiting": self._waiting,
            "queue": self.queue,
            "timeout_s": self.timeout,
            "replaced": self._replaced,
            "jobs": self._jobs,
            "pids": [w.proc.pid for w in self._all],
        }

    async def run(self, fn: Callable[[Any], Any], item: Any) -> Any:
        """fn(item) in a worker; its value.

        Raises:
            PoolBusy: no worker free and `queue` requests already waiting.
            JobTimeout: it ran past `timeout` (the worker is replaced).
            JobFailed: fn raised (the reason), or the worker died.
            asyncio.CancelledError: cancelled; the worker is killed and replaced.
        """
        if self._idle is None:
            raise RuntimeError("start() the pool before running jobs on it")
        if self._closed:
            raise JobFailed("the server is shutting down")
        if self._idle.empty() and self._waiting >= self.queue:
            raise PoolBusy(
                f"the server is busy: {self._busy} simulations running and {self._waiting} "
                "waiting; try again shortly"
            )
        self._waiting += 1
        try:
            worker = await self._idle.get()
        finally:
            self._waiting -= 1
        self._busy += 1
        keep = False
        try:
            worker.conn.send((fn, item))
            ready = await self._wait(worker, self.timeout)
            if not ready:
                raise JobTimeout(f"the simulation took longer than {self.timeout:g} s; stopped")
            try:
                out = worker.conn.recv()
            except (EOFError, OSError):
                raise JobFailed(
                    f"the simulation worker died (exit code {worker.proc.exitcode})"
                ) from None
            keep = True
            self._jobs += 1
            if not out.ok:
                raise JobFailed(out.error)
            return out.value
        except (BrokenPipeError, OSError) as exc:
            raise JobFailed(f"the simulation worker is gone: {exc}") from None
        finally:
            self._busy -= 1
            if keep:
                self._idle.put_nowait(worker)
            else:  # timed out, cancelled or dead: nothing it still computes is wanted
                self._replace(worker)

    async def close(self) -> None:
        """Stop every worker (killed: nothing they hold is wanted any more)."""
        self._closed = True
        for t in list(self._tasks):
            t.cancel()
        for w in self._all:
            w.proc.kill()
        for w in self._all:
            await asyncio.to_thread(w.proc.join, 5)
            w.conn.close()
        self._all = []

    # -- internals ------------------------------------------------------------------------

    async def _wait(self, worker: Any, timeout: float) -> bool:
        """True when the worker has sent something or died; False after `timeout` seconds."""
        loop = asyncio.get_running_loop()
        fut = loop.create_future()

        def wake() -> None:
            if not fut.done():
                fut.set_result(True)

        fds = (worker.conn.fileno(), worker.proc.sentinel)
        for fd in fds:
            loop.add_reader(fd, wake)
        try:
            await asyncio.wait_for(fut, timeout)
            return True
        except TimeoutError:
            return False
        finally:
            for fd in fds:
                loop.remove_reader(fd)

    def _spawn(self) -> None:
        from morphdistill.evaluation.executors import _Worker

        worker = _Worker(self._ctx)
        self._all.append(worker)
        task = asyncio.get_running_loop().create_task(self._join(worker))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _join(self, worker: Any) -> None:
        """Warm a new worker up, then make it idle (drop it if the warm-up fails)."""
        # a trivial first job when there is no warm-up: the worker joins once its process
        # answers, so no job's time limit counts the process's start
        fn, item = self._warm_up or (int, 0)
        try:
            worker.conn.send((fn, item))
            ready = await self._wait(worker, max(self.timeout, 300.0))
            out = worker.conn.recv() if ready and worker.conn.poll() else None
        except (EOFError, OSError):
            out = None
        if out is None or not out.ok:
            why = out.error if out is not None else f"exit code {worker.proc.exitcode}"
            log.error("a simulation worker failed to start (%s)", why)
            self._drop(worker)
            return  # a pool whose workers cannot start shows idle 0: status says so
        assert self._idle is not None
        self._idle.put_nowait(worker)

    def _replace(self, worker: Any) -> None:
        self._drop(worker)
        if not self._closed:
            self._replaced += 1
            self._spawn()

    def _drop(self, worker: Any) -> None:
        worker.proc.kill()
        worker.proc.join(timeout=5)
        worker.conn.close()
        if worker in self._all:
            self._all.remove(worker)
