"""The road split's kernels (curbside.roads.strips) and vectorised rules give what their numpy rules gave, bit for bit.

Each reference below is the plain numpy rule the kernel replaced (kept here, not in the library);
random grids exercise every branch of each rule.
"""
import numpy as np
import pytest

from curbside import classes
from curbside.roads import materials, split, strips
from curbside.roads.params import SplitParams
from curbside.roads.strips import ScanCells, StripLabel
from curbside.roads.strips import FACE_MARGIN

from .synthetic import SCAN

W = 0.25
_EMPTY, _ROAD, _WALK, _OTHER = StripLabel.EMPTY, StripLabel.ROAD, StripLabel.WALK, StripLabel.OTHER


def _ref_refine_curb(stats, base, k, ad, threshold, width):
    lo_cell = base + max(k - 1, 0)
    a, b = stats.starts[lo_cell], stats.starts[base + k + 1]
    if b <= a:
        return float(k * width)
    idx = stats.order[a:b]
    h = stats.sorted_h[a:b]
    dd = ad[idx]
    low, high = dd[h < threshold], dd[h >= threshold]
    if low.size < 3 or high.size < 3:
        return float(k * width + 0.5 * width)
    edge = 0.5 * (np.quantile(low, 0.95) + np.quantile(high, 0.05))
    return float(np.clip(edge, max(k - 1, 0) * width, (k + 1) * width))


def _ref_outer_edges(strip_labels, centers, width):
    out = np.full(strip_labels.shape[0], np.nan)
    for g in range(strip_labels.shape[0]):
        w = np.flatnonzero(strip_labels[g] == _WALK)
        if w.size:
            out[g] = centers[w[-1]] + 0.5 * width
    return out


def _ref_neighbour_walk(strip_labels, walk_level, road_ref, curb_line, width, reach=2):
    n_side, n_seg, K = strip_labels.shape
    skip = (strip_labels == _WALK).any(axis=-1)
    for side in range(n_side):
        for g in range(n_seg):
            if skip[side, g] or not np.isfinite(curb_line[side, g]):
                continue
            row = strip_labels[side, g]
            labelled = np.flatnonzero(row != _EMPTY)
            if labelled.size == 0:
                continue
            other = labelled[row[labelled] != _ROAD]
            run_end = (other[0] if other.size else K) * width
            skip[side, g] = row[labelled[0]] == _ROAD and run_end > curb_line[side, g] + width
    has = (strip_labels == _WALK).any(axis=-1) & np.isfinite(walk_level) & np.isfinite(road_ref)
    outer = np.stack([_ref_outer_edges(strip_labels[i], split.centers_of(K, width), width) for i in range(n_side)])
    level = np.full((n_side, n_seg), np.nan)
    road = np.full((n_side, n_seg), np.nan)
    edge = np.full((n_side, n_seg), np.nan)
    for side in range(n_side):
        for g in np.flatnonzero(~skip[side]):
            lo, hi = max(g - reach, 0), min(g + reach + 1, n_seg)
            nb = np.flatnonzero(has[side, lo:hi]) + lo
            if nb.size:
                level[side, g] = np.median(walk_level[side, nb])
                road[side, g] = np.median(road_ref[side, nb])
                edge[side, g] = np.max(outer[side, nb])
    return level, road, edge


def _ref_asphalt_walks_are_road(strip_labels, valid, q, curb_k, dark):
    out = strip_labels.copy()
    curb_out = curb_k.copy()
    for side, g in zip(*np.nonzero((out == _WALK).any(axis=-1))):
        row = out[side, g]
        cells = (row == _WALK) & valid[side, g] & np.isfinite(q[side, g])
        if cells.sum() >= 3 and np.median(q[side, g][cells]) < dark:
            row[row == _WALK] = _ROAD
            curb_out[side, g] = -1
    return out, curb_out


