"""A point-based two-stage detector in the spirit of PointRCNN (Shi, Wang and Li, CVPR 2019), CPU sized.

Stage one segments the points into foreground per class with a small PointNet++ (two set
abstraction levels, two feature propagation levels) and lets every foreground point propose the
box it belongs to (centre offset, size, yaw); proposals are thinned by NMS. Stage two pools, for
each proposal, the points inside it (enlarged) with their stage-one features and foreground score,
turns them into the proposal's canonical frame, and a PointNet predicts a confidence and the box
residuals. Differences from the paper, for a CPU and this scene: points on the ground (below
``GROUND_CUT`` above a coarse ground map) are dropped before stage one, at most ``MAX_POINTS`` are
kept, and the box is regressed directly instead of by PointRCNN's bins.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .bev import Grid, full_grid, ground_map, sample_ground
from .config import CLASS_SIZES, YAW_PERIOD_FACTOR, LearnedConfig
from .ops import farthest_point_sample, nms_per_class, three_nn_interpolate, to_box_frame
from .pvrcnn import GroupedMLP
from .targets import decode_residuals

GROUND_CUT = 0.15  # m above the ground map: lower points are ground and not segmented
MAX_POINTS = 6000
SA1_CENTRES, SA2_CENTRES = 768, 192
POOL_POINTS = 48
ENLARGE = 0.4  # m added around a proposal when its points are pooled


def _mlp(*sizes: int) -> nn.Sequential:
    layers = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers)


class PointBackbone(nn.Module):
    """PointNet++ on the above-ground points: per-point features (N, 64)."""

    def __init__(self):
        super().__init__()
        self.embed = _mlp(3, 32)
        self.sa1 = GroupedMLP(32, 64, 0.8)
        self.sa2 = GroupedMLP(64, 128, 2.4)
        self.fp2 = _mlp(128 + 64, 64)
        self.fp1 = _mlp(64 + 32, 64)

    def forward(self, xyz: torch.Tensor, feats: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        e = self.embed(feats)
        start = 0 if generator is None else int(torch.randint(xyz.shape[0], (1,), generator=generator))
        i1 = farthest_point_sample(xyz, SA1_CENTRES, start)
        c1 = xyz[i1]
        f1 = self.sa1(c1, xyz, e)
        i2 = farthest_point_sample(c1, SA2_CENTRES)
        c2 = c1[i2]
        f2 = self.sa2(c2, c1, f1)
        g1 = self.fp2(torch.cat([three_nn_interpolate(c1, c2, f2), f1], dim=1))
        return self.fp1(torch.cat([three_nn_interpolate(xyz, c1, g1), e], dim=1))


class PointRCNN(nn.Module):
    """Point-wise segmentation and proposals, then canonical refinement: ``detect(points)``."""

    name = "pointrcnn"

    def __init__(self, cfg: LearnedConfig | None = None):
        super().__init__()
        self.cfg = cfg or LearnedConfig()
        classes = len(CLASS_SIZES)
        self.backbone = PointBackbone()
        self.seg = nn.Linear(64, classes)
        self.box = nn.Linear(64, 8)  # dx dy dz to the centre, log l w h, sin / cos (k yaw)
        nn.init.constant_(self.seg.bias, -2.19)
        self.pool_mlp = _mlp(3 + 2 + 64, 64, 128)
        self.head = nn.Sequential(_mlp(128, 128), nn.Dropout(0.2))
        self.confidence = nn.Linear(128, 1)
        self.refine = nn.Linear(128, 7)
        nn.init.zeros_(self.refine.weight)
        nn.init.zeros_(self.refine.bias)

    def select(self, points: torch.Tensor, grid: Grid, generator: torch.Generator | None = None):
        """Above-ground points in the grid (at most MAX_POINTS, a random subset beyond): xyz, (h, reflectance)."""
        inside = ((points[:, 0] >= grid.x0) & (points[:, 0] < grid.x1) & (points[:, 1] >= grid.y0) & (points[:, 1] < grid.y1))
        pts = points[inside]
        ground = ground_map(pts, grid, self.cfg.ground_cell)
        h = pts[:, 2] - sample_ground(ground, pts[:, :2], grid, self.cfg.ground_cell)
        keep = torch.nonzero(h > GROUND_CUT).flatten()
        if keep.numel() > MAX_POINTS:
            keep = keep[torch.randperm(keep.numel(), generator=generator)[:MAX_POINTS]]
        return pts[keep, :3], torch.stack([h[keep], pts[keep, 3]], dim=1), ground

    def stage1(self, xyz, hr, generator=None):
        """Per-point features (N, 64), class logits (N, classes) and box codes (N, 8)."""
        feats = self.backbone(xyz, torch.cat([hr, (xyz[:, 2:3] + 50.0) / 5.0], dim=1), generator)
        return feats, self.seg(feats), self.box(feats)

    def decode(self, xyz: torch.Tensor, code: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        dims = torch.tensor(CLASS_SIZES)[labels] * torch.exp(code[:, 3:6].clamp(-3, 3))
        k = torch.tensor(YAW_PERIOD_FACTOR, dtype=torch.float32)[labels]
        yaw = torch.atan2(code[:, 6], code[:, 7]) / k
        return torch.cat([xyz + code[:, :3], dims, yaw[:, None]], dim=1)

    def proposals(self, xyz, logits, code, count: int, threshold: float):
        """Boxes proposed by the foreground points, thinned by NMS: boxes, scores, labels."""
        score, labels = torch.sigmoid(logits).max(dim=1)
        fg = torch.nonzero(score > threshold).flatten()
        if fg.numel() == 0:
            return xyz.new_zeros(0, 7), xyz.new_zeros(0), labels[:0]
        fg = fg[torch.argsort(score[fg], descending=True)[:512]]
        boxes = self.decode(xyz[fg], code[fg], labels[fg])
        keep = nms_per_class(boxes, score[fg], labels[fg], 0.3)
        keep = keep[torch.argsort(score[fg][keep], descending=True)[:count]]
        return boxes[keep], score[fg][keep], labels[fg][keep]

    def refine_rois(self, rois, xyz, hr, feats, seg_score):
        """Canonical point pooling per RoI, then confidence logits (R,), boxes (R, 7) and residuals (R, 7)."""
        if rois.shape[0] == 0:
            return rois.new_zeros(0), rois, rois
        local = to_box_frame(xyz, rois)  # (R, N, 3)
        half = rois[:, None, 3:6] / 2 + ENLARGE
        inside = (local.abs() <= half).all(dim=2)
        # the POOL_POINTS points of each RoI nearest its centre (an RoI with fewer repeats none: masked)
        d = (local ** 2).sum(dim=2).masked_fill(~inside, float("inf"))
        k = min(POOL_POINTS, xyz.shape[0])
        dn, idx = torch.topk(d, k, dim=1, largest=False)
        valid = torch.isfinite(dn)
        rel = torch.gather(local, 1, idx[..., None].expand(-1, -1, 3)) / (rois[:, None, 3:6] / 2 + ENLARGE)
        x = torch.cat([rel, hr[idx], feats[idx] * seg_score[idx][..., None]], dim=2)
        x = self.pool_mlp(x).masked_fill(~valid[..., None], float("-inf")).max(dim=1).values
        x = self.head(torch.where(torch.isfinite(x), x, torch.zeros_like(x)))
        res = self.refine(x)
        return self.confidence(x)[:, 0], decode_residuals(rois, res), res

    @torch.no_grad()
    def detect(self, points: torch.Tensor, grid: Grid | None = None):
        """Boxes (M, 7), scores (M,), labels (M,) for one frame of points (N, 4) (eval mode)."""
        cfg = self.cfg
        xyz, hr, _ = self.select(points, grid or full_grid(cfg))
        if xyz.shape[0] < 4:
            return xyz.new_zeros(0, 7), xyz.new_zeros(0), torch.zeros(0, dtype=torch.long)
        feats, logits, code = self.stage1(xyz, hr)
        rois, roi_scores, labels = self.proposals(xyz, logits, code, cfg.proposals, max(cfg.score_threshold, 0.1))
        if rois.shape[0] == 0:
            return rois, roi_scores, labels
        conf, boxes, _ = self.refine_rois(rois, xyz, hr, feats, torch.sigmoid(logits).max(dim=1).values)
        scores = torch.sqrt(roi_scores * torch.sigmoid(conf))
        keep = nms_per_class(boxes, scores, labels, cfg.nms_iou)
        return boxes[keep], scores[keep], labels[keep]


def pointrcnn_losses(model: PointRCNN, points, boxes, labels, grid: Grid, generator: torch.Generator) -> dict:
    """Losses of one window: point segmentation focal loss and box-code L1 on foreground points (stage one),
    IoU-guided confidence BCE and residual L1 (stage two)."""
    from .losses import binary_focal, masked_l1
    from .ops import points_in_boxes
    from .targets import jitter_boxes, roi_targets

    xyz, hr, _ = model.select(points, grid, generator)
    if xyz.shape[0] < 4:
        return {"segmentation": points.new_zeros((), requires_grad=True)}
    feats, logits, code = model.stage1(xyz, hr, generator)
    owner = points_in_boxes(xyz, boxes, margin=0.05)
    fg = owner >= 0
    seg_t = torch.zeros_like(logits)
    seg_t[fg, labels[owner[fg]]] = 1.0
    out = {"segmentation": binary_focal(logits, seg_t)}
    code_t = torch.zeros(xyz.shape[0], 8)
    if bool(fg.any()):
        gb, gl = boxes[owner[fg]], labels[owner[fg]]
        k = torch.tensor(YAW_PERIOD_FACTOR, dtype=torch.float32)[gl]
        code_t[fg] = torch.cat([gb[:, :3] - xyz[fg], torch.log(gb[:, 3:6] / torch.tensor(CLASS_SIZES)[gl]),
                                torch.sin(k * gb[:, 6])[:, None], torch.cos(k * gb[:, 6])[:, None]], dim=1)
    out["box"] = masked_l1(code, code_t, fg)
    with torch.no_grad():
        props, _, _ = model.proposals(xyz, logits, code, 32, 0.1)
        rois = torch.cat([props, jitter_boxes(boxes, generator)], dim=0)
        rois[:, 3:6] = rois[:, 3:6].clamp(min=0.1)
        _, conf_t, roi_fg, res_t = roi_targets(rois, boxes)
    seg_score = torch.sigmoid(logits).max(dim=1).values.detach()
    conf, _, res = model.refine_rois(rois, xyz, hr, feats, seg_score)
    if rois.shape[0]:
        out["confidence"] = F.binary_cross_entropy_with_logits(conf, conf_t)
        out["refine"] = masked_l1(res, res_t, roi_fg)
    return out
