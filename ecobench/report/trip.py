"""Figure of a closed-loop trip (thesis Figures 4.19-4.22).

Four panels over the trip time: speed against the driven reference; beta2 with the measured and
estimated energy coefficient xi; SoC with the expected autonomy and the required distance;
battery power.
"""

from __future__ import annotations

from matplotlib.figure import Figure
import numpy as np


def plot_trip(result):
    """The figure of a :class:`ecobench.sim.trip.TripResult` (matplotlib Figure, not shown)."""
    tr = result.trace
    info = result.info
    time_s = tr["time_s"].to_numpy()
    scale, unit = time_unit(float(time_s.max()) if len(time_s) else 0.0)
    hours = time_s / scale   # the time axis in the unit that suits the trip's length
    fig = Figure(figsize=(10, 10))
    axes = fig.subplots(4, 1, sharex=True)
    ax = axes[0]
    ax.plot(hours, tr["speed_ref_mps"] * 3.6, color="tab:grey", lw=0.6, label="reference (driven cycle)")
    ax.plot(hours, tr["speed_mps"] * 3.6, color="tab:blue", lw=0.6, label="vehicle")
    ax.set_ylabel("speed [km/h]")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"{info['driven_cycle']} from SoC {info['initial_soc']:.0%}: {info['obtained_km']:.2f} km obtained, "
                 f"{info['required_km']:.2f} km required ({info['distance_error_pct']:+.2f} %, {info['outcome']})", fontsize=10)

    ax = axes[1]
    ax.step(hours, tr["beta2"], where="post", color="tab:purple", label="beta2")
    ax.set_ylabel("beta2")
    # a fixed beta2 would autoscale to a sliver around its value: show the range from 0
    top = float(np.nanmax(tr["beta2"])) if len(tr) else 0.0
    ax.set_ylim(-0.05 * max(top, 1.0), 1.1 * max(top, 1.0))
    ax2 = ax.twinx()
    ax2.plot(hours, tr["xi_ws_per_m"], color="tab:green", lw=1.0, label="xi measured")
    ax2.plot(hours, tr["xi_estimate_ws_per_m"], color="tab:olive", lw=1.0, ls="--", label="xi(beta2) estimate")
    ax2.set_ylabel("xi [Ws/m]")
    settled = tr.loc[tr["distance_m"] > 500.0, ["xi_ws_per_m", "xi_estimate_ws_per_m"]].to_numpy(dtype=float)
    settled = settled[np.isfinite(settled)]
    if settled.size:  # the first metres from rest say nothing about xi: keep them off the scale
        lo, hi = float(settled.min()), float(settled.max())
        ax2.set_ylim(lo - 0.1 * (hi - lo) - 1.0, hi + 0.1 * (hi - lo) + 1.0)
    _legend(ax, ax2)

    ax = axes[2]
    ax.plot(hours, tr["soc"] * 100, color="tab:red", label="SoC")
    ax.set_ylabel("SoC [%]")
    ax2 = ax.twinx()
    ax2.plot(hours, tr["expected_autonomy_m"] / 1000, color="tab:brown", lw=1.0, label="expected autonomy")
    ax2.axhline(info["required_km"], color="k", ls=":", lw=0.8, label="required distance")
    ax2.set_ylabel("distance [km]")
    _legend(ax, ax2)

    ax = axes[3]
    ax.plot(hours, tr["battery_power_w"] / 1000, color="tab:orange", lw=0.5)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_ylabel("battery power [kW]")
    ax.set_xlabel(f"time [{unit}]")
    reached = np.flatnonzero(tr["distance_m"].to_numpy() >= info["required_km"] * 1000.0)
    for a in axes:
        a.grid(alpha=0.3)
        if reached.size:   # where the required distance was covered
            a.axvline(hours[reached[0]], color="k", ls=":", lw=0.8)
    if reached.size:
        axes[0].annotate("required distance", (hours[reached[0]], 1.0), xycoords=("data", "axes fraction"),
                         xytext=(3, -12), textcoords="offset points", fontsize=8)
    if len(hours):
        axes[-1].set_xlim(0, max(float(np.max(hours)), 1e-3))
    fig.tight_layout()
    return fig


def time_unit(duration_s: float) -> tuple[float, str]:
    """Seconds per unit and the unit's name for a time axis of ``duration_s``.

    >>> time_unit(540.0), time_unit(3 * 3600.0), time_unit(50 * 3600.0)
    ((60.0, 'min'), (60.0, 'min'), (3600.0, 'h'))
    """
    if duration_s <= 300.0:
        return 1.0, "s"
    if duration_s <= 4 * 3600.0:
        return 60.0, "min"
    return 3600.0, "h"


def _legend(ax, ax2) -> None:
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], loc="upper right", fontsize=8)
