"""`reproduce --executor dask --parallel-stages`: every stage a task on a Dask worker, stages that
need nothing of each other at the same time; the tables (every file under a study's tables/,
stats.json, study.json) are the serial run's, byte for byte."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

CMD = [sys.executable, "-m", "morphdistill"]

pytestmark = [pytest.mark.evogym, pytest.mark.dask, pytest.mark.slow]


def _run(*args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    env = {**os.environ, "MORPHDISTILL_TRACEBACK": "1"}
    return subprocess.run([*CMD, *args], capture_output=True, text=True, timeout=timeout, env=env)


def _tables(root: Path) -> dict[str, bytes]:
    out = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        if p.is_file() and (
            rel.parts[-2:-1] == ("tables",) or p.name in ("stats.json", "study.json")
        ):
            out[str(rel)] = p.read_bytes()
    return out


@pytest.fixture
def cluster():
    """A scheduler address: a LocalCluster of 2 worker processes of one thread each."""
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as c:
        yield c.scheduler_address


def _parallel(cluster: str, out: Path, studies: str) -> None:
    r = _run(
        "reproduce", "--preset", "smoke", "--studies", studies, "--out", str(out),
        "--executor", "dask", "--address", cluster, "--parallel-stages",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    assert "all " in r.stderr and "stages done" in r.stderr


def _assert_same_tables(a: Path, b: Path) -> None:
    ta, tb = _tables(a), _tables(b)
    assert ta and set(ta) == set(tb)
    for k in ta:
        assert ta[k] == tb[k], k


@pytest.mark.full
def test_unseen_and_finetune_on_a_cluster_give_the_serial_tables(
    unseen_finetune_run, cluster, tmp_path
):
    # the serial side is the shared smoke run of the two studies (conftest)
    out = tmp_path / "P"
    _parallel(cluster, out, "unseen,finetune")
    _assert_same_tables(unseen_finetune_run, out)


@pytest.mark.full
def test_reproduce_on_a_cluster_gives_the_serial_tables(cluster, tmp_path):
    from morphdistill.experiments.framework import available_studies

    studies = ",".join(available_studies())
    serial = tmp_path / "S"
    r = _run("reproduce", "--preset", "smoke", "--studies", studies, "--out", str(serial))
    assert r.returncode == 0, r.stderr[-3000:]
    _parallel(cluster, tmp_path / "P", studies)
    _assert_same_tables(serial, tmp_path / "P")


def test_parallel_stages_need_dask_and_one_thread_workers(tmp_path):
    from distributed import LocalCluster

    from morphdistill.experiments.framework import StudyError, run_studies

    r = _run("reproduce", "--preset", "smoke", "--parallel-stages", "--out", str(tmp_path / "A"))
    assert r.returncode == 2 and "give --executor dask" in r.stderr
    assert not (tmp_path / "A").exists()
    with LocalCluster(
        n_workers=1, threads_per_worker=2, processes=True, dashboard_address=None
    ) as c:
        ex = {"executor": "dask", "address": c.scheduler_address}
        with pytest.raises(StudyError, match=r"one thread each .*1 with more: \[2\]"):
            run_studies(
                tmp_path / "B", ["map"], kind="reproduce", executor=ex, parallel_stages=True,
                echo=lambda m: None,
            )  # fmt: skip


def test_finetune_shards_on_a_cluster_give_the_serial_tables(cluster, tmp_path, monkeypatch):
    # 3 bodies: 3 shard stages per task, run as tasks of their own; the serial run beside it
    import shutil

    from morphdistill.experiments import framework as F

    load = F.load_settings
    monkeypatch.setattr(
        F, "load_settings", lambda p: {**load(p), "finetune": {**load(p)["finetune"], "bodies": 3}}
    )
    quiet = {"echo": lambda m: None}
    base = tmp_path / "base"
    F.run_studies(base, ["finetune"], preset="smoke", stop_after=4, **quiet)  # map .. inits
    assert _stage_names(base)[-1] == "finetune/inits"
    serial, par = tmp_path / "S", tmp_path / "P"
    shutil.copytree(base, serial)
    shutil.copytree(base, par)
    F.run_studies(serial, resume=True, **quiet)
    ex = {"executor": "dask", "address": cluster}
    F.run_studies(par, resume=True, executor=ex, parallel_stages=True, **quiet)
    shards = {f"finetune/{t}/shard-{k}" for t in ("walker", "bridgewalker") for k in range(3)}
    assert shards <= set(_stage_names(par))
    _assert_same_tables(serial, par)


def _stage_names(run: Path) -> list[str]:
    import json

    return [json.loads(x)["stage"] for x in (run / "stages.jsonl").read_text().splitlines()]
