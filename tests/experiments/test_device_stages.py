"""`reproduce` / `study --device` reaches every student and TD3 run and is recorded; with
`--parallel-stages` and `cuda` the training stages ask Dask for a `GPU` worker (resources)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from morphdistill.experiments import framework as F
from morphdistill.experiments.framework import Context, StudyError, load_settings, plan, run_studies
from morphdistill.runs import CONFIG_FILE

CMD = [sys.executable, "-m", "morphdistill"]
NO_GPU = "device = cuda but torch sees no GPU; use --device cpu or auto"


def _has_gpu() -> bool:
    import torch

    return torch.cuda.is_available()


pytestmark = pytest.mark.skipif(_has_gpu(), reason="checks the refusal of cuda without a GPU")


def _ctx(root: Path, studies: tuple[str, ...], device: str) -> Context:
    ctx = Context(root, "reproduce", studies, "smoke", "walker", 0, load_settings("smoke"))
    ctx.device = device
    return ctx


def test_training_stages_are_the_students_and_td3(tmp_path):
    stages = plan(_ctx(tmp_path, ("teachers", "fixed-bodies"), "cpu"))
    trains = {s.name for s in stages if s.trains}
    assert trains and trains == {
        s.name
        for s in stages
        if s.name.startswith(("students/", "fixed-bodies/students/", "fixed-bodies/td3_"))
    }
    assert any(n.startswith("fixed-bodies/td3_") for n in trains)
    assert "map" not in trains and not any(n.endswith("/study") for n in trains)


@pytest.mark.parametrize("command", ["reproduce", "study teachers"])
def test_cuda_without_a_gpu_is_one_line_and_writes_nothing(tmp_path, command):
    out = tmp_path / "R"
    r = subprocess.run(
        [*CMD, *command.split(), "--preset", "smoke", "--device", "cuda", "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == [f"morphdistill: error: {NO_GPU}"] or (
        len(r.stderr.strip().splitlines()) == 1 and NO_GPU in r.stderr
    )
    assert not out.exists()


def test_train_td3_cuda_without_a_gpu_is_one_line(tmp_path):
    r = subprocess.run(
        [*CMD, "train-td3", "--body", "biped", "--preset", "smoke", "--device", "cuda",
         "--out", str(tmp_path / "T")],
        capture_output=True,
        text=True,
    )  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and NO_GPU in r.stderr
    assert not (tmp_path / "T" / CONFIG_FILE).exists()


def test_device_is_refused_with_resume(tmp_path):
    r = subprocess.run(
        [*CMD, "reproduce", "--resume", str(tmp_path), "--device", "cpu"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "drop --device" in r.stderr, r.stderr


@pytest.mark.evogym
def test_device_reaches_the_students_and_td3_and_is_recorded(tmp_path):
    root = tmp_path / "R"
    # the map and the first student of the teachers study
    run_studies(root, ["teachers"], kind="reproduce", preset="smoke", device="auto", stop_after=2)
    assert json.loads((root / CONFIG_FILE).read_text())["device"] == "auto"
    students = sorted((root / "students").glob(f"*/{CONFIG_FILE}"))
    assert students
    for path in students:
        assert json.loads(path.read_text())["config"]["device"] == "auto"
    # a TD3 stage of the fixed-bodies study, run as the run runs it
    ctx = _ctx(root, ("fixed-bodies",), "auto")
    td3 = next(s for s in plan(ctx) if s.name.startswith("fixed-bodies/td3_"))
    td3.run(ctx)
    folder = root / "fixed-bodies" / "runs" / td3.name.split("/")[-1]
    assert json.loads((folder / CONFIG_FILE).read_text())["config"]["device"] == "auto"


# ---- resources with --parallel-stages -----------------------------------------------------------


@pytest.fixture
def gpu_cluster():
    """A scheduler with one worker of no resources (a LocalCluster) and one `dask worker` that
    declares GPU=1; yields (address, the GPU worker's address)."""
    from distributed import Client, LocalCluster

    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
    ) as c:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        worker = subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", c.scheduler_address,
             "--nthreads", "1", "--resources", f"{F.GPU_RESOURCE}=1", "--no-dashboard"],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        try:
            with Client(c.scheduler_address) as client:
                client.wait_for_workers(2, timeout=120)
                gpu = next(
                    w
                    for w, info in client.scheduler_info()["workers"].items()
                    if info.get("resources", {}).get(F.GPU_RESOURCE)
                )
            yield c.scheduler_address, gpu
        finally:
            worker.terminate()
            worker.wait(timeout=60)


@pytest.mark.evogym
@pytest.mark.dask
def test_training_stages_ask_for_the_gpu_worker(gpu_cluster, tmp_path, monkeypatch):
    """With cuda the student stages are submitted with resources={"GPU": 1} and run on the one
    worker that declares it (where, with no GPU here, they fail with the device's one-line
    error); the map is submitted without, and runs anywhere."""
    from distributed import Client, get_task_stream

    address, gpu_worker = gpu_cluster
    asked: dict[str, object] = {}
    submit = Client.submit

    def spy(self, func, *args, key=None, resources=None, **kw):
        asked[args[1]] = resources  # (spec, stage name, results)
        return submit(self, func, *args, key=key, resources=resources, **kw)

    monkeypatch.setattr(Client, "submit", spy)
    with Client(address) as watcher, get_task_stream(watcher) as stream:
        with pytest.raises(StudyError, match=NO_GPU.split(";")[0]):
            run_studies(
                tmp_path / "R",
                ["teachers"],
                kind="reproduce",
                preset="smoke",
                executor={"executor": "dask", "address": address},
                parallel_stages=True,
                device="cuda",
            )
        time.sleep(0.5)  # the last task's record reaches the stream
    assert asked["map"] is None
    students = [n for n in asked if n.startswith("students/")]
    assert students and all(asked[n] == {F.GPU_RESOURCE: 1} for n in students)
    ran = {}
    for rec in stream.data:
        name = rec["key"] if isinstance(rec["key"], str) else rec["key"][0]
        ran[name.rsplit("-", 1)[0].removeprefix("stage-")] = rec["worker"]
    for n in students:
        if n in ran:
            assert ran[n] == gpu_worker, (n, ran)
    assert any(n in ran for n in students), ran


@pytest.mark.dask
def test_cuda_with_no_gpu_worker_is_refused(tmp_path):
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as c:
        with pytest.raises(StudyError, match=r"none of the 1 workers .* declares one"):
            run_studies(
                tmp_path / "R",
                ["teachers"],
                kind="reproduce",
                preset="smoke",
                executor={"executor": "dask", "address": c.scheduler_address},
                parallel_stages=True,
                device="cuda",
            )
