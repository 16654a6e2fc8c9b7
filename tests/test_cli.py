import json
import subprocess
import sys

import pytest

from morphdistill import __version__
from morphdistill.cli import main


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "morphdistill", *args], capture_output=True, text=True
    )


def test_help_and_version():
    out = run("--help")
    assert out.returncode == 0 and "body" in out.stdout and "evaluate" in out.stdout
    out = run("--version")
    assert out.returncode == 0 and out.stdout.strip() == f"morphdistill {__version__}"


def test_body_check_biped(capsys):
    assert main(["body", "check", "biped"]) == 0
    out = capsys.readouterr().out
    assert "voxels: 18" in out and "active: 18" in out and "valid: yes" in out
    assert "3 3 . 3 3" in out


def test_body_check_text_form(capsys):
    assert main(["body", "check", "...../...../...../33333/4.2.1"]) == 0
    out = capsys.readouterr().out
    assert "voxels: 8" in out and "active: 6" in out


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("33333/...../...../...../33333", "invalid body: not connected"),
        ("dog", "invalid body: unknown body name 'dog'"),
        ("33/33", "invalid body: body text must be 5 rows of 5 characters"),
        ("...../...../...../...../11111", "invalid body: too few actuators"),
    ],
)
def test_body_check_invalid_exits_2_with_one_line(body, message):
    out = run("body", "check", body)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(message), out.stderr
    assert "Traceback" not in out.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--task", "swimmer", "--body", "worm"], "unknown task 'swimmer'"),
        (["--body", "33333/...../...../...../33333"], "invalid body: not connected"),
        (["--body", "worm", "--controller", "/no/such.npz"], "controller file not found"),
        (["--body", "worm", "--kind", "lstm"], "unknown controller kind 'lstm'"),
        (["--body", "worm", "--backend", "gpu"], "unknown backend 'gpu'"),
    ],
)
def test_evaluate_bad_input_exits_2(args, message):
    out = run("evaluate", *args)
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip().splitlines() == [out.stderr.strip()]
    assert message in out.stderr


def test_evaluate_unreadable_and_mismatched_controller(tmp_path):
    import numpy as np

    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    out = run("evaluate", "--body", "worm", "--controller", str(bad))
    assert out.returncode == 2 and "cannot read controller file" in out.stderr
    wrong = tmp_path / "wrong.npz"
    np.savez(wrong, kind=np.array("global_fc"), params=np.zeros(10), meta=np.array("{}"))
    out = run("evaluate", "--body", "worm", "--controller", str(wrong))
    assert out.returncode == 2 and "needs 7289 parameters" in out.stderr


@pytest.mark.evogym
def test_evaluate_json_is_finite_and_repeatable():
    args = [
        "evaluate",
        "--task",
        "walker",
        "--body",
        "biped",
        "--controller",
        "random",
        "--repeats",
        "2",
        "--seed",
        "0",
        "--json",
        "--max-decisions",
        "10",
    ]
    first, second = run(*args), run(*args)
    assert first.returncode == 0, first.stderr
    a, b = json.loads(first.stdout), json.loads(second.stdout)
    rets = a["results"][0]["returns"]
    assert len(rets) == 2 and all(isinstance(v, float) for v in rets)
    assert a == b


@pytest.mark.evogym
def test_evaluate_saved_controller(tmp_path):
    import numpy as np

    from morphdistill.controllers import init_params, save_controller

    path = save_controller(
        tmp_path / "c.npz", "global_fc", init_params("global_fc", np.random.default_rng(1))
    )
    out = run(
        "evaluate",
        "--body",
        "worm",
        "--controller",
        str(path),
        "--repeats",
        "1",
        "--max-decisions",
        "3",
        "--json",
    )
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["results"][0]["decisions"] == [3]


def test_closed_pipe_is_not_a_traceback():
    # Print many lines into a reader that stops after one (`morphdistill ... | head -1`).
    code = (
        "import sys\n"
        "from morphdistill import cli\n"
        "def spam(args):\n"
        "    for _ in range(100000):\n"
        "        print('x' * 80)\n"
        "    return 0\n"
        "cli._body_check = spam\n"
        "sys.exit(cli.main(['body', 'check', 'biped']))\n"
    )
    p = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    assert p.stdout.readline().strip() == b"x" * 80  # the long writer really ran
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait() == 0
    assert "Traceback" not in err
