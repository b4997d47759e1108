"""GNSS control points: a CSV with a header ``id,x,y,z`` in a declared national CRS.

Only ``id, x, y, z`` are read; any other column is ignored (the simulator's control_points.csv
carries truth columns for evaluation, and registration must not see them).
"""
from __future__ import annotations

import csv
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..crs import parse_crs
from ..errors import DataError, FormatError, InputFileError

REQUIRED = ("id", "x", "y", "z")

logger = logging.getLogger(__name__)


@dataclass
class ControlPoints:
    """GNSS control points: ``ids`` (str), ``xyz`` (N,3) float64 national coordinates, ``crs``."""

    ids: list
    xyz: np.ndarray
    crs: object

    def __post_init__(self):
        self.xyz = np.asarray(self.xyz, dtype=np.float64).reshape(-1, 3)
        self.ids = [str(i) for i in self.ids]
        if len(self.ids) != len(self.xyz):
            raise DataError(f"{len(self.ids)} control point ids for {len(self.xyz)} coordinates")
        if not np.isfinite(self.xyz).all():
            raise DataError("control points hold NaN or infinite coordinates; remove or fix those rows")
        if len(set(self.ids)) != len(self.ids):
            raise DataError("control point ids are not unique; give each point its own id")
        self.crs = parse_crs(self.crs)

    def __len__(self) -> int:
        return len(self.ids)

    def subset(self, index) -> "ControlPoints":
        """The control points at ``index`` (integer indices or a boolean mask), same CRS."""
        index = np.asarray(index)
        if index.dtype == bool:
            index = np.flatnonzero(index)
        return ControlPoints([self.ids[i] for i in index], self.xyz[index], self.crs)


def read_control_points(path, crs="EPSG:7415", columns=("x", "y", "z")) -> ControlPoints:
    """Read GNSS control points from a CSV with a header naming ``id,x,y,z`` (extra columns ignored).

    Parameters
    ----------
    path : str or Path
        CSV file, comma separated, one header line.
    crs : str or pyproj.CRS
        CRS the coordinates are in (default EPSG:7415, RD New + NAP).
    columns : tuple of str
        The coordinate columns; ``("gnss_x", "gnss_y", "gnss_z")`` reads the simulator's noisy GNSS.

    Returns
    -------
    ControlPoints
    """
    p = Path(path)
    if not p.is_file():
        raise InputFileError(f"{p}: no such control-point file")
    text = p.read_text(encoding="utf-8-sig")
    rows = list(csv.reader(line for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")))
    if not rows:
        raise FormatError(f"{p}: empty control-point file; expected a header id,x,y,z and one row per point")
    header = [h.strip().lower() for h in rows[0]]
    need = ("id", *columns)
    missing = [c for c in need if c not in header]
    if missing:
        raise FormatError(f"{p}: header lacks {', '.join(missing)}; expected a header with columns id,x,y,z "
                          f"(got {','.join(header)})")
    if tuple(columns) == ("x", "y", "z") and {"gnss_x", "gnss_y", "gnss_z"} <= set(header):
        # a curbside simulator file: its x,y,z are the TRUE positions, and a fit to them measures nothing
        logger.warning("%s: x,y,z of a simulated control-point file are the true positions; the GNSS "
                       "observations are gnss_x,gnss_y,gnss_z (register --control-columns gnss_x,gnss_y,gnss_z)", p)
    cols = [header.index(c) for c in need]
    ids, xyz = [], []
    for lineno, row in enumerate(rows[1:], start=2):
        if len(row) < len(header):
            raise FormatError(f"{p}: line {lineno} has {len(row)} values for {len(header)} columns")
        try:
            xyz.append([float(row[c]) for c in cols[1:]])
        except ValueError:
            raise FormatError(f"{p}: line {lineno}: x, y, z must be numbers (got {', '.join(row[c] for c in cols[1:])})") from None
        ids.append(row[cols[0]].strip())
    return ControlPoints(ids, np.asarray(xyz, dtype=np.float64).reshape(-1, 3), crs)


def write_control_points(control: ControlPoints, path) -> Path:
    """Write ``id,x,y,z`` (millimetre precision is lost below 1e-6 m only)."""
    from ..io.registry import atomic_output

    with atomic_output(path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(REQUIRED)
            for i, (x, y, z) in zip(control.ids, control.xyz):
                w.writerow([i, f"{x:.6f}", f"{y:.6f}", f"{z:.6f}"])
    return Path(path)
