"""A two-stage point-voxel detector after PV-RCNN (Shi et al., CVPR 2020), sized for a CPU.

Stage one (:mod:`.bev`): voxel/pillar encoding, 2D BEV backbone, anchor-free heatmap proposals.
Stage two, as PV-RCNN:

1. keypoints by farthest point sampling among the points near the proposals (PV-RCNN++'s
   proposal-centric sampling, which the seed paper describes as sectorized keypoint sampling);
2. voxel set abstraction: each keypoint groups raw points and non-empty voxel (pillar) features in
   balls, and samples the BEV map bilinearly; the three are fused by a linear layer;
3. predicted keypoint weighting: a foreground score per keypoint scales its feature;
4. RoI-grid pooling: ``grid_size``^3 grid points in each proposal group keypoint features in two
   radii;
5. box refinement and IoU-guided confidence, two sibling heads on the pooled feature.
"""
from __future__ import annotations

import torch
import torch.nn as nn

from .bev import BEV_CHANNELS, PILLAR_CHANNELS, Encoded, Grid, Stage1, proposals
from .config import LearnedConfig
from .ops import ball_query, bev_sample, farthest_point_sample, group, masked_max, nms_per_class, points_in_boxes
from .targets import decode_residuals

KEYPOINT_CHANNELS = 64
GRID_CHANNELS = 16
RAW_RADIUS, PILLAR_RADIUS = 0.8, 1.2
GRID_RADII = (0.6, 1.2)
SAMPLES = 16
TRAIN_PROPOSALS = 32  # stage-one proposals a training window refines (besides the jittered truth)
LOCAL_KEYPOINTS = 64  # keypoints a RoI's grid points search among (its nearest)


class GroupedMLP(nn.Module):
    """PointNet layer on ball-query groups: MLP of (relative position / radius, source feature), max over the group.

    The first linear layer is split into a position part and a feature part so that the feature
    part runs once per source point instead of once per (centre, neighbour) pair."""

    def __init__(self, c_feat: int, c_out: int, radius: float, samples: int = SAMPLES):
        super().__init__()
        self.radius, self.samples = radius, samples
        self.pos = nn.Linear(3, c_out)
        self.feat = nn.Linear(c_feat, c_out, bias=False)
        self.out = nn.Linear(c_out, c_out)

    def forward(self, centres: torch.Tensor, src_xyz: torch.Tensor, src_feat: torch.Tensor, idx=None, valid=None) -> torch.Tensor:
        """Features (M, c_out) of ``centres`` (M, 3) from ``src_xyz`` (N, 3) and ``src_feat`` (N, c_feat).

        Parameters
        ----------
        centres : torch.Tensor
            (M, 3) group centres.
        src_xyz : torch.Tensor
            (N, 3) source points.
        src_feat : torch.Tensor
            (N, c_feat) source features.
        idx, valid : torch.Tensor, optional
            (M, S) neighbour indices and their mask, where already known; otherwise a ball query finds them.

        Returns
        -------
        torch.Tensor
            (M, c_out) features, max over each group (zeros when there is no source point).
        """
        if src_xyz.shape[0] == 0:
            return centres.new_zeros(centres.shape[0], self.out.out_features)
        if idx is None:
            idx, valid = ball_query(centres, src_xyz, self.radius, self.samples)
        rel = (group(src_xyz, idx) - centres[:, None, :]) / self.radius
        x = torch.relu(self.pos(rel) + group(self.feat(src_feat), idx))
        return masked_max(torch.relu(self.out(x)), valid)


