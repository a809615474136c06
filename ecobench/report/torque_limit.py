"""Figure of a torque-limit fit: the log with its steady segments, and the torque-speed plane."""

from __future__ import annotations

from matplotlib.figure import Figure
import numpy as np

from ecobench.fit.result import FitResult
from ecobench.models.efficiency import wheel_speed_to_rpm
from ecobench.models.torque_limit import envelope_nm, power_limited_torque_nm


def plot_torque_limit(result: FitResult, log=None):
    """Log (speed and load against time, steady segments shaded) and the fitted envelope.

    Parameters
    ----------
    result
        From :func:`ecobench.fit.torque_limit.fit_torque_limit_log`.
    log
        The :class:`~ecobench.fit.torque_limit.RotorBlockingLog` (``None`` for steady points
        given directly: only the torque-speed panel is drawn).
    """
    if log is not None:
        fig = Figure(figsize=(8, 9))
        (ax_log, ax) = fig.subplots(2, 1, gridspec_kw={"height_ratios": [2, 3]})
        _log_panel(ax_log, log, result.extra.get("segments") or [])
    else:
        fig = Figure(figsize=(8, 5.5))
        ax = fig.subplots()
    _plane_panel(ax, result)
    fig.tight_layout()
    return fig


def _log_panel(ax, log, segments) -> None:
    ax.plot(log.time_s, log.speed_mps, color="tab:blue", lw=0.7)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("wheel speed [m/s]", color="tab:blue")
    ax2 = ax.twinx()
    ax2.plot(log.time_s, log.torque_nm, color="tab:red", lw=0.7)
    ax2.set_ylabel("load torque [Nm]", color="tab:red")
    for a, b in segments:
        ax.axvspan(log.time_s[a], log.time_s[b - 1], color="tab:green", alpha=0.15, lw=0)
    ax.set_title(f"Rotor-blocking log: {len(segments)} steady segments (shaded)")


def _plane_panel(ax, result: FitResult) -> None:
    lines = result.extra["lines"]
    t_max = result.extra["torque_max_nm"]
    m = np.array([row["slope_nm_per_mps"] for row in lines])
    b = np.array([row["intercept_nm"] for row in lines])
    v0 = result.extra["zero_torque_speed_mps"]
    v_hi = 1.1 * (v0 if np.isfinite(v0) else result.quality["measured_speed_max_mps"])
    grid = np.linspace(0.0, v_hi, 600)
    pts = result.extra["steady_points"]
    sv = np.array([p["speed_mps"] for p in pts])
    st = np.array([p["torque_nm"] for p in pts])
    ax.errorbar(sv, st, xerr=[p["speed_sd_mps"] for p in pts], yerr=[p["torque_sd_nm"] for p in pts],
                fmt="o", ms=4, color="k", ecolor="0.6", label=f"steady points ({sv.size})")
    for row in lines:
        ax.plot(grid, row["slope_nm_per_mps"] * grid + row["intercept_nm"], "--", lw=0.8,
                label=f"line {row['line']}: {row['slope_nm_per_mps']:.2f} v + {row['intercept_nm']:.2f}")
    ax.plot(grid, envelope_nm(grid, m, b, t_max), "k-", lw=2, label="envelope")
    for x in result.extra["breakpoints_mps"]:
        ax.axvline(x, color="0.5", ls=":", lw=0.8)
    cmp = result.extra.get("power_limit_comparison")
    if cmp is not None:
        rpm = wheel_speed_to_rpm(grid[1:], cmp["wheel_radius_m"])
        curve = power_limited_torque_nm(rpm, cmp["power_max_w"], cmp["eta_bat"], cmp["eta_inv"], cmp["eta_mot"])
        ax.plot(grid[1:], np.minimum(curve, t_max), color="tab:purple", lw=1.5, label=f"eq. 4.6, P_max {cmp['power_max_w']:g} W")
        for a, c in cmp["optimistic_ranges_mps"]:
            ax.axvspan(a, c, color="tab:purple", alpha=0.08, lw=0)
    ax.axhline(t_max, color="tab:grey", lw=0.8)
    ax.set_xlim(0, v_hi)
    ax.set_ylim(0, 1.08 * t_max)
    ax.set_xlabel("wheel speed [m/s]")
    ax.set_ylabel("shaft torque [Nm]")
    ax.set_title(f"Torque-speed limit: {len(lines)} lines, RMS {result.quality['rms_error_nm']:.3f} Nm, "
                 f"zero torque at {v0:.3g} m/s")
    ax.legend(fontsize=7, loc="upper right")
