"""The server's worker pool on real processes: a slow or cancelled job frees its worker, a full
waiting line is refused at once, a failing job reports why."""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from morphdistill.serve.workers import JobFailed, JobTimeout, PoolBusy, WorkerPool


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 120))


async def _started(**kw) -> WorkerPool:
    pool = WorkerPool(**kw)
    await pool.start()
    await pool.ready(timeout=60)
    return pool


def test_a_job_past_the_timeout_is_stopped_and_its_worker_replaced():
    async def go():
        pool = await _started(workers=1, queue=1, timeout=0.5)
        try:
            pid = pool.status()["pids"]
            t0 = time.monotonic()
            with pytest.raises(JobTimeout, match=r"longer than 0.5 s; stopped"):
                await pool.run(time.sleep, 30)
            assert time.monotonic() - t0 < 5
            assert await pool.run(math.sqrt, 9.0) == 3.0  # the replacement takes work
            status = pool.status()
            assert status["replaced"] == 1 and status["pids"] != pid
        finally:
            await pool.close()

    run(go())


def test_a_cancelled_job_frees_its_worker_for_the_next_request():
    async def go():
        pool = await _started(workers=1, queue=2, timeout=60)
        try:
            slow = asyncio.ensure_future(pool.run(time.sleep, 30))
            await asyncio.sleep(0.3)
            assert pool.status()["busy"] == 1
            slow.cancel()  # what the server does when the client goes away
            with pytest.raises(asyncio.CancelledError):
                await slow
            t0 = time.monotonic()
            assert await pool.run(math.sqrt, 16.0) == 4.0
            assert time.monotonic() - t0 < 20  # a fresh worker, not the 30 s sleeper
            assert pool.status()["replaced"] == 1
        finally:
            await pool.close()

    run(go())


def test_a_full_waiting_line_is_refused_and_a_failing_job_says_why():
    async def go():
        pool = await _started(workers=1, queue=0, timeout=60)
        try:
            busy = asyncio.ensure_future(pool.run(time.sleep, 1.0))
            await asyncio.sleep(0.2)
            with pytest.raises(PoolBusy, match=r"busy: 1 simulations running and 0 waiting"):
                await pool.run(math.sqrt, 1.0)
            assert await busy is None
            with pytest.raises(JobFailed, match="ValueError: math domain error"):
                await pool.run(math.sqrt, -1.0)
            status = pool.status()
            assert status["replaced"] == 0 and status["jobs"] == 2 and status["idle"] == 1
        finally:
            await pool.close()
        assert pool.status()["pids"] == []

    run(go())