def _ref_end_walk_at(strip_labels, grass, valid, curb_k):
    out = strip_labels.copy()
    curb_out = curb_k.copy()
    for side, g in zip(*np.nonzero((out == _WALK).any(axis=-1))):
        row, ok = out[side, g], np.flatnonzero(valid[side, g])
        ck = curb_k[side, g]
        walk_ok = ok[row[ok] == _WALK]
        if walk_ok.size and grass[side, g, walk_ok].all():
            row[row == _WALK] = _OTHER
            curb_out[side, g] = -1
            continue
        flags = grass[side, g, ok] & (ok > ck)
        confirmed = flags & np.r_[flags[1:], True]
        hit = ok[confirmed & (row[ok] == _WALK)]
        if hit.size:
            paving = ok[(ok > ck) & (ok < hit[0]) & (row[ok] == _WALK)]
            if ck >= 0 and paving.size == 0 and hit[0] - ck <= 2:
                row[row == _WALK] = _OTHER
                curb_out[side, g] = -1
                continue
            tail = np.arange(row.size) >= hit[0]
            row[tail & (row == _WALK)] = _OTHER
    return out, curb_out


def _ref_walk_extent(s, side_of, seg, walk, n_seg):
    out = np.full((2 * n_seg, 2), np.nan)
    key = side_of[walk] * n_seg + seg[walk]
    if key.size:
        lo = np.full(2 * n_seg, np.inf)
        hi = np.full(2 * n_seg, -np.inf)
        np.minimum.at(lo, key, s[walk])
        np.maximum.at(hi, key, s[walk])
        has = np.isfinite(lo)
        out[has, 0] = lo[has]
        out[has, 1] = hi[has]
    return out.reshape(2, n_seg, 2)


def _ref_label_points(s, d, h, side_of, seg, strip, inside, strip_labels, curb_line, present_line,
                  road_ref, walk_level, p, intensity=None, materials=None) -> np.ndarray:
    n = s.size
    out = np.full(n, classes.GROUND, np.uint8)
    ad = np.abs(d)
    # Each point inside reads its (side, segment)'s values through one flat index.
    ins = np.flatnonzero(inside)
    at_seg = side_of[ins] * strip_labels.shape[1] + seg[ins]

    def per_point(grid: np.ndarray, empty=np.nan, dtype=np.float64) -> np.ndarray:
        v = np.full(n, empty, dtype)
        v[ins] = grid.reshape(-1)[at_seg]
        return v

    # Empty cells take the label of the nearest labelled strip outward-first in their segment.
    lab = np.zeros(n, np.int8)
    lab[ins] = strips.fill_empty_inward(strip_labels.reshape(-1, strip_labels.shape[2])).reshape(-1)[at_seg * strip_labels.shape[2] + strip[ins]]
    curb = per_point(curb_line)
    pres = per_point(present_line, False, bool)
    # Road up to the curb line, sidewalk from it (where the segment has a sidewalk) to its outer edge.
    has_curb = inside & pres & np.isfinite(curb)
    road = inside & (lab == _ROAD)
    walk = inside & (lab == _WALK)
    road = (road & ~(has_curb & (ad >= curb))) | (has_curb & (ad < curb) & (lab != _OTHER))
    walk = (walk & ~(has_curb & (ad < curb))) | (has_curb & (ad >= curb) & (lab == _ROAD) & (h > 0.5 * p.min_step))
    walk &= ~road
    # A segment that the regularised curb line says has a sidewalk but whose own scan found none
    # because it never saw its road reach the kerb (the sensor's blind circle hides the road there,
    # so the scan starts on the paving): ground behind the curb at its neighbours' sidewalk level,
    # out to their outer edge, is sidewalk. It must stand above the middle of their kerb, and a
    # segment whose road runs on past the curb line (a side road) keeps its own labels.
    nb_walk, nb_road, nb_outer = split.neighbour_walk(strip_labels, walk_level, road_ref, curb_line, p.strip_width)
    lvl = per_point(nb_walk)
    low = per_point(nb_road)
    outer = per_point(nb_outer)
    with np.errstate(invalid="ignore"):
        borrowed = has_curb & ~road & ~walk & (ad >= curb) & (ad <= outer) & (np.abs(h - lvl) < p.min_step) & (
            h > 0.5 * (lvl + low))
    walk |= borrowed
    # The road reference per point (0 where its segment has none).
    rr = per_point(road_ref)
    rr = np.where(np.isfinite(rr), rr, 0.0)
    if intensity is not None and materials is not None:
        # Per point, the material decides where geometry cannot: dark asphalt at road level is road
        # (a junction mouth, a side street beyond a rough corner cell), grass-bright paving is grass.
        asphalt, paving = materials
        dark = intensity < p.road_intensity_ratio * asphalt
        bright = intensity > paving * (1.0 + p.grass_contrast)
        # A point's intensity scatters more than its cell's (a 64-beam scanner's lasers differ in
        # gain): the per-point grass rule holds only where it leaves the paving behind the curbs alone.
        with np.errstate(invalid="ignore"):
            behind = walk & has_curb & (ad - curb > 0.3) & (ad - curb < 1.5)
        bright_ok = behind.sum() < 20 or bright[behind].mean() < 0.1
        low = (h - rr < 0.5 * p.max_curb_height) & (h - rr > -p.max_curb_height)
        to_road = inside & dark & low & ~road
        road |= to_road
        walk &= ~to_road
        if bright_ok and p.grass_contrast > 0:
            off_curb = ~(has_curb & (np.abs(ad - curb) < p.curb_face_tolerance + 0.1))
            walk &= ~(bright & off_curb)
    out[road] = classes.ROAD
    out[walk] = classes.SIDEWALK
    # Curb face: near the curb line, between road and sidewalk levels.
    wl = per_point(walk_level)
    with np.errstate(invalid="ignore"):
        face = has_curb & (np.abs(ad - curb) < p.curb_face_tolerance) & np.isfinite(wl) & (wl - rr > p.min_step) & (
            h > rr + FACE_MARGIN * (wl - rr)) & (h < wl - FACE_MARGIN * (wl - rr))
    out[face] = classes.CURB
    # Things standing on the surface that the ground filter let through stay unlabelled.
    level = np.where(out == classes.SIDEWALK, np.where(np.isfinite(wl), wl, 0.0), rr)
    tall = inside & (h - level > p.obstacle_height)
    out[tall] = classes.UNCLASSIFIED
    return out


