"""Writing a parameter set: concurrent writers all land, links are followed, odd targets refused."""

from __future__ import annotations

import multiprocessing
import stat
from pathlib import Path

import pytest

from ecobench.errors import InputError
from ecobench.params.io import load_params, save_params, update_section
from ecobench.params.presets import load_preset
from ecobench.steps.base import check_params_target, check_target

SECTION = {"ambient_c": 25.0, "stages": [{"resistance_k_per_w": 0.5, "capacitance_j_per_k": 100.0}]}


def _write(args) -> str:
    path, name = args
    update_section(path, f"thermal.{name}", SECTION)
    return name


def test_thirty_concurrent_writers_lose_no_table(tmp_path):
    path = tmp_path / "p.toml"
    save_params(load_preset("test-bench"), path)
    names = [f"c{i:02d}" for i in range(30)]
    with multiprocessing.get_context("spawn").Pool(6) as pool:
        assert sorted(pool.map(_write, [(path, n) for n in names])) == names
    pset = load_params(path)
    assert set(names) <= set(pset.thermal) and pset.vehicle is not None


def test_a_symlinked_parameter_set_stays_a_link(tmp_path):
    real = tmp_path / "real.toml"
    save_params(load_preset("test-bench"), real)
    link = tmp_path / "link.toml"
    link.symlink_to(real)
    update_section(link, "thermal.x", SECTION)
    assert link.is_symlink() and "x" in load_params(real).thermal


def test_targets_that_are_not_writable_regular_files_are_refused(tmp_path):
    folder = tmp_path / "a-folder.toml"
    folder.mkdir()
    with pytest.raises(InputError, match="is a folder"):
        check_params_target(folder)
    with pytest.raises(InputError, match="not a regular file"):
        check_target(Path("/dev/null"), "plot", None)
    with pytest.raises(InputError, match="unknown suffix"):
        check_target(tmp_path / "x.txt", "plot", (".png",))
    with pytest.raises(InputError, match="does not exist"):
        check_target(tmp_path / "missing" / "x.png", "plot", (".png",))
    ro = tmp_path / "ro.toml"   # refused by its mode bits, even for root (who could write it)
    save_params(load_preset("test-bench"), ro)
    ro.chmod(stat.S_IRUSR)
    with pytest.raises(InputError, match="read-only"):
        check_params_target(ro)
