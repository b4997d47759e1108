"""Object segmentation: ground removal, plan-view rasterisation, connected cells -> objects.

The method of Song et al., "Classifying 3D objects in LiDAR point clouds with a back-propagation
neural network" (seed 001): ground points are removed by a height-histogram threshold, the rest
are projected onto the ground plane, rasterised into square cells, and 8-connected cells form
objects, mapped back to the 3D points as instance ids.

Beyond the paper (``split=True``, the default), each cell is cut into vertical layers at empty
height gaps and two neighbouring (cell, layer) nodes join only if their height intervals meet and
their tops are of similar height. That separates objects that touch in plan but not in profile
(a pedestrian beside a pole, a car under a crown, a bush beside a trunk). Small fragments the rule
cuts off are merged back into the neighbour they touch most. Long planar walls are then peeled
off their component so a facade does not swallow a tree or pole in front of it.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from .. import params as _params
from ..errors import DataError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SegmentParams:
    """Raster object segmentation (Song et al., BPNN object classification paper)."""

    ground_method: str = field(default="tiles", metadata={
        "help": "ground removal: 'tiles' (this paper's height-histogram threshold per plan tile, built in) or any "
                "curbside.ground method ('csf', 'histogram', ...)"})
    cell_size: float = field(default=0.2, metadata={"help": "plan raster cell size, m", "range": (0, 5.0)})
    min_points: int = field(default=10, metadata={"help": "objects with fewer points are dropped (instance 0)", "range": (1, None)})
    ground_tile: float = field(default=4.0, metadata={"help": "tile size of the height-histogram ground threshold, m", "range": (0, None)})
    ground_bin: float = field(default=0.1, metadata={"help": "height-histogram bin, m", "range": (0, None)})
    ground_tolerance: float = field(default=0.25, metadata={"help": "points less than this above the ground surface are ground, m", "range": (0, None)})
    max_height: float = field(default=40.0, metadata={"help": "points higher above ground are not objects (wires, noise), m", "range": (0, None)})
    split: bool = field(default=True, metadata={"help": "split objects that touch in plan by their height profile and peel walls (beyond the paper)"})
    layer_gap: float = field(default=1.2, metadata={"help": "an empty height gap this tall cuts a cell into layers, m", "range": (0, None)})
    height_jump: float = field(default=1.0, metadata={"help": "neighbouring cells whose tops differ by more than this ...", "range": (0, None)})
    height_jump_ratio: float = field(default=0.35, metadata={"help": "... and by more than this fraction of the taller top are not joined", "range": (0, 1.0)})
    min_fragment_points: int = field(default=40, metadata={"help": "pieces cut off with fewer points merge into their neighbour", "range": (0, None)})
    wall_min_length: float = field(default=6.0, metadata={"help": "a straight vertical run this long in plan is a wall to peel, m (0: no wall peeling)",
                                                          "range": (0, None), "strict_lower": False})
    wall_thickness: float = field(default=0.6, metadata={"help": "plan thickness of a peeled wall, m", "range": (0, None)})

    def __post_init__(self):
        _params.validate(self)


@dataclass
class Segmentation:
    """Per-point result: ``instance`` 1..n_objects (0 = ground or dropped), ground mask, height above ground."""

    instance: np.ndarray
    ground: np.ndarray
    height_above_ground: np.ndarray
    n_objects: int
    params: SegmentParams

    def object_sizes(self) -> np.ndarray:
        """Points per object, index 0 = object 1."""
        return np.bincount(self.instance, minlength=self.n_objects + 1)[1:]


def segment_objects(cloud_or_xyz, params: SegmentParams | None = None, ground_mask=None,
                    anchor=None) -> Segmentation:
    """Segment a cloud (or an (N,3) array) into objects.

    ``ground_mask`` (N,) bool, when given, replaces the histogram ground filter (e.g. the result of
    any ``curbside.ground`` filter); the height above ground is then interpolated from those points.

    ``anchor`` (x, y), when given, is a corner every raster (ground tiles, plan cells) is laid from,
    and each wall component draws its own seeded RANSAC samples: a tile of a larger scene given the
    scene's anchor then cuts the same cells and finds the same objects as the whole scene (the tile
    engine's objects stage).  None: the rasters start at the data's minimum corner, as in the paper.

    Parameters
    ----------
    cloud_or_xyz : Cloud or array (N, 3)
        The scene; a cloud with a CRS must be in a projected one (metres). No NaN coordinates.
    params : SegmentParams, optional
        The segmentation's parameters.
    ground_mask : array of bool (N,), optional
        Ground points (see above).
    anchor : (x, y), optional
        The rasters' corner (see above).

    Returns
    -------
    Segmentation
        Object id per point, ground mask, height above ground and the parameters used.
    """
    params = params or SegmentParams()
    if getattr(cloud_or_xyz, "crs", None) is not None:
        from ..crs import require_projected

        require_projected(cloud_or_xyz, "object segmentation")  # cells and heights are in metres
    xyz = getattr(cloud_or_xyz, "xyz", cloud_or_xyz)
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise DataError(f"segmentation needs (N, 3) coordinates; got shape {xyz.shape}")
    n = len(xyz)
    if n and not np.isfinite(xyz).all():
        bad = int((~np.isfinite(xyz).all(axis=1)).sum())
        raise DataError(f"{bad} of {n} points have NaN or infinite coordinates; remove them before segmentation")
    instance = np.zeros(n, dtype=np.int32)
    if n == 0:
        return Segmentation(instance, np.zeros(0, bool), np.zeros(0), 0, params)

    if ground_mask is None and params.ground_method != "tiles":
        from ..ground import classify_ground

        ground_mask = classify_ground(xyz, method=params.ground_method, require_ground=False).mask
    if ground_mask is None:
        ground_z = _histogram_ground_height(xyz, params.ground_tile, params.ground_bin, anchor=anchor)
    else:
        ground_mask = np.asarray(ground_mask, dtype=bool)
        if ground_mask.shape != (n,):
            raise DataError(f"ground_mask has shape {ground_mask.shape}; expected ({n},)")
        ground_z = _ground_height_from_points(xyz, ground_mask, params.ground_tile, anchor=anchor)
    hag = xyz[:, 2] - ground_z
    ground = hag <= params.ground_tolerance if ground_mask is None else ground_mask | (hag <= params.ground_tolerance * 0.5)
    candidate = ~ground & (hag <= params.max_height)
    idx = np.flatnonzero(candidate)
    if len(idx) == 0:
        log.info("no non-ground points: no objects")
        return Segmentation(instance, ground, hag, 0, params)

    if params.split:
        labels = _segment_layered(xyz[idx], hag[idx], params, anchor=anchor)
    else:
        labels = _segment_paper(xyz[idx], params.cell_size, anchor=anchor)

    # Drop small objects, renumber 1..K in order of first appearance (deterministic).
    counts = np.bincount(labels)
    keep = counts >= params.min_points
    new_id = np.zeros(len(counts), dtype=np.int32)
    new_id[keep] = np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
    instance[idx] = new_id[labels]
    return Segmentation(instance, ground, hag, int(keep.sum()), params)


def _grid(xy: np.ndarray, step: float, anchor=None):
    """(cell indices from the raster's first cell, that cell's lower corner) of ``xy`` on a grid of ``step``.

    Without ``anchor`` the raster starts at the points' minimum corner; with it, on the grid through
    ``anchor``, at its cell holding that minimum: indices are counted from ``anchor`` and shifted by
    whole cells, so a point gets the same cell (and the same fractional position in it) whatever
    other points the raster holds."""
    if anchor is None:
        origin = xy.min(axis=0)
        return np.floor((xy - origin) / step).astype(np.int64), origin, None
    anchor = np.asarray(anchor, dtype=np.float64)[:2]
    first = np.floor((xy.min(axis=0) - anchor) / step).astype(np.int64)
    return np.floor((xy - anchor) / step).astype(np.int64) - first, anchor + first * step, (anchor, first)


def _grid_coords(xy: np.ndarray, step: float, origin, pinned) -> np.ndarray:
    """(2, N) raster coordinates of cell centres (``map_coordinates``) of ``xy`` on :func:`_grid`'s raster."""
    if pinned is None:
        return ((xy - origin) / step - 0.5).T
    anchor, first = pinned
    return ((xy - anchor) / step - first - 0.5).T


