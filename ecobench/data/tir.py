"""Read and write ``.tir`` tyre property files (ADAMS / MF-Tyre text format), lateral part.

A ``.tir`` file is a list of ``[SECTION]`` blocks of ``KEY = value $comment`` lines; lines starting
with ``!`` or ``$`` are comments; strings are quoted with ``'``. ecobench uses the pure-slip
lateral coefficients of PAC2002 / MF 5.x (``[LATERAL_COEFFICIENTS]`` PCY1, PDY1-3, PEY1-4,
PKY1-3, PHY1-3, PVY1-4, with ``[VERTICAL] FNOMIN`` and the ``[SCALING_COEFFICIENTS]``)::

    Fz0' = FNOMIN LFZO,  dfz = (Fz - Fz0') / Fz0',  g = gamma LGAY
    SHy = (PHY1 + PHY2 dfz) LHY + PHY3 g,              a = alpha + SHy
    C = PCY1 LCY,  mu = (PDY1 + PDY2 dfz)(1 - PDY3 g^2) LMUY,  D = mu Fz
    E = (PEY1 + PEY2 dfz)(1 - (PEY3 + PEY4 g) sign(a)) LEY     (at most 1)
    K = PKY1 Fz0' sin(2 atan(Fz / (PKY2 Fz0'))) (1 - PKY3 |g|) LKY,   B = K / (C D)
    SVy = Fz ((PVY1 + PVY2 dfz) LVY + (PVY3 + PVY4 dfz) g) LMUY
    Fy = D sin(C atan(B a - E (B a - atan(B a)))) + SVy

Signs: the file is in the ISO-W axis system (x forward, y left, z up), whose slip angle is the
NEGATIVE of ecobench's (:mod:`ecobench.models.tyre`), and whose positive inclination (a rotation
about +x) tilts the wheel top to the RIGHT, while ecobench's positive camber leans to the left
(+y, the roll angle of the lateral model). :func:`pac2002_fy` takes and returns ecobench's
convention: ``alpha_iso = -alpha``, ``gamma_iso = -gamma``, the same ``Fy``. ecobench's simple magic formula is this model
with PDY2 = PDY3 = PEY2-4 = PKY3 = PHY1-3 = PVY1 = PVY2 = PVY4 = 0 and PKY2 = 1 (so that
``K = PKY1 Fz0`` at the nominal load); :func:`write_tir` writes it that way, exact at the nominal load.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from ecobench.data.files import atomic_write_text
from ecobench.errors import InputError

LATERAL_KEYS = ("PCY1", "PDY1", "PDY2", "PDY3", "PEY1", "PEY2", "PEY3", "PEY4", "PKY1", "PKY2", "PKY3",
                "PHY1", "PHY2", "PHY3", "PVY1", "PVY2", "PVY3", "PVY4")
SCALING_KEYS = ("LFZO", "LCY", "LMUY", "LEY", "LKY", "LHY", "LVY", "LGAY")
#: ``[MODEL] PROPERTY_FILE_FORMAT`` values whose pure-slip lateral force is the PAC2002 formula read here
READ_FORMATS = ("PAC2002", "MF_05", "MF_52", "MF_5.2")
#: ``FITTYP`` codes of those formats (5: MF-Tyre 5.0/5.1, 6: MF 5.2 / PAC2002)
READ_FITTYP = (5, 6)
#: formats recognised but not read, with the reason given to the user
REFUSED_FORMATS = {
    "MF_61": "MF 6.1", "MF_62": "MF 6.2", "MF_60": "MF 6.0", "MF_6.1": "MF 6.1", "MF_6.2": "MF 6.2",
}
REFUSED_FITTYP = {60: "MF 6.0", 61: "MF 6.1", 62: "MF 6.2"}
_LINE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*=\s*(.*?)\s*$")


@dataclass
class TirFile:
    """Parsed ``.tir`` file: ``sections[NAME][KEY]`` is a float or a string."""

    sections: dict[str, dict[str, float | str]] = field(default_factory=dict)
    path: str = ""

    def get(self, section: str, key: str, default: float | str | None = None):
        return self.sections.get(section, {}).get(key, default)


def _value(text: str, where: str) -> float | str:
    text = text.split("$", 1)[0].strip()
    if text.startswith("'"):
        return text.strip("'").strip()
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{where}: '{text}' is neither a number nor a quoted string") from None
    if not math.isfinite(value):
        raise InputError(f"{where}: '{text}' is not a finite number")
    return value


def read_tir(path: str | os.PathLike) -> TirFile:
    """Parse a ``.tir`` file.

    Raises
    ------
    InputError
        Missing or non-text file, a ``KEY = value`` line before any ``[SECTION]``, a value that
        is neither a number nor a quoted string.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: .tir file not found")
    try:
        lines = p.read_text(encoding="utf-8", errors="strict").splitlines()
    except UnicodeDecodeError:
        try:
            lines = p.read_text(encoding="latin-1").splitlines()
        except OSError as exc:
            raise InputError(f"{p}: cannot read ({exc})") from None
    tir, current = TirFile(path=str(p)), None
    for n, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line or line[0] in "!$":
            continue
        if line.startswith("["):
            current = line.strip("[] \t").upper()
            tir.sections.setdefault(current, {})
            continue
        m = _LINE.match(line)
        if m is None:
            continue  # free text (table rows of other models) is not needed here
        if current is None:
            raise InputError(f"{p} line {n}: '{m.group(1)}' before any [SECTION]; not a .tir file")
        tir.sections[current][m.group(1).upper()] = _value(m.group(2), f"{p} line {n} ({m.group(1)})")
    return tir


