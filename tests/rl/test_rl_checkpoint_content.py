"""Issue 21: a TD3 checkpoint whose SB3 model.zip is corrupt (or holds NaN weights) while the
previous one is intact is named and renamed *.corrupt; the resume continues from the previous
checkpoint and ends bit for bit where the uninterrupted run ends."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from morphdistill.cli import main
from morphdistill.controllers import load_controller
from morphdistill.fileio import read_jsonl
from morphdistill.rl import list_checkpoints


def _rows(run):
    return [
        {k: v for k, v in r.items() if k != "wall_time"} for r in read_jsonl(run / "metrics.jsonl")
    ]


def _nan_actor(zip_path) -> None:
    import io
    import zipfile

    import torch

    with zipfile.ZipFile(zip_path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    policy = torch.load(io.BytesIO(members["policy.pth"]), weights_only=True)
    name = next(k for k in policy if k.startswith("actor."))
    policy[name].view(-1)[0] = float("nan")
    buf = io.BytesIO()
    torch.save(policy, buf)
    members["policy.pth"] = buf.getvalue()
    with zipfile.ZipFile(zip_path, "w") as z:
        for n, data in members.items():
            z.writestr(n, data)


@pytest.mark.parametrize("how", ["corrupt zip", "nan actor"])
def test_a_bad_model_zip_resumes_from_the_previous_checkpoint(joint_run, tmp_path, how):
    run = tmp_path / "run"
    shutil.copytree(joint_run, run)
    assert [s for s, _ in list_checkpoints(run)] == [100, 200]
    newest = list_checkpoints(run)[-1][1]
    model = newest / "model.zip"
    if how == "corrupt zip":
        data = bytearray(model.read_bytes())
        data[len(data) // 2 : len(data) // 2 + 64] = bytes(64)  # CRC and content damaged
        model.write_bytes(bytes(data))
    else:
        _nan_actor(model)
    assert main(["train-td3", "--resume", str(run), "--no-progress"]) == 0
    err = (run / "log.txt").read_text()  # the run's log (and stderr) name the bad checkpoint
    said = "is truncated or corrupt" if how == "corrupt zip" else "does not fit this run"
    assert f"checkpoint {newest} {said}" in err, err
    assert "falling back to the previous checkpoint" in err
    assert newest.with_name(newest.name + ".corrupt").is_dir()  # kept for inspection
    assert "resumed from ckpt-0000000100" in (run / "log.txt").read_text()
    assert [s for s, _ in list_checkpoints(run)] == [100, 200]  # 200 trained again ...
    assert _rows(run) == _rows(joint_run)  # ... to the same curves and actor, bit for bit
    np.testing.assert_array_equal(
        load_controller(run / "actor.npz")[1], load_controller(joint_run / "actor.npz")[1]
    )


def test_no_good_td3_checkpoint_is_one_line_exit_2(joint_run, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(joint_run, run)
    for _, path in list_checkpoints(run):
        (path / "model.zip").write_bytes(b"not a zip")
    assert main(["train-td3", "--resume", str(run), "--no-progress"]) == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert "no readable checkpoint" in last and "start over from step 0" in last
    assert "ckpt-0000000100" in last and "ckpt-0000000200" in last
    assert list_checkpoints(run) == []
