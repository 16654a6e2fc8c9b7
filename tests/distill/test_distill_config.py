"""DistillConfig: presets, precedence, TOML files and errors."""

from __future__ import annotations

import pytest

from morphdistill.distill.config import (
    BACKENDS,
    DistillConfig,
    DistillConfigError,
    config_from_dict,
    config_to_dict,
    load_config,
)


def test_presets_and_precedence(tmp_path):
    paper = load_config(DistillConfig, "paper")
    assert (paper.steps, paper.episodes, paper.batch_size, paper.lr) == (100_000, 100, 128, 1e-3)
    assert paper.assess_runs == 10 and paper.train_fraction == 0.8
    smoke = load_config(DistillConfig, "smoke")
    assert smoke.steps == 200 and smoke.episodes == 2
    toml = tmp_path / "c.toml"
    toml.write_text('steps = 50\nteachers = "spread:35"\nlr = 1\n')
    cfg = load_config(DistillConfig, "smoke", toml, {"steps": 70, "seed": None})
    assert (cfg.steps, cfg.teachers, cfg.lr, cfg.episodes) == (70, "spread:35", 1.0, 2)
    assert config_from_dict(DistillConfig, config_to_dict(cfg)) == cfg


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"stepz": 1}, "unknown key"),
        ({"steps": "many"}, "steps must be int"),
        ({"steps": True}, "steps must be int"),
        ({"train_fraction": 1.0}, r"train_fraction must be in \(0, 1\)"),
        ({"teachers": "top:0%"}, "0 < K <= 100"),
        ({"model": "lstm"}, "unknown model 'lstm'"),
        ({"max_decisions": -1}, "max_decisions must be >= 0"),
    ],
)
def test_bad_values(values, message):
    with pytest.raises((DistillConfigError, ValueError), match=message):
        config_from_dict(DistillConfig, values)


def test_bad_preset_and_toml(tmp_path):
    with pytest.raises(DistillConfigError, match="unknown preset 'huge'"):
        load_config(DistillConfig, "huge")
    bad = tmp_path / "bad.toml"
    bad.write_text("[[[")
    with pytest.raises(DistillConfigError, match="bad TOML"):
        load_config(DistillConfig, "smoke", bad)
    with pytest.raises(DistillConfigError, match="not found"):
        load_config(DistillConfig, "smoke", tmp_path / "none.toml")


def test_backends_match_the_simulator():
    from morphdistill.sim import BACKENDS as SIM_BACKENDS

    assert SIM_BACKENDS == BACKENDS
    assert DistillConfig().backend in BACKENDS
