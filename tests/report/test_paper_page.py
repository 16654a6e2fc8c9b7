import subprocess
import sys

import pytest

from morphdistill.report.paper_page import FIGURES, build_paper_report, fmt_p, is_study_run

CMD = [sys.executable, "-m", "morphdistill"]


def test_page_names_every_figure_in_order_and_marks_what_was_not_run(fake_reproduce_run, tmp_path):
    out = build_paper_report(fake_reproduce_run, tmp_path / "page.html", gifs=0)
    page = out.read_text()
    heads = [page.index(f'<section id="fig-{n}"><h2>Figure {n}.') for n in FIGURES]
    assert heads == sorted(heads)  # 2..12, in the paper's order
    # made: 6, 7, 10, 11; every other figure is "not run" with the command that makes it
    for n in (2, 3, 4, 5, 8, 9, 12):
        sec = page[page.index(f'id="fig-{n}"') :].split("</section>")[0]
        assert "not run" in sec and "morphdistill reproduce --resume" in sec
        assert "morphdistill study " in sec
    sec6 = page[page.index('id="fig-6"') :].split("</section>")[0]
    assert "not run" not in sec6
    assert sec6.count("data:image/png;base64,") == 2
    assert "teachers = 3; runs_per_body = 2" in sec6
    assert "<td>ttest_1samp</td><td>3</td><td>0.41</td><td>0.690</td>" in sec6
    assert "<td>teachers (top 10%)</td><td>29</td><td>3</td>" in sec6
    sec7 = page[page.index('id="fig-7"') :].split("</section>")[0]
    assert "missing image" in sec7 and "not_there.png" in sec7  # listed, never a broken <img>
    assert "worse on 2 of 3 bodies &lt;here&gt;" in sec7  # notes escaped
    assert "28 / 5 / 2" in sec7 and "1 / 2 / 0" in sec7
    # the contradiction is said in words near the top, before the figures
    top = page[: heads[0]]
    assert "Where ours contradict the paper" in top and "worse on 2 of 3 bodies" in top
    sec10 = page[page.index('id="fig-10"') :].split("</section>")[0]
    assert "data:image/gif;base64," in sec10
    sec11 = page[page.index('id="fig-11"') :].split("</section>")[0]
    assert "2.0e-05" in sec11 and "greater" in sec11
    assert "the <code>finetune</code> study started but has not finished" in page
    assert "Configs" in page and "study teachers: resolved configs" in page


def test_fmt_p():
    assert fmt_p(None) == "n/a" and fmt_p(float("nan")) == "n/a"
    assert fmt_p(0.0312) == "0.031" and fmt_p(0.0004) == "4.0e-04"


def test_report_cli_dispatches_reproduce_runs(fake_reproduce_run, tmp_path):
    assert is_study_run(fake_reproduce_run) and is_study_run(fake_reproduce_run / "unseen")
    assert not is_study_run(tmp_path)
    r = subprocess.run([*CMD, "report", str(fake_reproduce_run)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    page = (fake_reproduce_run / "report.html").read_text()
    assert all(f'id="fig-{n}"' in page for n in FIGURES)
    # one study folder on its own is a page too: its figures made, the rest not run
    single = fake_reproduce_run / "unseen"
    r = subprocess.run(
        [*CMD, "report", str(single), "--out", str(tmp_path / "u.html")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    page = (tmp_path / "u.html").read_text()
    assert page.count("not run</b>") == len(FIGURES) - 2
    assert f"morphdistill study map --task walker --preset smoke --out {single}-map" in page
    other = tmp_path / "other"  # any other run folder
    other.mkdir()
    (other / "config.json").write_text('{"kind": "explore"}')
    r = subprocess.run([*CMD, "report", str(single), str(other)], capture_output=True, text=True)
    assert r.returncode == 2 and "reported on its own" in r.stderr
    assert not (single / "report.html").exists()


def test_markdown_summary_holds_each_verdict_its_evidence_and_the_numbers(
    fake_reproduce_run, tmp_path
):
    md = tmp_path / "reproduction.md"
    r = subprocess.run(
        [*CMD, "report", str(fake_reproduce_run), "--markdown", str(md)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    text = md.read_text()
    assert "| 7 35 spread teachers | teachers | differs |" in text
    assert "Measured: 1 match, 2 worse of 3 bodies." in text
    assert "Rule: differs if fewer than half of the bodies match." in text
    assert "| match / worse / better | 28 / 5 / 2 | 1 / 2 / 0 |" in text
    page = (fake_reproduce_run / "report.html").read_text()
    assert "1 match, 2 worse of 3 bodies" in page and "differs if fewer than half" in page
    r = subprocess.run(
        [*CMD, "report", str(fake_reproduce_run), "--markdown", str(tmp_path / "x.txt")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "--markdown" in r.stderr


def test_page_in_a_real_browser(fake_reproduce_run, tmp_path, browser_check):
    page = build_paper_report(fake_reproduce_run, tmp_path / "page.html", gifs=0)
    seen = browser_check(page)
    assert seen["errors"] == []
    n_embedded = page.read_text().count('src="data:image/')
    assert len(seen["images"]) == n_embedded == 6
    assert all(i["ok"] and i["width"] > 0 for i in seen["images"]), seen["images"]


def test_browser_check_catches_a_broken_image_and_a_script_error(tmp_path, browser_check):
    # the checker itself must be able to fail: a corrupt image and a script error are reported
    bad = tmp_path / "bad.html"
    bad.write_text(
        "<!doctype html><html><head><link rel='icon' href='data:,'></head><body>"
        "<img src='data:image/png;base64,iVBORw0KGgoAAAA'><script>undefinedCall()</script>"
        "</body></html>"
    )
    seen = browser_check(bad)
    assert [i["ok"] for i in seen["images"]] == [False]
    assert any("undefinedCall" in e for e in seen["errors"])


@pytest.mark.parametrize("gifs", ["-1"])
def test_report_rejects_negative_gifs(fake_reproduce_run, gifs):
    r = subprocess.run(
        [*CMD, "report", str(fake_reproduce_run), "--gifs", gifs], capture_output=True, text=True
    )
    assert r.returncode == 2 and "--gifs must be in [0, 100]; got" in r.stderr
