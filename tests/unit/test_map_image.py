"""Efficiency-map pictures: samples recovered from synthetic matplotlib pictures of known maps."""

from __future__ import annotations

import hashlib
import json

import cv2
import numpy as np
import pytest

from ecobench.data.map_image import REASONS, ImageOptions, extract_map_samples, read_image
from ecobench.errors import InputError
from ecobench.fit.efficiency import fit_efficiency
from ecobench.models.efficiency import RAD_S_PER_RPM
from ecobench.synth.map_image import MapImageSpec, known_map, render_map_image

#: the figures asserted below (docs/method.md §3)
CONTINUOUS_MEDIAN_ERROR_PCT = 1.0
FIT_B0_TOL_PCT = 1.0
FIT_CENTRE_TOL_SPAN = 0.02
#: detection must find the frame and the colour bar to within this many pixels
BOX_TOL_PX = 2.5

CASES = {
    "jet-continuous-png": MapImageSpec(cmap="jet"),
    "viridis-continuous-jpg": MapImageSpec(cmap="viridis", fmt="jpg", width_px=800, height_px=640),
    "parula-continuous-png-small": MapImageSpec(cmap="parula", width_px=640, height_px=480),
    "greys-continuous-jpg": MapImageSpec(cmap="greys", fmt="jpg", width_px=800, height_px=640),
    "jet-banded-png": MapImageSpec(cmap="jet", style="banded", width_px=800, height_px=640),
    "viridis-banded-jpg": MapImageSpec(cmap="viridis", style="banded", fmt="jpg"),
    "parula-banded-jpg-small": MapImageSpec(cmap="parula", style="banded", fmt="jpg", width_px=640, height_px=480,
                                            band_step_pct=7.0),
    "viridis-horizontal-bar": MapImageSpec(cmap="viridis", colorbar_orientation="horizontal", width_px=800, height_px=640),
}


def _options(spec: MapImageSpec, **kw) -> ImageOptions:
    base = dict(speed_range=spec.speed_range, torque_range=spec.torque_range, colorbar_range=spec.colorbar_range)
    return ImageOptions(**(base | kw))


@pytest.fixture(scope="module")
def pictures(tmp_path_factory):
    """Every case drawn once (seed = position), read once with detection."""
    folder = tmp_path_factory.mktemp("maps")
    out = {}
    for i, (name, spec) in enumerate(CASES.items()):
        truth = render_map_image(folder / f"{name}.{spec.fmt}", spec, seed=100 + i)
        out[name] = (truth, extract_map_samples(truth.path, _options(spec)))
    return out


def _errors(truth, ext) -> np.ndarray:
    s = ext.samples
    return s["efficiency_pct"].to_numpy() - truth.clipped_truth(s["speed_rpm"], s["torque_nm"])


@pytest.mark.parametrize("name", [n for n, s in CASES.items() if s.style == "continuous"])
def test_continuous_maps_within_one_point(pictures, name):
    truth, ext = pictures[name]
    err = _errors(truth, ext)
    assert len(err) > 2000
    assert np.median(np.abs(err)) <= CONTINUOUS_MEDIAN_ERROR_PCT
    assert not ext.palette.banded


@pytest.mark.parametrize("name", [n for n, s in CASES.items() if s.style == "banded"])
def test_banded_maps_within_half_a_band(pictures, name):
    truth, ext = pictures[name]
    err = _errors(truth, ext)
    assert len(err) > 2000
    assert np.median(np.abs(err)) <= 0.5 * truth.spec.band_step_pct
    assert ext.palette.banded
    assert ext.palette.band_width_pct == pytest.approx(truth.spec.band_step_pct, rel=0.3)
    # values are band centres: never more than half a band (plus a rim pixel's worth) off
    assert np.percentile(np.abs(err), 95) <= 0.5 * truth.spec.band_step_pct + 0.5


@pytest.mark.parametrize("name", list(CASES))
def test_frame_and_colour_bar_found(pictures, name):
    truth, ext = pictures[name]
    assert np.allclose(ext.plot_box, truth.plot_box, atol=BOX_TOL_PX)
    # the bar's coloured pixels lie just inside matplotlib's bar box
    assert np.allclose(ext.colorbar_box, truth.colorbar_box, atol=BOX_TOL_PX)
    assert ext.detection["plot_box"] == "frame-lines" and ext.detection["colorbar_box"] == "strip"


