"""Every study end to end at the smoke preset; reproduce killed mid-way (a real SIGKILL) and
resumed gives the same tables as an uninterrupted run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from morphdistill.experiments.paper import PAPER_FIGURES

CMD = [sys.executable, "-m", "morphdistill"]
OURS = ("fixed-bodies", "map", "teachers", "models", "scaling")
FIGS = {"fixed-bodies": {2, 3, 4}, "map": {5}, "teachers": {6, 7}, "models": {8}, "scaling": {9}}

pytestmark = pytest.mark.evogym


def _run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "MORPHDISTILL_TRACEBACK": "1"}
    return subprocess.run([*CMD, *args], capture_output=True, text=True, timeout=timeout, env=env)


def _tables(root: Path) -> dict[str, bytes]:
    out = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        if p.is_file() and (rel.parts[-2:-1] == ("tables",) or p.name == "stats.json"):
            out[str(rel)] = p.read_bytes()
    return out


def test_paper_figures_cover_2_to_12():
    assert sorted(PAPER_FIGURES) == list(range(2, 13))
    for f in PAPER_FIGURES.values():
        assert f["title"] and f["caption"] and f["numbers"]


def _assert_study(d: Path, name: str) -> None:
    """A smoke study folder: its figures (PNG), comparisons with the paper, verdicts, tables."""
    doc = json.loads((d / "study.json").read_text())
    assert doc["study"] == name and doc["preset"] == "smoke"
    assert {f["number"] for f in doc["figures"]} == FIGS[name]
    for f in doc["figures"]:
        assert f["images"], f["number"]
        for img in f["images"]:
            assert (d / img).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f["compare"] and all({"quantity", "paper", "ours"} <= set(c) for c in f["compare"])
        assert f["verdict"] == "not judged" and "smoke preset" in f["notes"]
        assert f["verdict_rule"] and f["verdict_evidence"].startswith("the rule gave")
        for s in f["stats"]:
            assert {"name", "test", "n", "statistic", "p", "alternative"} <= set(s)
    assert list((d / "tables").glob("*.csv"))
    assert (d / "commands.txt").read_text().startswith("morphdistill ")
    assert isinstance(json.loads((d / "stats.json").read_text()), list)


def _assert_reproduce(out: Path, names: tuple[str, ...]) -> None:
    """A reproduce folder: each study, and one map and one set of students shared by them."""
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["kind"] == "reproduce" and cfg["studies"] == list(names)
    assert "numpy" in cfg["versions"] and cfg["settings"]["map"]["generations"] >= 1
    for name in names:
        _assert_study(out / name, name)
    # the ratio used is named in the captions and the signed-rank test sits next to the t-test
    t = json.loads((out / "teachers" / "study.json").read_text())["figures"][0]
    assert "relative performance = " in t["caption"]
    assert [s["test"] for s in t["stats"]] == ["ttest_1samp", "wilcoxon_signed_rank"]
    # one map and one set of students, shared: the models study reused the teachers' spread student
    assert (out / "map" / "config.json").is_file()
    stages = [json.loads(x)["stage"] for x in (out / "stages.jsonl").read_text().splitlines()]
    assert len(stages) == len(set(stages)) and stages.count("map") == 1
    # migrations are counted per generation in the map's metrics and tabled by the map study
    m = (out / "map" / "tables" / "map_metrics.csv").read_text().splitlines()
    assert m[0].split(",")[4] == "migrations" and all(row.split(",")[4].isdigit() for row in m[1:])


def _assert_fixed_bodies(d: Path) -> None:
    _assert_study(d, "fixed-bodies")
    # Fig. 4: the champions' combinations were distilled from evolve runs
    bars = (d / "tables" / "fig4_bars.csv").read_text().splitlines()
    assert [row.split(",")[0] for row in bars[1:]] == ["biped", "worm", "triped", "block"]


# The default run checks every study at smoke in two parts (each a minute or two on a busy
# 2-core machine): the studies on one shared map in one reproduce, and fixed-bodies alone (it
# uses no map). All five in one reproduce is the full check (make test-full).
MAP_STUDIES = ("map", "teachers", "models", "scaling")


@pytest.mark.full
def test_the_map_studies_at_smoke_share_one_map(tmp_path):
    out = tmp_path / "R"
    r = _run(
        "reproduce", "--preset", "smoke", "--studies", ",".join(MAP_STUDIES), "--out", str(out)
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert "left)" in r.stderr  # the stage lines: elapsed and an estimate of what is left
    _assert_reproduce(out, MAP_STUDIES)


def test_the_fixed_bodies_study_at_smoke(tmp_path):
    out = tmp_path / "F"
    r = _run("study", "fixed-bodies", "--preset", "smoke", "--out", str(out))
    assert r.returncode == 0, r.stderr[-3000:]
    _assert_fixed_bodies(out)


@pytest.mark.full
def test_every_study_at_smoke(tmp_path):
    out = tmp_path / "R"
    r = _run("reproduce", "--preset", "smoke", "--studies", ",".join(OURS), "--out", str(out))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "left)" in r.stderr
    _assert_reproduce(out, OURS)
    _assert_fixed_bodies(out / "fixed-bodies")


def _kill_when(args: list[str], out: Path, target: Callable[[], bool]) -> None:
    """Start `morphdistill ARGS --out OUT` and SIGKILL its process group once `target()` holds."""
    env = {**os.environ, "MORPHDISTILL_TRACEBACK": "1"}
    proc = subprocess.Popen(
        [*CMD, *args, "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
        start_new_session=True,
    )
    deadline = time.monotonic() + 240
    while not target() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def _assert_resumes_to(a: Path, b: Path) -> str:
    """`reproduce --resume B` gives A's tables, then changes nothing; returns its stderr."""
    r = _run("reproduce", "--resume", str(b))
    assert r.returncode == 0, r.stderr[-3000:]
    said = r.stderr
    ta, tb = _tables(a), _tables(b)
    assert ta and set(ta) == set(tb)
    for k in ta:
        assert ta[k] == tb[k], k
    # a finished run resumed again runs nothing and changes nothing
    r = _run("reproduce", "--resume", str(b))
    assert r.returncode == 0 and _tables(b) == tb
    return said


