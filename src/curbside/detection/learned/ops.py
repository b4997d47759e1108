"""Point-set operators of PointNet++ / PV-RCNN in plain torch: FPS, ball query, grouping, BEV sampling,
rotated BEV IoU and NMS.

PV-RCNN and PointRCNN ship these as CUDA kernels (``pointnet2_stack``, ``iou3d_nms``); the frames here
hold tens of thousands of points and a few hundred keypoints, so vectorised torch on a CPU is fast
enough and needs no compiled extension. Boxes are (N, 7): centre x, y, z, length, width, height, yaw
about +Z (the convention of :mod:`curbside.detection.boxes`).
"""
from __future__ import annotations

import functools

import numpy as np
import torch
import torch.nn.functional as F


def farthest_point_sample(xyz: torch.Tensor, count: int, start: int = 0) -> torch.Tensor:
    """Indices of ``count`` points of ``xyz`` (N, 3) chosen by farthest point sampling.

    The first index is ``start``; each next one is the point farthest from all chosen so far (the
    first such point on a tie). With ``count >= N`` all indices come back (in FPS order). The loop
    is sequential by nature; it runs compiled (numba), as PointNet++'s CUDA kernel does on a GPU.

    Parameters
    ----------
    xyz : torch.Tensor
        (N, 3) points.
    count : int
        Points chosen.
    start : int
        Index of the first point chosen.

    Returns
    -------
    torch.Tensor
        (min(count, N),) long indices, in the order chosen.
    """
    n = xyz.shape[0]
    count = min(int(count), n)
    if count == 0:
        return torch.empty(0, dtype=torch.long)
    pts = np.ascontiguousarray(xyz.detach().to(torch.float32).numpy())
    return torch.from_numpy(_fps_kernel()(pts, count, int(start)))


@functools.lru_cache(maxsize=1)
def _fps_kernel():
    import numba

    @numba.njit(cache=True, nogil=True)
    def fps(pts, count, start):
        n = pts.shape[0]
        out = np.empty(count, dtype=np.int64)
        dist = np.full(n, np.inf, dtype=np.float32)
        idx = start
        for k in range(count):
            out[k] = idx
            px, py, pz = pts[idx, 0], pts[idx, 1], pts[idx, 2]
            best, best_i = np.float32(-1.0), 0
            for i in range(n):
                dx, dy, dz = pts[i, 0] - px, pts[i, 1] - py, pts[i, 2] - pz
                d = dx * dx + dy * dy + dz * dz
                if d < dist[i]:
                    dist[i] = d
                if dist[i] > best:
                    best, best_i = dist[i], i
            idx = best_i
        return out

    return fps


def ball_query(centres: torch.Tensor, points: torch.Tensor, radius: float, samples: int) -> tuple[torch.Tensor, torch.Tensor]:
    """For each centre (M, 3), up to ``samples`` indices of ``points`` (N, 3) within ``radius``.

    Where more than ``samples`` lie within the radius the nearest are kept (the CUDA kernel keeps the first
    found; nearest does not depend on the points' order).

    Parameters
    ----------
    centres : torch.Tensor
        (M, 3) query centres.
    points : torch.Tensor
        (N, 3) points searched.
    radius : float
        Search radius (m).
    samples : int
        Most neighbours per centre.

    Returns
    -------
    tuple of torch.Tensor
        (idx (M, samples) long, valid (M, samples) bool).
    """
    m = centres.shape[0]
    if points.shape[0] == 0 or m == 0:
        return torch.zeros(m, samples, dtype=torch.long), torch.zeros(m, samples, dtype=torch.bool)
    within = squared_distances(centres, points) <= radius * radius
    rows, cols = torch.nonzero(within, as_tuple=True)
    counts = torch.bincount(rows, minlength=m)
    rank = torch.arange(rows.numel()) - (torch.cumsum(counts, 0) - counts)[rows]
    idx = torch.zeros(m, samples, dtype=torch.long)
    valid = torch.zeros(m, samples, dtype=torch.bool)
    few = counts[rows] <= samples  # all of a centre's neighbours fit: no ranking by distance needed
    idx[rows[few], rank[few]] = cols[few]
    valid[rows[few], rank[few]] = True
    crowded = torch.nonzero(counts > samples).flatten()
    if crowded.numel():
        # the nearest ``samples`` of the neighbours, among the crowded centres' neighbours only
        sub = torch.isin(rows, crowded)
        r_sub, c_sub = rows[sub], cols[sub]
        d2 = ((centres[r_sub] - points[c_sub]) ** 2).sum(dim=1)
        order = torch.argsort(r_sub.double() * (radius * radius + 1.0) + d2.double())
        r_sub, c_sub = r_sub[order], c_sub[order]
        sub_counts = torch.bincount(r_sub, minlength=m)
        rank_sub = torch.arange(r_sub.numel()) - (torch.cumsum(sub_counts, 0) - sub_counts)[r_sub]
        keep = rank_sub < samples
        idx[r_sub[keep], rank_sub[keep]] = c_sub[keep]
        valid[r_sub[keep], rank_sub[keep]] = True
    return idx, valid


