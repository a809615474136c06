"""The shipped synthetic bench data (datasets/bench/) against the thesis's bench (chapter 5).

Physical contracts: the preset's wheel radius is the thesis's own speed conversion, the Table 5.3
efficiency centre lies inside the Table 5.2 envelope, the synthetic motor map has its maximum
there (not against the envelope), the shipped files match the manifest, and fit-efficiency on
the shipped grid recovers a centre within the thesis's own verification error (§5.2.4).
"""

from __future__ import annotations

import importlib.util
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize

from ecobench.data.efficiency_map import load_efficiency_map
from ecobench.data.files import file_sha256
from ecobench.fit.efficiency import fit_efficiency
from ecobench.models.efficiency import RAD_S_PER_RPM
from ecobench.models.torque_limit import torque_limit_nm
from ecobench.params.presets import load_preset
from ecobench.synth.efficiency_map import loss_model_efficiency_pct

REPO = Path(__file__).resolve().parents[2]
BENCH = REPO / "datasets" / "bench"
TABLE_5_3_CENTRE = (225.0, 32.6)  # rpm, Nm
VERIFICATION_ERROR = (67.0, 7.1)  # §5.2.4: the thesis's representation vs the measured maximum


@pytest.fixture(scope="module")
def generator():
    spec = importlib.util.spec_from_file_location("generate_bench", REPO / "datasets" / "generate_bench.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _best(losses: dict, start=(200.0, 30.0)) -> tuple[float, float, float]:
    res = minimize(lambda x: -float(loss_model_efficiency_pct(x[0], x[1], losses)), start, method="Nelder-Mead",
                   options={"xatol": 1e-3, "fatol": 1e-9, "maxiter": 2000})
    return float(res.x[0]), float(res.x[1]), float(-res.fun)


def test_wheel_radius_is_the_thesis_speed_conversion(generator):
    radius = load_preset("test-bench").vehicle.wheel_radius_m
    assert 4.5 / (radius * RAD_S_PER_RPM) == pytest.approx(204.6, abs=0.2)  # §5.2.6: 4.5 m/s = 204.6 rpm
    assert generator.BENCH_WHEEL_RADIUS_M == radius


def test_table_5_3_centre_is_inside_the_table_5_2_envelope():
    bench = load_preset("test-bench")
    speed_rpm, torque_nm = TABLE_5_3_CENTRE
    limit = float(torque_limit_nm(speed_rpm * RAD_S_PER_RPM * bench.vehicle.wheel_radius_m, bench.torque_limit))
    assert limit == pytest.approx(41.08, abs=0.05)
    assert limit > torque_nm + 5.0


def test_bench_map_maximum_is_the_table_5_3_centre_and_interior(generator):
    speed_rpm, torque_nm, eta = _best(generator.BENCH_MOTOR_LOSSES)
    assert speed_rpm == pytest.approx(TABLE_5_3_CENTRE[0], abs=2.0)
    assert torque_nm == pytest.approx(TABLE_5_3_CENTRE[1], abs=0.3)
    assert eta == pytest.approx(92.6, abs=0.05)  # Table 5.3 B0
    limit = float(generator._BenchLossMap().torque_limit_nm(speed_rpm))
    assert limit > torque_nm + 5.0  # the island closes before the envelope


def test_without_field_weakening_the_efficiency_keeps_rising_with_speed(generator):
    # copper/iron/friction only: the best efficiency over torque rises with speed (no interior
    # maximum), which is why the bench map needs the field-weakening term
    losses = dict(generator.BENCH_MOTOR_LOSSES, field_weakening_w_per_rpm2=0.0)
    torque = np.linspace(1.0, 400.0, 4000)
    best = [float(np.max(loss_model_efficiency_pct(np.full_like(torque, n), torque, losses))) for n in (100, 200, 400, 600)]
    assert np.all(np.diff(best) > 0)


def test_shipped_bench_files_match_the_manifest():
    manifest = tomllib.loads((BENCH / "manifest.toml").read_text(encoding="utf-8"))["bench"]
    assert {"efficiency_map_grid", "efficiency_map"} <= set(manifest)
    for entry in manifest.values():
        assert entry["kind"] == "synthetic"
        assert file_sha256(BENCH / entry["file"]) == entry["sha256"], entry["file"]
    assert "0.21 m" in manifest["efficiency_map_grid"]["parameters"]


def test_fit_on_the_shipped_grid_recovers_a_centre_near_table_5_3():
    res = fit_efficiency(load_efficiency_map(BENCH / "efficiency_map_grid.csv"))
    for key, centre, error in zip(("speed_center_rpm", "torque_center_nm"), TABLE_5_3_CENTRE, VERIFICATION_ERROR):
        assert abs(res.values[key] - centre) < error, (key, res.values[key])
    assert abs(res.values["speed_center_rpm"] - TABLE_5_3_CENTRE[0]) < 10.0
