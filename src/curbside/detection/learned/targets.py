"""Training targets: centre heatmaps and box codes for stage one, IoU-matched residuals for the RoI head."""
from __future__ import annotations

import math

import torch

from .bev import REG_CHANNELS, Encoded, sample_ground
from .config import CLASS_SIZES, YAW_PERIOD_FACTOR, LearnedConfig
from .ops import iou3d_matrix


def heatmap_targets(enc: Encoded, cfg: LearnedConfig, boxes: torch.Tensor, labels: torch.Tensor):
    """Gaussian centre heatmap (classes, H, W), and for each box inside the window its cell (rows, cols),
    label and regression code (K, REG_CHANNELS).

    Parameters
    ----------
    enc : Encoded
        Stage one's output (heatmap shape, grid, ground map).
    cfg : LearnedConfig
        Gives the ground map's cell size.
    boxes : torch.Tensor
        (G, 7) truth boxes.
    labels : torch.Tensor
        (G,) class indices.

    Returns
    -------
    tuple of torch.Tensor
        (heatmap (classes, H, W), rows (K,), cols (K,), labels (K,), code (K, REG_CHANNELS)).
    """
    classes, h, w = enc.heatmap.shape
    cell = 2 * enc.grid.pillar
    fx = (boxes[:, 0] - enc.grid.x0) / cell
    fy = (boxes[:, 1] - enc.grid.y0) / cell
    inside = (fx >= 0) & (fx < w) & (fy >= 0) & (fy < h)
    boxes, labels, fx, fy = boxes[inside], labels[inside], fx[inside], fy[inside]
    cols, rows = fx.long(), fy.long()
    heat = torch.zeros(classes, h, w)
    yy, xx = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    for k in range(boxes.shape[0]):
        sigma = max(0.5, float(min(boxes[k, 3], boxes[k, 4])) / cell / 3.0)
        r0, r1 = max(0, int(rows[k]) - 4), min(h, int(rows[k]) + 5)
        c0, c1 = max(0, int(cols[k]) - 6), min(w, int(cols[k]) + 7)
        d2 = (yy[r0:r1, c0:c1] - rows[k]) ** 2 + (xx[r0:r1, c0:c1] - cols[k]) ** 2
        g = torch.exp(-d2 / (2 * sigma * sigma))
        view = heat[labels[k], r0:r1, c0:c1]
        heat[labels[k], r0:r1, c0:c1] = torch.maximum(view, g)
    code = torch.zeros(boxes.shape[0], REG_CHANNELS)
    if boxes.shape[0]:
        ground = sample_ground(enc.ground, boxes[:, :2], enc.grid, cfg.ground_cell)
        sizes = torch.tensor(CLASS_SIZES)[labels]
        k = torch.tensor(YAW_PERIOD_FACTOR, dtype=torch.float32)[labels]
        code[:, 0] = fx - cols.float() - 0.5
        code[:, 1] = fy - rows.float() - 0.5
        code[:, 2] = boxes[:, 2] - ground
        code[:, 3:6] = torch.log(boxes[:, 3:6] / sizes)
        code[:, 6] = torch.sin(k * boxes[:, 6])
        code[:, 7] = torch.cos(k * boxes[:, 6])
    return heat, rows, cols, labels, code


def nearest_equivalent(gt: torch.Tensor, ref_yaw: torch.Tensor) -> torch.Tensor:
    """The same boxes ``gt`` (K, 7) written with the yaw nearest ``ref_yaw`` (K,): turns by multiples of
    pi/2 (length and width swapped for odd quarter turns) leave an upright box the same set.

    Parameters
    ----------
    gt : torch.Tensor
        (K, 7) boxes, x y z length width height yaw; not changed.
    ref_yaw : torch.Tensor
        (K,) the yaw each box is written nearest to (its RoI's).

    Returns
    -------
    torch.Tensor
        (K, 7) the same boxes, yaw within pi/4 of ``ref_yaw``.
    """
    quarter = torch.round((ref_yaw - gt[:, 6]) / (math.pi / 2))
    out = gt.clone()
    out[:, 6] = gt[:, 6] + quarter * (math.pi / 2)
    odd = (quarter.long() % 2) == 1
    out[odd, 3], out[odd, 4] = gt[odd, 4], gt[odd, 3]
    return out


