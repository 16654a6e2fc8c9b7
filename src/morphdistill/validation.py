"""The one validation layer: argparse types, config coercion, range checks, the run-folder lock.

Every command validates its options, config keys and input files with these before anything is
written; a failure is a `UsageError` (one line, exit 2) naming the option, the expected and the
actual value. Imports only the standard library, so `*/cli.py` modules may use it at import time.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from morphdistill.errors import UsageError
from morphdistill.names import BACKENDS, CONTROLLER_KINDS, DEFAULT_BACKEND, EXECUTORS

# the run-folder lock lives in `runs`; re-exported here, where it has always been imported from
from morphdistill.runs import CONFIG_FILE, LOCK_FILE, STUDY_FILE, RunLockedError, run_lock

CONTROLLERS = CONTROLLER_KINDS  # the name the option checks have always used
DEFAULT_CONNECT_TIMEOUT = 10.0
SEED_MAX = 2**32 - 1

__all__ = [
    "BACKENDS",
    "CONTROLLERS",
    "DEFAULT_BACKEND",
    "DEFAULT_CONNECT_TIMEOUT",
    "EXECUTORS",
    "LIMITS",
    "LOCK_FILE",
    "ArgumentParser",
    "RunLockedError",
    "backend",
    "check_choice",
    "check_float",
    "check_int",
    "check_limits",
    "check_memory",
    "check_new_file",
    "check_new_folder",
    "check_outside_runs",
    "check_run_folder",
    "check_writable",
    "coerce_fields",
    "controller_kind",
    "float_range",
    "int_range",
    "limit",
    "max_decisions_arg",
    "nonneg_float",
    "nonneg_int",
    "one_of",
    "positive_float",
    "positive_int",
    "probability",
    "read_toml",
    "run_lock",
    "seed",
]


# ---- argparse ------------------------------------------------------------------------------------


class ArgumentParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are a one-line `UsageError` (exit 2 from `cli.main`).

    Subparsers inherit the class (argparse uses `type(parent)` for them).
    """

    def parse_known_args(self, args=None, namespace=None):  # type: ignore[override]
        ns, rest = super().parse_known_args(args, namespace)
        problem = _executor_conflict(ns)
        if problem:
            self.error(problem)
        return ns, rest

    def add_argument(self, *args, **kwargs):  # type: ignore[override]
        action = super().add_argument(*args, **kwargs)
        _apply_limit(self, action)
        return action

    def error(self, message: str):  # type: ignore[override]
        # "argument --fps: must be >= 1; got '-5'" reads better as "--fps must be >= 1; got '-5'"
        if message.startswith("argument ") and ": must be " in message:
            opt, rest = message[len("argument ") :].split(": ", 1)
            message = f"{opt.split('/')[-1]} {rest}"
        raise UsageError(f"{self.prog}: {message}")


def _executor_conflict(ns: argparse.Namespace) -> str | None:
    """Executor options that the chosen executor would silently ignore."""
    ex = getattr(ns, "executor", None)
    if ex is None:
        return None
    if getattr(ns, "address", None) is not None and ex != "dask":
        return f"--address is for --executor dask; got --executor {ex}"
    if getattr(ns, "connect_timeout", None) is not None and ex != "dask":
        return f"--connect-timeout is for --executor dask; got --executor {ex}"
    if ex == "serial":
        # `study/reproduce --plan --workers N` projects the run on N workers; nothing is executed
        opts = ("timeout",) if getattr(ns, "plan", False) else ("workers", "timeout")
        for opt in opts:
            if getattr(ns, opt, None) is not None:
                return f"--{opt} is for --executor process or dask; got --executor serial"
    return None


