"""Figure of a beta2 sweep: energy coefficient and expected autonomy versus beta2 per cycle part."""

from __future__ import annotations

from matplotlib.figure import Figure


def plot_sweep(table):
    """Two panels: xi(beta2) and expected autonomy(beta2), one line per cycle and part."""
    fig = Figure(figsize=(10, 4))
    (ax1, ax2) = fig.subplots(1, 2)
    for (cycle, part), g in table.groupby(["cycle", "part"], sort=False):
        ax1.plot(g["beta2"], g["xi_ws_per_m"], "o-", ms=3, label=f"{cycle} {part}")
        ax2.plot(g["beta2"], g["expected_autonomy_km"], "o-", ms=3)
    ax1.set_xlabel("beta2")
    ax1.set_ylabel("energy coefficient xi [Ws/m]")
    ax2.set_xlabel("beta2")
    ax2.set_ylabel("expected autonomy [km]")
    ax1.legend(fontsize=7)
    fig.tight_layout()
    return fig
