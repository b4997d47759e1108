"""White pixels and candidate rectangles (seed paper 002, section 3.4: "white pixels can be
extracted and, using Canny edge detection, boundaries can be drawn ... corners ... using the
Douglas-Peucker method ... a marking can have only one centroid and four corner points").

White is judged against the local background, not by a fixed colour: a pixel is white where its
brightness (HSV value) is at least ``min_contrast`` times the local background brightness (the darker of a
grey morphological opening over ``background_window``, wider than any marking, and a median over
half of it, which follows shadow edges; see :func:`_background`) and its saturation is low.  A shadow or a change of light multiplies paint and road
alike, so the ratio holds in the shade.  Each white blob gives one candidate: its best-fit
rectangle (from the blob's moments, see :func:`curbside.markings.candidate.fit_rectangle`), its Douglas-Peucker vertex count, its
rectangularity (intersection over union of blob and rectangle) and its edge support (the share of the rectangle's
outline that Canny edges of the brightness image confirm).  Lines longer than
``solid_piece_length`` (edge lines, which curve with the road) are cut into pieces along their
axis, one rectangle each.
"""
from __future__ import annotations

import numpy as np

from .candidate import Candidate, fit_rectangle
from .params import MarkingParams
from .raster import TopDownRaster


def _fill(image: np.ndarray, valid: np.ndarray, size: int) -> np.ndarray:
    """Empty pixels take the mean of their valid neighbours within ``size`` (normalised box filter)."""
    import cv2

    img = np.where(valid, image, 0).astype(np.float32)
    w = valid.astype(np.float32)
    num = cv2.boxFilter(img, -1, (size, size), normalize=False, borderType=cv2.BORDER_CONSTANT)
    den = cv2.boxFilter(w, -1, (size, size), normalize=False, borderType=cv2.BORDER_CONSTANT)
    with np.errstate(invalid="ignore", divide="ignore"):
        filled = np.where(valid, image, num / den)
    return np.nan_to_num(filled, nan=0.0).astype(np.float32), valid | (den > 0)


def _background(bright: np.ndarray, valid: np.ndarray, window_px: int) -> np.ndarray:
    """Local background brightness: a grey opening (erode, then dilate) wider than any marking."""
    import cv2

    # holes take the surrounding brightness first, so an unscanned hole does not darken the background
    filled, _ = _fill(bright, valid, max(3, window_px | 1))
    med = float(np.median(bright[valid])) if valid.any() else 0.0
    filled = np.where(filled > 0, filled, med).astype(np.float32)
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (window_px, window_px))
    opened = cv2.morphologyEx(filled, cv2.MORPH_OPEN, kernel, borderType=cv2.BORDER_REPLICATE)
    # The opening takes the brightest window that fits under a pixel: where a shadow edge runs beside a
    # marking, that window lies in the sunlit road and the shaded paint looks dull against it.  A
    # median over half the window follows the shadow (paint covers well under half of it), so the
    # darker of the two is the road's brightness under the same light.
    half = max(3, (window_px // 2) | 1)
    top = float(filled.max()) if filled.size else 1.0
    scale = 255.0 / top if top > 0 else 1.0
    median = cv2.medianBlur(np.clip(filled * scale, 0, 255).astype(np.uint8), half).astype(np.float32) / scale
    return np.minimum(opened, np.maximum(median, 0.5 / scale))


def _clean_mask(white: np.ndarray, close_px: int) -> np.ndarray:
    import cv2

    mask = white.astype(np.uint8)
    if close_px >= 2:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (close_px | 1, close_px | 1))
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, k)
    return cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))