def _grid(rng, S=12, K=16):
    """Random strip labels with runs (road, then maybe a sidewalk, other ground), empty strips, curbs."""
    labels = np.zeros((2, S, K), np.int8)
    for side in range(2):
        for g in range(S):
            a, b = sorted(rng.integers(0, K + 1, 2))
            labels[side, g, :a] = _ROAD
            labels[side, g, a:b] = _WALK if rng.random() < 0.7 else _OTHER
            labels[side, g, b:] = rng.choice([_OTHER, _ROAD, _EMPTY])
    labels[rng.random(labels.shape) < 0.2] = _EMPTY
    curb_k = np.where(rng.random((2, S)) < 0.7, rng.integers(-1, K, (2, S)), -1)
    return labels, curb_k


@pytest.mark.parametrize("seed", range(20))
def test_segment_rules_match_their_numpy_rules(seed):
    rng = np.random.default_rng(seed)
    labels, curb_k = _grid(rng)
    S, K = labels.shape[1:]
    valid = rng.random(labels.shape) < 0.8
    q = np.where(rng.random(labels.shape) < 0.1, np.nan, rng.uniform(0.5, 3.0, labels.shape))
    grass = rng.random(labels.shape) < rng.uniform(0.1, 0.9)
    for dark in (1.0, 1.8, 2.5):
        want = _ref_asphalt_walks_are_road(labels, valid, q, curb_k, dark)
        got = strips.dark_walks_to_road(labels, valid, q, curb_k, dark)
        assert all(np.array_equal(a, b) for a, b in zip(want, got))
    want = _ref_end_walk_at(labels, grass, valid, curb_k)
    got = strips.end_walks_at_grass(labels, grass, valid, curb_k)
    assert all(np.array_equal(a, b) for a, b in zip(want, got))
    centers = split.centers_of(K, W)
    for side in range(2):
        assert np.array_equal(split.outer_edges(labels[side], centers, W), _ref_outer_edges(labels[side], centers, W),
                              equal_nan=True)
    walk_level = np.where(rng.random((2, S)) < 0.2, np.nan, rng.normal(0.12, 0.03, (2, S)))
    road_ref = np.where(rng.random((2, S)) < 0.2, np.nan, rng.normal(0.0, 0.02, (2, S)))
    curb_line = np.where(rng.random((2, S)) < 0.3, np.nan, rng.uniform(0.0, K * W, (2, S)))
    want = _ref_neighbour_walk(labels, walk_level, road_ref, curb_line, W)
    got = split.neighbour_walk(labels, walk_level, road_ref, curb_line, W)
    assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(want, got))


