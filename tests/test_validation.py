"""Issue 11: every bad input is one clear line (exit 2) with nothing written; every write is safe.

The issue's examples, each pinned by its message, plus the validation layer's own pieces.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest

from morphdistill import validation as V
from morphdistill.cli import main
from morphdistill.controllers import ControllerFileError, load_controller, save_controller
from morphdistill.search.config import ConfigError, ExploreConfig, load_config

# ---- helpers ------------------------------------------------------------------------------------


def run_cli(capsys, argv) -> tuple[int, str]:
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err.strip()
    return code, err


def assert_one_line(code: int, err: str, pattern: str) -> None:
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    assert re.search(pattern, err), err


def fake_eval(task, bodies, params, *, kind, repeats, seed, executor=None, **kw):
    """Deterministic per seed, no simulator: fitness from the body and the first weights."""
    from types import SimpleNamespace

    bodies, params = np.asarray(bodies), np.asarray(params)
    rng = np.random.default_rng(seed)
    base = (bodies == 3).sum(axis=(1, 2)) * 0.01 + np.tanh(params[:, :4].sum(axis=1)) * 0.1
    returns = base[:, None] + rng.normal(0, 0.01, size=(len(bodies), repeats))
    return SimpleNamespace(
        returns=returns,
        fitness=returns.mean(axis=1),
        errors=[None] * len(bodies),
        env_steps=len(bodies) * repeats,
    )


@pytest.fixture
def small_params(monkeypatch):
    """12-weight controllers: the searchers do not care how many (no torch, no simulator)."""
    import morphdistill.search.afpo as af  # imported first: it binds the real one, then patched
    import morphdistill.search.map_elites as me

    def small(kind):
        return lambda rng: rng.normal(size=12)

    monkeypatch.setattr(me, "default_init_params", small)
    monkeypatch.setattr(af, "default_init_params", small)


CFG = dict(task="walker", repeats=1, max_decisions=5, seed=3, checkpoint_every=1)


# ---- the pieces ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("parse", "text", "value"),
    [
        (V.positive_int, "3", 3),
        (V.nonneg_int, "0", 0),
        (V.seed, "4294967295", 2**32 - 1),
        (V.probability, "0.25", 0.25),
        (V.positive_float, "1e-3", 1e-3),
        (V.int_range(1, 100), "100", 100),
        (V.backend, "engine", "engine"),
    ],
)
def test_validators_accept(parse, text, value):
    assert parse(text) == value


@pytest.mark.parametrize(
    ("parse", "text", "message"),
    [
        (V.positive_int, "0", r"must be >= 1; got '0'"),
        (V.positive_int, "1.5", r"must be an integer; got '1.5'"),
        (V.positive_int, "true", r"must be an integer; got 'true'"),
        (V.nonneg_int, "-1", r"must be >= 0; got '-1'"),
        (V.seed, "-1", r"must be in \[0, 4294967295\]; got '-1'"),
        (V.seed, "4294967296", r"must be in \[0, 4294967295\]"),
        (V.probability, "1.5", r"must be in \[0.0, 1.0\]; got '1.5'"),
        (V.probability, "nan", r"must be a finite number; got 'nan'"),
        (V.positive_float, "0", r"must be > 0.0; got '0'"),
        (V.positive_float, "inf", r"must be a finite number"),
        (V.int_range(1, 100), "-5", r"must be in \[1, 100\]; got '-5'"),
        (V.backend, "physx", r"unknown backend 'physx'; known: evogym, engine"),
    ],
)
def test_validators_reject_with_the_expected_and_the_actual(parse, text, message):
    with pytest.raises(argparse.ArgumentTypeError, match=message):
        parse(text)


def test_known_names_agree_with_the_packages():
    from morphdistill.controllers import KINDS
    from morphdistill.evaluation.executors import DEFAULT_CONNECT_TIMEOUT, EXECUTORS
    from morphdistill.sim import BACKENDS, DEFAULT_BACKEND

    assert V.BACKENDS == BACKENDS and V.DEFAULT_BACKEND == DEFAULT_BACKEND
    assert V.EXECUTORS == EXECUTORS and set(V.CONTROLLERS) == set(KINDS)
    assert V.DEFAULT_CONNECT_TIMEOUT == DEFAULT_CONNECT_TIMEOUT


def test_coerce_fields_a_bool_is_not_an_int():
    with pytest.raises(ConfigError, match="repeats must be int; got True"):
        V.coerce_fields(ExploreConfig, {"repeats": True}, "f.toml", ConfigError)
    with pytest.raises(ConfigError, match="sigma must be float; got False"):
        V.coerce_fields(ExploreConfig, {"sigma": False}, "f.toml", ConfigError)
    with pytest.raises(ConfigError, match="sigma must be a finite number; got nan"):
        V.coerce_fields(ExploreConfig, {"sigma": float("nan")}, "f.toml", ConfigError)
    assert V.coerce_fields(ExploreConfig, {"sigma": 1}, "f.toml", ConfigError) == {"sigma": 1.0}


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"backend": "physx"}, "unknown backend 'physx'; known: evogym, engine"),
        ({"controller": "lstm"}, "unknown controller 'lstm'"),
        ({"seed": -1}, r"seed must be in \[0, 4294967295\]; got -1"),
        ({"body_mutation_prob": 1.5}, r"body_mutation_prob must be in \[0.0, 1.0\]; got 1.5"),
        ({"batch_size": 0}, "batch_size must be >= 1; got 0"),
        ({"sigma": -0.1}, "sigma must be >= 0.0; got -0.1"),
    ],
)
def test_config_ranges_and_names(overrides, message):
    with pytest.raises(ConfigError, match=message):
        load_config(ExploreConfig, "smoke", None, overrides)


# ---- the examples -----------------------------------------------------------------------


def test_explore_unknown_backend_exits_2_and_writes_nothing(tmp_path, capsys):
    code, err = run_cli(capsys, ["explore", "--backend", "physx", "--out", tmp_path / "r"])
    assert_one_line(code, err, r"--backend: unknown backend 'physx'; known: evogym, engine")
    assert not (tmp_path / "r").exists()


def test_backend_help_names_the_real_default(capsys):
    from morphdistill.cli import build_parser

    sub = build_parser()._subparsers._group_actions[0].choices  # type: ignore[union-attr]
    for cmd in ("explore", "evolve", "evaluate", "render", "distill", "unseen"):
        text = " ".join(sub[cmd].format_help().split())
        assert f"(default {V.DEFAULT_BACKEND})" in text or f"else {V.DEFAULT_BACKEND}" in text, cmd
        assert "evogym (default)" not in text, cmd


def test_toml_bool_for_an_int_key_exits_2_and_writes_nothing(tmp_path, capsys):
    (tmp_path / "c.toml").write_text("repeats = true\n")
    argv = [
        "explore",
        "--preset",
        "smoke",
        "--config",
        tmp_path / "c.toml",
        "--out",
        tmp_path / "r",
    ]
    code, err = run_cli(capsys, argv)
    assert_one_line(code, err, r"c\.toml: repeats must be int; got True")
    assert not (tmp_path / "r").exists()


def _real_controller(path: Path) -> Path:
    from morphdistill.controllers import init_params

    return save_controller(path, "global_fc", init_params("global_fc", np.random.default_rng(0)))


def _bad_controllers(d: Path) -> dict[str, tuple[Path, str]]:
    good = _real_controller(d / "good.npz")
    raw = good.read_bytes()
    files = {}

    def put(name: str, data: bytes, message: str) -> None:
        p = d / name
        p.write_bytes(data)
        files[name] = (p, message)

    put("empty.npz", b"", r"empty \(0 bytes\)")
    np.save(d / "arr.npy", np.zeros(7289))
    files["arr.npy"] = (d / "arr.npy", r"bare \.npy array")
    put("text.npz", b"kind = global_fc\nparams = 1 2 3\n", r"not a \.npz \(zip\) file")
    put("truncated.npz", raw[: len(raw) // 2], "truncated or corrupt")
    # a compressed file whose deflate stream is damaged (zip structure intact)
    comp = d / "comp.npz"
    np.savez_compressed(comp, kind=np.array("global_fc"), params=np.ones(7289), meta=np.array("{}"))
    blob = bytearray(comp.read_bytes())
    with zipfile.ZipFile(comp) as z:
        info = z.getinfo("params.npy")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 8
    for i in range(start, start + 64):
        blob[i] ^= 0xFF
    put("badzlib.npz", bytes(blob), "truncated or corrupt")
    for name, value in (("nan.npz", np.nan), ("inf.npz", np.inf)):
        params = np.zeros(7289)
        params[5] = value
        np.savez(d / name, kind=np.array("global_fc"), params=params, meta=np.array("{}"))
        files[name] = (d / name, "1 of 7289 parameters are NaN or infinite")
    (d / "folder.npz").mkdir()
    files["folder.npz"] = (d / "folder.npz", "it is a folder")
    return files


def test_unreadable_controller_files_are_one_line_everywhere(tmp_path, capsys):
    files = _bad_controllers(tmp_path)
    for name, (path, message) in files.items():
        with pytest.raises(ControllerFileError, match=message):
            load_controller(path)
        for argv in (
            ["evaluate", "--body", "worm", "--controller", path],
            ["render", "--body", "worm", "--controller", path, "--out", tmp_path / "k.gif"],
            ["evolve", "--body", "worm", "--init-params", path, "--out", tmp_path / "run"],
        ):
            code, err = run_cli(capsys, argv)
            assert_one_line(code, err, re.escape(str(path)) + ".*" + message)
            assert "pickled" not in err, (name, err)
        assert not (tmp_path / "k.gif").exists() and not (tmp_path / "run").exists()


def test_render_bad_fps_over_an_existing_gif_leaves_it_intact(tmp_path, capsys):
    gif = tmp_path / "k.gif"
    gif.write_bytes(b"GIF89a previous content")
    code, err = run_cli(capsys, ["render", "--body", "worm", "--fps", "-5", "--out", gif])
    assert_one_line(code, err, r"--fps must be in \[1, 100\]; got '-5'")
    assert gif.read_bytes() == b"GIF89a previous content"


def test_save_gif_is_atomic(tmp_path, monkeypatch):
    import imageio.v3 as iio

    from morphdistill.bodies import resolve_body
    from morphdistill.report.gif import save_gif

    body = resolve_body("worm")
    # (T, 2, N) point positions; N = 64 covers every corner index of a 5x5 body
    pts = np.random.default_rng(0).uniform(0.2, 0.6, size=(3, 2, 64))
    gif = tmp_path / "k.gif"
    save_gif(gif, body, pts, fps=10)
    first = gif.read_bytes()
    assert iio.imread(gif).shape[0] == 3
    with pytest.raises(ValueError, match="fps must be"):
        save_gif(gif, body, pts, fps=-5)
    import morphdistill.fileio as fileio

    def no_space(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(fileio.os, "fsync", no_space)
    with pytest.raises(OSError, match="No space left"):
        save_gif(gif, body, pts[:2], fps=10)
    assert gif.read_bytes() == first  # the previous GIF, whole
    assert [p.name for p in tmp_path.iterdir()] == ["k.gif"]  # no temp file left


def test_dask_address_that_refuses_is_one_line(tmp_path, capsys):
    pytest.importorskip("distributed")
    argv = ["evaluate", "--body", "worm", "--executor", "dask", "--address", "tcp://127.0.0.1:1"]
    code, err = run_cli(capsys, [*argv, "--connect-timeout", "1", "--max-decisions", "1"])
    assert_one_line(
        code,
        err,
        r"cannot reach the Dask scheduler at --address tcp://127.0.0.1:1 within 1 s "
        r"\(--connect-timeout\): Connection refused",
    )
    argv = ["explore", "--preset", "smoke", "--executor", "dask", "--address", "tcp://127.0.0.1:1"]
    code, err = run_cli(capsys, [*argv, "--connect-timeout", "0.5", "--out", tmp_path / "r"])
    assert_one_line(code, err, r"cannot reach the Dask scheduler .* within 0.5 s")
    assert not (tmp_path / "r").exists()  # nothing written: the connection is tried first
    from morphdistill.evaluation.executors import DEFAULT_CONNECT_TIMEOUT

    assert DEFAULT_CONNECT_TIMEOUT == 10.0  # the CLI default, named in --help


def test_executor_failure_mid_run_keeps_the_run_resumable(tmp_path, small_params):
    from morphdistill.evaluation.executors import ExecutorError
    from morphdistill.search.checkpoint import list_checkpoints
    from morphdistill.search.runner import RunError, run_search

    cfg = ExploreConfig(generations=5, **{**CFG, "checkpoint_every": 4})
    run_search("explore", tmp_path / "a", cfg, evaluate_fn=fake_eval, progress=False, plots=False)
    calls = {"n": 0}

    def lost_at_gen_3(*a, **kw):
        calls["n"] += 1
        if calls["n"] == 3:
            raise ExecutorError("lost the Dask scheduler at tcp://x:1 (client closed)")
        return fake_eval(*a, **kw)

    with pytest.raises(RunError, match=r"lost the Dask scheduler.*kept at generation 2.*--resume"):
        run_search(
            "explore", tmp_path / "b", cfg, evaluate_fn=lost_at_gen_3, progress=False, plots=False
        )
    assert [g for g, _ in list_checkpoints(tmp_path / "b" / "checkpoints")] == [2]
    run_search(
        "explore", tmp_path / "b", resume=True, evaluate_fn=fake_eval, progress=False, plots=False
    )
    a = (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()
    b = (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()

    def drop(lines):
        return [{k: v for k, v in json.loads(x).items() if k != "wall_time"} for x in lines]

    assert drop(a) == drop(b)  # the resumed run is the uninterrupted one


@pytest.mark.dask
def test_dask_scheduler_lost_mid_run_is_an_executor_error():
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    from morphdistill.evaluation.executors import ExecutorError, make_executor

    cluster = LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    )
    ex = make_executor("dask", address=cluster.scheduler_address, connect_timeout=1)
    try:
        out = ex.run(abs, [-1, -2])
        assert [o.value for o in out] == [1, 2]
        cluster.scale(0)  # the scheduler stays, its only worker leaves (an ended cluster job)
        with pytest.raises(ExecutorError, match="has had no workers for 1 s"):
            ex.run(abs, [-3])
        cluster.scale(1)
        cluster.wait_for_workers(1, timeout=30)
        assert ex.run(abs, [-5])[0].value == 5
        cluster.close()
        with pytest.raises(ExecutorError, match="lost the Dask scheduler"):
            ex.run(abs, [-3, -4])
    finally:
        ex.close()
        cluster.close()


def test_wrong_shape_checkpoint_is_quarantined_and_the_previous_one_used(
    tmp_path, small_params, caplog
):
    from morphdistill.search.checkpoint import list_checkpoints, read_checkpoint
    from morphdistill.search.runner import run_search

    cfg = ExploreConfig(generations=3, **CFG)
    full, run = tmp_path / "full", tmp_path / "run"
    run_search("explore", full, cfg, evaluate_fn=fake_eval, progress=False, plots=False)
    run_search("explore", run, cfg, stop_after=2, evaluate_fn=fake_eval, progress=False)
    newest = run / "checkpoints" / "ckpt-00000002.npz"
    state, _ = read_checkpoint(newest)
    # a readable zip with arrays of the wrong shape: params one weight short
    with zipfile.ZipFile(newest) as z:
        members = {n[:-4]: np.load(z.open(n)) for n in z.namelist()}
    members["params"] = members["params"][:, :-1]
    np.savez(newest, **members)
    read_checkpoint(newest)  # reads fine
    with caplog.at_level("ERROR", logger="morphdistill.search"):
        res = run_search("explore", run, resume=True, evaluate_fn=fake_eval, progress=False)
    assert res.generation == 3
    text = caplog.text
    assert re.search(r"ckpt-00000002\.npz does not fit this run .*params has shape", text)
    assert (run / "checkpoints" / "ckpt-00000002.npz.corrupt").exists()
    assert [g for g, _ in list_checkpoints(run / "checkpoints")][-1] == 3
    sa, _ = read_checkpoint(full / "checkpoints" / "ckpt-00000003.npz")
    sb, _ = read_checkpoint(run / "checkpoints" / "ckpt-00000003.npz")
    assert sa["rng"] == sb["rng"] and np.array_equal(sa["params"], sb["params"])
    assert state["params"].shape[1] == 12


def test_write_error_is_one_line_and_the_old_file_survives(tmp_path, small_params, capsys):
    import morphdistill.fileio as fileio
    from morphdistill.search.runner import run_search

    run = tmp_path / "run"
    run_search(
        "explore", run, ExploreConfig(generations=1, **CFG), evaluate_fn=fake_eval, plots=False
    )
    out = tmp_path / "a.csv"
    assert main(["archive", "export", str(run), "-o", str(out)]) == 0
    before = out.read_bytes()
    real_fsync = fileio.os.fsync
    try:
        for code_ in (errno.ENOSPC, errno.EROFS, errno.EACCES):

            def fail(fd, code_=code_):
                raise OSError(code_, os.strerror(code_))

            fileio.os.fsync = fail
            capsys.readouterr()
            code, err = run_cli(capsys, ["archive", "export", run, "-o", out])
            assert_one_line(code, err, re.escape(os.strerror(code_)))
            assert out.read_bytes() == before
    finally:
        fileio.os.fsync = real_fsync
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "run"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["explore", "--preset", "smoke", "--out", "{f}"], r"--out .*f\.txt: expected a folder"),
        (["explore", "--preset", "smoke", "--out", "{f}/sub"], r"f\.txt is a file, not a folder"),
        (["explore", "--resume", "{f}"], r"is a file; a run folder was expected"),
        (["explore", "--preset", "smoke", "--config", "{d}", "--out", "{d}/r"], "it is a folder"),
        (
            ["render", "--body", "worm", "--out", "{d}"],
            r"--out .*: expected a file; it is a folder",
        ),
        (["render", "--body", "worm", "--out", "{d}/k.png"], r"expected a file ending in \.gif"),
        (["evaluate", "--body", "worm", "--controller", "{d}"], "it is a folder"),
        (
            ["evaluate", "--body", "worm", "--workers", "0"],
            r"--workers must be in \[1, 1024\]; got '0'",
        ),
        (
            ["evaluate", "--body", "worm", "--timeout", "-1"],
            r"--timeout must be in \[1.0, 86400.0\]",
        ),
        (["evaluate", "--body", "worm", "--connect-timeout", "nan"], "must be a finite number"),
        (["evaluate", "--body", "worm", "--seed", "-1"], r"--seed must be in \[0, 4294967295\]"),
        (
            ["evaluate", "--body", "worm", "--max-decisions", "-1"],
            r"--max-decisions must be in \[0, 100\]",
        ),
        (["evaluate", "--body", "worm", "--executor", "mpi"], "invalid choice: 'mpi'"),
        (["explore", "--repeats", "true", "--out", "{d}/r"], r"--repeats must be an integer"),
        (
            ["explore", "--generations", "0", "--out", "{d}/r"],
            r"--generations must be in \[1, 1000000\]",
        ),
        (["evolve", "--n-random", "-1", "--out", "{d}/r"], r"--n-random must be in \[0, 4096\]"),
        (["unseen", "--map", "{d}/no", "--student", "{d}", "--out", "{d}/u"], "no such run"),
        (["unseen", "--map", "{f}", "--student", "{f}", "--out", "{d}/u"], "it is a file"),
        (["report", "{f}"], "must be a run folder; it is a file"),
        (["assess", "{f}"], "it is a file"),
        (["distill", "--resume", "{f}"], "it is a file"),
        (
            ["distill", "--map", "{d}", "--steps", "-3", "--out", "{d}/r"],
            r"--steps must be in \[1, 100000000\]",
        ),
        (["explore", "--bogus"], "unrecognized arguments: --bogus"),
        (["archive", "show", "{d}", "--top", "0"], r"--top must be in \[1, 1000000\]"),
    ],
)
def test_bad_options_paths_and_kinds(tmp_path, capsys, argv, message):
    f = tmp_path / "f.txt"
    f.write_text("x")
    before = sorted(p.name for p in tmp_path.iterdir())
    argv = [a.replace("{d}", str(tmp_path)).replace("{f}", str(f)) for a in argv]
    code, err = run_cli(capsys, argv)
    assert_one_line(code, err, message)
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


def test_a_run_of_another_kind_says_so(tmp_path, small_params, capsys):
    from morphdistill.search.runner import run_search

    run = tmp_path / "map"
    run_search(
        "explore", run, ExploreConfig(generations=1, **CFG), evaluate_fn=fake_eval, plots=False
    )
    listing = sorted(p.name for p in run.iterdir())
    for argv, message in (
        (["evolve", "--resume", run], r"is a `explore` run; resume it with `morphdistill explore"),
        (["distill", "--resume", run], "'explore' run, not a distillation run"),
        (["assess", run], "'explore' run, not a distillation run"),
    ):
        code, err = run_cli(capsys, argv)
        assert_one_line(code, err, message)
    assert sorted(p.name for p in run.iterdir()) == listing


def test_progress_bars_follow_no_progress(capsys):
    from morphdistill.progress import progress, progress_bar

    with progress(False):
        bar = progress_bar(10, 2, "distill")
        bar.update(3)
        assert bar.n == 5 and type(bar).__name__ == "_NoBar"
    with progress(True):
        bar = progress_bar(10, 0, "distill")
        bar.update(10)
        bar.close()
    assert "distill" in capsys.readouterr().err  # a real tqdm bar on stderr
    from morphdistill.cli import build_parser

    sub = build_parser()._subparsers._group_actions[0].choices  # type: ignore[union-attr]
    for cmd in ("explore", "evolve", "distill"):
        assert "--no-progress" in sub[cmd].format_help(), cmd
