"""The shipped laptop reproduction (results/laptop-walker): complete, self-consistent, quoted
truly by docs/reproduction.md, and its paper page renders in a real browser."""

from __future__ import annotations

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "results" / "laptop-walker"
VERDICTS = {"agrees", "differs", "inconclusive", "not judged"}


def _figures() -> dict[int, dict]:
    out = {}
    for study in sorted(SHIPPED.glob("*/study.json")):
        for fig in json.loads(study.read_text())["figures"]:
            out[int(fig["number"])] = {**fig, "study": study.parent.name}
    return out


def _finished_studies() -> set[str]:
    lines = (SHIPPED / "stages.jsonl").read_text().splitlines()
    done = {json.loads(line)["stage"] for line in lines if line.strip()}
    return {name.removesuffix("/study") for name in done if name.endswith("/study")}


def test_every_finished_study_is_shipped_with_computed_verdicts():
    config = json.loads((SHIPPED / "config.json").read_text())
    assert config["preset"] == "laptop" and config["task"] == "walker"
    assert config["versions"]["morphdistill"]
    figures = _figures()
    shipped = {f["study"] for f in figures.values()}
    assert shipped == _finished_studies()  # no finished study left out, none half-made
    assert set(figures) <= set(range(2, 13)) and {2, 3, 4, 5, 6, 7} <= set(figures)
    for n, fig in figures.items():
        assert fig["verdict"] in VERDICTS, n
        assert fig["verdict_rule"], n  # the rule that made it is written beside it
        if n != 2:  # Fig. 2 states no finding; every other rule was applied to numbers
            assert fig["verdict_evidence"], n


def test_the_shipped_markdown_is_what_the_report_makes_of_the_shipped_files(tmp_path):
    from morphdistill.report.paper_page import markdown_summary

    assert markdown_summary(SHIPPED) == (SHIPPED / "reproduction.md").read_text()


def test_docs_quote_the_shipped_verdicts():
    """docs/reproduction.md's summary table names each figure's verdict as the run computed it."""
    text = (ROOT / "docs" / "reproduction.md").read_text()
    figures = _figures()
    quoted = dict(re.findall(r"^\| Fig\. (\d+) \|.*\| \*\*([a-z ]+)\*\* \|", text, flags=re.M))
    assert sorted(int(k) for k in quoted) == list(range(2, 13))  # every figure has a row
    for n, verdict in quoted.items():
        if int(n) in figures:
            assert verdict == figures[int(n)]["verdict"], f"Fig. {n}"
        else:  # a figure whose study had not finished when the run was shipped says so
            assert verdict == "not yet run", f"Fig. {n}"


def test_the_shipped_page_renders_in_a_browser(browser_check):
    page = SHIPPED / "report.html"
    assert page.stat().st_size < 10 * 1024 * 1024
    seen = browser_check(page)
    assert seen["errors"] == []
    assert seen["images"] and all(i["ok"] and i["width"] > 0 for i in seen["images"])
    html = page.read_text()
    for n, fig in _figures().items():
        assert f"<h2>Figure {n}. " in html, n
        assert fig["verdict"] in html, n


def test_the_shipped_folder_is_small():
    size = sum(p.stat().st_size for p in SHIPPED.rglob("*") if p.is_file())
    assert 0 < size <= 10 * 1024 * 1024
