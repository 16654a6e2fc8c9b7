"""Property tests (hypothesis) of the CLI's input side (issue 11).

Generated argument lists, config files and controller files: every run exits 0 or 2, never with a
traceback; an exit 2 is one line on stderr and leaves every file as it was. Budgets are tiny (a
case either fails validation or finishes in well under a second), so the cases stay cheap.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from morphdistill.cli import main

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)


def _call(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # --help / --version only
            code = int(exc.code or 0)
    return code, out.getvalue(), err.getvalue()


def _tree(root: Path) -> dict[str, tuple[int, int]]:
    """Every file under root with its size and mtime (the run lock's file excepted)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for n in filenames + dirnames:
            p = Path(dirpath) / n
            if n == ".lock":
                continue
            if p.is_file():
                st_ = p.stat()
                out[str(p.relative_to(root))] = (st_.st_size, st_.st_mtime_ns)
            else:  # a folder's own mtime changes with its lock file: names only
                out[str(p.relative_to(root))] = (-1, 0)
    return out


def _check(root: Path, argv: list[str]) -> tuple[int, str]:
    before = _tree(root)
    code, _out, err = _call(argv)
    assert code in (0, 2), (argv, code, err)
    assert "Traceback" not in err and "internal error" not in err, (argv, err)
    if code == 2:
        assert len(err.strip().splitlines()) == 1, (argv, err)
        assert _tree(root) == before, argv  # nothing written on a usage error
    return code, err


@pytest.fixture(scope="module")
def ws():
    """A workspace: a file, an empty folder, a controller file, a tiny real explore run."""
    root = Path(tempfile.mkdtemp(prefix="mdfuzz-"))
    (root / "file.txt").write_text("not a run\n")
    (root / "empty").mkdir()
    from morphdistill.controllers import init_params, save_controller

    save_controller(root / "c.npz", "global_fc", init_params("global_fc", np.random.default_rng(1)))
    (root / "bad.toml").write_text("repeats = true\n")
    (root / "ok.toml").write_text("repeats = 1\nmax_decisions = 2\n")
    run = root / "map"
    code, _, err = _call(
        [
            "explore",
            "--preset",
            "smoke",
            "--generations",
            "1",
            "--max-decisions",
            "2",
            "--no-progress",
            "--out",
            str(run),
        ]
    )
    assert code == 0, err
    code, _, err = _call(
        [
            "distill",
            "--map",
            str(run),
            "--preset",
            "smoke",
            "--teachers",
            "best:2",
            "--steps",
            "2",
            "--episodes",
            "1",
            "--max-decisions",
            "2",
            "--out",
            str(root / "dist"),
        ]
    )
    assert code == 0, err
    yield root
    shutil.rmtree(root, ignore_errors=True)


# Huge and tiny numbers included (issue 21): past every bound of validation.LIMITS.
INTS = ["-2", "-1", "0", "x", "", "1.5", "true", "nan", "1e3", "0x10", "99999999999999999999"]
INTS += ["1" + "0" * 30, "-" + "9" * 40, "1e-300"]
FLOATS = ["-1", "0", "nan", "inf", "-inf", "x", "", "1e-300", "1e300", "5e-324"]
PATHS = ["{r}/file.txt", "{r}/empty", "{r}/missing", "{r}/file.txt/sub", "{r}/c.npz"]
RUNS = ["{r}/map", "{r}/dist"]
NEW = ["{r}/new{n}"]
BAD_OUT = ["{r}/file.txt", "{r}/file.txt/sub", "{r}/map", "{r}/dist"]


def o(flag: str, good: list[str], bad: list[str]) -> tuple[str, list[str], list[str]]:
    """An option with values that pass validation and keep a run tiny, and values that must not."""
    return flag, good, bad


COMMON_RUN = [
    o("--task", ["walker", "bridgewalker"], ["swimmer", "", "Walker-v9"]),
    o("--preset", ["smoke"], ["huge", ""]),
    o("--config", ["{r}/ok.toml"], ["{r}/bad.toml", "{r}/empty", "{r}/missing.toml", "{r}/c.npz"]),
    o("--generations", ["1", "2"], INTS),
    o("--seed", ["0", "7", "4294967295"], [*INTS, "4294967296"]),
    o("--repeats", ["1", "2"], INTS),
    o("--max-decisions", ["1", "2"], INTS),
    o("--checkpoint-every", ["1", "3"], INTS),
    o("--backend", ["engine", "evogym"], ["physx", "", "ENGINE"]),
    o("--executor", ["serial"], ["mpi", ""]),
    o("--workers", ["1", "2"], INTS),
    o("--connect-timeout", ["1", "0.5"], FLOATS),
    o("--out", NEW, BAD_OUT),
    o("--resume", ["{r}/map"], [*PATHS, "{r}/dist"]),
]
COMMANDS = {
    "explore": [*COMMON_RUN, o("--n-random", ["0", "1"], INTS)],
    "evolve": [
        *COMMON_RUN,
        o("--body", ["worm", "biped"], ["dragon", "33/33", "", ".....", "00000/00000"]),
        o("--joint", ["min", "mean", "max"], ["median", ""]),
        o("--init-params", ["{r}/c.npz"], ["{r}/file.txt", "{r}/empty", "{r}/missing.npz"]),
        o("--n-random", ["0", "1"], INTS),
    ],
    "evaluate": [
        o("--task", ["walker", "bridgewalker"], ["swimmer", ""]),
        o("--body", ["worm", "biped"], ["dragon", "33/33", ""]),
        o("--controller", ["random", "{r}/c.npz"], ["{r}/file.txt", "{r}/empty", "{r}/no.npz"]),
        o("--kind", ["global_fc", "modular_fc"], ["lstm", ""]),
        o("--repeats", ["1", "2"], INTS),
        o("--seed", ["0", "5"], INTS),
        o("--max-decisions", ["1", "2"], INTS),
        o("--executor", ["serial"], ["mpi"]),
        o("--workers", ["1"], INTS),
        o("--timeout", ["5"], FLOATS),
        o("--backend", ["engine"], ["physx", ""]),
        o("--json", [], []),
    ],
    "render": [
        o("--body", ["worm", "biped"], ["dragon", ""]),
        o("--controller", ["random", "{r}/c.npz"], ["{r}/file.txt", "{r}/empty"]),
        o("--kind", ["global_fc"], ["lstm"]),
        o("--seed", ["0", "3"], INTS),
        o("--max-decisions", ["1", "2"], INTS),
        o("--backend", ["engine"], ["physx"]),
        o("--fps", ["1", "20", "100"], [*INTS, "101"]),
        o("--out", ["{r}/k{n}.gif"], ["{r}/empty", "{r}/k.png", "{r}/file.txt/k.gif"]),
    ],
    "distill": [
        o("--map", ["{r}/map"], [*PATHS, "{r}/dist"]),
        o("--teachers", ["all", "best:2", "top:50%", "spread:2"], ["top10", "best:999", ""]),
        o("--model", ["global_fc", "modular_fc"], ["rnn", "global_fc_w0_d1", ""]),
        o("--preset", ["smoke"], ["huge"]),
        o("--steps", ["1", "2"], INTS),
        o("--episodes", ["1"], INTS),
        o("--seed", ["0", "9"], INTS),
        o("--max-decisions", ["1", "2"], INTS),
        o("--val-every", ["1"], INTS),
        o("--checkpoint-every", ["1"], INTS),
        o("--backend", ["engine"], ["physx"]),
        o("--executor", ["serial"], ["mpi"]),
        o("--out", NEW, BAD_OUT),
        o("--resume", ["{r}/dist"], [*PATHS, "{r}/map"]),
    ],
    "assess": [o("--runs", ["1"], INTS), o("--executor", ["serial"], ["mpi"])],
    "unseen": [
        o("--map", ["{r}/map"], [*PATHS, "{r}/dist"]),
        o("--student", ["{r}/c.npz", "{r}/dist"], [*PATHS[:4], "{r}/map"]),
        o("--pairs", ["1", "2"], INTS),
        o("--runs", ["1"], INTS),
        o("--seed", ["0"], INTS),
        o("--max-decisions", ["1", "2"], INTS),
        o("--backend", ["engine"], ["physx"]),
        o("--out", NEW, ["{r}/file.txt", "{r}/file.txt/sub"]),
    ],
    "archive show": [o("--top", ["1", "3"], INTS)],
    "archive export": [o("--format", ["csv", "npz"], ["xls"]), o("-o", ["{r}/x{n}.csv"], PATHS)],
    "archive plot": [],
    "report": [o("--out", ["{r}/r{n}.html"], ["{r}/empty", "{r}/r.txt"]), o("--gifs", ["0"], INTS)],
    "body check": [],
}
POSITIONAL = {
    "assess": (["{r}/dist"], [*PATHS, "{r}/map"]),
    "archive show": (["{r}/map"], [*PATHS, "{r}/dist"]),
    "archive export": (["{r}/map"], PATHS),
    "archive plot": (["{r}/map"], PATHS),
    "report": (["{r}/map", "{r}/dist"], PATHS),
    "body check": (["worm", "...../...../...../33333/4.2.1"], ["33/33", "", "x" * 40, "00000"]),
}
# Tiny budgets, given first (a generated option of the same name overrides them, with values
# that keep the run small); with --resume only what --resume accepts.
BASE = {
    "explore": ["--preset", "smoke", "--generations", "1", "--max-decisions", "2"],
    "evolve": ["--preset", "smoke", "--generations", "1", "--max-decisions", "2"],
    "evaluate": ["--body", "worm", "--repeats", "1", "--max-decisions", "2"],
    "render": ["--body", "worm", "--max-decisions", "2", "--out", "{r}/k{n}.gif"],
    "distill": [
        "--preset",
        "smoke",
        "--steps",
        "2",
        "--episodes",
        "1",
        "--max-decisions",
        "2",
        "--no-progress",
    ],
    "assess": ["--runs", "1"],
    "unseen": ["--pairs", "1", "--runs", "1", "--max-decisions", "2"],
    "report": ["--gifs", "0", "--out", "{r}/r{n}.html"],
}
# Required options added at the end when the case did not draw them (and is not a --resume).
REQUIRED = {
    "explore": [("--out", "{r}/new{n}")],
    "evolve": [("--out", "{r}/new{n}")],
    "distill": [("--out", "{r}/new{n}"), ("--map", "{r}/map")],
    "unseen": [("--out", "{r}/new{n}"), ("--map", "{r}/map"), ("--student", "{r}/c.npz")],
}


@st.composite
def argv_cases(draw):
    """A command, its tiny base, then options: all valid (a run that finishes), or a few bad."""
    cmd = draw(st.sampled_from(sorted(COMMANDS)))
    n_bad = draw(st.sampled_from([0, 0, 1, 1, 2]))
    specs = COMMANDS[cmd]
    chosen = (
        draw(st.lists(st.sampled_from(specs), max_size=6, unique_by=lambda s: s[0]))
        if specs
        else []
    )
    resume = any(flag == "--resume" for flag, _, _ in chosen)
    argv = cmd.split()
    if resume and n_bad == 0:
        chosen = [c for c in chosen if c[0] in ("--resume", "--generations", "--steps")]
        chosen += [c for c in specs if c[0] in ("--executor", "--workers")][
            : draw(st.integers(0, 2))
        ]
    else:
        argv += BASE.get(cmd, [])
    if cmd in POSITIONAL:
        good, bad = POSITIONAL[cmd]
        argv.append(draw(st.sampled_from(good if n_bad == 0 or draw(st.booleans()) else bad)))
    bad_idx = set(draw(st.lists(st.integers(0, 5), max_size=n_bad)))
    for i, (flag, good, bad) in enumerate(chosen):
        values = bad if (i in bad_idx and bad) else good
        argv += [flag, draw(st.sampled_from(values))] if values else [flag]
    if not resume:
        have = {flag for flag, _, _ in chosen}
        for flag, value in REQUIRED.get(cmd, []):
            if flag not in have:
                argv += [flag, value]
    if n_bad and draw(st.booleans()):  # extra noise: a stray word or an unknown flag
        argv.append(draw(st.sampled_from(["--bogus", "extra", "-x"])))
    if cmd in ("explore", "evolve"):
        argv.append("--no-progress")
    return argv


@settings(max_examples=60, **SETTINGS)
@given(case=argv_cases(), n=st.integers(0, 10**6))
def test_generated_argument_lists_exit_0_or_2_and_write_nothing_on_2(ws, case, n):
    argv = [a.replace("{r}", str(ws)).replace("{n}", str(n)) for a in case]
    _check(ws, argv)


# ---- config files -------------------------------------------------------------------------------


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


KEYS = [
    "task", "generations", "seed", "repeats", "max_decisions", "batch_size", "n_random",
    "body_mutation_prob", "sigma", "voxel_mutation_rate", "controller", "backend",
    "checkpoint_every", "keep_checkpoints", "bodies", "joint", "population", "init_params",
    "unknown_key",
]  # fmt: skip
SCALARS = st.one_of(
    st.booleans(),
    st.integers(-3, 40),
    st.sampled_from([2**40, -(2**63), 10**17, 10**30]),
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.sampled_from(["walker", "bridgewalker", "engine", "evogym", "physx", "global_fc", "min"]),
    st.sampled_from(["worm", "biped", "dragon", "", "lstm", "max"]),
)
VALUES = st.one_of(SCALARS, st.lists(SCALARS, max_size=3))


@settings(max_examples=100, **SETTINGS)
@given(
    kind=st.sampled_from(["explore", "evolve"]),
    table=st.dictionaries(st.sampled_from(KEYS), VALUES, max_size=5),
)
def test_generated_config_files_are_rejected_or_fully_usable(ws, kind, table):
    """A config either fails with ConfigError, or builds, survives the run folder's JSON round
    trip (so `--resume` can read it back) and builds its searcher (no TypeError later)."""
    from morphdistill.search.config import (
        ConfigError,
        EvolveConfig,
        ExploreConfig,
        config_from_dict,
        config_to_dict,
        load_config,
    )
    from morphdistill.search.runner import RunError, _validate

    cls = ExploreConfig if kind == "explore" else EvolveConfig
    path = Path(ws) / f"gen-{kind}.toml"
    path.write_text("".join(f"{k} = {_toml_value(v)}\n" for k, v in table.items()))
    try:
        cfg = load_config(cls, "smoke", path)
    except ConfigError as exc:
        assert "\n" not in str(exc)
        code, _ = _check(ws, [kind, "--config", str(path), "--out", str(ws / "never")])
        assert code == 2
        return
    again = config_from_dict(cls, json.loads(json.dumps(config_to_dict(cfg))))
    assert again == cfg
    try:
        _validate(kind, cfg)
    except RunError as exc:
        assert "\n" not in str(exc)


# ---- controller files ---------------------------------------------------------------------------


def _usable(path: Path) -> bool:
    from morphdistill.controllers import ControllerFileError, load_controller, n_params

    try:
        kind, params, meta = load_controller(path)
    except ControllerFileError as exc:
        assert "\n" not in str(exc)
        return False
    assert params.shape == (n_params(kind),) and np.isfinite(params).all()
    assert isinstance(meta, dict)
    return True


@settings(max_examples=100, **SETTINGS)
@given(
    how=st.sampled_from(["random", "truncate", "flip", "prefix"]),
    data=st.binary(max_size=512),
    frac=st.floats(0.0, 1.0),
    byte=st.integers(0, 255),
)
def test_fuzzed_controller_files_are_one_line_errors(ws, how, data, frac, byte):
    raw = (Path(ws) / "c.npz").read_bytes()
    if how == "random":
        blob = data
    elif how == "truncate":
        blob = raw[: int(frac * len(raw))]
    elif how == "flip":
        i = min(int(frac * len(raw)), len(raw) - 1)
        blob = raw[:i] + bytes([raw[i] ^ (byte or 1)]) + raw[i + 1 :]
    else:  # a zip magic in front of junk
        blob = b"PK\x03\x04" + data
    path = Path(ws) / "fuzz.npz"
    path.write_bytes(blob)
    usable = _usable(path)
    if not usable:
        code, err = _check(ws, ["evaluate", "--body", "worm", "--controller", str(path)])
        assert code == 2 and "fuzz.npz" in err


DISTILL_KEYS = [
    "teachers", "model", "episodes", "max_decisions", "train_fraction", "collect_block", "steps",
    "batch_size", "lr", "val_every", "val_samples", "checkpoint_every", "keep_checkpoints",
    "torch_threads", "seed", "backend", "assess_runs", "ratio_offset", "dtype", "device", "loss",
    "sampling", "dagger_iters", "recipe", "nope",
]  # fmt: skip
DISTILL_SCALARS = st.one_of(
    SCALARS,
    st.sampled_from(["all", "top:10%", "best:3", "spread:0", "global_tx", "float32", "cuda"]),
    st.floats(-1.0, 2.0),
)


@settings(max_examples=100, **SETTINGS)
@given(table=st.dictionaries(st.sampled_from(DISTILL_KEYS), DISTILL_SCALARS, max_size=5))
def test_generated_distill_configs_are_rejected_or_round_trip(ws, table):
    """The same property for `distill --config`: DistillConfigError, or a config the run folder's
    JSON gives back unchanged (so `--resume` reads it)."""
    from morphdistill.distill.config import (
        DistillConfig,
        DistillConfigError,
        config_from_dict,
        config_to_dict,
        load_config,
    )

    path = Path(ws) / "gen-distill.toml"
    path.write_text("".join(f"{k} = {_toml_value(v)}\n" for k, v in table.items()))
    try:
        cfg = load_config(DistillConfig, "smoke", path)
    except DistillConfigError as exc:
        assert "\n" not in str(exc)
        argv = ["distill", "--map", str(ws / "map"), "--config", str(path), "--out", str(ws / "n")]
        code, _ = _check(ws, argv)
        assert code == 2
        return
    assert config_from_dict(DistillConfig, json.loads(json.dumps(config_to_dict(cfg)))) == cfg


# ---- the long-running commands: train-td3, study, reproduce, compare ---------------------------
# Each either fails validation (exit 2, one line, nothing written) or finishes in seconds: TD3 runs
# of a few transitions, `study` / `reproduce` with --plan (a cost projection that writes nothing,
# on the smoke preset when it would run), `compare` only with a bad map or a bad number (a valid
# one records and trains for minutes).
NOT_ZERO = [v for v in INTS if v != "0"]  # every value here is out of bounds
SEED = o("--seed", ["0", "4294967295"], [*NOT_ZERO, "4294967296"])
EXECUTOR = [
    o("--executor", ["serial"], ["mpi", ""]),
    o("--workers", ["1", "1024"], [*INTS, "1025"]),
    o("--connect-timeout", ["0.1", "3600"], [*FLOATS, "0.09", "3601"]),
]
STUDY = [
    o("--task", ["walker", "bridgewalker"], ["swimmer", ""]),
    o("--preset", ["smoke", "demo", "laptop", "paper"], ["huge", ""]),
    SEED,
    *EXECUTOR,
    o("--map", ["{r}/map"], PATHS),
    o("--out", [], NEW),  # with --plan: an error; without, only beside a bad number
    o("--resume", [], ["{r}/map", *PATHS]),
]
NUMBERS = ("--seed", "--workers", "--connect-timeout")
LONG = {
    "train-td3": [
        o("--task", ["walker", "bridgewalker"], ["swimmer", ""]),
        o("--body", ["biped"], ["dragon", "33/33", "", "worm"]),
        o("--preset", ["smoke"], ["huge", ""]),
        o("--config", ["{r}/td3.toml"], ["{r}/bad.toml", "{r}/empty", "{r}/missing.toml"]),
        o("--steps", ["2", "4"], INTS),
        SEED,
        o("--eval-every", ["2", "3"], INTS),
        o("--learning-starts", ["0", "2"], NOT_ZERO),
        o("--max-decisions", ["1", "2"], NOT_ZERO),
        o("--backend", ["engine"], ["physx", ""]),
        o("--out", NEW, BAD_OUT),
        o("--resume", ["{r}/td3"], [*PATHS, "{r}/map", "{r}/dist"]),
    ],
    "study": STUDY,
    "reproduce": [*STUDY, o("--studies", ["map", "map,unseen"], ["nope", "map,,x", ""])],
    "compare": [
        o("--map", [], [*PATHS, "{r}/dist"]),
        o("--episodes", ["1", "10000"], [*INTS, "10001"]),
        o("--runs", ["1", "1000"], [*INTS, "1001"]),
        SEED,
        o("--workers", ["1", "1024"], [*INTS, "1025"]),
        o("--assess-bodies", ["0", "100000"], [*NOT_ZERO, "100001"]),
        o("--unseen-runs", ["1", "1000"], [*INTS, "1001"]),
        o("--max-decisions", ["0", "100"], [*NOT_ZERO, "101"]),
        o("--steps", ["1", "100000000"], [*INTS, "100000001"]),
        o("--remedies", ["paper", "recipe:wider"], ["nope", "recipe:nope"]),
        o("--single", ["", "0,1"], ["x", "-1"]),
    ],
}
LONG_BASE = {
    "train-td3": [
        "--body", "worm", "--preset", "smoke", "--steps", "4", "--eval-every", "2",
        "--learning-starts", "2", "--max-decisions", "2", "--config", "{r}/td3.toml",
        "--no-progress",
    ],
    "study": ["map", "--preset", "smoke"],
    "reproduce": ["--preset", "smoke"],
    "compare": ["--map", "{r}/map", "--out", "{r}/cmp{n}"],
}  # fmt: skip


@pytest.fixture(scope="module")
def ws_long(ws):
    """The workspace plus a tiny finished TD3 run (`{r}/td3`) and its TOML."""
    pytest.importorskip("stable_baselines3")
    (ws / "td3.toml").write_text("[td3]\neval_episodes = 1\n")
    argv = ["train-td3", *LONG_BASE["train-td3"], "--out", "{r}/td3"]
    code, _, err = _call([a.replace("{r}", str(ws)) for a in argv])
    assert code == 0, err
    return ws


def _call_compare(argv: list[str]) -> tuple[int, str, str]:
    """`python -m morphdistill.distill.compare ARGV` in this process (its `__main__` block)."""
    from morphdistill.distill import compare
    from morphdistill.errors import UsageError

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = compare.main(argv)
        except UsageError as exc:
            print(str(exc), file=sys.stderr)
            code = 2
        except SystemExit as exc:
            code = int(exc.code or 0)
    return code, out.getvalue(), err.getvalue()


@st.composite
def long_cases(draw):
    """A long command, its tiny base, then options; a case that would really run is a TD3 run of
    a few transitions or a --plan."""
    cmd = draw(st.sampled_from(sorted(LONG)))
    n_bad = draw(st.sampled_from([0, 1, 1, 2]))
    if cmd == "compare":
        n_bad = max(n_bad, 1)
    specs = LONG[cmd]
    chosen = draw(st.lists(st.sampled_from(specs), max_size=5, unique_by=lambda s: s[0]))
    bad_idx = set(draw(st.lists(st.integers(0, len(chosen)), min_size=n_bad, max_size=n_bad)))
    if cmd == "compare" and not any(chosen[i][2] for i in bad_idx if i < len(chosen)):
        chosen.insert(0, specs[0])  # no bad option drawn: a bad map makes it fail fast
        bad_idx = {0}
    resume = any(flag == "--resume" for flag, _, _ in chosen)
    argv = cmd.split() if cmd != "compare" else []
    if cmd == "train-td3" and resume and not bad_idx:
        chosen = [c for c in chosen if c[0] in ("--resume", "--steps", "--no-progress")]
    else:
        argv += LONG_BASE[cmd]
    # a number out of its bounds: argparse refuses it before any work
    bad_number = any(i < len(chosen) and chosen[i][0] in NUMBERS for i in bad_idx)
    for i, (flag, good, bad) in enumerate(chosen):
        values = bad if (i in bad_idx and bad) else good
        if values:
            argv += [flag, draw(st.sampled_from(values))]
    if cmd == "train-td3" and not resume and "--out" not in argv:
        argv += ["--out", "{r}/new{n}"]
    if cmd in ("study", "reproduce") and not (bad_number and draw(st.booleans())):
        argv.append("--plan")  # runs and writes nothing
    return cmd, argv


@settings(max_examples=40, **SETTINGS)
@given(case=long_cases(), n=st.integers(0, 10**6))
def test_generated_long_commands_exit_0_or_2_and_write_nothing_on_2(ws_long, case, n):
    cmd, raw = case
    argv = [a.replace("{r}", str(ws_long)).replace("{n}", str(n)) for a in raw]
    if cmd != "compare":
        code, err = _check(ws_long, argv)
        if cmd in ("study", "reproduce") and "--plan" not in argv:
            assert code == 2, argv  # only a bad number gets past the generator without --plan
        return
    before = _tree(ws_long)
    code, _out, err = _call_compare(argv)
    assert code == 2, (argv, code, err)
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, (argv, err)
    assert _tree(ws_long) == before, argv
