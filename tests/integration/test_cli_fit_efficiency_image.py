"""``ecobench fit-efficiency PICTURE``: samples, overlay, [efficiency], JSON = library, bad pictures exit 2."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pandas as pd
import pytest

from ecobench.data.efficiency_map import map_from_samples
from ecobench.data.files import file_sha256
from ecobench.data.map_image import ImageOptions, extract_map_samples, read_image
from ecobench.fit.efficiency import fit_efficiency, fit_efficiency_map
from ecobench.models.efficiency import paraboloid_pct
from ecobench.params.io import load_params, save_params
from ecobench.params.presets import load_preset
from ecobench.synth.map_image import MapImageSpec, render_map_image

RANGES = ("--speed-range", "0", "800", "--torque-range", "0", "190", "--colorbar-range", "40", "96")
OPTIONS = ImageOptions(speed_range=(0, 800), torque_range=(0, 190), colorbar_range=(40, 96))


@pytest.fixture(scope="module")
def picture(tmp_path_factory):
    spec = MapImageSpec(cmap="jet", style="banded", fmt="jpg")
    return render_map_image(tmp_path_factory.mktemp("pic") / "datasheet.jpg", spec, seed=11)


@pytest.fixture(scope="module")
def small_picture(tmp_path_factory):
    return render_map_image(tmp_path_factory.mktemp("small") / "map.png", MapImageSpec(width_px=480, height_px=384), seed=2)


def test_fit_from_picture_writes_everything(cli, tmp_path, picture):
    params = tmp_path / "bench.params.toml"
    save_params(load_preset("test-bench"), params)
    samples, overlay = tmp_path / "samples.csv", tmp_path / "overlay.png"
    code, out, err = cli("fit-efficiency", picture.path, *RANGES, "--params", params,
                         "--samples-out", samples, "--overlay", overlay)
    assert code == 0, err
    section = load_params(params).efficiency
    assert section.provenance.input_sha256 == file_sha256(picture.path)
    assert load_params(params).vehicle is not None  # other tables kept
    # the paraboloid from the picture against the one from the data the picture was drawn from
    table = picture.known.table(np.linspace(0, 800, 81), np.linspace(0, 190, 77))
    table = table.assign(efficiency_pct=picture.clipped_truth(table["speed_rpm"], table["torque_nm"]))
    ref = fit_efficiency(table).values
    assert section.b0_pct == pytest.approx(ref["b0_pct"], abs=1.0)
    assert section.speed_center_rpm == pytest.approx(ref["speed_center_rpm"], abs=0.02 * 800)
    assert section.torque_center_nm == pytest.approx(ref["torque_center_nm"], abs=0.02 * 190)
    frame = pd.read_csv(samples)
    expected = extract_map_samples(picture.path, OPTIONS).samples
    # the samples carry their censoring (at or beyond the colour bar's ends)
    assert list(frame.columns) == ["speed_rpm", "torque_nm", "efficiency_pct", "censored"]
    assert len(frame) == len(expected)
    assert np.allclose(frame.to_numpy(), expected.to_numpy(), rtol=1e-5)
    img = cv2.imdecode(np.fromfile(overlay, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == read_image(picture.path).shape


def test_json_equals_the_library_summaries(cli, picture):
    doc = cli.json("fit-efficiency", picture.path, *RANGES)
    extraction = extract_map_samples(picture.path, OPTIONS)
    fitted = fit_efficiency_map(map_from_samples(extraction.samples, source=str(picture.path)))
    for name, value in fitted.values.items():
        assert doc["values"][name] == pytest.approx(value, rel=1e-9)
    # the command adds the round trip of the fitted surface to the extraction's checks
    checks = extraction.check_fit(lambda n, t: paraboloid_pct(n, t, **fitted.values))
    assert doc["image"] == json.loads(json.dumps(extraction.summary()))
    assert [c["name"] for c in doc["checks"]] == [c.name for c in checks]
    assert all(set(c) >= {"name", "value", "limit", "passed"} and c["passed"] for c in doc["checks"])
    island = doc["image"]["island_center"]
    assert abs(island["speed_rpm"] - picture.known.speed_center_rpm) < 0.05 * 800


def test_reference_pixels_and_rad_s_axis(cli, tmp_path):
    spec = MapImageSpec(cmap="viridis", speed_unit="rad_s", speed_range=(0.0, 80.0), width_px=640, height_px=480)
    truth = render_map_image(tmp_path / "rad.png", spec, seed=4)
    x0, y0, x1, y1 = (round(v) for v in truth.plot_box)
    doc = cli.json("fit-efficiency", truth.path, "--speed-unit", "rad_s",
                   "--speed-ref", str(x0), "0", str(x1), "80", "--torque-ref", str(y1), "0", str(y0), "190",
                   "--colorbar-range", "40", "96")
    assert doc["image"]["speed_range_rpm"][1] == pytest.approx(80 * 60 / (2 * np.pi), rel=0.01)
    assert doc["values"]["speed_center_rpm"] == pytest.approx(truth.known.speed_center_rpm, abs=0.05 * 764)


def test_overrides_used_when_given(cli, picture):
    ext = extract_map_samples(picture.path, OPTIONS)
    box = [str(v) for v in ext.plot_box]
    cbox = [str(v) for v in ext.colorbar_box]
    doc = cli.json("fit-efficiency", picture.path, *RANGES, "--plot-box", *box, "--colorbar-box", *cbox)
    assert doc["image"]["detection"]["plot_box"] == "override"
    assert doc["image"]["samples"] == len(ext.samples)


def test_iso_line_picture_with_levels(cli, tmp_path):
    spec = MapImageSpec(style="lines", fmt="jpg", width_px=800, height_px=640)
    truth = render_map_image(tmp_path / "lines.jpg", spec, seed=8)
    levels = ",".join(f"{v:g}" for v in spec.line_levels)
    doc = cli.json("fit-efficiency", truth.path, "--speed-range", "0", "800", "--torque-range", "0", "190",
                   "--levels", levels)
    assert doc["image"]["levels_pct"] == list(spec.line_levels)
    ref = fit_efficiency(truth.known.table(np.linspace(0, 800, 81), np.linspace(0, 190, 77))).values
    assert doc["values"]["b0_pct"] == pytest.approx(ref["b0_pct"], abs=1.0)
    assert doc["values"]["speed_center_rpm"] == pytest.approx(ref["speed_center_rpm"], abs=0.02 * 800)
    assert doc["values"]["torque_center_nm"] == pytest.approx(ref["torque_center_nm"], abs=0.02 * 190)
    _bad(cli, tmp_path, truth.path, "--speed-range", "0", "800", "--torque-range", "0", "190", "--levels", "80,84",
         words=("--levels",))


# ---------------------------------------------------------------------------------------------
# bad pictures and options: exit 2, one line, outputs untouched


def _bad(cli, tmp_path, path, *args, words=()):
    samples, overlay = tmp_path / "samples.csv", tmp_path / "overlay.png"
    samples.write_text("keep me\n")
    overlay.write_bytes(b"keep me too")
    before = file_sha256(samples), file_sha256(overlay)
    code, out, err = cli("fit-efficiency", path, *args, "--samples-out", samples, "--overlay", overlay)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1
    for w in words:
        assert w in err
    assert (file_sha256(samples), file_sha256(overlay)) == before
    return err


def test_not_an_image(cli, tmp_path):
    fake = tmp_path / "map.png"
    fake.write_text("this is not a picture\n")
    _bad(cli, tmp_path, fake, *RANGES, words=("not an image",))


def test_tiny_image(cli, tmp_path):
    tiny = tmp_path / "tiny.png"
    cv2.imwrite(str(tiny), np.full((50, 70, 3), 255, np.uint8))
    _bad(cli, tmp_path, tiny, *RANGES, words=("too small",))


@pytest.mark.parametrize("args,words", [
    (("--speed-range", "800", "0", "--torque-range", "0", "190", "--colorbar-range", "40", "96"), ("reversed",)),
    (("--speed-range", "0", "800", "--torque-range", "50", "50", "--colorbar-range", "40", "96"), ("zero-width",)),
    (("--speed-range", "0", "800", "--torque-range", "0", "190", "--colorbar-range", "40", "140"), ("outside 0-100",)),
    (("--speed-range", "0", "800", "--torque-range", "0", "190", "--colorbar-range", "-10", "96"), ("outside 0-100",)),
    (("--speed-range", "0", "800", "--torque-range", "0", "190"), ("--colorbar-range",)),
])
def test_bad_ranges(cli, tmp_path, small_picture, args, words):
    _bad(cli, tmp_path, small_picture.path, *args, words=words)


def test_no_frame(cli, tmp_path):
    img = np.full((300, 400, 3), 255, np.uint8)
    img[40:260, 40:320] = cv2.applyColorMap(np.tile(np.linspace(0, 255, 280).astype(np.uint8), (220, 1)), cv2.COLORMAP_VIRIDIS)
    path = tmp_path / "noframe.png"
    cv2.imwrite(str(path), img)
    _bad(cli, tmp_path, path, *RANGES, words=("--plot-box",))


def test_no_colour_bar(cli, tmp_path, small_picture):
    img = read_image(small_picture.path)
    img[:, int(small_picture.colorbar_box[0]) - 4:] = 255
    path = tmp_path / "nobar.png"
    cv2.imwrite(str(path), img)
    _bad(cli, tmp_path, path, *RANGES, words=("--colorbar-box",))


def test_greyscale_plot_with_colour_bar(cli, tmp_path, small_picture):
    img = read_image(small_picture.path)
    x0, y0, x1, y1 = (int(v) for v in small_picture.plot_box)
    img[y0:y1, x0:x1] = cv2.cvtColor(cv2.cvtColor(img[y0:y1, x0:x1], cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    path = tmp_path / "grey.png"
    cv2.imwrite(str(path), img)
    _bad(cli, tmp_path, path, *RANGES, words=("greyscale",))


# ---------------------------------------------------------------------------------------------
# pictures nobody here generated: options passed through, failed reading checks exit 1


def _pictures():
    import importlib.util
    import sys
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("map_pictures", Path(__file__).resolve().parents[1] / "data" / "maps" / "pictures.py")
    module = sys.modules.get(spec.name) or importlib.util.module_from_spec(spec)
    if spec.name not in sys.modules:
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
    return module


UNEVEN = "54.28,70,75,80,85,90,91,92,93,94,95,96,97,98"


@pytest.fixture(scope="module")
def uneven(tmp_path_factory):
    P = _pictures()
    return P.contourf_picture(tmp_path_factory.mktemp("uneven") / "pmsm.png", P.advisor_map("PM49"),
                              levels=[float(v) for v in UNEVEN.split(",")], cmap_name="turbo", speed_range=(0, 8500),
                              torque_range=(0, 275), extend="neither", lines=False, grid_colour=None)


def test_uneven_bands_without_levels_fail_a_check_and_write_no_parameters(cli, tmp_path, uneven):
    params = tmp_path / "bench.params.toml"
    save_params(load_preset("test-bench"), params)
    before = file_sha256(params)
    overlay = tmp_path / "overlay.png"
    args = ("fit-efficiency", uneven.path, "--speed-range", "0", "8500", "--torque-range", "0", "275",
            "--colorbar-range", "54.28", "98", "--params", params, "--overlay", overlay)
    code, out, err = cli(*args)
    assert code == 1
    assert err.strip().splitlines() == [err.strip()] and err.startswith("error: check band_spacing failed")
    assert "--colorbar-levels" in err
    assert file_sha256(params) == before
    assert overlay.read_bytes()[:4] == b"\x89PNG"  # the overlay shows what was read
    code, out, err = cli(*args, "--json")
    doc = json.loads(out)
    failed = [c for c in doc["checks"] if not c["passed"]]
    assert code == 1 and failed[0]["name"] == "band_spacing" and set(failed[0]) >= {"name", "value", "limit", "passed"}
    # with the band edges the picture is read right, and the parameter set is written
    doc = cli.json("fit-efficiency", uneven.path, "--speed-range", "0", "8500", "--torque-range", "0", "275",
                   "--colorbar-levels", UNEVEN, "--params", params)
    ref = fit_efficiency(uneven.reference_samples()).values
    assert doc["image"]["colorbar"]["mapping"] == "levels" and doc["image"]["colorbar"]["bands"] == 13
    assert doc["values"]["b0_pct"] == pytest.approx(ref["b0_pct"], abs=1.0)
    assert all(c["passed"] for c in doc["checks"]) and "round_trip" in doc["image"]
    assert load_params(params).efficiency.b0_pct == pytest.approx(doc["values"]["b0_pct"])
    # levels that do not match the bands: bad input, one line
    _bad(cli, tmp_path, uneven.path, "--speed-range", "0", "8500", "--torque-range", "0", "275",
         "--colorbar-levels", UNEVEN.rsplit(",", 1)[0], words=("13 bands", "--colorbar-levels"))


def test_line_colour_and_max_pixels_are_passed_through(cli, tmp_path):
    P = _pictures()
    pic = P.iso_line_picture(tmp_path / "lines.png", P.advisor_map("PM25"), levels=(72, 78, 82, 85, 87, 88, 89),
                             speed_range=(0, 6000), torque_range=(0, 160), power_kw=(5, 10, 15, 20))
    ranges = ("--speed-range", "0", "6000", "--torque-range", "0", "160", "--levels", "72,78,82,85,87,88,89")
    _bad(cli, tmp_path, pic.path, *ranges, words=("--line-colour",))
    doc = cli.json("fit-efficiency", pic.path, *ranges, "--line-colour", "tab:blue")
    ref = fit_efficiency(pic.reference_samples()).values
    assert doc["values"]["speed_center_rpm"] == pytest.approx(ref["speed_center_rpm"], abs=0.03 * 6000)
    assert doc["image"]["detection"]["lines"] == "colour tab:blue"
    _bad(cli, tmp_path, pic.path, *ranges, "--line-colour", "tab:blue", "--max-pixels", "100000",
         words=("800x600", "--max-pixels"))
    bomb = P.huge_png_header(tmp_path / "bomb.png", 30000, 30000)
    _bad(cli, tmp_path, bomb, *RANGES, words=("30000x30000", "megapixels"))


def test_open_iso_line_top_with_too_little_usable_area_exits_1(cli, tmp_path):
    P = _pictures()
    pic = P.iso_line_picture(tmp_path / "open.png")
    code, out, err = cli("fit-efficiency", pic.path, "--speed-range", "0", "800", "--torque-range", "0", "190",
                         "--levels", "80,84,87,89,91", "--line-colour", "tab:blue")
    assert code == 1 and err.startswith("error: check usable_fraction failed") and len(err.strip().splitlines()) == 1
