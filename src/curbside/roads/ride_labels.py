"""A ride's fused curbs back onto its frames' points: ground behind the curb at paving level is sidewalk.

A frame's own split labels a point sidewalk only where that frame saw the kerb: beside the bicycle
(the VLP-16's blind circle), behind a pedestrian or a parked car, or where a sidewalk starts inside
a 4 m segment, the paving it did see stays "other ground". The ride knows better: its fused curb
(:func:`curbside.roads.fusion.fuse_curbs`) says, at every station, whether a sidewalk is there, where
its curb is and how high. A frame's other-ground point is sidewalk when, at its station along the
ride and on its side,

* the ride has a sidewalk, and the point lies behind its curb (the kerb face itself is curb, not a
  candidate) and within the sidewalk's width there;
* it is above the road's edge (the frame's road points just inside the curb, per metre of ride)
  and below ``max_curb_height`` over it (higher is an obstacle's foot);
* its intensity is paving's, not grass's: below ``1 + grass_contrast`` times the frame's own
  sidewalk points' median. Where the frame's sidewalk is not clearly brighter than its road
  (``road_intensity_ratio``), or the cloud has no intensity, nothing is relabelled: height alone
  cannot tell paving from a verge behind it.

Only other ground (class 2), road as bright as paving, and unclassified points at the sidewalk's
own level (the curb's height over the road's edge, within ``min_step``: the split's obstacle rule
had measured them against a road fit that a parked car hid) change; curb and everything standing
above the sidewalk keep their labels.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import classes
from ..cloud import Cloud
from ..io import read, write
from .params import SplitParams
from .split import SIDES
from .strips import binned_medians, project_to_polyline

ROAD_EDGE_BAND = 1.5  # m inside the curb whose road points give the road's edge level
DEFAULT_WIDTH = 3.0  # m of sidewalk behind the curb at least (and where no frame near the station measured one)
WIDTH_WINDOW = 10.0  # m of ride either side of a station over which frames' sidewalk widths are pooled


def walk_bands(result) -> dict[str, dict[str, np.ndarray]]:
    """Per side, per frame station: sidewalk present, curb offset, curb height and sidewalk width.

    The width is the median of the widths measured by the frames within ``WIDTH_WINDOW`` of the
    station that had a sidewalk themselves (a frame that missed it has none) plus a metre, since a
    frame measures only the part it saw, and at least ``DEFAULT_WIDTH``: what lies beyond a
    sidewalk is a wall (not ground) or a verge, which the intensity test rejects.

    Parameters
    ----------
    result : RideResult
        The ride's first pass.

    Returns
    -------
    dict
        ``{side: {name: (F,) array}}``.
    """
    arc = np.asarray(result.arc, float)
    bands = {}
    for side in SIDES:
        fused = result.fused[side]
        width = np.array([r.split.sides[side].sidewalk_width for r in result.frames], float)
        width = np.where(fused["sidewalk"] & np.isfinite(width) & (width > 0), width, np.nan)
        lo = np.searchsorted(arc, arc - WIDTH_WINDOW)
        hi = np.searchsorted(arc, arc + WIDTH_WINDOW, side="right")
        pooled = np.full(arc.size, DEFAULT_WIDTH)
        for i, (a, b) in enumerate(zip(lo, hi)):
            w = width[a:b][np.isfinite(width[a:b])]
            if w.size:
                pooled[i] = max(float(np.median(w)) + 1.0, DEFAULT_WIDTH)
        bands[side] = {"sidewalk": np.asarray(fused["sidewalk"], bool), "curb_offset": np.asarray(fused["curb_offset"], float),
                       "curb_height": np.asarray(fused["curb_height"], float), "width": pooled}
    return bands


def relabel_behind_curbs(z: np.ndarray, classification: np.ndarray, intensity: np.ndarray | None,
                         station: np.ndarray, lateral: np.ndarray, arc: np.ndarray, bands: dict,
                         params: SplitParams = SplitParams(), frame_lateral: np.ndarray | None = None,
                         own_lateral: float = 0.0) -> np.ndarray:
    """New classification of one frame: a copy; only other ground and paving-bright road may become sidewalk.

    Parameters
    ----------
    z : (N,) array
        Each point's height (vertical: world coordinates, not the sensor frame, which rolls with
        the bicycle), m.
    classification : (N,) array
        The frame's classification from its own split.
    intensity : (N,) array or None
        The points' intensity; without it nothing is relabelled.
    station : (N,) array
        Each point's arclength along the ride, m.
    lateral : (N,) array
        Each point's signed offset from the trajectory (+ left), m.
    arc : (F,) array
        The stations of the ride's frames, m.
    bands : dict
        Per side, from :func:`walk_bands`.
    params : SplitParams
        ``road_intensity_ratio``, ``grass_contrast``, ``max_curb_height`` and ``min_step`` are read.
    frame_lateral : (F,) array, optional
        Each ride frame's lateral position on the road: with ``own_lateral`` (this frame's), a
        point's offset is taken from the frame at its station, whose curb the band holds.
    own_lateral : float
        This frame's lateral position on the road.

    Returns
    -------
    (N,) array
        The new classification.
    """
    cls = np.asarray(classification).copy()
    rule = _paving_rule(cls, intensity, params)
    if rule is None:
        return cls
    paving_like, relabel = rule
    road = cls == classes.ROAD
    # Each point takes the ride's sidewalk at the nearest frame station.
    j = np.clip(np.searchsorted(arc, station), 1, len(arc) - 1)
    j = np.where(np.abs(arc[j - 1] - station) < np.abs(arc[j] - station), j - 1, j)
    metre = np.floor(station).astype(np.int64)
    metre -= metre.min()
    z = np.asarray(z, float)
    if frame_lateral is not None:
        lateral = lateral + own_lateral - np.asarray(frame_lateral, float)[j]
    ad = np.abs(lateral)
    for side, sign in zip(SIDES, (1.0, -1.0)):
        band = bands[side]
        curb, height, width = band["curb_offset"][j], band["curb_height"][j], band["width"][j]
        on = (sign * lateral > 0) & band["sidewalk"][j] & np.isfinite(curb)
        if not on.any():
            continue
        with np.errstate(invalid="ignore"):
            edge = on & road & (ad >= curb - ROAD_EDGE_BAND) & (ad < curb)
            behind = on & paving_like & (ad >= curb) & (ad <= curb + width)
        candidate = behind & relabel
        if not candidate.any() or edge.sum() < 3:
            continue
        edge_z = _per_metre_median(metre, z, edge)
        rise = z - edge_z[metre]
        cls[candidate & (rise > 0.0) & (rise < np.where(np.isfinite(height), height, 0.0) + params.max_curb_height)] = classes.SIDEWALK
        # Unclassified points at the sidewalk's own level (within min_step of the curb's height above
        # the road's edge): the split's obstacle rule measured them against a road surface fit that a
        # parked car had hidden; objects stand above that level.
        with np.errstate(invalid="ignore"):
            lifted = behind & (cls == classes.UNCLASSIFIED) & (np.abs(rise - height) < params.min_step)
        cls[lifted] = classes.SIDEWALK
    return cls


def _paving_rule(cls: np.ndarray, intensity: np.ndarray | None, params) -> tuple[np.ndarray, np.ndarray] | None:
    """(paving-like points, points that may become sidewalk) by the frame's intensities; None where
    intensity cannot tell paving from a verge (none, too few sidewalk or road points, paving not
    clearly brighter than the road)."""
    if intensity is None or len(cls) == 0:
        return None
    inten = np.asarray(intensity, float)
    walk, road = cls == classes.SIDEWALK, cls == classes.ROAD
    if walk.sum() < 50 or road.sum() < 50:
        return None
    paving, asphalt = float(np.median(inten[walk])), float(np.median(inten[road]))
    if params.road_intensity_ratio <= 0 or paving <= params.road_intensity_ratio * asphalt:
        return None
    paving_like = inten < (1.0 + params.grass_contrast) * paving
    # Road behind the ride's curb that is as bright as paving, not asphalt: the frame's own curb was
    # too near (a narrowing it saw as one constant curb per segment).
    relabel = (cls == classes.GROUND) | (road & (inten > params.road_intensity_ratio * asphalt))
    return paving_like, relabel


def relabel_frame_file(job) -> tuple[int, Cloud]:
    """One frame of a ride's second pass (:func:`curbside.roads.ride.relabel_frames`; runs in a
    worker process when the pass uses a pool): read the frame (world coordinates), relabel its
    points behind the ride's curbs (:func:`relabel_behind_curbs`) on its own axis ``line`` (sensor
    frame), write it back where anything changed. Returns (points relabelled, the frame).

    ``job`` is ``(path, pose, line, station_arc, arc, bands, params, frame_lateral, own_lateral)``:
    the frame's file, pose (4,4) and axis (M,2) or None, its station, the ride's stations, the
    :func:`walk_bands`, the parameters, every frame's lateral position and this frame's.

    Parameters
    ----------
    job : tuple
        As above.

    Returns
    -------
    relabelled : int
    cloud : Cloud
    """
    path, pose, line, station_arc, arc, bands, params, frame_lateral, own_lateral = job
    cloud = read(Path(path))
    if line is None or not len(cloud):
        return 0, cloud
    local = (cloud.xyz - pose[:3, 3]) @ pose[:3, :3]
    line = np.ascontiguousarray(line, np.float64)
    s, d, _ = project_to_polyline(np.ascontiguousarray(local[:, :2]), line)
    s0, _, _ = project_to_polyline(np.zeros((1, 2)), line)
    old = cloud["classification"]
    new = relabel_behind_curbs(cloud.xyz[:, 2], old, cloud.get("intensity"), station_arc + s - s0[0], d, arc, bands, params,
                               frame_lateral, own_lateral)
    n = int(np.count_nonzero(new != old))
    if n:
        cloud["classification"] = new
        write(cloud, path)
    return n, cloud


def _per_metre_median(metre: np.ndarray, z: np.ndarray, mask: np.ndarray, min_points: int = 3) -> np.ndarray:
    """Median of ``z[mask]`` per metre bin; bins with fewer than ``min_points`` take the nearest bin's."""
    n = int(metre.max()) + 1
    out = binned_medians(np.where(mask, metre, -1), np.ascontiguousarray(z, np.float64), n, min_points)
    known = np.flatnonzero(np.isfinite(out))
    if known.size:
        idx = np.arange(n)
        right = np.clip(np.searchsorted(known, idx), 0, known.size - 1)
        left = np.clip(right - 1, 0, known.size - 1)
        nearest = np.where(np.abs(known[left] - idx) <= np.abs(known[right] - idx), known[left], known[right])
        out = out[nearest]
    return out
