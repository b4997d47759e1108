"""Find a run's products in a folder: clouds, vectors, tables, metrics, pictures.

A report is built from what a command wrote, so it finds products by their file names and
contents, not by which command made them.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

CLOUD_SUFFIXES = (".las", ".laz")
VECTOR_SUFFIXES = (".gpkg", ".geojson")
TABLE_SUFFIXES = (".csv",)
IMAGE_SUFFIXES = (".png",)
# Folders of raw frames (a ride's velodyne/*.bin, labels/*.label): inputs, not products; listed
# as one line each instead of thousands.
_FRAME_FOLDERS = {"velodyne", "labels", "image_2", "calib", "label_2", "frames", "boxes"}
# What a report itself writes: never a product of the run.
_OWN_NAMES = {"report.html", "index.html"}


@dataclass
class Products:
    """The products found under ``root``, each list sorted by path."""

    root: Path
    clouds: list[Path] = field(default_factory=list)
    vectors: list[Path] = field(default_factory=list)
    tables: list[Path] = field(default_factory=list)
    metrics: list[Path] = field(default_factory=list)
    images: list[Path] = field(default_factory=list)
    rasters: list[Path] = field(default_factory=list)
    poses: list[Path] = field(default_factory=list)
    others: list[Path] = field(default_factory=list)
    frame_folders: dict[Path, int] = field(default_factory=dict)

    def exclude(self, path) -> None:
        """Drop ``path`` (the page being written) from every list."""
        target = Path(path).resolve()
        for name in ("clouds", "vectors", "tables", "metrics", "images", "rasters", "poses", "others"):
            setattr(self, name, [p for p in getattr(self, name) if p.resolve() != target])

    def all_files(self) -> list[Path]:
        """Every product found, of any kind, sorted by path."""
        groups = (self.clouds, self.vectors, self.tables, self.metrics, self.images, self.rasters,
                  self.poses, self.others)
        return sorted({p for g in groups for p in g})


def _is_temporary(path: Path) -> bool:
    # atomic_output's temporaries (".name.x1y2.tmp.laz") and other hidden files
    return path.name.startswith(".") or ".tmp." in path.name


def _is_geojson(path: Path) -> bool:
    """A ``.json`` file that is GeoJSON (read only its head: metrics files can be large)."""
    try:
        with open(path, encoding="utf-8") as fh:
            head = fh.read(4096)
    except (OSError, UnicodeDecodeError):
        return False
    return '"FeatureCollection"' in head or '"Feature"' in head.split('"features"')[0][:200]


def _kind(path: Path) -> str:
    name = path.name.lower()
    if name.endswith(CLOUD_SUFFIXES):
        return "cloud"
    if name.endswith(VECTOR_SUFFIXES):
        return "vector"
    if name.endswith(".json"):
        return "vector" if _is_geojson(path) else "metrics"
    if name.endswith(TABLE_SUFFIXES):
        return "poses" if name in ("poses.csv", "trajectory.csv") else "table"
    if name.endswith(IMAGE_SUFFIXES):
        return "image"
    if name.endswith((".tif", ".tiff", ".asc")):
        return "raster"
    return "other"


def find_products(path, max_depth: int = 4) -> Products:
    """The products in folder ``path`` (and its subfolders), or of output file ``path``: that file and
    its sidecars, the files beside it whose names start with its stem (``out.laz``, ``out.json``,
    ``out_dtm.tif``), not the rest of a folder that may hold a whole survey.

    Parameters
    ----------
    path : str or Path
        A folder a command wrote, or one of its output files.
    max_depth : int
        How many folder levels below the root are searched.

    Returns
    -------
    Products
    """
    from ..errors import InputFileError

    path = Path(path)
    if not path.exists():
        raise InputFileError(f"{path}: no such file or folder; name a folder a curbside command wrote, or one of its outputs")
    root = path if path.is_dir() else path.parent
    found = Products(root=root)
    buckets = {"cloud": found.clouds, "vector": found.vectors, "table": found.tables, "metrics": found.metrics,
               "image": found.images, "raster": found.rasters, "poses": found.poses, "other": found.others}
    if path.is_dir():
        _walk(root, root, max_depth, found, buckets)
    else:
        stem = path.name.split(".")[0]
        for entry in sorted(root.iterdir()):
            if entry.is_file() and entry.name.startswith(stem) and not _is_temporary(entry) \
                    and not entry.name.endswith(".report.html"):
                buckets[_kind(entry)].append(entry)
    _fold_frame_clouds(found)
    for bucket in buckets.values():
        bucket.sort()
    return found


def _fold_frame_clouds(found: Products, least: int = 4) -> None:
    """Per-frame clouds (``000000.laz`` ... of a ride, in each frame's sensor frame) are summarised as
    one line: thousands of scans are no map, and each lies in its own sensor frame."""
    by_folder: dict[Path, list[Path]] = {}
    for p in found.clouds:
        stem = p.name.split(".")[0]
        if stem.isdigit():
            by_folder.setdefault(p.parent, []).append(p)
    for folder, frames in by_folder.items():
        if len(frames) >= least:
            found.frame_folders[folder] = len(frames)
            found.clouds = [p for p in found.clouds if p not in set(frames)]


def _walk(folder: Path, root: Path, depth: int, found: Products, buckets: dict) -> None:
    try:
        entries = sorted(folder.iterdir())
    except OSError:
        return
    for entry in entries:
        if _is_temporary(entry):
            continue
        if entry.is_dir():
            if entry.name in _FRAME_FOLDERS:
                found.frame_folders[entry] = sum(1 for _ in entry.iterdir())
            elif depth > 0:
                _walk(entry, root, depth - 1, found, buckets)
            continue
        if (folder == root and entry.name in _OWN_NAMES) or entry.name.endswith(".report.html"):
            continue
        buckets[_kind(entry)].append(entry)


def read_json(path: Path):
    """A JSON file's content, or None when it is not valid JSON."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
