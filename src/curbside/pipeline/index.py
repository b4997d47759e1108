"""The input catalogue of a tiled run: which files, where they lie, how many points, in which CRS.

Indexing reads LAS/LAZ headers only (laspy's ``open`` reads the header, not the points) and, for a
COPC file, its hierarchy: the root page and every child page (:class:`CopcHierarchy`), so the
catalogue knows which octree nodes hold how many points and what a tile's bounds query will
decompress (:meth:`CopcHierarchy.points_read`); a hierarchy that does not add up to the header's
count is refused here, naming the file.  Nothing here decompresses a point.  A tile then reads a
COPC by a bounds query (laspy's ``CopcReader.query``), which loads only the pages and nodes that
meet the tile and its buffer.  Like lidR's ``LAScatalog``, the catalogue is what the tile plan is
laid over.

    >>> catalog = index_inputs(["tiles/*.laz"])
    >>> catalog.bounds, catalog.point_count, catalog.crs
"""
from __future__ import annotations

from collections import deque

import glob
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import CRSError, InputFileError
from ..io.registry import detect_format, visible_files

log = logging.getLogger(__name__)

POINT_SUFFIXES = (".las", ".laz")
# Suffixes the registry reads as points that a folder also holds for other reasons (a README.txt, a
# CSV table): a folder with them is not refused, the files are only named in the log.
AMBIGUOUS_SUFFIXES = (".txt", ".csv")
# Two inputs whose footprints share more than this area (m2) overlap: a tile would see their
# common points twice.  AHN sheets touch along an edge (zero area) and pass.
OVERLAP_TOLERANCE_M2 = 1.0


@dataclass(frozen=True)
class InputFile:
    """One input file as its header describes it (no point read)."""

    path: str
    bounds: tuple[float, float, float, float, float, float]  # xmin, ymin, zmin, xmax, ymax, zmax
    point_count: int
    crs_wkt: str | None
    point_format: int
    is_copc: bool
    size: int
    mtime_ns: int
    # the point records' layout (numpy dtype), scales and offsets: what a tile needs to read this
    # file's spilled records without opening its header again
    record_dtype: object = None
    scales: tuple = ()
    offsets: tuple = ()
    # a COPC file's octree as its hierarchy pages state it (None for LAS/LAZ)
    copc: "CopcHierarchy | None" = field(default=None, compare=False, repr=False)

    @property
    def footprint(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax)."""
        b = self.bounds
        return (b[0], b[1], b[3], b[4])


@dataclass(frozen=True)
class Catalog:
    """Indexed inputs of a run, sorted by path (the order every tile reads them in)."""

    files: tuple[InputFile, ...]
    crs_wkt: str | None

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) over every file."""
        fps = [f.footprint for f in self.files]
        return (min(b[0] for b in fps), min(b[1] for b in fps), max(b[2] for b in fps), max(b[3] for b in fps))

    @property
    def point_count(self) -> int:
        """Points in all the inputs together, as their headers state."""
        return sum(f.point_count for f in self.files)

    @property
    def crs(self):
        """The inputs' common CRS as a ``pyproj.CRS``, or None when they carry none."""
        if self.crs_wkt is None:
            return None
        from pyproj import CRS

        return CRS.from_wkt(self.crs_wkt)

    def files_in(self, box) -> list[int]:
        """Indices of the files whose footprint meets ``box`` = (xmin, ymin, xmax, ymax), closed."""
        return [k for k, f in enumerate(self.files)
                if f.footprint[0] <= box[2] and f.footprint[2] >= box[0] and f.footprint[1] <= box[3] and f.footprint[3] >= box[1]]


def expand_inputs(inputs) -> list[Path]:
    """The point files named by ``inputs``: paths, folders (their .las/.laz files) or glob patterns."""
    if isinstance(inputs, (str, Path)):
        inputs = [inputs]
    found: list[Path] = []
    for item in inputs:
        text = str(item)
        path = Path(text)
        if any(ch in text for ch in "*?["):
            matches = sorted(Path(p) for p in glob.glob(text, recursive=True))
            _refuse_other_formats([p for p in matches if p.is_file()], text, "matches")
            matches = [p for p in matches if p.suffix.lower() in POINT_SUFFIXES]
            if not matches:
                raise InputFileError(f"{text}: the pattern matches no .las/.laz file")
            found += matches
        elif path.is_dir():
            _refuse_other_formats([p for p in path.iterdir() if p.is_file() and not p.name.startswith(".")], str(path))
            matches = visible_files(path, POINT_SUFFIXES)
            if not matches:
                raise InputFileError(f"{path}: the folder holds no .las/.laz file")
            found += matches
        elif path.is_file():
            found.append(path)
        else:
            raise InputFileError(f"{path}: no such file, folder or pattern")
    unique = sorted({p.resolve(): p for p in found}.items())
    return [p for _, p in unique]


