"""Top-down raster of a cloud (seed paper 002: "projected onto a 2D RGB raster with a resolution of
0.02 m").

Per pixel: point count, mean of each value channel (RGB or intensity) and mean height, summed with
``np.bincount`` over chunks of points, so a scan of 100 M+ points is rasterised in bounded
temporary memory and without a Python loop per point.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DataError

#: a raster larger than this many pixels is refused (about 1.6 GB of float32 channels)
MAX_PIXELS = 100_000_000


@dataclass
class TopDownRaster:
    """Mean values per pixel; row 0 is the lowest y (``origin`` is the low corner of pixel (0, 0))."""

    origin: np.ndarray      # (2,) x, y of the raster's low corner
    resolution: float
    count: np.ndarray       # (ny, nx) points per pixel (int32)
    values: np.ndarray      # (ny, nx, C) mean channel values (float32), NaN where empty
    height: np.ndarray      # (ny, nx) mean z (float32), NaN where empty

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx): the raster's rows and columns."""
        return self.count.shape

    @property
    def valid(self) -> np.ndarray:
        """(ny, nx) bool: the pixels that hold at least one point."""
        return self.count > 0

    def to_xy(self, cols, rows) -> np.ndarray:
        """Pixel coordinates (column, row; pixel centres at integers) to plan x, y.

        Parameters
        ----------
        cols, rows : array-like (K,)
            Column and row of each pixel (may be fractional).

        Returns
        -------
        (K, 2) float64 array
            Plan x, y.
        """
        cols, rows = np.asarray(cols, dtype=np.float64), np.asarray(rows, dtype=np.float64)
        return np.column_stack([self.origin[0] + (cols + 0.5) * self.resolution,
                                self.origin[1] + (rows + 0.5) * self.resolution])

    def to_pixel(self, xy) -> np.ndarray:
        """Plan x, y to (column, row) pixel coordinates (float, pixel centres at integers).

        Parameters
        ----------
        xy : array-like (K, 2) or (2,)
            Plan x, y.

        Returns
        -------
        (K, 2) float64 array
            Column, row of each point.
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return (xy - self.origin) / self.resolution - 0.5


def rasterize(xyz: np.ndarray, values: np.ndarray, resolution: float, mask=None,
              chunk: int = 4_000_000) -> TopDownRaster:
    """Mean ``values`` (N, C) and mean z per ``resolution`` pixel of the points where ``mask`` holds.

    Parameters
    ----------
    xyz : (N, 3) float64 coordinates.
    values : (N, C) or (N,) channels to average (RGB, intensity).
    resolution : pixel size, m.
    mask : optional (N,) bool, the points to use.
    chunk : points summed per pass (bounds the temporaries).

    Returns
    -------
    TopDownRaster
    """
    values = np.asarray(values)
    if values.ndim == 1:
        values = values[:, None]
    mask = None if mask is None else np.asarray(mask, dtype=bool)

    def chunks():  # (points, values) of each chunk where the mask holds, without copying the whole cloud
        for start in range(0, len(xyz), chunk):
            part, vals = xyz[start:start + chunk], values[start:start + chunk]
            if mask is not None:
                keep = mask[start:start + chunk]
                part, vals = part[keep], vals[keep]
            if len(part):
                yield part, vals

    bounds = [(p[:, :2].min(axis=0), p[:, :2].max(axis=0)) for p, _ in chunks()]
    if not bounds:
        raise DataError("raster: no points to rasterise (the road-surface mask kept none)")
    lo = np.floor(np.min([b[0] for b in bounds], axis=0) / resolution) * resolution
    hi = np.max([b[1] for b in bounds], axis=0)
    nx, ny = (int(v) + 1 for v in np.floor((hi - lo) / resolution))
    if nx * ny > MAX_PIXELS:
        raise DataError(f"raster: {nx} x {ny} pixels at {resolution:g} m over {hi[0] - lo[0]:.0f} x {hi[1] - lo[1]:.0f} m "
                        "is too large; tile the scan or use a coarser resolution")
    n_pix, n_ch = nx * ny, values.shape[1]
    count = np.zeros(n_pix, dtype=np.int64)
    sums = np.zeros((n_ch + 1, n_pix), dtype=np.float64)
    for part, vals in chunks():
        ix = ((part[:, 0] - lo[0]) / resolution).astype(np.int64)
        iy = ((part[:, 1] - lo[1]) / resolution).astype(np.int64)
        pix = np.minimum(iy, ny - 1) * nx + np.minimum(ix, nx - 1)
        count += np.bincount(pix, minlength=n_pix)
        for c in range(n_ch):
            sums[c] += np.bincount(pix, weights=vals[:, c].astype(np.float64), minlength=n_pix)
        sums[n_ch] += np.bincount(pix, weights=part[:, 2], minlength=n_pix)
    with np.errstate(invalid="ignore", divide="ignore"):
        means = (sums / count).astype(np.float32)
    return TopDownRaster(lo, float(resolution), count.reshape(ny, nx).astype(np.int32),
                         np.moveaxis(means[:n_ch], 0, -1).reshape(ny, nx, n_ch), means[n_ch].reshape(ny, nx))