class RoIHead(nn.Module):
    """Keypoints, voxel set abstraction, keypoint weighting, RoI-grid pooling, refinement and confidence."""

    def __init__(self, cfg: LearnedConfig):
        super().__init__()
        self.cfg = cfg
        self.sa_raw = GroupedMLP(2, 32, RAW_RADIUS)
        self.sa_pillar = GroupedMLP(PILLAR_CHANNELS, 32, PILLAR_RADIUS)
        self.fuse = nn.Sequential(nn.Linear(64 + BEV_CHANNELS, KEYPOINT_CHANNELS), nn.ReLU())
        self.weighting = nn.Sequential(nn.Linear(KEYPOINT_CHANNELS, 32), nn.ReLU(), nn.Linear(32, 1))
        self.grid_pool = nn.ModuleList(GroupedMLP(KEYPOINT_CHANNELS, GRID_CHANNELS, r) for r in GRID_RADII)
        flat = cfg.grid_size ** 3 * GRID_CHANNELS * len(GRID_RADII)
        self.shared = nn.Sequential(nn.Linear(flat, 128), nn.ReLU(), nn.Dropout(0.2), nn.Linear(128, 128), nn.ReLU())
        self.confidence = nn.Linear(128, 1)
        self.refine = nn.Linear(128, 7)
        nn.init.zeros_(self.refine.weight)
        nn.init.zeros_(self.refine.bias)

    def keypoints(self, enc: Encoded, rois: torch.Tensor, generator: torch.Generator | None = None):
        """Up to ``cfg.keypoints`` points by FPS among the above-ground points within reach of a RoI,
        and the masks of the points and pillars the set abstraction can reach from them.

        Parameters
        ----------
        enc : Encoded
            Stage one's output (points, heights, pillars).
        rois : torch.Tensor
            (R, 7) the RoIs.
        generator : torch.Generator, optional
            Draws FPS's first point (training); the first candidate where None.

        Returns
        -------
        kp : torch.Tensor
            (K, 3) keypoints (the RoIs' centres when no above-ground point is within reach).
        sources : tuple of torch.Tensor
            (N,) and (P,) bool masks of the points and pillars within reach of the keypoints.
        """
        pts, height = enc.points, enc.height
        reach = torch.hypot(rois[:, 3], rois[:, 4]) / 2 + 1.0
        gap = (torch.cdist(pts[:, :2], rois[:, :2]) - reach[None, :]).min(dim=1).values
        cand = torch.nonzero((gap < 0) & (height > 0.1)).flatten()
        pillar_gap = (torch.cdist(enc.pillar_xyz[:, :2], rois[:, :2]) - reach[None, :]).min(dim=1).values
        sources = (gap < RAW_RADIUS, pillar_gap < PILLAR_RADIUS + enc.grid.pillar)
        if cand.numel() == 0:
            return rois[:, :3].clone(), sources
        start = 0 if generator is None else int(torch.randint(cand.numel(), (1,), generator=generator))
        chosen = cand[farthest_point_sample(pts[cand, :3], self.cfg.keypoints, start)]
        return pts[chosen, :3], sources

    def keypoint_features(self, enc: Encoded, kp: torch.Tensor, sources=None):
        """Voxel set abstraction at keypoints ``kp`` (K, 3): fused features (K, C) and foreground logits (K,).
        ``sources``: masks of the points and pillars within reach (all when None).

        Parameters
        ----------
        enc : Encoded
            Stage one's output.
        kp : torch.Tensor
            (K, 3) keypoints.
        sources : tuple of torch.Tensor, optional
            Point and pillar masks of :meth:`keypoints`.

        Returns
        -------
        features : torch.Tensor
            (K, C) fused features (raw points, pillars, BEV), weighted by the foreground sigmoid.
        logits : torch.Tensor
            (K,) foreground logits.
        """
        pt_mask, pil_mask = sources if sources is not None else (slice(None), slice(None))
        pts = enc.points[pt_mask]
        raw = self.sa_raw(kp, pts[:, :3], torch.stack([enc.height[pt_mask], pts[:, 3]], dim=1))
        pil = self.sa_pillar(kp, enc.pillar_xyz[pil_mask], enc.pillar_features[pil_mask])
        g = enc.grid
        bev = bev_sample(enc.bev, kp[:, :2], (g.x0, g.y0), 2 * g.pillar)
        feat = self.fuse(torch.cat([raw, pil, bev], dim=1))
        logit = self.weighting(feat)[:, 0]
        return feat * torch.sigmoid(logit)[:, None], logit

    def grid_points(self, rois: torch.Tensor) -> torch.Tensor:
        """(R, G^3, 3) grid point positions inside each RoI.

        Parameters
        ----------
        rois : torch.Tensor
            (R, 7) the RoIs.

        Returns
        -------
        torch.Tensor
            (R, G^3, 3) cell centres of a G x G x G grid in each RoI (G = ``cfg.grid_size``).
        """
        g = self.cfg.grid_size
        t = (torch.arange(g, dtype=torch.float32) + 0.5) / g - 0.5
        local = torch.stack(torch.meshgrid(t, t, t, indexing="ij"), dim=-1).reshape(-1, 3)
        local = local[None] * rois[:, None, 3:6]
        cos, sin = torch.cos(rois[:, 6])[:, None], torch.sin(rois[:, 6])[:, None]
        x = local[..., 0] * cos - local[..., 1] * sin + rois[:, None, 0]
        y = local[..., 0] * sin + local[..., 1] * cos + rois[:, None, 1]
        return torch.stack([x, y, local[..., 2] + rois[:, None, 2]], dim=-1)

    def grid_neighbours(self, rois: torch.Tensor, grid: torch.Tensor, kp: torch.Tensor):
        """Nearest keypoints of each RoI grid point, searched among the RoI's ``LOCAL_KEYPOINTS`` nearest
        keypoints: indices into ``kp`` (R * G, S) and their distances squared.

        Parameters
        ----------
        rois : torch.Tensor
            (R, 7) the RoIs.
        grid : torch.Tensor
            (R, G, 3) their grid points (:meth:`grid_points`).
        kp : torch.Tensor
            (K, 3) keypoints.

        Returns
        -------
        idx : torch.Tensor
            (R * G, S) long indices into ``kp``, nearest first.
        d2 : torch.Tensor
            (R * G, S) their squared distances.
        """
        r, g = grid.shape[:2]
        m = min(LOCAL_KEYPOINTS, kp.shape[0])
        near = torch.topk(torch.cdist(rois[:, :2], kp[:, :2]), m, dim=1, largest=False).indices  # (R, M)
        local = kp[near]  # (R, M, 3)
        d2 = ((grid[:, :, None, :] - local[:, None, :, :]) ** 2).sum(dim=-1)  # (R, G, M)
        s = min(SAMPLES, m)
        d_near, li = torch.topk(d2, s, dim=2, largest=False)
        idx = torch.gather(near, 1, li.reshape(r, -1)).reshape(r * g, s)
        return idx, d_near.reshape(r * g, s)

    def forward(self, enc: Encoded, rois: torch.Tensor, generator: torch.Generator | None = None):
        """Confidence logits (R,), refined boxes (R, 7), residuals (R, 7), keypoints (K, 3) and their logits (K,).

        Parameters
        ----------
        enc : Encoded
            Stage one's output.
        rois : torch.Tensor
            (R, 7) the RoIs.
        generator : torch.Generator, optional
            Draws FPS's first point (training).

        Returns
        -------
        tuple of torch.Tensor
            (confidence logits (R,), refined boxes (R, 7), residuals (R, 7), keypoints (K, 3), keypoint
            foreground logits (K,)).
        """
        kp, sources = self.keypoints(enc, rois, generator)
        kp_feat, kp_logit = self.keypoint_features(enc, kp, sources)
        grid = self.grid_points(rois)
        idx, d2 = self.grid_neighbours(rois, grid, kp)
        flat = grid.reshape(-1, 3)
        pooled = torch.cat([pool(flat, kp, kp_feat, idx, d2 <= pool.radius ** 2) for pool in self.grid_pool], dim=1)
        x = self.shared(pooled.reshape(rois.shape[0], -1))
        res = self.refine(x)
        return self.confidence(x)[:, 0], decode_residuals(rois, res), res, kp, kp_logit


