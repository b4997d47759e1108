"""Voxel harmonisation of a scan against national tiles, streamed chunk by chunk.

Seed paper 002, section 3.6: both clouds are cut into one voxel grid (0.025 m); in every voxel
populated by more than one source the sources vote (:mod:`.score`), the winner keeps its points
and the others lose theirs; voxels with one source are left unchanged.

Streaming. The national points over the scan's area are few (AHN: 10-20 points/m2) and are held
in memory, as a sorted table of their voxel keys with each source's evidence per voxel. The scan
(up to hundreds of millions of points) is pushed chunk by chunk: a point whose voxel holds no
national point is final at once and goes straight out; a point in a national voxel (about 0.2 %
of a phone scan: a 2.5 cm voxel round each ALS point) is held back with its voxel until the
whole scan has been seen, because the vote needs the scan's full evidence in that voxel (its
latest time, its colour). So memory holds one chunk, the national points and the contested
points, and does not grow with the scan's length or density elsewhere.

Every output point carries its provenance: ``source_id`` (0 = the scan, 1.. = the national
tiles in the order given), ``harmonise_decision`` (0 = only its source populated the voxel, 1 =
its source won the vote) and ``source_index`` (its index in its source file).

Density matching (optional, the paper's "same spatial distribution as the national dataset"):
the scan's kept points are thinned to one per cell whose plan side is the national average
point spacing and whose height is 1 m (first point in scan order): a road gets the national
points/m2, a wall or a pole one point per cell and metre of height, so the scan adds what is new
without outweighing the national sampling.
"""
from __future__ import annotations

import logging
from collections.abc import Iterator

import numpy as np

from ..cloud import Cloud
from ..errors import DataError
from .params import HarmoniseParams  # declared in the light module; re-exported here
from .score import VoxelEvidence, Weights, vote
from .sources import Source, date_posix, posix_to_gps_standard
from .stats import DensityStats
from .voxel import KeyIndex, VoxelGrid, first_per_voxel

log = logging.getLogger(__name__)

SOURCE_ID, DECISION, SOURCE_INDEX = "source_id", "harmonise_decision", "source_index"
ONE_SOURCE, WON_VOTE = 0, 1
THIN_LAYER = 1.0  # height of the density-matching cells, m


def _take_points(cloud: Cloud, index: np.ndarray) -> Cloud:
    """``cloud.subset(index)`` for an index array, by ``take``: numpy's fancy indexing of the (n, 3)
    coordinates took its general path (97 ms for the free points of a 2 M-point phone chunk, ``take``
    12 ms; the whole chunk 156-190 ms against 99 ms), and this runs on every chunk of the scan."""
    return Cloud(cloud.xyz.take(index, axis=0), {k: v.take(index, axis=0) for k, v in cloud.columns.items()},
                 cloud.crs, cloud.meta)


class Schema:
    """The output's columns: the union of every source's, plus the provenance columns."""

    def __init__(self, templates: list[Cloud]):
        self.columns: dict[str, tuple[np.dtype, tuple]] = {}
        for cloud in templates:
            for name, values in cloud.columns.items():
                if name in (SOURCE_ID, DECISION, SOURCE_INDEX) or name.startswith("_"):
                    continue  # provenance is the harmonisation's own; "_" columns are internal
                self.columns.setdefault(name, (np.asarray(values).dtype, np.asarray(values).shape[1:]))
        if "scan_angle" in self.columns:
            self.columns.pop("scan_angle_rank", None)

    def conform(self, cloud: Cloud, source_id: int, decision: np.ndarray | int, index: np.ndarray) -> Cloud:
        """``cloud`` with exactly the schema's columns (missing ones zero) and its provenance.

        Parameters
        ----------
        cloud : Cloud
            A chunk of one source.
        source_id : int
            The source's id (0 = the scan), written to the source column.
        decision : (n,) array or int
            The vote's decision code per point (or one for all).
        index : (n,) array
            Each point's index in its source file.

        Returns
        -------
        Cloud
            The conformed chunk, same points and CRS.
        """
        n = len(cloud)
        cols = {}
        for name, (dtype, shape) in self.columns.items():
            values = cloud.get(name)
            if values is None and name == "scan_angle":
                rank = cloud.get("scan_angle_rank")
                values = None if rank is None else np.asarray(rank, np.float64)
            cols[name] = np.zeros((n, *shape), dtype) if values is None else np.asarray(values).astype(dtype, copy=False)
        cols[SOURCE_ID] = np.full(n, source_id, np.uint8)
        cols[DECISION] = np.broadcast_to(np.asarray(decision, np.uint8), (n,)).copy()
        cols[SOURCE_INDEX] = np.asarray(index, dtype=np.uint32)
        return Cloud(cloud.xyz, cols, crs=cloud.crs)

    def template(self, crs, meta: dict) -> Cloud:
        """An empty-schema one-point cloud in ``crs`` with ``meta``: the header template of the output file."""
        out = self.conform(Cloud(np.zeros((1, 3))), 0, 0, np.zeros(1))
        out.crs = crs
        out.meta = dict(meta)
        return out


