"""Reading, validating and atomically writing parameter-set files (TOML).

A fit command calls :func:`update_section`, which reads the existing file (refusing one that is
not valid, so that nothing is lost), replaces only its own table and writes the whole file
atomically. A command that fails never leaves a truncated or half-written parameter set.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import shlex
import sys
import time
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import tomli_w
from pydantic import BaseModel, ValidationError

from ecobench import __version__
from ecobench.data.files import atomic_write_text, file_sha256
from ecobench.errors import InputError
from ecobench.params.schema import ParameterSet, Provenance


def _format_validation(path: str, exc: ValidationError) -> str:
    first = exc.errors()[0]
    loc = ".".join(str(p) for p in first["loc"] if not str(p).startswith("function-after"))
    msg = first["msg"]
    if first["type"] == "extra_forbidden":
        msg = "unknown key"
    more = f" (and {exc.error_count() - 1} more problem(s))" if exc.error_count() > 1 else ""
    return f"{path}: {loc or 'file'}: {msg}{more}"


def parse_params(data: dict[str, Any], *, where: str = "parameter set") -> ParameterSet:
    """Validate a plain dict as a :class:`ParameterSet`, errors naming the key's path."""
    try:
        return ParameterSet.model_validate(data)
    except ValidationError as exc:
        raise InputError(_format_validation(where, exc)) from None


def load_params(path: str | os.PathLike) -> ParameterSet:
    """Read and validate a parameter-set file.

    Raises
    ------
    InputError
        Missing file, not TOML (with line and column), or a schema violation (with the key path).
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: parameter set not found")
    if p.is_dir():
        raise InputError(f"{p}: is a folder, expected a parameter-set TOML file")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except RecursionError:
        raise InputError(f"{p}: nested too deeply to be a parameter set") from None
    except UnicodeDecodeError:
        raise InputError(f"{p}: not a text file (expected a TOML parameter set)") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{p}: not valid TOML ({exc})") from None
    return parse_params(data, where=str(p))


def dumps_params(params: ParameterSet) -> str:
    """TOML text of a parameter set."""
    header = (
        f"# ecobench parameter set (schema {params.meta.schema_version}), written by ecobench {__version__}.\n"
        "# Keys carry their units; see `ecobench params show` for a readable view.\n\n"
    )
    return header + tomli_w.dumps(params.to_toml_dict())


def save_params(params: ParameterSet, path: str | os.PathLike) -> Path:
    """Write a parameter set atomically (after re-validating it)."""
    params = parse_params(params.model_dump(mode="json", exclude_none=True), where=str(path))
    return atomic_write_text(path, dumps_params(params))


def load_or_new(path: str | os.PathLike) -> ParameterSet:
    """The parameter set at ``path``, or an empty one when the file does not exist yet."""
    return load_params(path) if Path(path).exists() else ParameterSet()


def with_section(params: ParameterSet, name: str, section: BaseModel | dict) -> ParameterSet:
    """A copy of ``params`` with table ``name`` replaced (``thermal.NAME`` for a thermal network)."""
    data = params.model_dump(mode="json", exclude_none=True)
    value = section.model_dump(mode="json", exclude_none=True) if isinstance(section, BaseModel) else section
    head, _, tail = name.partition(".")
    if tail:
        data.setdefault(head, {})[tail] = value
    else:
        data[head] = value
    return parse_params(data, where=f"[{name}]")


def update_section(path: str | os.PathLike, name: str, section: BaseModel | dict) -> ParameterSet:
    """Replace one table of the parameter set at ``path`` (created if missing), atomically and
    under the file's lock (see :func:`update_sections`)."""
    return update_sections(path, {name: section})


def update_sections(path: str | os.PathLike, sections: dict[str, BaseModel | dict]) -> ParameterSet:
    """Replace tables of the parameter set at ``path`` (created if missing).

    The read, the change and the atomic rename happen under an exclusive lock of the file's folder
    (:func:`locked`), so concurrent writers of one parameter set each land their table in turn
    instead of one erasing the other's. The existing file must be valid: an invalid one is refused
    and left byte-for-byte unchanged. A symlink is followed (the file it points to is updated).
    """
    target = Path(os.path.realpath(path))
    with locked(target):
        updated = load_or_new(target)
        for name, section in sections.items():
            updated = with_section(updated, name, section)
        save_params(updated, target)
    return updated


@contextmanager
def locked(path: str | os.PathLike, timeout_s: float = 60.0) -> Iterator[None]:
    """Hold an exclusive advisory lock (``flock``) on the folder of ``path`` while the block runs.

    The folder, not the file, is locked: the file is replaced by a rename, so a lock on it would
    guard the old inode. Raises :class:`InputError` naming the file when the lock is not had
    within ``timeout_s`` (another writer stuck on it).
    """
    folder = Path(path).parent if str(Path(path).parent) else Path(".")
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock, the atomic rename still protects the file
        yield
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise InputError(f"{path}: another ecobench process holds its lock; try again") from None
                time.sleep(0.02)
        try:
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def make_provenance(
    command: str | None = None,
    input_file: str | os.PathLike | None = None,
    quality: dict[str, Any] | None = None,
) -> Provenance:
    """Provenance record for a section a command is about to write.

    ``command`` is the command line (or recipe step) that made the section (default: this
    process's arguments); ``quality`` keeps only scalar, finite figures.
    """
    if command is None:
        command = shlex.join(["ecobench", *sys.argv[1:]])
    sha = None
    if input_file is not None and Path(input_file).is_file():
        sha = file_sha256(input_file)
    scalars = {
        k: (float(v) if isinstance(v, float) else v)
        for k, v in (quality or {}).items()
        if isinstance(v, (int, float, str, bool)) and not (isinstance(v, float) and not math.isfinite(v))
    }
    return Provenance(
        command=command,
        input_file=Path(input_file).name if input_file is not None else None,
        input_sha256=sha,
        ecobench_version=__version__,
        created_utc=_dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        quality=scalars,
    )
