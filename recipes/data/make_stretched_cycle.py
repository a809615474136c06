"""Write a time-stretched copy of a bundled drive cycle (same distance, k times the duration).

``speed(t) -> speed(t / k) / k``: every speed divided by k, every acceleration by k^2. Used by
``recipes/thermal-effect.toml`` as the stand-in for the thesis's reference trip of Tables 3.5-3.6
(93.02 km in 11.8 h, 7.9 km/h mean, Table 4.6 J0), which is not published:

    python recipes/data/make_stretched_cycle.py wltc-class-1 3.23 recipes/data/wltc-class-1-slow.csv

(WLTC class 1 averages 25.5 km/h; / 3.23 = 7.9 km/h.)
"""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd

from ecobench.data.cycles import load_cycle


def main(name: str, factor: float, out: str) -> None:
    cycle = load_cycle(name)
    frame = pd.DataFrame({"time_s": np.round(cycle.time_s * factor, 3), "speed_mps": np.round(cycle.speed_mps / factor, 5)})
    frame.to_csv(out, index=False)


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]), sys.argv[3])