class PVRCNN(nn.Module):
    """The whole detector: ``detect(points)`` gives boxes, scores and labels for one frame."""

    name = "pvrcnn"

    def __init__(self, cfg: LearnedConfig | None = None):
        super().__init__()
        self.cfg = cfg or LearnedConfig()
        self.stage1 = Stage1(self.cfg)
        self.roi_head = RoIHead(self.cfg)

    @torch.no_grad()
    def detect(self, points: torch.Tensor, grid: Grid | None = None):
        """Boxes (M, 7), scores (M,), labels (M,) for one frame of points (N, 4) (eval mode).

        Parameters
        ----------
        points : torch.Tensor
            (N, 4) x y z reflectance, sensor frame.
        grid : Grid, optional
            The pillar grid; the whole detection range (:func:`.bev.full_grid`) where None.

        Returns
        -------
        tuple of torch.Tensor
            (boxes (M, 7), scores (M,): the geometric mean of the proposal's and the refined confidence,
            labels (M,)), after NMS per class.
        """
        from .bev import full_grid

        cfg = self.cfg
        enc = self.stage1(points, grid or full_grid(cfg))
        rois, roi_scores, labels = proposals(enc, cfg, cfg.proposals, cfg.score_threshold)
        if rois.shape[0] == 0:
            return rois, roi_scores, labels
        conf, boxes, _, _, _ = self.roi_head(enc, rois)
        scores = torch.sqrt(roi_scores * torch.sigmoid(conf))
        keep = nms_per_class(boxes, scores, labels, cfg.nms_iou)
        return boxes[keep], scores[keep], labels[keep]


