"""Shared fixtures: fixed seeds, a CLI runner, the real public data copied into the repo."""

from __future__ import annotations

import inspect
import json
import os
from pathlib import Path

import matplotlib
import pytest
from typer.testing import CliRunner

matplotlib.use("Agg")

REPO = Path(__file__).resolve().parents[1]
#: real public data copied into the repo with their licences (tests/data/public/README.md)
PUBLIC_DATA = REPO / "tests" / "data" / "public"


#: keys every --json document carries around the library's result (the step's verdict)
ENVELOPE = ("ecobench_version", "command", "passed")


def strip_envelope(doc: dict, *extra: str) -> dict:
    """A --json document without the envelope keys (and ``extra`` ones), after checking they agree."""
    from ecobench import __version__

    assert doc["ecobench_version"] == __version__ and doc["passed"] is all(c["passed"] for c in doc["checks"])
    return {k: v for k, v in doc.items() if k not in ENVELOPE + extra}


@pytest.fixture
def seed() -> int:
    """The one seed tests use unless they sweep seeds on purpose."""
    return 20261212


@pytest.fixture
def shared_data() -> Path:
    """The real public data the tests read (inside the repo)."""
    return PUBLIC_DATA


class Cli:
    """Runs ``ecobench`` in-process and returns (exit code, stdout, stderr)."""

    def __init__(self) -> None:
        from ecobench.cli.app import app

        self.app = app
        # click < 8.2 mixes stderr into stdout unless told not to (the lowest versions allowed)
        kwargs = {"mix_stderr": False} if "mix_stderr" in inspect.signature(CliRunner.__init__).parameters else {}
        self.runner = CliRunner(**kwargs)

    def __call__(self, *args: str | os.PathLike):
        result = self.runner.invoke(self.app, [str(a) for a in args], catch_exceptions=False)
        return result.exit_code, result.stdout, result.stderr

    def json(self, *args: str | os.PathLike) -> dict:
        code, out, err = self(*args, "--json")
        assert code == 0, err
        return json.loads(out)


@pytest.fixture
def cli() -> Cli:
    return Cli()
