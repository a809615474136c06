"""The NMPC with and without the pack's resistive losses in its model (``[controller] nmpc_pack_losses``).

For each case (cycle and initial SoC) and beta2: the noise-free closed loop at that fixed beta2,
driven until the usable energy runs out (``run_trip(..., TripConfig(beta2=B, noise=False,
run_to_empty=True))``), with the NMPC's model as the thesis has it (the motor's losses) and with the
pack's ``r0 (P / V_nom)^2`` charged too. Prints the distance obtained, the RMS speed tracking and
the battery's losses of each: whether xi falls with beta2 (docs/method.md §8 "Where xi rises with
beta2"), and what charging the pack's losses buys at a given tracking.

Usage::

    python benchmarks/bench_pack_losses.py                       # WLTC class 1 from 8.5 % and 30 %, NEDC from 10 %
    python benchmarks/bench_pack_losses.py --cases hwfet:0.3 --beta2 0,1,2
"""

from __future__ import annotations

import argparse
import time


def run(case: str, beta2s: list[float], charged: bool) -> list[tuple[float, float, float, float]]:
    from ecobench.params.presets import load_preset
    from ecobench.sim.trip import TripConfig, run_trip

    params = load_preset("forest-litio")
    if charged:
        params = params.model_copy(update={"controller": params.controller.model_copy(update={"nmpc_pack_losses": True})})
    cycle, soc = case.split(":")
    out = []
    for b in beta2s:
        s = run_trip(params, TripConfig(cycle=cycle, initial_soc=float(soc), distance_km=1e4, beta2=b, noise=False,
                                        run_to_empty=True, estimate_autonomy=False)).summary()
        out.append((b, s["obtained_km"], s["rms_tracking_mps"], s["energy"]["battery_loss_wh"]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="wltc-class-1:0.085,nedc:0.1,wltc-class-1:0.3", help="comma list of CYCLE:SOC")
    ap.add_argument("--beta2", default="0,0.25,0.5,1,2,5", help="comma list of beta2")
    args = ap.parse_args()
    beta2s = [float(b) for b in args.beta2.split(",")]
    print("case | beta2 | motor losses only: km, RMS m/s, battery Wh | pack losses charged: km, RMS m/s, battery Wh")
    for case in args.cases.split(","):
        start = time.perf_counter()
        rows = zip(run(case, beta2s, False), run(case, beta2s, True))
        for (b, km0, rms0, bat0), (_, km1, rms1, bat1) in rows:
            print(f"{case} | {b:g} | {km0:.2f}, {rms0:.2f}, {bat0:.1f} | {km1:.2f}, {rms1:.2f}, {bat1:.1f} "
                  f"({100 * (km1 / km0 - 1):+.1f} %)", flush=True)
        print(f"  ({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