@pytest.mark.parametrize("name", ["jet-continuous-png", "viridis-banded-jpg", "greys-continuous-jpg"])
def test_paraboloid_from_picture_matches_fit_of_underlying_data(pictures, name):
    truth, ext = pictures[name]
    known = truth.known
    table = known.table(np.linspace(0, 800, 81), np.linspace(0, 190, 77))
    table = table.assign(efficiency_pct=truth.clipped_truth(table["speed_rpm"], table["torque_nm"]))
    ref = fit_efficiency(table)
    got = fit_efficiency(ext.samples)
    assert ref and got
    assert got.values["b0_pct"] == pytest.approx(ref.values["b0_pct"], abs=FIT_B0_TOL_PCT)
    assert got.values["speed_center_rpm"] == pytest.approx(ref.values["speed_center_rpm"], abs=FIT_CENTRE_TOL_SPAN * 800)
    assert got.values["torque_center_nm"] == pytest.approx(ref.values["torque_center_nm"], abs=FIT_CENTRE_TOL_SPAN * 190)


def test_island_centre_is_the_paraboloid_centre(tmp_path):
    known = known_map(7, skew_pct=0.0, cross_pct=0.0, speed_center_rpm=230.0, torque_center_nm=60.0)
    for spec in (MapImageSpec(cmap="viridis", width_px=800, height_px=640),
                 MapImageSpec(cmap="jet", style="banded", fmt="jpg", width_px=800, height_px=640)):
        truth = render_map_image(tmp_path / f"island.{spec.fmt}", spec, known=known)
        island = extract_map_samples(truth.path, _options(spec)).summary()["island_center"]
        assert island["speed_rpm"] == pytest.approx(230.0, abs=FIT_CENTRE_TOL_SPAN * 800)
        assert island["torque_nm"] == pytest.approx(60.0, abs=FIT_CENTRE_TOL_SPAN * 190)
        assert island["efficiency_pct"] == pytest.approx(known.b0_pct, abs=2.5)
        assert island["touches_edge"] is False


def test_summary_is_json_and_counts_add_up(pictures):
    truth, ext = pictures["jet-continuous-png"]
    summary = json.loads(json.dumps(ext.summary()))
    px = summary["pixels"]
    assert px["kept"] + px["rejected"] == px["plot"]
    assert sum(px["rejected_by_reason"].values()) == px["rejected"]
    assert set(px["rejected_by_reason"]) == set(REASONS)
    # the blank region above the torque limit is the largest rejected class; grid lines are found
    assert px["rejected_by_reason"]["background"] == max(px["rejected_by_reason"].values())
    assert px["rejected_by_reason"]["grid"] > 1000
    assert summary["samples"] == len(ext.samples)
    assert summary["detection"]["colorbar_orientation"] == "vertical"
    assert set(summary["island_center"]) >= {"speed_rpm", "torque_nm", "efficiency_pct"}
    # censored: -1 / +1 at or beyond the colour bar's ends, 0 exact (docs/method.md, pictures)
    assert list(ext.samples.columns) == ["speed_rpm", "torque_nm", "efficiency_pct", "censored"]


def test_no_sample_from_the_infeasible_region(pictures):
    truth, ext = pictures["viridis-banded-jpg"]
    s = ext.samples
    limit = truth.known.torque_limit_nm(s["speed_rpm"].to_numpy())
    # a sample may sit a couple of pixels above the drawn curve, never well inside the blank area
    assert np.all(s["torque_nm"].to_numpy() <= limit + 3 * 190 / 640)


def test_overlay_is_a_png_of_the_picture(pictures):
    truth, ext = pictures["parula-continuous-png-small"]
    png = ext.overlay_png(lambda n, t: truth.known.efficiency_pct(n, t))
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == read_image(truth.path).shape
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert ext.overlay_png() != png  # the model's contours are drawn


def test_reference_pixels_equal_ranges_and_overrides_equal_detection(pictures):
    truth, ext = pictures["jet-banded-png"]
    x0, y0, x1, y1 = ext.plot_box
    spec = truth.spec
    by_ref = extract_map_samples(truth.path, ImageOptions(
        speed_ref=(x0, 0.0, x1, 800.0), torque_ref=(y1, 0.0, y0, 190.0), colorbar_range=spec.colorbar_range))
    assert by_ref.samples.equals(ext.samples)
    over = extract_map_samples(truth.path, _options(spec, plot_box=ext.plot_box, colorbar_box=ext.colorbar_box))
    assert over.samples.equals(ext.samples)
    assert over.detection["plot_box"] == "override" and over.detection["colorbar_box"] == "override"
    # references off the frame: half the axis given by two interior ticks
    half = extract_map_samples(truth.path, ImageOptions(
        speed_ref=(x0, 0.0, (x0 + x1) / 2, 400.0), torque_range=spec.torque_range, colorbar_range=spec.colorbar_range))
    assert np.allclose(half.samples["speed_rpm"], ext.samples["speed_rpm"], atol=800 / (x1 - x0))