def check_format(tir: TirFile) -> str:
    """The file's ``PROPERTY_FILE_FORMAT`` when it is one this reader reads (``PAC2002`` when the
    file does not say, as files with only the lateral coefficients do).

    MF 6.x files (``'MF_61'``, ``'MF_62'``, ``FITTYP = 61/62``) have lateral terms the PAC2002
    formula lacks (inflation pressure PPY1-5, the camber stiffness PKY4-7): fitting them as
    PAC2002 would give a different tyre, so they are refused by name, as are unknown formats.

    Raises
    ------
    InputError
        An MF 6.x file, or a format or ``FITTYP`` code not in :data:`READ_FORMATS` / :data:`READ_FITTYP`.
    """
    where = tir.path or ".tir"
    raw = tir.get("MODEL", "PROPERTY_FILE_FORMAT")
    fmt = str(raw).strip().upper() if raw is not None else None
    fittyp = tir.get("MODEL", "FITTYP")
    code = int(fittyp) if isinstance(fittyp, float) and float(fittyp).is_integer() else fittyp
    by_name = REFUSED_FORMATS.get(fmt or "")
    mf6 = by_name or (REFUSED_FITTYP.get(code) if isinstance(code, int) else None)
    if mf6:
        stated = f"PROPERTY_FILE_FORMAT '{raw}'" if by_name else f"FITTYP {code}"
        raise InputError(f"{where}: {stated} is {mf6}, which ecobench does not read (its pressure and camber terms "
                         "PPY1-5, PKY4-7 are not in the PAC2002 formula); export the tyre as PAC2002 or MF 5.2")
    if fmt is not None and fmt not in READ_FORMATS:
        raise InputError(f"{where}: PROPERTY_FILE_FORMAT '{raw}' is not a format ecobench reads "
                         f"(it reads {', '.join(READ_FORMATS)})")
    if code is not None and code not in READ_FITTYP:
        raise InputError(f"{where}: FITTYP {code} is not a Magic Formula version ecobench reads (it reads FITTYP "
                         f"{', '.join(map(str, READ_FITTYP))}: MF 5.x / PAC2002)")
    return fmt or "PAC2002"


