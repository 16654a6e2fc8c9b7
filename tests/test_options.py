"""Options declared once (morphdistill.options) and one config loader (morphdistill.configs)."""

from __future__ import annotations

import argparse
import dataclasses
import json

import pytest

from morphdistill import configs, options
from morphdistill.cli import build_parser, main
from morphdistill.distill.config import DistillConfig, DistillConfigError, recipes
from morphdistill.rl.config import TD3Config, TD3ConfigError
from morphdistill.search.config import ConfigError, EvolveConfig, ExploreConfig


def _commands() -> dict[str, argparse.ArgumentParser]:
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return dict(sub.choices)


def _shared_actions():
    """(command, action) for every shared option of every command."""
    names = set(options._specs())
    for name, p in _commands().items():
        for a in p._actions:
            if a.dest in names:
                yield name, a


def test_every_shared_option_has_one_spelling_and_one_type():
    specs = options._specs()
    seen = 0
    for command, a in _shared_actions():
        kw = specs[a.dest]
        assert tuple(a.option_strings) == (options.flag(a.dest),), (command, a.dest)
        # the validating parser wraps range types (to print the range): same checks, new object
        assert (a.type is None) == (kw.get("type") is None), (command, a.dest)
        if a.dest != "preset":  # study and reproduce take the study presets
            assert a.choices == kw.get("choices"), (command, a.dest)
        seen += 1
    assert (
        seen > 40
    )  # evaluate, render, explore, evolve, distill, assess, compare, ... all use them


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "--body", "biped", "--seed", "-1"],
        ["explore", "--seed", "x", "--out", "never"],
        ["distill", "--backend", "physx", "--out", "never"],
        ["train-td3", "--backend", "physx", "--body", "biped", "--out", "never"],
        ["study", "unseen", "--workers", "0", "--out", "never"],
    ],
)
def test_a_bad_shared_option_is_exit_2_in_every_command(argv, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert not (tmp_path / "never").exists()
    bad = next(a for a in argv if a.startswith("--") and a != "--out" and a != "--body")
    assert bad in capsys.readouterr().err  # the message names the option


def test_bad_backend_names_the_known_ones(capsys):
    for command in (["distill"], ["train-td3", "--body", "biped"], ["evaluate", "--body", "biped"]):
        assert main([*command, "--backend", "physx"]) == 2
        err = capsys.readouterr().err
        assert "unknown backend 'physx'; known: evogym, engine" in err, command


def test_add_rejects_an_unknown_shared_option():
    with pytest.raises(KeyError, match="sede"):
        options.add(argparse.ArgumentParser(), "seed", sede={"default": 1})


def test_overrides_are_the_config_fields_that_are_options():
    p = _commands()["distill"]
    args = p.parse_args(["--steps", "7", "--seed", "3", "--recipe", "wider", "--out", "x"])
    ov = options.overrides(DistillConfig, args)
    fields = {f.name for f in dataclasses.fields(DistillConfig)}
    assert set(ov) <= fields and {"steps", "seed", "recipe", "teachers", "model"} <= set(ov)
    assert "out" not in ov and "map" not in ov and "executor" not in ov
    assert ov["steps"] == 7 and ov["seed"] == 3 and ov["teachers"] is None
    assert options.overrides(ExploreConfig, args, seed=9)["seed"] == 9


def test_commands_txt_flags_exist_on_their_commands():
    from morphdistill.experiments import shared

    cmds = _commands()
    for keys, command in (
        (shared._SEARCH_FLAGS, "explore"),
        (shared._SEARCH_FLAGS, "evolve"),
        (shared._DISTILL_FLAGS, "distill"),
    ):
        have = {s for a in cmds[command]._actions for s in a.option_strings}
        want = {options.flag(k) for k in keys}
        if command == "explore":
            want -= {"--joint", "--init-params"}  # evolve's own
        assert want <= have, (command, want - have)


# ---- configs.load_config -----------------------------------------------------------------------


def test_layers_apply_in_order_defaults_preset_recipe_file_options(tmp_path):
    smoke = configs.preset_values(DistillConfig, "smoke")
    wider = recipes()["wider"]
    key = next(k for k in wider if k not in smoke)  # a key the recipe sets and the preset does not
    cfg = configs.load_config(DistillConfig, "smoke", None, {"recipe": "wider"})
    assert getattr(cfg, key) == wider[key] and cfg.recipe == "wider"
    assert cfg.steps == smoke["steps"]
    f = tmp_path / "c.toml"
    f.write_text(f"steps = {smoke['steps'] + 1}\nseed = 5\n")
    cfg = configs.load_config(DistillConfig, "smoke", f, {"recipe": "wider", "seed": 6})
    assert cfg.steps == smoke["steps"] + 1  # the file over the preset
    assert cfg.seed == 6  # an option over the file
    assert getattr(cfg, key) == wider[key]
    # None is an option not given: it changes nothing
    assert configs.load_config(DistillConfig, "smoke", f, {"seed": None}).seed == 5


def test_every_config_kind_goes_through_the_one_loader(tmp_path):
    for cls, err in (
        (ExploreConfig, ConfigError),
        (EvolveConfig, ConfigError),
        (DistillConfig, DistillConfigError),
        (TD3Config, TD3ConfigError),
    ):
        cfg = configs.load_config(cls, "smoke")
        back = configs.config_from_dict(cls, json.loads(configs.to_json(cfg)))
        assert back == cfg
        with pytest.raises(err, match="unknown key"):
            configs.load_config(cls, "smoke", None, {"no_such_key": 1})
        with pytest.raises(err, match="seed must be"):
            configs.load_config(cls, "smoke", None, {"seed": "x"})


def test_td3_file_table_and_old_run_folders(tmp_path):
    f = tmp_path / "t.toml"
    f.write_text("[td3]\ncritic_hidden = [64, 32]\n")
    assert configs.load_config(TD3Config, "smoke", f).critic_hidden == (64, 32)
    smoke = configs.load_config(TD3Config, "smoke")
    d = configs.config_to_dict(smoke)
    assert d["critic_hidden"] == list(smoke.critic_hidden)  # JSON-ready: a list
    del d["budget"]  # a run folder written before budgets were per body
    assert configs.config_from_dict(TD3Config, d).budget == "total"


def test_unknown_recipe_is_the_config_error():
    with pytest.raises(DistillConfigError, match="unknown recipe 'nope'; known: "):
        configs.load_config(DistillConfig, "paper", None, {"recipe": "nope"})
