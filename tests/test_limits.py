"""Issue 21: every numeric option and config key has an upper bound, in one table
(`validation.LIMITS`), written in the option's --help and checked before anything is written."""

from __future__ import annotations

import argparse
import dataclasses
import re
import time
from pathlib import Path

import pytest

from morphdistill import validation as V
from morphdistill.cli import build_parser, main


def _parsers(parser: argparse.ArgumentParser, name: str = ""):
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _parsers(sub, f"{name} {sub_name}".strip())


def _compare_parser() -> argparse.ArgumentParser:
    from morphdistill.distill.compare import build_parser as compare_parser

    return compare_parser()


def _numeric_actions():
    for parser in (build_parser(), _compare_parser()):
        for name, p in _parsers(parser, parser.prog if parser.prog == "compare" else ""):
            for a in p._actions:
                if a.type is not None and a.type not in (str,) and hasattr(a.type, "bounds"):
                    yield name, a
                elif a.type in (int, float):
                    yield name, a


def test_every_numeric_option_has_an_upper_bound_in_its_help():
    seen = 0
    for name, action in _numeric_actions():
        seen += 1
        bounds = getattr(action.type, "bounds", None)
        assert bounds is not None, f"{name} {action.dest}: a plain {action.type} has no bound"
        kind, _lo, hi, _ = bounds
        assert hi is not None, f"{name} --{action.dest} has no upper bound"
        assert kind in ("int", "float")
        top = f"{hi:g}" if kind == "float" else f"{int(hi):,}"
        assert top in (action.help or "") or str(hi) in (action.help or ""), (name, action.help)
    assert seen > 50


CONFIGS = [
    ("explore", "morphdistill.search.config", "ExploreConfig"),
    ("evolve", "morphdistill.search.config", "EvolveConfig"),
    ("distill", "morphdistill.distill.config", "DistillConfig"),
    ("train-td3", "morphdistill.rl.config", "TD3Config"),
]


@pytest.mark.parametrize(("scope", "module", "name"), CONFIGS)
def test_every_numeric_config_key_has_an_upper_bound(scope, module, name):
    import importlib

    cls = getattr(importlib.import_module(module), name)
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        numeric = isinstance(default, int | float) and not isinstance(default, bool)
        numeric |= isinstance(default, tuple) and bool(default) and isinstance(default[0], int)
        if numeric:
            assert V.limit(scope, f.name) is not None, f"{name}.{f.name} has no upper bound"


def test_the_decision_bound_is_the_tasks_length():
    from morphdistill.sim.tasks import get_task

    assert {get_task(t).max_decisions for t in ("walker", "bridgewalker")} == {V.TASK_DECISIONS}


@pytest.mark.parametrize(
    ("scope", "module", "name", "key", "value"),
    [
        ("explore", "morphdistill.search.config", "ExploreConfig", "repeats", 10**17),
        ("explore", "morphdistill.search.config", "ExploreConfig", "max_decisions", 10**30),
        ("explore", "morphdistill.search.config", "ExploreConfig", "generations", 10**9),
        ("evolve", "morphdistill.search.config", "EvolveConfig", "population", 10**6),
        ("distill", "morphdistill.distill.config", "DistillConfig", "batch_size", 10**12),
        ("distill", "morphdistill.distill.config", "DistillConfig", "episodes", 10**40),
        ("distill", "morphdistill.distill.config", "DistillConfig", "lr", 1e300),
        ("train-td3", "morphdistill.rl.config", "TD3Config", "buffer_size", 10**12),
        ("train-td3", "morphdistill.rl.config", "TD3Config", "critic_hidden", (10**9,)),
    ],
)
def test_config_values_past_their_bound_are_errors(scope, module, name, key, value):
    import importlib

    mod = importlib.import_module(module)
    cls = getattr(mod, name)
    error = next(v for k, v in vars(mod).items() if k.endswith("Error") and k != "UsageError")
    with pytest.raises(error, match=rf"^{key} must be .*\(the most a real run needs\); got"):
        cls(**{key: value})


def test_one_generation_is_bounded_by_its_episodes():
    from morphdistill.search.config import ConfigError, ExploreConfig

    with pytest.raises(ConfigError, match=r"batch_size \+ n_random x repeats must be <= 200,000"):
        ExploreConfig(batch_size=4096, repeats=100)


def test_a_huge_integer_is_named_by_its_size():
    from morphdistill.search.config import ConfigError, ExploreConfig

    with pytest.raises(ConfigError, match=r"repeats must be <= 100 .*; got a 31-digit number$"):
        ExploreConfig(repeats=10**30)