def test_speed_axis_in_rad_s(tmp_path):
    spec = MapImageSpec(cmap="viridis", speed_unit="rad_s", speed_range=(0.0, 80.0), width_px=640, height_px=480)
    truth = render_map_image(tmp_path / "rad.png", spec, seed=3)
    ext = extract_map_samples(truth.path, _options(spec, speed_unit="rad_s"))
    assert ext.samples["speed_rpm"].max() == pytest.approx(80.0 / RAD_S_PER_RPM, rel=0.02)
    assert np.median(np.abs(_errors(truth, ext))) <= CONTINUOUS_MEDIAN_ERROR_PCT


def test_same_seed_same_picture_same_samples(tmp_path):
    spec = MapImageSpec(cmap="jet", fmt="jpg", width_px=400, height_px=320)
    a = render_map_image(tmp_path / "a.jpg", spec, seed=5)
    b = render_map_image(tmp_path / "b.jpg", spec, seed=5)
    c = render_map_image(tmp_path / "c.jpg", spec, seed=6)
    digest = [hashlib.sha256(t.path.read_bytes()).hexdigest() for t in (a, b, c)]
    assert digest[0] == digest[1] != digest[2]
    s1 = extract_map_samples(a.path, _options(spec)).samples
    s2 = extract_map_samples(a.path, _options(spec)).samples
    assert s1.equals(s2)


def test_max_samples_sets_the_stride(pictures):
    truth, ext = pictures["jet-continuous-png"]
    few = extract_map_samples(truth.path, _options(truth.spec, max_samples=500))
    assert 300 <= len(few.samples) <= 800
    assert few.stride_px > ext.stride_px


@pytest.mark.parametrize("spec", [
    MapImageSpec(cmap="hot", width_px=640, height_px=512),  # white at the top end of the bar
    MapImageSpec(cmap="turbo", fmt="jpg", width_px=640, height_px=512, open_frame=True),  # L-shaped frame
    MapImageSpec(cmap="viridis", style="banded", colorbar_extend="both", width_px=640, height_px=512),
    MapImageSpec(cmap="jet", width_px=640, height_px=512, dpi=150, grid=False),  # big text, long ticks
], ids=["hot", "turbo-open-frame", "extend-triangles", "dpi150"])
def test_picture_variants(tmp_path, spec):
    truth = render_map_image(tmp_path / f"variant.{spec.fmt}", spec, seed=31)
    ext = extract_map_samples(truth.path, _options(spec))
    limit = 0.5 * spec.band_step_pct if spec.style == "banded" else CONTINUOUS_MEDIAN_ERROR_PCT
    assert np.median(np.abs(_errors(truth, ext))) <= limit
    assert np.allclose(ext.plot_box, truth.plot_box, atol=BOX_TOL_PX)


def test_frame_beside_dark_map_colours(tmp_path):
    # a steep map that fills the frame: dark blue (jet's low end) along every side, tick marks
    # breaking the frame lines where they meet it
    known = known_map(3, b1_per_rpm2=6e-4, b2_per_nm2=8e-3, speed_center_rpm=400.0, torque_center_nm=95.0,
                      power_max_w=1e6, torque_max_nm=500.0)
    spec = MapImageSpec(cmap="jet", grid=False, width_px=800, height_px=640)
    truth = render_map_image(tmp_path / "dark.png", spec, known=known)
    ext = extract_map_samples(truth.path, _options(spec))
    assert np.allclose(ext.plot_box, truth.plot_box, atol=BOX_TOL_PX)
    assert np.median(np.abs(_errors(truth, ext))) <= CONTINUOUS_MEDIAN_ERROR_PCT


@pytest.mark.parametrize("fmt,size", [("png", (800, 640)), ("jpg", (640, 480))])
def test_iso_line_map_with_levels(tmp_path, fmt, size):
    spec = MapImageSpec(style="lines", fmt=fmt, width_px=size[0], height_px=size[1])
    truth = render_map_image(tmp_path / f"lines.{fmt}", spec, seed=21)
    ext = extract_map_samples(truth.path, ImageOptions(speed_range=(0, 800), torque_range=(0, 190),
                                                       levels=list(spec.line_levels)))
    s = ext.samples
    err = s["efficiency_pct"] - truth.known.efficiency_pct(s["speed_rpm"], s["torque_nm"])
    assert len(s) > 1000 and np.median(np.abs(err)) <= 0.5
    assert set(s["efficiency_pct"]) == set(spec.line_levels)  # every line found and levelled
    ref = fit_efficiency(truth.known.table(np.linspace(0, 800, 81), np.linspace(0, 190, 77))).values
    got = fit_efficiency(s).values
    assert got["b0_pct"] == pytest.approx(ref["b0_pct"], abs=FIT_B0_TOL_PCT)
    assert got["speed_center_rpm"] == pytest.approx(ref["speed_center_rpm"], abs=FIT_CENTRE_TOL_SPAN * 800)
    assert got["torque_center_nm"] == pytest.approx(ref["torque_center_nm"], abs=FIT_CENTRE_TOL_SPAN * 190)
    summary = json.loads(json.dumps(ext.summary()))
    assert summary["colorbar_box"] is None and summary["levels_pct"] == list(spec.line_levels)
    assert ext.overlay_png()[:4] == b"\x89PNG"
    # too few levels for the lines drawn: refused, naming the option
    with pytest.raises(InputError, match="`levels`"):
        extract_map_samples(truth.path, ImageOptions(speed_range=(0, 800), torque_range=(0, 190), levels=[70, 78, 84]))


