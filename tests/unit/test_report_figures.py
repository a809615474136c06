"""The trip and trials figures read right: time in a unit that suits the trip, beta2 on a range from 0,
the required distance marked, whole-number trial counts, a headline of outcome shares."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ecobench.report.trials import headline, plot_trials
from ecobench.report.trip import plot_trip, time_unit


class _Trip:
    def __init__(self, duration_s: float, beta2: float) -> None:
        t = np.arange(0.0, duration_s + 1.0)
        d = 10.0 * t
        self.trace = pd.DataFrame({"time_s": t, "distance_m": d, "speed_mps": np.full(t.size, 10.0),
                                   "speed_ref_mps": np.full(t.size, 10.0), "beta2": np.full(t.size, beta2),
                                   "xi_ws_per_m": np.full(t.size, 40.0), "xi_estimate_ws_per_m": np.full(t.size, 41.0),
                                   "soc": np.linspace(0.2, 0.1, t.size), "expected_autonomy_m": np.full(t.size, 5000.0),
                                   "battery_power_w": np.full(t.size, 400.0)})
        self.info = {"driven_cycle": "c", "initial_soc": 0.2, "obtained_km": d[-1] / 1000, "required_km": d[-1] / 2000,
                     "distance_error_pct": 100.0, "outcome": "surplus"}


def test_a_nine_minute_trip_is_plotted_in_minutes_with_beta2_from_zero_and_the_required_distance():
    fig = plot_trip(_Trip(540.0, 2.0))
    axes = fig.axes
    assert axes[3].get_xlabel() == "time [min]"
    beta2_axis = next(a for a in axes if a.get_ylabel() == "beta2")
    low, high = beta2_axis.get_ylim()
    assert low <= 0.0 and high >= 2.0 and high - low >= 1.0
    marks = [line for line in axes[0].get_lines() if line.get_linestyle() == ":"]
    assert marks and np.isclose(marks[0].get_xdata()[0], 270.0 / 60.0)
    assert time_unit(30.0) == (1.0, "s") and time_unit(20 * 3600.0) == (3600.0, "h")


class _Trials:
    def __init__(self, errors):
        self.tolerance_pct = 1.5
        self.table = pd.DataFrame({"distance_error_pct": errors, "completed": [abs(e) <= 1.5 for e in errors]})

    def summary(self):
        n = len(self.table)
        done = int(self.table["completed"].sum())
        return {"trials": n, "seed": 1, "completed": done, "completion_probability": done / n,
                "completion_wilson95": [0.0, 1.0], "thesis_completion": {"style_estimated_correctly": 0.98,
                                                                        "style_estimate_wrong_no_fallback": 0.784}}


def test_trials_headline_names_the_surplus_and_counts_are_whole():
    trials = _Trials([3.0, 4.0, 5.0, 2.5])   # every trial ended with energy left
    assert headline(trials) == ("4 trials, seed 1: completed 0 (0 %), short 0 (0 %), energy left over 4 (100 %)")
    fig = plot_trials(trials)
    ticks = fig.axes[0].get_yticks()
    assert np.allclose(ticks, np.round(ticks))
