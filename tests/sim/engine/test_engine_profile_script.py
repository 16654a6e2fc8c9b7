"""`scripts/engine-profile`: its timers go in at every phase boundary of the shipped kernel (a
kernel change that moves one makes it stop), and end to end its phases add up to the robots'
time."""

from __future__ import annotations

import importlib.machinery
import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
SCRIPT = ROOT / "scripts" / "engine-profile"


def _script():
    loader = importlib.machinery.SourceFileLoader("engine_profile", str(SCRIPT))
    spec = importlib.util.spec_from_loader("engine_profile", loader)
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod


def _copy(tmp_path: Path) -> Path:
    pkg = tmp_path / "morphdistill"
    shutil.copytree(
        ROOT / "src" / "morphdistill", pkg, ignore=shutil.ignore_patterns("__pycache__")
    )
    return pkg


def test_timers_go_in_at_every_boundary(tmp_path):
    ep = _script()
    pkg = _copy(tmp_path)
    before = (pkg / "sim" / "engine" / "kernels.py").read_text()
    ep._instrument(pkg)
    k = (pkg / "sim" / "engine" / "kernels.py").read_text()
    # one reading at the update loop's start, one per phase, three in each RK4 stage
    assert k.count("ticks()") - before.count("ticks()") == 1 + len(ep._PHASES) + 3
    for slot in set(ep._SLOT.values()):
        assert f"pt[{slot}] +=" in k
    assert "PT[b, 0] += robot_ticks[b]" in k
    assert "self.PT," in (pkg / "sim" / "engine" / "batch.py").read_text()
    # the shipped package is untouched
    assert (ROOT / "src" / "morphdistill" / "sim" / "engine" / "kernels.py").read_text() == before


def test_a_moved_boundary_stops_it(tmp_path):
    ep = _script()
    pkg = _copy(tmp_path)
    kp = pkg / "sim" / "engine" / "kernels.py"
    kp.write_text(kp.read_text().replace("# ---- resolve_edge_constraints", "# constraints"))
    with pytest.raises(SystemExit, match="rk4"):
        ep._instrument(pkg)


@pytest.mark.full
def test_phases_add_up_to_the_robots_time(tmp_path):
    out = tmp_path / "profile.json"
    cmd = [sys.executable, str(SCRIPT), "--tasks", "Walker-v0,BridgeWalker-v0", "--bodies", "3",
           "--steps", "4", "--rounds", "1", "--json", str(out)]  # fmt: skip
    subprocess.run(cmd, check=True, cwd=ROOT, timeout=900)
    doc = json.loads(out.read_text())
    ep = _script()
    for task in ("Walker-v0", "BridgeWalker-v0"):
        for kind in ("sampled", "mutated"):
            row = doc[task][kind]
            ph = row["phases"]
            assert 0 < row["updates"] <= 3 * 4 * 30
            assert row["plain_ticks"] > 0
            assert all(v >= 0 for v in ph.values()), ph
            parts = ["step level"] + [n for n, _ in ep._PHASES]
            assert sum(ph[n] for n in parts) == row["ticks"]
            rk4 = ph["rk4: spring forces"] + ph["rk4: second scatter"] + ph["rk4: point updates"]
            assert rk4 == ph["rk4"]
            assert ph["rk4"] > 0 and ph["rk4: spring forces"] > 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["--tasks", "Walker-v0,Foo"],
            "--tasks takes BridgeWalker-v0, Walker-v0; got 'Walker-v0,Foo'",
        ),
        (["--bodies", "0"], "argument --bodies: must be >= 1; got 0"),
        (["--steps", "x"], "argument --steps: must be a whole number; got 'x'"),
        (["--json", "/no/such/folder/p.json"], "--json: no folder '/no/such/folder' to write into"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as e:
        _script().main(args)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == f"engine-profile: error: {message}"
    assert "Traceback" not in "\n".join(err)