# -- ground: the paper's height-histogram threshold -----------------------------------------------
def _histogram_ground_height(xyz: np.ndarray, tile: float, bin_size: float, min_fraction: float = 0.2,
                             n_bins: int = 120, anchor=None) -> np.ndarray:
    """Ground height under every point: per plan tile, the lowest well-populated height-histogram bin.

    A tile that holds no ground (a car roof, a facade) gives a bump above its neighbours; a grey
    median over the tile raster removes such bumps before the heights are interpolated.
    """
    from scipy import ndimage

    z = xyz[:, 2]
    ij, origin, pinned = _grid(xyz[:, :2], tile, anchor)
    nx, ny = int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1
    tile_id = ij[:, 0] * ny + ij[:, 1]
    n_tiles = nx * ny
    tile_min = np.full(n_tiles, np.inf)
    np.minimum.at(tile_min, tile_id, z)
    b = np.minimum(((z - tile_min[tile_id]) / bin_size).astype(np.int64), n_bins - 1)
    flat = tile_id * n_bins + b
    counts = np.bincount(flat, minlength=n_tiles * n_bins).reshape(n_tiles, n_bins)
    zsum = np.bincount(flat, weights=z, minlength=n_tiles * n_bins).reshape(n_tiles, n_bins)
    total = counts.sum(axis=1)
    need = np.maximum(3, min_fraction * counts.max(axis=1))
    significant = counts >= need[:, None]
    first = significant.argmax(axis=1)
    rows = np.arange(n_tiles)
    nxt = np.minimum(first + 1, n_bins - 1)
    c = counts[rows, first] + np.where(nxt != first, counts[rows, nxt], 0)
    s = zsum[rows, first] + np.where(nxt != first, zsum[rows, nxt], 0)
    height = np.where((total >= 3) & (c > 0), s / np.maximum(c, 1), np.nan).reshape(nx, ny)
    height = _fill_nearest(height)
    # A median keeps a slope (an opening would cut the upper edge of a ramp).
    reference = ndimage.median_filter(height, size=(3, 3), mode="nearest")
    height = np.where(height - reference > 0.3, reference, height)
    coords = _grid_coords(xyz[:, :2], tile, origin, pinned)
    first_guess = ndimage.map_coordinates(height, coords, order=1, mode="nearest")
    # The lowest bins sit below a tile's centre on a slope: re-centre on the points near the guess.
    near = np.abs(z - first_guess) <= 2 * bin_size
    return _ground_height_from_points(xyz, near, tile, anchor=anchor)


