"""The markings stage on the tile engine: a dash across a tile border is kept once, the tiled
markings match the untiled ones to a pixel (the stage's raster is not pinned to the run's grid)."""
from __future__ import annotations

import numpy as np
import pytest

import curbside
from curbside.errors import ParameterError
from curbside.pipeline.marking_stage import make_marking_stage
from curbside.pipeline.vector_run import run_vector_tiled

from ..markings.scenes import painted_cloud, rect, road

ROAD_START = np.array([100.0, 50.0])
DASHES_AT = (8.0, 20.0, 32.0)  # the nl pattern (3 m dashes every 12 m); the one at 20 m crosses the tile border


@pytest.fixture(scope="module")
def road_file(tmp_path_factory):
    xy, z, u, _ = road(length=40.0, heading=0.0)
    dashes = [rect(ROAD_START + s * u, 0.0, 3.0, 0.15) for s in DASHES_AT]
    return curbside.write(painted_cloud(xy, z, dashes), tmp_path_factory.mktemp("road") / "road.laz")


def test_a_dash_across_a_tile_border_is_kept_once_and_matches_the_untiled_run(road_file, tmp_path):
    from curbside.markings.pipeline import extract_markings

    untiled = [m for m in extract_markings(curbside.read(road_file)).markings if m.status == "accepted"]
    assert len(untiled) == 3
    stage = make_marking_stage({"max_marking_length": 4.0})
    assert stage.required_buffer() == 4.0 + 2 * 12.0 + 1.0
    report = run_vector_tiled(road_file, stage, tmp_path, "road", tile_size=20.0)
    assert report.tiles >= 2 and not report.failed and report.truncated == 0  # cores at 100, 120 (, 140) m
    assert report.found > report.objects  # the tiles' buffers both saw every dash
    import pyogrio
    import shapely

    meta, _, wkb, fields = pyogrio.raw.read(tmp_path / "road_markings.gpkg")
    status = fields[list(meta["fields"]).index("status")]
    rings = [np.array(shapely.from_wkb(g).exterior.coords)[:4, :2] for g, s in zip(wkb, status) if s == "accepted"]
    assert len(rings) == 3
    border = [r for r in rings if abs(r[:, 0].mean() - (ROAD_START[0] + 20.0)) < 0.5]
    assert len(border) == 1
    for m in untiled:  # every untiled dash has its tiled copy, corners within a pixel and a half
        match = min(rings, key=lambda r: np.hypot(*(r.mean(axis=0) - m.corners[:, :2].mean(axis=0))))
        assert np.abs(match - m.corners[:, :2]).max() < 0.03


def test_the_markings_stage_checks_its_options_and_labels_no_points():
    with pytest.raises(ParameterError, match="has no option 'resolutin'"):
        make_marking_stage({"resolutin": 0.02})
    with pytest.raises(ParameterError, match="labels no points"):
        make_marking_stage().label(None, (0.0, 0.0))
