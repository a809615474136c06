"""``--help`` of every command: brackets shown as written, prose unwrapped, completion offered."""

from __future__ import annotations

import re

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
