"""Figure of a thermal fit: measured vs fitted temperature, residuals, Z_th curve."""

from __future__ import annotations

from matplotlib.figure import Figure
import numpy as np

from ecobench.fit.result import FitResult
from ecobench.data.thermal_log import ThermalLog
from ecobench.fit.thermal import network_of
from ecobench.models.thermal import foster_impedance, simulate_foster


def _predict(log: ThermalLog, node: str, r: np.ndarray, tau: np.ndarray, rise0: float | None = None) -> np.ndarray:
    temp = log.temperatures[node]
    start = float(temp[0] - log.ambient_c[0]) if rise0 is None else rise0
    return simulate_foster(log.time_s, log.power_w, r, tau, log.ambient_c, start)


def plot_thermal(log: ThermalLog, result: FitResult, validation: ThermalLog | None = None):
    """Three panels: temperatures (measured, fitted, validation), residuals, and Z_th(t)."""
    node = result.extra["node"]
    r, tau = network_of(result)
    fitted = _predict(log, node, r, tau, result.values["initial_rise_k"])
    fig = Figure(figsize=(8, 9))
    (ax, axr, axz) = fig.subplots(3, 1, gridspec_kw={"height_ratios": [3, 1.3, 2]})
    ax.plot(log.time_s, log.temperatures[node], ".", ms=1.5, color="tab:blue", label="measured (training)")
    ax.plot(log.time_s, fitted, "-", lw=1.0, color="k", label=f"fitted, {len(r)} stages")
    axr.plot(log.time_s, log.temperatures[node] - fitted, ".", ms=1.2, color="tab:blue", label="training")
    if validation is not None and "validation" in result.extra:
        vnode = result.extra["validation"]["node"]
        pred = _predict(validation, vnode, r, tau)
        ax.plot(validation.time_s, validation.temperatures[vnode], ".", ms=1.5, color="tab:orange", label="measured (validation)")
        ax.plot(validation.time_s, pred, "-", lw=1.0, color="tab:red", label="predicted (validation)")
        axr.plot(validation.time_s, validation.temperatures[vnode] - pred, ".", ms=1.2, color="tab:orange", label="validation")
    ax.set_ylabel("temperature [C]")
    ax.set_title(f"{node}: total R {result.values['total_resistance_k_per_w']:.4g} K/W, RMS {result.quality['rms_error_k']:.3f} K")
    ax.legend(fontsize=8)
    axr.axhline(0, color="k", lw=0.6)
    axr.set_xlabel("time [s]")
    axr.set_ylabel("residual [K]")
    axr.legend(fontsize=8)
    grid = np.asarray(result.extra["zth"]["time_s"])
    grid = np.geomspace(grid[0], grid[-1], 300)
    axz.semilogx(grid, foster_impedance(grid, r, tau), "k-", label="Z_th(t)")
    for t in tau:
        axz.axvline(t, color="grey", ls=":", lw=0.8)
    axz.set_xlabel("time [s] (dotted: tau_i)")
    axz.set_ylabel("Z_th [K/W]")
    axz.legend(fontsize=8)
    fig.tight_layout()
    return fig
