import subprocess
import sys

import pytest

CMD = [sys.executable, "-m", "morphdistill"]


@pytest.mark.evogym
def test_report_of_a_real_map_run(tmp_path):
    run = tmp_path / "map"
    r = subprocess.run(
        [
            *CMD,
            "explore",
            "--task",
            "walker",
            "--preset",
            "smoke",
            "--generations",
            "2",
            "--max-decisions",
            "3",
            "--no-progress",
            "--out",
            str(run),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    (run / "notes.json").write_text('{"hello": 1}')
    r = subprocess.run([*CMD, "report", str(run), "--gifs", "2"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    page = (run / "report.html").read_text()
    assert page.count("data:image/gif;base64,") == 2
    assert page.count("data:image/png;base64,") >= 2  # map and fitness curve
    assert "Best elites" in page and "notes.json" in page and "&quot;hello&quot;: 1" in page
    assert (run / "gifs" / "elite-1.gif").stat().st_size > 1000


def test_report_of_a_missing_folder_exits_2(tmp_path):
    r = subprocess.run([*CMD, "report", str(tmp_path / "nope")], capture_output=True, text=True)
    assert r.returncode == 2 and "run folder not found" in r.stderr