def _ground_height_from_points(xyz: np.ndarray, ground: np.ndarray, tile: float, anchor=None) -> np.ndarray:
    """Ground height under every point from given ground points: tile medians, interpolated."""
    from scipy import ndimage

    if not ground.any():
        return np.full(len(xyz), xyz[:, 2].min())
    ij, origin, pinned = _grid(xyz[:, :2], tile, anchor)
    nx, ny = int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1
    tid = (ij[:, 0] * ny + ij[:, 1])[ground]
    s = np.bincount(tid, weights=xyz[ground, 2], minlength=nx * ny)
    c = np.bincount(tid, minlength=nx * ny)
    height = np.where(c > 0, s / np.maximum(c, 1), np.nan).reshape(nx, ny)
    height = _fill_nearest(height)
    return ndimage.map_coordinates(height, _grid_coords(xyz[:, :2], tile, origin, pinned), order=1, mode="nearest")


def _fill_nearest(grid: np.ndarray) -> np.ndarray:
    from scipy import ndimage

    missing = np.isnan(grid)
    if not missing.any():
        return grid
    if missing.all():
        return np.zeros_like(grid)
    _, (ii, jj) = ndimage.distance_transform_edt(missing, return_indices=True)
    return grid[ii, jj]


# -- the paper's segmentation: connected occupied cells ------------------------------------------
def _segment_paper(xyz: np.ndarray, cell: float, anchor=None) -> np.ndarray:
    """Component label (0..K-1) of every point: 8-connected occupied plan cells (scipy.ndimage.label)."""
    from scipy import ndimage

    ij = _grid(xyz[:, :2], cell, anchor)[0]
    shape = tuple(int(v) + 1 for v in ij.max(axis=0))
    occupied = np.zeros(shape, dtype=bool)
    occupied[ij[:, 0], ij[:, 1]] = True
    labels, _ = ndimage.label(occupied, structure=np.ones((3, 3), dtype=bool))
    return labels[ij[:, 0], ij[:, 1]].astype(np.int64) - 1


