"""Dashes fused with another marking: one white blob, split into the dash and the rest.

A dash that touches a zebra bar (or is painted partly over one) comes out of the white mask as
one blob with it, and the blob fails every shape test: it is neither a 0.15 m line nor a clean
bar.  Zebra bars in the Dutch standard (and most others) run along the road, parallel to the
lane line, so the fused blob is two parallel rectangles, the dash sticking out of the bar's end.

The split, in the blob's own frame (long axis along ``u``, across along ``v``):

1. A morphological opening across the line with a structuring element of twice the standard's
   line width keeps what is wider than a line (the bar) and drops the dash (cv2, in a raster
   resampled into the blob's frame so the element runs exactly across the line).
2. What sticks out beyond the end of the wide part, line-wide, is the dash's visible stub.  Its
   free end is a painted end of the dash; the dash is the standard's rectangle (``dash_length``
   by ``line_width``) from that end back into the wide part, across at the stub's centre.
3. The dash is kept only where the blob is white over nearly all of that rectangle
   (``min_painted``), and the wide part is a real marking in area (``fused_min_area``: not the
   head of an arrow, a blotch's middle).  The dash is
   a new candidate whose corners inside the other marking's paint are not painted corners; the
   rest of the blob (less the stub) is a candidate of its own, so a bar can still be a zebra bar.

Both then go through the shape and pattern checks like any candidate: the split does not accept
anything by itself.  A dash hidden in the other marking's paint except for a stub too short to
anchor it is left to the pattern (:func:`curbside.markings.pipeline.classify_candidates`
accepts a predicted dash whose rectangle is painted).
"""
from __future__ import annotations

import numpy as np

from .candidate import Candidate, fit_rectangle
from .params import MarkingParams


def _blob_frame(pix: np.ndarray):
    """Centre, long axis u and across axis v of a blob's pixels (pixel space, as :func:`~curbside.markings.candidate.fit_rectangle`)."""
    pts = pix.astype(np.float64)
    centre = pts.mean(axis=0)
    d = pts - centre
    _, evecs = np.linalg.eigh(d.T @ d / max(len(pts), 1))
    u = evecs[:, 1]
    return centre, u, np.array([-u[1], u[0]])


def _resample(pix: np.ndarray, centre, u, v, pad: int = 3):
    """The blob as a binary image in its own frame: image[b, a] with a along u, b along v (1 px
    steps), by nearest-pixel lookup into the blob's mask; and the (a, b) offsets of its origin."""
    lo = pix.min(axis=0) - 1
    mask = np.zeros(tuple((pix.max(axis=0) - lo + 2)[::-1]), dtype=np.uint8)
    mask[pix[:, 1] - lo[1], pix[:, 0] - lo[0]] = 1
    d = pix - centre
    a, b = d @ u, d @ v
    a0, b0 = int(np.floor(a.min())) - pad, int(np.floor(b.min())) - pad
    aa, bb = np.meshgrid(np.arange(a0, int(np.ceil(a.max())) + pad + 1), np.arange(b0, int(np.ceil(b.max())) + pad + 1))
    src = centre + aa[..., None] * u + bb[..., None] * v
    col, row = np.rint(src[..., 0]).astype(np.int64) - lo[0], np.rint(src[..., 1]).astype(np.int64) - lo[1]
    ok = (row >= 0) & (row < mask.shape[0]) & (col >= 0) & (col < mask.shape[1])
    image = np.zeros(aa.shape, dtype=np.uint8)
    image[ok] = mask[row[ok], col[ok]]
    return image, a0, b0


