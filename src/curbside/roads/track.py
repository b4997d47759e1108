"""The road's course from a ride's trajectory, and each frame's road axis along it.

:func:`road_track` redraws the trajectory from its running-median heading (curves and corners
kept, a rider's swerves around parked cars left out) and gives each pose's lateral position across
that course; :class:`RoadAxes` lays the course through each frame's own sensor as the axis the
road split measures its lateral coordinate from (:func:`curbside.roads.split.split_frame`).
"""
from __future__ import annotations

import numpy as np


# Half-window (m of ride) of the running median of the trajectory's heading that shapes each
# frame's axis: a rider's swerve around a parked car (about 15 m, heading out and back) fills less
# than half of it and is gone, while a curve or a corner (heading changing one way) is kept.
TRACK_HALF_WINDOW = 15.0
# Shortest chord whose heading votes (m): a 2 cm position noise turns a 5 cm step by 20 degrees.
TRACK_CHORD = 1.0


def road_track(trajectory: np.ndarray, half_window: float = TRACK_HALF_WINDOW) -> tuple[np.ndarray, np.ndarray]:
    """(F,3) the trajectory re-drawn from its running-median heading: the road's course without the
    rider's swerves and wander. The heading is that of chords of at least ``TRACK_CHORD`` between
    knots on the trajectory (a stop's jitter makes no chord, and a chord's direction is not the noise
    of two positions a few centimetres apart); each chord takes the median of the chord headings
    within ``half_window`` metres (weighted by length). The median passes a monotone change of
    heading (a curve, a corner) unchanged and drops an excursion that goes out and comes back within
    less than half the window. A pose lies on the course at its knot's point plus its offset from
    that knot along the chord's heading. Only the local shape is used (:meth:`RoadAxes.axis`
    anchors it at each frame's own pose), so its slow drift from the trajectory over a long ride
    does not matter.

    Also returns (F,) each pose's lateral position across that course (+ left, from the first pose):
    the sideways parts of the chords, summed. Frames' axes through their own sensors are parallel,
    so a curb seen from one frame is ``lateral[j] - lateral[i]`` further left from another.

    Parameters
    ----------
    trajectory : (F, 3) array
        The poses' positions.
    half_window : float, optional
        The median's half window, m.

    Returns
    -------
    track : (F, 3) array
    lateral : (F,) array
    """
    pos = np.asarray(trajectory, float)[:, :3, 3]
    n = len(pos)
    knots = _track_knots(pos[:, :2], TRACK_CHORD)
    if n < 2 or knots.size < 2 or half_window <= 0:
        return pos.copy(), np.zeros(n)
    chord = np.diff(pos[knots, :2], axis=0)
    length = np.hypot(chord[:, 0], chord[:, 1])
    heading = np.unwrap(np.arctan2(chord[:, 1], chord[:, 0]))
    mid = np.concatenate([[0.0], np.cumsum(length)])[:-1] + 0.5 * length  # arc at each chord's middle
    # Centred windows; near the ride's ends they narrow (a one-sided window would lag a curve) and
    # the heading there is continued from the full windows.
    reach = np.minimum(half_window, np.minimum(mid, mid[-1] - mid))
    lo = np.searchsorted(mid, mid - reach)
    hi = np.maximum(np.searchsorted(mid, mid + reach, side="right"), lo + 1)
    smooth = np.array([weighted_median(heading[a:b], length[a:b]) for a, b in zip(lo, hi)])
    smooth = _extend_to_ends(smooth, mid, reach >= half_window, half_window)
    u = np.column_stack([np.cos(smooth), np.sin(smooth)])
    # Each chord's part along the road's course (a sideways chord, the swerve itself, adds no
    # length) and across it.
    along = np.maximum(np.sum(chord * u, axis=1), 0.0)
    across = chord[:, 1] * u[:, 0] - chord[:, 0] * u[:, 1]
    knot_xy = pos[knots[0], :2] + np.vstack([[0.0, 0.0], np.cumsum(along[:, None] * u, axis=0)])
    knot_lat = np.concatenate([[0.0], np.cumsum(across)])
    # Every pose from the knot at or before it, along that knot's chord heading.
    m = np.clip(np.searchsorted(knots, np.arange(n), side="right") - 1, 0, knots.size - 2)
    offset = pos[:, :2] - pos[knots[m], :2]
    um = u[m]
    track = pos.copy()
    track[:, :2] = knot_xy[m] + np.sum(offset * um, axis=1)[:, None] * um
    lateral = knot_lat[m] + offset[:, 1] * um[:, 0] - offset[:, 0] * um[:, 1]
    return track, lateral - lateral[0]