def _one_line(capsys, argv) -> str:
    t0 = time.perf_counter()
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    assert time.perf_counter() - t0 < 30
    return err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["evaluate", "--body", "worm", "--repeats", "1" + "0" * 30], r"--repeats must be in"),
        (["evaluate", "--body", "worm", "--max-decisions", str(10**30)], r"in \[0, 100\]"),
        (["evaluate", "--body", "worm", "--timeout", "1e-300"], r"--timeout must be in \[1.0"),
        (["evaluate", "--body", "worm", "--workers", "1e9"], r"--workers must be an integer"),
        (["render", "--body", "worm", "--max-decisions", "101", "--out", "{d}/a.gif"], r"0, 100"),
        (["report", "{d}", "--gifs", "1000000"], r"--gifs must be in \[0, 100\]"),
        (["explore", "--repeats", "101", "--out", "{d}/r"], r"--repeats must be in \[1, 100\]"),
        (["distill", "--steps", str(10**20), "--out", "{d}/r"], r"--steps must be in \[1, "),
        (["train-td3", "--steps", str(10**20), "--out", "{d}/r"], r"--steps must be in \[1, "),
        (["study", "map", "--workers", "100000", "--out", "{d}/r"], r"--workers must be in"),
        (["unseen", "--map", "{d}", "--student", "{d}", "--pairs", "1e9", "--out", "{d}/r"], "pa"),
    ],
)
def test_huge_and_tiny_options_are_one_line_before_anything_is_written(
    capsys, tmp_path, argv, message
):
    err = _one_line(capsys, [a.replace("{d}", str(tmp_path)) for a in argv])
    assert re.search(message, err), err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("command", "text", "message"),
    [
        ("explore", "repeats = 100000000000000000\n", r"repeats must be <= 100"),
        ("explore", "max_decisions = 1000000000000000000000000000000\n", r"max_decisions must be"),
        ("evolve", "population = 1_000_000_000\n", r"population must be <= 4,096"),
        ("distill", "val_samples = 1e300\n", r"val_samples must be int"),
        ("distill", "batch_size = 1_000_000_000_000\n", r"batch_size must be <= 1,000,000"),
        ("train-td3", "buffer_size = 1_000_000_000_000\n", r"buffer_size must be <= 100,000,000"),
        ("train-td3", "critic_hidden = [1_000_000_000]\n", r"critic_hidden must be <= 65,536"),
    ],
)
def test_huge_toml_values_are_one_line_before_anything_is_written(
    capsys, tmp_path, command, text, message
):
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    argv = [command, "--config", cfg, "--out", tmp_path / "r"]
    if command == "distill":
        argv += ["--map", tmp_path]
    if command == "train-td3":
        argv += ["--body", "worm"]
    err = _one_line(capsys, argv)
    assert re.search(message, err), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]


@pytest.mark.parametrize("command", ["explore", "evolve", "distill", "train-td3"])
def test_a_non_utf8_toml_is_one_line_in_every_command(capsys, tmp_path, command):
    cfg = tmp_path / "c.toml"
    cfg.write_bytes("repeats = 1 # caf\xe9\n".encode("latin-1"))
    argv = [command, "--config", cfg, "--out", tmp_path / "r", "--map", tmp_path, "--body", "worm"]
    if command in ("explore",):
        argv = argv[:5]
    if command == "evolve":
        argv = [*argv[:5], "--body", "worm"]
    if command == "distill":
        argv = argv[:7]
    if command == "train-td3":
        argv = [*argv[:5], "--body", "worm"]
    err = _one_line(capsys, argv)
    assert re.search(r"c\.toml: not a text \(UTF-8\) TOML file; save it as UTF-8", err), err
    assert not (tmp_path / "r").exists()


def test_a_huge_dataset_is_refused_before_recording(monkeypatch, tmp_path):
    from morphdistill.validation import check_memory

    monkeypatch.setattr(V, "physical_memory", lambda: 2**30)
    with pytest.raises(V.UsageError, match=r"the dataset would need 2.0 GiB, more than .* 1.0 GiB"):
        check_memory(V.UsageError, "the dataset", 2 * 2**30, "record fewer episodes")
    assert Path(tmp_path).exists()


# ---- outputs never land on a run's files ---------------------------------------------------------


@pytest.fixture
def fake_run(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text('{"kind": "explore"}\n')
    return run


@pytest.mark.parametrize(
    "argv",
    [
        ["archive", "export", "{run}", "--format", "csv", "-o", "{run}/config.json"],
        ["archive", "export", "{run}", "-o", "{run}/checkpoints/x.csv"],
        ["report", "{run}", "--out", "{run}/other.html"],
        ["render", "--body", "worm", "--out", "{run}/a.gif"],
        ["plot-td3", "{run}", "--out", "{run}/fig.png"],
        ["explore", "--preset", "smoke", "--out", "{run}/inner"],
        ["distill", "--map", "{run}", "--out", "{run}/dist"],
        ["train-td3", "--body", "worm", "--out", "{run}/td3"],
    ],
)
def test_an_output_onto_a_run_file_or_into_a_run_folder_is_refused(capsys, fake_run, argv):
    before = sorted(p.name for p in fake_run.rglob("*"))
    err = _one_line(capsys, [a.replace("{run}", str(fake_run)) for a in argv])
    assert re.search(r"inside (the run's own|another run's) folder .*run \(it holds config", err)
    assert sorted(p.name for p in fake_run.rglob("*")) == before
    assert (fake_run / "config.json").read_text() == '{"kind": "explore"}\n'


def test_a_run_may_take_its_own_default_outputs(fake_run):
    V.check_new_file(fake_run / "archive.csv", "-o", own=[fake_run], own_files=["archive.csv"])
    V.check_new_file(fake_run / "report.html", "--out", own=[fake_run], own_files=["report.html"])
    with pytest.raises(V.UsageError, match=r"or leave --out out for RUN/report.html"):
        V.check_new_file(fake_run / "x.html", "--out", own=[fake_run], own_files=["report.html"])
