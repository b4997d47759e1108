"""City scale: tiles with buffers, files larger than memory, local pools and Dask clusters, pipelines.

    >>> from curbside.pipeline import index_inputs, make_stage, run_tiled
    >>> stage = make_stage("ground.smrf", {"slope": 0.1})
    >>> report = run_tiled("ahn_tiles/", stage, "ground.laz", tile_size=512, workers=2)

* :mod:`.index`: the input catalogue from headers only (files, folders, globs, COPC);
* :mod:`.tiles`: the tile plan, each tile a core and a buffer;
* :mod:`.stages`: stages a tile can run, each declaring its buffer;
* :mod:`.spill`: a tile's points in bounded memory (one streamed pass per file, COPC queries);
* :mod:`.worker`: one tile's work, as a worker runs it;
* :mod:`.executor`: in-process, local process pool or Dask distributed;
* :mod:`.manifest`: resumable runs;
* :mod:`.merge`: vector products merged across tile borders without duplicates;
* :mod:`.lazmerge`: a merged LAZ made of the tiles' compressed chunks (nothing decoded again);
* :mod:`.roads_stage`: ``roads.split``, one whole street frame's road / sidewalk / curb split;
* :mod:`.spec`: pipeline files (JSON/YAML), validated before anything runs.
"""
from __future__ import annotations

from .index import Catalog, InputFile, index_inputs
from .run import RunReport, TileFailure, merge_tiles, plan_run, run_tiled
from .stages import STAGES, GroundStage, make_stage
from .tiles import Tile, TilePlan, plan_tiles

__all__ = ["Catalog", "InputFile", "index_inputs", "RunReport", "TileFailure", "merge_tiles", "plan_run", "run_tiled",
           "STAGES", "GroundStage", "make_stage", "Tile", "TilePlan", "plan_tiles"]
