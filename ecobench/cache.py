"""Where ecobench keeps what it can recompute, and the fingerprint that keeps it honest.

One root for every cache: ``$ECOBENCH_CACHE_DIR``, else ``$XDG_CACHE_HOME/ecobench``, else
``~/.cache/ecobench``. Inside it, ``xi/`` holds the energy loop's xi(beta2) curves
(:mod:`ecobench.sim.xi_curves`) and ``nmpc/`` the NMPC's compiled C functions
(:mod:`ecobench.control.nmpc`). Deleting the folder only costs time.

A cached result is valid only for the code that computed it. :func:`source_fingerprint` hashes
the source of the whole ``ecobench`` package (every ``.py`` file, by relative path) with the
ecobench, NumPy and CasADi versions: any edit of any module changes it, so no hand-kept list of
"the modules that matter" can go stale.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path


def c_compiler() -> str | None:
    """The C compiler of ecobench's compiled steps (the NMPC's step, the plant's substep loop, the
    road walk): ``$CC``, else ``gcc``, found on the PATH; None when there is none or when
    ``ECOBENCH_NMPC_COMPILE=0`` turns them off."""
    if os.environ.get("ECOBENCH_NMPC_COMPILE", "1") == "0":
        return None
    return shutil.which(os.environ.get("CC", "gcc"))


def cache_root() -> Path:
    """The root folder of ecobench's caches (see the module docstring)."""
    explicit = os.environ.get("ECOBENCH_CACHE_DIR")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ecobench"


def package_sources(root: Path | None = None) -> list[Path]:
    """Every ``.py`` file of the ``ecobench`` package (or of the package folder ``root``), sorted."""
    root = Path(__file__).resolve().parent if root is None else Path(root)
    return sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)


def fingerprint_of(root: Path, versions: str = "") -> str:
    """SHA-256 over ``versions`` and each source file's relative path and bytes under ``root``."""
    h = hashlib.sha256(versions.encode())
    for path in package_sources(root):
        h.update(str(path.relative_to(root)).encode() + b"\0")
        h.update(path.read_bytes() + b"\0")
    return h.hexdigest()


@lru_cache(maxsize=1)
def source_fingerprint() -> str:
    """Fingerprint of this ecobench's code and the versions of what it computes with (once per process)."""
    import casadi
    import numpy as np

    from ecobench import __version__

    return fingerprint_of(Path(__file__).resolve().parent, f"{__version__}|{np.__version__}|{casadi.__version__}")


def built_once(folder: Path, name: str, key: str, build: Callable[[Path], Path]) -> Path:
    """The file ``folder/name_<hash of key>.so``, made by ``build(tmp)`` when it is not there yet.

    ``build`` makes the file inside the temporary folder ``tmp`` (next to the target) and returns
    it; it is then renamed into place, so a concurrent builder never sees half a file. Raises
    ``OSError`` or ``subprocess.SubprocessError`` when the build fails (the caller falls back).
    """
    path = folder / f"{name}_{hashlib.sha256(key.encode()).hexdigest()[:24]}.so"
    if not path.exists():
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=folder) as tmp:
            os.replace(build(Path(tmp)), path)
    return path
