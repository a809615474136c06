"""``--help`` of every command: brackets shown as written, prose unwrapped, completion offered."""

from __future__ import annotations

import re
import shlex

import pytest
from typer.main import get_command
from typer.testing import CliRunner

from ecobench.cli.app import _unwrap, app


def _commands(group=None, prefix=()):
    group = group or get_command(app)
    for name, cmd in getattr(group, "commands", {}).items():
        if getattr(cmd, "commands", None):
            yield from _commands(cmd, prefix + (name,))
        else:
            yield prefix + (name,), cmd


COMMANDS = list(_commands())


@pytest.mark.parametrize("words,cmd", COMMANDS, ids=[" ".join(w) for w, _ in COMMANDS])
def test_brackets_in_help_are_shown(words, cmd):
    out = CliRunner().invoke(app, [*words, "--help"], env={"COLUMNS": "240"}).stdout
    texts = [cmd.help or ""] + [getattr(p, "help", None) or "" for p in cmd.params]
    for text in texts:
        for word in re.findall(r"\\?\[([A-Za-z_.]+)\]", text):
            assert f"[{word}]" in out, (words, word)


def test_prose_is_unwrapped_and_examples_keep_their_lines():
    text = "First line\nof a paragraph.\n\nSecond\nparagraph.\n\nExamples:\n\n  ecobench run-trip\n  ecobench run-trip --json"
    assert _unwrap(text) == ("First line of a paragraph.\n\nSecond paragraph.\n\nExamples:\n\n"
                             "  ecobench run-trip\n  ecobench run-trip --json")


def test_shell_completion_is_offered():
    out = CliRunner().invoke(app, ["--help"], env={"COLUMNS": "200"}).stdout
    assert "--install-completion" in out and "--show-completion" in out


def _examples(cmd) -> list[str]:
    lines = [line.strip().removeprefix("Example: ") for line in (cmd.help or "").splitlines()]
    return [line for line in lines if line.startswith("ecobench ")]


@pytest.mark.parametrize("words,cmd", COMMANDS, ids=[" ".join(w) for w, _ in COMMANDS])
def test_help_examples_name_no_file_of_the_repository(words, cmd):
    """An example works after ``pip install`` in an empty folder: its inputs come from
    ``ecobench datasets path`` or from an earlier example of the same help, never from a path of
    the source tree (the installed-wheel test runs them all)."""
    written: set[str] = set()
    for line in _examples(cmd):
        assert "datasets/" not in line and "recipes/" not in line, line
        words_ = shlex.split(line)
        if words_[1:3] in (["params", "show"], ["params", "validate"]):
            assert words_[3] in written, f"{line}: the file comes from no earlier example"
        for flag in ("-o", "--params", "-p"):
            if flag in words_:
                written.add(words_[words_.index(flag) + 1])