def squared_distances(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(M, N) squared distances between rows of ``a`` (M, D) and ``b`` (N, D), by one matrix product.

    Parameters
    ----------
    a : torch.Tensor
        (M, D) rows.
    b : torch.Tensor
        (N, D) rows.

    Returns
    -------
    torch.Tensor
        (M, N) squared distances, clamped at 0 (rounding).
    """
    d2 = (a * a).sum(dim=1)[:, None] + (b * b).sum(dim=1)[None, :] - 2.0 * (a @ b.t())
    return d2.clamp_(min=0.0)


def group(features: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Gather rows of ``features`` (N, C) at ``idx`` (M, S): (M, S, C).

    Parameters
    ----------
    features : torch.Tensor
        (N, C) per-point features.
    idx : torch.Tensor
        (M, S) long indices into the rows.

    Returns
    -------
    torch.Tensor
        (M, S, C) the rows gathered.
    """
    return features[idx.reshape(-1)].reshape(*idx.shape, features.shape[1])


def masked_max(x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Max over dim 1 of ``x`` (M, S, C) where ``valid`` (M, S); an empty group gives zeros.

    Parameters
    ----------
    x : torch.Tensor
        (M, S, C) grouped features.
    valid : torch.Tensor
        (M, S) bool, the members that count.

    Returns
    -------
    torch.Tensor
        (M, C) the maximum over the valid members.
    """
    x = x.masked_fill(~valid[..., None], float("-inf"))
    out = x.max(dim=1).values
    return torch.where(torch.isfinite(out), out, torch.zeros_like(out))


def bev_sample(feature_map: torch.Tensor, xy: torch.Tensor, origin: tuple[float, float], cell: float) -> torch.Tensor:
    """Bilinear samples of a BEV map (C, H, W) at metric points ``xy`` (M, 2): (M, C).

    Rows run along y, columns along x; cell (0, 0) has its centre at ``origin + cell / 2``.

    Parameters
    ----------
    feature_map : torch.Tensor
        (C, H, W) map.
    xy : torch.Tensor
        (M, 2) metric positions.
    origin : tuple of float
        (x, y) of the map's lower corner (m).
    cell : float
        The map's cell size (m).

    Returns
    -------
    torch.Tensor
        (M, C) samples (0 outside the map).
    """
    c, h, w = feature_map.shape
    gx = (xy[:, 0] - origin[0]) / cell / w * 2 - 1
    gy = (xy[:, 1] - origin[1]) / cell / h * 2 - 1
    grid = torch.stack([gx, gy], dim=1).view(1, 1, -1, 2).to(feature_map.dtype)
    return F.grid_sample(feature_map[None], grid, align_corners=False).view(c, -1).t()


def box_corners_bev(boxes: torch.Tensor) -> torch.Tensor:
    """BEV corners (N, 4, 2) of boxes (N, 7), counter-clockwise.

    Parameters
    ----------
    boxes : torch.Tensor
        (N, 7) x y z length width height yaw.

    Returns
    -------
    torch.Tensor
        (N, 4, 2) corner x y.
    """
    cos, sin = torch.cos(boxes[:, 6]), torch.sin(boxes[:, 6])
    half_l, half_w = boxes[:, 3] / 2, boxes[:, 4] / 2
    lx = torch.stack([half_l, -half_l, -half_l, half_l], dim=1)
    ly = torch.stack([half_w, half_w, -half_w, -half_w], dim=1)
    x = boxes[:, None, 0] + lx * cos[:, None] - ly * sin[:, None]
    y = boxes[:, None, 1] + lx * sin[:, None] + ly * cos[:, None]
    return torch.stack([x, y], dim=2)


def _inside(points: torch.Tensor, corners: torch.Tensor) -> torch.Tensor:
    """(P, K) mask: points (P, K, 2) inside the convex counter-clockwise quads (P, 4, 2) (boundary counts)."""
    a = corners[:, None, :, :]
    b = torch.roll(corners, -1, dims=1)[:, None, :, :]
    p = points[:, :, None, :]
    cross = (b[..., 0] - a[..., 0]) * (p[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (p[..., 0] - a[..., 0])
    return (cross >= -1e-6).all(dim=2)


def _edge_intersections(ca: torch.Tensor, cb: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Crossings of the 4 edges of quads ``ca`` with the 4 edges of ``cb`` (P, 4, 2): points (P, 16, 2), mask."""
    a1, a2 = ca[:, :, None, :], torch.roll(ca, -1, dims=1)[:, :, None, :]
    b1, b2 = cb[:, None, :, :], torch.roll(cb, -1, dims=1)[:, None, :, :]
    da, db = a2 - a1, b2 - b1
    denom = da[..., 0] * db[..., 1] - da[..., 1] * db[..., 0]
    diff = b1 - a1
    safe = torch.where(denom.abs() < 1e-12, torch.ones_like(denom), denom)
    t = (diff[..., 0] * db[..., 1] - diff[..., 1] * db[..., 0]) / safe
    u = (diff[..., 0] * da[..., 1] - diff[..., 1] * da[..., 0]) / safe
    ok = (denom.abs() >= 1e-12) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    pts = a1 + t[..., None] * da
    return pts.reshape(ca.shape[0], 16, 2), ok.reshape(ca.shape[0], 16)


def bev_intersection_area(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Exact overlap area of paired rotated rectangles ``a`` and ``b`` (P, 7) in BEV: (P,).

    The overlap of two convex quads is the convex polygon of the corners of each inside the other
    and the edge crossings; its vertices are ordered by angle about their mean and summed by the
    shoelace formula.

    Parameters
    ----------
    a : torch.Tensor
        (P, 7) boxes.
    b : torch.Tensor
        (P, 7) boxes, paired row by row with ``a``.

    Returns
    -------
    torch.Tensor
        (P,) overlap areas, m^2.
    """
    ca, cb = box_corners_bev(a), box_corners_bev(b)
    cross, cross_ok = _edge_intersections(ca, cb)
    pts = torch.cat([ca, cb, cross], dim=1)
    ok = torch.cat([_inside(ca, cb), _inside(cb, ca), cross_ok], dim=1)
    count = ok.sum(dim=1, keepdim=True).clamp(min=1)
    centre = (pts * ok[..., None]).sum(dim=1) / count
    rel = pts - centre[:, None, :]
    angle = torch.atan2(rel[..., 1], rel[..., 0]).masked_fill(~ok, 1e9)
    order = torch.argsort(angle, dim=1)
    rel = torch.gather(rel, 1, order[..., None].expand(-1, -1, 2))
    ok = torch.gather(ok, 1, order)
    first = rel[:, :1, :].expand_as(rel)
    rel = torch.where(ok[..., None], rel, first)  # unused slots repeat the first vertex: they add no area
    nxt = torch.roll(rel, -1, dims=1)
    area = 0.5 * (rel[..., 0] * nxt[..., 1] - rel[..., 1] * nxt[..., 0]).sum(dim=1)
    return torch.where(ok.sum(dim=1) >= 3, area.abs(), torch.zeros_like(area))


def paired_iou3d(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Exact 3D IoU of paired upright boxes ``a[i]``, ``b[i]`` (P, 7): (P,).

    Parameters
    ----------
    a : torch.Tensor
        (P, 7) boxes.
    b : torch.Tensor
        (P, 7) boxes, paired row by row with ``a``.

    Returns
    -------
    torch.Tensor
        (P,) 3D IoU in [0, 1].
    """
    if a.shape[0] == 0:
        return a.new_zeros(0)
    inter_bev = bev_intersection_area(a, b)
    top = torch.minimum(a[:, 2] + a[:, 5] / 2, b[:, 2] + b[:, 5] / 2)
    bottom = torch.maximum(a[:, 2] - a[:, 5] / 2, b[:, 2] - b[:, 5] / 2)
    inter = inter_bev * (top - bottom).clamp(min=0)
    union = a[:, 3] * a[:, 4] * a[:, 5] + b[:, 3] * b[:, 4] * b[:, 5] - inter
    return inter / union.clamp(min=1e-9)


def iou3d_matrix(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Exact 3D IoU of every box of ``a`` (N, 7) with every box of ``b`` (M, 7): (N, M).

    Parameters
    ----------
    a : torch.Tensor
        (N, 7) boxes.
    b : torch.Tensor
        (M, 7) boxes.

    Returns
    -------
    torch.Tensor
        (N, M) 3D IoU in [0, 1].
    """
    n, m = a.shape[0], b.shape[0]
    if n == 0 or m == 0:
        return a.new_zeros(n, m)
    out = a.new_zeros(n, m)
    # only pairs whose circumcircles meet can overlap
    reach = torch.hypot(a[:, 3], a[:, 4])[:, None] / 2 + torch.hypot(b[:, 3], b[:, 4])[None, :] / 2
    near = torch.cdist(a[:, :2], b[:, :2]) < reach
    i, j = torch.nonzero(near, as_tuple=True)
    if i.numel():
        out[i, j] = paired_iou3d(a[i], b[j])
    return out


def nms_rotated(boxes: torch.Tensor, scores: torch.Tensor, iou_threshold: float) -> torch.Tensor:
    """Greedy non-maximum suppression on 3D IoU: indices kept, by falling score.

    Parameters
    ----------
    boxes : torch.Tensor
        (N, 7) boxes.
    scores : torch.Tensor
        (N,) scores.
    iou_threshold : float
        A box overlapping a kept one by more than this is dropped.

    Returns
    -------
    torch.Tensor
        (K,) long indices of the kept boxes, highest score first.
    """
    order = torch.argsort(scores, descending=True)
    if order.numel() == 0:
        return order
    iou = iou3d_matrix(boxes[order], boxes[order])
    keep = torch.ones(order.numel(), dtype=torch.bool)
    for k in range(order.numel()):
        if keep[k]:
            keep[k + 1:] &= iou[k, k + 1:] <= iou_threshold
    return order[keep]


def nms_per_class(boxes: torch.Tensor, scores: torch.Tensor, labels: torch.Tensor, iou_threshold: float) -> torch.Tensor:
    """:func:`nms_rotated` within each class (a car never suppresses a pedestrian).

    Parameters
    ----------
    boxes : torch.Tensor
        (K, 7) boxes.
    scores : torch.Tensor
        (K,) scores.
    labels : torch.Tensor
        (K,) class indices.
    iou_threshold : float
        A box overlapping a kept one of its class by more than this IoU is suppressed.

    Returns
    -------
    torch.Tensor
        Long indices kept, grouped by class in the order ``labels.unique()`` gives, by falling score within a class.
    """
    keep = [torch.zeros(0, dtype=torch.long)]
    for c in labels.unique():
        idx = torch.nonzero(labels == c).flatten()
        keep.append(idx[nms_rotated(boxes[idx], scores[idx], iou_threshold)])
    return torch.cat(keep)


def points_in_boxes(xyz: torch.Tensor, boxes: torch.Tensor, margin: float = 0.0) -> torch.Tensor:
    """Index of the box (M, 7) holding each point (N, 3), -1 for none: (N,) long (first box wins).

    Parameters
    ----------
    xyz : torch.Tensor
        (N, 3) points.
    boxes : torch.Tensor
        (M, 7) boxes.
    margin : float
        Grows each box by this on every side, m.

    Returns
    -------
    torch.Tensor
        (N,) long box index per point, -1 outside every box.
    """
    n = xyz.shape[0]
    if boxes.shape[0] == 0 or n == 0:
        return torch.full((n,), -1, dtype=torch.long)
    local = to_box_frame(xyz, boxes)  # (M, N, 3)
    half = boxes[:, None, 3:6] / 2 + margin
    inside = (local.abs() <= half).all(dim=2)  # (M, N)
    any_in = inside.any(dim=0)
    first = torch.argmax(inside.to(torch.uint8), dim=0)
    return torch.where(any_in, first, torch.full_like(first, -1))


def to_box_frame(xyz: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """Points (N, 3) in the frame of each box (M, 7): (M, N, 3), x along the box length.

    Parameters
    ----------
    xyz : torch.Tensor
        (N, 3) points.
    boxes : torch.Tensor
        (M, 7) boxes.

    Returns
    -------
    torch.Tensor
        (M, N, 3) coordinates relative to each box's centre, turned by its yaw.
    """
    d = xyz[None, :, :] - boxes[:, None, :3]
    cos, sin = torch.cos(boxes[:, 6])[:, None], torch.sin(boxes[:, 6])[:, None]
    x = d[..., 0] * cos + d[..., 1] * sin
    y = -d[..., 0] * sin + d[..., 1] * cos
    return torch.stack([x, y, d[..., 2]], dim=2)


def three_nn_interpolate(targets: torch.Tensor, sources: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
    """PointNet++ feature propagation: features (M, C) at ``sources`` (M, 3) carried to ``targets`` (N, 3)
    by inverse-distance weights of the three nearest sources: (N, C).

    Parameters
    ----------
    targets : torch.Tensor
        (N, 3) points the features are carried to.
    sources : torch.Tensor
        (M, 3) points holding the features.
    features : torch.Tensor
        (M, C) features of the sources.

    Returns
    -------
    torch.Tensor
        (N, C) interpolated features.
    """
    k = min(3, sources.shape[0])
    if k == 0:
        return features.new_zeros(targets.shape[0], features.shape[1])
    d2, idx = torch.topk(squared_distances(targets, sources), k, dim=1, largest=False)
    w = 1.0 / (d2 + 1e-4)
    w = w / w.sum(dim=1, keepdim=True)
    return (features[idx] * w[..., None]).sum(dim=1)