# -- curbside's segmentation: layered cells, joined by height profile ----------------------------
_OFFSETS = ((1, 0), (0, 1), (1, 1), (1, -1))


def _segment_layered(xyz: np.ndarray, hag: np.ndarray, p: SegmentParams, anchor=None) -> np.ndarray:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    cell = p.cell_size
    ij = _grid(xyz[:, :2], cell, anchor)[0]
    ny = int(ij[:, 1].max()) + 3  # a margin column so (j - 1) never wraps into another row
    ij[:, 1] += 1
    key = ij[:, 0] * ny + ij[:, 1]
    order = np.lexsort((hag, key))
    ks, hs = key[order], hag[order]
    same_cell = ks[1:] == ks[:-1]
    new_node = np.r_[True, ~same_cell | (np.diff(hs) > p.layer_gap)]
    node_sorted = np.cumsum(new_node) - 1
    starts = np.flatnonzero(new_node)
    node_cell = ks[starts]
    node_lo = hs[starts]
    node_hi = np.maximum.reduceat(hs, starts)
    node_n = np.diff(np.r_[starts, len(hs)])
    n_nodes = len(starts)

    # Cells -> their nodes (nodes are sorted by cell, so a cell's nodes are contiguous).
    cell_start = np.flatnonzero(np.r_[True, node_cell[1:] != node_cell[:-1]])
    cell_keys = node_cell[cell_start]
    cell_count = np.diff(np.r_[cell_start, n_nodes])
    max_layers = int(cell_count.max())

    src_all, dst_all = [], []
    for di, dj in _OFFSETS:
        target = node_cell + di * ny + dj
        pos = np.minimum(np.searchsorted(cell_keys, target), len(cell_keys) - 1)
        found = cell_keys[pos] == target
        a_base = np.flatnonzero(found)
        for k in range(max_layers):
            ok = cell_count[pos[a_base]] > k
            a = a_base[ok]
            src_all.append(a)
            dst_all.append(cell_start[pos[a]] + k)
    src = np.concatenate(src_all)
    dst = np.concatenate(dst_all)

    gap = np.maximum(node_lo[src], node_lo[dst]) - np.minimum(node_hi[src], node_hi[dst])
    top = np.maximum(node_hi[src], node_hi[dst])
    jump = np.abs(node_hi[src] - node_hi[dst])
    join = (gap <= p.layer_gap) & (jump <= np.maximum(p.height_jump, p.height_jump_ratio * top))

    line = np.full(n_nodes, -1, dtype=np.int64)
    line_top = np.zeros(1)
    if p.wall_min_length > 0:
        # Walls first: their nodes join each other whatever their profile (windows, steps in the
        # roof line) and never join what stands in front of them.
        _, plain = connected_components(
            coo_matrix((np.ones(len(src)), (src, dst)), shape=(n_nodes, n_nodes)), directed=False)
        line, line_top = _find_walls(plain, node_cell, node_n, node_hi, ny, cell, p, own_draws=anchor is not None)
    on_line = line >= 0
    # A node far above its wall's top holds a crown or lamp head as well: it stays with that object.
    wall = on_line & (node_hi <= line_top[line] + max(p.height_jump, 0.3))
    join = np.where(wall[src] | wall[dst], wall[src] & wall[dst] & (gap <= p.layer_gap), join)

    graph = coo_matrix((np.ones(int(join.sum())), (src[join], dst[join])), shape=(n_nodes, n_nodes))
    _, comp = connected_components(graph, directed=False)
    comp = _merge_fragments(comp, node_n, src, dst, p.min_fragment_points)
    base = int(comp.max()) + 1
    comp[wall] = base + line[wall]  # one wall, one object, even across a gap a crown hides

    labels = np.empty(len(xyz), dtype=np.int64)
    labels[order] = comp[node_sorted]
    if on_line.any():
        # Points of a wall cell shared with a crown: up to the wall's top they are wall.
        pl = line[node_sorted]
        shared = pl >= 0
        shared[shared] = hs[shared] <= line_top[pl[shared]] + 0.3
        labels[order[shared]] = base + pl[shared]
    return np.unique(labels, return_inverse=True)[1]


