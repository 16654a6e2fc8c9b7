"""The process pool's fault tolerance and the Dask executor on a real loopback cluster."""

import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from morphdistill.evaluation import ProcessExecutor, SerialExecutor, evaluate, make_executor
from morphdistill.evaluation.executors import DaskExecutor


def square(x):
    return x * x


def fail_on_three(x):
    if x == 3:
        raise ValueError("three is not allowed")
    return x


def crash_once(arg):
    """Kills its own worker the first time it sees a marker-less item."""
    x, marker = arg
    if x == 2 and not os.path.exists(marker):
        Path(marker).touch()
        os._exit(17)
    return x


def always_crash(x):
    os._exit(9)


def hang(x):
    if x == 1:
        time.sleep(60)
    return x


def test_serial_reports_errors_per_item():
    out = SerialExecutor().run(fail_on_three, [1, 3, 4])
    assert [o.ok for o in out] == [True, False, True]
    assert "three is not allowed" in out[1].error


def test_process_pool_results_in_order():
    with ProcessExecutor(2) as ex:
        out = ex.run(square, list(range(10)))
    assert [o.value for o in out] == [x * x for x in range(10)]


def test_crashed_worker_is_replaced_and_item_retried(tmp_path):
    marker = str(tmp_path / "crashed")
    with ProcessExecutor(2) as ex:
        before = set(ex.worker_pids())
        out = ex.run(crash_once, [(x, marker) for x in range(5)])
        after = set(ex.worker_pids())
    assert os.path.exists(marker)
    assert [o.value for o in out] == list(range(5))
    assert before != after  # a worker was replaced


def test_item_that_always_crashes_fails_with_reason():
    with ProcessExecutor(2, retries=1) as ex:
        out = ex.run(always_crash, [0])
        ok = ex.run(square, [3])
    assert not out[0].ok and "worker crashed (exit code 9), 2 attempts" == out[0].error
    assert ok[0].value == 9  # the pool still works


class SlowToLoad:
    """A work function whose unpickling in the worker takes 3 s, as slow imports on a busy machine
    do: time the item has not started yet."""

    def __getstate__(self):
        return {"x": 1}

    def __setstate__(self, state):
        time.sleep(3)
        self.__dict__.update(state)

    def __call__(self, x):
        return x


def test_a_slow_start_is_not_the_items_time():
    with ProcessExecutor(2, timeout=1.5, retries=0) as ex:
        out = ex.run(SlowToLoad(), [0, 1])
    assert [o.ok for o in out] == [True, True], [o.error for o in out]
    assert [o.value for o in out] == [0, 1]


def test_hung_worker_times_out():
    with ProcessExecutor(2, timeout=3, retries=0) as ex:
        out = ex.run(hang, [0, 1, 2])
    assert [o.ok for o in out] == [True, False, True]
    assert "timed out after 3 s" in out[1].error


@pytest.mark.evogym
def test_worker_killed_mid_batch_still_completes():
    from morphdistill import bodies as B
    from morphdistill.controllers import init_params

    rng = np.random.default_rng(0)
    bodies = [B.random_body(rng) for _ in range(8)]
    params = np.stack([init_params("global_fc", rng) for _ in bodies])
    kw = dict(repeats=1, max_decisions=40, seed=2, backend="evogym")
    ref = evaluate("walker", bodies, params, **kw)
    killed = []

    def kill_a_busy_worker(ex):
        # SIGKILL a worker while it holds an item (items take ~0.5 s on evogym).
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not killed:
            for w in list(ex._pool):
                if w.item is not None and w.proc.pid:
                    time.sleep(0.05)
                    os.kill(w.proc.pid, signal.SIGKILL)
                    killed.append(w.proc.pid)
                    return
            time.sleep(0.005)

    with ProcessExecutor(2) as ex:
        ex.run(square, [1, 2])  # workers are up
        killer = threading.Thread(target=kill_a_busy_worker, args=(ex,))
        killer.start()
        res = evaluate("walker", bodies, params, executor=ex, chunk_size=1, **kw)
        killer.join()
        assert killed and killed[0] not in ex.worker_pids()
    assert res.errors == [None] * 8
    np.testing.assert_array_equal(res.returns, ref.returns)


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.dask
@pytest.mark.evogym
def test_dask_executor_on_a_loopback_cluster(tmp_path):
    from morphdistill import bodies as B
    from morphdistill.controllers import init_params

    bindir = Path(sys.executable).parent
    dask = shutil.which("dask", path=str(bindir)) or shutil.which("dask")
    assert dask, "the dask CLI is installed with distributed"
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__DAEMON="False")
    procs = [
        subprocess.Popen(
            [
                dask,
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                str(port),
                "--dashboard-address",
                ":0",
                "--no-show",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
        )
    ]
    try:
        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    [
                        dask,
                        "worker",
                        addr,
                        "--nthreads",
                        "1",
                        "--nworkers",
                        "1",
                        "--host",
                        "127.0.0.1",
                        "--no-dashboard",
                    ],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    env=env,
                    cwd=tmp_path,
                )
            )
        ex = DaskExecutor(address=addr)
        deadline = time.time() + 60
        while len(ex.client.scheduler_info()["workers"]) < 2:
            assert time.time() < deadline, "dask workers did not connect"
            time.sleep(0.5)
        rng = np.random.default_rng(1)
        bodies = [B.random_body(rng) for _ in range(4)]
        params = np.stack([init_params("global_fc", rng) for _ in bodies])
        res = evaluate("walker", bodies, params, repeats=2, max_decisions=5, seed=9, executor=ex)
        ref = evaluate("walker", bodies, params, repeats=2, max_decisions=5, seed=9)
        workers_used = {w for w in ex.client.run(os.getpid).values()}
        ex.close()
        np.testing.assert_array_equal(res.returns, ref.returns)
        assert len(workers_used) == 2
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_make_executor_rejects_unknown():
    with pytest.raises(ValueError, match="unknown executor 'mpi'"):
        make_executor("mpi")
