"""build_report: what the page holds, that it needs no network, and what it refuses."""
from __future__ import annotations

import json
import re

import pytest

from curbside.errors import CurbsideError
from curbside.report import ReportLimits, build_report
from curbside.report.page import PLOTLY_ASSET


def _spec(page_text: str) -> dict:
    m = re.search(r'<script type="application/json" id="report-spec">(.*?)</script>', page_text, re.S)
    return json.loads(m.group(1).replace("<\\/", "</"))


@pytest.fixture(scope="module")
def page(run_folder):
    path = build_report(run_folder, limits=ReportLimits(points_3d=2000))
    return path, path.read_text(encoding="utf-8")


def test_report_is_written_beside_the_products(page, run_folder):
    path, _text = page
    assert path == run_folder / "report.html"


def test_page_needs_no_network(page):
    _path, text = page
    assert "plotly.js (gl3d - minified) v4.1.1" in text  # the bundled library, inlined
    # outside the library (whose modebar links to plotly.com), nothing is fetched: links are relative
    head, rest = text.split("<script>", 1)
    ours = head + rest.split("</script>", 1)[1]
    assert not re.search(r"""(src|href)\s*=\s*['"](https?:)?//""", ours)


def test_3d_view_has_one_toggleable_trace_per_class(page):
    spec = _spec(page[1])
    (fig,) = spec["clouds3d"]
    names = [t["name"] for t in fig["data"]]
    assert len(names) == 2 and names[0].startswith("6 building") and names[1].startswith("11 road surface")
    assert set(fig["colours"]) == {"class", "intensity"}  # no RGB in the scan: no RGB mode offered
    assert "2,000 of 6,000 points" in fig["layout"]["title"]["text"]


def test_layers_in_different_frames_get_different_maps(page):
    spec = _spec(page[1])
    frames = [m["frame"] for m in spec["maps"]]
    assert frames == ["Amersfoort / RD New (EPSG:28992)", "sensor frame, no CRS",
                      "no CRS stated (coordinates as written in the file)"]
    world, sensor, bare = spec["maps"]
    assert [t["name"] for t in bare["data"]] == ["tracks.csv (1)", "tracks.csv: labels"]
    names = " ".join(t["name"] for t in world["data"])
    assert "curbs.geojson (1)" in names and "objects.geojson" not in names
    assert any("objects.geojson" in t["name"] for t in sensor["data"])
    assert world["layout"]["images"], "the cloud is drawn under the vectors"
    # the curb runs along y = 8 m from the map's round origin, on top of the road's edge
    curb = next(t for t in world["data"] if t["name"].startswith("curbs.geojson"))
    assert curb["y"][:3] == [8.0, 8.0, 8.0] and curb["x"][:3] == [0.0, 20.0, 40.0]


def test_metrics_tables_pictures_and_products(page):
    _path, text = page
    assert "road.precision" in text and "0.968" in text
    assert "<th>track_id</th>" in text
    assert "data:image/png;base64," in text
    for name in ("scan.laz", "curbs.geojson", "objects.geojson", "metrics.json", "tracks.csv", "plot.png"):
        assert f"href='{name}'" in text
    assert "frames_out" in text and "5 frame clouds" in text
    assert "000000.laz" not in _spec(text)["clouds3d"][0].get("file", "")


def test_a_file_gets_its_own_page_of_it_and_its_sidecars(run_folder):
    page = build_report(run_folder / "scan.laz", limits=ReportLimits(points_3d=500))
    assert page == run_folder / "scan.report.html"
    text = page.read_text(encoding="utf-8")
    assert "href='scan.laz'" in text and "curbs.geojson" not in text and "metrics.json" not in text
    page.unlink()


def test_output_elsewhere_links_back(run_folder, tmp_path):
    path = build_report(run_folder / "scan.laz", "my run", ReportLimits(points_3d=500), output=tmp_path / "r.html")
    text = path.read_text(encoding="utf-8")
    assert "<title>my run</title>" in text
    assert re.search(r"href='\.\./[^']*/scan\.laz'", text)


def test_missing_folder_is_a_clear_error(tmp_path):
    with pytest.raises(CurbsideError, match="no such file or folder"):
        build_report(tmp_path / "nope")


def test_bundled_library_ships_with_its_licence():
    from importlib import resources

    assets = resources.files("curbside.report").joinpath("assets")
    assert assets.joinpath(PLOTLY_ASSET).is_file()
    assert "MIT License" in assets.joinpath("LICENSE-plotly.js.txt").read_text(encoding="utf-8")


def test_limits_are_validated():
    with pytest.raises(CurbsideError, match="points_3d"):
        ReportLimits(points_3d=0)


def test_an_unreadable_product_is_named_on_the_page_not_fatal(tmp_path):
    (tmp_path / "broken.laz").write_bytes(b"LASF" + b"\0" * 50)
    (tmp_path / "broken.geojson").write_text("{not json", encoding="utf-8")
    text = build_report(tmp_path).read_text(encoding="utf-8")
    assert "broken.laz: not drawn" in text and "broken.geojson: not drawn" in text
    assert "No point cloud" in text