def _merge_fragments(comp: np.ndarray, node_n: np.ndarray, src: np.ndarray, dst: np.ndarray,
                     min_points: int, passes: int = 3) -> np.ndarray:
    """Merge components with fewer than ``min_points`` into the touching component they share most edges with."""
    comp = comp.copy()
    src, dst = np.r_[src, dst], np.r_[dst, src]  # neighbour edges are stored one way
    for _ in range(passes):
        size = np.bincount(comp, weights=node_n)
        ca, cb = comp[src], comp[dst]
        small_a = (size[ca] < min_points) & (ca != cb) & ((size[cb] > size[ca]) | ((size[cb] == size[ca]) & (cb > ca)))
        if not small_a.any():
            break
        a, b = ca[small_a], cb[small_a]
        # Symmetric edges appear once per direction; count (small, big) pairs and keep the best per small.
        pair, count = np.unique(a * (comp.max() + 1) + b, return_counts=True)
        pa, pb = pair // (comp.max() + 1), pair % (comp.max() + 1)
        best = np.lexsort((-size[pb], -count, pa))
        first = np.r_[True, pa[best][1:] != pa[best][:-1]]
        target = np.arange(len(size))
        target[pa[best][first]] = pb[best][first]
        # Resolve chains a -> b -> c once per pass (b may itself be merging).
        target = target[target]
        comp = target[comp]
    return comp


