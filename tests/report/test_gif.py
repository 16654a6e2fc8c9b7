import json
import subprocess
import sys

import numpy as np
import pytest

from morphdistill import bodies as B
from morphdistill.report.gif import render_frames


def test_frames_follow_the_points():
    body = B.named_body("worm")
    from morphdistill.sim.observation import corner_table

    table = corner_table(body)
    rest = np.zeros((2, table.max() + 1))
    for cell in np.flatnonzero(body.ravel()):
        r, c = divmod(int(cell), 5)
        x0, y0 = 0.1 * c, 0.1 + 0.1 * (4 - r)
        for k, (dx, dy) in enumerate([(0, 0.1), (0.1, 0.1), (0, 0), (0.1, 0)]):
            rest[:, table[cell, k]] = (x0 + dx, y0 + dy)
    moved = rest.copy()
    moved[1] += 0.3  # the whole robot lifted: pixels must change
    frames = render_frames(body, np.stack([rest, rest, moved]), size=120)
    assert len(frames) == 3 and frames[0].shape == (120, 120, 3) and frames[0].dtype == np.uint8
    assert np.array_equal(frames[0], frames[1])
    assert not np.array_equal(frames[0], frames[2])


@pytest.mark.evogym
def test_render_cli_writes_a_gif_matching_evaluate(tmp_path):
    import imageio.v3 as iio

    out = tmp_path / "biped.gif"
    cmd = [sys.executable, "-m", "morphdistill"]
    r = subprocess.run(
        [*cmd, "render", "--body", "biped", "--max-decisions", "4", "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert iio.imread(out).shape[0] == 5  # 4 decisions + the final state
    e = subprocess.run(
        [*cmd, "evaluate", "--body", "biped", "--max-decisions", "4", "--repeats", "1", "--json"],
        capture_output=True,
        text=True,
    )
    ret = json.loads(e.stdout)["results"][0]["returns"][0]
    assert f"return {ret:.4f}" in r.stdout


def test_render_cli_rejects_bad_body(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "morphdistill",
            "render",
            "--body",
            "nope",
            "--out",
            str(tmp_path / "x.gif"),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "invalid body: unknown body name 'nope'" in r.stderr