@dataclass(frozen=True)
class Pac2002Lateral:
    """The pure-slip lateral coefficients of a ``.tir`` file (missing ones are 0, scalings 1)."""

    fnomin_n: float
    coeffs: dict[str, float]
    scaling: dict[str, float]

    @classmethod
    def from_tir(cls, tir: TirFile) -> Pac2002Lateral:
        """Extract and check the lateral coefficients.

        Raises
        ------
        InputError
            A format other than PAC2002 / MF 5.x (:func:`check_format`, MF 6.x refused by name),
            units other than newton / radian, no [LATERAL_COEFFICIENTS], no positive FNOMIN,
            PCY1 or PDY1 missing, non-numeric coefficients.
        """
        where = tir.path or ".tir"
        check_format(tir)
        for key, want in (("FORCE", "newton"), ("ANGLE", "radian")):
            unit = str(tir.get("UNITS", key, want)).lower()
            if not unit.startswith(want):
                raise InputError(f"{where}: [UNITS] {key} = '{unit}'; ecobench reads files in {want}s")
        lat = tir.sections.get("LATERAL_COEFFICIENTS")
        if not lat:
            raise InputError(f"{where}: no [LATERAL_COEFFICIENTS] section")
        fnomin = tir.get("VERTICAL", "FNOMIN")
        if not isinstance(fnomin, float) or fnomin <= 0:
            raise InputError(f"{where}: [VERTICAL] FNOMIN missing or not > 0 (the nominal load)")
        for key in ("PCY1", "PDY1", "PKY1"):
            if key not in lat:
                raise InputError(f"{where}: [LATERAL_COEFFICIENTS] {key} missing")
        coeffs = {}
        for key in LATERAL_KEYS:
            v = lat.get(key, 0.0)
            if not isinstance(v, float):
                raise InputError(f"{where}: [LATERAL_COEFFICIENTS] {key} = '{v}' is not a number")
            coeffs[key] = v
        if "PKY2" not in lat:
            coeffs["PKY2"] = 1.0
        scaling = {}
        for key in SCALING_KEYS:
            v = tir.get("SCALING_COEFFICIENTS", key, 1.0)
            scaling[key] = v if isinstance(v, float) else 1.0
        return cls(float(fnomin), coeffs, scaling)

    @property
    def nominal_load_n(self) -> float:
        return self.fnomin_n * self.scaling["LFZO"]


def read_tir_lateral(path: str | os.PathLike) -> Pac2002Lateral:
    """:func:`read_tir` followed by :meth:`Pac2002Lateral.from_tir`."""
    return Pac2002Lateral.from_tir(read_tir(path))


def pac2002_fy(alpha_rad: ArrayLike, fz_n: ArrayLike, gamma_rad: ArrayLike, lat: Pac2002Lateral) -> np.ndarray:
    """Pure-slip lateral force (N) of the file's coefficients, in ecobench's sign convention."""
    p, s = lat.coeffs, lat.scaling
    fz = np.asarray(fz_n, dtype=float)
    fz0 = lat.nominal_load_n
    dfz = (fz - fz0) / fz0
    g = -np.asarray(gamma_rad, dtype=float) * s["LGAY"]
    a = -np.asarray(alpha_rad, dtype=float) + (p["PHY1"] + p["PHY2"] * dfz) * s["LHY"] + p["PHY3"] * g
    c = p["PCY1"] * s["LCY"]
    mu = (p["PDY1"] + p["PDY2"] * dfz) * (1 - p["PDY3"] * g**2) * s["LMUY"]
    d = mu * fz
    e = np.minimum((p["PEY1"] + p["PEY2"] * dfz) * (1 - (p["PEY3"] + p["PEY4"] * g) * np.sign(a)) * s["LEY"], 1.0)
    k = p["PKY1"] * fz0 * np.sin(2 * np.arctan(fz / (p["PKY2"] * fz0))) * (1 - p["PKY3"] * np.abs(g)) * s["LKY"]
    with np.errstate(divide="ignore", invalid="ignore"):
        b = np.where(c * d != 0, k / (c * d), 0.0)
    svy = fz * ((p["PVY1"] + p["PVY2"] * dfz) * s["LVY"] + (p["PVY3"] + p["PVY4"] * dfz) * g) * s["LMUY"]
    ba = b * a
    return d * np.sin(c * np.arctan(ba - e * (ba - np.arctan(ba)))) + svy