class VoxelHarmoniser:
    """Push the scan's chunks (:meth:`push_scan`), then :meth:`finish`; both yield output Clouds.

    Parameters
    ----------
    scan : Source (id 0)
    nationals : list of (Source, Cloud): each national tile's points over the scan's area
    schema : output columns
    params, weights : harmonisation parameters and vote weights
    gps_to_standard : rewrite the scan's relative gps_time as adjusted standard GPS time
        (seconds since its date's midnight UTC), so one column means one thing in the output
    """

    def __init__(self, scan: Source, nationals: list[tuple[Source, Cloud]], schema: Schema, params: HarmoniseParams,
                 weights: Weights, grid: VoxelGrid, gps_to_standard: bool = False):
        self.scan, self.params, self.weights, self.schema, self.grid = scan, params, weights, schema, grid
        self.sources = [scan] + [s for s, _ in nationals]
        for _, cloud in nationals:
            if "_index" not in cloud:  # the points' index in their file (the caller may have clipped them)
                cloud["_index"] = np.arange(len(cloud), dtype=np.int64)
        self.nationals = nationals
        self.gps_to_standard = gps_to_standard
        self._build_table()
        self.stats = {s.source_id: DensityStats(params.density_cell) for s in self.sources}
        for src, cloud in nationals:
            self.stats[src.source_id].add(cloud.xyz)
        self._held: list[tuple[Cloud, np.ndarray, np.ndarray]] = []  # contested scan points, voxel ids, indices
        self._seen = 0
        self._thin_keys = np.zeros(0, np.int64)
        self._thin_grid = None
        self.counts = {s.source_id: {"points": 0, "kept": 0, "rejected": 0, "thinned": 0} for s in self.sources}
        self.voxels: dict = {}

    # -- national table -------------------------------------------------------------------
    def _build_table(self) -> None:
        keys = [self.grid.keys(c.xyz) for _, c in self.nationals]
        self.keys = np.unique(np.concatenate(keys)) if keys else np.zeros(0, np.int64)
        self._index = None  # KeyIndex of self.keys, built at the first lookup
        n_src, k = len(self.sources), len(self.keys)
        self.count = np.zeros((n_src, k), np.int64)
        self.has_rgb = np.zeros((n_src, k), bool)
        self.latest = np.full((n_src, k), -np.inf)
        self._nat_vid = []
        for (src, cloud), key in zip(self.nationals, keys):
            vid = np.searchsorted(self.keys, key)
            self._nat_vid.append(vid)
            self._add_evidence(src, cloud, vid)

    def _add_evidence(self, src: Source, cloud: Cloud, vid: np.ndarray) -> None:
        sid = src.source_id
        self.count[sid] += np.bincount(vid, minlength=len(self.keys))
        if "rgb" in cloud:
            coloured = np.any(cloud["rgb"] != 0, axis=1)
            self.has_rgb[sid] |= np.bincount(vid[coloured], minlength=len(self.keys)) > 0
        np.maximum.at(self.latest[sid], vid, src.point_times(cloud))

    def _lookup(self, keys: np.ndarray) -> np.ndarray:
        """National voxel id of each key, -1 where no national point shares the voxel."""
        if len(self.keys) == 0:
            return np.full(len(keys), -1, np.int64)
        if self._index is None:
            self._index = KeyIndex(self.keys)
        return self._index.lookup(keys)

    # -- the scan ---------------------------------------------------------------------------
    def push_scan(self, chunk: Cloud) -> Cloud:
        """Take one chunk of the scan (national coordinates); return its points that are final."""
        self.scan.observe(chunk)
        index = np.arange(self._seen, self._seen + len(chunk), dtype=np.int64)
        self._seen += len(chunk)
        self.counts[0]["points"] += len(chunk)
        self.stats[0].add(chunk.xyz)
        if self.gps_to_standard and "gps_time" in chunk:
            # a new column on a shallow copy: the caller's chunk is not touched, nothing else is copied
            cols = dict(chunk.columns)
            cols["gps_time"] = chunk["gps_time"] + posix_to_gps_standard(date_posix(self.scan.date))
            chunk = Cloud(chunk.xyz, cols, crs=chunk.crs, meta=chunk.meta)
        vid = self._lookup(self.grid.keys(chunk.xyz))
        held = vid >= 0
        if not held.any():
            return self._emit_scan(chunk, index, ONE_SOURCE)
        # index arrays, not the masks: Cloud.subset's boolean indexing of the (n, 3) columns was twice
        # as slow (every chunk of the scan passes here)
        held, free = np.flatnonzero(held), np.flatnonzero(~held)
        part = _take_points(chunk, held)
        self._add_evidence(self.scan, part, vid[held])
        self._held.append((part, vid[held], index[held]))
        return self._emit_scan(_take_points(chunk, free), index[free], ONE_SOURCE)

    def _emit_scan(self, cloud: Cloud, index: np.ndarray, decision: int) -> Cloud:
        if self.params.match_density and len(cloud):
            keep = self._thin(cloud.xyz)
            self.counts[0]["thinned"] += int((~keep).sum())
            cloud, index = cloud.subset(keep), index[keep]
        self.counts[0]["kept"] += len(cloud)
        return self.schema.conform(cloud, 0, decision, index)

    def _thin(self, xyz: np.ndarray) -> np.ndarray:
        # cells of the national spacing in plan and THIN_LAYER metres high (2.5-D): a road keeps the
        # national points/m2 even where it crosses a cell's top, a wall or a pole one point per layer
        if self._thin_grid is None:
            spacing = self.national_spacing()
            self._thin_scale = spacing / max(THIN_LAYER, spacing)
            self._thin_grid = VoxelGrid(spacing, (self.grid.anchor[0], self.grid.anchor[1], 0.0))
        scaled = np.column_stack([xyz[:, 0], xyz[:, 1], xyz[:, 2] * self._thin_scale])
        keys = self._thin_grid.keys(scaled)
        first = first_per_voxel(keys)
        first &= ~np.isin(keys, self._thin_keys, assume_unique=False)
        self._thin_keys = np.union1d(self._thin_keys, keys[first])
        return first

    def national_spacing(self) -> float:
        """Average point spacing of the national points over the scan's area (all tiles together)."""
        merged = DensityStats(self.params.density_cell)
        for _, cloud in self.nationals:
            merged.add(cloud.xyz)
        if merged.points == 0:
            raise DataError("density matching needs national points over the scan's area; there are none")
        return merged.spacing

    def pass_through(self, cloud: Cloud, source_id: int) -> Cloud:
        """Count national points beyond the scan's area, emitted untouched (they meet no scan point)."""
        c = self.counts[source_id]
        c["points"] += len(cloud)
        c["kept"] += len(cloud)
        return cloud

    # -- the vote ---------------------------------------------------------------------------
    def finish(self) -> Iterator[Cloud]:
        """Vote in every contested voxel; yield the held scan points and the national points that stay."""
        winner = self._vote()
        for part, vid, index in self._held:
            won = winner[vid] == 0
            self.counts[0]["rejected"] += int((~won).sum())
            out = self._emit_scan(part.subset(won), index[won], WON_VOTE)
            if len(out):
                yield out
        self._held = []
        for (src, cloud), vid in zip(self.nationals, self._nat_vid):
            sid = src.source_id
            contested = (self.count > 0).sum(axis=0)[vid] > 1
            keep = ~contested | (winner[vid] == sid)
            c = self.counts[sid]
            c["points"] += len(cloud)
            c["kept"] += int(keep.sum())
            c["rejected"] += int((~keep).sum())
            decision = np.where(contested, WON_VOTE, ONE_SOURCE)[keep]
            yield self.schema.conform(cloud.subset(keep), sid, decision, cloud["_index"][keep])

    def _vote(self) -> np.ndarray:
        present = self.count > 0
        contested = present.sum(axis=0) > 1
        ev = VoxelEvidence(self.count, self.has_rgb, self.latest,
                           np.array([self.stats[s.source_id].spacing for s in self.sources]),
                           np.array([s.metadata_count for s in self.sources]))
        winner, total = vote(ev, self.weights)
        winner = np.where(contested, winner, np.argmax(present, axis=0))
        self.voxels = {
            "national_voxels": int(len(self.keys)), "contested": int(contested.sum()),
            "won": {s.source_id: int(((winner == s.source_id) & contested).sum()) for s in self.sources},
            "mean_score": {s.source_id: (float(np.nanmean(total[s.source_id][contested]))
                                         if contested.any() and present[s.source_id][contested].any() else None)
                           for s in self.sources},
        }
        return winner
