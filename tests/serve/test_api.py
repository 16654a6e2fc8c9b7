"""The JSON API of a real `morphdistill serve`: what it serves, bad requests, requests at once."""

from __future__ import annotations

import json
import socket
import time
from concurrent.futures import ThreadPoolExecutor

import pytest


def test_catalog_lists_the_given_folders_and_the_students_map(server):
    status, cat = server.get("/api/catalog")
    assert status == 200
    runs = {r["name"]: r for r in cat["runs"]}
    assert runs["dist"]["type"] == "student"
    assert runs["map"]["type"] == "map"  # brought along by the student's config
    assert runs["map"]["students"] == ["dist"] and runs["map"]["report"] is True
    assert runs["ctrls"]["type"] == "controllers"
    assert "cannot read controller file" in runs["ctrls"]["skipped"]["broken.npz"]
    ids = {c["id"] for c in cat["controllers"]}
    assert {"random", "dist:student", "map:closest", "ctrls:file:ctrl.npz"} <= ids
    assert [t["max_decisions"] for t in cat["tasks"]] == [100, 100]


def test_body_check_answers_validity_descriptors_and_the_closest_elite(server):
    status, doc = server.post("/api/body", {"body": "...../...../...../33333/33333"})
    assert status == 200
    assert (doc["valid"], doc["voxels"], doc["active"]) == (True, 10, 10)
    assert set(doc["closest"]) == {"map"} and doc["closest"]["map"]["distance"] >= 0
    status, doc = server.post("/api/body", {"body": [[3, 0, 0, 0, 3]] + [[0] * 5] * 4})
    assert status == 200
    assert doc["valid"] is False and doc["reason"].startswith("not connected")
    assert (doc["voxels"], doc["active"]) == (2, 2)
    status, doc = server.post("/api/body", {"body": "...../...../...../11111/22222"})
    assert doc["valid"] is False and doc["reason"].startswith("too few actuators")


def test_an_episode_returns_evaluates_fitness_and_the_frames(server, evaluate_fitness):
    status, ep = server.post(
        "/api/episode", {"body": "worm", "controller": "random", "seed": 9, "decisions": 15}
    )
    assert status == 200, ep
    assert ep["fitness"] == evaluate_fitness("worm", "random", 9, 15)
    assert ep["decisions"] == 15 and ep["sim_steps"] == 75
    assert len(ep["frames"]) == 16  # each decision's positions and the last
    n_points = len(ep["frames"][0][0])
    assert all(len(f) == 2 and len(f[0]) == len(f[1]) == n_points for f in ep["frames"])
    assert len(ep["voxels"]) == 10 and ep["ground_y"] == 0.1
    assert max(max(v[:4]) for v in ep["voxels"]) == n_points - 1


BAD = [
    ({"controller": "nope:student"}, 404, "unknown run 'nope'; this server serves: "),
    ({"controller": "../map:closest"}, 400, "names a path"),
    ({"controller": "/etc/passwd"}, 400, "names a path"),
    ({"controller": "ctrls:file:../../etc/x.npz"}, 400, "names a path"),
    ({"controller": "ctrls:file:broken.npz"}, 404, "has no controller file 'broken.npz'"),
    ({"controller": "map:elite:1,1"}, 404, "no elite in cell (1, 1)"),
    ({"controller": "dist:closest"}, 404, "offers dist:student"),
    ({"decisions": 10**9}, 422, "decisions must be in [1, 100] (walker-v1's limit); got 10000"),
    ({"decisions": 0}, 422, "decisions must be in [1, 100]"),
    ({"decisions": "5"}, 422, "decisions must be an integer"),
    ({"seed": -1}, 422, "seed must be in [0, 4294967295]"),
    ({"seed": True}, 422, "seed must be an integer"),
    ({"task": "swimmer"}, 422, "unknown task 'swimmer'"),
    ({"body": "3..../...../...../...../....3"}, 422, "invalid body: not connected"),
    ({"body": "33333/33333"}, 422, "invalid body: body text must be 5 rows"),
    ({"body": [[9] * 5] * 5}, 422, "invalid body: material out of range: [9]"),
    ({"steps": 5}, 422, "steps: Extra inputs are not permitted"),
]


@pytest.mark.parametrize(("change", "status", "message"), BAD)
def test_bad_episode_requests_are_refused_with_the_reason(server, change, status, message):
    before = server.get("/api/status")[1]["jobs"]
    got, doc = server.post("/api/episode", {"body": "biped", "controller": "random", **change})
    assert got == status, doc
    assert message in doc["error"]
    assert server.get("/api/status")[1]["jobs"] == before  # nothing was simulated


def test_names_in_urls_and_hosts_are_checked(server):
    assert server.get("/api/map/nope") == (
        404,
        {"error": "unknown run 'nope'; this server serves: dist, map, ctrls"},
    )
    status, doc = server.get("/api/map/..%2F..%2Fetc")
    assert status == 404
    status, doc = server.get("/api/map/.hidden")
    assert status == 400 and "names a path" in doc["error"]
    status, doc = server.get("/api/map/dist")
    assert status == 404 and "not a map run" in doc["error"]
    status, doc = server.get("/api/status", headers={"Host": "attacker.example"})
    assert status == 400  # loopback only: no DNS rebinding
    status, doc = server.post("/api/body", {"body": "x" * 70_000})
    assert status == 413


def test_two_requests_at_once_both_finish_with_their_own_episode(server):
    reqs = [
        {"body": "block", "controller": "dist:student", "seed": 1, "decisions": 60},
        {"body": "triped", "controller": "ctrls:file:ctrl.npz", "seed": 2, "decisions": 60},
    ]
    alone = [server.post("/api/episode", r) for r in reqs]
    before = server.get("/api/status")[1]
    with ThreadPoolExecutor(2) as pool:
        together = list(pool.map(lambda r: server.post("/api/episode", r), reqs))
    assert [s for s, _ in together] == [200, 200]
    for (_, a), (_, b) in zip(alone, together, strict=True):
        assert a["fitness"] == b["fitness"] and a["frames"] == b["frames"]
    after = server.get("/api/status")[1]
    assert after["jobs"] == before["jobs"] + 2
    assert after["replaced"] == before["replaced"] and after["pids"] == before["pids"]
    assert after["busy"] == 0 and after["idle"] == 2


def test_a_request_whose_client_goes_away_frees_its_worker(server):
    # a transformer on BridgeWalker's whole 100 decisions: about a second of work
    slow = {"body": "block", "controller": "ctrls:file:tx.npz", "task": "bridgewalker"}
    before = server.get("/api/status")[1]
    body = json.dumps(slow).encode()
    port = int(server.url.rsplit(":", 1)[1])
    with socket.create_connection(("127.0.0.1", port)) as s:
        s.sendall(
            b"POST /api/episode HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json"
            + f"\r\nContent-Length: {len(body)}\r\n\r\n".encode()
            + body
        )
        time.sleep(0.05)  # the episode has started; the client leaves
    deadline = time.monotonic() + 60
    while True:
        now = server.get("/api/status")[1]
        if now["replaced"] > before["replaced"]:
            break
        assert now["jobs"] == before["jobs"], "the episode ran to its end: nobody stopped it"
        assert time.monotonic() < deadline
        time.sleep(0.05)
    assert now["busy"] == 0 and set(now["pids"]) != set(before["pids"])  # killed, replaced