def _refuse_other_formats(paths, where: str, verb: str = "holds") -> None:
    """InputFileError naming the point files of other formats than LAS/LAZ/COPC among ``paths`` (what a
    folder or pattern ``where`` holds): left out, their points would be silently missing from the output."""
    other = []
    for p in paths:
        if p.suffix.lower() in POINT_SUFFIXES:
            continue
        try:
            fmt = detect_format(p)
        except InputFileError:  # not a point format curbside knows: not a point file
            continue
        if fmt not in ("las", "copc"):
            other.append(p)
    ambiguous = [p for p in other if p.suffix.lower() in AMBIGUOUS_SUFFIXES]
    if ambiguous:
        log.info("%s: %s left out (tiled runs read LAS/LAZ/COPC; convert a point file first: curbside convert)",
                 where, ", ".join(p.name for p in ambiguous))
    other = [p for p in other if p not in ambiguous]
    if other:
        names = ", ".join(str(p) for p in other[:3]) + (f" and {len(other) - 3} more" if len(other) > 3 else "")
        first = other[0]
        raise InputFileError(f"{where}: {verb} point files tiled runs do not read ({names}); their points would be "
                             f"missing: convert them to LAZ first (curbside convert {first} {first.with_suffix('.laz')}) "
                             "or move them out")


def _is_copc(header) -> bool:
    return any(getattr(v, "user_id", "") == "copc" for v in header.vlrs)


# COPC 1.0 hierarchy entry: VoxelKey (level, x, y, z), offset, byte size, point count (-1: a child page)
_COPC_ENTRY = np.dtype([("level", "<i4"), ("x", "<i4"), ("y", "<i4"), ("z", "<i4"), ("offset", "<u8"),
                        ("byte_size", "<i4"), ("point_count", "<i4")])
_MAX_COPC_PAGES = 1_000_000  # a loop of child pages in a corrupt file must end


@dataclass(frozen=True, eq=False)
class CopcHierarchy:
    """A COPC file's octree from its hierarchy pages: every node that holds points, and its count."""

    mins: tuple              # the root cube's low corner (center - halfsize), as laspy computes it
    side: float              # the root cube's side
    keys: np.ndarray         # (K, 4) int64: level, x, y, z
    counts: np.ndarray       # (K,) int64: points in the node
    pages: int               # hierarchy pages read (the root one included)

    def node_boxes(self) -> np.ndarray:
        """(K, 4) xmin, ymin, xmax, ymax of every node, with laspy's ``VoxelKey.bounds`` arithmetic."""
        side = self.side / np.exp2(self.keys[:, 0].astype(np.float64))
        lo = np.asarray(self.mins[:2])[None, :] + self.keys[:, 1:3] * side[:, None]
        hi = np.asarray(self.mins[:2])[None, :] + (self.keys[:, 1:3] + 1) * side[:, None]
        return np.column_stack([lo, hi])

    def points_read(self, box) -> int:
        """Points a bounds query for ``box`` = (xmin, ymin, xmax, ymax) decompresses: those of the nodes
        whose cube meets the box (closed, all heights), as laspy's ``CopcReader.query`` selects them."""
        b = self.node_boxes()
        meets = (b[:, 0] <= box[2]) & (b[:, 2] >= box[0]) & (b[:, 1] <= box[3]) & (b[:, 3] >= box[1])
        return int(self.counts[meets].sum())


def read_copc_hierarchy(path: Path, info, point_count: int) -> CopcHierarchy:
    """Every hierarchy page of a COPC file (root, then child pages breadth first); InputFileError naming
    the file when a page lies outside it or the nodes' points do not add up to ``point_count``.

    ``info``: the file's ``copc`` info VLR as laspy parses it (``center``, ``halfsize``,
    ``hierarchy_root_offset``, ``hierarchy_root_size``).
    """
    size = Path(path).stat().st_size
    pending = deque([(int(info.hierarchy_root_offset), int(info.hierarchy_root_size))])
    nodes, pages, seen = [], 0, set()
    with open(path, "rb") as fh:
        while pending:
            offset, nbytes = pending.popleft()
            if offset in seen:  # a page linked twice (to itself, or a loop) would be walked for ever
                raise InputFileError(f"{path}: its COPC hierarchy links the page at byte {offset} twice; the file "
                                     "is damaged (rewrite it: curbside convert IN OUT.copc.laz)")
            seen.add(offset)
            pages += 1
            if nbytes < 0 or nbytes % _COPC_ENTRY.itemsize or offset + nbytes > size or pages > _MAX_COPC_PAGES:
                raise InputFileError(f"{path}: a COPC hierarchy page ({nbytes} bytes at {offset}) lies outside the "
                                     f"file ({size} bytes) or is cut; the file is truncated or damaged")
            fh.seek(offset)
            page = np.frombuffer(fh.read(nbytes), dtype=_COPC_ENTRY)
            child = page["point_count"] == -1
            pending += [(int(e["offset"]), int(e["byte_size"])) for e in page[child]]
            nodes.append(page[~child & (page["point_count"] > 0)])
    found = np.concatenate(nodes) if nodes else np.zeros(0, _COPC_ENTRY)
    total = int(found["point_count"].astype(np.int64).sum())
    if total != point_count:
        raise InputFileError(f"{path}: its COPC hierarchy holds {total} points but the header says {point_count}; "
                             "the file is damaged (rewrite it: curbside convert IN OUT.copc.laz)")
    mins = np.asarray(info.center, np.float64) - float(info.halfsize)
    maxs = np.asarray(info.center, np.float64) + float(info.halfsize)
    keys = np.column_stack([found[k].astype(np.int64) for k in ("level", "x", "y", "z")]).reshape(-1, 4)
    return CopcHierarchy(tuple(float(v) for v in mins), float(maxs[0] - mins[0]), keys,
                         found["point_count"].astype(np.int64), pages)