def _find_walls(comp: np.ndarray, node_cell: np.ndarray, node_n: np.ndarray, node_hi: np.ndarray, ny: int,
                cell: float, p: SegmentParams, max_walls: int = 4, own_draws: bool = False):
    """Wall line of every node (-1 = none) and each line's top height: long straight vertical runs.

    ``own_draws``: each component's RANSAC starts from seed 0 (its walls then do not depend on the
    other components of the scene, as a tile of it must not); otherwise one stream runs through them."""
    line = np.full(len(comp), -1, dtype=np.int64)
    tops: list[float] = []
    ci = (node_cell // ny).astype(np.float64) * cell
    cj = (node_cell % ny).astype(np.float64) * cell
    size = np.bincount(comp, weights=node_n)
    lo_i, hi_i = _group_extent(ci, comp, len(size))
    lo_j, hi_j = _group_extent(cj, comp, len(size))
    span = np.hypot(hi_i - lo_i, hi_j - lo_j)
    big = np.flatnonzero((span >= p.wall_min_length) & (size >= 2 * p.min_fragment_points))
    rng = np.random.default_rng(0)
    half = p.wall_thickness / 2 + cell / 2
    order = np.argsort(comp, kind="stable")
    bounds = np.r_[0, np.cumsum(np.bincount(comp, minlength=len(size)))]
    for c in big:
        if own_draws:
            rng = np.random.default_rng(0)
        nodes = order[bounds[c]:bounds[c + 1]]
        for _ in range(max_walls):
            free = nodes[line[nodes] < 0]
            if node_n[free].sum() < 2 * p.min_fragment_points:
                break
            pts = np.column_stack([ci[free], cj[free]])
            w = node_n[free].astype(np.float64)
            fit = _ransac_line(pts, w, half, rng)
            if fit is None:
                break
            point, direction = fit
            rel = pts - point
            dist = np.abs(rel[:, 0] * direction[1] - rel[:, 1] * direction[0])
            along = rel @ direction
            band = dist <= half
            flank = (dist > half) & (dist <= half + 1.0)
            # A wall is a thin band: its flanks hold far fewer points than the band itself.
            if w[band].sum() < 2 * p.min_fragment_points or w[flank].sum() > 0.5 * w[band].sum():
                break
            run = _longest_run(along[band], cell, max_gap=1.0)
            if run is None or run[1] - run[0] < p.wall_min_length:
                break
            in_run = band & (along >= run[0]) & (along <= run[1])
            line[free[in_run]] = len(tops)
            # The wall's own top: the cells a crown or lamp head shares stand out above it.
            tops.append(float(np.median(node_hi[free[in_run]])))
    return line, np.asarray(tops + [0.0])


def _group_extent(x, comp, k):
    lo = np.full(k, np.inf)
    hi = np.full(k, -np.inf)
    np.minimum.at(lo, comp, x)
    np.maximum.at(hi, comp, x)
    return lo, hi


def _longest_run(positions: np.ndarray, step: float, max_gap: float):
    """(start, end) of the longest stretch of ``positions`` without a gap longer than ``max_gap``."""
    if len(positions) == 0:
        return None
    q = np.sort(positions)
    breaks = np.flatnonzero(np.diff(q) > max_gap + step)
    starts = np.r_[0, breaks + 1]
    ends = np.r_[breaks, len(q) - 1]
    k = int(np.argmax(q[ends] - q[starts]))
    return q[starts[k]], q[ends[k]]


def _ransac_line(pts: np.ndarray, w: np.ndarray, tol: float, rng, iterations: int = 60):
    """The plan line (point, unit direction) with the largest inlier weight."""
    n = len(pts)
    if n < 2:
        return None
    i = rng.integers(0, n, iterations)
    j = rng.integers(0, n, iterations)
    d = pts[j] - pts[i]
    length = np.hypot(d[:, 0], d[:, 1])
    ok = length > 1e-9
    if not ok.any():
        return None
    i, d = i[ok], d[ok] / length[ok, None]
    rel = pts[None, :, :] - pts[i][:, None, :]
    dist = np.abs(rel[..., 0] * d[:, None, 1] - rel[..., 1] * d[:, None, 0])
    score = ((dist <= tol) * w[None, :]).sum(axis=1)
    best = int(np.argmax(score))
    inl = dist[best] <= tol
    # Refine by PCA of the inliers.
    q = pts[inl]
    centre = np.average(q, axis=0, weights=w[inl])
    cov = np.cov((q - centre).T, aweights=w[inl]) if len(q) > 2 else np.outer(d[best], d[best])
    vals, vecs = np.linalg.eigh(np.atleast_2d(cov))
    direction = vecs[:, -1] if vals[-1] > 0 else d[best]
    return centre, direction / np.linalg.norm(direction)