def _int(text: str) -> int:
    try:
        return int(str(text).strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer; got {text!r}") from None


def _float(text: str) -> float:
    try:
        v = float(str(text).strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number; got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be a finite number; got {text!r}")
    return v


def int_range(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer in [lo, hi] (None: unbounded)."""

    def parse(text: str) -> int:
        v = _int(text)
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"must be {_range(lo, hi)}; got {text!r}")
        return v

    parse.__name__ = f"int_range({lo}, {hi})"
    parse.bounds = ("int", lo, hi, False)  # type: ignore[attr-defined]
    return parse


def float_range(
    lo: float | None = None, hi: float | None = None, lo_open: bool = False
) -> Callable[[str], float]:
    """An argparse type: a finite number in [lo, hi] ((lo, hi] with `lo_open`)."""

    def parse(text: str) -> float:
        v = _float(text)
        low_bad = lo is not None and (v <= lo if lo_open else v < lo)
        if low_bad or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"must be {_range(lo, hi, lo_open)}; got {text!r}")
        return v

    parse.__name__ = f"float_range({lo}, {hi})"
    parse.bounds = ("float", lo, hi, lo_open)  # type: ignore[attr-defined]
    return parse


def _range(lo: Any, hi: Any, lo_open: bool = False) -> str:
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo}, {hi}]"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo}"
    if hi is not None:
        return f"<= {hi}"
    return ""


# ---- upper bounds -------------------------------------------------------------------------------

TASK_DECISIONS = 100  # both tasks' episode length (sim.tasks; tests/test_validation.py checks it)
MAX_EPISODES_PER_CALL = 200_000  # bodies x repeats of one evaluation: a few GB of engine state
_SECONDS_PER_DAY = 86_400.0

# The most a real run could need of every count, size and timeout, per command (the option's dest)
# and per config (the key), and no more: a value past it is a typo or a unit slip, and would run
# for months or allocate more memory than a machine has. A value is the upper bound, or (lower,
# upper) where a tiny value would also break a run (a 1e-300 s timeout). `common` holds what every
# command and config shares; argparse options pick theirs up in `ArgumentParser.add_argument`
# (written into their --help), configs in `check_limits`.
LIMITS: dict[str, dict[str, float | tuple[float, float]]] = {
    "common": {
        "seed": SEED_MAX,
        "max_decisions": TASK_DECISIONS,
        "workers": 1024,
        "connect_timeout": (0.1, 3600.0),
        "timeout": (1.0, _SECONDS_PER_DAY),
        "torch_threads": 256,
        "keep_checkpoints": 1000,
    },
    "explore": {
        "generations": 1_000_000,  # paper 20,000
        "repeats": 100,  # paper 5
        "batch_size": 4096,  # paper 16
        "n_random": 4096,
        "checkpoint_every": 1_000_000,
        "sigma": 10.0,
        "body_mutation_prob": 1.0,
        "voxel_mutation_rate": 1.0,
    },
    "evolve": {
        "generations": 1_000_000,  # paper 300
        "repeats": 100,
        "population": 4096,  # paper 16
        "n_random": 4096,
        "checkpoint_every": 1_000_000,
        "sigma": 10.0,
    },
    "evaluate": {"repeats": 10_000},
    "render": {"fps": 100},
    "report": {"gifs": 100},
    "archive show": {"top": 1_000_000},
    "unseen": {"pairs": 10_000, "runs": 1000},  # paper 30, 10
    "assess": {"runs": 1000},  # paper 10
    "distill": {
        "episodes": 10_000,  # paper 100
        "steps": 100_000_000,  # paper 100,000
        "batch_size": 1_000_000,  # paper 128
        "collect_block": 4096,
        "stream_above_mb": 10**7,  # MiB (10 TB): above it every dataset streams anyway
        "lr": 10.0,
        "val_every": 100_000_000,
        "val_samples": 10_000_000,
        "checkpoint_every": 100_000_000,
        "assess_runs": 1000,
        "ratio_offset": 1e6,
        "dagger_iters": 100,
        "dagger_episodes": 10_000,
        "dagger_steps": 100_000_000,
        "dagger_pairs": 10_000,
        "augment": 100,  # a body has at most 25 x 4 one-voxel neighbours
        "augment_episodes": 10_000,
        "lr_decay_steps": 100_000_000,
        "train_fraction": 1.0,
        "lr_final": 1.0,
    },
    "train-td3": {
        "steps": 1_000_000_000,  # CleanRL 1e6
        "learning_starts": 1_000_000_000,
        "buffer_size": 100_000_000,  # CleanRL 1e6; checked against the memory it needs
        "batch_size": 1_000_000,  # CleanRL 256
        "lr": 10.0,
        "gamma": 1.0,
        "tau": 1.0,
        "policy_noise": 100.0,
        "noise_clip": 100.0,
        "exploration_noise": 100.0,
        "policy_frequency": 10_000,
        "gradient_steps": 10_000,
        "critic_hidden": 65_536,  # each layer's width
        "eval_every": 1_000_000_000,
        "eval_episodes": 1000,
        "checkpoint_every": 1_000_000,
    },
    "compare": {
        "episodes": 10_000,
        "runs": 1000,
        "assess_bodies": 100_000,
        "unseen_runs": 1000,
        "steps": 100_000_000,
    },
}
# TD3Config's layer list: at most this many hidden layers.
MAX_HIDDEN_LAYERS = 16


def limit(scope: str, name: str) -> tuple[float | None, float] | None:
    """(lower or None, upper) bound of option or key `name` in `scope` (a command, a config)."""
    value = LIMITS.get(scope, {}).get(name, LIMITS["common"].get(name))
    if value is None:
        return None
    return (value[0], value[1]) if isinstance(value, tuple) else (None, value)


def _show(value: Any) -> str:
    """A number for a message: a 40-digit integer is named by its size, not spelled out."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**15:
        return f"a {len(str(abs(value))) if abs(value) < 10**4000 else 'huge'}-digit number"
    return repr(value)


def check_limits(error: type[Exception], scope: str, cfg: Any) -> None:
    """Raise `error` if a numeric field of the config dataclass `cfg` is past its `LIMITS[scope]`.

    Lower bounds are the config's own checks (`__post_init__`); this adds the upper ones (and the
    lower ones of `LIMITS` where a tiny value breaks a run).
    """
    for f in dataclasses.fields(cfg):
        bounds = limit(scope, f.name)
        value = getattr(cfg, f.name)
        if bounds is None or isinstance(value, bool):
            continue
        lo, hi = bounds
        if isinstance(value, tuple):
            if len(value) > MAX_HIDDEN_LAYERS:
                raise error(
                    f"{f.name} must have at most {MAX_HIDDEN_LAYERS} entries; got {len(value)}"
                )
            items = value
        else:
            items = (value,)
        for v in items:
            if not isinstance(v, int | float):
                continue
            if v > hi or (lo is not None and v < lo):
                what = f"<= {hi:,}" if lo is None else f"in [{lo:g}, {hi:,}]"
                raise error(f"{f.name} must be {what} (the most a real run needs); got {_show(v)}")


def check_memory(error: type[Exception], what: str, nbytes: float, fix: str) -> None:
    """Raise `error` if an allocation of `nbytes` would not fit in this machine's memory.

    Called before anything is written, with the size a run's counts imply (a dataset's pairs, a
    replay buffer), so a run that would be killed for memory is a one-line error instead.
    """
    total = physical_memory()
    if total and nbytes > total:
        raise error(
            f"{what} would need {nbytes / 2**30:,.1f} GiB, more than this machine's "
            f"{total / 2**30:,.1f} GiB of memory; {fix}"
        )


def physical_memory() -> int | None:
    """This machine's memory in bytes (None where the OS does not say)."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return None


def _scope(parser: argparse.ArgumentParser) -> str:
    """The command a parser is for: its prog without the program name ("archive show")."""
    words = parser.prog.split()
    return " ".join(words[1:]) if len(words) > 1 else words[0] if words else ""


def _apply_limit(parser: argparse.ArgumentParser, action: argparse.Action) -> None:
    """Give a numeric option its `LIMITS` bound: the type checks it, the help says it."""
    bounds = getattr(action.type, "bounds", None)
    if bounds is None:
        return
    kind, lo, hi, lo_open = bounds
    found = limit(_scope(parser), action.dest)
    if found is not None:
        new_lo, new_hi = found
        hi = new_hi if hi is None else min(hi, new_hi)
        if new_lo is not None and (lo is None or new_lo >= lo):
            lo, lo_open = new_lo, False
        if kind == "int":
            lo = None if lo is None else int(lo)
            action.type = int_range(lo, int(hi))
        else:
            action.type = float_range(lo, hi, lo_open)
    if hi is None or action.help is argparse.SUPPRESS:
        return
    top = f"{hi:g}" if kind == "float" else f"{int(hi):,}"
    if top in (action.help or "") or f"{hi}" in (action.help or ""):
        return
    low = "" if lo is None else f"{lo:g}-" if kind == "float" else f"{lo}-"
    bound = f"{low}{top}" if low else f"at most {top}"
    action.help = bound if action.help is None else f"{action.help}; {bound}"


positive_int = int_range(1)
positive_int.__name__ = "positive_int"
nonneg_int = int_range(0)
nonneg_int.__name__ = "nonneg_int"
seed = int_range(0, SEED_MAX)
seed.__name__ = "seed"
probability = float_range(0.0, 1.0)
probability.__name__ = "probability"
positive_float = float_range(0.0, lo_open=True)
positive_float.__name__ = "positive_float"
nonneg_float = float_range(0.0)
nonneg_float.__name__ = "nonneg_float"


def one_of(what: str, names: Sequence[str]) -> Callable[[str], str]:
    """An argparse type: one of `names` ("unknown backend 'physx'; known: evogym, engine")."""
    names = tuple(names)

    def parse(text: str) -> str:
        if text not in names:
            raise argparse.ArgumentTypeError(f"unknown {what} {text!r}; known: {', '.join(names)}")
        return text

    parse.__name__ = what
    return parse


backend = one_of("backend", BACKENDS)
controller_kind = one_of("controller kind", CONTROLLERS)


def max_decisions_arg(n: int | None) -> int | None:
    """`--max-decisions`: 0 or None means the task's own length (None for `evaluate`/`rollout`)."""
    return None if not n else int(n)


# ---- configs -------------------------------------------------------------------------------------


def _element_type(default: tuple) -> type:
    """The element type of a tuple-valued field, read from its default (strings if empty)."""
    return type(default[0]) if default else str


def _is_a(value: Any, kind: type) -> bool:
    """isinstance, except that a bool is not an int (TOML `true` is no layer size)."""
    return isinstance(value, kind) and not (kind is int and isinstance(value, bool))


def _type_name(default: Any) -> str:
    if isinstance(default, tuple):
        return "a list of integers" if _element_type(default) is int else "a list of strings"
    return type(default).__name__  # int, float, str, bool: as TOML users read them


def coerce_fields(
    cls: type, values: dict[str, Any], source: str, error: type[Exception] = UsageError
) -> dict[str, Any]:
    """Check the keys and value types of `values` against the dataclass `cls`'s defaults.

    A bool is not an int (`repeats = true` is an error), ints are accepted for float keys, floats
    must be finite, a tuple key takes a list of its default's element type (strings or integers; a
    string for a tuple-of-strings key becomes a 1-tuple). Keys whose default is
    None are passed through (their `__post_init__` checks them).

    Raises:
        error: an unknown key or a value of the wrong type; the message names `source`, the key,
            the expected type and the value.
    """
    flds = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(flds))
    if unknown:
        raise error(f"{source}: unknown key(s) {', '.join(unknown)}; known: {', '.join(flds)}")
    out = {}
    for k, v in values.items():
        f = flds[k]
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            default = f.default_factory()  # type: ignore[misc]
        else:
            out[k] = v
            continue
        if default is None:
            out[k] = v
            continue
        bad = False
        if isinstance(default, bool):
            bad = not isinstance(v, bool)
        elif isinstance(default, int):
            bad = isinstance(v, bool) or not isinstance(v, int)
        elif isinstance(default, float):
            bad = isinstance(v, bool) or not isinstance(v, int | float)
            if not bad:
                v = float(v)
                if not math.isfinite(v):
                    raise error(f"{source}: {k} must be a finite number; got {v!r}")
        elif isinstance(default, str):
            bad = not isinstance(v, str)
        elif isinstance(default, tuple):
            elem = _element_type(default)
            if isinstance(v, str) and elem is str:
                v = (v,)
            bad = not isinstance(v, list | tuple) or not all(_is_a(x, elem) for x in v)
            if not bad:
                v = tuple(v)
        elif not isinstance(v, type(default)):
            bad = True
        if bad:
            raise error(f"{source}: {k} must be {_type_name(default)}; got {v!r}")
        out[k] = v
    return out


def check_int(
    error: type[Exception],
    name: str,
    value: Any,
    lo: int | None = None,
    hi: int | None = None,
    note: str = "",
) -> None:
    """Raise `error` unless `value` is an int (not a bool) in [lo, hi]."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise error(f"{name} must be an integer; got {value!r}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise error(f"{name} must be {_range(lo, hi)}{note}; got {value}")


def check_float(
    error: type[Exception],
    name: str,
    value: Any,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
) -> None:
    """Raise `error` unless `value` is a finite number in [lo, hi] ((lo, hi] with `lo_open`)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise error(f"{name} must be a finite number; got {value!r}")
    low_bad = lo is not None and (value <= lo if lo_open else value < lo)
    if low_bad or (hi is not None and value > hi):
        raise error(f"{name} must be {_range(lo, hi, lo_open)}; got {value}")


def check_choice(error: type[Exception], name: str, value: Any, known: Sequence[str]) -> None:
    """Raise `error` unless `value` is one of `known`."""
    if value not in known:
        raise error(f"unknown {name} {value!r}; known: {', '.join(known)}")


def resolve_device(name: str, error: type[Exception] = UsageError) -> str:
    """`auto` -> cuda when torch sees a GPU, else cpu; `cuda` without a GPU raises `error`
    (one line, with the fix)."""
    import torch

    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise error("device = cuda but torch sees no GPU; use --device cpu or auto")
    return name


def read_toml(path: str | Path, error: type[Exception] = UsageError) -> dict[str, Any]:
    """A user's TOML file of config keys (`--config FILE.toml`), read the same way by every command.

    Raises:
        error: a folder, a missing or unreadable file, not UTF-8, not TOML, or a number too long
            to read; one line naming the file.
    """
    import tomllib

    path = Path(path)
    if path.is_dir():
        raise error(f"--config {path}: expected a TOML file; it is a folder")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(f"config file not found: {path}") from None
    except UnicodeDecodeError:
        raise error(f"--config {path}: not a text (UTF-8) TOML file; save it as UTF-8") from None
    except OSError as exc:
        raise error(f"cannot read config file {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"bad TOML in {path}: {exc}") from None
    except ValueError as exc:  # an integer of thousands of digits (int's str limit)
        raise error(f"--config {path}: unreadable value ({exc})") from None


# ---- paths ---------------------------------------------------------------------------------------


# A folder holding one of these is a run (config.json: explore, evolve, distill, TD3; study.json:
# a study or reproduce run): its files belong to the command that made it.
RUN_MARKERS = (CONFIG_FILE, STUDY_FILE)


def enclosing_run(path: str | Path) -> Path | None:
    """The nearest run folder strictly above `path` (its parent, or further up), or None."""
    here = Path(path).absolute().parent
    for folder in (here, *here.parents):
        if any((folder / m).is_file() for m in RUN_MARKERS):
            return folder
    return None


def check_outside_runs(
    path: str | Path,
    option: str,
    own: Sequence[str | Path] = (),
    own_files: Sequence[str] = (),
) -> None:
    """Refuse a file or folder to write inside a run folder: over the run's own files or into
    another run's folder (`archive export RUN -o RUN/config.json` would destroy the run).

    Args:
        own: the runs this command reads and may add its own output to.
        own_files: the names it writes there (e.g. `archive.csv`); anything else in a run folder,
            own or not, is refused.

    Raises:
        UsageError: `path` lies in a run folder and is not one of `own_files` of an `own` run.
    """
    mine = {Path(r).absolute() for r in own}
    target = Path(path).absolute()
    if target.parent in mine and target.name in own_files:
        return
    run = enclosing_run(path)
    if run is None:
        return
    whose = "the run's own folder" if run in mine else "another run's folder"
    raise UsageError(
        f"{option} {path}: inside {whose} {run} (it holds {_marker(run)}); write it outside run "
        "folders"
        + (f" (or leave {option} out for RUN/{own_files[0]})" if own_files and run in mine else "")
    )


def _marker(run: Path) -> str:
    return next(m for m in RUN_MARKERS if (run / m).is_file())


def check_new_folder(path: str | Path, option: str) -> Path:
    """A folder a command will create or fill: not an existing file, its parent not a file, not
    inside another run's folder."""
    if not str(path).strip():
        raise UsageError(f"{option} must name a path; got {str(path)!r}")
    path = Path(path)
    check_outside_runs(path, option)
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {path}: expected a folder; it is a file")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise UsageError(f"{option} {path}: {parent} is a file, not a folder")
            break
    return path


def check_new_file(
    path: str | Path,
    option: str,
    suffixes: Sequence[str] = (),
    own: Sequence[str | Path] = (),
    own_files: Sequence[str] = (),
) -> Path:
    """A file a command will write: not an existing folder, its parent not a file, not in a run
    folder (except `own_files` of the `own` runs, see `check_outside_runs`)."""
    if not str(path).strip():
        raise UsageError(f"{option} must name a path; got {str(path)!r}")
    path = Path(path)
    check_outside_runs(path, option, own, own_files)
    if path.is_dir():
        raise UsageError(f"{option} {path}: expected a file; it is a folder")
    if suffixes and path.suffix.lower() not in suffixes:
        raise UsageError(
            f"{option} {path}: expected a file ending in {' or '.join(suffixes)}; got "
            f"{path.suffix or 'no suffix'!r}"
        )
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise UsageError(f"{option} {path}: {parent} is a file, not a folder")
            break
    return path


def check_writable(path: str | Path, option: str, folder: bool = False) -> Path:
    """Probe that a file can be created where `path` (a file, or a `folder` to fill) will go.

    The nearest existing folder at or above `path` (its parent for a file) gets a temp file,
    removed at once, so a read-only folder (EROFS, EACCES) or a full disk fails before any work
    is done.
    """
    import tempfile

    path = Path(path)
    where = path if folder else path.parent
    while not where.exists() and where != where.parent:
        where = where.parent
    try:
        with tempfile.NamedTemporaryFile(dir=where, prefix=".morphdistill-probe-"):
            pass
    except OSError as exc:
        raise UsageError(
            f"{option} {path}: cannot write into {where} ({exc.strerror or exc})"
        ) from None
    return path


def check_run_folder(path: str | Path, option: str = "RUN") -> Path:
    """An existing run folder (holds config.json)."""
    if not str(path).strip():
        raise UsageError(f"{option} must name a path; got {str(path)!r}")
    path = Path(path)
    if not path.exists():
        raise UsageError(f"{option} {path}: no such run folder")
    if not path.is_dir():
        raise UsageError(f"{option} {path}: expected a run folder; it is a file")
    if not (path / CONFIG_FILE).is_file():
        raise UsageError(f"{option} {path}: not a run folder (no config.json)")
    return path
