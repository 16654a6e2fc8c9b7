"""scripts/build-evogym: prerequisites are checked first, with one clear message."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_missing_cmake_is_named_with_install_lines(tmp_path):
    bindir = tmp_path / "bin"
    bindir.mkdir()
    # A PATH with the shell tools the script needs but no cmake and no compiler.
    for tool in ("bash", "env", "dirname", "basename", "id", "mktemp", "rm", "nproc", "cat"):
        found = shutil.which(tool)
        if found:
            (bindir / tool).symlink_to(found)
    env = {
        "PATH": str(bindir),
        "HOME": str(tmp_path),
        "MORPHDISTILL_CACHE": str(tmp_path / "cache"),
        "MORPHDISTILL_NO_APT": "1",
    }
    out = subprocess.run(
        [str(bindir / "bash"), str(ROOT / "scripts" / "build-evogym"), sys.executable],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    assert out.returncode == 2, out.stderr
    assert "cannot build evogym: missing cmake" in out.stderr
    assert "apt-get install cmake g++ libxrandr-dev" in out.stderr
    assert "dnf install" in out.stderr and "brew install" in out.stderr
    assert not os.path.exists(tmp_path / "cache" / "wheels")
