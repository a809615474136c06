"""What every step shares: its outcome, its context, its inputs and how it writes.

A step is one command as a library function, ``run(inputs, context) -> StepOutcome``. The inputs
are a dataclass in the library's own terms (field names, SI or stated units); the CLI maps its
flags to them and a recipe its ``inputs`` table. Errors name an input between backticks
(`` `wheel_radius_m` ``): the CLI shows the flag, a recipe the key.

Order of work inside a step (so a failure never leaves a half-done state):

1. every input is checked, output targets included (folder exists and is writable, the target is
   not a folder, a device or read-only, the suffix is one the step writes);
2. the data are loaded and the result computed, with its checks (the result's self-checks and
   the thresholds asked for);
3. figures and tables are written (also when a check failed: they show why);
4. the parameter-set table is written last, and only when every check passed.
"""

from __future__ import annotations

import dataclasses
import math
import os
import stat
import typing
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ecobench.checks import THRESHOLD, Check, all_passed, at_most, first_failure, failure_line
from ecobench.errors import InputError
from ecobench.jsonable import jsonable

#: field metadata of an input that names a file the step writes (a recipe keeps it under its output folder)
OUTPUT = {"output": True}


def output_field(default: Any = None) -> Any:
    """A dataclass field for an output path (see :data:`OUTPUT`)."""
    return field(default=default, metadata=OUTPUT)


def output_names(inputs_cls: type) -> list[str]:
    """Names of the inputs of ``inputs_cls`` that are files the step writes."""
    return [f.name for f in dataclasses.fields(inputs_cls) if f.metadata.get("output")]


@dataclass
class StepContext:
    """How a step is being run: what to record as its command line, and where progress goes.

    ``progress(description, total, unit)`` returns a context manager that yields
    ``advance(amount)``; the default shows nothing.
    """

    command_line: str = ""
    progress: Callable[[str, float | None, str], Any] | None = None

    @contextmanager
    def progress_bar(self, description: str, total: float | None, unit: str = "") -> Iterator[Callable[[float], None]]:
        if self.progress is None:
            yield lambda amount: None
            return
        with self.progress(description, total, unit) as advance:
            yield advance

    def provenance_command(self, command: str) -> str:
        return self.command_line or f"ecobench {command} (library step)"


@dataclass
class StepOutcome:
    """What a step did.

    Attributes
    ----------
    command
        The command's name (``"fit-efficiency"``).
    result
        The library result (a :class:`~ecobench.fit.result.FitResult`, a trip result...).
    summary
        The JSON-ready result (what ``to_json`` wraps).
    checks
        The result's self-checks and the thresholds asked for; the step passed when all passed.
    sections
        Parameter-set tables written: name -> table (empty when a check failed).
    files
        Files written: role (``"params"``, ``"plot"``...) -> path.
    """

    command: str
    result: Any
    summary: dict[str, Any]
    checks: list[Check] = field(default_factory=list)
    sections: dict[str, dict] = field(default_factory=dict)
    files: dict[str, Path] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all_passed(self.checks)

    @property
    def failed_check(self) -> Check | None:
        return first_failure(self.checks)

    @property
    def exit_code(self) -> int:
        """0 when every check passed, else 1 (bad input never gets this far: it raises)."""
        return 0 if self.passed else 1

    def failure_message(self) -> str:
        """One line naming the first failed check, what was measured and what to try."""
        check = self.failed_check
        return "" if check is None else failure_line(check)

    def to_json(self) -> dict[str, Any]:
        """The JSON document of the step: version, verdict, checks, the result, the files written."""
        from ecobench import __version__

        doc = {"ecobench_version": __version__, "command": self.command, "passed": self.passed,
               "checks": [c.summary() for c in self.checks]}
        doc.update({k: v for k, v in self.summary.items() if k not in doc})
        for role, path in self.files.items():
            doc[f"{role}_file"] = str(path)
        return jsonable(doc)


# --------------------------------------------------------------------------------------------
# inputs


def build_inputs(cls: type, values: Mapping[str, Any], where: str = "inputs") -> Any:
    """An inputs dataclass from a plain mapping (a recipe's table): unknown keys refused with the
    known ones listed, paths made :class:`~pathlib.Path`, lists made tuples where the field is one."""
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = [k for k in values if k not in names]
    if unknown:
        raise InputError(f"{where}: unknown input '{unknown[0]}'; inputs: {', '.join(sorted(names))}")
    hints = typing.get_type_hints(cls)
    kwargs = {k: _coerce(v, hints.get(k), k, where) for k, v in values.items()}
    missing = [n for n, f in names.items() if f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING and n not in kwargs]
    if missing:
        raise InputError(f"{where}: input '{missing[0]}' is required")
    return cls(**kwargs)


