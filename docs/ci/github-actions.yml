# Example GitHub Actions workflow: refit the bench parameter set from new bench logs, check it
# against thresholds, run a closed-loop trip check, and keep the JSON results and plots.
#
# Copy to .github/workflows/bench.yml in the repository that holds your bench logs (here in
# bench-logs/: the same file layout as ecobench's datasets/bench/).
#
# ecobench exit codes (every step below fails the job on a non-zero code):
#   0  ok
#   1  a check failed: --max-rms (fit RMS above the threshold), --check-error-pct (trip distance
#      error above the threshold), --limit-c (thermal check) -> the new logs do not meet the spec
#   2  bad input: missing file, wrong column, non-numeric value, invalid parameter set; one line on
#      stderr names the file/column/value -> fix the logs or the pipeline
#   3  internal error (a bug in ecobench; rerun with --debug for the traceback)
# GitHub runs `run:` steps with `bash -e -o pipefail`, so the first failing command stops the job;
# the artefact upload runs anyway (`if: always()`), so the JSON of a failed check is kept.
name: bench-refit

on:
  push:
    paths: ["bench-logs/**"]
  workflow_dispatch:

jobs:
  refit:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Install ecobench
        run: pip install "ecobench-twowheeler==0.2.0"   # the import package and the command are `ecobench`
      - name: Start from the test-bench preset
        run: |
          mkdir -p artefacts
          ecobench params preset test-bench -o bench.params.toml --force
      - name: Refit from the bench logs (thresholds with --max-rms)
        run: |
          ecobench calibrate-throttle bench-logs/throttle_sweep.csv --params bench.params.toml --max-rms 0.5 --plot artefacts/throttle.png --json > artefacts/throttle.json
          ecobench fit-torque-limit bench-logs/rotor_blocking.csv --params bench.params.toml --torque-max-nm 98 --plot artefacts/torque_limit.png --json > artefacts/torque_limit.json
          ecobench fit-efficiency bench-logs/efficiency_map_grid.csv --params bench.params.toml --max-rms 10 --plot artefacts/efficiency.png --json > artefacts/efficiency.json
          ecobench fit-thermal bench-logs/inverter_temperature.csv --component inverter --params bench.params.toml --validate bench-logs/inverter_temperature_validation.csv --plot artefacts/thermal_inverter.png --json > artefacts/thermal_inverter.json
          ecobench fit-thermal bench-logs/battery_temperature.csv --component battery --params bench.params.toml --validate bench-logs/battery_temperature_validation.csv --plot artefacts/thermal_battery.png --json > artefacts/thermal_battery.json
          ecobench params validate bench.params.toml
      - name: Trip check (exit 1 when the distance error is above 1.5 %)
        run: |
          ecobench run-trip --params bench.params.toml --cycle bench-logs/wltc-class-1-bench.csv --soc 0.05 --beta2 0 --distance-km 8.85 --check-error-pct 1.5 --plot artefacts/trip.png --trace-out artefacts/trip_trace.csv --json > artefacts/trip.json
          cp bench.params.toml artefacts/
      - name: Keep results and plots
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: ecobench-results
          path: artefacts/