def simple_coefficients(lat: Pac2002Lateral, fz_n: float | None = None) -> dict[str, float]:
    """ecobench's simple magic formula equivalent to the file at one load (camber 0, shifts dropped).

    ``b, c, mu, e`` reproduce the zero-camber curve without its small offsets (conicity, ply
    steer); ``camber_per_n`` is the file's camber stiffness ``dFy/dgamma`` at zero slip divided
    by the load.
    """
    fz = lat.nominal_load_n if fz_n is None else float(fz_n)
    p, s = lat.coeffs, lat.scaling
    fz0 = lat.nominal_load_n
    dfz = (fz - fz0) / fz0
    c = p["PCY1"] * s["LCY"]
    mu = (p["PDY1"] + p["PDY2"] * dfz) * s["LMUY"]
    e = min((p["PEY1"] + p["PEY2"] * dfz) * s["LEY"], 1.0)
    k = abs(p["PKY1"] * fz0 * np.sin(2 * np.arctan(fz / (p["PKY2"] * fz0))) * s["LKY"])
    h = 1e-4
    kg = float(pac2002_fy(0.0, fz, h, lat) - pac2002_fy(0.0, fz, -h, lat)) / (2 * h)
    return {"b": float(k / (c * abs(mu) * fz)), "c": float(c), "mu": float(abs(mu)), "e": float(e), "camber_per_n": kg / fz, "fz_n": fz}


def dumps_tir(b: float, c: float, mu: float, e: float, camber_per_n: float, nominal_load_n: float, *, comment: str = "") -> str:
    """``.tir`` text (PAC2002) of ecobench's simple magic formula; exact at ``nominal_load_n``."""
    def row(key: str, value, note: str) -> str:
        text = f"'{value}'" if isinstance(value, str) else f"{value:.10g}"
        return f"{key:<26} = {text:<20} ${note}"

    lines = [
        "[MDI_HEADER]", row("FILE_TYPE", "tir", "file type"), row("FILE_VERSION", 3.0, "file version"),
        row("FILE_FORMAT", "ASCII", "file format"),
        f"! written by ecobench (lateral coefficients only). {comment}".rstrip(),
        "$" + "-" * 60 + "units", "[UNITS]", row("LENGTH", "meter", ""), row("FORCE", "newton", ""),
        row("ANGLE", "radian", ""), row("MASS", "kg", ""), row("TIME", "second", ""),
        "$" + "-" * 60 + "model", "[MODEL]", row("PROPERTY_FILE_FORMAT", "PAC2002", "Tyre model"),
        row("USE_MODE", 2.0, "Fy, Mx, Mz only"),
        "$" + "-" * 60 + "vertical", "[VERTICAL]", row("FNOMIN", nominal_load_n, "Nominal wheel load"),
        "$" + "-" * 60 + "scaling", "[SCALING_COEFFICIENTS]",
        *(row(k, 1.0, "scale factor") for k in SCALING_KEYS),
        "$" + "-" * 60 + "lateral", "[LATERAL_COEFFICIENTS]",
    ]
    values = {k: 0.0 for k in LATERAL_KEYS} | {
        "PCY1": c, "PDY1": mu, "PEY1": e, "PKY1": -b * c * mu, "PKY2": 1.0, "PVY3": -camber_per_n,
    }
    notes = {"PCY1": "Shape factor Cfy", "PDY1": "Lateral friction Muy", "PEY1": "Lateral curvature Efy at Fznom",
             "PKY1": "Kfy/Fznom at Fznom (ISO-W sign: -B*C*mu)", "PKY2": "Load at which Kfy reaches maximum value",
             "PVY3": "Camber thrust Svy/(Fz gamma) (ISO-W sign: -camber_per_n)"}
    lines += [row(k, values[k], notes.get(k, "")) for k in LATERAL_KEYS]
    return "\n".join(lines) + "\n"


def write_tir(path: str | os.PathLike, b: float, c: float, mu: float, e: float, camber_per_n: float, nominal_load_n: float, *, comment: str = "") -> Path:
    """Write :func:`dumps_tir` atomically."""
    return atomic_write_text(path, dumps_tir(b, c, mu, e, camber_per_n, nominal_load_n, comment=comment))


def force_slip_from_tir(lat: Pac2002Lateral, loads_n: ArrayLike, cambers_rad: ArrayLike = (0.0,), slip_max_rad: float = 0.25, points: int = 41):
    """Force-slip table sampled from the file (columns as :func:`ecobench.data.force_slip.load_force_slip` reads)."""
    import pandas as pd

    alpha = np.linspace(-slip_max_rad, slip_max_rad, points)
    rows = [pd.DataFrame({"slip_angle_rad": alpha, "camber_rad": g, "fz_n": fz, "fy_n": pac2002_fy(alpha, fz, g, lat)})
            for fz in np.atleast_1d(loads_n) for g in np.atleast_1d(cambers_rad)]
    return pd.concat(rows, ignore_index=True)
