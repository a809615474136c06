"""Figure of a throttle calibration: points by region, fitted line, residuals."""

from __future__ import annotations

from matplotlib.figure import Figure
import numpy as np

from ecobench.fit.result import FitResult
from ecobench.models.throttle import throttle_speed


def plot_throttle(volts: np.ndarray, speed_mps: np.ndarray, result: FitResult):
    """Speed versus voltage with the fitted clipped line, and the residuals below."""
    v = result.values
    region = np.asarray(result.extra["region"])
    fig = Figure(figsize=(7, 6))
    (ax, axr) = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    grid = np.linspace(volts.min(), volts.max(), 400)
    model = throttle_speed(grid, v["volts_per_mps"], v["offset_v"], v["dead_band_v"], v["saturation_v"])
    for name, colour in (("dead", "tab:grey"), ("linear", "tab:blue"), ("saturated", "tab:orange"), ("outlier", "tab:red")):
        m = region == name
        ax.plot(volts[m], speed_mps[m], "o", ms=4, color=colour, label=f"{name} ({int(m.sum())})")
        axr.plot(volts[m], result.residuals[m], "o", ms=3, color=colour)
    ax.plot(grid, model, "k-", lw=1.2, label=f"fit: V = {v['volts_per_mps']:.4f} v + {v['offset_v']:.3f}")
    for x, lab in ((v["dead_band_v"], "dead band"), (v["saturation_v"], "saturation")):
        ax.axvline(x, color="k", ls=":", lw=0.8)
        ax.annotate(f"{lab}\n{x:.3f} V", (x, ax.get_ylim()[1] * 0.9), fontsize=8, ha="center")
    ax.set_ylabel("steady speed [m/s]")
    ax.set_title(f"Throttle calibration, RMS {result.quality['rms_error_mps']:.3f} m/s (linear region)")
    ax.legend(fontsize=8)
    axr.axhline(0, color="k", lw=0.6)
    axr.set_xlabel("throttle voltage [V]")
    axr.set_ylabel("residual [m/s]")
    fig.tight_layout()
    return fig
