"""Convert the real public drive cycles and routes in ``shared/data`` into ecobench's tidy CSVs.

Rerunnable: ``python datasets/import_public.py [SHARED_DATA_DIR]``. It writes
``datasets/cycles/*.csv`` (columns ``time_s``, ``speed_mps``, ``part``), ``datasets/routes/*.csv``
(``distance_m``, ``elevation_m``, ``grade_pct``) and ``datasets/registry.toml``. Values are only
converted (km/h and mph to m/s, feet to metres), never changed; the registry records the source,
licence, phases and the SHA-256 of each written file.
"""

from __future__ import annotations

import hashlib
import shutil
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import tomli_w

HERE = Path(__file__).resolve().parent
WLTP = "UNECE GTR No. 15 (WLTP) cycle table, packaged by the `wltp` PyPI project (JRC, EUPL-1.1+)"
FASTSIM = "NREL FASTSim 2.1.5 resources (Apache-2.0)"
ADVISOR = "NREL ADVISOR 2003 drive-cycle files (ADVISOR licence, MIT-style)"

# name: (source file, source description, licence file, description, parts [(label, road, start_s, end_s)])
CYCLES = {
    "wltc-class-1": ("cycles/wltp/wltc_class1_full_low_medium_low.csv", WLTP, "LICENSE-EUPL-NOTE.txt",
                     "WLTC class 1 (Low1 + Medium1 + Low1), 1611 s, up to 64.4 km/h",
                     [("low1", "urban", 0, 589), ("medium1", "rural", 589, 1022), ("low1-repeat", "urban", 1022, 1611)]),
    "wltc-class-2": ("cycles/wltp/wltc_class2.csv", WLTP, "LICENSE-EUPL-NOTE.txt",
                     "WLTC class 2 (Low2 + Medium2 + High2 + Extra-high2), 1800 s, up to 123.1 km/h",
                     [("low2", "urban", 0, 589), ("medium2", "rural", 589, 1022), ("high2", "rural", 1022, 1477),
                      ("extra-high2", "rural", 1477, 1800)]),
    "wltc-class-3b": ("cycles/wltp/wltc_class3b.csv", WLTP, "LICENSE-EUPL-NOTE.txt",
                      "WLTC class 3b (Low3 + Medium3b + High3b + Extra-high3), 1800 s, up to 131.3 km/h",
                      [("low3", "urban", 0, 589), ("medium3", "rural", 589, 1022), ("high3", "rural", 1022, 1477),
                       ("extra-high3", "rural", 1477, 1800)]),
    "wltc-class-3a": ("cycles/wltp/wltc_class3a.csv", WLTP, "LICENSE-EUPL-NOTE.txt",
                      "WLTC class 3a (Low3 + Medium3a + High3a + Extra-high3), 1800 s",
                      [("low3", "urban", 0, 589), ("medium3", "rural", 589, 1022), ("high3", "rural", 1022, 1477),
                       ("extra-high3", "rural", 1477, 1800)]),
    "nedc": ("cycles/wltp/nedc.csv", "UNECE R83 NEDC table, packaged by the `wltp` PyPI project (EUPL-1.1+)",
             "LICENSE-EUPL-NOTE.txt", "NEDC: 4 x ECE-15 urban + EUDC, 1180 s",
             [("ece15-x4", "urban", 0, 780), ("eudc", "rural", 780, 1179)]),
    "wmtc": ("cycles/fastsim/wmtc_all.csv", FASTSIM + "; cycle values UNECE GTR No. 2", "LICENSE-FASTSIM.txt",
             "WMTC motorcycle cycle, parts 1 + 2 + 3 (full-speed versions), 1800 s, up to 125.3 km/h",
             [("part1", "urban", 0, 600), ("part2", "rural", 600, 1200), ("part3", "rural", 1200, 1800)]),
    "udds": ("cycles/fastsim/udds.csv", FASTSIM + "; cycle values US EPA 40 CFR 86 App. I", "LICENSE-FASTSIM.txt",
             "EPA Urban Dynamometer Driving Schedule, 1369 s, up to 91.2 km/h",
             [("cold-505", "urban", 0, 505), ("stabilised", "urban", 505, 1369)]),
    "ftp-motorcycle": ("cycles/fastsim/ftpmc1b.csv", FASTSIM, "LICENSE-FASTSIM.txt",
                       "EPA FTP for class-I motorcycles (as named in FASTSim: ftpmc1b), 1874 s, up to 58.7 km/h",
                       [("whole", "urban", 0, 1874)]),
    "ece-15": ("cycles/advisor/CYC_ECE.csv", ADVISOR, "LICENSE-ADVISOR.txt",
               "ECE-15 urban cycle (one repetition), 195 s, up to 50 km/h", [("whole", "urban", 0, 195)]),
    "manhattan": ("cycles/advisor/CYC_MANHATTAN.csv", ADVISOR, "LICENSE-ADVISOR.txt",
                  "Manhattan bus cycle, 1089 s, up to 40.7 km/h, mean 11 km/h, many stops. Stand-in for NREL class 3 urban",
                  [("whole", "urban", 0, 1089)]),
    "wvu-suburban": ("cycles/advisor/CYC_WVUSUB.csv", ADVISOR, "LICENSE-ADVISOR.txt",
                     "WVU suburban heavy-vehicle cycle, 1665 s, up to 72 km/h, mean 26 km/h. Stand-in for NREL class 6",
                     [("whole", "urban", 0, 1665)]),
    "nycc": ("cycles/advisor/CYC_NYCC.csv", ADVISOR, "LICENSE-ADVISOR.txt",
             "New York City Cycle, 598 s, up to 44.6 km/h, stop-and-go", [("whole", "urban", 0, 598)]),
    "india-urban": ("cycles/advisor/cyc_india_urban_sample.csv", ADVISOR, "LICENSE-ADVISOR.txt",
                    "Indian urban driving sample (ADVISOR), 2689 s, up to 62.6 km/h", [("whole", "urban", 0, 2689)]),
    "india-highway": ("cycles/advisor/cyc_india_hwy_sample.csv", ADVISOR, "LICENSE-ADVISOR.txt",
                      "Indian highway driving sample (ADVISOR), 881 s, up to 76 km/h", [("whole", "rural", 0, 881)]),
    "hwfet": ("cycles/fastsim/hwfet.csv", FASTSIM + "; cycle values US EPA", "LICENSE-FASTSIM.txt",
              "EPA Highway Fuel Economy Test, 765 s, up to 96.4 km/h", [("whole", "rural", 0, 765)]),
}