def keypoint_labels(kp: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """1 for keypoints inside a truth box (enlarged by 0.1 m), else 0: the weighting's target.

    Parameters
    ----------
    kp : torch.Tensor
        (K, 3) keypoints.
    boxes : torch.Tensor
        (G, 7) truth boxes.

    Returns
    -------
    torch.Tensor
        (K,) float 0 / 1.
    """
    return (points_in_boxes(kp, boxes, margin=0.1) >= 0).float()


def pvrcnn_losses(model: PVRCNN, points, boxes, labels, grid: Grid, generator: torch.Generator) -> dict:
    """Losses of one training window: heatmap focal + box code L1 (stage one); keypoint foreground focal,
    IoU-guided confidence BCE and residual L1 on foreground RoIs (stage two).

    Parameters
    ----------
    model : PVRCNN
        The network being trained.
    points : torch.Tensor
        (N, 4) points of the window.
    boxes : torch.Tensor
        (G, 7) truth boxes in the window.
    labels : torch.Tensor
        (G,) class indices.
    grid : Grid
        The window's pillar grid.
    generator : torch.Generator
        Draws the jittered truth RoIs and the keypoint samples.

    Returns
    -------
    dict
        Loss name ("heatmap", "box", "keypoint", "confidence", "refine") -> scalar tensor.
    """
    import torch.nn.functional as F

    from .losses import binary_focal, centernet_focal, masked_l1
    from .targets import heatmap_targets, jitter_boxes, roi_targets

    cfg = model.cfg
    enc = model.stage1(points, grid)
    heat, rows, cols, _, code = heatmap_targets(enc, cfg, boxes, labels)
    pred_code = enc.regression[:, rows, cols].t()
    out = {"heatmap": centernet_focal(enc.heatmap, heat), "box": masked_l1(pred_code, code)}
    with torch.no_grad():
        props, _, _ = proposals(enc, cfg, TRAIN_PROPOSALS, 0.0)
        rois = torch.cat([props, jitter_boxes(boxes, generator)], dim=0)
        rois[:, 3:6] = rois[:, 3:6].clamp(min=0.1)
        _, conf_t, fg, res_t = roi_targets(rois, boxes)
    conf, _, res, kp, kp_logit = model.roi_head(enc, rois, generator)
    out["keypoint"] = binary_focal(kp_logit, keypoint_labels(kp, boxes))
    out["confidence"] = F.binary_cross_entropy_with_logits(conf, conf_t)
    out["refine"] = masked_l1(res, res_t, fg)
    return out
