"""Issue 40 item 6 (in part): the command line describes itself — ``--version``, a description
for every command, a help text for every option and its default, no checkout paths."""

from __future__ import annotations

import argparse

import pytest

import gtau_runtime as gt
from gtau_runtime import cli


def _parsers(parser: argparse.ArgumentParser, path: str = "gtau"):
    """(command path, parser) of ``gtau`` and every subcommand below it."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from _parsers(child, f"{path} {name}")


def test_version(capsys):
    with pytest.raises(SystemExit) as done:
        cli.main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.strip() == f"gtau {gt.__version__}"


def test_every_command_and_option_says_what_it_is():
    """Every command a description; every option a help text that names its default (options
    whose default is None or a flag's False excepted: nothing to name)."""
    missing = []
    for path, parser in _parsers(cli.build_parser()):
        if path != "gtau" and not parser.description:
            missing.append(f"{path}: no description")
        for action in parser._actions:
            if not action.option_strings or action.help == argparse.SUPPRESS:
                continue
            name = f"{path} {action.option_strings[-1]}"
            if not action.help:
                missing.append(f"{name}: no help")
            elif action.default not in (None, False, argparse.SUPPRESS) and "default" not in action.help:
                missing.append(f"{name}: no default in its help")
    assert not missing, missing


@pytest.mark.parametrize("argv", [["identify", "--help"], ["plot", "estimates", "--help"], ["build-c", "--help"]])
def test_help_texts_are_rendered_for_a_wheel_user(argv, capsys):
    """No ``%%`` left by argparse's formatting, no checkout path as a default."""
    with pytest.raises(SystemExit):
        cli.main(argv)
    text = " ".join(capsys.readouterr().out.split())  # as one line: argparse wraps the texts
    assert "%%" not in text and "geometry/gantry_tau.toml" not in text
    assert "the packaged gantry_tau geometry" in text
    if argv[1] == "estimates":
        assert "95 % confidence" in text