def encode_residuals(rois: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Residuals (K, 7) of boxes ``gt`` against ``rois`` in each RoI's frame (PV-RCNN's canonical coding).

    Parameters
    ----------
    rois : torch.Tensor
        (K, 7) the RoI boxes.
    gt : torch.Tensor
        (K, 7) the box each RoI is regressed to (written first with the yaw nearest the RoI's).

    Returns
    -------
    torch.Tensor
        (K, 7): centre offset along and across the RoI's heading over its bird's-eye diagonal, height offset
        over its height, log size ratios, yaw difference.
    """
    gt = nearest_equivalent(gt, rois[:, 6])
    diag = torch.hypot(rois[:, 3], rois[:, 4])
    dx, dy = gt[:, 0] - rois[:, 0], gt[:, 1] - rois[:, 1]
    cos, sin = torch.cos(rois[:, 6]), torch.sin(rois[:, 6])
    return torch.stack([
        (dx * cos + dy * sin) / diag, (-dx * sin + dy * cos) / diag, (gt[:, 2] - rois[:, 2]) / rois[:, 5],
        torch.log(gt[:, 3] / rois[:, 3]), torch.log(gt[:, 4] / rois[:, 4]), torch.log(gt[:, 5] / rois[:, 5]),
        gt[:, 6] - rois[:, 6],
    ], dim=1)


def decode_residuals(rois: torch.Tensor, res: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`encode_residuals`.

    Parameters
    ----------
    rois : torch.Tensor
        (K, 7) the RoI boxes.
    res : torch.Tensor
        (K, 7) residuals in :func:`encode_residuals`' coding (log sizes clamped to [-2, 2]).

    Returns
    -------
    torch.Tensor
        (K, 7) boxes, yaw wrapped to [-pi, pi).
    """
    diag = torch.hypot(rois[:, 3], rois[:, 4])
    cos, sin = torch.cos(rois[:, 6]), torch.sin(rois[:, 6])
    lx, ly = res[:, 0] * diag, res[:, 1] * diag
    dims = rois[:, 3:6] * torch.exp(res[:, 3:6].clamp(-2, 2))
    yaw = rois[:, 6] + res[:, 6]
    yaw = torch.remainder(yaw + math.pi, 2 * math.pi) - math.pi
    return torch.stack([rois[:, 0] + lx * cos - ly * sin, rois[:, 1] + lx * sin + ly * cos, rois[:, 2] + res[:, 2] * rois[:, 5],
                        dims[:, 0], dims[:, 1], dims[:, 2], yaw], dim=1)


def roi_targets(rois: torch.Tensor, gt: torch.Tensor, fg_iou: float = 0.5, bg_iou: float = 0.25, hi_iou: float = 0.75):
    """For each RoI: its best 3D IoU with the truth, a confidence target (PV-RCNN: 0 below ``bg_iou``, 1 above
    ``hi_iou``, linear between), a foreground mask (IoU >= ``fg_iou``) and residuals to the matched box.

    Parameters
    ----------
    rois : torch.Tensor
        (R, 7) RoI boxes.
    gt : torch.Tensor
        (G, 7) truth boxes.
    fg_iou : float
        Smallest IoU of a foreground RoI.
    bg_iou : float
        IoU at and below which the confidence target is 0.
    hi_iou : float
        IoU at and above which the confidence target is 1.

    Returns
    -------
    tuple of torch.Tensor
        (best IoU (R,), confidence target (R,), foreground (R,) bool, residuals (R, 7)).
    """
    if gt.shape[0] == 0:
        zeros = rois.new_zeros(rois.shape[0])
        return zeros, zeros, zeros.bool(), rois.new_zeros(rois.shape[0], 7)
    iou = iou3d_matrix(rois, gt)
    best, index = iou.max(dim=1)
    conf = ((best - bg_iou) / (hi_iou - bg_iou)).clamp(0, 1)
    return best, conf, best >= fg_iou, encode_residuals(rois, gt[index])


def jitter_boxes(boxes: torch.Tensor, generator: torch.Generator, copies: int = 2) -> torch.Tensor:
    """Noisy copies of the truth boxes, RoIs the second stage trains on from the first step on.

    Parameters
    ----------
    boxes : torch.Tensor
        (G, 7) truth boxes.
    generator : torch.Generator
        Draws the noise.
    copies : int
        Noisy copies per box.

    Returns
    -------
    torch.Tensor
        (copies * G, 7) jittered boxes (centre, height, size and yaw noise).
    """
    if boxes.shape[0] == 0:
        return boxes.new_zeros(0, 7)
    b = boxes.repeat(copies, 1)
    n = b.shape[0]
    noise = torch.randn(n, 7, generator=generator)
    out = b.clone()
    out[:, 0:2] += noise[:, 0:2] * 0.15 * b[:, 3:5].mean(dim=1, keepdim=True).clamp(min=0.4)
    out[:, 2] += noise[:, 2] * 0.1 * b[:, 5]
    out[:, 3:6] *= torch.exp(noise[:, 3:6] * 0.08)
    out[:, 6] += noise[:, 6] * 0.15
    return out
