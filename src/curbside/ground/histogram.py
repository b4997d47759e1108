"""Height-histogram threshold (the ground removal of the object-classification paper, seed 001:
"a histogram-based threshold in the x-z plane ... eliminating the ground points via a height
threshold method").

Seen from the side (the x-z plane), a street frame's ground is the densest band of heights:
the peak of the elevation histogram is the ground level, and every point up to
``height_threshold`` above it is ground.  The paper uses one histogram per frame
(``cell_size = 0``); a positive ``cell_size`` takes one histogram per square cell, for
sloped streets, falling back to the frame's peak where a cell has too few points.
"""
from __future__ import annotations

import time

import numpy as np

from ..params import check_memory
from .base import DTMGrid, GroundResult, coordinates, grid_index
from .params import HistogramParams  # noqa: F401 - its home is the light params module; re-exported here


def histogram_peak(z: np.ndarray, bin_size: float) -> float:
    """Height of the densest band: centre of mass of the fullest histogram bin and its two neighbours.

    Parameters
    ----------
    z : (N,) float array
        Heights, m (at least one).
    bin_size : float
        Histogram bin height, m.

    Returns
    -------
    float
        The mean height of the points in the fullest bin and its two neighbours.
    """
    lo = float(z.min())
    span = float(z.max()) - lo
    bins_needed = span / bin_size
    # the counts (int64) and each point's bin index (int64): refuse before numpy asks for them
    check_memory(8.0 * (bins_needed + len(z)), f"height histogram: a {bin_size:g} m bin over {span:.1f} m of height "
                 f"({bins_needed:.1e} bins)", "use a larger bin (--histogram-bin-size)")
    edges_n = max(int(np.ceil(bins_needed)), 1)
    bins = np.minimum(((z - lo) / bin_size).astype(np.int64), edges_n - 1)
    counts = np.bincount(bins, minlength=edges_n)
    peak = int(np.argmax(counts))
    near = np.abs(bins - peak) <= 1
    return float(z[near].mean())


def histogram_threshold(cloud, params: HistogramParams | None = None) -> GroundResult:
    """Classify ground as everything up to ``height_threshold`` above the histogram peak.

    Parameters
    ----------
    cloud : Cloud or (N, 3) array
        The points, in metres.
    params : HistogramParams, optional
        The filter's settings; None takes the paper's defaults.

    Returns
    -------
    GroundResult
        The ground mask, the histogram peak per cell as ``surface`` (one flat plane without cells),
        the parameters, timings and ``info["peak"]``, the whole cloud's peak height.
    """
    params = params or HistogramParams()
    xyz = coordinates(cloud, "histogram threshold")
    t0 = time.perf_counter()
    z = xyz[:, 2]
    global_peak = histogram_peak(z, params.bin_size)
    lo = xyz[:, :2].min(axis=0)
    hi = xyz[:, :2].max(axis=0)
    if params.cell_size <= 0:
        mask = z <= global_peak + params.height_threshold
        heights = np.full((2, 2), global_peak)
        resolution = float(max(hi[0] - lo[0], hi[1] - lo[1], 1e-6))
        surface = DTMGrid((float(lo[0]), float(lo[1])), resolution, heights, crs=getattr(cloud, "crs", None))
    else:
        c = params.cell_size
        ix, iy, nx, ny, _ = grid_index(xyz, c, "height histogram", origin=lo[:2])
        cell = iy * nx + ix
        order = np.argsort(cell, kind="stable")
        starts = np.searchsorted(cell[order], np.arange(nx * ny + 1))
        peaks = np.full(nx * ny, global_peak)
        for k in np.flatnonzero(np.diff(starts) >= params.min_points):
            peaks[k] = histogram_peak(z[order[starts[k]:starts[k + 1]]], params.bin_size)
        mask = z <= peaks[cell] + params.height_threshold
        surface = DTMGrid((float(lo[0] + 0.5 * c), float(lo[1] + 0.5 * c)), c, peaks.reshape(ny, nx),
                          crs=getattr(cloud, "crs", None))
    return GroundResult(mask, "histogram", surface, params, {"histogram": time.perf_counter() - t0},
                        {"peak": global_peak})
