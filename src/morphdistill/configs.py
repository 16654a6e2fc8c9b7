"""One way to make a run config: dataclass defaults < packaged preset < TOML file < options.

Every run kind's config is a frozen dataclass that names where its presets live in a class
attribute `PRESETS_FROM` (a `PresetSource`); `load_config` layers the values, checks every key and
type (`validation.coerce_fields`) and raises the config's own error class, and
`config_to_dict` / `config_from_dict` / `to_json` read and write the `config` of a run folder's
config.json the same way for every kind.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

from morphdistill.names import RUN_PRESETS

C = TypeVar("C")


@dataclass(frozen=True)
class PresetSource:
    """Where a config class's presets live and how its files are read.

    Attributes:
        file: the packaged file under `morphdistill/presets/`.
        table: the table path inside it above the preset names (`("td3",)` for `[td3.paper]`).
        error: the exception every problem with a value, preset or file raises.
        file_table: a user's TOML may hold its keys under this table instead of at the top level.
        layer: an option whose value names a table `<layer>.<value>` of the same file, applied over
            the preset (the distillation recipe); empty: none.
        old_defaults: values a config.json written before a key existed is read with.
    """

    file: str
    error: type[Exception]
    table: tuple[str, ...] = ()
    file_table: str | None = None
    layer: str = ""
    old_defaults: dict[str, Any] = field(default_factory=dict)


def _source(cls: type) -> PresetSource:
    return cls.PRESETS_FROM  # type: ignore[attr-defined]


def preset_file(cls: type) -> dict[str, Any]:
    """The whole packaged preset file of `cls` (its tables)."""
    text = (resources.files("morphdistill") / "presets" / _source(cls).file).read_text()
    table = tomllib.loads(text)
    for key in _source(cls).table:
        table = table.get(key, {})
    return table


def preset_values(cls: type, preset: str) -> dict[str, Any]:
    """The table of preset `preset` for `cls` (raw, unchecked)."""
    if preset not in RUN_PRESETS:
        raise _source(cls).error(f"unknown preset {preset!r}; known: {', '.join(RUN_PRESETS)}")
    return dict(preset_file(cls).get(preset, {}))


def layer_tables(cls: type) -> dict[str, dict[str, Any]]:
    """The named tables of `cls`'s layer (e.g. the recipes), by name; {} if it has none."""
    src = _source(cls)
    if not src.layer:
        return {}
    return {k: dict(v) for k, v in preset_file(cls).get(src.layer, {}).items()}


def layer_values(cls: type, name: str) -> dict[str, Any]:
    """The values of layer table `name` (e.g. recipe `wider`), plus `<layer> = name`."""
    src = _source(cls)
    known = layer_tables(cls)
    if name not in known:
        raise src.error(f"unknown {src.layer} {name!r}; known: {', '.join(known)}")
    return {**known[name], src.layer: name}


def coerce(cls: type, values: dict[str, Any], source: str) -> dict[str, Any]:
    """`values` checked against `cls`'s fields (names, types, finite floats), named `source`."""
    from morphdistill.validation import coerce_fields

    return coerce_fields(cls, values, source, _source(cls).error)


def load_config(
    cls: type[C],
    preset: str = "paper",
    file: str | Path | None = None,
    overrides: dict[str, Any] | None = None,
) -> C:
    """A config of `cls`: defaults < preset < layer (if `overrides` names one) < TOML file <
    overrides. None values in `overrides` are skipped (an option not given).

    Raises:
        cls.PRESETS_FROM.error: an unknown preset or layer name, key or a value of the wrong type,
            an unreadable file, or a value the dataclass's own checks reject.
    """
    from morphdistill.validation import read_toml

    src = _source(cls)
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    values = coerce(cls, preset_values(cls, preset), f"preset {preset!r}")
    if src.layer and src.layer in given:
        name = given[src.layer]
        values.update(coerce(cls, layer_values(cls, name), f"{src.layer} {name!r}"))
    if file is not None:
        table = read_toml(file, src.error)
        if src.file_table is not None and isinstance(table.get(src.file_table), dict):
            table = table[src.file_table]
        values.update(coerce(cls, table, str(Path(file))))
    values.update(coerce(cls, given, "option"))
    return cls(**values)


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """JSON-ready dict of a config (tuples become lists)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(cfg).items()}


def config_from_dict(cls: type[C], values: dict[str, Any], source: str = "config") -> C:
    """Inverse of `config_to_dict`; keys older files lack take `PRESETS_FROM.old_defaults`."""
    return cls(**coerce(cls, {**_source(cls).old_defaults, **values}, source))


def to_json(cfg: Any) -> str:
    """Pretty JSON of a config (sorted keys)."""
    return json.dumps(config_to_dict(cfg), indent=2, sort_keys=True)
