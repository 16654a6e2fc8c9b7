"""Pretrained controllers shipped inside the package: `pretrained:NAME` wherever a controller file
is accepted (`evaluate`, `render`, `unseen`, `evolve --init-params`, `assess --controller`).

Each one is `morphdistill/pretrained/NAME.npz` (a controller file with float32 parameters) and a
entry `NAME` in `morphdistill/pretrained/cards.json`: where it came from, its size and
checksum, and one recorded episode (body, seed, fitness) that the tests replay on the engine.
docs/pretrained.md is the model card a reader sees.
"""

from __future__ import annotations

import hashlib
import json
from importlib import resources
from pathlib import Path
from typing import Any

from morphdistill.errors import MorphdistillError

PREFIX = "pretrained:"
CARDS_FILE = "cards.json"


class PretrainedError(MorphdistillError, ValueError):
    """An unknown `pretrained:NAME` (one line naming the shipped ones)."""


def _folder() -> Path:
    return Path(str(resources.files("morphdistill") / "pretrained"))


def cards() -> dict[str, dict[str, Any]]:
    """Every shipped controller's card, by name (empty if none is shipped)."""
    path = _folder() / CARDS_FILE
    if not path.is_file():
        return {}
    return json.loads(path.read_text())


def names() -> list[str]:
    """The names `pretrained:NAME` accepts."""
    return sorted(cards())


def is_pretrained(spec: str | Path) -> bool:
    return str(spec).startswith(PREFIX)


def path_of(name: str) -> Path:
    """The file of pretrained controller `name`.

    Raises:
        PretrainedError: an unknown name (one line naming the ones that exist).
    """
    known = cards()
    if name not in known:
        have = ", ".join(PREFIX + n for n in sorted(known)) or "none"
        raise PretrainedError(f"unknown pretrained controller {PREFIX}{name}; known: {have}")
    return _folder() / str(known[name]["file"])


def resolve(spec: str | Path) -> Path:
    """`spec` as a file path: `pretrained:NAME` is the shipped file, anything else a path."""
    if is_pretrained(spec):
        return path_of(str(spec)[len(PREFIX) :])
    return Path(spec)


def sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (the checksum a card records)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
