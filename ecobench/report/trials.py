"""Figure of a Monte Carlo trip-trial run: distance-error histogram and completion probability."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator


def plot_trials(result):
    """Histogram of the distance error (%) with the tolerance band, the completion probability with
    its Wilson 95% interval beside the thesis's 98% / 78.4%, and the solve-time spread."""
    s = result.summary()
    err = result.table["distance_error_pct"].to_numpy(dtype=float) if len(result.table) else np.array([])
    err = err[np.isfinite(err)]
    fig = Figure(figsize=(10, 4))
    (ax, axp) = fig.subplots(1, 2, gridspec_kw={"width_ratios": [3, 1]})
    if err.size:
        bins = max(10, min(60, int(np.sqrt(err.size)) * 2))
        ax.hist(err, bins=bins, color="tab:blue", alpha=0.8)
    tol = result.tolerance_pct
    ax.axvspan(-tol, tol, color="tab:green", alpha=0.12, label=f"within +-{tol:g}%")
    ax.axvline(-tol, color="tab:red", ls="--", lw=1.0, label="shortfall limit")
    ax.axvline(0.0, color="k", lw=0.6)
    ax.set_xlabel("distance error (obtained - required) / required [%]")
    ax.set_ylabel("trials")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))   # counts of trials are whole numbers
    ax.set_title(headline(result), fontsize=10)
    ax.legend(fontsize=8)
    _probability_panel(axp, s)
    fig.tight_layout()
    return fig


def headline(result) -> str:
    """The figure's title: the trials' outcomes as shares (completed, short, energy left over)."""
    s = result.summary()
    t = result.table
    n = len(t)
    if not n:
        return f"0 trials, seed {s['seed']}"
    err = t["distance_error_pct"].to_numpy(dtype=float)
    tol = result.tolerance_pct
    short = int(np.sum(err < -tol))
    surplus = int(np.sum(err > tol))
    return (f"{n} trials, seed {s['seed']}: completed {s['completed']} ({100 * s['completed'] / n:.0f} %), "
            f"short {short} ({100 * short / n:.0f} %), energy left over {surplus} ({100 * surplus / n:.0f} %)")


def _probability_panel(ax, s: dict) -> None:
    names, values, lows, highs = [], [], [], []
    if s["completion_probability"] is not None:
        lo, hi = s["completion_wilson95"]
        p = s["completion_probability"]
        names.append("this run")
        values.append(p)
        lows.append(p - lo)
        highs.append(hi - p)
    for label, value in (("thesis\ncorrect", s["thesis_completion"]["style_estimated_correctly"]),
                         ("thesis\nwrong", s["thesis_completion"]["style_estimate_wrong_no_fallback"])):
        names.append(label)
        values.append(value)
        lows.append(0.0)
        highs.append(0.0)
    x = np.arange(len(names))
    ax.bar(x, values, yerr=[lows, highs], capsize=4, color=["tab:blue"] + ["tab:grey"] * (len(names) - 1)
           if s["completion_probability"] is not None else "tab:grey")
    ax.set_xticks(x, names, fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("completion probability")
    ax.set_title("Wilson 95%", fontsize=9)
