"""Checkpoints: atomic write, pruning, bit-exact round trip, corrupt/truncated fallback; configs."""

from __future__ import annotations

import json
import logging
import os

import numpy as np
import pytest

from morphdistill.search.checkpoint import (
    CheckpointError,
    list_checkpoints,
    load_latest,
    read_checkpoint,
    save_checkpoint,
)
from morphdistill.search.config import (
    ConfigError,
    EvolveConfig,
    ExploreConfig,
    config_from_dict,
    config_to_dict,
    load_config,
)
from morphdistill.search.map_elites import MapElites


def _state(gen: int) -> dict:
    rng = np.random.default_rng(gen)
    return {
        "kind": "test",
        "generation": gen,
        "rng": rng.bit_generator.state,
        "weights": rng.normal(size=(3, 4)),
        "bodies": rng.integers(0, 5, size=(3, 5, 5)).astype(np.int8),
        "best": -np.inf,
    }


def test_round_trip_is_bit_exact(tmp_path):
    st = _state(3)
    path = save_checkpoint(tmp_path, st, {"wall_time": 1.5})
    assert path.name == "ckpt-00000003.npz"
    got, meta = read_checkpoint(path)
    assert meta == {"wall_time": 1.5}
    assert got["rng"] == st["rng"] and got["best"] == -np.inf
    assert got["weights"].dtype == np.float64 and np.array_equal(got["weights"], st["weights"])
    assert got["bodies"].dtype == np.int8 and np.array_equal(got["bodies"], st["bodies"])
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]


def test_keeps_only_the_newest(tmp_path):
    for g in range(1, 7):
        save_checkpoint(tmp_path, _state(g), keep=3)
    assert [g for g, _ in list_checkpoints(tmp_path)] == [4, 5, 6]


def test_map_elites_state_survives_a_checkpoint(tmp_path, fake_init):
    me = MapElites(seed=4, init_params=fake_init)
    rng = np.random.default_rng(0)
    for _ in range(3):
        me.tell(rng.normal(size=len(me.ask())))
    save_checkpoint(tmp_path, me.state_dict())
    state, _, _ = load_latest(tmp_path)
    other = MapElites(seed=0, init_params=fake_init)
    other.load_state_dict(state)
    for k in ("index", "fitness", "bodies", "params"):
        assert np.array_equal(me.elites()[k], other.elites()[k])
    assert np.array_equal(me.ask().params, other.ask().params)


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty"])
def test_corrupt_newest_falls_back_to_previous(tmp_path, caplog, damage):
    save_checkpoint(tmp_path, _state(1))
    good = save_checkpoint(tmp_path, _state(2))
    bad = save_checkpoint(tmp_path, _state(3))
    data = bad.read_bytes()
    if damage == "truncate":
        bad.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        mid = len(data) // 2
        bad.write_bytes(
            data[:mid] + bytes(b ^ 0xFF for b in data[mid : mid + 64]) + data[mid + 64 :]
        )
    else:
        bad.write_bytes(b"")
    with pytest.raises(CheckpointError, match=r"ckpt-00000003\.npz"):
        read_checkpoint(bad)
    with caplog.at_level(logging.ERROR, logger="morphdistill.search"):
        state, _, path = load_latest(tmp_path)
    assert path == good and state["generation"] == 2
    assert "ckpt-00000003.npz" in caplog.text and "falling back" in caplog.text
    # nothing written is lost: the bad file is kept aside, the older ones untouched
    assert (tmp_path / "ckpt-00000003.npz.corrupt").exists()
    assert [g for g, _ in list_checkpoints(tmp_path)] == [1, 2]


def test_read_only_fallback_leaves_files_alone(tmp_path):
    save_checkpoint(tmp_path, _state(1))
    bad = save_checkpoint(tmp_path, _state(2))
    bad.write_bytes(b"PK\x03\x04 torn")
    state, _, path = load_latest(tmp_path, quarantine=False)
    assert state["generation"] == 1 and path.name == "ckpt-00000001.npz" and bad.exists()


def test_all_corrupt_is_an_error_naming_the_files(tmp_path):
    p = save_checkpoint(tmp_path, _state(5))
    p.write_bytes(b"not a zip")
    with pytest.raises(CheckpointError, match=r"no readable checkpoint.*ckpt-00000005\.npz"):
        load_latest(tmp_path)


def test_no_checkpoint_is_none(tmp_path):
    assert load_latest(tmp_path / "missing") is None


def test_a_crash_mid_write_leaves_the_old_file(tmp_path, monkeypatch):
    save_checkpoint(tmp_path, _state(1))

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(tmp_path, _state(2))
    monkeypatch.undo()
    assert [g for g, _ in list_checkpoints(tmp_path)] == [1]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt-00000001.npz"]


def test_presets_and_overrides(tmp_path):
    smoke = load_config(ExploreConfig, "smoke")
    assert (smoke.generations, smoke.repeats, smoke.max_decisions) == (6, 1, 10)
    paper = load_config(ExploreConfig, "paper")
    assert (paper.generations, paper.repeats, paper.batch_size, paper.n_random) == (20000, 5, 16, 0)
    f = tmp_path / "c.toml"
    f.write_text("generations = 7\nsigma = 0.2\n")
    cfg = load_config(ExploreConfig, "smoke", f, {"seed": 9, "generations": None})
    assert (cfg.generations, cfg.sigma, cfg.seed, cfg.repeats) == (7, 0.2, 9, 1)
    ev = load_config(EvolveConfig, "smoke", None, {"bodies": ("biped", "worm"), "joint": "mean"})
    assert config_from_dict(EvolveConfig, json.loads(json.dumps(config_to_dict(ev)))) == ev


def test_config_errors_are_clear(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("generations = = 3")
    with pytest.raises(ConfigError, match=r"bad TOML in .*bad\.toml"):
        load_config(ExploreConfig, "smoke", bad)
    unk = tmp_path / "unk.toml"
    unk.write_text("generatoins = 3")
    with pytest.raises(ConfigError, match=r"unknown key.*generatoins"):
        load_config(ExploreConfig, "smoke", unk)
    with pytest.raises(ConfigError, match="generations must be >= 1; got 0"):
        load_config(ExploreConfig, "smoke", None, {"generations": 0})
    with pytest.raises(ConfigError, match="unknown preset 'huge'"):
        load_config(ExploreConfig, "huge")
    with pytest.raises(ConfigError, match="joint must be one of"):
        load_config(EvolveConfig, "smoke", None, {"joint": "median"})
    typ = tmp_path / "typ.toml"
    typ.write_text('repeats = "five"')
    with pytest.raises(ConfigError, match="repeats must be int"):
        load_config(ExploreConfig, "smoke", typ)