ROUTES = {
    "vail-to-golden": ("routes_vail_golden/CYC_VAIL2NREL_measured.csv", "Measured trip Vail -> NREL Golden, CO (I-70), 139 km, barometric elevation (K. Wipke, NREL, 1994)"),
    "golden-to-vail": ("routes_vail_golden/CYC_NREL2VAIL_measured.csv", "Measured trip NREL Golden -> Vail, CO (I-70), 140 km, barometric elevation (K. Wipke, NREL, 1994)"),
}

LICENCE_FILES = {
    "LICENSE-ADVISOR.txt": "cycles/advisor/LICENSE-ADVISOR.txt",
    "LICENSE-FASTSIM.txt": "cycles/fastsim/UPSTREAM_LICENSE.txt",
}


# The thesis's NREL class 3 / class 6 cycles (Fleet DNA) have no public source we could find.
# These real public cycles stand in for them, chosen for similar speed range, mean speed and
# maximum acceleration (docs/method.md §8 styles; statistics from the shipped files).
STAND_INS = {
    "nrel-class-3": {
        "available": False, "stand_in": "manhattan",
        "reason": "no public source found; Manhattan bus cycle: 0-41 km/h, mean 11 km/h, max accel 2.1 m/s2, frequent stops like an urban delivery truck",
    },
    "nrel-class-6": {
        "available": False, "stand_in": "wvu-suburban",
        "reason": "no public source found; WVU suburban truck cycle: 0-72 km/h (class 6: 0-80 km/h), mean 26 km/h, max accel 1.3 m/s2",
    },
}
# docs/method.md §8 / Table 4.8: style -> representative profile (cycle name, part road type)
STYLES = {
    "relaxed": {"thesis_profile": "NREL class 3 urban", "cycle": "manhattan", "road": "urban"},
    "normal": {"thesis_profile": "WLTC class 1 urban", "cycle": "wltc-class-1", "road": "urban"},
    "dynamic": {"thesis_profile": "WLTC class 1 rural", "cycle": "wltc-class-1", "road": "rural"},
}


