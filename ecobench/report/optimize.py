"""Figure of an open-loop trip optimum: speed (reference, plan, plant), torque, efficiency."""

from __future__ import annotations

from matplotlib.figure import Figure


def plot_optimum(result):
    """Three stacked panels over time for a :class:`ecobench.sim.optimize.TripOptimum`."""
    tr = result.trace
    fig = Figure(figsize=(9, 7))
    axes = fig.subplots(3, 1, sharex=True)
    axes[0].plot(tr.time_s, tr.speed_ref_mps, color="0.6", lw=1, label="reference")
    axes[0].plot(tr.time_s, tr.speed_plan_mps, "--", lw=1, label="optimised plan")
    axes[0].plot(tr.time_s, tr.speed_mps, lw=1, label="plant")
    axes[0].set_ylabel("speed [m/s]")
    axes[0].legend(fontsize=8)
    axes[1].plot(tr.time_s, tr.torque_nm, lw=0.8)
    axes[1].set_ylabel("wheel torque [Nm]")
    axes[2].plot(tr.time_s, tr.efficiency_pct, lw=0.8)
    axes[2].set_ylabel("motor efficiency [%]")
    axes[2].set_xlabel("time [s]")
    axes[0].set_title(f"{result.cost} on {result.cycle}: autonomy {result.autonomy_km:.1f} km, "
                      f"xi {result.xi_ws_per_m:.1f} Ws/m")
    fig.tight_layout()
    return fig