def _coerce(value: Any, hint: Any, name: str, where: str) -> Any:
    text = str(hint)
    if value is None:
        return None
    if "Path" in text and isinstance(value, str):
        return Path(value)
    if "tuple" in text and isinstance(value, list):
        return tuple(value)
    if isinstance(value, bool) and ("float" in text or "int" in text) and "bool" not in text:
        raise InputError(f"{where}: input '{name}' = {value}: expected a number, not true/false")
    return value


def require_finite(name: str, value: float | None, *, positive: bool = False, non_negative: bool = False) -> None:
    """Refuse a NaN or infinite number (a NaN limit would switch a check off), and optionally a sign."""
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"`{name}` {value}: must be a finite number")
    if positive and not value > 0:
        raise InputError(f"`{name}` {value:g}: must be > 0")
    if non_negative and value < 0:
        raise InputError(f"`{name}` {value:g}: must be >= 0")


def threshold_at_most(name: str, value: float, limit: float | None, what: str, input_name: str) -> list[Check]:
    """The threshold check ``value <= limit`` asked for with input ``input_name`` (none when not asked)."""
    if limit is None:
        return []
    require_finite(input_name, limit, non_negative=True)
    return [at_most(name, value, limit, f"{what} {value:.4g} is above `{input_name}` {limit:g}", THRESHOLD)]


# --------------------------------------------------------------------------------------------
# outputs

#: suffixes a figure may have (matplotlib's raster and vector formats)
FIGURE_SUFFIXES = (".png", ".svg", ".pdf", ".jpg", ".jpeg")


def check_target(path: Path | None, name: str, suffixes: tuple[str, ...] | None = None) -> None:
    """Refuse, before any work, an output target that cannot be written as a regular file.

    The folder must exist and be writable; an existing target must be a regular file (a symlink
    is followed to one) that is writable; with ``suffixes``, the suffix must be one of them.
    """
    if path is None:
        return
    p = Path(path)
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise InputError(f"`{name}` {p}: unknown suffix '{p.suffix}'; expected one of {', '.join(suffixes)}")
    real = Path(os.path.realpath(p))
    folder = real.parent
    if not folder.is_dir():
        raise InputError(f"`{name}` {p}: folder {p.parent} does not exist")
    if real.exists():
        mode = real.stat().st_mode
        if stat.S_ISDIR(mode):
            raise InputError(f"`{name}` {p}: is a folder, expected a file name")
        if not stat.S_ISREG(mode):
            raise InputError(f"`{name}` {p}: is not a regular file (a device or a pipe); give a file name")
        # the mode bits, not access(): root may write anything, but a file made read-only is meant to stay
        if not mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH) or not os.access(real, os.W_OK):
            raise InputError(f"`{name}` {p}: is read-only")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"`{name}` {p}: folder {p.parent} is not writable")


def check_params_target(path: Path | None, name: str = "params") -> None:
    """A parameter-set file to update: a writable ``.toml`` target, and valid if it exists."""
    if path is None:
        return
    check_target(path, name, (".toml",))
    if Path(path).exists():
        from ecobench.params.io import load_params

        load_params(path)   # an invalid file is refused before any work, and left as it is


def load_params_if_exists(path: Path | None):
    """The parameter set at ``path`` when the file exists (validated), else ``None``."""
    if path is None or not Path(path).exists():
        return None
    from ecobench.params.io import load_params

    return load_params(path)


def write_figure(outcome: StepOutcome, role: str, path: Path | None, make_figure: Callable[[], Any]) -> None:
    """Make and save a figure (atomically) when ``path`` is given, and record it."""
    if path is None:
        return
    from ecobench.data.files import save_figure

    save_figure(make_figure(), path)
    outcome.files[role] = Path(path)


def write_text(outcome: StepOutcome, role: str, path: Path | None, make_text: Callable[[], str]) -> None:
    """Write a text file (atomically) when ``path`` is given, and record it."""
    if path is None:
        return
    from ecobench.data.files import atomic_write_text

    atomic_write_text(path, make_text())
    outcome.files[role] = Path(path)


def write_sections(outcome: StepOutcome, params_path: Path | None, sections: dict[str, dict]) -> None:
    """Write parameter-set tables (last, and only when every check passed), under the file's lock."""
    if params_path is None or not outcome.passed:
        return
    from ecobench.params.io import update_sections

    update_sections(params_path, sections)
    outcome.sections = dict(sections)
    outcome.files["params"] = Path(params_path)
