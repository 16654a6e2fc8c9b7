"""`scripts/maturity-series` end to end on a real (tiny) series: the map grown with its copies at
each point, the unseen study on each copy, the series' tables; run again it redoes nothing."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "maturity-series"

pytestmark = [pytest.mark.evogym, pytest.mark.full]  # a few minutes: make test-full


def _run(root: Path, part: str = "all", **env: str) -> subprocess.CompletedProcess:
    full = {
        **os.environ,
        "PYTHON": sys.executable,
        "MATURITY_POINTS": "2 3",
        "MATURITY_PRESET": "smoke",
        **env,
    }
    return subprocess.run(
        [str(SCRIPT), str(root), part], capture_output=True, text=True, env=full, cwd=ROOT
    )


def _last_generation(run: Path) -> int:
    lines = (run / "metrics.jsonl").read_text().splitlines()
    return json.loads(lines[-1])["generation"]


def test_the_series_grows_its_map_studies_each_point_and_resumes_to_nothing(tmp_path):
    root = tmp_path / "series"
    r = _run(root, MATURITY_WORKERS="2")
    assert r.returncode == 0, r.stderr[-2000:]
    assert _last_generation(root / "map") == 3
    assert _last_generation(root / "g2") == 2 and _last_generation(root / "g3") == 3
    # the copy at 2 is the map as it was then: the first lines of the grown map's metrics
    early = (root / "g2" / "metrics.jsonl").read_text()
    assert (root / "map" / "metrics.jsonl").read_text().startswith(early)
    for g in (2, 3):
        study = root / f"unseen-g{g}"
        cfg = json.loads((study / "config.json").read_text())
        assert cfg["map"].endswith(f"g{g}") and cfg["preset"] == "smoke"
        assert (study / "study.json").is_file()
    assert "| 2 |" in r.stdout and "| 3 |" in r.stdout  # the series' table, a row per point
    done = {p: p.stat().st_mtime_ns for p in root.glob("unseen-g*/study.json")}

    again = _run(root)
    assert again.returncode == 0, again.stderr[-2000:]
    assert {p: p.stat().st_mtime_ns for p in done} == done  # nothing studied again
    assert _last_generation(root / "map") == 3
    tables = r.stdout[r.stdout.index("| generation") :]
    assert again.stdout == tables  # the same tables, and no map grown or copied again


def test_bad_parts_and_points_are_one_line_and_make_nothing(tmp_path):
    for part, env in (("maps", {}), ("all", {"MATURITY_POINTS": "2 x"})):
        r = _run(tmp_path / "m", part, **env)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert not (tmp_path / "m").exists()