def white_mask_rgb(raster: TopDownRaster, p: MarkingParams):
    """White pixels of an RGB raster: bright against the local background, low in saturation.

    Parameters
    ----------
    raster : TopDownRaster
        Raster of mean RGB (8- or 16-bit values).
    p : MarkingParams
        ``min_contrast``, ``max_saturation``, ``background_window`` and ``close_size``.

    Returns
    -------
    white : (ny, nx) uint8 array
        White mask (1: paint), closed over ``close_size`` and opened by 3 pixels.
    ratio : (ny, nx) float32 array
        Brightness (HSV value) over the local background.
    covered : (ny, nx) bool array
        Scanned pixels (with one-pixel holes filled).
    """
    rgb = raster.values[..., :3]
    valid = raster.valid
    scale = 65535.0 if np.nanmax(rgb) > 255.5 else 255.0  # LAS stores 16-bit colour, some writers 8-bit
    rgb = np.nan_to_num(rgb / scale, nan=0.0)
    value = rgb.max(axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        saturation = np.where(value > 0, (value - rgb.min(axis=2)) / value, 0.0)
    value, covered = _fill(value, valid, 3)
    saturation, _ = _fill(saturation, valid, 3)
    ratio = _ratio(value, valid, p.background_window, raster.resolution)
    white = covered & (ratio >= p.min_contrast) & (saturation <= p.max_saturation)
    return _clean_mask(white, int(round(p.close_size / raster.resolution))), ratio, covered


def white_mask_intensity(raster: TopDownRaster, p: MarkingParams, close_size: float | None = None):
    """Bright pixels of an intensity raster: at least ``intensity_min_contrast`` times the local
    background.

    Parameters
    ----------
    raster : TopDownRaster
        Raster of mean intensity (one channel).
    p : MarkingParams
        ``intensity_min_contrast``, ``background_window`` and ``close_size``.
    close_size : float, optional
        Closing of the mask, m (default ``p.close_size``).

    Returns
    -------
    bright : (ny, nx) uint8 array
        Bright mask (1: paint).
    ratio : (ny, nx) float32 array
        Intensity over the local background.
    covered : (ny, nx) bool array
        Scanned pixels (with one-pixel holes filled).
    """
    valid = raster.valid
    value, covered = _fill(np.nan_to_num(raster.values[..., 0], nan=0.0), valid, 3)
    ratio = _ratio(value, valid, p.background_window, raster.resolution)
    bright = covered & (ratio >= p.intensity_min_contrast)
    close = p.close_size if close_size is None else close_size
    return _clean_mask(bright, int(round(close / raster.resolution))), ratio, covered


def _ratio(value, valid, window_m: float, resolution: float) -> np.ndarray:
    window = max(3, int(round(window_m / resolution)) | 1)
    background = _background(value, valid, window)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(background > 1e-6, value / background, 0.0).astype(np.float32)


def _dp_vertices(mask_crop: np.ndarray, epsilon_px: float) -> int:
    """Vertices of the blob's outer outline after Douglas-Peucker (cv2.approxPolyDP)."""
    import cv2

    contours, _ = cv2.findContours(mask_crop, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return 0
    c = max(contours, key=cv2.contourArea)
    return int(len(cv2.approxPolyDP(c, epsilon_px, True)))


def _edge_support(edges: np.ndarray, corners_px: np.ndarray) -> float:
    """Share of points along the rectangle's outline with a Canny edge within 2 pixels."""
    pts = []
    for a, b in zip(corners_px, np.roll(corners_px, -1, axis=0)):
        n = max(2, int(np.hypot(*(b - a))))
        pts.append(a + (b - a) * np.linspace(0, 1, n, endpoint=False)[:, None])
    pts = np.rint(np.concatenate(pts)).astype(np.int64)
    ny, nx = edges.shape
    inside = (pts[:, 0] >= 0) & (pts[:, 0] < nx) & (pts[:, 1] >= 0) & (pts[:, 1] < ny)
    if not inside.any():
        return 0.0
    return float(edges[pts[inside, 1], pts[inside, 0]].mean())


def _pieces(pix: np.ndarray, piece_px: float):
    """Cut a long blob into pieces of about ``piece_px`` along its principal axis: (pieces, (centre,
    axis, lowest and highest position along it)), the last to tell a line's painted ends from cuts."""
    centre = pix.mean(axis=0)
    _, _, vt = np.linalg.svd(pix - centre, full_matrices=False)
    along = (pix - centre) @ vt[0]
    span = along.max() - along.min()
    n = max(1, int(round(span / piece_px)))
    ends = (centre, vt[0], along.min(), along.max())
    if n == 1:
        return [pix], ends
    edges = np.linspace(along.min(), along.max() + 1e-9, n + 1)
    part = np.clip(np.searchsorted(edges, along, side="right") - 1, 0, n - 1)
    return [pix[part == k] for k in range(n) if np.count_nonzero(part == k) >= 3], ends


def _refine(labels, lab, ratio, idx, box, close_px, pad=3):
    """The blob's pixels at its own mid level: brighter than halfway between the background (ratio
    1) and the blob's paint (its 90th-percentile ratio), inside the blob grown by ``pad`` pixels.

    The detection threshold is low so that worn or shaded paint is found; the edge of a marking
    lies where a pixel is half covered, so the rectangle is measured at the blob's own mid level.
    Returns (pixels (K, 2) column, row, the refined blob as a uint8 crop).
    """
    import cv2

    nx = labels.shape[1]
    core = float(np.percentile(ratio.ravel()[idx], 90))
    level = 1.0 + 0.5 * (core - 1.0)
    x0, y0, w, h = box
    ya, yb = max(0, y0 - pad), min(labels.shape[0], y0 + h + pad)
    xa, xb = max(0, x0 - pad), min(nx, x0 + w + pad)
    own = cv2.dilate((labels[ya:yb, xa:xb] == lab).astype(np.uint8), np.ones((2 * pad + 1, 2 * pad + 1), np.uint8))
    blob = ((ratio[ya:yb, xa:xb] >= level) & (own > 0)).astype(np.uint8)
    if close_px >= 2:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (close_px | 1, close_px | 1))
        blob = cv2.morphologyEx(blob, cv2.MORPH_CLOSE, k) & own
    rows, cols = np.nonzero(blob)
    return np.column_stack([cols + xa, rows + ya]), blob


def find_candidates(mask: np.ndarray, ratio: np.ndarray, covered: np.ndarray, raster: TopDownRaster,
                    p: MarkingParams) -> list[Candidate]:
    """One :class:`Candidate` per white blob (or per piece of a long line).

    Parameters
    ----------
    mask : (ny, nx) uint8 array
        White pixels (non-zero).
    ratio : (ny, nx) array
        Pixel brightness over its local background (drives the edge support).
    covered : (ny, nx) bool array
        Scanned pixels; a blob near unscanned ones (or the raster's edge) is ``truncated``.
    raster : TopDownRaster
        The raster the masks belong to (origin and resolution).
    p : MarkingParams
        Minimum area, closing size and solid-line piece length.

    Returns
    -------
    list of Candidate
        Best-fit rectangles in plan, with their pixels and painted corners.
    """
    import cv2

    res = raster.resolution
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    grey = np.clip(ratio / max(2.0 * p.min_contrast, 1e-6) * 255.0, 0, 255).astype(np.uint8)
    edges = cv2.dilate(cv2.Canny(cv2.GaussianBlur(grey, (3, 3), 0), 40, 120), np.ones((5, 5), np.uint8)) > 0
    # unscanned pixels (and the raster's border) near a blob mean the scan cut it
    unscanned = cv2.dilate((~covered).astype(np.uint8), np.ones((5, 5), np.uint8), borderType=cv2.BORDER_CONSTANT,
                           borderValue=1) > 0
    flat = labels.ravel()
    order = np.argsort(flat, kind="stable")
    bounds = np.searchsorted(flat[order], np.arange(n + 1))
    ny, nx = mask.shape
    out = []
    min_px = p.min_area / res ** 2
    close_px = int(round(p.close_size / res))
    for lab in range(1, n):
        if stats[lab, cv2.CC_STAT_AREA] < min_px:
            continue
        idx = order[bounds[lab]:bounds[lab + 1]]
        truncated = bool(unscanned.ravel()[idx].any())
        box = tuple(int(stats[lab, k]) for k in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
        pix, blob = _refine(labels, lab, ratio, idx, box, close_px)
        if len(pix) < min_px:
            continue
        vertices = _dp_vertices(blob, max(1.5, 0.02 * (box[2] + box[3])))
        _, length_px, _, _, _ = fit_rectangle(pix)
        long_line = length_px * res > 1.2 * p.solid_piece_length
        parts, ends = _pieces(pix, p.solid_piece_length / res) if long_line else ([pix], None)
        for part in parts:
            centre_px, l_px, w_px, heading, rectangularity = fit_rectangle(part)
            cand = Candidate(raster.to_xy([centre_px[0]], [centre_px[1]])[0], l_px * res, w_px * res, heading,
                             len(part) * res ** 2, rectangularity, vertices, 0.0,
                             bool(unscanned[part[:, 1], part[:, 0]].any()) if long_line else truncated, part,
                             long_line)
            if ends is not None:
                # a corner is painted where the line ends, not where it was cut into pieces
                centre0, axis, lo, hi = ends
                along = (raster.to_pixel(cand.corners_xy()) - centre0) @ axis
                cand.painted_corners = (np.minimum(np.abs(along - lo), np.abs(along - hi)) <= 0.15 / res) & ~cand.truncated
            elif cand.truncated:
                cand.painted_corners = np.zeros(4, dtype=bool)
            out.append(cand)
    out = merge_fragments(out, raster, p)
    if p.split_fused:
        from .fused import split_fused_candidates

        out = split_fused_candidates(out, raster, p, ratio)
    for cand in out:
        cand.edge_support = _edge_support(edges, raster.to_pixel(cand.corners_xy()))
    return out


def _fragments_of_one_line(a: Candidate, b: Candidate, p: MarkingParams) -> bool:
    """Two thin pieces in line, end to end within ``max_gap``: one marking that a shadow sliver,
    worn paint or an occlusion cut in two."""
    max_gap, max_width = 0.35, 0.35
    if a.piece_of_long_line or b.piece_of_long_line or max(a.width, b.width) > max_width:
        return False
    if abs(a.width - b.width) > p.width_tolerance:
        return False
    if b.length > a.length:
        a, b = b, a  # the longer piece gives the line; a short piece's own heading is unreliable
    dh = abs((b.heading - a.heading + np.pi / 2) % np.pi - np.pi / 2)
    if b.length >= 1.0 and dh > np.radians(3.0):
        return False
    u = np.array([np.cos(a.heading), np.sin(a.heading)])
    d = b.centre - a.centre
    across = abs(float(d @ np.array([-u[1], u[0]])))
    gap = abs(float(d @ u)) - (a.length + b.length) / 2
    return across <= 0.5 * max(a.width, b.width) and -0.05 <= gap <= max_gap


def merge_fragments(cands: list[Candidate], raster: TopDownRaster, p: MarkingParams) -> list[Candidate]:
    """Join thin pieces in line (see :func:`_fragments_of_one_line`) into one candidate, refitted.

    Parameters
    ----------
    cands : list of Candidate
        Candidates of one raster.
    raster : TopDownRaster
        Their raster (resolution, pixel to plan).
    p : MarkingParams
        Width tolerance (pieces of one line differ by no more in width).

    Returns
    -------
    list of Candidate
        The candidates with each run of pieces replaced by one (rectangularity the pieces'
        area-weighted mean, no Douglas-Peucker count, painted corners unless truncated).
    """
    res = raster.resolution
    cands = list(cands)
    merged = True
    while merged:
        merged = False
        for i in range(len(cands)):
            for j in range(i + 1, len(cands)):
                a, b = cands[i], cands[j]
                if not _fragments_of_one_line(a, b, p):
                    continue
                pix = np.vstack([a.pixels, b.pixels])
                centre_px, l_px, w_px, heading, _ = fit_rectangle(pix)
                # the pieces with their gap: the rectangle's rectangularity is that of the pieces
                rect = (a.rectangularity * a.area + b.rectangularity * b.area) / (a.area + b.area)
                cands[i] = Candidate(raster.to_xy([centre_px[0]], [centre_px[1]])[0], l_px * res, w_px * res, heading,
                                     a.area + b.area, rect, 0, 0.0, a.truncated or b.truncated, pix)
                cands[i].painted_corners = np.full(4, not cands[i].truncated)
                del cands[j]
                merged = True
                break
            if merged:
                break
    return cands