@pytest.mark.parametrize("seed", range(10))
def test_curb_refinement_and_walk_extent_match_their_numpy_rules(seed):
    rng = np.random.default_rng(100 + seed)
    S, K = 6, 20
    n = int(rng.integers(200, 3000))
    s = rng.uniform(-12.0, 12.0, n)
    d = rng.uniform(-K * W, K * W, n)
    h = rng.normal(0.0, 0.08, n) + 0.12 * (np.abs(d) > 2.0)
    side_of = np.where(d >= 0, 0, 1)
    seg = np.clip(((s + 12.0) / 4.0).astype(np.int64), 0, S - 1)
    strip = np.minimum((np.abs(d) / W).astype(np.int64), K - 1)
    cell = (side_of * S + seg) * K + strip
    cell[rng.random(n) < 0.05] = -1
    stats = strips.cell_statistics(cell, s, np.abs(d), h, (2, S, K), 3.0, 0.03, 4, 0.4, 1.0)
    rows = np.arange(2 * S)
    face_k = rng.integers(0, K - 1, rows.size)
    threshold = rng.normal(0.06, 0.05, rows.size)
    got = strips.refine_curbs(stats.starts, stats.order, stats.sorted_h, np.abs(d), rows * K, face_k, threshold, W)
    want = [_ref_refine_curb(stats, r * K, int(k), np.abs(d), t, W) for r, k, t in zip(rows, face_k, threshold)]
    assert np.array_equal(got, np.array(want))
    walk = rng.random(n) < 0.3
    walk[seg == 2] = False  # a segment without sidewalk points
    got = strips.walk_extents(s, side_of * S + seg, walk, 2 * S).reshape(2, S, 2)
    assert np.array_equal(got, _ref_walk_extent(s, side_of, seg, walk, S), equal_nan=True)


@pytest.mark.parametrize("seed", range(12))
def test_point_labels_match_their_numpy_rule(seed):
    rng = np.random.default_rng(200 + seed)
    labels, _ = _grid(rng, S=8, K=24)
    S, K = labels.shape[1:]
    n = 4000
    s = rng.uniform(-16.0, 16.0, n)
    d = rng.uniform(-K * W, K * W, n)
    side_of = np.where(d >= 0, 0, 1)
    seg = np.clip(((s + 16.0) / 4.0).astype(np.int64), 0, S - 1)
    strip = np.minimum((np.abs(d) / W).astype(np.int64), K - 1)
    inside = rng.random(n) < 0.9
    curb_line = np.where(rng.random((2, S)) < 0.3, np.nan, rng.uniform(1.0, K * W - 1.0, (2, S)))
    present = rng.random((2, S)) < 0.7
    road_ref = np.where(rng.random((2, S)) < 0.2, np.nan, rng.normal(0.0, 0.02, (2, S)))
    walk_level = np.where(rng.random((2, S)) < 0.2, np.nan, rng.normal(0.12, 0.03, (2, S)))
    h = rng.normal(0.0, 0.03, n) + np.where(np.abs(d) > np.nan_to_num(curb_line[side_of, seg], nan=3.0), 0.12, 0.0)
    h[rng.random(n) < 0.03] += 0.5  # things standing on the ground
    intensity = rng.uniform(0.5, 4.0, n)
    # Grass rule off (too many of the paving behind the curbs bright), on (few), no grass rule, no materials.
    for grass_contrast, materials in ((0.3, None), (0.3, (1.0, 2.5)), (0.3, (1.0, 2.9)), (0.0, (1.0, 2.5)), (0.3, (1.0, 0.8))):
        p = SplitParams(grass_contrast=grass_contrast)
        args = (s, d, h, side_of, seg, strip, inside, labels, curb_line, present, road_ref, walk_level, p,
                intensity if materials else None, materials)
        out = split.label_ground_points(split.GridPoints(np.abs(d), side_of, seg, strip, inside), h, labels,
                                        split.SegmentLines(curb_line, present, road_ref, walk_level), p,
                                        intensity=intensity if materials else None, materials=materials)
        assert np.array_equal(out, _ref_label_points(*args))
        assert {classes.ROAD, classes.SIDEWALK, classes.GROUND, classes.UNCLASSIFIED} <= set(np.unique(out))


