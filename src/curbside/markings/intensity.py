"""The intensity path: markings from LiDAR intensity (AHN, mobile laser scanning).

Paint returns more of the laser than asphalt does (retro-reflective beads), so markings stand out
as an intensity spike against the road around them (seed paper 002, section 2.2).  The steps are
those of the RGB path, on a one-channel raster of mean intensity, with the contrast measured
against the local background the same way.  The pixel follows the data: a sparse airborne tile
(AHN: 10-20 points/m2, about 0.25 m apart) cannot fill a 0.02 m raster, so the pixel becomes the
point spacing (never finer than ``resolution``) and the width tolerance grows to one pixel: a
0.15 m line is then thinner than a pixel, and only its length and its pattern are measured.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from .extract import find_candidates, white_mask_intensity
from .params import MarkingParams
from .raster import rasterize


def point_spacing(xy: np.ndarray, cell: float = 1.0) -> float:
    """Mean point spacing: 1 / sqrt(median points per m2 over the occupied ``cell`` squares).

    Parameters
    ----------
    xy : (N, 2) array
        Plan x, y of the points (at least one).
    cell : float
        Side of the squares the points are counted in, m.

    Returns
    -------
    float
        Spacing, m.
    """
    ij = np.floor((xy - xy.min(axis=0)) / cell).astype(np.int64)
    key = ij[:, 1] * (int(ij[:, 0].max()) + 1) + ij[:, 0]
    counts = np.unique(key, return_counts=True)[1]
    return float(1.0 / np.sqrt(np.median(counts) / cell ** 2))


def intensity_params(p: MarkingParams, spacing: float) -> MarkingParams:
    """``p`` with the pixel, closing and width tolerance fitted to the point spacing.

    Parameters
    ----------
    p : MarkingParams
        The parameters asked for.
    spacing : float
        Point spacing of the cloud, m (:func:`point_spacing`).

    Returns
    -------
    MarkingParams
        The pixel the larger of ``p.resolution`` and ``spacing``; where that is coarser, a closing
        of at least 2 pixels; width tolerance at least a pixel, smallest blob at least 2 pixels.
    """
    res = max(p.resolution, spacing)
    return dataclasses.replace(p, resolution=res, close_size=max(p.close_size, 2 * res) if res > p.resolution else p.close_size,
                               width_tolerance=max(p.width_tolerance, res), min_area=max(p.min_area, 2 * res * res))


def intensity_candidates(cloud, mask, p: MarkingParams, timings: dict):
    """(raster, scanned-pixel mask, bright mask, candidates, effective params) of the intensity path.

    Parameters
    ----------
    cloud : PointCloud
        Scan with an ``intensity`` field.
    mask : (n,) bool array or None
        Points to rasterise (the road); None takes all.
    p : MarkingParams
        Parameters; the resolution is adapted to the points' spacing.
    timings : dict
        Receives the ``raster`` and ``extract`` seconds.

    Returns
    -------
    tuple
        (TopDownRaster, covered (ny, nx) bool, bright (ny, nx) mask, list of Candidate, MarkingParams used).
    """
    t = time.perf_counter()
    xy = cloud.xyz[:, :2] if mask is None else cloud.xyz[mask, :2]
    q = intensity_params(p, point_spacing(xy)) if len(xy) else p
    raster = rasterize(cloud.xyz, cloud["intensity"].astype(np.float32), q.resolution, mask)
    timings["raster"] = time.perf_counter() - t
    t = time.perf_counter()
    bright, ratio, covered = white_mask_intensity(raster, q)
    cands = find_candidates(bright, ratio, covered, raster, q)
    timings["extract"] = time.perf_counter() - t
    return raster, covered, bright, cands, q
