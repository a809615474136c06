"""Efficiency-map pictures drawn WITHOUT the project's generator (``tests/data/maps/pictures.py``):
the fit from the picture against the least-squares fit of the table it was drawn from, over what
the picture can show (the same fit, with the table's values at or beyond the censoring bounds
censored the way the picture censors them); and every self-check of the reading fails where it
should (docs/method.md, "Efficiency-map pictures")."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from ecobench.data import map_image
from ecobench.data.efficiency_map import map_from_image
from ecobench.data.map_image import ImageOptions, extract_map_samples, image_header, read_image_scaled
from ecobench.errors import InputError
from ecobench.fit.efficiency import FitOptions, fit_efficiency, fit_efficiency_map
from ecobench.models.efficiency import paraboloid_pct

_spec = importlib.util.spec_from_file_location("map_pictures", Path(__file__).resolve().parents[1] / "data" / "maps" / "pictures.py")
P = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = P  # dataclasses look their module up
_spec.loader.exec_module(P)

#: targets (B0 in points, centres in % of the axis span): continuous / banded, JPEG, uneven, lines
B0_TOL_PCT = 1.0
CENTRE_TOL = {"continuous": 0.02, "banded": 0.03, "lines": 0.03}
BRIEF_UNEVEN = [54.28, 70, 75, 80, 85, 90, 91, 92, 93, 94, 95, 96, 97, 98]

CASES = {
    # (1) flat pcolormesh cells (long uniform strips), white above the torque limit, bar 40-96
    "pcolormesh-jet-loss": lambda d: P.pcolormesh_picture(d / "a.png"),
    "pcolormesh-jet-PM25": lambda d: P.pcolormesh_picture(d / "b.png", P.advisor_map("PM25"), cell=(100, 2.5),
                                                         speed_range=(0, 6000), torque_range=(0, 160), bar=(60, 90)),
    "pcolormesh-jet-PM32ev-jpg": lambda d: P.pcolormesh_picture(d / "c.jpg", P.advisor_map("PM32ev"), cell=(50, 2.5),
                                                               speed_range=(0, 7500), torque_range=(0, 225), bar=(76, 94),
                                                               quality=75),
    "imshow-turbo-loss": lambda d: P.imshow_picture(d / "d.png"),
    # (2) banded viridis, black labelled iso-lines, grey grid, extension triangles; PNG and JPEG q75
    "contourf-viridis-PM25-png": lambda d: P.contourf_picture(d / "e.png", P.advisor_map("PM25"), levels=list(range(66, 91, 2)),
                                                             speed_range=(0, 6000), torque_range=(0, 160)),
    "contourf-viridis-PM25-jpg": lambda d: P.contourf_picture(d / "f.jpg", P.advisor_map("PM25"), levels=list(range(66, 91, 2)),
                                                             speed_range=(0, 6000), torque_range=(0, 160), quality=75),
    "contourf-viridis-loss-jpg": lambda d: P.contourf_picture(d / "g.jpg", quality=75),
    # (3) uneven levels on matplotlib's default bar (every band the same height)
    "contourf-turbo-uneven-PM49": lambda d: P.contourf_picture(d / "h.png", P.advisor_map("PM49"), levels=BRIEF_UNEVEN,
                                                              cmap_name="turbo", speed_range=(0, 8500), torque_range=(0, 275),
                                                              extend="neither", lines=False, grid_colour=None),
    "contourf-parula-uneven-PM32ev-jpg": lambda d: P.contourf_picture(d / "i.jpg", P.advisor_map("PM32ev"),
                                                                     levels=[76, 84, 88, 90, 91, 92, 93, 94], cmap_name="parula",
                                                                     speed_range=(0, 7500), torque_range=(0, 225),
                                                                     extend="neither", quality=75),
    # (4) iso-efficiency lines of one colour over iso-power lines of another and a black grid
    "lines-blue-red-PM25": lambda d: P.iso_line_picture(d / "j.png", P.advisor_map("PM25"), levels=(72, 78, 82, 85, 87, 88, 89),
                                                        speed_range=(0, 6000), torque_range=(0, 160), power_kw=(5, 10, 15, 20)),
    "lines-green-grey-PM25-jpg": lambda d: P.iso_line_picture(d / "k.jpg", P.advisor_map("PM25"),
                                                              levels=(72, 78, 82, 85, 87, 88, 89), speed_range=(0, 6000),
                                                              torque_range=(0, 160), power_kw=(5, 10, 15, 20), quality=75,
                                                              line_colour="#2ca02c", power_colour="0.5"),
}
#: the loss model is no paraboloid at all; like the thesis, fit the region the vehicle drives in
FIT_OPTIONS = {"contourf-viridis-loss-jpg": FitOptions(min_efficiency_pct=70.0)}


@pytest.fixture(scope="module")
def drawn(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pictures")
    return {name: make(folder) for name, make in CASES.items()}


def _fit_both(pic, options=None, **read):
    ext = extract_map_samples(pic.path, ImageOptions(**pic.options(**read)))
    got = fit_efficiency(ext.samples, options=options)
    ref = fit_efficiency(pic.reference_samples(), options=options)
    return ext, got, ref


@pytest.mark.parametrize("name", list(CASES))
def test_fit_from_picture_matches_fit_of_its_table(drawn, name):
    pic = drawn[name]
    ext, got, ref = _fit_both(pic, FIT_OPTIONS.get(name))
    assert got and ref
    g, r = got.values, ref.values
    tol = CENTRE_TOL["continuous" if pic.kind == "continuous" and pic.path.suffix == ".png" else pic.kind]
    if pic.kind == "continuous" and pic.path.suffix != ".png":
        tol = CENTRE_TOL["banded"]  # JPEG
    assert g["b0_pct"] == pytest.approx(r["b0_pct"], abs=B0_TOL_PCT)
    assert g["speed_center_rpm"] == pytest.approx(r["speed_center_rpm"], abs=tol * np.ptp(pic.speed_range))
    assert g["torque_center_nm"] == pytest.approx(r["torque_center_nm"], abs=tol * np.ptp(pic.torque_range))
    checks = ext.check_fit(lambda n, t: paraboloid_pct(n, t, **g))
    assert all(c.passed for c in checks), [c.summary() for c in checks if not c.passed]
    assert json.loads(json.dumps(ext.summary()))["round_trip"]["mean_abs_pct"] >= 0


def test_uniform_strips_of_bar_colours_are_data_not_grid(drawn):
    # pcolormesh cells are long uniform strips with steps between them: none of it is grid
    ext = extract_map_samples(drawn["pcolormesh-jet-loss"].path, ImageOptions(**drawn["pcolormesh-jet-loss"].options()))
    px = ext.pixel_counts()
    assert px["rejected_by_reason"]["grid"] == 0
    assert px["kept"] / (px["plot"] - px["rejected_by_reason"]["background"]) > 0.98
    # a real grid over the same cells is found (and only the grid)
    pic = P.pcolormesh_picture(drawn["pcolormesh-jet-loss"].path.with_name("grid.png"), grid_colour="0.5")
    px = extract_map_samples(pic.path, ImageOptions(**pic.options())).pixel_counts()
    assert px["rejected_by_reason"]["grid"] > 2000
    assert px["kept"] / (px["plot"] - px["rejected_by_reason"]["background"]) > 0.9


def test_bar_ends_are_censored_and_fitted_as_bounds(drawn):
    pic = drawn["pcolormesh-jet-loss"]
    ext = extract_map_samples(pic.path, ImageOptions(**pic.options()))
    s = ext.samples
    low = s[s.censored < 0]
    assert len(low) > 30 and np.all(low.efficiency_pct == 40.0)
    # the censored samples are where the table is at or below 40 %
    truth = P.LossModelMap().efficiency_pct(low.speed_rpm, low.torque_nm)
    assert np.median(truth) < 40.5
    assert ext.summary()["censored"]["n_low"] == len(low)
    bound = fit_efficiency(s)
    drop = fit_efficiency(s, options=FitOptions(censored="drop"))
    value = fit_efficiency(s.drop(columns="censored"))
    assert bound.extra["censored"]["mode"] == "bound" and bound.quality["n_censored_low"] == len(low)
    assert drop.quality["n_fitted"] == len(s) - len(low)
    # a censored-low point only counts where the surface is above its bound
    assert bound.quality["n_censored_violated"] <= len(low)
    model = paraboloid_pct(low.speed_rpm, low.torque_nm, **bound.values)
    assert np.mean(model > 40.0 + 1e-6) * len(low) == bound.quality["n_censored_violated"]
    assert value.values != bound.values


def test_censored_bound_fit_on_known_values():
    # a paraboloid clipped at 80 %: bounds recover it, clipped values as values do not
    n, t = np.meshgrid(np.linspace(0, 800, 41), np.linspace(0, 190, 39))
    eta = paraboloid_pct(n, t, 95.0, 1.2e-4, 1.4e-3, 300.0, 70.0).ravel()
    cens = np.where(eta <= 80.0, -1, 0)
    import pandas as pd

    frame = pd.DataFrame({"speed_rpm": n.ravel(), "torque_nm": t.ravel(), "efficiency_pct": np.maximum(eta, 80.0),
                          "censored": cens})
    bound = fit_efficiency(frame).values
    clipped = fit_efficiency(frame.drop(columns="censored")).values
    assert bound["b0_pct"] == pytest.approx(95.0, abs=0.05)
    assert bound["b1_per_rpm2"] == pytest.approx(1.2e-4, rel=0.02)
    assert abs(clipped["b1_per_rpm2"] - 1.2e-4) > 0.1 * 1.2e-4
    centroid = fit_efficiency(frame, options=FitOptions(method="centroid")).values
    assert centroid["b0_pct"] == pytest.approx(95.0, abs=0.5)


# ---------------------------------------------------------------------------------------------
# banded bars: levels


def test_uneven_bands_need_levels_and_the_check_says_so(drawn):
    pic = drawn["contourf-turbo-uneven-PM49"]
    ext, got, ref = _fit_both(pic, colorbar_levels=None, colorbar_range=(54.28, 98.0))
    assert ext.palette.mapping == "linear" and ext.palette.n_bands == 13
    assert any("`colorbar_levels`" in w for w in ext.warnings)
    assert abs(got.values["b0_pct"] - ref.values["b0_pct"]) > 5  # the wrong answer the check stops
    checks = {c.name: c for c in ext.check_fit(lambda n, t: paraboloid_pct(n, t, **got.values))}
    assert not checks["band_spacing"].passed and "`colorbar_levels`" in checks["band_spacing"].message
    # given the levels, the bands are mapped to them and the check is not needed
    ext = extract_map_samples(pic.path, ImageOptions(**pic.options()))
    assert ext.palette.mapping == "levels"
    assert sorted(set(ext.samples.efficiency_pct.round(3))) == sorted({round(0.5 * (a + b), 3) for a, b in
                                                                      zip(BRIEF_UNEVEN, BRIEF_UNEVEN[1:])} & set(ext.samples.efficiency_pct.round(3)))
    assert "band_spacing" not in {c.name for c in ext.check_fit(lambda n, t: paraboloid_pct(n, t, **got.values))}


def test_even_bands_read_linearly_pass_the_band_spacing_check(drawn):
    pic = drawn["contourf-viridis-PM25-png"]
    ext, got, ref = _fit_both(pic, colorbar_levels=None, colorbar_range=(66.0, 90.0))
    assert any("`colorbar_levels`" in w for w in ext.warnings)  # a warning, not a failure
    checks = {c.name: c for c in ext.check_fit(lambda n, t: paraboloid_pct(n, t, **got.values))}
    assert checks["band_spacing"].passed
    assert got.values["b0_pct"] == pytest.approx(ref.values["b0_pct"], abs=B0_TOL_PCT)


def test_band_count_must_match_the_levels(drawn):
    pic = drawn["contourf-turbo-uneven-PM49"]
    with pytest.raises(InputError, match=r"shows 13 bands but `colorbar_levels` gives 12"):
        extract_map_samples(pic.path, ImageOptions(**pic.options(colorbar_levels=BRIEF_UNEVEN[:-1], colorbar_range=None)))
    cont = drawn["pcolormesh-jet-PM25"]
    with pytest.raises(InputError, match="continuous"):
        extract_map_samples(cont.path, ImageOptions(**cont.options(colorbar_levels=[60, 70, 80, 90], colorbar_range=None)))
    with pytest.raises(InputError, match="`colorbar_range`"):
        extract_map_samples(pic.path, ImageOptions(**pic.options(colorbar_range=(40, 96))))


# ---------------------------------------------------------------------------------------------
# iso-line pictures


def test_two_colour_iso_lines_need_the_line_colour(drawn):
    pic = drawn["lines-blue-red-PM25"]
    with pytest.raises(InputError, match="`line_colour`"):
        extract_map_samples(pic.path, ImageOptions(**pic.options(line_colour=None)))
    with pytest.raises(InputError, match="no line of colour"):
        extract_map_samples(pic.path, ImageOptions(**pic.options(line_colour="magenta")))
    with pytest.raises(InputError, match="not a colour"):
        extract_map_samples(pic.path, ImageOptions(**pic.options(line_colour="bluish")))
    by_rgb = extract_map_samples(pic.path, ImageOptions(**pic.options(line_colour="31,119,180")))
    by_name = extract_map_samples(pic.path, ImageOptions(**pic.options()))
    assert by_rgb.samples.equals(by_name.samples)
    found = set(by_name.samples.efficiency_pct[by_name.samples.censored == 0])
    assert found <= set(pic.line_levels) and len(found) >= len(pic.line_levels) - 1


def test_open_top_level_is_reported_and_too_little_usable_area_fails(tmp_path):
    # the loss model's 91 % line runs from the top frame to the right frame: open, and most of the
    # plot lies beyond the end levels
    pic = P.iso_line_picture(tmp_path / "open.png")
    ext = extract_map_samples(pic.path, ImageOptions(**pic.options()))
    assert 91.0 in ext.open_levels and ext.island["closed"] is False
    assert "open" in ext.island["method"] and any("open" in w for w in ext.warnings)
    usable = {c.name: c for c in ext.checks}["usable_fraction"]
    assert not usable.passed and usable.value < 0.3
    # with the levels that close the island, it is closed and enough of the plot is usable
    pic = P.iso_line_picture(tmp_path / "closed.png", levels=(70, 80, 86, 89, 91, 92.5, 93.3))
    ext = extract_map_samples(pic.path, ImageOptions(**pic.options()))
    assert 93.3 not in ext.open_levels and ext.island["closed"] is True
    assert all(c.passed for c in ext.checks)


# ---------------------------------------------------------------------------------------------
# every other self-check fails where it should


def _check(ext, name):
    return {c.name: c for c in ext.checks}[name]


def test_usable_fraction_fails_on_a_mostly_unreadable_plot(drawn, tmp_path):
    pic = drawn["pcolormesh-jet-PM25"]
    img = cv2.imread(str(pic.path))
    ext = extract_map_samples(pic.path, ImageOptions(**pic.options()))
    x0, y0, x1, y1 = ext.plot_box
    # a legend box in a grey the bar does not have over three quarters of the plot
    w, h = x1 - x0, y1 - y0
    img[y0 + h // 8:y1 - h // 8, x0 + w // 8:x1 - w // 8] = (150, 150, 150)
    path = tmp_path / "hatched.png"
    cv2.imwrite(str(path), img)
    assert _check(ext, "usable_fraction").passed
    assert not _check(extract_map_samples(path, ImageOptions(**pic.options())), "usable_fraction").passed


def test_colour_match_fails_on_a_recoloured_plot(drawn, tmp_path):
    pic = drawn["pcolormesh-jet-PM25"]
    img = cv2.imread(str(pic.path))
    ext = extract_map_samples(pic.path, ImageOptions(**pic.options()))
    x0, y0, x1, y1 = ext.plot_box
    lab = cv2.cvtColor(img[y0:y1, x0:x1], cv2.COLOR_BGR2LAB).astype(np.int16)
    lab[:, :, 0] = np.clip(lab[:, :, 0] + 16, 0, 255)  # a lighter plot than its bar (colour management)
    img[y0:y1, x0:x1] = cv2.cvtColor(lab.astype(np.uint8), cv2.COLOR_LAB2BGR)
    path = tmp_path / "recoloured.png"
    cv2.imwrite(str(path), img)
    assert _check(ext, "colour_match_delta_e").passed
    bad = extract_map_samples(path, ImageOptions(**pic.options()))
    assert not _check(bad, "colour_match_delta_e").passed


def test_censored_fraction_fails_when_the_bar_does_not_cover_the_map(tmp_path):
    pic = P.pcolormesh_picture(tmp_path / "narrow.png", bar=(94.0, 97.0))
    ext = extract_map_samples(pic.path, ImageOptions(**pic.options()))
    assert ext.summary()["censored"]["n_low"] > 0.5 * len(ext.samples)
    assert not _check(ext, "censored_fraction").passed


def test_island_centre_fails_on_a_ring_shaped_top(tmp_path):
    class Ring:
        def efficiency_pct(self, n, t):
            r = np.hypot((np.asarray(n) - 400) / 400, (np.asarray(t) - 95) / 95)
            return 94 - 60 * (r - 0.5) ** 2

        def torque_limit_nm(self, n):
            return np.full(np.shape(n), 1e9)

    pic = P.pcolormesh_picture(tmp_path / "ring.png", Ring(), cell=(5, 1.25))
    ext = extract_map_samples(pic.path, ImageOptions(**pic.options()))
    assert ext.island["inside_px"] > 10
    assert not _check(ext, "island_centre").passed
    good = extract_map_samples(P.pcolormesh_picture(tmp_path / "ok.png").path, ImageOptions(**pic.options()))
    assert _check(good, "island_centre").passed


def test_round_trip_fails_for_a_surface_that_does_not_draw_the_picture(drawn):
    pic = drawn["pcolormesh-jet-PM25"]
    ext, got, _ = _fit_both(pic)
    ok = {c.name: c for c in ext.check_fit(lambda n, t: paraboloid_pct(n, t, **got.values))}["round_trip_mean_abs_pct"]
    assert ok.passed and ok.value < 0.1 * 30
    shifted = dict(got.values, speed_center_rpm=got.values["speed_center_rpm"] + 2500)
    bad = {c.name: c for c in ext.check_fit(lambda n, t: paraboloid_pct(n, t, **shifted))}["round_trip_mean_abs_pct"]
    assert not bad.passed and bad.limit == pytest.approx(0.15 * 30)
    assert ext.summary()["round_trip"]["mean_abs_pct"] == pytest.approx(bad.value)
    png = ext.overlay_png(lambda n, t: paraboloid_pct(n, t, **shifted))
    assert png[:4] == b"\x89PNG"


# ---------------------------------------------------------------------------------------------
# hostile input: the size comes from the header, before decoding


def test_huge_png_is_refused_from_its_header_without_decoding(tmp_path, monkeypatch):
    path = P.huge_png_header(tmp_path / "bomb.png", 30000, 30000)
    assert path.stat().st_size < 400_000
    assert image_header(path) == ("png", 30000, 30000)

    def never(*args, **kwargs):  # decoding it would take 900 megapixels
        raise AssertionError("decoded")

    monkeypatch.setattr(map_image.cv2, "imdecode", never)
    monkeypatch.setattr(map_image.np, "fromfile", never)
    with pytest.raises(InputError) as info:
        extract_map_samples(path, ImageOptions(speed_range=(0, 1), torque_range=(0, 1), colorbar_range=(40, 96)))
    msg = str(info.value)
    assert "\n" not in msg and "30000x30000" in msg and "`max_pixels`" in msg


def test_jpeg_size_from_its_frame_header(tmp_path):
    img = np.full((900, 1700, 3), 200, np.uint8)
    path = tmp_path / "big.jpg"
    cv2.imwrite(str(path), img)
    assert image_header(path) == ("jpeg", 1700, 900)
    with pytest.raises(InputError, match="1700x900"):
        read_image_scaled(path, max_pixels=1_000_000)


def test_large_pictures_are_read_at_a_bounded_resolution(drawn, monkeypatch):
    pic = drawn["pcolormesh-jet-PM25"]
    monkeypatch.setattr(map_image, "WORK_PIXELS", 200_000)
    bgr, size, scale = read_image_scaled(pic.path)
    assert bgr.shape[0] * bgr.shape[1] <= 200_000 and scale < 1 and size == (800, 600)
    ext = extract_map_samples(pic.path, ImageOptions(**pic.options()))
    assert ext.work_scale == scale and any("reduced" in w or "read at" in w for w in ext.warnings)
    assert ext.summary()["image_size_px"] == [800, 600]
    got = fit_efficiency(ext.samples).values
    ref = fit_efficiency(pic.reference_samples()).values
    assert got["speed_center_rpm"] == pytest.approx(ref["speed_center_rpm"], abs=0.02 * 6000)


def test_map_from_image_carries_censoring_and_checks(drawn):
    pic = drawn["pcolormesh-jet-loss"]
    emap, ext = map_from_image(pic.path, ImageOptions(**pic.options()))
    assert emap.censored is not None and (emap.censored < 0).sum() == (ext.samples.censored < 0).sum()
    assert any("censored" in note for note in emap.notes)
    result = fit_efficiency_map(emap)
    assert result.quality["n_censored_low"] == (emap.censored < 0).sum()
    # the error over the map is over exact points; the censored ones are counted apart
    analysis = result.extra["error_analysis"]["map"]
    assert analysis["n_points"] == int((emap.censored == 0).sum())
    assert analysis["n_censored"] == int((emap.censored != 0).sum())


# ---------------------------------------------------------------------------------------------
# the efficiency figure


def test_report_module_picks_no_backend_at_import():
    import subprocess
    import sys as _sys

    code = ("import matplotlib; matplotlib.use('svg'); import ecobench.report.efficiency; "
            "print(matplotlib.get_backend())")
    out = subprocess.run([_sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "svg"


def test_figure_of_a_picture_has_labelled_contours_of_map_and_fit_and_no_holes(drawn, tmp_path):
    from matplotlib.contour import ContourSet
    from matplotlib.patches import Rectangle

    from ecobench.data.files import save_figure
    from ecobench.report.efficiency import plot_efficiency

    pic = drawn["pcolormesh-jet-loss"]
    emap, ext = map_from_image(pic.path, ImageOptions(**pic.options()))
    fig = plot_efficiency(emap, fit_efficiency_map(emap))
    data_ax, fit_ax = fig.axes[0], fig.axes[1]
    for ax in (data_ax, fit_ax):
        contours = [c for c in ax.get_children() if isinstance(c, ContourSet)]
        assert contours and any(len(c.labelTexts) > 0 for c in contours)
    # the fit panel has the fit's iso-lines and the map's (dashed) over a filled surface
    assert len([c for c in fit_ax.get_children() if isinstance(c, ContourSet)]) == 3
    # where the picture gave nothing the data panel shows a hatched "no data" area, not a hole
    assert any(isinstance(p, Rectangle) and p.get_hatch() for p in data_ax.patches)
    assert any("censored" in t.get_text() for t in data_ax.get_legend().get_texts())
    path = save_figure(fig, tmp_path / "eff.png")
    assert path.read_bytes()[:4] == b"\x89PNG"
