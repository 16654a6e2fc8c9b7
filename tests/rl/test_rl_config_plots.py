"""TD3 config presets and the Fig. 3 (left) curves."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from morphdistill.rl import TD3Config, TD3ConfigError, load_config, mean_se
from morphdistill.rl.plots import draw_td3_curves, plot_td3_curves


def test_presets_and_overrides():
    paper = load_config(TD3Config, "paper")
    assert (paper.steps, paper.learning_starts, paper.buffer_size, paper.batch_size) == (
        1_000_000,
        25_000,
        1_000_000,
        256,
    )
    assert (paper.lr, paper.gamma, paper.tau, paper.policy_frequency) == (3e-4, 0.99, 0.005, 2)
    assert (paper.policy_noise, paper.noise_clip, paper.exploration_noise) == (0.2, 0.5, 0.1)
    assert paper.critic_hidden == (256, 256) and paper.eval_episodes == 5
    smoke = load_config(TD3Config, "smoke", overrides={"seed": 3, "steps": None})
    assert smoke.steps == 300 and smoke.seed == 3 and smoke.max_decisions == 10


@pytest.mark.parametrize(
    "values, message",
    [
        ({"steps": True}, "steps must be int"),
        ({"steps": 0}, "steps must be >= 1"),
        ({"gamma": 1.5}, "gamma must be in"),
        ({"gradient_steps": 0}, "gradient_steps"),
        ({"critic_hidden": [64, 0]}, "critic_hidden"),
        ({"critic_hidden": [64, True]}, "critic_hidden must be a list of integers"),
        ({"critic_hidden": "64"}, "critic_hidden must be a list of integers"),
        ({"lr": float("nan")}, "lr must be a finite number"),
        ({"backend": "bullet"}, "unknown backend"),
        ({"stepz": 3}, "unknown key"),
    ],
)
def test_bad_config_values(values, message):
    with pytest.raises(TD3ConfigError, match=message):
        load_config(TD3Config, "smoke", overrides=values)


def test_layer_sizes_from_toml_become_a_tuple(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[td3]\ncritic_hidden = [64, 32]\n")
    assert load_config(TD3Config, "smoke", path).critic_hidden == (64, 32)


def test_import_is_light():
    heavy = "('torch', 'stable_baselines3', 'matplotlib')"
    code = f"import sys, morphdistill.rl; print(sorted(m for m in {heavy} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_mean_se_over_repetitions():
    a = (np.array([0, 10, 20]), np.array([1.0, 2.0, 3.0]))
    b = (np.array([0, 10, 20, 30]), np.array([3.0, 4.0, 7.0, 9.0]))
    xs, mean, se = mean_se([a, b])
    assert xs.tolist() == [0, 10, 20]  # only the steps both have
    np.testing.assert_allclose(mean, [2.0, 3.0, 5.0])
    np.testing.assert_allclose(se, np.std([[1, 2, 3], [3, 4, 7]], axis=0, ddof=1) / np.sqrt(2))


def _fake_run(folder, bodies, curves):
    """A run folder as train-td3 leaves it, as far as the plot reads it (config + metrics)."""
    from morphdistill import bodies as B

    folder.mkdir()
    texts = [B.format_body(B.resolve_body(b)) for b in bodies]
    doc = {"kind": "td3", "bodies": bodies, "body_texts": texts}
    (folder / "config.json").write_text(json.dumps(doc))
    rows = [
        {"step": s, "body": b, "body_steps": s // len(bodies), "fitness": f}
        for b, c in zip(bodies, curves, strict=True)
        for s, f in c
    ]
    (folder / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return folder


def test_fig3_isolated_solid_joint_dashed(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    iso = [
        _fake_run(tmp_path / f"iso{i}", ["biped"], [[(0, -1.0), (100, 1.0 + i)]]) for i in range(3)
    ]
    joint = [
        _fake_run(tmp_path / f"joint{i}", ["biped", "worm"], [[(0, -1.0), (100, 0.5)]] * 2)
        for i in range(2)
    ]
    fig, ax = plt.subplots()
    lines = draw_td3_curves(ax, [*iso, *joint])
    styles = {ln.get_label(): ln.get_linestyle() for ln in lines}
    assert styles == {
        "biped (isolated, n=3)": "-",
        "biped (joint, n=2)": "--",
        "worm (joint, n=2)": "--",
    }
    iso_line = next(ln for ln in lines if ln.get_label().startswith("biped (isolated"))
    assert iso_line.get_ydata().tolist() == [-1.0, 2.0]  # mean of 1, 2, 3
    plt.close(fig)
    out = plot_td3_curves([*iso, *joint], tmp_path / "fig3.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The command line: the same figure; a folder that is not a TD3 run exits 2.
    from morphdistill.cli import main

    png = tmp_path / "cli.png"
    assert main(["plot-td3", *map(str, [*iso, *joint]), "--out", str(png)]) == 0
    assert png.stat().st_size > 0
    assert main(["plot-td3", str(tmp_path), "--out", str(tmp_path / "x.png")]) == 2
    assert main(["plot-td3", str(iso[0]), "--out", str(tmp_path / "x.txt")]) == 2
    assert not (tmp_path / "x.png").exists()
