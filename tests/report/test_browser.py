"""The report in a real headless browser (Debian's chromium through playwright): it loads with no
console error and no network request, the 3D canvas draws, and hiding a class changes the drawing.

Skipped, with the reason, when playwright or a chromium binary is absent (CI installs both:
.ci/run and the test extra).
"""
from __future__ import annotations

import io
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from curbside.report import ReportLimits, build_report

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _chromium() -> str:
    for candidate in (os.environ.get("CURBSIDE_CHROMIUM"), "/usr/bin/chromium", shutil.which("chromium"),
                      shutil.which("chromium-browser")):
        if candidate and Path(candidate).is_file():
            return candidate
    pytest.skip("no chromium binary (apt-get install chromium, or set CURBSIDE_CHROMIUM)")


@pytest.fixture(scope="module")
def browser_page(run_folder):
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install playwright)")
    executable = _chromium()
    page_path = build_report(run_folder, limits=ReportLimits(points_3d=6000))
    with sync_api.sync_playwright() as pw, tempfile.TemporaryDirectory() as profile:
        context = pw.chromium.launch_persistent_context(profile, executable_path=executable, headless=True,
                                                        args=FLAGS, viewport={"width": 1200, "height": 900})
        page = context.new_page()
        events = {"console": [], "requests": []}
        page.on("console", lambda m: events["console"].append((m.type, m.text)))
        page.on("pageerror", lambda e: events["console"].append(("pageerror", str(e))))
        page.on("request", lambda r: events["requests"].append(r.url))
        # generous limits for a loaded CI machine; the page is ready in a few seconds on an idle one
        page.goto(page_path.resolve().as_uri(), wait_until="commit", timeout=60_000)
        page.wait_for_function("document.body.dataset.ready", timeout=60_000)
        yield page, events
        context.close()


def _pixels(page, selector: str) -> np.ndarray:
    from PIL import Image

    shot = page.locator(selector).screenshot()
    return np.asarray(Image.open(io.BytesIO(shot)).convert("RGB")).astype(int)


def _gl_canvas_pixels(page) -> np.ndarray:
    """The 3D view's WebGL canvas, as the screen shows it (its drawn area only)."""
    return _pixels(page, "#cloud3d-0")


def test_page_loads_offline_without_console_errors(browser_page):
    page, events = browser_page
    assert page.evaluate("document.body.dataset.ready") == "1"
    errors = [(kind, text) for kind, text in events["console"] if kind in ("error", "pageerror")]
    assert errors == []
    assert all(url.startswith(("file:", "data:", "blob:")) for url in events["requests"]), events["requests"]


def test_3d_canvas_has_webgl_and_draws(browser_page):
    page, _ = browser_page
    # plotly's 3D scene holds a live WebGL context (getContext returns the one it made)
    contexts = page.evaluate("Array.from(document.querySelectorAll('#cloud3d-0 canvas')).map(c =>"
                             " !!(c.getContext('webgl') || c.getContext('webgl2')))")
    assert any(contexts), "no WebGL context in the 3D view"
    px = _gl_canvas_pixels(page)
    # building (220,80,60) and road (70,70,80) points: reddish and dark grey pixels on white
    building = (abs(px[..., 0] - 220) < 40) & (abs(px[..., 1] - 80) < 40) & (abs(px[..., 2] - 60) < 40)
    road = (abs(px[..., 0] - 70) < 25) & (abs(px[..., 1] - 70) < 25) & (abs(px[..., 2] - 80) < 25)
    assert building.sum() > 200 and road.sum() > 200, (building.sum(), road.sum())


def _red(px) -> int:
    return int(((abs(px[..., 0] - 220) < 40) & (abs(px[..., 1] - 80) < 40) & (abs(px[..., 2] - 60) < 40)).sum())


def test_colour_switch_recolours_the_points(browser_page):
    page, _ = browser_page
    before = _gl_canvas_pixels(page)
    page.locator("select.colour[data-fig='0']").select_option("intensity")
    page.wait_for_function("Array.isArray(document.getElementById('cloud3d-0').data[0].marker.color)", timeout=5000)
    page.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    grey = _gl_canvas_pixels(page)
    drawn = lambda px: int((px.min(axis=2) < 235).sum())  # noqa: E731
    assert _red(before) > 200 and _red(grey) < _red(before) / 20, (_red(before), _red(grey))
    assert drawn(grey) > drawn(before) / 3  # the points are still there, in grey
    page.locator("select.colour[data-fig='0']").select_option("class")
    page.wait_for_function("typeof document.getElementById('cloud3d-0').data[0].marker.color === 'string'", timeout=5000)


def test_legend_click_hides_a_class(browser_page):
    page, _ = browser_page
    before = _gl_canvas_pixels(page)
    page.locator("#cloud3d-0 .legend .traces").first.click()  # the first class: 6 building
    page.wait_for_function("document.getElementById('cloud3d-0').data[0].visible === 'legendonly'", timeout=5000)
    page.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    after = _gl_canvas_pixels(page)
    assert _red(before) > 200 and _red(after) < _red(before) / 20, (_red(before), _red(after))


def test_map_picture_toggles(browser_page):
    page, _ = browser_page
    before = _pixels(page, "#map-0 .plot-container")
    page.locator("input.cloudpic[data-map='0']").uncheck()
    page.wait_for_function("document.getElementById('map-0').layout.images[0].visible === false", timeout=5000)
    after = _pixels(page, "#map-0 .plot-container")
    assert (np.abs(before - after).sum(axis=2) > 60).sum() > 1000
