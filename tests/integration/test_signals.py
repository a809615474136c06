"""SIGTERM / SIGINT during ``run-trip --trials``: the pool stops, nothing is left running, the
results file holds only finished trials, and ``--resume`` completes the set bit-identically to a
run that was never interrupted. A signal during one trip gives no result (exit 130), even though
the NMPC's solver turns the signal into a solver error of its own."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from ecobench.sim.trials import TIMING_COLUMNS

#: a trip of a few seconds (longer than the 5 s a stop may take, so waiting for the trials in flight
#: instead of terminating the workers shows), noise-free with a fixed beta2 (no xi curves to compute)
TRIP = ("--soc", "1", "--distance-km", "300", "--run-to-empty", "--no-noise", "--beta2", "0", "--seed", "3")
TRIALS = 4


def _command() -> list[str]:
    script = Path(sys.executable).with_name("ecobench")
    if script.exists():
        return [str(script)]
    return [sys.executable, "-c", "from ecobench.cli.app import main; main()"]


def _env(tmp_path: Path) -> dict:
    env = dict(os.environ)
    env.setdefault("ECOBENCH_CACHE_DIR", str(tmp_path / "cache"))
    return env


def _descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (workers, the multiprocessing resource tracker), from /proc."""
    out: set[int] = set()
    todo = [pid]
    while todo:
        parent = todo.pop()
        for task in Path(f"/proc/{parent}/task").glob("*"):
            try:
                children = (task / "children").read_text().split()
            except OSError:
                continue
            for child in map(int, children):
                if child not in out:
                    out.add(child)
                    todo.append(child)
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _rows(path: Path) -> int:
    try:
        return max(0, path.read_text().count("\n") - 1)
    except OSError:
        return 0


def _start(tmp_path: Path, results: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([*_command(), "run-trip", *TRIP, "--trials", str(TRIALS), "--results-out", str(results),
                             "--quiet", *extra], cwd=tmp_path, env=_env(tmp_path),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _interrupt_after_rows(proc: subprocess.Popen, results: Path, rows: int, signum: int,
                          timeout_s: float = 300.0) -> tuple[int, str, set[int], float]:
    """Send ``signum`` once ``rows`` rows are written; the exit code, stderr, the children seen and
    when the signal was sent."""
    seen: set[int] = set()
    deadline = time.monotonic() + timeout_s
    while _rows(results) < rows:
        assert proc.poll() is None, f"the run ended before {rows} rows: {proc.communicate()}"
        assert time.monotonic() < deadline, "no rows written"
        seen |= _descendants(proc.pid)
        time.sleep(0.05)
    seen |= _descendants(proc.pid)
    proc.send_signal(signum)
    sent = time.monotonic()
    _, err = proc.communicate(timeout=60)
    return proc.returncode, err, seen, sent


def _assert_nothing_left(children: set[int], sent: float) -> None:
    """No process of the run is alive 5 s after the signal."""
    deadline = sent + 5.0
    while any(_alive(p) for p in children) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert [p for p in children if _alive(p)] == []


def _deterministic(path: Path) -> pd.DataFrame:
    table = pd.read_csv(path, keep_default_na=False, na_values=["nan"])
    table = table.drop(columns=[c for c in TIMING_COLUMNS if c in table.columns])
    return table.sort_values("trial", kind="stable").reset_index(drop=True)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> pd.DataFrame:
    """The same trials, never interrupted."""
    folder = tmp_path_factory.mktemp("reference")
    path = folder / "r.csv"
    proc = subprocess.run([*_command(), "run-trip", *TRIP, "--trials", str(TRIALS), "--results-out", str(path),
                           "--quiet", "--workers", "2"], cwd=folder, env=_env(folder), capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    table = _deterministic(path)
    assert list(table["trial"]) == list(range(TRIALS))
    return table


def _resume_and_compare(tmp_path: Path, results: Path, reference: pd.DataFrame) -> None:
    proc = subprocess.run([*_command(), "run-trip", *TRIP, "--trials", str(TRIALS), "--results-out", str(results),
                           "--resume", "--quiet", "--workers", "2"], cwd=tmp_path, env=_env(tmp_path),
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    pd.testing.assert_frame_equal(_deterministic(results), reference, check_exact=True)


def _no_litter(folder: Path, results: Path) -> None:
    assert sorted(p.name for p in folder.iterdir() if p.name != "cache") == [results.name]


@pytest.mark.slow
@pytest.mark.parametrize(("signum", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_during_parallel_trials_stops_the_pool_and_resume_completes(tmp_path, reference, signum, code):
    results = tmp_path / "r.csv"
    proc = _start(tmp_path, results, "--workers", "2")
    exit_code, err, children, sent = _interrupt_after_rows(proc, results, 1, signum)
    assert exit_code == code, err
    assert "Traceback" not in err and "interrupted" in err
    assert children, "the run had no worker processes to stop"
    _assert_nothing_left(children, sent)
    partial = _deterministic(results)
    assert 1 <= len(partial) < TRIALS
    # every row written is a finished trial, identical to the uninterrupted run's
    expected = reference.set_index("trial").loc[partial["trial"]].reset_index()
    pd.testing.assert_frame_equal(partial, expected, check_exact=True)
    _no_litter(tmp_path, results)
    _resume_and_compare(tmp_path, results, reference)


@pytest.mark.slow
def test_sigint_in_serial_trials_does_not_record_the_interrupted_trial(tmp_path, reference):
    results = tmp_path / "r.csv"
    proc = _start(tmp_path, results, "--workers", "1")
    exit_code, err, _, _ = _interrupt_after_rows(proc, results, 1, signal.SIGINT)
    assert exit_code == 130, err
    partial = _deterministic(results)
    # rows 0..k-1 only, each identical to the uninterrupted run: the trial the signal cut is not a row
    assert list(partial["trial"]) == list(range(len(partial))) and len(partial) < TRIALS
    pd.testing.assert_frame_equal(partial, reference.iloc[:len(partial)].reset_index(drop=True), check_exact=True)
    assert (partial["failure"].astype(str) == "").all()
    _resume_and_compare(tmp_path, results, reference)


def test_sigint_during_one_trip_gives_no_result(tmp_path):
    proc = subprocess.Popen([*_command(), "run-trip", "--no-noise", "--beta2", "0", "--soc", "1", "--distance-km", "300",
                             "--run-to-empty", "--json"], cwd=tmp_path, env=_env(tmp_path),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # wait until the trip loop runs (the NMPC's compiled step is loaded), then interrupt it
    deadline = time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline:
        try:
            maps = Path(f"/proc/{proc.pid}/maps").read_text()
        except OSError:
            break
        if "/nmpc/nmpc_" in maps:
            break
        time.sleep(0.05)
    time.sleep(1.0)
    assert proc.poll() is None, "the trip ended before it could be interrupted: make it longer"
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, (out[-300:], err[-300:])
    assert out.strip() == "" and "Traceback" not in err