# ---------------------------------------------------------------------------------------------
# bad input: one clear line each


@pytest.fixture(scope="module")
def small_picture(tmp_path_factory):
    spec = MapImageSpec(cmap="jet", width_px=480, height_px=384)
    return render_map_image(tmp_path_factory.mktemp("bad") / "map.png", spec, seed=1)


def _message(path, **kw) -> str:
    opts = dict(speed_range=(0, 800), torque_range=(0, 190), colorbar_range=(40, 96)) | kw
    with pytest.raises(InputError) as info:
        extract_map_samples(path, ImageOptions(**opts))
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg
    return msg


def test_not_an_image(tmp_path):
    bad = tmp_path / "map.png"
    bad.write_text("speed_rpm,torque_nm\n1,2\n")
    assert "not an image" in _message(bad)
    assert "not found" in _message(tmp_path / "missing.png")


def test_tiny_image(tmp_path):
    tiny = tmp_path / "tiny.png"
    cv2.imwrite(str(tiny), np.full((60, 80, 3), 255, np.uint8))
    assert "too small" in _message(tiny)


@pytest.mark.parametrize("field,value,words", [
    ("speed_range", (800, 0), "reversed"),
    ("torque_range", (100, 100), "zero-width"),
    ("colorbar_range", (96, 40), "reversed"),
    ("colorbar_range", (40, 120), "outside 0-100"),
    ("colorbar_range", (-5, 96), "outside 0-100"),
    ("speed_unit", "kmh", "rpm, rad_s"),
    ("colorbar_range", None, "`colorbar_range`"),
    ("speed_ref", (100, 0, 100, 800), "must differ"),
    ("levels", [80, 76, 90], "increasing"),
])
def test_bad_options(small_picture, field, value, words):
    assert words in _message(small_picture.path, **{field: value})


def test_no_frame_names_the_plot_box_override(tmp_path):
    # a colour gradient with no axes frame
    img = np.full((300, 400, 3), 255, np.uint8)
    img[50:250, 50:300] = cv2.applyColorMap(np.tile(np.linspace(0, 255, 250).astype(np.uint8), (200, 1)), cv2.COLORMAP_JET)
    path = tmp_path / "noframe.png"
    cv2.imwrite(str(path), img)
    assert "`plot_box`" in _message(path)


def test_no_colour_bar_names_the_colorbar_box_override(tmp_path, small_picture):
    img = read_image(small_picture.path)
    x0 = int(small_picture.colorbar_box[0]) - 4
    img[:, x0:] = 255  # paint the colour bar and its labels out
    path = tmp_path / "nobar.png"
    cv2.imwrite(str(path), img)
    msg = _message(path)
    assert "`colorbar_box`" in msg and "no colour bar" in msg


def test_greyscale_plot_with_colour_bar(tmp_path, small_picture):
    img = read_image(small_picture.path)
    x0, y0, x1, y1 = (int(v) for v in small_picture.plot_box)
    grey = cv2.cvtColor(cv2.cvtColor(img[y0:y1, x0:x1], cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    img[y0:y1, x0:x1] = grey
    path = tmp_path / "greyplot.png"
    cv2.imwrite(str(path), img)
    assert "greyscale" in _message(path)


def test_colour_map_printed_in_grey(tmp_path, small_picture):
    img = read_image(small_picture.path)
    path = tmp_path / "printed.png"
    cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))  # jet in grey: lightness not monotonic
    assert "grey" in _message(path)


def test_override_box_outside_the_picture(small_picture):
    assert "`plot_box`" in _message(small_picture.path, plot_box=(10, 10, 5000, 300))
    assert "`colorbar_box`" in _message(small_picture.path, colorbar_box=(300, 50, 290, 300))


def test_wrong_colour_bar_box_is_refused(small_picture):
    # a box on the white margin: nothing in the plot matches its colours
    msg = _message(small_picture.path, colorbar_box=(2, 2, 12, 200))
    assert "`colorbar_box`" in msg
