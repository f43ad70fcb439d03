"""Usage errors (argparse's complaints) are one line ``skinrender: error: ...`` with exit 2, for every command
(issue 21: usage errors printed without the ``skinrender: error:`` prefix)."""

from __future__ import annotations

import argparse

import pytest

from skinrender.cli.main import build_parser, main


def _commands(parser: argparse.ArgumentParser, prefix=()) -> list[tuple[str, ...]]:
    """Every leaf command path of the parser (``("study", "power")``, ``("animate",)``, ...)."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return [prefix]
    out = []
    for name, sub in subs[0].choices.items():
        out += _commands(sub, prefix + (name,))
    return out


COMMANDS = _commands(build_parser())


def test_every_command_is_found():
    assert {("animate",), ("fit-spectrum",), ("study", "power"), ("dataset", "build")} <= set(COMMANDS)


def _one_error_line(capsys, argv) -> str:
    assert main(list(argv)) == 2
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and out == "", (argv, out, err)
    assert lines[0].startswith("skinrender: error: "), lines[0]
    return lines[0]


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_an_unknown_option_is_one_error_line(capsys, command):
    line = _one_error_line(capsys, [*command, "--no-such-option-xyz"])
    assert f"skinrender {' '.join(command)} --help" in line


@pytest.mark.parametrize("argv", [[], ["study"], ["dataset"], ["no-such-command"], ["--no-such-flag"]])
def test_missing_or_unknown_commands_are_one_error_line(capsys, argv):
    _one_error_line(capsys, argv)
