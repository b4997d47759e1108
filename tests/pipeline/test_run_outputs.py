"""A tiled run's products are all-or-nothing: their paths are checked before the work, and the merged
file and its provenance sidecar are published together."""
from __future__ import annotations

import pytest

from curbside.errors import CurbsideError, OutputError
from curbside.pipeline import make_stage, run_tiled

SMRF = {"cell": 0.5, "window": 3.0, "slope": 0.15, "max_hole": 0.0}  # a 32 m buffer: small tiles


def test_a_sidecar_path_that_is_a_folder_is_refused_before_any_tile_runs(sheets, tmp_path):
    folder, _ = sheets
    (tmp_path / "m.laz.provenance.json").mkdir()
    with pytest.raises(CurbsideError, match="m.laz.provenance.json: is a folder"):
        run_tiled(folder, make_stage("ground.smrf", SMRF), tmp_path / "m.laz", tile_size=64.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.laz.provenance.json"]  # no m.laz, no m.laz.tiles


def test_a_sidecar_that_cannot_be_written_takes_the_merged_file_with_it(sheets, tmp_path, monkeypatch):
    from curbside import provenance

    def full_disk(doc, path):
        raise OutputError(f"{path}: no space left on the device")

    monkeypatch.setattr(provenance, "write_sidecar", full_disk)
    folder, _ = sheets
    with pytest.raises(OutputError, match="no space left"):
        run_tiled(folder, make_stage("ground.smrf", SMRF), tmp_path / "m.laz", tile_size=64.0)
    assert not (tmp_path / "m.laz").exists()
    assert sorted(p.name for p in (tmp_path / "m.laz.tiles").glob("tile_*.laz"))  # the tiles stay for a re-run


def test_a_buffer_too_large_for_any_tile_names_the_buffer_not_the_tile_size(sheets, tmp_path):
    from curbside import params
    from curbside.errors import RunBudgetError

    params.set_memory_limit("10M")  # below the whole mosaic's 12.3 MB (49,152 points x 250 B), which a 1e5 m buffer holds
    try:
        with pytest.raises(RunBudgetError, match=r"a smaller tile cannot help: lower --buffer") as err:
            run_tiled(sheets[0], make_stage("ground.smrf", {"slope": 0.1}), tmp_path / "o", tile_size=64.0, buffer=1e5)
    finally:
        params.set_memory_limit(None)
    assert "smaller --tile-size" not in str(err.value)
    assert not (tmp_path / "o").exists()
