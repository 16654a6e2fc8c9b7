"""The unseen study (Figs. 10-11) end to end at smoke, its numbers checked against its own data
and against `morphdistill unseen`; and the report of that real run in a browser."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from morphdistill.experiments.unseen_study import example_pair, model_comparison

CMD = [sys.executable, "-m", "morphdistill"]


def test_model_comparison_on_hand_made_numbers():
    s = np.array([-1.0, -2.0, -3.0, -1.5, np.nan])
    b = np.array([-2.0, -2.5, -2.0, -3.0, -1.0])
    c = model_comparison(s, b, "x")
    assert c["n"] == 4 and c["failed"] == 1 and c["above"] == 3
    # every baseline fitness <= 0: the shifted fallback (offset -10), and it is named
    ratio = (s[:4] + 10) / (b[:4] + 10)
    assert c["ratio_kind"] == "shifted" and "shifted" in c["ratio_label"]
    assert c["mean_ratio"] == pytest.approx(ratio.mean())
    from scipy import stats

    assert c["ttest"].p == pytest.approx(
        stats.ttest_1samp(ratio, 1.0, alternative="greater").pvalue
    )
    assert c["ttest"].alternative == "greater" and c["signed_rank"].alternative == "greater"
    # positive baselines: the paper's plain ratio
    c = model_comparison(np.array([3.0, 2.0, 1.0]), np.array([2.0, 2.0, 2.0]), "y")
    assert c["ratio_kind"] == "paper" and c["mean_ratio"] == pytest.approx(1.0)


def test_example_pair_is_the_longest_path():
    doc = {"pairs": [0, 1, 2], "bodies": [{"pair": p} for p in (0, 1, 1, 2, 2)]}
    assert example_pair(doc) == 1  # pairs 1 and 2 tie at 2 bodies: the first


@pytest.mark.evogym
def test_unseen_study_at_smoke(unseen_finetune_run, tmp_path):
    run = unseen_finetune_run
    d = run / "unseen"
    doc = json.loads((d / "study.json").read_text())
    f10, f11 = doc["figures"]
    assert (f10["number"], f11["number"]) == (10, 11)
    assert (d / f10["images"][0]).read_bytes()[:4] == b"\x89PNG"
    assert [g.split("/")[-1] for g in f10["gifs"]] == [
        "unseen_full_global_fc.gif",
        "unseen_closest.gif",
    ]
    for g in f10["gifs"]:
        assert (d / g).read_bytes()[:6] == b"GIF89a"
    models = doc["configs"]["unseen"]["models"]
    # the full-map students are the shared ones of the run
    for m in models:
        assert (run / "students" / f"full_{m}" / "student.npz").is_file()
    rows = list(csv.DictReader((d / "tables" / "unseen_bodies.csv").open()))
    bodies = json.loads((d / "data" / "bodies.json").read_text())["bodies"]
    assert len(rows) == len(bodies) == f11["sample_sizes"]["unseen bodies"] > 0
    # Fig. 11's count above the diagonal is the count in the table
    summary = {r["model"]: r for r in csv.DictReader((d / "tables" / "unseen_summary.csv").open())}
    for m in models:
        above = sum(float(r[f"{m}_fitness"]) > float(r["closest_now"]) for r in rows)
        assert int(summary[m]["above_diagonal"]) == above
    # the second baseline, the nearer pair elite: same seeds as the closest elite, so where the
    # two are the same elite the episodes are the same; never nearer than the closest elite
    same = [r for r in rows if r["pair_elite_body"] == r["closest_body"]]
    assert same and all(r["pair_elite_now"] == r["closest_now"] for r in same)
    assert all(int(r["pair_elite_distance"]) >= int(r["distance"]) for r in rows)
    for m in models:
        above = sum(float(r[f"{m}_fitness"]) > float(r["pair_elite_now"]) for r in rows)
        assert int(summary[f"{m} vs pair elite"]["above_diagonal"]) == above
    assert [s["test"] for s in f11["stats"]] == ["ttest_1samp", "wilcoxon_signed_rank"] * len(
        models
    )
    q = {c["quantity"]: c for c in f11["compare"]}
    assert (
        q["above the diagonal (Global FC / Global Tx / Modular FC)"]["paper"] == "250 / 267 / 246"
    )
    assert q["unseen bodies"]["ours"] == str(len(bodies))
    # `morphdistill unseen` with the study's seeds gives the same Global FC numbers (commands.txt)
    cmd = next(c for c in (d / "commands.txt").read_text().splitlines() if " unseen " in c)
    args = cmd.replace("RUN", str(run)).split()[1:]
    args[args.index("--out") + 1] = str(tmp_path / "u")
    r = subprocess.run([*CMD, *args], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    cli = json.loads((tmp_path / "u" / "unseen.json").read_text())
    assert cli["unseen_bodies"] == len(bodies)
    assert [b["student"] for b in cli["bodies"]] == pytest.approx(
        [float(r["global_fc_fitness"]) for r in rows]
    )
    assert [b["baseline"] for b in cli["bodies"]] == pytest.approx(
        [float(r["closest_now"]) for r in rows]
    )


@pytest.mark.evogym
def test_report_of_a_real_run_names_every_figure_and_renders(unseen_finetune_run, tmp_path):
    from morphdistill.report.browser import BrowserUnavailable, check_page

    out = tmp_path / "report.html"
    r = subprocess.run(
        [*CMD, "report", str(unseen_finetune_run), "--gifs", "1", "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    page = out.read_text()
    for n in range(2, 13):
        assert f'<section id="fig-{n}"><h2>Figure {n}.' in page
    for n in (10, 11, 12):  # made by this run
        sec = page[page.index(f'id="fig-{n}"') :].split("</section>")[0]
        assert 'class="notrun"' not in sec and "data:image/png;base64," in sec
        assert "Paper and here" in sec
    for n in (2, 5, 9):  # not made: named, with the command
        sec = page[page.index(f'id="fig-{n}"') :].split("</section>")[0]
        assert "not run" in sec and f"reproduce --resume {unseen_finetune_run}" in sec
    assert "The best elites of the map" in page and "on seen bodies" in page
    assert page.count("data:image/gif;base64,") >= 2 + 1 + 1 + 4  # unseen, elite, student, fixed
    try:
        seen = check_page(out)
    except BrowserUnavailable as exc:
        pytest.skip(str(exc))
    assert seen.errors == []
    assert len(seen.images) == page.count('src="data:image/') and seen.ok, seen.images


def test_fig11_verdict_needs_both_tests_and_enough_bodies():
    from morphdistill.experiments.unseen_study import _verdict_11

    rng = np.random.default_rng(0)
    base = rng.normal(-3.0, 0.5, size=40)
    better = model_comparison(base + 0.5 + rng.normal(0, 0.1, 40), base, "Global FC")
    same = model_comparison(base + rng.normal(0, 0.1, 40), base, "Modular FC")
    few = model_comparison(base[:5] + rng.normal(0, 0.1, 5), base[:5], "Global Tx")
    assert _verdict_11({"global_fc": better}).verdict == "agrees"
    v = _verdict_11({"global_fc": better, "modular_fc": same})
    assert v.verdict == "differs" and "Modular FC: above the diagonal on" in v.evidence
    v = _verdict_11({"global_fc": better, "global_tx": few})
    assert v.verdict == "inconclusive" and "fewer than 20 bodies" in v.evidence


def test_against_counts_the_bodies_and_tests_the_paired_differences():
    from scipy import stats

    from morphdistill.experiments.maturity import AGAINST, _against, against_table

    rng = np.random.default_rng(0)
    other = rng.normal(size=40)
    fit = other + rng.normal(0.5, 1.0, size=40)
    fit[3] = np.nan  # a body with no finite return leaves both out
    a = _against(fit, other)
    d = np.delete(fit - other, 3)
    assert a["n"] == 39 and a["better"] == int((d > 0).sum()) and a["student"] == AGAINST
    assert a["median_diff"] == np.median(d)
    assert a["p"] == pytest.approx(stats.wilcoxon(d).pvalue)
    row = {"generation": 5000, "students": {"x": {"against": a}, AGAINST: {}}}
    text = against_table([row])
    assert text.count("\n") == 3 and f"| 5,000 | x | {a['better']} of 39 |" in text


def test_maturity_row_and_table_from_a_real_unseen_run(unseen_finetune_run, capsys):
    from morphdistill.experiments.maturity import (
        against_table,
        main,
        pair_table,
        series_text,
        snapshot,
        table,
        why_table,
    )

    row = snapshot(unseen_finetune_run)
    bodies = json.loads((unseen_finetune_run / "unseen" / "data" / "bodies.json").read_text())
    assert row["unseen"] == len(bodies["bodies"]) and row["cells"] >= 2
    assert set(row["students"]) == {"full_global_fc", "full_modular_fc"}
    for name, s in row["students"].items():
        rets = json.loads((unseen_finetune_run / "unseen" / "data" / f"{name}.json").read_text())
        base = json.loads((unseen_finetune_run / "unseen" / "data" / "closest.json").read_text())
        fit = np.nanmean(np.array(rets["returns"], float), axis=1)
        bfit = np.nanmean(np.array(base["returns"], float), axis=1)
        assert s["won"] == int((fit > bfit).sum()) and s["n"] == len(fit)
        assert sum(g["n"] for g in s["by_distance"].values()) == s["n"]
        assert sum(g["won"] for g in s["by_distance"].values()) == s["won"]
        assert 0.0 <= s["match_or_better"] <= 1.0
        # the paper's students never trained on an unseen body: held out = all of them
        assert s["held_out"] == {"won": s["won"], "n": s["n"]}
        assert s["moving"] == int((fit > row["standing_still"] + 0.5).sum())
        d1 = np.array([b["distance"] == 1 for b in bodies["bodies"]])
        assert np.isclose(s["mean_by_distance"]["1"], np.nanmean(fit[d1]), equal_nan=True)
        pair = json.loads((unseen_finetune_run / "unseen" / "data" / "pair_elite.json").read_text())
        pfit = np.nanmean(np.array(pair["returns"], float), axis=1)
        assert s["vs_pair"]["won"] == int((fit > pfit).sum()) and s["vs_pair"]["n"] == len(fit)
    teachers = json.loads(
        (unseen_finetune_run / "students" / "full_global_fc" / "assessment.json").read_text()
    )["bodies"]
    again = {t["body"]: t["teacher_fitness"] for t in teachers}
    own = np.array([again[b["closest_body"]] for b in bodies["bodies"]], float)
    assert row["baseline"]["kept"] == int((bfit >= own).sum())
    assert row["teachers"]["remeasured_median"] == np.median(list(again.values()))
    assert row["standing_still"] < 0
    text = table([row])
    assert text.count("\n") == 2 + len(row["students"]) and "full_global_fc" in text
    why = why_table([row])
    assert why.count("\n") == 4 + len(row["students"]) and "closest elite" in why
    capsys.readouterr()
    assert main([]) == 2
    assert capsys.readouterr().err.startswith("python -m morphdistill.experiments.maturity STUDY")
    out = unseen_finetune_run.parent / "maturity-out"
    assert main([str(unseen_finetune_run), "--out", str(out)]) == 0
    assert against_table([row]) == ""  # no `wider` student in this run: no third table
    pairs = pair_table([row])
    assert pairs.count("\n") == 2 + len(row["students"]) and "nearer pair elite" in pairs
    assert row["pair_baseline"]["same"] <= row["unseen"]
    assert (out / "maturity.md").read_text() == text + "\n" + why + "\n" + pairs
    assert (out / "maturity.md").read_text() == series_text([row])
    assert json.loads((out / "maturity.json").read_text())[0]["unseen"] == row["unseen"]
    # --keep: a shipped study's rows (its run folder gone) stay, in order of generation; the
    # study given anew replaces its old row
    shipped = json.loads((out / "maturity.json").read_text())
    old = dict(shipped[0], study="unseen-g1", generation=1, cells=7)
    stale = dict(shipped[0], cells=-1)
    (out / "maturity.json").write_text(json.dumps([stale, old]))
    assert (
        main([str(unseen_finetune_run), "--out", str(out), "--keep", str(out / "maturity.json")])
        == 0
    )
    again = json.loads((out / "maturity.json").read_text())
    assert [(r["study"], r["cells"]) for r in again] == [
        ("unseen-g1", 7),
        (row["study"], row["cells"]),
    ]
    assert (out / "maturity.md").read_text() == series_text(again)
    (out / "bad.json").write_text("{not json")
    assert main([str(unseen_finetune_run), "--keep", str(out / "bad.json")]) == 2
