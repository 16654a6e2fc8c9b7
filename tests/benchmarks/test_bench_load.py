"""The load `make bench` names under its table (`benchmarks/load.py`): counters, not timing."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import load
import table


def test_cpu_line_busy_steal_and_total():
    # user nice system idle iowait irq softirq steal guest guest_nice
    busy, steal, total = load.parse_cpu_line("cpu  100 5 20 1000 7 3 2 11 40 0")
    assert busy == 100 + 5 + 20 + 3 + 2  # guest (40) is inside user already
    assert steal == 11
    assert total == busy + steal + 1000 + 7
    with pytest.raises(ValueError):
        load.parse_cpu_line("cpu0 1 2 3 4")


def test_our_own_cpu_time_is_not_counted_as_load():
    a = load.Sample(busy=1000, steal=50, total=5000, own_s=2.0, wall=10.0, loadavg=0.5)
    # 4 s on 2 cores at 100 jiffies/s: 600 busy jiffies (6 s), 4.5 of them ours; 40 stolen
    b = load.Sample(busy=1600, steal=90, total=5800, own_s=6.5, wall=14.0, loadavg=1.5)
    got = load.between(a, b, cores=2, hz=100)
    assert got.others == pytest.approx(1.5 / 8)
    assert got.steal == pytest.approx(0.4 / 8)
    assert got.loadavg == (0.5, 1.5) and got.seconds == pytest.approx(4.0)
    assert "other processes 19% of 2 cores, steal 5%" in got.text()
    # rusage is finer than jiffies: a quiet run slightly below zero reads as 0, never negative
    c = load.Sample(busy=1000, steal=50, total=5800, own_s=2.3, wall=14.0, loadavg=0.5)
    assert load.between(a, c, cores=2, hz=100).others == 0.0


@pytest.mark.skipif(not Path("/proc/stat").is_file(), reason="needs /proc/stat (Linux)")
def test_a_process_burning_a_core_beside_the_meter_is_seen():
    # a child still running is not in our rusage yet: to the meter it is another process
    burn = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.3)
        with load.Meter() as m:
            time.sleep(1.5)
    finally:
        burn.kill()
        burn.wait()
    assert m.load is not None
    # one core of burning is 1/cores of the machine; on a busy machine it may get less of it
    assert m.load.others >= 0.4 / m.load.cores
    assert m.load.seconds == pytest.approx(1.5, abs=0.5)


def test_the_table_names_the_load_under_it():
    rows = [
        {
            "figure": "Walker x",
            "value": 30.0,
            "unit": "x",
            "goal": ">= 40x",
            "met": False,
            "note": "",
        }
    ]
    ld = load.Load(others=0.48, steal=0.01, loadavg=(2.0, 2.1), cores=2, seconds=60.0)
    text = table.format_table(
        [("engine_vs_evogym", rows, None, 60.0, ld), ("x", [], "gone", 0.0, None)]
    )
    assert "Walker x" in text and "NO" in text
    assert "engine_vs_evogym: other processes 48% of 2 cores, steal 1%" in text


def test_repeated_runs_show_the_median_run_and_the_spread():
    def run(v, met):
        return [
            {"figure": "a", "value": v, "unit": "x", "goal": ">= 2x", "met": met, "note": f"n{v}"},
            {"figure": "b", "value": None, "unit": "", "goal": "", "met": None, "note": ""},
        ]

    rows = table.combine_runs([run(2.2, True), run(1.8, False), run(2.0, True)])
    a, b = rows
    # the median run's row, its verdict and note kept, the three values and their spread beside
    assert a["value"] == 2.0 and a["met"] is True and a["values"] == [1.8, 2.0, 2.2]
    assert a["spread"] == pytest.approx(0.1)
    assert a["note"] == "median of 3 runs, spread +-10.0%; n2.0"
    assert b["value"] is None and b["values"] == [None, None, None]
    # an even count takes the lower middle run: never the flattering one
    assert table.combine_runs([run(2.2, True), run(1.8, False)])[0]["met"] is False
