"""A hand-made reproduce run (study.json fixtures) and a real-browser page checker."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest


def _png(path: Path, seed: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(2, 2))
    ax.plot(np.random.default_rng(seed).normal(size=10))
    fig.savefig(path)
    plt.close(fig)


def _gif(path: Path) -> None:
    import imageio.v3 as iio

    path.parent.mkdir(parents=True, exist_ok=True)
    frames = np.zeros((3, 16, 16, 3), np.uint8)
    for i in range(3):
        frames[i, :, : 5 * (i + 1)] = 200
    iio.imwrite(path, frames, duration=100, loop=0)


def make_fake_reproduce_run(root: Path) -> Path:
    """A reproduce run holding two studies (teachers: Fig. 6-7, unseen: Fig. 10-11) only."""
    run = root / "R"
    run.mkdir(parents=True)
    (run / "config.json").write_text(
        json.dumps({"kind": "reproduce", "preset": "smoke", "task": "walker", "seed": 0})
    )
    (run / "stages.jsonl").write_text(
        '{"stage": "teachers", "elapsed_s": 1.5, "finished": "2026-01-01T00:00:00"}\n{"stage": "un'
    )  # a torn last line, as a killed run leaves it
    studies = {
        "teachers": [
            {
                "number": 6,
                "title": "Top 10% of the map as teachers",
                "caption": "relative performance = student / teacher (paper)",
                "images": ["figures/fig6_map.png", "figures/fig6_strip.png"],
                "sample_sizes": {"teachers": 3, "runs_per_body": 2},
                "stats": [
                    {
                        "name": "ratio vs 1",
                        "test": "ttest_1samp",
                        "n": 3,
                        "statistic": 0.41,
                        "p": 0.69,
                        "alternative": "two-sided",
                    }
                ],
                "compare": [{"quantity": "teachers (top 10%)", "paper": "29", "ours": "3"}],
                "verdict": "agrees",
                "notes": "",
            },
            {
                "number": 7,
                "title": "35 spread teachers",
                "caption": "shifted ratio (fallback)",
                "images": ["figures/fig7_strip.png", "figures/not_there.png"],
                "compare": [
                    {
                        "quantity": "match / worse / better",
                        "paper": "28 / 5 / 2",
                        "ours": "1 / 2 / 0",
                    }
                ],
                "verdict": "differs",
                "verdict_rule": "differs if fewer than half of the bodies match",
                "verdict_evidence": "1 match, 2 worse of 3 bodies",
                "notes": "the student is worse on 2 of 3 bodies <here>",
            },
        ],
        "unseen": [
            {
                "number": 10,
                "title": "One pair's transition",
                "images": ["figures/fig10.png"],
                "gifs": ["gifs/student_unseen.gif"],
                "verdict": "inconclusive",
            },
            {
                "number": 11,
                "title": "Unseen scatter",
                "images": ["figures/fig11.png"],
                "stats": [
                    {
                        "name": "Global FC ratio > 1",
                        "test": "ttest_1samp",
                        "n": 5,
                        "statistic": 3.0,
                        "p": 0.00002,
                        "alternative": "greater",
                    }
                ],
                "verdict": "agrees",
            },
        ],
    }
    for k, (name, figs) in enumerate(studies.items()):
        folder = run / name
        for j, fig in enumerate(figs):
            for img in fig["images"]:
                if "not_there" not in img:
                    _png(folder / img, 10 * k + j)
            for g in fig.get("gifs", []):
                _gif(folder / g)
        doc = {
            "study": name,
            "preset": "smoke",
            "task": "walker",
            "figures": figs,
            "configs": {name: {"pairs": 2}},
            "runs": {"student": "../students/full_global_fc"},
        }
        (folder / "study.json").write_text(json.dumps(doc))
    (run / "finetune").mkdir()  # a study that started but never finished: no study.json
    return run


@pytest.fixture
def fake_reproduce_run(tmp_path: Path) -> Path:
    return make_fake_reproduce_run(tmp_path)


def open_in_browser(page_path: Path) -> dict:
    """`morphdistill.report.browser.check_page`, skipped (with the reason) where no browser can be
    installed."""
    from morphdistill.report.browser import BrowserUnavailable, check_page

    try:
        seen = check_page(page_path)
    except BrowserUnavailable as exc:
        pytest.skip(str(exc))
    return {"errors": seen.errors, "images": seen.images}


@pytest.fixture
def browser_check():
    """`open_in_browser` as a fixture (tests have no package to import it from)."""
    return open_in_browser
