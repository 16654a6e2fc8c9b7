"""`study --executor dask --parallel-stages` survives SIGKILL: of a worker while a stage runs on
it (Dask runs the stage again elsewhere, or `--resume` does) and of the driver mid-run (`--resume`
on the same cluster); either way every table is the serial run's, byte for byte.

Real processes: a `dask scheduler`, `dask worker --nthreads 1 --no-nanny` processes (so a killed
worker stays dead until the test starts another) and the driver, each a subprocess of the test.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_parallel_stages import _assert_same_tables

CMD = [sys.executable, "-m", "morphdistill"]
STUDY = "teachers"  # map, then two students at once, then the study: the smallest with a fan-out
ENV = {**os.environ, "MORPHDISTILL_TRACEBACK": "1"}
_WAIT_S = 600  # a guard against a hung run, not a timing: the stages take seconds

pytestmark = [pytest.mark.evogym, pytest.mark.dask, pytest.mark.full]  # ~2 min each: make test-full


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory) -> Path:
    """RUN of `morphdistill study teachers --preset smoke`, serially."""
    run = tmp_path_factory.mktemp("kill") / "S"
    r = subprocess.run(
        [*CMD, "study", STUDY, "--preset", "smoke", "--out", str(run)],
        capture_output=True, text=True, env=ENV, timeout=_WAIT_S,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    return run


class Cluster:
    """A `dask scheduler` and its one-thread workers, each a process of this test."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.file = folder / "scheduler.json"
        self.procs: list[subprocess.Popen] = []
        self.workers: list[subprocess.Popen] = []
        self._start("scheduler", "--scheduler-file", str(self.file), "--port", "0")
        deadline = time.monotonic() + 60
        while not self.file.is_file() or not self.file.read_text().strip():
            assert time.monotonic() < deadline, "the scheduler did not start"
            time.sleep(0.1)
        self.address = json.loads(self.file.read_text())["address"]
        self.client = None

    def _start(self, *args: str) -> subprocess.Popen:
        log = open(self.folder / f"{args[0]}-{len(self.procs)}.log", "wb")
        p = subprocess.Popen(
            [sys.executable, "-m", "dask", *args, "--no-dashboard"],
            stdout=log, stderr=subprocess.STDOUT, env=ENV, cwd=self.folder,
        )  # fmt: skip
        log.close()
        self.procs.append(p)
        return p

    def add_worker(self) -> subprocess.Popen:
        w = self._start(
            "worker", "--scheduler-file", str(self.file), "--nthreads", "1", "--no-nanny"
        )
        self.workers.append(w)
        return w

    def connect(self, n_workers: int):
        """A client of the scheduler, once `n_workers` workers are up."""
        from distributed import Client

        if self.client is None:
            self.client = Client(self.address, timeout=60)
        self.client.wait_for_workers(n_workers, timeout=120)
        return self.client

    def in_flight(self, run: Path) -> dict[str, str]:
        """{stage: worker address} of the stage tasks running on a worker that `run` has not
        recorded as finished."""
        done = set(_stages(run))
        out = {}
        for addr, keys in self.client.processing().items():
            for key in map(str, keys):
                name = key.removeprefix("stage-").rsplit("-", 1)[0]
                if key.startswith("stage-") and name not in done:
                    out[name] = addr
        return out

    def pid(self, addr: str) -> int:
        # run in the worker's event loop, beside the stage in its one thread
        return self.client.run(os.getpid, workers=[addr])[addr]

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
        for p in self.procs:  # nothing of theirs is kept: no need to wait for a graceful close
            if p.poll() is None:
                p.kill()
            p.wait()


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path)
    try:
        c.add_worker()
        c.add_worker()
        c.connect(2)
        yield c
    finally:
        c.close()


def _stages(run: Path) -> list[str]:
    path = run / "stages.jsonl"
    if not path.is_file():
        return []
    return [json.loads(x)["stage"] for x in path.read_text().splitlines() if x.strip()]


def _driver(*args: str, cluster: Cluster) -> subprocess.Popen:
    par = ["--executor", "dask", "--address", cluster.address, "--parallel-stages"]
    return subprocess.Popen(
        [*CMD, "study", *args, *par],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
    )  # fmt: skip


def _wait_in_flight(
    cluster: Cluster, run: Path, driver: subprocess.Popen, stage: str | None = None
) -> tuple[str, str]:
    """(stage, worker address) once `run` has recorded a stage and a stage it has not recorded
    (`stage`, if given) runs on a worker."""
    deadline = time.monotonic() + _WAIT_S
    while True:
        assert driver.poll() is None, driver.communicate()[1][-3000:]
        assert time.monotonic() < deadline, "no stage was seen running after a finished one"
        if _stages(run):
            hits = cluster.in_flight(run)
            for name, addr in hits.items():
                if stage in (None, name):
                    return name, addr
        time.sleep(0.05)


def _resume(run: Path, cluster: Cluster) -> None:
    p = _driver("--resume", str(run), cluster=cluster)
    _, err = p.communicate(timeout=_WAIT_S)
    assert p.returncode == 0, err[-3000:]
    assert "stages done" in err


def test_a_worker_killed_mid_stage_gives_the_serial_tables(serial_run, cluster, tmp_path):
    run = tmp_path / "P"
    driver = _driver(STUDY, "--preset", "smoke", "--out", str(run), cluster=cluster)
    try:
        stage, addr = _wait_in_flight(cluster, run, driver)
        pid = cluster.pid(addr)
        assert pid in {w.pid for w in cluster.workers}  # a worker of this test, nothing else
        os.kill(pid, signal.SIGKILL)
        assert stage not in _stages(run)  # killed before its result reached the driver
        cluster.add_worker()  # the replacement
        _, err = driver.communicate(timeout=_WAIT_S)
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.wait()
    if driver.returncode != 0:  # Dask gave up on the stage: a one-line error, then --resume
        assert "--resume" in err.strip().splitlines()[-1], err[-3000:]
        _resume(run, cluster)
    names = _stages(run)
    assert len(names) == len(set(names)) == 4  # every stage recorded once
    _assert_same_tables(serial_run, run)


def test_the_driver_killed_mid_run_resumes_to_the_serial_tables(serial_run, cluster, tmp_path):
    from morphdistill.experiments.framework import stage_lock

    run = tmp_path / "P"
    driver = _driver(STUDY, "--preset", "smoke", "--out", str(run), cluster=cluster)
    try:
        stage, _ = _wait_in_flight(cluster, run, driver)
        driver.send_signal(signal.SIGKILL)
        driver.wait(timeout=60)
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.wait()
    before = _stages(run)
    assert stage not in before and len(before) < 4  # killed with work left
    # the killed driver's stage runs on to its end on its worker; the resumed driver submits it
    # again. Held here (after the orphan, if it still runs), the stage's lock stands in for an
    # orphan that outlasts the resume's start: the new task must wait for it, not run beside it
    with stage_lock(run, stage):
        resumed = _driver("--resume", str(run), cluster=cluster)
        try:
            _wait_in_flight(cluster, run, resumed, stage)
            assert stage not in _stages(run)
        except BaseException:
            resumed.kill()
            resumed.wait()
            raise
    _, err = resumed.communicate(timeout=_WAIT_S)
    assert resumed.returncode == 0, err[-3000:]
    assert "stages done" in err
    names = _stages(run)
    assert names[: len(before)] == before and len(names) == len(set(names)) == 4
    _assert_same_tables(serial_run, run)
