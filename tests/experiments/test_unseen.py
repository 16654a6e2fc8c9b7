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
        assert B.is_valid(body, B.MIN_ACTUATORS)  # the map's own rule, not just connected
        np.testing.assert_array_equal(body, B.shift_bottom_left(body))
        d = np.array([B.hamming(body, e) for e in elites])
        assert u.distance[i] == d.min()
        ties = np.flatnonzero(d == d.min())
        assert u.closest[i] == ties[np.argmax(fitness[ties])]
    again = unseen_bodies(elites, fitness, 6, np.random.default_rng(0))
    np.testing.assert_array_equal(again.bodies, u.bodies)


def test_nearer_pair_elite_is_the_nearer_end_of_the_path_fitter_on_ties():
    from morphdistill.distill.unseen import nearer_pair_elite

    rng = np.random.default_rng(5)
    elites = np.stack([B.random_body(rng) for _ in range(12)])
    fitness = rng.normal(size=12)
    u = unseen_bodies(elites, fitness, 8, np.random.default_rng(1))
    ends = u.pairs[u.pair]
    idx, dist = nearer_pair_elite(u.bodies, elites, ends, fitness)
    for k, body in enumerate(u.bodies):
        i, j = ends[k]
        di, dj = B.hamming(body, elites[i]), B.hamming(body, elites[j])
        want = j if dj < di or (dj == di and fitness[j] > fitness[i]) else i
        assert idx[k] == want and dist[k] == min(di, dj)
        # the closest of all elites is never farther than a pair's end
        assert u.distance[k] <= dist[k]
    # a tie goes to the fitter end, whichever side of the pair it is on
    a = np.zeros((5, 5), np.int8)
    a[4, :2] = 3
    b = a.copy()
    b[4, 2:4] = 3
    mid = a.copy()
    mid[4, 2] = 3
    got, d = nearer_pair_elite(
        mid[None], np.stack([a, b]), np.array([[0, 1]]), np.array([0.0, 1.0])
    )
    assert got.tolist() == [1] and d.tolist() == [1]
    got, _ = nearer_pair_elite(
        mid[None], np.stack([a, b]), np.array([[0, 1]]), np.array([2.0, 1.0])
    )
    assert got.tolist() == [0]
    assert nearer_pair_elite(np.zeros((0, 5, 5)), elites, np.zeros((0, 2)), fitness)[0].size == 0


def test_a_translated_map_body_is_not_unseen():
    # C and D are the worm one row up plus one voxel below it (left / right end): on the path
    # between them, removing C's voxel first gives the raised worm, a map body moved by one row
    worm = B.named_body("worm")
    up = np.roll(worm, -1, axis=0)
    c, d = up.copy(), up.copy()
    c[4, 0], d[4, 4] = 1, 1
    elites = np.stack([worm, c, d])
    raw_hits = 0
    for seed in range(12):
        path = [x for _, x in B.transition(c, d, np.random.default_rng(seed), B.MIN_ACTUATORS)]
        raw_hits += any(np.array_equal(x, up) for x in path)
        u = unseen_bodies(elites, np.zeros(3), 3, np.random.default_rng(seed))
        assert not any(np.array_equal(B.shift_bottom_left(x), worm) for x in u.bodies)
    assert raw_hits > 0  # the case arises: the raised worm is on some of these paths


def test_intermediate_bodies_obey_the_maps_actuator_rule():
    # biped -> a body whose actuators all go: on the way, bodies with one actuator are skipped
    a = B.named_body("biped")
    b = np.where(a > 0, 1, 0).astype(np.int8)
    b[-1, 0] = 3
    b[-1, -1] = 3
    u = unseen_bodies(np.stack([a, b]), np.zeros(2), 1, np.random.default_rng(0))
    assert len(u.bodies) > 0
    assert all(B.n_active(x) >= B.MIN_ACTUATORS for x in u.bodies)


def test_transition_steps_count_changed_cells():
    a, b = B.named_body("biped"), B.named_body("block")
    steps = [s for s, _ in B.transition(a, b, np.random.default_rng(1), B.MIN_ACTUATORS)]
    assert steps == sorted(steps) and len(set(steps)) == len(steps)
    assert steps[0] == 0 and steps[-1] == B.hamming(a, b)
    for s, body in B.transition(a, b, np.random.default_rng(1)):
        assert B.hamming(a, body) == s  # each differing cell changes once, to b's material
    u = unseen_bodies(np.stack([a, b]), np.zeros(2), 1, np.random.default_rng(1))
    assert np.all(u.step >= 1) and np.all(u.step < B.hamming(a, b))


def test_too_small_map():
    with pytest.raises(ValueError, match="at least 2 elites"):
        unseen_bodies(np.stack([B.named_body("worm")]), np.zeros(1), 3, np.random.default_rng(0))


@pytest.mark.full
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