def _stub_dash(image, wide, side: int, line_px: float, dash_px: float, tol_px: float, stub_px: float):
    """(a start, a end, b centre) in image cells of the dash whose stub leaves the wide part at
    ``side`` (+1: beyond its far end along u, -1: before its near end), or None."""
    cols = np.flatnonzero(wide.any(axis=0))
    if not len(cols):
        return None
    rest = image.astype(bool) & ~wide
    if side > 0:
        rest[:, :cols[-1] + 1] = False
    else:
        rest[:, cols[0]:] = False
    rows, cs = np.nonzero(rest)
    if len(cs) < 0.5 * stub_px * line_px:
        return None
    lo, hi = np.percentile(rows, [5, 95])
    if abs((hi - lo + 1) - line_px) > tol_px:
        return None  # not a line's width: a blotch or a wide strip, not a dash
    free = int(cs.max() if side > 0 else cs.min())
    reach = free - cols[-1] if side > 0 else cols[0] - free
    if reach < stub_px or reach > dash_px + tol_px:
        return None
    start, end = (free - dash_px + 1, free) if side > 0 else (free, free + dash_px - 1)
    return float(start), float(end), float(np.median(rows))


def split_fused(c: Candidate, raster, p: MarkingParams, ratio=None) -> list[Candidate] | None:
    """Split a dash from the wider marking it is fused with (see the module docstring).

    Parameters
    ----------
    c : Candidate
        A candidate wider than a line.
    raster : TopDownRaster
        Its raster (resolution, pixel to plan).
    p : MarkingParams
        The standard, width tolerance and the split's thresholds (``fused_min_area``,
        ``fused_min_stub``, ``min_painted``).
    ratio : (ny, nx) array, optional
        Brightness over the local background; with it the dash is the standard's length from its
        free end found where the brightness along the stub's axis falls to the middle between
        paint and road (:func:`_free_end`), instead of the moment fit of its pixels.

    Returns
    -------
    list of Candidate or None
        [dash, rest] where one line-wide stub leaves the wide part and a painted dash rectangle of
        the standard's length fits from its free end (the dash's painted corners are those at that
        end); None otherwise.
    """
    import cv2

    std, res = p.pattern, raster.resolution
    if c.piece_of_long_line or c.width <= std.line_width + p.width_tolerance:
        return None
    line_px, dash_px, tol_px = std.line_width / res, std.dash_length / res, max(1.5, p.width_tolerance / res)
    centre, u, v = _blob_frame(c.pixels)
    k = int(round(2 * line_px)) | 1
    for second in (False, True):
        image, a0, b0 = _resample(c.pixels, centre, u, v)
        wide = cv2.morphologyEx(image, cv2.MORPH_OPEN, np.ones((k, 1), np.uint8)) > 0
        if wide.sum() * res ** 2 < p.fused_min_area:
            return None
        if not second:
            # the blob's own axis leans where the dash sits off the bar's centre line; the bar's
            # axis is the lines' heading (they are parallel): the second pass works in its frame
            bb, aa = np.nonzero(wide)
            _, u, v = _blob_frame(centre + (aa + a0)[:, None] * u + (bb + b0)[:, None] * v)
    # a pixel beside the wide part's staircase edge is not a stub
    wide = cv2.dilate(wide.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    found = [(s, d) for s in (1, -1)
             if (d := _stub_dash(image, wide, s, line_px, dash_px, tol_px, p.fused_min_stub / res)) is not None]
    if len(found) != 1:
        return None  # no stub, or one at each end (not one dash): leave the blob whole
    side, (start, end, b_mid) = found[0]
    rows = np.arange(int(np.ceil(b_mid - line_px / 2)), int(np.floor(b_mid + line_px / 2)) + 1)
    cols = np.arange(int(np.ceil(start)), int(np.floor(end)) + 1)
    inside = image[np.ix_(rows[(rows >= 0) & (rows < image.shape[0])], cols[(cols >= 0) & (cols < image.shape[1])])]
    if inside.sum() < p.min_painted * len(rows) * len(cols):
        return None  # the rectangle runs off the paint: no dash of the standard's length fits here
    d = c.pixels - centre
    a, b = d @ u - a0, d @ v - b0
    in_dash = (a >= start - 0.5) & (a <= end + 0.5) & (np.abs(b - b_mid) <= line_px / 2 + 0.5)
    in_wide = wide[np.clip(np.rint(b).astype(int), 0, wide.shape[0] - 1), np.clip(np.rint(a).astype(int), 0, wide.shape[1] - 1)]
    dash = _candidate(c.pixels[in_dash], raster, c)
    rest = _candidate(c.pixels[~(in_dash & ~in_wide)], raster, c)
    if ratio is not None:
        # the moment fit of a dash painted at one end only is pulled into the bar (3-9 cm on dev
        # seeds 69-98); its free end is a clean edge
        direction = side * np.array([np.cos(dash.heading), np.sin(dash.heading)]) * np.sign(
            np.cos(dash.heading) * u[0] + np.sin(dash.heading) * u[1])
        end_at = _free_end(ratio, raster, dash.centre, direction, dash.length / 2, p)
        if end_at is not None:
            dash.centre = dash.centre + (end_at - std.dash_length / 2) * direction
            dash.length = std.dash_length
    # the corners at the stub's free end are painted ends; the others lie in the other marking's paint
    along = (raster.to_pixel(dash.corners_xy()) - centre) @ u - a0
    dash.painted_corners = (np.abs(along - (end if side > 0 else start)) <= 0.15 / res) & ~c.truncated
    dash.fused = True
    return [dash, rest]


def _free_end(ratio, raster, centre, direction, half: float, p: MarkingParams, step: float = 0.005):
    """Distance from ``centre`` along ``direction`` at which the brightness ratio (bilinear along the
    dash's axis) last falls below the middle of the paint's level (inside the end) and the road's
    (beyond it), searched within ``p.fused_end_reach`` of ``half`` (the paint's level from the third
    inside that, the road's from the third beyond); None where the profile shows no paint edge
    (paint under ``min_contrast`` times the road, or no crossing)."""
    reach = p.fused_end_reach
    s = np.arange(half - reach, half + reach + step / 2, step)
    cr = raster.to_pixel(np.asarray(centre) + s[:, None] * np.asarray(direction))
    ny, nx = ratio.shape
    c0, r0 = np.floor(cr[:, 0]).astype(int), np.floor(cr[:, 1]).astype(int)
    if c0.min() < 0 or r0.min() < 0 or c0.max() + 1 >= nx or r0.max() + 1 >= ny:
        return None
    fc, fr = cr[:, 0] - c0, cr[:, 1] - r0
    vals = (ratio[r0, c0] * (1 - fc) * (1 - fr) + ratio[r0, c0 + 1] * fc * (1 - fr)
            + ratio[r0 + 1, c0] * (1 - fc) * fr + ratio[r0 + 1, c0 + 1] * fc * fr)
    if not np.isfinite(vals).all():
        return None
    paint, road = np.median(vals[s <= half - reach / 3]), np.median(vals[s >= half + reach / 3])
    if paint < p.min_contrast * road:
        return None
    mid = (paint + road) / 2
    # the outermost fall from paint to road (blended passes leave holes inside the end)
    down = np.flatnonzero((vals[:-1] >= mid) & (vals[1:] < mid) & (s[1:] > half - reach / 2))
    if not len(down):
        return None
    i = down[-1] + 1
    return float(s[i - 1] + step * (vals[i - 1] - mid) / (vals[i - 1] - vals[i]))


def _candidate(pix: np.ndarray, raster, parent: Candidate) -> Candidate:
    res = raster.resolution
    centre_px, l_px, w_px, heading, rectangularity = fit_rectangle(pix)
    cand = Candidate(raster.to_xy([centre_px[0]], [centre_px[1]])[0], l_px * res, w_px * res, heading,
                     len(pix) * res ** 2, rectangularity, parent.vertices, 0.0, parent.truncated, pix)
    cand.painted_corners = np.full(4, not parent.truncated)
    return cand


def split_fused_candidates(cands: list[Candidate], raster, p: MarkingParams, ratio=None) -> list[Candidate]:
    """Every candidate, with each fused dash split from the marking it touches (see the module docstring).

    Parameters
    ----------
    cands : list of Candidate
        Candidates of one raster.
    raster : TopDownRaster
        Their raster.
    p : MarkingParams
        Passed to :func:`split_fused`.
    ratio : (ny, nx) array, optional
        Brightness over the local background, passed to :func:`split_fused`.

    Returns
    -------
    list of Candidate
        The candidates, a split one replaced by its dash and its rest.
    """
    out = []
    for c in cands:
        parts = split_fused(c, raster, p, ratio)
        out.extend(parts if parts else [c])
    return out