def _ref_road_run(level, valid, centers, min_step, max_gap, persist, grass):
    ks = []
    last = -1
    seen = np.flatnonzero(valid)
    kerb = False
    for i, k in enumerate(seen):
        if last >= 0 and k - last - 1 > max_gap:
            break
        back = [level[j] for j in ks if centers[k] - centers[j] <= 1.0]
        ahead = seen[i:i + persist]
        if back and min(level[ahead]) - min(back) > 0.5 * min_step:
            kerb = ahead.size == persist and (grass is None or not grass[ahead].any())
            break
        ks.append(k)
        last = k
    return np.asarray(ks, np.int64), kerb


def _ref_per_asphalt(intensity, r, road, bin_width=2.0):
    ok = road & np.isfinite(intensity) & (intensity > 0)
    if ok.sum() < 50:
        return intensity
    b = np.floor(r[ok] / bin_width).astype(np.int64)
    n_bins = int(b.max()) + 1
    order = np.argsort(b, kind="stable")
    bounds = np.searchsorted(b[order], np.arange(n_bins + 1))
    vals = intensity[ok][order]
    centers, medians = [], []
    for k in range(n_bins):
        chunk = vals[bounds[k]:bounds[k + 1]]
        if chunk.size >= 20:
            centers.append((k + 0.5) * bin_width)
            medians.append(np.median(chunk))
    if len(centers) < 3 or min(medians) <= 0:
        return intensity
    return intensity / np.interp(r, np.array(centers), np.array(medians))


@pytest.mark.parametrize("seed", range(30))
def test_crown_run_and_range_curve_match_their_numpy_rules(seed):
    rng = np.random.default_rng(300 + seed)
    K = 40
    centers = split.centers_of(K, W)
    level = np.cumsum(rng.normal(-0.004, 0.01, K))
    level[rng.integers(5, K):] += rng.choice([0.0, 0.04, 0.12])  # a kerb, a low step or none
    valid = rng.random(K) < rng.uniform(0.6, 1.0)
    grass = rng.random(K) < 0.1
    for g in (None, grass):
        want = _ref_road_run(level, valid, centers, 0.05, 4, 3, g)
        got = strips.road_run_to_kerb(level, valid, centers, 0.05, 4, 3, np.zeros(K, bool) if g is None else g)
        assert np.array_equal(want[0], got[0]) and want[1] == got[1]
    n = int(rng.integers(30, 3000))
    intensity = rng.uniform(0.0, 30.0, n)
    r = rng.uniform(0.0, 40.0, n)
    road = rng.random(n) < 0.5
    assert np.array_equal(materials.intensity_per_asphalt(intensity, r, road), _ref_per_asphalt(intensity, r, road))
    v = rng.normal(size=int(rng.integers(1, 60)))
    assert strips.median(v) == np.median(v)


