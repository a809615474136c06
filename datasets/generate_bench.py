"""Regenerate the synthetic bench logs in ``datasets/bench/`` from the thesis's published parameters.

The thesis publishes parameters, not its raw bench logs, so these files are SYNTHETIC: each is made
by a seeded generator in ``ecobench.synth`` from the numbers of thesis chapter 5. Rerun with
``python datasets/generate_bench.py``; the same seeds give the same files bit for bit.
``datasets/bench/README.md`` lists every file with its generator, seed and parameters.
"""

from __future__ import annotations

from pathlib import Path

from ecobench.data.files import atomic_write_text

HERE = Path(__file__).resolve().parent / "bench"


def throttle_sweep() -> None:
    """Throttle staircase 0.8-3.2 V on the eq. 5.1 line (1.35 V dead band, 2.65 V saturation)."""
    from ecobench.synth.throttle import throttle_sweep as make

    atomic_write_text(HERE / "throttle_sweep.csv", make(seed=51, noise_mps=0.08).to_csv(index=False))


GENERATORS = [throttle_sweep]


def main() -> None:
    HERE.mkdir(exist_ok=True)
    for generate in GENERATORS:
        generate()
        print(f"wrote {generate.__name__}")


if __name__ == "__main__":
    main()