def _read_cycle(path: Path) -> tuple[np.ndarray, np.ndarray]:
    frame = pd.read_csv(path, encoding="utf-8-sig")
    if "cycSecs" in frame:
        return frame["cycSecs"].to_numpy(float), frame["cycMps"].to_numpy(float)
    return frame["time_s"].to_numpy(float), frame["speed_kmh"].to_numpy(float) / 3.6


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _route(path: Path) -> pd.DataFrame:
    frame = pd.read_csv(path)
    frame = frame.drop_duplicates("distance_m").sort_values("distance_m")
    # resample on a 100 m grid: the barometric log is noisy at standstill and has repeated distances
    grid = np.arange(0.0, frame["distance_m"].iloc[-1], 100.0)
    elev = np.interp(grid, frame["distance_m"], frame["elevation_m"])
    kernel = np.ones(5) / 5  # 500 m moving average against barometric noise
    smooth = np.convolve(np.pad(elev, 2, mode="edge"), kernel, mode="valid")
    grade = np.gradient(smooth, grid) * 100.0
    return pd.DataFrame({"distance_m": grid, "elevation_m": smooth.round(3), "grade_pct": grade.round(4)})


def main(shared: Path) -> None:
    registry: dict = {"cycles": {}, "routes": {}, "stand_ins": STAND_INS, "styles": STYLES}
    for name, (src, source, lic, desc, parts) in CYCLES.items():
        t, v = _read_cycle(shared / src)
        label = np.empty(len(t), dtype=object)
        for part, _, start, end in parts:
            label[(t >= start) & (t <= end)] = part
        out = HERE / "cycles" / f"{name}.csv"
        pd.DataFrame({"time_s": t, "speed_mps": np.round(v, 6), "part": label}).to_csv(out, index=False)
        registry["cycles"][name] = {
            "file": f"cycles/{name}.csv", "kind": "real", "description": desc, "source": source,
            "source_file": src, "licence": lic, "sha256": _sha(out),
            "parts": [{"name": p, "road": r, "start_s": float(s), "end_s": float(e)} for p, r, s, e in parts],
        }
    for name, (src, desc) in ROUTES.items():
        out = HERE / "routes" / f"{name}.csv"
        _route(shared / src).to_csv(out, index=False)
        registry["routes"][name] = {
            "file": f"routes/{name}.csv", "kind": "real", "description": desc,
            "source": ADVISOR, "source_file": src, "licence": "LICENSE-ADVISOR.txt", "sha256": _sha(out),
            "processing": "resampled to 100 m, 500 m moving average of elevation, grade = d(elevation)/d(distance)",
        }
    for dest, src in LICENCE_FILES.items():
        shutil.copyfile(shared / src, HERE / "licenses" / dest)
    header = "# Generated by datasets/import_public.py; edit that script, not this file.\n"
    (HERE / "registry.toml").write_text(header + tomli_w.dumps(registry), encoding="utf-8")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE.parent.parent / "shared" / "data")