def test_cell_quartile_selection_matches_np_partition():
    rng = np.random.default_rng(7)
    for t in range(3000):
        m = int(rng.integers(1, 300))
        v = rng.normal(size=m)
        if t % 3 == 0:
            v = np.round(v, 1)  # ties
        if t % 7 == 0:
            v[rng.random(m) < 0.1] = np.nan  # NaN sorts last, as in numpy
        k = int(rng.integers(0, m))
        got, want = strips.kth_smallest(v.copy(), k), np.partition(v.copy(), k)[k]
        assert got == want or (np.isnan(got) and np.isnan(want))


def _ref_intensity_noise(stats):
    q = stats.intensity
    if not np.isfinite(q).any():
        return float("inf")
    ok = stats.valid[..., 1:] & stats.valid[..., :-1] & np.isfinite(q[..., 1:]) & np.isfinite(q[..., :-1]) & (
        q[..., :-1] > 0) & (np.abs(stats.level[..., 1:] - stats.level[..., :-1]) < 0.02)
    if ok.sum() < 10:
        return float("inf")
    rel = np.abs(q[..., 1:][ok] - q[..., :-1][ok]) / q[..., :-1][ok]
    return float(np.median(rel))


def _ref_road_intensity(stats, centers, p):
    q = stats.intensity
    near = (centers < p.seed_band)[None, None, :] & stats.valid & (np.abs(stats.level) < p.min_step) & np.isfinite(q)
    return int(near.sum()), (float(np.median(q[near])) if near.any() else np.nan)


@pytest.mark.parametrize("seed", range(10))
def test_cell_intensity_rules_match_their_numpy_rules(seed):
    rng = np.random.default_rng(400 + seed)
    shape = (2, int(rng.integers(1, 30)), 80)
    valid = rng.random(shape) < rng.uniform(0.05, 0.9)
    level = np.where(valid, rng.normal(0.0, rng.uniform(0.005, 0.05), shape), np.nan)
    q = np.where(rng.random(shape) < 0.1, np.nan, rng.uniform(-0.1, 3.0, shape))
    stats = type("Stats", (), {"valid": valid, "level": level, "intensity": q})
    p = SplitParams()
    centers = split.centers_of(shape[-1], p.strip_width)
    assert materials.intensity_noise(stats) == _ref_intensity_noise(stats)
    got, want = materials.road_intensity(stats, centers, p), _ref_road_intensity(stats, centers, p)
    assert got[0] == want[0] and (got[1] == want[1] or (np.isnan(got[1]) and np.isnan(want[1])))


def _ref_lower_envelope(ss, dd, zz, frac):
    key = np.floor(ss / 2.0).astype(np.int64) * 1000 + np.floor(dd / 0.5).astype(np.int64)
    order = np.lexsort((zz, key))
    ks = key[order]
    starts = np.flatnonzero(np.concatenate([[True], ks[1:] != ks[:-1]]))
    ends = np.append(starts[1:], ks.size)
    return order[starts + ((ends - starts - 1) * frac).astype(np.int64)]


@pytest.mark.parametrize("seed", range(12))
def test_lower_envelope_matches_lexsort(seed):
    rng = np.random.default_rng(500 + seed)
    n = int(rng.integers(1, 6000))
    spread = 30.0 if seed % 3 else 5e5  # a wide key range takes the merge sort instead of the counting sort
    ss, dd = rng.uniform(-spread, spread, n), rng.uniform(-6.0, 6.0, n)
    zz = rng.normal(0.0, 0.1, n)
    if seed % 2:
        zz = np.round(zz, 2)  # ties in height: the lower index first, as the stable lexsort
    for frac in (0.0, 0.2, 0.5, 1.0):
        assert np.array_equal(strips.lower_envelope(ss, dd, zz, frac), _ref_lower_envelope(ss, dd, zz, frac))


