"""`morphdistill serve`'s start-up refusals: one line, exit 2, before anything listens."""

from __future__ import annotations

import socket

import pytest

from morphdistill.cli import main


def _serve(capsys, *args: str) -> tuple[int, str]:
    code = main(["serve", *args])
    return code, capsys.readouterr().err.strip()


def test_a_missing_folder_or_a_file_is_refused(tmp_path, capsys):
    code, err = _serve(capsys, str(tmp_path / "nope"))
    assert code == 2 and err == f"serve: RUN {tmp_path / 'nope'} does not exist"
    (tmp_path / "f.npz").write_bytes(b"x")
    code, err = _serve(capsys, str(tmp_path / "f.npz"))
    assert code == 2 and err.endswith("is a file, not a folder")


def test_a_folder_with_nothing_to_show_is_refused_with_the_reason(tmp_path, capsys):
    (tmp_path / "junk.npz").write_bytes(b"not a controller")
    code, err = _serve(capsys, str(tmp_path))
    assert code == 2
    assert "is not an explore or distill run and holds no usable controller file" in err
    assert "junk.npz: cannot read controller file" in err and "\n" not in err


def test_a_distill_run_without_its_student_is_refused(tmp_path, capsys):
    (tmp_path / "config.json").write_text('{"kind": "distill", "task": "walker", "map": "m"}')
    code, err = _serve(capsys, str(tmp_path))
    assert code == 2 and err.endswith("has no student.npz yet (still training?)")


def test_a_taken_port_is_refused(tmp_path, capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        code, err = _serve(capsys, "--port", str(port))
    assert code == 2 and err.startswith(f"serve: cannot listen on 127.0.0.1:{port}: ")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--port", "0"], "--port"),
        (["--workers", "0"], "--workers"),
        (["--timeout", "0"], "--timeout"),
    ],
)
def test_options_out_of_range_are_refused(capsys, args, message):
    code, err = _serve(capsys, *args)
    assert code == 2 and message in err
