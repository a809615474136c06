"""The recipe report as a page people read: the verdict first, tables with header cells, rendered
Markdown, no machine paths; rendered to PNG where a headless Chromium is installed."""

from __future__ import annotations

import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


class _Page(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tables: list[dict] = []
        self.text: list[str] = []
        self.tags: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        if tag == "table":
            self.tables.append({"th": 0, "td": 0})
        elif tag in ("th", "td") and self.tables:
            self.tables[-1][tag] += 1

    def handle_data(self, data):
        self.text.append(data)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    from ecobench.recipe import run_recipe

    out = tmp_path_factory.mktemp("quick") / "out"
    run = run_recipe(REPO / "recipes" / "quick.toml", out)
    assert run.passed
    return out


def test_html_report_renders_tables_with_header_cells_and_no_machine_path(quick_run):
    html = (quick_run / "report.html").read_text(encoding="utf-8")
    page = _Page()
    page.feed(html)
    text = "".join(page.text)
    assert len(page.tables) >= 3 and all(t["th"] > 0 and t["td"] > 0 for t in page.tables), page.tables
    assert "|---" not in html and "**" not in text and "`" not in text   # Markdown rendered, not shown
    assert "code" in page.tags and "strong" in page.tags and "<style>" in html
    for root in (str(quick_run.parent), str(REPO), str(Path.home()), "site-packages"):
        assert root not in html, root
    assert text.index("Passed") < text.index("Thesis versus ecobench")   # the verdict comes first
    assert "data:image/png;base64," in html


def test_markdown_report_paths_are_relative(quick_run):
    md = (quick_run / "report.md").read_text(encoding="utf-8")
    assert "{datasets}/bench/throttle_sweep.csv" in md and "![throttle](throttle.png)" in md
    assert str(quick_run) not in md and str(REPO) not in md


def test_a_failed_run_says_so_at_the_top(tmp_path):
    from ecobench.recipe import run_recipe

    recipe = tmp_path / "r.toml"
    recipe.write_text('[recipe]\nname = "t"\npreset = "test-bench"\n[[steps]]\nname = "throttle"\n'
                      'command = "calibrate-throttle"\ninputs = { data = "{datasets}/bench/throttle_sweep.csv", max_rms = 0.001 }\n')
    run = run_recipe(recipe, tmp_path / "out")
    assert not run.passed and run.exit_code == 1
    md = (tmp_path / "out" / "report.md").read_text()
    assert md.splitlines()[2].startswith("**Failed: stopped at step `throttle` (exit 1)")
    assert 'class="verdict fail"' in (tmp_path / "out" / "report.html").read_text()


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(CHROMIUM is None, reason="no headless Chromium on this machine (Debian package chromium)")
def test_report_renders_in_a_headless_browser(quick_run, tmp_path):
    png = tmp_path / "report.png"
    subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                    "--disable-component-update", "--disable-sync", "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
                    f"--screenshot={png}", "--window-size=1200,1600", (quick_run / "report.html").as_uri()],
                   check=True, capture_output=True, timeout=120)
    assert png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size > 20_000
