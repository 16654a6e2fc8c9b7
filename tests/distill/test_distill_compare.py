"""`python -m morphdistill.distill.compare`: recipes side by side on one map, the same dataset
and the same teacher runs (the measurement behind docs/distill.md, issue 12)."""

from __future__ import annotations

import json

import pytest

pytestmark = pytest.mark.evogym


def test_compare_measures_a_named_recipe_beside_the_paper(tiny_map, tmp_path):
    from morphdistill.distill.compare import main

    out = tmp_path / "cmp"
    argv = ["--map", str(tiny_map), "--out", str(out), "--episodes", "1", "--runs", "2"]
    argv += ["--steps", "20", "--max-decisions", "5", "--workers", "1"]
    assert main([*argv, "--remedies", "paper,recipe:wide"]) == 0
    rows = {r["remedy"]: r for r in json.loads((out / "summary.json").read_text())["rows"]}
    assert set(rows) == {"paper", "recipe:wide"}
    cfg = json.loads((out / "recipe-wide" / "config.json").read_text())["config"]
    assert (cfg["recipe"], cfg["model"], cfg["loss"], cfg["dtype"]) == (
        "wide",
        "global_fc_w256_d2",
        "actuators",
        "float32",
    )
    # Same dataset file (a fork), same bodies, same teacher runs.
    assert (out / "recipe-wide" / "dataset.h5").stat().st_ino == (
        out / "paper" / "dataset.h5"
    ).stat().st_ino
    a, b = (json.loads((out / n / "assessment.json").read_text()) for n in ("paper", "recipe-wide"))
    assert [x["teacher_returns"] for x in a["bodies"]] == [
        x["teacher_returns"] for x in b["bodies"]
    ]
    assert rows["paper"]["bodies"] == rows["recipe:wide"]["bodies"] == len(a["bodies"]) > 0
    # A second call resumes: nothing is retrained or reassessed.
    before = (out / "recipe-wide" / "assessment.json").stat().st_mtime_ns
    assert main([*argv, "--remedies", "paper,recipe:wide"]) == 0
    assert (out / "recipe-wide" / "assessment.json").stat().st_mtime_ns == before


def test_compare_refuses_an_unknown_remedy():
    from morphdistill.distill.compare import remedy_values

    with pytest.raises(SystemExit, match="unknown remedy 'widest'"):
        remedy_values("widest", 100)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--remedies", "paper,widest"], "unknown remedy 'widest'"),
        (["--remedies", "recipe:nope"], "unknown recipe 'nope'"),
        (["--episodes", "0"], r"--episodes must be in \[1, 10000\]; got '0'"),
        (["--runs", "0"], r"--runs must be in \[1, 1000\]; got '0'"),
        (["--workers", "0"], r"--workers must be in \[1, 1024\]"),
        (["--max-decisions", "1000"], r"--max-decisions must be in \[0, 100\]"),
        (["--single", "1,x"], r"--single must be teacher ranks"),
    ],
)
def test_compare_bad_input_is_one_line_before_anything_is_written(
    tiny_map, tmp_path, extra, message
):
    from morphdistill.distill.compare import main
    from morphdistill.errors import UsageError

    out = tmp_path / "cmp"
    with pytest.raises(UsageError, match=message):
        main(["--map", str(tiny_map), "--out", str(out), *extra])
    with pytest.raises(UsageError, match="does not exist"):
        main(["--map", str(tmp_path / "nothing"), "--out", str(out)])
    assert not out.exists()


def test_compare_is_a_subcommand_on_the_validation_layer(tmp_path, capsys):
    from morphdistill.cli import main

    out = tmp_path / "cmp"
    assert (
        main(["compare", "--map", str(tmp_path / "nomap"), "--out", str(out), "--runs", "0"]) == 2
    )
    err = capsys.readouterr().err.strip()
    assert err == "morphdistill compare: --runs must be in [1, 1000]; got '0'" and not out.exists()
    assert main(["compare", "--map", str(tmp_path / "nomap"), "--out", str(out)]) == 2
    assert "nomap" in capsys.readouterr().err and not out.exists()
