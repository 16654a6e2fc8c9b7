"""The command-line options every command shares, declared once, and config overrides from them.

A command adds the options it takes by name (`add(p, "task", "seed", "backend")`), changing a
default or the help's tail where its meaning differs (`add(p, "seed", seed={"default": 0})`), and
builds its config overrides from the config dataclass's own fields (`overrides(cls, args)`), so no
command types the option list or the override dict out again. Light at import (standard library,
`names`, `validation`), like every `*/cli.py`.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

from morphdistill import validation as V
from morphdistill.names import (
    DEFAULT_DEVICE,
    DEFAULT_TASK,
    DEVICES,
    EXECUTORS,
    RUN_PRESETS,
    TASKS,
)


def _specs() -> dict[str, dict[str, Any]]:
    """Option name -> its add_argument keywords: the one declaration of each option (its flag is
    `flag(name)`)."""
    return {
        "task": {"default": None, "help": f"{' or '.join(TASKS)} (default {DEFAULT_TASK})"},
        "preset": {
            "default": None,
            "choices": RUN_PRESETS,
            "help": "budget preset (default paper)",
        },
        "config": {
            "default": None,
            "metavar": "FILE.toml",
            "help": "TOML file of config keys, applied over the preset",
        },
        "seed": {"type": V.seed, "default": None, "help": "run seed (default 0)"},
        "max_decisions": {
            "type": V.nonneg_int,
            "default": None,
            "help": "decisions per episode; 0: the task's 100 (default: the preset's; paper 0)",
        },
        "backend": {
            "type": V.backend,
            "default": None,
            "help": f"physics backend: {' or '.join(V.BACKENDS)} (default {V.DEFAULT_BACKEND})",
        },
        "checkpoint_every": {
            "type": V.positive_int,
            "default": None,
            "metavar": "N",
            "help": "steps between checkpoints (default: the preset's)",
        },
        "controller": {
            "default": "random",
            "help": "'random' (the seeded default init), a controller .npz file or "
            "pretrained:NAME (a controller shipped in the package)",
        },
        "kind": {
            "default": None,
            "type": V.controller_kind,
            "help": "controller kind for --controller random: global_fc (default), modular_fc or "
            "global_tx",
        },
        "executor": {
            "default": "serial",
            "choices": EXECUTORS,
            "help": "where evaluations run: serial (default), process or dask",
        },
        "workers": {
            "type": V.positive_int,
            "default": None,
            "help": "parallel workers for process/dask (default: the CPU count)",
        },
        "address": {
            "default": None,
            "help": "Dask scheduler address, e.g. tcp://host:8786 (with --executor dask; "
            "default: a local cluster)",
        },
        "connect_timeout": {
            "type": V.positive_float,
            "default": None,
            "metavar": "SECONDS",
            "help": f"give up reaching the Dask scheduler after this long (default "
            f"{V.DEFAULT_CONNECT_TIMEOUT:g})",
        },
        "timeout": {
            "type": V.positive_float,
            "default": None,
            "metavar": "SECONDS",
            "help": "seconds per work item before a worker counts as hung (process, dask; "
            "default: none)",
        },
        "device": {
            "default": None,
            "choices": DEVICES,
            "help": f"where the networks train: {', '.join(DEVICES)} (default {DEFAULT_DEVICE}; "
            "auto: cuda when torch sees a GPU); cuda without one is refused before anything is "
            "written",
        },
        "no_progress": {"action": "store_true", "help": "no progress bar"},
        "out": {"default": None, "metavar": "RUN", "help": "new run folder"},
        "resume": {
            "default": None,
            "metavar": "RUN",
            "help": "continue the run in RUN from its own config",
        },
    }


# the executor options come as one group: where work runs, how wide, which cluster, how patient
EXECUTOR = ("executor", "workers", "address", "connect_timeout")
# a run command's own: a new folder or one to continue, with its progress bar
RUN = ("no_progress", "out", "resume")
# the changes of the commands that play episodes rather than make a run (evaluate, render,
# unseen): a task and a seed of their own, episodes as long as the task's unless shortened
EPISODES = {
    "task": {"default": DEFAULT_TASK},
    "seed": {"default": 0, "help": "seed (default 0)"},
    "max_decisions": {"help": "shorter episodes (default, or 0: the task's 100 decisions)"},
}


def flag(name: str) -> str:
    """The command-line flag of config key or option `name` (`max_decisions` -> `--max-decisions`):
    every option is spelt as its key."""
    return "--" + name.replace("_", "-")


def add(p: argparse.ArgumentParser, *names: str, **changes: dict[str, Any]) -> None:
    """Add the shared options `names` to `p`, in that order.

    `changes[name]` replaces keywords of that option's declaration (a command whose `--seed`
    defaults to 0, a `--preset` with the study presets); `changes[name]["help"]` replaces the
    whole help text.
    """
    specs = _specs()
    unknown = (set(names) | set(changes)) - set(specs)
    if unknown:  # a typo in a command's declaration: fail when the parser is built
        raise KeyError(f"unknown shared option(s): {', '.join(sorted(unknown))}")
    for name in names:
        p.add_argument(flag(name), **{**specs[name], **changes.get(name, {})})


def overrides(cls: type, args: argparse.Namespace, **extra: Any) -> dict[str, Any]:
    """Config overrides for `cls` from parsed `args`: every field of `cls` that is also an option
    (same name), then `extra` (options named or shaped otherwise, e.g. `bodies` from `--body`).
    Options not given are None, which `configs.load_config` skips."""
    given = vars(args)
    out = {f.name: given[f.name] for f in dataclasses.fields(cls) if f.name in given}
    out.update(extra)
    return out
