"""One error base: every error class of the package derives from MorphdistillError, and the CLI
turns any of them into exit code 2 with one line."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import morphdistill
from morphdistill.errors import MorphdistillError, UsageError

ROOT = Path(morphdistill.__file__).parent
# The web app's own errors become HTTP answers, not exit codes.
NOT_CLI = ("morphdistill.serve.",)


def _modules_defining_classes() -> list[str]:
    out = []
    for p in sorted(ROOT.rglob("*.py")):
        parts = p.relative_to(ROOT.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        tree = ast.parse(p.read_text())
        if any(isinstance(n, ast.ClassDef) for n in tree.body) and not name.startswith(NOT_CLI):
            out.append(name)
    return out


def test_every_error_class_derives_from_the_base():
    found = []
    for name in _modules_defining_classes():
        mod = importlib.import_module(name)
        for obj in vars(mod).values():
            if (
                isinstance(obj, type)
                and issubclass(obj, BaseException)
                and obj.__module__ == name
                and obj is not MorphdistillError
            ):
                found.append(obj)
                assert issubclass(obj, MorphdistillError), f"{name}.{obj.__name__}"
    assert len(found) >= 20  # the walk saw the package's errors
    # the builtin bases stay, so existing `except ValueError` clauses keep catching them
    from morphdistill.bodies import InvalidBodyError
    from morphdistill.evaluation.executors import ExecutorError

    assert issubclass(InvalidBodyError, ValueError)
    assert issubclass(ExecutorError, RuntimeError)
    assert issubclass(UsageError, MorphdistillError)


def test_the_cli_turns_any_package_error_into_exit_2_with_one_line(monkeypatch, capsys):
    import argparse

    from morphdistill import cli
    from morphdistill.search.checkpoint import CheckpointError

    def fail(args: argparse.Namespace) -> int:
        raise CheckpointError("RUN/ckpt-000000003.npz: not a checkpoint; delete it")

    class Parser:
        def parse_args(self, argv):
            return argparse.Namespace(func=fail)

    monkeypatch.setattr(cli, "build_parser", Parser)
    assert cli.main([]) == 2
    assert capsys.readouterr().err == "RUN/ckpt-000000003.npz: not a checkpoint; delete it\n"


@pytest.mark.parametrize("argv", [["evaluate", "--task", "nowhere", "--body", "biped"]])
def test_a_library_error_reaches_the_terminal_as_its_message(argv, capsys):
    from morphdistill.cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert "nowhere" in err
