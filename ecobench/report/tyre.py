"""Figures of the tyre identifications: force-slip fit, and the sensitivity-sweep error curves."""

from __future__ import annotations

from matplotlib import colormaps
from matplotlib.figure import Figure
import numpy as np

from ecobench.fit.result import FitResult
from ecobench.fit.tyre_sensitivity import HORIZON_ERROR_PCT
from ecobench.data.force_slip import ForceSlip
from ecobench.fit.magic_formula import load_groups
from ecobench.models.tyre import magic_formula_fy


def plot_pacejka(d: ForceSlip, result: FitResult):
    """Normalised force Fy/Fz against slip per load (zero-camber points and fitted curve), residuals below."""
    v = result.values
    groups = load_groups(d.fz_n)
    fig = Figure(figsize=(7, 6.5))
    (ax, axr) = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    grid = np.linspace(d.alpha_rad.min(), d.alpha_rad.max(), 300)
    colours = colormaps["viridis"](np.linspace(0, 0.9, groups.max() + 1))
    gam0 = float(d.gamma_rad[np.argmin(np.abs(d.gamma_rad))])
    for g in range(groups.max() + 1):
        m = (groups == g) & np.isclose(d.gamma_rad, gam0)
        fz = float(np.mean(d.fz_n[groups == g]))
        ax.plot(np.degrees(d.alpha_rad[m]), d.fy_n[m] / d.fz_n[m], "o", ms=3, color=colours[g], alpha=0.6)
        model = magic_formula_fy(grid, fz, v["b"], v["c"], v["mu"], v["e"], v["camber_per_n"], gam0)
        ax.plot(np.degrees(grid), model / fz, "-", color=colours[g], lw=1.2, label=f"Fz = {fz:.0f} N")
        mm = groups == g
        axr.plot(np.degrees(d.alpha_rad[mm]), result.residuals[mm] / (v["mu"] * d.fz_n[mm]) * 100, ".", ms=2, color=colours[g])
    ax.set_ylabel("Fy / Fz [-]")
    ax.set_title(f"Magic formula: B={v['b']:.3g} C={v['c']:.3g} mu={v['mu']:.3g} E={v['e']:.3g}; "
                 f"C1={v['cornering_stiffness_n_per_rad']:.4g} N/rad at {v['nominal_load_n']:.0f} N", fontsize=9)
    ax.legend(fontsize=8, title=f"camber {np.degrees(gam0):.1f} deg", title_fontsize=8)
    axr.axhline(0, color="k", lw=0.6)
    axr.set_xlabel("slip angle [deg]")
    axr.set_ylabel("residual [% of D]")
    fig.tight_layout()
    return fig


def plot_sensitivity(result) -> Figure:
    """Error curves of each swept coefficient, and the running yaw error of a-priori versus tuned."""
    names = [k for k in result.curves if k != "running_yaw_error_pct"]
    fig = Figure(figsize=(7, 2.2 * (len(names) + 1)))
    axes = fig.subplots(len(names) + 1, 1)
    axes = np.atleast_1d(axes)
    rows = {row["coefficient"]: row for row in result.extra["table"]}
    for ax, name in zip(axes, names):
        c = result.curves[name]
        for key, style in (("vx", "-"), ("vy", "-"), ("yaw", "-"), ("combined", "k--")):
            y = np.where(np.isfinite(c[key]), c[key], np.nan)
            ax.plot(c["values"], y, style, lw=1, label=key)
        ax.axvline(rows[name]["value"], color="tab:red", lw=0.8)
        ax.axvline(rows[name]["a_priori"], color="grey", ls=":", lw=0.8)
        ax.set_ylabel(f"{name}\nerror [%]")
        ax.set_yscale("log")
        ax.set_title(f"{name}: minimum {rows[name]['value']:g} (iteration {rows[name]['iteration']}), a priori {rows[name]['a_priori']:g}", fontsize=8)
    axes[0].legend(fontsize=7, ncol=4)
    run = result.curves["running_yaw_error_pct"]
    ax = axes[-1]
    for key in ("a_priori", "tuned"):
        ax.plot(run["time_s"], run[key], lw=1, label=f"{key} (horizon {result.extra[key]['yaw_horizon_s']:.3g} s)")
    ax.axhline(HORIZON_ERROR_PCT, color="k", ls=":", lw=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("running yaw\nerror [%]")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
