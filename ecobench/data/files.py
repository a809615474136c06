"""File helpers shared by every command: hashing for provenance and atomic writes.

A failed command must never truncate or half-write an existing output, so every file ecobench
writes goes to a temporary file in the same folder first and is then renamed over the target
(``os.replace`` is atomic on POSIX and Windows when both paths are on one file system).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from ecobench.errors import InputError


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 hex digest of a file's bytes (recorded in provenance)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def atomic_write(path: str | os.PathLike, writer: Callable[[Path], None]) -> Path:
    """Write a file atomically.

    Parameters
    ----------
    path
        Final destination. Its folder must exist.
    writer
        Called with a temporary path in the destination folder; it must create that file.
        If it raises, the temporary file is removed and ``path`` is left as it was.

    Returns
    -------
    Path
        The destination path.

    Example
    -------
    >>> atomic_write("out.txt", lambda tmp: tmp.write_text("hello"))  # doctest: +SKIP
    """
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"{target}: folder {folder} does not exist")
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        writer(tmp)
        if target.exists():
            # keep the permissions the user gave the existing file
            os.chmod(tmp, target.stat().st_mode & 0o777)
        else:
            os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return target


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return atomic_write(path, lambda tmp: tmp.write_bytes(data))


def save_figure(fig, path: str | os.PathLike, dpi: int = 120) -> Path:
    """Save a matplotlib figure atomically; the format follows the file suffix."""
    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format=fmt, bbox_inches="tight"))