@pytest.mark.full
def test_reproduce_killed_in_the_map_and_resumed_equals_uninterrupted(tmp_path):
    args = ["reproduce", "--preset", "smoke", "--studies", "map"]
    a, b = tmp_path / "A", tmp_path / "B"
    r = _run(*args, "--out", str(a))
    assert r.returncode == 0, r.stderr[-3000:]
    # kill it while the map is explored: after its first checkpoint, before its last generation
    _kill_when(args, b, lambda: any((b / "map" / "checkpoints").glob("ckpt-*.npz")))
    assert not (b / "map" / "study.json").exists()  # killed mid-way
    _assert_resumes_to(a, b)
    assert "resumed from" in (b / "map" / "log.txt").read_text()  # the map's own checkpoint


@pytest.mark.full
def test_reproduce_killed_and_resumed_equals_uninterrupted(tmp_path):
    args = ["reproduce", "--preset", "smoke", "--studies", "map,teachers"]
    a, b = tmp_path / "A", tmp_path / "B"
    r = _run(*args, "--out", str(a))
    assert r.returncode == 0, r.stderr[-3000:]
    # kill it while the first student is being distilled: after the map stage, mid-way
    _kill_when(args, b, (b / "students" / "top25_global_fc" / "config.json").exists)
    done = (b / "stages.jsonl").read_text().splitlines()
    assert 1 <= len(done) < 5  # killed mid-way
    assert not (b / "teachers" / "study.json").exists()
    assert "resume" in _assert_resumes_to(a, b)


def test_single_study_and_usage_errors(tmp_path):
    s = tmp_path / "S"
    r = _run("study", "map", "--preset", "smoke", "--out", str(s))
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads((s / "study.json").read_text())["figures"][0]["number"] == 5
    assert (s / "figures" / "fig5_migrations.png").is_file() and (s / "map").is_dir()
    r = _run("study", "map", "--preset", "smoke", "--out", str(s))
    assert r.returncode == 2 and "already holds a run" in r.stderr
    r = _run("study", "nosuch", "--out", str(tmp_path / "X"))
    assert r.returncode == 2 and "unknown NAME" in r.stderr and not (tmp_path / "X").exists()
    r = _run("reproduce", "--studies", "map,bogus", "--out", str(tmp_path / "Y"))
    assert r.returncode == 2 and "--studies" in r.stderr and not (tmp_path / "Y").exists()
    r = _run("reproduce", "--resume", str(s), "--preset", "demo")
    assert r.returncode == 2 and "--preset" in r.stderr
    # --map must be an explore run: a study folder is refused before anything is written
    r = _run("study", "teachers", "--map", str(s), "--out", str(tmp_path / "Z"))
    assert r.returncode == 2 and "--map" in r.stderr and not (tmp_path / "Z").exists()
    r = _run(
        "study",
        "teachers",
        "--map",
        str(s / "map"),
        "--task",
        "bridgewalker",
        "--out",
        str(tmp_path / "Z"),
    )
    assert r.returncode == 2 and "explored" in r.stderr and not (tmp_path / "Z").exists()
