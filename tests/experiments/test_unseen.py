import json
import subprocess
import sys

import numpy as np
import pytest

from morphdistill import bodies as B
from morphdistill.experiments.unseen import unseen_bodies

CMD = [sys.executable, "-m", "morphdistill"]


def test_unseen_bodies_are_new_valid_distinct_and_closest_is_right():
    rng = np.random.default_rng(3)
    elites = np.stack([B.random_body(rng) for _ in range(12)])
    fitness = rng.normal(size=12)
    u = unseen_bodies(elites, fitness, 6, np.random.default_rng(0))
    assert len(u.pairs) == 6 and len({tuple(p) for p in u.pairs}) == 6
    keys = [B.body_key(b) for b in u.bodies]
    assert len(keys) == len(set(keys)) > 0
    assert not set(keys) & {B.body_key(e) for e in elites}
    for i, body in enumerate(u.bodies):
        assert B.is_valid(body)
        d = np.array([B.hamming(body, e) for e in elites])
        assert u.distance[i] == d.min()
        ties = np.flatnonzero(d == d.min())
        assert u.closest[i] == ties[np.argmax(fitness[ties])]
    again = unseen_bodies(elites, fitness, 6, np.random.default_rng(0))
    np.testing.assert_array_equal(again.bodies, u.bodies)


def test_too_small_map():
    with pytest.raises(ValueError, match="at least 2 elites"):
        unseen_bodies(np.stack([B.named_body("worm")]), np.zeros(1), 3, np.random.default_rng(0))


@pytest.mark.evogym
def test_unseen_cli_on_a_real_map_and_student(tmp_path):
    run = lambda *a: subprocess.run([*CMD, *a], capture_output=True, text=True)  # noqa: E731
    r = run(
        "explore",
        "--preset",
        "smoke",
        "--generations",
        "2",
        "--max-decisions",
        "3",
        "--no-progress",
        "--out",
        str(tmp_path / "map"),
    )
    assert r.returncode == 0, r.stderr
    r = run(
        "distill",
        "--map",
        str(tmp_path / "map"),
        "--preset",
        "smoke",
        "--steps",
        "20",
        "--max-decisions",
        "3",
        "--out",
        str(tmp_path / "student"),
    )
    assert r.returncode == 0, r.stderr
    r = run(
        "unseen",
        "--map",
        str(tmp_path / "map"),
        "--student",
        str(tmp_path / "student"),
        "--pairs",
        "3",
        "--runs",
        "2",
        "--max-decisions",
        "3",
        "--out",
        str(tmp_path / "u"),
    )
    assert r.returncode == 0, r.stderr
    d = json.loads((tmp_path / "u" / "unseen.json").read_text())
    assert d["unseen_bodies"] == len(d["bodies"]) > 0 and d["failed"] == 0
    assert all(
        isinstance(b["student"], float) and isinstance(b["baseline"], float) for b in d["bodies"]
    )
    assert (tmp_path / "u" / "unseen.png").stat().st_size > 1000
    # `make demo`'s last step: one page over the map, the student and the unseen results
    page = tmp_path / "report.html"
    folders = [str(tmp_path / n) for n in ("map", "student", "u")]
    r = run("report", *folders, "--gifs", "0", "--out", str(page))
    assert r.returncode == 0, r.stderr
    assert "unseen.json" in page.read_text() or "unseen.png" in page.read_text()
    r = run(
        "unseen",
        "--map",
        str(tmp_path / "nope"),
        "--student",
        str(tmp_path / "student"),
        "--out",
        str(tmp_path / "u2"),
    )
    assert r.returncode == 2 and "run folder" in r.stderr and "Traceback" not in r.stderr