def _random_cells(rng, S=8, K=40):
    """Points on tilted strips with steps of about a curb's height: rises between half a step and a
    step with steep normals, so the scan asks for its angles."""
    n = int(rng.integers(2000, 8000))
    s = rng.uniform(-16.0, 16.0, n)
    d = rng.uniform(-K * W, K * W, n)
    strip = np.minimum((np.abs(d) / W).astype(np.int64), K - 1)
    step = rng.uniform(0.0, 0.06, K)  # per strip: a rise of up to a step
    tilt = np.where(rng.random(K) < 0.3, rng.uniform(-0.5, 0.5, K), 0.0)  # steep cells: large normal angles
    h = np.cumsum(step)[strip] * (rng.random() < 0.5) + tilt[strip] * (np.abs(d) - strip * W) + rng.normal(0, 0.005, n)
    side_of = np.where(d >= 0, 0, 1)
    seg = np.clip(((s + 16.0) / 4.0).astype(np.int64), 0, S - 1)
    cell = (side_of * S + seg) * K + strip
    cell[rng.random(n) < 0.05] = -1
    return cell, s, np.abs(d), h, (2, S, K)


@pytest.mark.parametrize("seed", range(12))
def test_lazy_normals_give_the_scan_of_all_normals(seed):
    rng = np.random.default_rng(600 + seed)
    cell, s, ad, h, shape = _random_cells(rng)
    full = strips.cell_statistics(cell, s, ad, h, shape, 3.0, 0.03, 4, 0.4, 1.0)
    lazy = strips.cell_statistics(cell, s, ad, h, shape, 3.0, 0.03, 4, 0.4, 1.0, lazy_normals=True)
    for name in ("count", "inliers", "level", "rough", "valid", "order", "sorted_h"):
        assert np.array_equal(getattr(full, name), getattr(lazy, name), equal_nan=True)
    assert np.array_equal(lazy.plane, np.isfinite(full.normal[..., 0])) and np.isnan(lazy.normal).all()
    K = shape[-1]
    centers = split.centers_of(K, W)
    bright = rng.random(shape) < 0.05
    vegetation = bright & (rng.random(shape) < 0.5)
    settings = SCAN._replace(material_change=0.25)
    cells = ScanCells(full.valid, full.level, full.rough, np.nan_to_num(strips.adjacent_angles(full.normal), nan=0.0),
                      bright, full.intensity, vegetation)
    want = strips.scan_all(np.ones(2, bool), cells, centers, settings, np.zeros(shape, bool))
    got = split.scan_with_normals(lazy, np.ones(2, bool), bright, vegetation, centers, settings)
    assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(want, got))
    computed = np.isfinite(lazy.normal[..., 0])
    assert np.array_equal(lazy.normal[computed], full.normal[computed])  # the same eigenvectors, bit for bit
    strips.settle_normals(lazy, np.arange(lazy.plane.size))
    assert np.array_equal(lazy.normal, full.normal, equal_nan=True)


@pytest.mark.parametrize("seed", range(6))
def test_unsorted_cell_statistics_match_the_sorted_ones(seed):
    """The pooled profile's cells skip the sort by height: the same medians, quartiles, inliers and
    statistics (to rounding: the inliers are summed in another order)."""
    rng = np.random.default_rng(900 + seed)
    n = int(rng.integers(50, 5000))
    shape = (2, int(rng.integers(1, 4)), 30)
    cell = np.where(rng.random(n) < 0.1, -1, rng.integers(0, int(np.prod(shape)), n))
    s, d = rng.uniform(-20, 20, n), rng.uniform(0, 7.5, n)
    h = np.round(rng.normal(0.0, 0.03, n), 3 if seed % 2 else 6)  # ties on odd seeds
    h[rng.random(n) < 0.05] += 0.6  # outliers
    inten = rng.uniform(0, 40, n)
    args = (cell, s, d, h, shape, 2.5, 0.02, 5, 0.3, 1.0)
    a = strips.cell_statistics(*args, intensity=inten)
    b = strips.cell_statistics(*args, intensity=inten, sort_cells=False)
    assert b.sorted_h.size == 0
    for name in ("count", "inliers", "valid", "intensity"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    for name in ("level", "rough", "outlier_fraction", "normal"):
        assert np.allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-12, equal_nan=True), name
