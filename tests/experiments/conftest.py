"""One smoke run of the `unseen` and `finetune` studies (through the real CLI), shared by their
end-to-end tests and the report's test on a real run."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

CMD = [sys.executable, "-m", "morphdistill"]


@pytest.fixture(scope="session")
def unseen_finetune_run(tmp_path_factory) -> Path:
    """RUN of `morphdistill reproduce --preset smoke --studies unseen,finetune`."""
    run = tmp_path_factory.mktemp("uf") / "R"
    env = {**os.environ, "MORPHDISTILL_TRACEBACK": "1"}
    r = subprocess.run(
        [*CMD, "reproduce", "--preset", "smoke", "--studies", "unseen,finetune", "--out", str(run)],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return run
