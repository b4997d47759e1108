"""Offline track stitching: a confirmed track that ends and one of the same class that starts a few
frames later close to where the first would be (or the first close to where the second came from)
are the same object, seen again after the tracker lost it (a walker that turned while unseen carried its prediction out of the gate, or the track was
deleted after ``max_age``). The later track takes the earlier one's id, so the interpolation of
:class:`curbside.tracking.tracker.Tracker` then fills the gap between them like any other.

Each ending track is linked to at most one starting track, and each starting track to at most
one ending track (Hungarian assignment, scipy, on the distance between the later track's first box
and the earlier track's last box, moved on at its velocity or left where it was, or between the
earlier track's last box and the later one's first taken back at its velocity near its start
(with ``stitch_back``), whichever is nearest); a link is allowed within the class's gate plus its
growth per second of the gap, and with ``stitch_size`` only where the two tracks' sizes agree (two
walkers of different heights, one vanishing where the other appears, are not one walker).

With ``stitch_tentative`` > 0, tracks never confirmed (of at most that many detections) take part too, each
linked only to a confirmed track: before its start (a confirmed track's first sightings, whose boxes
scored too low to confirm a track of their own) or after its end (its last sightings). The chain
takes the id of its first confirmed track.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

_FAR = 1e9


@dataclass(frozen=True)
class TrackEnds:
    """Per confirmed track: its key, class code, first and last detected frame, and the boxes and
    velocities there (ground plane)."""

    key: np.ndarray
    cls: np.ndarray
    first: np.ndarray
    last: np.ndarray
    first_xy: np.ndarray
    last_xy: np.ndarray
    last_v: np.ndarray
    confirmed: np.ndarray = None  # per track: confirmed (None: all)
    first_v: np.ndarray = None  # per track: velocity near its start (its last detection in its first early_frames); None: unknown
    size: np.ndarray = None  # per track: (length, width, height) at its last detection; None: unknown
    size_var: np.ndarray = None  # per track: the filter's variances of them there


def track_ends(frame, key, detected, cls, box, vel, out_id, *, tentative: int, early_frames: int, size_var=None) -> TrackEnds:
    """The :class:`TrackEnds` of the confirmed tracks among the tracker's rows (one row per track and frame),
    and with ``tentative`` > 0 of the never-confirmed tracks of at most that many detections.

    Parameters
    ----------
    frame, key, cls, out_id : (R,) int arrays
        Per row: the frame, the track's key, its class code and its reported id (< 0: not confirmed).
    detected : (R,) bool array
        Rows where the track took a detection (not a coasted prediction).
    box, vel : (R, >=2) arrays
        Per row: the box (x, y first; length, width, height at 4-6) and the velocity (vx, vy first).
    tentative : int
        Also the never-confirmed tracks with at most this many detections; 0: none.
    early_frames : int
        A track's velocity near its start is that of its last detection within this many frames of
        its first (the filter's velocity at birth is 0).
    size_var : (R, 3) array, optional
        Per row: the filter's variances of length, width and height (for ``stitch_size``); None: the
        ends carry no sizes.

    Returns
    -------
    TrackEnds
    """
    rows = np.flatnonzero(detected & ((out_id >= 0) | (tentative > 0)))
    order = rows[np.lexsort((frame[rows], key[rows]))]
    if not len(order):
        empty = np.zeros(0, np.int64)
        return TrackEnds(empty, empty, empty, empty, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, bool),
                         np.zeros((0, 2)), np.zeros((0, 3)), np.zeros((0, 3)))
    starts = np.flatnonzero(np.r_[True, np.diff(key[order]) != 0])
    lasts_at = np.r_[starts[1:] - 1, len(order) - 1]
    firsts, lasts = order[starts], order[lasts_at]
    confirmed = out_id[firsts] >= 0
    keep = confirmed | (lasts_at - starts + 1 <= tentative)
    firsts, lasts = firsts[keep], lasts[keep]
    # near the start: the track's last detection within early_frames of its first (the velocity at birth is 0)
    at = key[order] * (1 << 32) + frame[order]
    early = order[np.searchsorted(at, key[firsts] * (1 << 32) + frame[firsts] + early_frames, side="right") - 1]
    sized = size_var is not None
    return TrackEnds(key[firsts], cls[firsts], frame[firsts], frame[lasts], box[firsts, :2], box[lasts, :2], vel[lasts, :2],
                     confirmed[keep], vel[early, :2], box[lasts, 4:7] if sized else None, size_var[lasts] if sized else None)


def link_tracks(ends: TrackEnds, gates, growth, params) -> dict[int, int]:
    """{later track's key: earlier track's key} of the links (see the module docstring).

    Parameters
    ----------
    ends : TrackEnds
        The confirmed tracks.
    gates, growth : arrays
        Per class code: the distance gate, m, and how much it widens per second of the gap, m/s.
    params : curbside.tracking.tracker.TrackerParams
        Its ``stitch_gap`` (most frames between the earlier track's last detection and the later one's
        first), ``frame_period`` and ``stitch_size``.

    Returns
    -------
    dict
    """
    gap = ends.first[None, :] - ends.last[:, None]  # rows: ending tracks, columns: starting tracks
    allowed = (gap >= 1) & (gap - 1 <= params.stitch_gap) & (ends.cls[:, None] == ends.cls[None, :])
    if ends.confirmed is not None:  # a never-confirmed track only extends a confirmed one
        allowed &= ends.confirmed[:, None] | ends.confirmed[None, :]
    if params.stitch_size > 0 and ends.size is not None:
        allowed &= _sizes_agree(ends, params.stitch_size)
    if not allowed.any():
        return {}
    dt = gap * params.frame_period
    moved = ends.last_xy[:, None, :] + ends.last_v[:, None, :] * dt[..., None]
    dist = np.minimum(np.linalg.norm(moved - ends.first_xy[None], axis=2),
                      np.linalg.norm(ends.last_xy[:, None, :] - ends.first_xy[None], axis=2))
    if ends.first_v is not None:  # or the later track taken back at its early velocity (the earlier one's may be unknown)
        back = ends.first_xy[None] - ends.first_v[None] * dt[..., None]
        dist = np.minimum(dist, np.linalg.norm(ends.last_xy[:, None, :] - back, axis=2))
    allowed &= dist <= np.asarray(gates)[ends.cls][:, None] + np.asarray(growth)[ends.cls][:, None] * dt
    rows, cols = linear_sum_assignment(np.where(allowed, dist, _FAR))
    ok = allowed[rows, cols]
    return {int(ends.key[c]): int(ends.key[r]) for r, c in zip(rows[ok], cols[ok])}


def _sizes_agree(ends: TrackEnds, sigmas: float) -> np.ndarray:
    """(ending, starting) pairs whose sizes differ in no dimension by more than ``sigmas`` standard deviations
    of the difference, by the filters' own size variances at the two tracks' last detections (a long
    track's size is surer than a one-box track's)."""
    diff = np.abs(ends.size[:, None, :] - ends.size[None, :, :])
    return (diff <= sigmas * np.sqrt(ends.size_var[:, None, :] + ends.size_var[None, :, :])).all(axis=2)


def stitch(rows: dict, gates, growth, params) -> dict:
    """The tracker's rows with stitched tracks merged.

    A later track's rows take the key and id of the chain's first track; the earlier track's
    coasted rows from the later one's first detection on are dropped (the two would overlap), and
    with ``params.interpolate``, the frames between them that no row holds (the earlier track was
    deleted) get a coasted row each, so that the tracker's interpolation fills them like any other gap.

    Parameters
    ----------
    rows : dict
        Column name -> array, one row per track and frame, as :attr:`curbside.tracking.tracker.Tracker.records`
        holds them: ``frame key confirmed detected cls box vel score out_id`` (``out_id`` -1 for a
        track never confirmed), and with ``stitch_size`` ``size_var`` (the filter's variances of
        length, width and height).
    gates, growth : arrays
        As :func:`link_tracks`.
    params : curbside.tracking.tracker.TrackerParams
        The stitch's settings: ``stitch_gap``, ``stitch_tentative`` (never-confirmed tracks of at most
        that many detections may extend a confirmed one), ``stitch_back`` (also link where the later
        track, taken back at its velocity near its start, was near the earlier one's end: a track of
        one or two boxes has no velocity of its own), ``early_frames``, ``stitch_size``,
        ``frame_period`` and ``interpolate`` (add the coasted rows of the frames between two stitched tracks).

    Returns
    -------
    dict
        The same columns.
    """
    frame, key, detected = rows["frame"], rows["key"], rows["detected"]
    ends = track_ends(frame, key, detected, rows["cls"], rows["box"], rows["vel"], rows["out_id"],
                      tentative=params.stitch_tentative, early_frames=params.early_frames,
                      size_var=rows.get("size_var") if params.stitch_size > 0 else None)
    if not params.stitch_back:
        ends = replace(ends, first_v=None)
    links = link_tracks(ends, gates, growth, params)
    if not links:
        return rows
    key, out_id, keep = key.copy(), rows["out_id"].copy(), np.ones(len(frame), bool)
    confirmed = rows["confirmed"].copy()
    first = dict(zip(ends.key.tolist(), ends.first.tolist()))
    root: dict[int, int] = {}
    bridges = []  # (key, class code, score, frames) of the frames no row holds
    for later in sorted(links, key=first.get):  # in time order, so each earlier track's root is known
        earlier = root.get(links[later], links[later])
        # the chain so far coasting past the later track's start would overlap it: those rows go
        keep &= ~((key == earlier) & ~detected & (frame >= first[later]))
        held = frame[(key == earlier) & keep]
        k0 = np.flatnonzero(key == earlier)[0]
        last = np.flatnonzero((key == earlier) & detected)[-1]  # its coasted rows carry its last score
        bridges.append((earlier, rows["cls"][k0], rows["score"][last],
                        np.arange(held.max() + 1, first[later]) if params.interpolate else np.zeros(0, np.int64)))
        key[key == later] = earlier
        root[later] = earlier
    # each chain takes the id of its first confirmed track (a never-confirmed one has none)
    chains = np.unique(key[np.isin(key, list(root.values()))])
    for chain in chains:
        mine = key == chain
        ids = out_id[mine & (out_id >= 0)]
        if len(ids):
            first_id = ids[np.argmin(frame[mine & (out_id >= 0)])]
            out_id[mine] = first_id
            confirmed[mine & detected] = True  # a never-confirmed track's boxes are now a confirmed track's
    chain_id = {int(c): int(out_id[np.flatnonzero(key == c)[0]]) for c in chains}
    bridges = [(k, chain_id[k], c, s, f) for k, c, s, f in bridges]
    out = {name: col[keep] for name, col in {**rows, "key": key, "out_id": out_id, "confirmed": confirmed}.items()}
    return _with_bridges(out, bridges)


def _with_bridges(rows: dict, bridges) -> dict:
    """``rows`` plus a coasted, confirmed row per bridged frame (boxes filled by the interpolation)."""
    n = sum(len(b[4]) for b in bridges)
    if not n:
        return rows

    def per_frame(k):
        return np.concatenate([np.full(len(b[4]), b[k]) for b in bridges])

    add = {"frame": np.concatenate([b[4] for b in bridges]), "key": per_frame(0), "out_id": per_frame(1), "cls": per_frame(2),
           "score": per_frame(3), "confirmed": np.ones(n, bool), "detected": np.zeros(n, bool)}
    # the other columns (box, vel, size_var): zeros, filled by the interpolation or never read
    return {name: np.concatenate([col, add[name].astype(col.dtype) if name in add else np.zeros((n, *col.shape[1:]), col.dtype)])
            for name, col in rows.items()}
