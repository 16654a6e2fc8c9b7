"""Issue 21: a map checkpoint that reads as a file but not as content (a body of material 9) is
named, skipped by `archive show`, and a resume continues from the previous checkpoint."""

from __future__ import annotations

import numpy as np
import pytest

from morphdistill.cli import main
from morphdistill.search.checkpoint import list_checkpoints, read_checkpoint, save_checkpoint

pytestmark = pytest.mark.evogym

RUN = ["--preset", "smoke", "--repeats", "1", "--max-decisions", "2", "--checkpoint-every", "1"]


def _cli(capsys, argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err.strip()


@pytest.mark.parametrize("damage", ["material 9", "cell 700", "inf fitness"])
def test_a_content_corrupt_map_checkpoint_falls_back_to_the_previous_one(tmp_path, capsys, damage):
    run = tmp_path / "map"
    code, _, err = _cli(
        capsys, ["explore", *RUN, "--generations", "2", "--no-progress", "--out", run]
    )
    assert code == 0, err
    (_, older), (gen, newest) = list_checkpoints(run / "checkpoints")[-2:]
    state, meta = read_checkpoint(newest)
    if damage == "material 9":
        state["bodies"] = np.asarray(state["bodies"]).copy()
        state["bodies"].reshape(-1)[0] = 9
    elif damage == "cell 700":
        state["index"] = np.asarray(state["index"]).copy()
        state["index"][0] = 700
    else:
        state["fitness"] = np.asarray(state["fitness"]).copy()
        state["fitness"][0] = np.inf
    save_checkpoint(run / "checkpoints", state, meta, keep=10)
    code, out, err = _cli(capsys, ["archive", "show", run])
    assert code == 0, err
    assert f"generation {gen - 1}," in out
    code, _, err = _cli(capsys, ["explore", "--resume", run, "--generations", "3", "--no-progress"])
    assert code == 0, err
    assert newest.name in err and "does not fit this run" in err
    assert (newest.parent / (newest.name + ".corrupt")).exists()
    assert older.exists()