def _extend_to_ends(heading: np.ndarray, mid: np.ndarray, full: np.ndarray, span: float) -> np.ndarray:
    """Headings within a half-window of the ride's ends, where the centred window has narrowed to a
    few chords (and follows a swerve again), continued from the nearest ``span`` metres of full
    windows by a straight-line fit of heading on arc: a constant curve is continued exactly."""
    idx = np.flatnonzero(full)
    if idx.size < 2:
        return heading
    out = heading.copy()
    for near, far in ((idx[0], slice(0, idx[0])), (idx[-1], slice(idx[-1] + 1, heading.size))):
        if far.start == far.stop:
            continue
        fit = idx[np.abs(mid[idx] - mid[near]) <= span]
        if fit.size >= 2 and np.ptp(mid[fit]) > 0:
            slope, icept = np.polyfit(mid[fit], heading[fit], 1)
            out[far] = icept + slope * mid[far]
        else:
            out[far] = heading[near]
    return out


def _track_knots(xy: np.ndarray, chord: float) -> np.ndarray:
    """Indices of poses each at least ``chord`` from the one before (the first pose is one)."""
    knots = [0]
    kx, ky = float(xy[0, 0]), float(xy[0, 1])
    for k in range(1, len(xy)):
        x, y = float(xy[k, 0]), float(xy[k, 1])
        if (x - kx) ** 2 + (y - ky) ** 2 >= chord * chord:
            knots.append(k)
            kx, ky = x, y
    return np.asarray(knots, np.int64)


def track_arc(track: np.ndarray) -> np.ndarray:
    """Distance along a :func:`road_track` (or any (F,3) path) from its first point, m.

    Parameters
    ----------
    track : (F, 3) array
        A path.

    Returns
    -------
    (F,) array
    """
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(track[:, :2], axis=0), axis=1))])


class RoadAxes:
    """Each frame's axis from one trajectory (F,4,4) and, optionally, its :func:`road_track`: the
    distance along it and the nearest-pose lookup are made once per ride, not once per frame (with
    a 100 Hz trajectory that was some 5 ms a frame, half a split)."""

    def __init__(self, trajectory: np.ndarray, track: np.ndarray | None = None):
        from scipy.spatial import cKDTree

        self.pos = np.asarray(trajectory)[:, :3, 3]
        self.track = track
        self.arc = track_arc(self.pos if track is None else track)  # non-decreasing
        self.tree = cKDTree(self.pos[:, :2]) if len(self.pos) else None

    def nearest(self, pose: np.ndarray) -> int:
        """Index of the trajectory pose nearest ``pose`` (horizontally).

        Parameters
        ----------
        pose : (4, 4) array
            A pose.

        Returns
        -------
        int
        """
        return int(self.tree.query(pose[:2, 3])[1])

    def axis(self, pose: np.ndarray, reach: float) -> np.ndarray | None:
        """The trajectory within ``reach`` metres (along it) of ``pose``, in that pose's sensor frame (M,2).

        With a track the axis has the track's shape, laid through the trajectory point nearest the
        pose: parallel to the road through a swerve.

        Parameters
        ----------
        pose : (4, 4) array
            A pose.
        reach : float
            Along the trajectory, m.

        Returns
        -------
        (M, 2) array or None
        """
        if self.tree is None:
            return None
        i = self.nearest(pose)
        lo = int(np.searchsorted(self.arc, self.arc[i] - reach, side="left"))
        hi = int(np.searchsorted(self.arc, self.arc[i] + reach, side="right"))
        if hi - lo < 2 or self.arc[hi - 1] - self.arc[lo] < 1.0:
            return None
        near = slice(lo, hi)
        points = self.pos[near] if self.track is None else self.pos[i] + self.track[near] - self.track[i]
        local = (points - pose[:3, 3]) @ pose[:3, :3]
        return local[:, :2]


def trajectory_axis(trajectory: np.ndarray, pose: np.ndarray, reach: float,
                    track: np.ndarray | None = None) -> np.ndarray | None:
    """:meth:`RoadAxes.axis` for one pose (a ride makes one :class:`RoadAxes` for all its frames).

    Parameters
    ----------
    trajectory : (T,4,4) array
        The ride's sensor-to-world poses.
    pose : (4,4) array
        The frame's pose.
    reach : float
        How far along the trajectory either way the axis runs, m.
    track : (T,3) array, optional
        The trajectory's :func:`road_track`; with it the axis has the road's course.

    Returns
    -------
    (M,2) array or None
        The axis in the frame's sensor coordinates; None where the trajectory is too short there.
    """
    return RoadAxes(trajectory, track).axis(pose, reach)


def weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    """The value at which the cumulative weight (values sorted) first reaches half the total.

    Parameters
    ----------
    values, weights : (n,) arrays
        The values and their weights.

    Returns
    -------
    float
    """
    order = np.argsort(values)
    cw = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cw, 0.5 * cw[-1])])
