"""Tiles run in waves of whole rows: the spill on disk holds a few rows' records, never the whole
run's, and the labels are those of a run that bucketed every file first."""
from __future__ import annotations

import errno
from pathlib import Path

import numpy as np
import pytest

import curbside
from curbside.errors import CurbsideError
from curbside.pipeline import make_stage, run_tiled
from curbside.pipeline import run as run_module
from curbside.pipeline.tiles import Tile

from .conftest import by_key

SMRF = {"cell": 0.5, "window": 3.0, "slope": 0.15, "max_hole": 0.0}


def _tile(col, row):
    return Tile(col, row, (0, 0, 1, 1), (0, 0, 1, 1), ())


def test_waves_are_whole_rows_of_at_least_the_slots_share(monkeypatch):
    monkeypatch.setattr(run_module, "WAVE_TILES_PER_SLOT", 4)
    pending = [_tile(c, r) for r in range(5) for c in range(3)]
    waves = run_module.tile_waves(pending, slots=1)  # 4 tiles a wave at least: rows of 3 pair up
    assert [[(t.col, t.row) for t in w] for w in waves][0] == [(c, r) for r in (0, 1) for c in range(3)]
    assert [len(w) for w in waves] == [6, 9]  # the short last row joins the wave before it
    assert [t for w in waves for t in w] == pending
    assert run_module.tile_waves(pending, slots=8) == [pending]
    assert run_module.tile_waves([], slots=2) == []


def test_the_spill_holds_only_the_tiles_still_to_run(sheets, tmp_path, monkeypatch):
    folder, whole = sheets
    seen = []
    inner = run_module._run_tiles

    def spy(catalog, plan, wave, work, spill_dir, *rest):
        on_disk = {p.name for p in spill_dir.iterdir()} if spill_dir.exists() else set()
        seen.append(({t.name for t in wave}, on_disk))
        return inner(catalog, plan, wave, work, spill_dir, *rest)

    started = []
    tile_inner = run_module.process_tile

    def tile_spy(job):
        spill_dir = Path(job.sources[0][2]).parents[1]
        started.append((job.tile.name, {p.name for p in spill_dir.iterdir()}))
        return tile_inner(job)

    monkeypatch.setattr(run_module, "WAVE_TILES_PER_SLOT", 1)
    monkeypatch.setattr(run_module, "_run_tiles", spy)
    monkeypatch.setattr(run_module, "process_tile", tile_spy)
    stage = make_stage("ground.smrf", SMRF)
    report = run_tiled(folder, stage, tmp_path / "o.laz", tile_size=32.0)
    assert not report.failed and len(seen) > 2  # 192 x 128 m in 32 m tiles: one wave per row of 6
    done: set = set()
    for wave, on_disk in seen:
        assert wave <= on_disk  # every tile of the wave has its points spilled
        assert not (on_disk & done)  # finished tiles' spill is gone
        done |= wave
    assert not (tmp_path / "o.laz.tiles" / ".spill").exists()
    assert len(started) == report.done
    for k, (name, on_disk) in enumerate(started):  # a tile's spill goes as soon as it is done, not with its wave
        assert name in on_disk and not on_disk & {earlier for earlier, _ in started[:k]}
    waved = curbside.read(tmp_path / "o.laz")
    monkeypatch.setattr(run_module, "WAVE_TILES_PER_SLOT", 10 ** 6)  # one wave: every file bucketed first
    run_tiled(folder, stage, tmp_path / "one.laz", tile_size=32.0)
    assert np.array_equal(by_key(waved), by_key(curbside.read(tmp_path / "one.laz")))


def test_a_full_disk_while_spilling_names_the_spill_folder_not_the_input(sheets, tmp_path, monkeypatch):
    def full(jobs):
        return [(None, OSError(errno.ENOSPC, "No space left on device")) for _ in jobs]

    monkeypatch.setattr(run_module, "bucket_files", full)
    folder, _ = sheets
    with pytest.raises(CurbsideError, match=r"\.spill: no space left on its disk while .*sheet_.* was spilled"):
        run_tiled(folder, make_stage("ground.smrf", SMRF), tmp_path / "o.laz", tile_size=32.0)
