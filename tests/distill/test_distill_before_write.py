"""Issue 21: `distill` checks what it can before its first write (the device, the dataset's memory,
the recordings folder), and `--resume` takes the options that only say where and how it trains."""

from __future__ import annotations

import json
import re

import pytest

from morphdistill.cli import main

pytestmark = pytest.mark.evogym

TINY = ["--preset", "smoke", "--teachers", "best:2", "--steps", "4", "--episodes", "1"]
TINY += ["--max-decisions", "2", "--val-every", "2", "--checkpoint-every", "2", "--no-progress"]


def _cli(capsys, argv) -> tuple[int, str]:
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err.strip()


def test_cuda_without_a_gpu_fails_before_anything_is_written(tiny_map, tmp_path, capsys):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    out = tmp_path / "d"
    code, err = _cli(
        capsys, ["distill", "--map", tiny_map, *TINY, "--device", "cuda", "--out", out]
    )
    assert code == 2 and len(err.splitlines()) == 1, err
    assert re.search(r"device = cuda but torch sees no GPU; use --device cpu or auto", err), err
    assert not out.exists()


def test_a_dataset_past_the_machines_memory_fails_before_recording(
    tiny_map, tmp_path, capsys, monkeypatch
):
    from morphdistill import validation as V

    monkeypatch.setattr(V, "physical_memory", lambda: 1000)
    out = tmp_path / "d"
    code, err = _cli(capsys, ["distill", "--map", tiny_map, *TINY, "--out", out])
    assert code == 2 and len(err.splitlines()) == 1, err
    assert re.search(r"the dataset \(2 teachers x 1 episodes x 2 decisions\) would need", err), err
    assert not out.exists()


def test_a_recordings_path_that_is_a_file_fails_before_anything_is_written(
    tiny_map, tmp_path, capsys
):
    (tmp_path / "rec").write_text("x")
    out = tmp_path / "d"
    argv = ["distill", "--map", tiny_map, *TINY, "--recordings", tmp_path / "rec", "--out", out]
    code, err = _cli(capsys, argv)
    assert code == 2 and len(err.splitlines()) == 1, err
    assert re.search(r"--recordings .*rec: expected a folder; it is a file", err), err
    assert not out.exists()


def test_resume_takes_the_device_and_the_thread_count(tiny_map, tmp_path, capsys):
    out = tmp_path / "d"
    assert _cli(capsys, ["distill", "--map", tiny_map, *TINY, "--out", out])[0] == 0
    argv = ["distill", "--resume", out, "--steps", "6", "--device", "cpu", "--torch-threads", "2"]
    code, err = _cli(capsys, [*argv, "--no-progress"])
    assert code == 0, err
    cfg = json.loads((out / "config.json").read_text())["config"]
    assert (cfg["steps"], cfg["device"], cfg["torch_threads"]) == (6, "cpu", 2)
    # what defines the run is still refused
    code, err = _cli(capsys, ["distill", "--resume", out, "--episodes", "3"])
    assert code == 2 and re.search(r"drop --episodes \(with --resume only --steps, --device", err)


def test_dagger_between_teachers_with_one_teacher_fails_before_anything_is_written(
    tiny_map, tmp_path, capsys
):
    cfg = tmp_path / "c.toml"
    cfg.write_text('dagger_iters = 1\ndagger_bodies = "between"\n')
    out = tmp_path / "d"
    argv = ["distill", "--map", tiny_map, *TINY, "--teachers", "best:1", "--config", cfg]
    code, err = _cli(capsys, [*argv, "--out", out])
    assert code == 2 and len(err.splitlines()) == 1, err
    assert "dagger_bodies = 'between' needs at least 2 teachers" in err and "has 1" in err, err
    assert not out.exists()