def _copc_info(header):
    return next(v for v in header.vlrs if getattr(v, "user_id", "") == "copc" and getattr(v, "record_id", 0) == 1)


def index_file(path: Path) -> InputFile:
    """Header facts of one LAS/LAZ/COPC file; InputFileError naming the file when it is unreadable."""
    import laspy

    from ..io.las import check_header

    path = Path(path)
    if path.suffix.lower() not in POINT_SUFFIXES:
        raise InputFileError(f"{path}: tiled runs read LAS/LAZ/COPC files; convert it first (curbside convert)")
    check_header(path, whole=False)
    try:
        with laspy.open(path) as reader:
            header = reader.header
            try:
                crs = header.parse_crs()
            except Exception:  # a broken CRS record must not hide the file; it is compared as 'none'
                crs = None
            mins, maxs = header.mins, header.maxs
            copc = _is_copc(header)
            count, pf = int(header.point_count), int(header.point_format.id)
            hierarchy = read_copc_hierarchy(path, _copc_info(header), count) if copc else None
            layout = (header.point_format.dtype(), tuple(float(v) for v in header.scales),
                      tuple(float(v) for v in header.offsets))
    except (laspy.errors.LaspyException, ValueError, OSError, StopIteration) as exc:
        raise InputFileError(f"{path}: not a readable LAS/LAZ header ({exc})") from None
    stat = path.stat()
    bounds = tuple(float(v) for v in (*mins, *maxs))
    return InputFile(str(path), bounds, count, None if crs is None else crs.to_wkt(), pf, copc, stat.st_size, stat.st_mtime_ns,
                     *layout, copc=hierarchy)


def _check_crs(files: list[InputFile]) -> str | None:
    """The common CRS of all files; CRSError naming the first file that differs."""
    from pyproj import CRS

    first = files[0]
    ref = None if first.crs_wkt is None else CRS.from_wkt(first.crs_wkt)
    for f in files[1:]:
        other = None if f.crs_wkt is None else CRS.from_wkt(f.crs_wkt)
        same = (ref is None and other is None) or (ref is not None and other is not None and ref.equals(other))
        if not same:
            def name(c):
                return "no CRS" if c is None else (c.name or "an unnamed CRS")
            raise CRSError(f"{f.path}: its CRS ({name(other)}) differs from {first.path}'s ({name(ref)}); "
                           "tiles of one run must share a CRS: reproject it first (curbside convert --crs)")
    return first.crs_wkt


def _check_overlaps(files: list[InputFile]) -> None:
    """InputFileError naming two inputs whose footprints overlap (sweep over x, so O(n log n) for sheets)."""
    order = sorted(range(len(files)), key=lambda k: files[k].footprint[0])
    active: list[int] = []
    for k in order:
        a = files[k].footprint
        active = [j for j in active if files[j].footprint[2] > a[0]]
        for j in active:
            b = files[j].footprint
            w = min(a[2], b[2]) - max(a[0], b[0])
            h = min(a[3], b[3]) - max(a[1], b[1])
            if w > 0 and h > 0 and w * h > OVERLAP_TOLERANCE_M2:
                first, second = sorted((files[j].path, files[k].path))
                raise InputFileError(f"{second}: overlaps {first} by {w:.1f} x {h:.1f} m; a tiled run needs inputs that "
                                     "do not overlap (the common points would be counted twice): merge or crop them first")
        active.append(k)


def index_inputs(inputs, allow_overlap: bool = False) -> Catalog:
    """Index ``inputs`` (files, folders, globs) from their headers; check one CRS and no overlaps.

    Parameters
    ----------
    inputs : str, Path or list of them
        Files, folders (their .las/.laz files) or glob patterns.
    allow_overlap : bool
        Accept inputs whose footprints overlap (flight strips of one block); every point is then
        still read once per tile it lies in, and duplicates stay duplicates.

    Returns
    -------
    Catalog
    """
    paths = expand_inputs(inputs)
    files = [index_file(p) for p in paths]
    files = [f for f in files if f.point_count > 0] or files
    crs = _check_crs(files)
    if not allow_overlap and len(files) > 1:
        _check_overlaps(files)
    log.info("indexed %d files, %d points", len(files), sum(f.point_count for f in files))
    return Catalog(tuple(files), crs)
