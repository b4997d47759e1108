"""Per-point features of the learned classifier, independent of the sensor's ring count.

The scan is thinned to one point per ``voxel`` (the voxel's centroid); every feature is computed
for those voxels and every point takes its voxel's class, so a dense HDL-64 scan and a sparse
VLP-16 frame give the same kind of samples. Features (``feature_names``):

* eigenvalue features of a multi-scale voxel pyramid (Hackel, Wegner and Schindler 2016, "Fast
  semantic segmentation of 3D point clouds with strongly varying density"): at ``levels`` voxel
  sizes ``voxel * 2**l`` the ``knn`` nearest voxel centroids of each voxel give linearity,
  planarity, scattering, verticality (1 - |normal z|), |principal direction z|, log of the
  eigenvalue sum, and the voxel's height above and below its neighbourhood;
* height above a local ground (a ``ground_cell`` grid of lowest points, eroded over 3 x 3 and
  over a wide window), above the ground under the sensor, and above the local lowest point;
* a vertical column's height range and the point's place in it (``column_cell``);
* the step of the lowest surface (``step_cell`` grid, over 3 x 3 and 5 x 5 cells);
* horizontal range from the sensor, and intensity as its rank within the scan (so reflectance
  scales of different sensors compare); NaN where the cloud has no intensity;
* which side of the first step out from the sensor (a kerb, seen from the road the sensor rides)
  a voxel lies on, in its azimuth, and its distance to the nearest step;
* where ``track`` is on, the height above the ground profile of the strip the sensor drives along
  (x), read at the voxel's x: the road's grade, which the height above the ground under the sensor
  does not follow (leave one sequence out, far road on the 01 highway lay 0.5-1.0 m above the
  sensor's ground and was called sidewalk);
* where ``reach`` is on, the ground's connectivity from the sensor (:mod:`curbside.semantic.reach`):
  the step height, steps, detour and climb of the cheapest path from the ground under the sensor
  to the voxel's cell, and that cell's ground height above the sensor's.

The cloud must be in a frame with the sensor at the origin (range and the ground under the
sensor read it).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from ..errors import DataError
from ..params import validate

#: Bumped whenever a feature's definition changes: models stamped with another number are refused.
FEATURE_SET_VERSION = 2

_LEVEL_FEATURES = ("linearity", "planarity", "scattering", "verticality", "principal_z", "log_eigen_sum",
                   "above_neighbours", "below_neighbours")
_SCAN_FEATURES = ("height_above_ground", "height_above_wide_ground", "height_above_sensor_ground",
                  "height_above_lowest", "column_range", "below_column_top", "step_3", "step_5",
                  "range", "intensity_rank", "beyond_first_step", "distance_to_step")
#: Columns of FeatureParams.track.
TRACK_FEATURES = ("height_above_track",)
#: Columns of FeatureParams.tilt.
TILT_FEATURES = ("height_above_tilted_ground",)
STEP_HEIGHT = 0.08  # a lowest-surface step this high (over 3 x 3 step cells) is a kerb, a wall foot or an object
STEP_AZIMUTH_BINS = 360
# A spinning sensor sees the ground a few metres around itself (KITTI's nearest returns lie 2-4 m out);
# a nearest point farther than this means the scan is not in its sensor's frame.
MAX_ORIGIN_GAP = 20.0
# The features' grids span the scan's plan extent: a few stray returns kilometres out made them
# gigabytes (2 km: 3.5 GB; 5 km: out of memory). Spinning sensors reach 100-250 m.
MAX_SENSOR_RANGE = 500.0


@dataclass(frozen=True)
class FeatureParams:
    """Per-point features of the learned classifier."""

    # 0.2 m by the leave-one-sequence-out table: as good as 0.15 m (column mean 0.463 against 0.459) and faster
    voxel: float = field(default=0.2, metadata={"help": "finest voxel: one sample per voxel, m", "range": (0.02, 2.0)})
    levels: int = field(default=5, metadata={"help": "voxel pyramid levels (each twice the last's size)", "range": (1, 8)})
    knn: int = field(default=12, metadata={"help": "neighbours per voxel at each level", "range": (4, 64)})
    ground_cell: float = field(default=1.0, metadata={"help": "cell of the lowest-point ground grid, m", "range": (0.1, 10.0)})
    wide_ground_cells: int = field(default=9, metadata={"help": "window of the wide ground estimate, cells", "range": (3, 51)})
    column_cell: float = field(default=0.5, metadata={"help": "cell of the vertical column features, m", "range": (0.05, 5.0)})
    step_cell: float = field(default=0.25, metadata={"help": "cell of the lowest-surface step grid, m", "range": (0.02, 2.0)})
    # off by default: leave one sequence out (benchmarks/real_scans.py --designs rf2_noreach_smooth,rf2_reach_smooth,
    # issue 14) road IoU rose 0.762 -> 0.775 but sidewalk fell 0.429 -> 0.385 and vehicle recall 0.549 -> 0.360 (the mean
    # of the table's 10 columns 0.495 -> 0.451): flush kerbs make the sidewalk beside the sensor free to reach
    reach: bool = field(default=False, metadata={"help": "add the ground-connectivity columns (semantic.reach): the cost of "
                                                        "reaching each voxel's ground from the sensor's over height steps"})
    reach_cell: float = field(default=0.25, metadata={"help": "cell of the connectivity grid, m", "range": (0.05, 2.0)})
    reach_tolerance: float = field(default=0.02, metadata={"help": "height change between neighbouring connectivity cells "
                                                                   "that costs nothing, m", "range": (0.0, 0.5), "strict_lower": False})
    reach_step: float = field(default=0.06, metadata={"help": "a height change between neighbouring connectivity cells higher "
                                                             "than this counts as a step crossed (reach_steps), m", "range": (0.0, 2.0)})
    reach_max_range: float = field(default=40.0, metadata={"help": "the connectivity grid's points and queries lie within this "
                                                                  "of the sensor in plan (farther: unreached), m", "range": (1.0, 500.0)})
    reach_fill: float = field(default=1.0, metadata={"help": "an empty connectivity cell within this of an occupied one takes "
                                                            "its height (the gaps between a sensor's rings), m",
                                                    "range": (0.0, 10.0), "strict_lower": False})
    # the paths start under the sensor, which drives along x: a strip of the road it rides
    reach_source_half_width: float = field(default=1.0, metadata={"help": "the connectivity paths start from a strip "
                                                                          "this far either side of the sensor's x axis, m",
                                                                  "range": (0.05, 20.0)})
    reach_source_reach: float = field(default=8.0, metadata={"help": "that strip's reach ahead of and behind the sensor, m",
                                                             "range": (0.1, 100.0)})
    reach_source_tolerance: float = field(default=0.05, metadata={"help": "a strip cell starts a path when its lowest height "
                                                                          "is within this of the strip's median, m",
                                                                  "range": (0.0, 1.0)})

    # on by default since session 19: leave one sequence out it raised road IoU 0.757 -> 0.779, sidewalk
    # 0.481 -> 0.488 and the ten-column mean 0.544 -> 0.550 (benchmarks/real_scans.py --designs rf2_sim_track_smooth)
    track: bool = field(default=True, metadata={"help": "add the height above the ground profile of the sensor's driving "
                                                        "strip (along x), which follows the road's grade"})
    track_half_width: float = field(default=2.0, metadata={"help": "the driving strip reaches this far either side of the "
                                                                   "sensor's x axis, m", "range": (0.2, 20.0)})
    track_bin: float = field(default=2.0, metadata={"help": "length of the strip's profile bins along x, m", "range": (0.2, 50.0)})
    track_min_voxels: int = field(default=3, metadata={"help": "fewest strip voxels a profile bin needs (fewer: the bin is "
                                                               "left out of the profile)", "range": (1, 1000)})
    # off: aimed at 00, where the sidewalk within 10 m that is called road lies 0.07-0.17 m below the ground under the
    # sensor (the scan tilts across the road); leave one sequence out (benchmarks/real_scans.py --designs
    # rf2_sim_tilt_smooth, session 20) it lowered road IoU 0.779 -> 0.769, sidewalk 0.488 -> 0.477 (00's 0.636 -> 0.607)
    # and the ten-column mean 0.550 -> 0.530
    tilt: bool = field(default=False, metadata={"help": "add the height above a plane fitted to the local ground round the "
                                                       "sensor (its tilt across and along the road included)"})
    tilt_radius: float = field(default=10.0, metadata={"help": "the plane is fitted to the voxels this near the sensor in "
                                                               "plan, m", "range": (1.0, 100.0)})
    tilt_tolerance: float = field(default=0.08, metadata={"help": "a voxel's local ground this far off the plane is left out "
                                                                  "of the next fit (a kerb, a raised sidewalk), m",
                                                          "range": (0.005, 1.0)})
    tilt_fits: int = field(default=3, metadata={"help": "least-squares fits of the plane, each to the voxels near the last",
                                                "range": (1, 20)})
    tilt_min_voxels: int = field(default=10, metadata={"help": "fewest near voxels within tilt_tolerance of the plane a "
                                                              "fit needs (fewer: the plane is kept as it is)",
                                                      "range": (3, 1_000_000)})

    def __post_init__(self):
        validate(self)


def feature_names(params: FeatureParams = FeatureParams()) -> tuple[str, ...]:
    """Names of the feature columns for ``params``, in order.

    Parameters
    ----------
    params : FeatureParams, optional
        The feature settings.

    Returns
    -------
    tuple of str
    """
    from .reach import REACH_FEATURES

    levels = tuple(f"{name}_{params.voxel * 2 ** lv:g}m" for lv in range(params.levels) for name in _LEVEL_FEATURES)
    return (levels + _SCAN_FEATURES + (TRACK_FEATURES if params.track else ()) + (TILT_FEATURES if params.tilt else ())
            + (REACH_FEATURES if params.reach else ()))


@dataclass
class VoxelFeatures:
    """``X`` (n_voxels, F) features; ``point_voxel`` maps every input point to its voxel row;
    ``height_above_ground`` per voxel (the output's tree/bush split reads it); ``centroids``
    (n_voxels, 3) the voxels' centroids (the second stage's context reads them); ``neighbours``
    (n_voxels, k) each voxel's nearest other voxels, nearest first, where asked for (the
    smoothing's graph: the finest level's neighbour search gives it at no extra search)."""

    X: np.ndarray
    point_voxel: np.ndarray
    names: tuple[str, ...]
    height_above_ground: np.ndarray
    centroids: np.ndarray
    neighbours: np.ndarray | None = None


def voxelise(xyz: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray]:
    """(centroids (m,3), inverse (n,)): one centroid per occupied ``size`` voxel, and each point's voxel.

    Parameters
    ----------
    xyz : (n, 3) array
        The points.
    size : float
        Voxel side, m.

    Returns
    -------
    centroids : (m, 3) float64 array
    inverse : (n,) int array
        Each point's row of ``centroids``.
    """
    cells = np.floor((xyz - xyz.min(axis=0)) / size).astype(np.int64)
    dims = cells.max(axis=0) + 1
    keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    _, inverse = np.unique(keys, return_inverse=True)
    inverse = inverse.ravel()
    counts = np.bincount(inverse).astype(np.float64)
    centroids = np.stack([np.bincount(inverse, weights=xyz[:, k]) for k in range(3)], axis=1) / counts[:, None]
    return centroids, inverse


def nearest(points: np.ndarray, k: int, workers: int = 2) -> np.ndarray:
    """(m, min(k, m)) indices of each point's ``k`` nearest points, nearest first (itself first).

    Parameters
    ----------
    points : (m, 3) array
        The points.
    k : int
        Neighbours per point, itself included.
    workers : int, optional
        Threads of the search.

    Returns
    -------
    (m, min(k, m)) int array
    """
    k = min(k, len(points))
    _, idx = cKDTree(points).query(points, k=k, workers=workers)
    return idx.reshape(len(points), k)


def eigen_features(points: np.ndarray, knn: int, workers: int = 2, idx=None) -> np.ndarray:
    """(m, 8) eigenvalue features of each point's ``knn`` nearest points (itself included).

    Parameters
    ----------
    points : (m, 3) array
        The points (voxel centroids).
    knn : int
        Neighbours per point, itself included.
    workers : int, optional
        Threads of the neighbour search.
    idx : (m, >= knn) int array, optional
        Those neighbours, nearest first, where already searched; None: searched here.

    Returns
    -------
    (m, 8) array
    """
    from ._kernels import neighbourhood_features  # numba: compiled (and cached) on first use

    idx = nearest(points, knn, workers) if idx is None else idx[:, :min(knn, len(points))]
    return neighbourhood_features(points, idx, workers)


def plan_grid(xy: np.ndarray, cell: float) -> tuple[np.ndarray, tuple[int, int]]:
    """(flat cell index of each point, grid shape) of a ``cell`` plan grid over ``xy`` (the features'
    ground and column grids, the context's BEV windows).

    Parameters
    ----------
    xy : (n, 2) array
        Plan coordinates.
    cell : float
        Cell side, m.

    Returns
    -------
    flat : (n,) int64 array
        Each point's cell, row-major.
    shape : tuple of int
        (rows, columns) of the grid, which spans ``xy``'s extent.
    """
    ij = np.floor((xy - xy.min(axis=0)) / cell).astype(np.int64)
    shape = (int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1)
    return ij[:, 0] * shape[1] + ij[:, 1], shape


def _cell_min(flat: np.ndarray, shape, z: np.ndarray) -> np.ndarray:
    grid = np.full(shape[0] * shape[1], np.inf)
    np.minimum.at(grid, flat, z)
    return grid.reshape(shape)


def _cell_max(flat: np.ndarray, shape, z: np.ndarray) -> np.ndarray:
    grid = np.full(shape[0] * shape[1], -np.inf)
    np.maximum.at(grid, flat, z)
    return grid.reshape(shape)


def scan_features(xyz: np.ndarray, intensity, params: FeatureParams) -> np.ndarray:
    """(m, 12) ground, column, step, range, intensity and kerb-side features of the voxel centroids ``xyz``.

    Parameters
    ----------
    xyz : (m, 3) array
        Voxel centroids, sensor at the origin.
    intensity : (m,) array or None
        Each voxel's mean intensity; None: the intensity column is NaN.
    params : FeatureParams
        The grids' cells.

    Returns
    -------
    (m, 12) float64 array
        In ``_SCAN_FEATURES`` order.
    """
    from ._kernels import window_range  # numba: compiled (and cached) on first use

    z = xyz[:, 2]
    flat, shape = plan_grid(xyz[:, :2], params.ground_cell)
    lowest = _cell_min(flat, shape, z)
    ground = ndimage.minimum_filter(lowest, size=3, mode="nearest").ravel()
    wide = ndimage.minimum_filter(lowest, size=params.wide_ground_cells, mode="nearest").ravel()
    near = np.hypot(xyz[:, 0], xyz[:, 1]) < 5.0
    # The ground under the sensor: the median local ground of the voxels within 5 m of it.
    sensor_ground = float(np.median(ground[flat[near]])) if near.sum() >= 10 else float(np.min(ground))
    cflat, cshape = plan_grid(xyz[:, :2], params.column_cell)
    ctop, cbottom = _cell_max(cflat, cshape, z).ravel(), _cell_min(cflat, cshape, z).ravel()
    sflat, sshape = plan_grid(xyz[:, :2], params.step_cell)
    smin = _cell_min(sflat, sshape, z)
    # highest minus lowest non-empty step cell over 3 x 3 and 5 x 5 cells (edges repeated)
    steps = [window_range(smin, sflat, size) for size in (3, 5)]
    beyond, distance = _step_context(xyz, steps[0], smin, sshape, sflat, params.step_cell)
    if intensity is None:
        rank = np.full(len(z), np.nan)
    else:
        rank = np.empty(len(z))  # each voxel's place in the stable order (the order's inverse)
        rank[np.argsort(intensity, kind="stable")] = np.arange(len(z))
        rank /= max(len(z) - 1, 1)
    return np.stack([z - ground[flat], z - wide[flat], z - sensor_ground, z - lowest.ravel()[flat],
                     ctop[cflat] - cbottom[cflat], ctop[cflat] - z, steps[0], steps[1],
                     np.hypot(xyz[:, 0], xyz[:, 1]), rank, beyond, distance], axis=1)


def _step_context(xyz, step, smin, sshape, sflat, cell) -> tuple[np.ndarray, np.ndarray]:
    """Per voxel: range beyond the first step seen from the sensor in its azimuth (negative on the
    sensor's side of it, NaN where its azimuth has no step), and distance to the nearest step cell, m.

    The sensor rides the road: the kerb is the first step out from it, so these say which side of
    a kerb a voxel lies on, from the lowest surface alone (no ring count enters)."""
    rng = np.hypot(xyz[:, 0], xyz[:, 1])
    az = ((np.arctan2(xyz[:, 1], xyz[:, 0]) + np.pi) / (2 * np.pi) * STEP_AZIMUTH_BINS).astype(np.int64) % STEP_AZIMUTH_BINS
    is_step = (step > STEP_HEIGHT) & (rng > 1.5)
    first = np.full(STEP_AZIMUTH_BINS, np.inf)
    np.minimum.at(first, az[is_step], rng[is_step])
    # over 3 degrees: a bin narrower than a voxel at the kerb's range may hold none of its voxels
    first = ndimage.minimum_filter1d(first, size=3, mode="wrap")
    beyond = rng - first[az]
    beyond[~np.isfinite(beyond)] = np.nan
    step_cells = np.zeros(sshape[0] * sshape[1], dtype=bool)
    step_cells[sflat[is_step]] = True
    if step_cells.any():
        distance = ndimage.distance_transform_edt(~step_cells.reshape(sshape)).ravel()[sflat] * cell
    else:
        distance = np.full(len(xyz), np.nan)
    return beyond, distance


def track_features(xyz: np.ndarray, ground: np.ndarray, params: FeatureParams) -> np.ndarray:
    """(m, 1) height of each voxel above the ground profile of the sensor's driving strip at its x.

    The profile is the median local ground of the voxels within ``track_half_width`` of the x
    axis (the sensor drives along x) in each ``track_bin`` along x, linearly interpolated between
    bins and held constant beyond the first and last; where no bin has ``track_min_voxels`` voxels, the
    median local ground of the whole strip (or of the scan).

    Parameters
    ----------
    xyz : (m, 3) array
        Voxel centroids, sensor at the origin.
    ground : (m,) array
        Each voxel's local ground height (its z minus its height above ground).
    params : FeatureParams
        ``track_half_width``, ``track_bin`` and ``track_min_voxels``.

    Returns
    -------
    (m, 1) float64 array
    """
    strip = np.abs(xyz[:, 1]) < params.track_half_width
    bins = np.floor(xyz[strip, 0] / params.track_bin).astype(np.int64)
    order = np.argsort(bins, kind="stable")
    keys, starts, counts = np.unique(bins[order], return_index=True, return_counts=True)
    heights = ground[strip][order]
    keep = counts >= params.track_min_voxels
    centres = (keys[keep] + 0.5) * params.track_bin
    profile = np.array([np.median(heights[a:a + n]) for a, n in zip(starts[keep], counts[keep])])
    if len(profile) == 0:
        level = float(np.median(heights if len(heights) else ground))
        return (xyz[:, 2] - level)[:, None]
    return (xyz[:, 2] - np.interp(xyz[:, 0], centres, profile))[:, None]


def tilt_features(xyz: np.ndarray, ground: np.ndarray, params: FeatureParams) -> np.ndarray:
    """(m, 1) height of each voxel above a plane fitted to the local ground round the sensor.

    The plane starts flat at the median local ground of the voxels within ``tilt_radius`` of the
    sensor in plan; each of ``tilt_fits`` least-squares fits then takes the voxels whose local ground
    lies within ``tilt_tolerance`` of the last plane (so a raised sidewalk or a kerb top does not
    tilt it). With fewer than ``tilt_min_voxels`` such voxels the plane is kept as it is (flat, if
    the first fit has too few).

    Parameters
    ----------
    xyz : (m, 3) array
        Voxel centroids, sensor at the origin.
    ground : (m,) array
        Each voxel's local ground height (its z minus its height above ground).
    params : FeatureParams
        ``tilt_radius``, ``tilt_tolerance``, ``tilt_fits`` and ``tilt_min_voxels``.

    Returns
    -------
    (m, 1) float64 array
    """
    near = np.hypot(xyz[:, 0], xyz[:, 1]) < params.tilt_radius
    if not near.any():
        near = np.ones(len(xyz), dtype=bool)
    A = np.column_stack([np.ones(int(near.sum())), xyz[near, 0], xyz[near, 1]])
    b = ground[near]
    coef = np.array([float(np.median(b)), 0.0, 0.0])
    for _ in range(params.tilt_fits):
        keep = np.abs(b - A @ coef) < params.tilt_tolerance
        if keep.sum() < params.tilt_min_voxels:
            break
        coef = np.linalg.lstsq(A[keep], b[keep], rcond=None)[0]
    return (xyz[:, 2] - (coef[0] + coef[1] * xyz[:, 0] + coef[2] * xyz[:, 1]))[:, None]


def check_sensor_origin(xyz: np.ndarray) -> None:
    """DataError unless the sensor origin (0, 0) lies inside the scan's plan footprint, within
    MAX_ORIGIN_GAP of its nearest point: range, kerb side and the ground under the sensor read it; and
    unless every point lies within MAX_SENSOR_RANGE of it in plan (the grids span the scan's extent).

    Parameters
    ----------
    xyz : (n, 3) array
        The scan.

    Raises
    ------
    DataError
        Naming the scan's extent and the fix (give the scan in its sensor's frame, or drop the far returns).
    """
    if len(xyz) == 0:
        raise DataError("the scan holds no points; give a frame with points")
    x, y = xyz[:, 0], xyz[:, 1]  # column by column: a reduction over axis 0 of (n, 2) is several times slower
    lo, hi = np.array([x.min(), y.min()]), np.array([x.max(), y.max()])
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        raise DataError("the scan holds NaN or infinite coordinates; drop those points first")
    gap = float(np.sqrt(np.min(x * x + y * y)))
    if gap > MAX_ORIGIN_GAP or np.any(lo > 0) or np.any(hi < 0):
        raise DataError(f"the sensor origin (0, 0, 0) is not inside the scan (x {lo[0]:.1f}..{hi[0]:.1f} m, "
                        f"y {lo[1]:.1f}..{hi[1]:.1f} m, nearest point {gap:.1f} m from it); the learned classifier "
                        "needs the scan in its sensor's frame: give the frame before a pose moved it (e.g. a KITTI "
                        "velodyne .bin) or subtract the sensor's position")
    reach = float(max(-lo.min(), hi.max()))
    if reach > MAX_SENSOR_RANGE:
        raise DataError(f"the scan has points {reach:.0f} m from the sensor (x {lo[0]:.0f}..{hi[0]:.0f} m, "
                        f"y {lo[1]:.0f}..{hi[1]:.0f} m); the learned classifier reads one sensor frame, whose "
                        f"returns lie within {MAX_SENSOR_RANGE:.0f} m: drop the stray far returns first")


def compute_features(xyz, intensity=None, params: FeatureParams = FeatureParams(), workers: int = 2,
                     neighbours: int = 0) -> VoxelFeatures:
    """Features of every ``params.voxel`` voxel of a scan (sensor at the origin).

    Parameters
    ----------
    xyz : (n, 3) coordinates in the sensor frame.
    intensity : (n,) intensity or reflectance, any scale, or None.
    params : feature settings.
    workers : threads of the neighbour search.
    neighbours : also return each voxel's this many nearest other voxels (``VoxelFeatures.neighbours``;
        0: none), from the finest level's neighbour search.

    Returns
    -------
    VoxelFeatures with one row per voxel and each point's voxel.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[1] != 3 or len(xyz) < params.knn:
        raise DataError(f"the learned classifier needs at least {params.knn} points (x, y, z); got shape {xyz.shape}")
    if not np.isfinite(xyz).all():
        raise DataError("the cloud has NaN or infinite coordinates; drop those points first")
    check_sensor_origin(xyz)
    base, point_voxel = voxelise(xyz, params.voxel)
    vox_intensity = None
    if intensity is not None:
        intensity = np.asarray(intensity, dtype=np.float64)
        vox_intensity = np.bincount(point_voxel, weights=intensity) / np.bincount(point_voxel)
    names = feature_names(params)
    X = np.empty((len(base), len(names)), dtype=np.float32)  # each column rounded once from float64
    width = len(_LEVEL_FEATURES)
    for level in range(params.levels):
        cols = slice(level * width, (level + 1) * width)
        if level == 0:
            # one search serves the features (knn, the voxel itself first) and the graph asked for
            idx = nearest(base, max(params.knn, neighbours + 1), workers)
            X[:, cols] = eigen_features(base, params.knn, workers, idx)
            graph = np.ascontiguousarray(idx[:, 1:neighbours + 1]) if neighbours else None
            continue
        coarse, parent = voxelise(base, params.voxel * 2 ** level)
        X[:, cols] = eigen_features(coarse, params.knn, workers)[parent]
    scan = scan_features(base, vox_intensity, params)
    col = params.levels * width + len(_SCAN_FEATURES)
    X[:, col - len(_SCAN_FEATURES):col] = scan
    if params.track:
        X[:, col:col + len(TRACK_FEATURES)] = track_features(base, base[:, 2] - scan[:, 0], params)
        col += len(TRACK_FEATURES)
    if params.tilt:
        X[:, col:col + len(TILT_FEATURES)] = tilt_features(base, base[:, 2] - scan[:, 0], params)
        col += len(TILT_FEATURES)
    if params.reach:
        from .reach import reach_features

        X[:, col:] = reach_features(xyz, base, params)
    return VoxelFeatures(X, point_voxel, names, scan[:, 0], base, graph)
