"""A real `morphdistill serve` on a free local port over tiny real runs (a smoke map, a student
distilled from it, a folder of controller files), and headless Chromium to look at it."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

MAP_ARGS = ["--preset", "smoke", "--generations", "2", "--max-decisions", "5", "--seed", "3"]
DISTILL_ARGS = [
    *("--teachers", "best:3", "--preset", "smoke", "--steps", "10", "--val-every", "5"),
    *("--checkpoint-every", "10", "--episodes", "1", "--max-decisions", "5"),
]


@dataclass
class Runs:
    """The served folders: MAP (explore), DIST (its student), CTRLS (controller files)."""

    map: Path
    dist: Path
    ctrls: Path


@pytest.fixture(scope="session")
def serve_runs(tmp_path_factory) -> Runs:
    """A 2-generation smoke map with its report, a 10-step student and one controller file
    beside a file that is not one, all made by the CLI."""
    from morphdistill.cli import main
    from morphdistill.controllers import init_params, save_controller

    root = tmp_path_factory.mktemp("serve")
    runs = Runs(root / "map", root / "dist", root / "ctrls")
    assert main(["explore", *MAP_ARGS, "--no-progress", "--out", str(runs.map)]) == 0
    assert main(["report", str(runs.map), "--gifs", "0"]) == 0
    dist = ["distill", "--map", str(runs.map), *DISTILL_ARGS, "--no-progress"]
    assert main([*dist, "--out", str(runs.dist)]) == 0
    runs.ctrls.mkdir()
    save_controller(
        runs.ctrls / "ctrl.npz", "global_fc", init_params("global_fc", np.random.default_rng(11))
    )
    # a transformer: the slowest controller per decision (the client-goes-away test needs time)
    save_controller(
        runs.ctrls / "tx.npz", "global_tx", init_params("global_tx", np.random.default_rng(12))
    )
    (runs.ctrls / "broken.npz").write_bytes(b"not a controller")
    return runs


@pytest.fixture
def evaluate_fitness(capsys):
    """`morphdistill evaluate --repeats 1`'s fitness of one body, through the CLI."""
    from morphdistill.cli import main

    def run(body: str, controller: str, seed: int, decisions: int) -> float:
        capsys.readouterr()
        args = ["evaluate", "--body", body, "--controller", controller, "--repeats", "1"]
        args += ["--seed", str(seed), "--max-decisions", str(decisions), "--json"]
        assert main(args) == 0
        return json.loads(capsys.readouterr().out)["results"][0]["fitness"]

    return run


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def request(url: str, payload: dict | None = None, headers: dict | None = None, timeout=60):
    """(status, JSON answer) of a GET, or of a POST of `payload`."""
    data = None if payload is None else json.dumps(payload).encode()
    req = urllib.request.Request(url, data=data, headers=headers or {})
    if data is not None:
        req.add_header("Content-Type", "application/json")
    try:
        with urllib.request.urlopen(req, timeout=timeout) as res:
            return res.status, json.loads(res.read())
    except urllib.error.HTTPError as exc:
        body = exc.read()
        try:
            return exc.code, json.loads(body)
        except ValueError:
            return exc.code, {"raw": body.decode(errors="replace")}


@dataclass
class Server:
    url: str
    proc: subprocess.Popen
    runs: Runs

    def get(self, path: str, **kw):
        return request(self.url + path, **kw)

    def post(self, path: str, payload: dict, **kw):
        return request(self.url + path, payload, **kw)


@pytest.fixture(scope="session")
def server(serve_runs: Runs):
    """`morphdistill serve MAP DIST CTRLS --port P --workers 2`, its workers warmed up."""
    port = free_port()
    cmd = [sys.executable, "-m", "morphdistill", "serve"]
    cmd += [str(serve_runs.dist), str(serve_runs.ctrls), "--port", str(port), "--workers", "2"]
    env = {**os.environ, "MORPHDISTILL_TRACEBACK": "1"}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)
    srv = Server(f"http://127.0.0.1:{port}", proc, serve_runs)
    deadline = time.monotonic() + 180
    try:
        while True:
            if proc.poll() is not None:
                raise AssertionError(f"serve exited {proc.returncode}: {proc.stdout.read()!r}")
            try:
                status, doc = srv.get("/api/status", timeout=5)
                if status == 200 and doc["idle"] == doc["workers"]:
                    break
            except OSError:
                pass
            if time.monotonic() > deadline:
                raise AssertionError("serve did not get ready in 180 s")
            time.sleep(0.2)
        yield srv
    finally:
        proc.send_signal(signal.SIGINT)  # uvicorn's graceful stop: the pool closes its workers
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def launch_chromium(playwright):
    """System Chromium through playwright, as `morphdistill.report.browser` drives it; skipped
    with the reason where there is none."""
    from morphdistill.report.browser import CHROMIUM_FLAGS, find_chromium

    exe = find_chromium()
    if exe is None:
        pytest.skip("no Chromium found: run scripts/install-chromium or set MORPHDISTILL_CHROMIUM")
    return playwright.chromium.launch(executable_path=exe, args=list(CHROMIUM_FLAGS))


@pytest.fixture(scope="module")
def chromium():
    """One headless Chromium for a test module (closed before other modules run asyncio)."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed: pip install -e '.[dev]' (make setup)")
    with sync_playwright() as p:
        browser = launch_chromium(p)
        try:
            yield browser
        finally:
            browser.close()


@dataclass
class Tab:
    """A page and everything it reported: console errors, page errors, failed requests, and
    the API calls it made."""

    page: object
    errors: list
    calls: list


@pytest.fixture
def tab(chromium, server):
    page = chromium.new_page(viewport={"width": 1200, "height": 1000})
    page.set_default_timeout(60_000)
    seen = Tab(page, [], [])
    page.on("console", lambda m: seen.errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: seen.errors.append(f"page error: {e}"))
    page.on("requestfailed", lambda r: seen.errors.append(f"request failed: {r.url}"))
    page.on("request", lambda r: seen.calls.append(r.url) if "/api/" in r.url else None)
    try:
        yield seen
    finally:
        page.close()
