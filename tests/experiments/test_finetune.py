"""The finetuning study (Fig. 12): the speed metric on hand-made curves; end to end at smoke."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from morphdistill.experiments.finetune import (
    chosen_bodies,
    generations_to_final,
    generations_to_fraction,
    run_seed,
)


def test_generations_to_fraction_on_hand_made_curves():
    # start -5, final -1: a gain of 4; 90% = 3.6 (reached at -1.4), 95% = 3.8, 99% = 3.96
    best = [-5.0, -4.0, -2.0, -1.5, -1.3, -1.1, -1.0, -1.0]
    assert generations_to_fraction(best, 0.90) == 4  # -1.3 - (-5) = 3.7 >= 3.6; -1.5 gives 3.5
    assert generations_to_fraction(best, 0.95) == 5  # 3.9 >= 3.8
    assert generations_to_fraction(best, 0.99) == 6  # 4.0 >= 3.96; 3.9 is not
    assert generations_to_fraction(best, 0.0) == 0
    assert generations_to_fraction(best, 1.0) == 6  # the first generation at the final value
    # positive fitness: the same definition (the gain from the start), not q * final
    assert generations_to_fraction([1.0, 1.5, 2.0, 3.0], 0.5) == 2  # gain 2; 1.0 reached at g=2
    # a run that never improves reaches its final at once
    assert generations_to_fraction([-2.0, -2.0, -2.0], 0.95) == 0
    # a noisy dip never counts: the curve is taken as best-so-far
    # (gain 2.1: 99% = 2.079 only at g = 3; 95% = 1.995 already at g = 1 with 2.0)
    assert generations_to_fraction([-3.0, -1.0, -2.5, -0.9], 0.99) == 3
    assert generations_to_fraction([-3.0, -1.0, -2.5, -0.9], 0.95) == 1
    assert math.isnan(generations_to_fraction([-3.0, float("nan"), -1.0], 0.9))


def test_generations_to_fraction_rejects_bad_input():
    with pytest.raises(ValueError, match="q must be in"):
        generations_to_fraction([0.0, 1.0], 1.5)
    with pytest.raises(ValueError, match="non-empty 1-d"):
        generations_to_fraction([], 0.9)


def test_bodies_are_spread_and_seeds_are_per_body_and_task():
    assert chosen_bodies(10, 0).tolist() == list(range(10))
    assert chosen_bodies(10, 3).tolist() == [0, 4, 9]  # round(4.5) = 4 (banker's rounding)
    assert chosen_bodies(3, 5).tolist() == [0, 1, 2]
    seeds = {run_seed(0, b, t) for b in range(5) for t in range(2)}
    assert len(seeds) == 10 and run_seed(0, 1, 1) == run_seed(0, 1, 1)


@pytest.mark.evogym
def test_finetune_study_at_smoke(unseen_finetune_run):
    run = unseen_finetune_run
    d = run / "finetune"
    doc = json.loads((d / "study.json").read_text())
    (fig,) = doc["figures"]
    assert fig["number"] == 12 and fig["verdict"] == "not judged"  # smoke: always
    assert [p.split("/")[-1] for p in fig["images"]] == ["fig12_box.png", "fig12_curves.png"]
    for img in fig["images"]:
        assert (d / img).read_bytes()[:4] == b"\x89PNG"
    tasks = doc["configs"]["finetune"]["tasks"]
    assert tasks == ["walker", "bridgewalker"]
    # per task one rank-sum for 90/95/99% of final (paper), of own improvement (ours), final
    names = [s["name"] for s in fig["stats"]]
    assert len(names) == 14 and all(s["test"] == "ranksums" for s in fig["stats"])
    assert (
        sum("of final" in n for n in names) == 6 and sum("final fitness" in n for n in names) == 2
    )
    rows = list(csv.DictReader((d / "tables" / "finetune_runs.csv").open()))
    n_bodies = fig["sample_sizes"]["unseen bodies"]
    assert len(rows) == 2 * 2 * n_bodies >= 4
    for r in rows:
        # each run's metric recomputed from its own metrics.jsonl
        folder = d / "runs" / r["task"] / f"body{int(r['body_index']):03d}_{r['init']}"
        best = [
            json.loads(x)["best_ever"] for x in (folder / "metrics.jsonl").read_text().splitlines()
        ]
        assert len(best) == doc["configs"]["finetune"]["generations"] >= 2
        assert float(r["g95_of_improvement"]) == generations_to_fraction(best, 0.95)
        paper = generations_to_final(best, 0.95)
        assert (r["p95_of_final"] == "") if np.isnan(paper) else float(r["p95_of_final"]) == paper
        assert float(r["final_fitness"]) == pytest.approx(max(best), rel=1e-5)
        cfg = json.loads((folder / "config.json").read_text())
        cfg = cfg.get("config", cfg)
        assert cfg["task"].startswith(r["task"]) and cfg["bodies"] == [r["body"]]
        assert cfg["init_params"].endswith(
            "student.npz" if r["init"] == "student" else f"closest_{int(r['body_index']):03d}.npz"
        )
    # both starts of one (body, task) share the AFPO seed; the starts differ
    for task in tasks:
        pair = [r for r in rows if r["task"] == task and r["body_index"] == rows[0]["body_index"]]
        seeds = {
            json.loads(
                (
                    d
                    / "runs"
                    / task
                    / f"body{int(r['body_index']):03d}_{r['init']}"
                    / "config.json"
                ).read_text()
            )
            .get("config", {})
            .get("seed")
            for r in pair
        }
        assert len(seeds) == 1
    assert np.isfinite([float(r["start_fitness"]) for r in rows]).all()


def test_the_papers_metric_and_ours_on_hand_made_curves():
    from morphdistill.experiments.finetune import generations_to_final, generations_to_fraction

    # a good start: 0.9 at g 0, final 1.0 -> the paper's 90% at g 0, ours (of the improvement
    # 0.9 -> 1.0) only at g 3
    good = np.array([0.9, 0.92, 0.95, 0.995, 1.0])
    assert generations_to_final(good, 0.90) == 0.0
    assert generations_to_final(good, 0.95) == 2.0
    assert generations_to_final(good, 0.99) == 3.0
    assert generations_to_fraction(good, 0.90) == 3.0
    # a poor start: -1 -> 2: the paper's 90% of 2 (1.8) at g 3, ours (2.7 of 3) at g 3 too
    poor = np.array([-1.0, 0.0, 1.0, 1.9, 2.0])
    assert generations_to_final(poor, 0.90) == 3.0
    assert generations_to_fraction(poor, 0.90) == 3.0
    # a noisy dip does not count as reaching later: best-so-far
    assert generations_to_final(np.array([0.1, 0.5, 0.3, 1.0]), 0.5) == 1.0
    # a final that is not positive has no "q of final": NaN, left out
    assert np.isnan(generations_to_final(np.array([-3.0, -2.5, -2.0]), 0.9))
    assert generations_to_fraction(np.array([-3.0, -2.5, -2.0]), 0.9) == 2.0
    assert np.isnan(generations_to_final(np.array([0.5, np.nan]), 0.9))
    with pytest.raises(ValueError, match="q must be in"):
        generations_to_final(good, 1.5)


# ---- the runs of a task as shard stages ---------------------------------------------------------


def _ctx(preset: str, **finetune):
    from pathlib import Path

    from morphdistill.experiments import framework as F

    settings = F.load_settings(preset)
    settings.setdefault("finetune", {}).update(finetune)
    return F.Context(Path("RUN"), "study", ("finetune",), preset, "walker", 0, settings)


def test_shards_take_every_body_once_in_order():
    from morphdistill.experiments.finetune import shard

    for n in (0, 1, 5, 357, 400):
        for k in (1, 2, 7, 357):
            parts = [shard(list(range(n)), j, k) for j in range(k)]
            assert [i for p in parts for i in p] == list(range(n))
            assert max(map(len, parts)) - min(map(len, parts)) <= 1


def test_a_task_is_one_stage_per_body_then_a_light_gathering():
    from morphdistill.experiments import finetune as FT

    split = {s.name: s for s in FT.stages(_ctx("paper"))}
    whole = {s.name: s for s in FT.stages(_ctx("paper", bodies_per_stage=0))}
    for task in ("walker", "bridgewalker"):
        shards = [s for s in split.values() if s.part_of == f"finetune/{task}"]
        assert [s.name for s in shards] == [f"finetune/{task}/shard-{k}" for k in range(357)]
        assert all(s.needs == whole[f"finetune/{task}"].needs for s in shards)
        gather = split[f"finetune/{task}"]
        assert set(gather.needs) == set(whole[f"finetune/{task}"].needs) | {s.name for s in shards}
        assert gather.cost == 0.0 and gather.commands == whole[f"finetune/{task}"].commands
        # the shards cost what the one stage did
        assert sum(s.cost for s in shards) == pytest.approx(whole[f"finetune/{task}"].cost)
    assert not any(s.part_of for s in whole.values())
    # 10 bodies, 4 a stage: 3 shards (4, 3, 3 bodies)
    ctx = _ctx("smoke", bodies=10, bodies_per_stage=4)
    assert FT.n_shards(ctx) == 3 and FT.settings(ctx)["bodies"] == 10
    assert "bodies_per_stage" not in FT.settings(ctx)  # no setting of the results


def test_bodies_per_stage_is_checked():
    from morphdistill.experiments import finetune as FT
    from morphdistill.experiments.framework import StudyError

    for bad in (-1, 1.5, "2", True):
        with pytest.raises(StudyError, match=r"\[smoke.finetune\] bodies_per_stage must be an int"):
            FT.stages(_ctx("smoke", bodies_per_stage=bad))


def _tables(root) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and (p.parent.name == "tables" or p.name in ("stats.json", "study.json"))
    }


def _set_split(run, per: int | None) -> None:
    """Set (or, for None, drop as a run made before the split has none) bodies_per_stage in a
    run's config.json: the resumed run's stages follow it."""
    doc = json.loads((run / "config.json").read_text())
    ft = doc["settings"].setdefault("finetune", {})
    ft.pop("bodies_per_stage", None)
    if per is not None:
        ft["bodies_per_stage"] = per
    (run / "config.json").write_text(json.dumps(doc, indent=1))


def _stages(run) -> list[str]:
    return [json.loads(x)["stage"] for x in (run / "stages.jsonl").read_text().splitlines()]


@pytest.mark.full
@pytest.mark.evogym
@pytest.mark.slow
def test_shards_give_the_one_stage_tables_and_an_old_run_resumes(tmp_path, monkeypatch):
    import shutil

    from morphdistill.experiments import framework as F

    load = F.load_settings

    def three_bodies(preset):  # the smoke preset on 3 bodies: 3 shards per task
        s = load(preset)
        s["finetune"] = {**s.get("finetune", {}), "bodies": 3}
        return s

    monkeypatch.setattr(F, "load_settings", three_bodies)
    quiet = {"echo": lambda m: None}
    # map, student, bodies, inits once; then three copies go on with three layouts of the runs
    base = tmp_path / "base"
    inits = 1 + _plan_names(base).index("finetune/inits")
    F.run_studies(base, ["finetune"], preset="smoke", stop_after=inits, **quiet)
    runs = {k: tmp_path / k for k in ("whole", "split", "old")}
    for run in runs.values():
        shutil.copytree(base, run)
    _set_split(runs["whole"], 0)  # one stage per task, as before the split
    F.run_studies(runs["whole"], resume=True, **quiet)
    F.run_studies(runs["split"], resume=True, **quiet)
    # a run made before the split: finetune/walker done as one stage, then resumed by today's code
    _set_split(runs["old"], 0)
    F.run_studies(runs["old"], resume=True, stop_after=inits + 1, **quiet)
    assert _stages(runs["old"])[-1] == "finetune/walker"
    _set_split(runs["old"], None)
    walker = runs["old"] / "runs" / "walker"
    before = {p: p.stat().st_mtime_ns for p in walker.rglob("*") if p.is_file()}
    F.run_studies(runs["old"], resume=True, **quiet)
    assert {p: p.stat().st_mtime_ns for p in walker.rglob("*") if p.is_file()} == before
    old = _stages(runs["old"])
    assert not any(n.startswith("finetune/walker/") for n in old)  # covered by finetune/walker
    assert [n for n in old if n.startswith("finetune/bridgewalker/")] == [
        f"finetune/bridgewalker/shard-{k}" for k in range(3)
    ]
    split = _stages(runs["split"])
    assert sum(n.startswith("finetune/walker/shard-") for n in split) == 3
    assert not any("/shard-" in n for n in _stages(runs["whole"]))
    whole = _tables(runs["whole"])
    assert len(whole) == 4
    assert _tables(runs["split"]) == whole and _tables(runs["old"]) == whole
    doc = json.loads((runs["split"] / "study.json").read_text())
    assert doc["stages"][-2:] == ["finetune/walker", "finetune/bridgewalker"]


def _plan_names(root) -> list[str]:
    from morphdistill.experiments import framework as F

    ctx = F.Context(root, "study", ("finetune",), "smoke", "walker", 0, F.load_settings("smoke"))
    return [s.name for s in F.plan(ctx)]


@pytest.mark.full
@pytest.mark.evogym
@pytest.mark.slow
def test_a_run_starts_one_process_pool_for_all_its_runs(tmp_path, monkeypatch):
    """Every AFPO run of the finetuning stages (and their assessments) uses the run's one process
    pool, and the tables equal those of a serial run."""
    import shutil

    from morphdistill.evaluation import executors as E
    from morphdistill.experiments import framework as F

    quiet = {"echo": lambda m: None}
    base = tmp_path / "base"
    F.run_studies(base, ["finetune"], preset="smoke", stop_after=4, **quiet)
    pooled, serial = tmp_path / "pooled", tmp_path / "serial"
    shutil.copytree(base, pooled)
    shutil.copytree(base, serial)
    built, init = [], E.ProcessExecutor.__init__

    def counted(self, *a, **kw):
        built.append(self)
        init(self, *a, **kw)

    monkeypatch.setattr(E.ProcessExecutor, "__init__", counted)
    F.run_studies(pooled, resume=True, executor={"executor": "process", "workers": 2}, **quiet)
    runs = list((pooled / "runs").rglob("best_controller.npz"))
    assert len(runs) >= 4  # several AFPO runs, so one pool is not one run's pool
    assert len(built) == 1
    F.run_studies(serial, resume=True, **quiet)
    assert _tables(pooled) == _tables(serial)
