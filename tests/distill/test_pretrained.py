"""The controllers shipped in the package (`pretrained:NAME`): shape, checksum, the fitness their
card records on the engine, and `pretrained:NAME` wherever a controller file is accepted."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from morphdistill.cli import main
from morphdistill.controllers import ControllerFileError, load_controller, n_params
from morphdistill.controllers import pretrained as P

DOCS = Path(__file__).resolve().parents[2] / "docs" / "pretrained.md"
TINY = ["--preset", "smoke", "--episodes", "2", "--max-decisions", "5", "--steps", "30"]


def test_walker_is_shipped_with_its_recorded_shape_size_and_checksum():
    assert "walker" in P.names()
    for name, card in P.cards().items():
        path = P.path_of(name)
        assert path.is_file() and path.stat().st_size == card["bytes"]
        assert card["bytes"] < 5 * 1024 * 1024  # a few MB at most, inside the package
        assert P.sha256(path) == card["sha256"]
        with np.load(path) as f:  # stored as float32, read back as float64
            assert f["params"].dtype == np.float32 and str(f["kind"]) == card["kind"]
        kind, params, _ = load_controller(f"pretrained:{name}")
        assert kind == card["kind"]
        assert params.dtype == np.float64 and params.shape == (card["n_params"],)
        assert card["n_params"] == n_params(kind)


def test_each_card_check_replays_on_the_engine_with_its_recorded_fitness():
    from morphdistill.bodies import resolve_body
    from morphdistill.evaluation import evaluate

    for name, card in P.cards().items():
        kind, params, _ = load_controller(f"pretrained:{name}")
        assert card["checks"], name
        for c in card["checks"]:
            r = evaluate(
                card["map"]["task"],
                [resolve_body(c["body"])],
                params[None],
                kind=kind,
                repeats=c["episodes"],
                seed=c["seed"],
            )
            assert float(r.returns[0].mean()) == pytest.approx(c["fitness"], rel=0, abs=1e-9)


def test_the_model_card_in_the_docs_quotes_the_shipped_numbers():
    text = DOCS.read_text()
    for name, card in P.cards().items():
        assert f"pretrained:{name}" in text
        assert card["sha256"] in text
        for c in card["checks"]:
            assert c["body"] in text and f"{c['fitness']:.3f}" in text
        if "unseen" in card:
            u = card["unseen"]
            assert f"{u['student_better']} of {u['unseen_bodies']}" in text


def test_an_unknown_name_is_one_line_naming_the_known_ones(capsys):
    with pytest.raises(ControllerFileError, match=r"known: pretrained:walker"):
        load_controller("pretrained:nope")
    assert main(["evaluate", "--body", "biped", "--controller", "pretrained:nope"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pretrained:nope" in err and "pretrained:walker" in err


@pytest.mark.evogym
@pytest.mark.slow
def test_pretrained_name_works_wherever_a_controller_file_does(tiny_map, tmp_path, capsys):
    card = P.cards()["walker"]
    check = card["checks"][0]
    # evaluate: the card's episode
    argv = ["evaluate", "--body", check["body"], "--controller", "pretrained:walker"]
    assert main([*argv, "--repeats", "1", "--seed", str(check["seed"])]) == 0
    printed = capsys.readouterr().out
    assert f"fitness {check['fitness']:.4f}" in printed, printed
    # render
    gif = tmp_path / "robot.gif"
    argv = ["render", "--body", check["body"], "--controller", "pretrained:walker"]
    assert main([*argv, "--max-decisions", "5", "--out", str(gif)]) == 0
    assert gif.stat().st_size > 0
    # evolve --init-params: recorded as the name, every individual starts from it
    ev = tmp_path / "ev"
    argv = ["evolve", "--preset", "smoke", "--body", "biped", "--init-params", "pretrained:walker"]
    assert main([*argv, "--no-progress", "--out", str(ev)]) == 0
    assert json.loads((ev / "config.json").read_text())["config"]["init_params"] == (
        "pretrained:walker"
    )
    assert main(["evolve", "--resume", str(ev), "--no-progress"]) == 0
    # unseen --student
    un = tmp_path / "un"
    argv = ["unseen", "--map", str(tiny_map), "--student", "pretrained:walker"]
    assert (
        main([*argv, "--pairs", "2", "--runs", "1", "--max-decisions", "5", "--out", str(un)]) == 0
    )
    assert json.loads((un / "unseen.json").read_text())["kind"] == card["kind"]
    # assess RUN --controller: the shipped one on RUN's bodies and teacher runs, RUN untouched
    run = tmp_path / "d"
    assert main(["distill", "--map", str(tiny_map), *TINY, "--out", str(run)]) == 0
    assert main(["assess", str(run), "--runs", "2"]) == 0
    own = (run / "assessment.json").read_bytes()
    out = tmp_path / "as"
    argv = ["assess", str(run), "--controller", "pretrained:walker", "--runs", "2"]
    assert main([*argv, "--out", str(out)]) == 0
    doc = json.loads((out / "assessment.json").read_text())
    assert doc["controller"] == "pretrained:walker" and doc["student"] == card["kind"]
    assert (run / "assessment.json").read_bytes() == own
    assert main(["assess", str(run), "--controller", "pretrained:walker"]) == 2  # needs --out


@pytest.mark.evogym
@pytest.mark.slow
def test_showcase_runs_the_shipped_bodies_and_the_report_shows_them(tmp_path, capsys):
    from morphdistill.report.showcase import showcase_path

    with np.load(showcase_path("walker")) as f:
        in_map, n = f["in_map"], len(f["bodies"])
    assert in_map.any() and not in_map.all()  # some bodies in its map, some in no map
    out = tmp_path / "sc"
    argv = ["showcase", "walker", "--episodes", "1", "--max-decisions", "5", "--out", str(out)]
    assert main(argv) == 0
    doc = json.loads((out / "showcase.json").read_text())
    assert len(doc["bodies"]) == n and doc["controller"] == "pretrained:walker"
    assert [r["where"] == "in its map" for r in doc["bodies"]] == list(in_map)
    for r in doc["bodies"]:
        assert r["error"] is None and r["controller_fitness"] is not None
        assert (r["distance"] == 0) == (r["where"] == "in its map")
        assert all((out / g).stat().st_size > 0 for g in r["gifs"].values())
    page = tmp_path / "page.html"
    assert main(["report", str(out), "--out", str(page)]) == 0
    html = page.read_text()
    assert html.count("data:image/gif;base64,") == 2 * n and "in no map" in html
    assert main(["showcase", "nope", "--out", str(tmp_path / "x")]) == 2
    assert "pretrained:walker" in capsys.readouterr().err
