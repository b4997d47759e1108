"""Training of the ``pointrcnn`` detector's refinement stage (:mod:`.pointrcnn`) on a CPU.

Stage one is training-free, so its proposals on every training frame are computed once: each frame
as recorded and ``augmented_copies`` times with the seed paper's augmentation (scaling, translation,
rotation; :func:`curbside.detection.augment.augment_frame`), each proposal cut into its canonical
crop (:func:`.pointrcnn.crop_inputs`) and matched to the truth box it covers (:func:`match_proposals`).
Then the refinement network trains on the crops in mini-batches (AdamW, cosine learning rate):

* residual loss: smooth L1 of the canonical residuals, on proposals matched to a box of their class;
* confidence loss: binary cross-entropy against the 3D IoU that the network's own refined box reaches
  (detached), mapped to [0, 1] around the class's AP threshold (car 0.7, pedestrian 0.55):
  ``clip((IoU - (t - 0.15)) / 0.3, 0, 1)``, so the score ranks boxes by how likely they count as hits.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ... import params as _params
from ...errors import DataError
from .config import CLASS_NAMES
from .train import optimiser_step

logger = logging.getLogger(__name__)

#: the AP threshold per class (evaluation.detection.THRESHOLDS): the confidence target is centred on it
IOU_THRESHOLDS = (0.7, 0.55)
#: a pedestrian proposal covers a truth pedestrian when their centres are this close, m
PED_MATCH_DISTANCE = 0.6
#: a car proposal covers a truth car when their bird's-eye IoU reaches this
CAR_MATCH_IOU = 0.05
#: weight of the residual loss beside the confidence loss
REFINE_WEIGHT = 0.3


@dataclass(frozen=True)
class RefineTrainParams:
    """Optimisation of the refinement stage (crops precomputed once, then mini-batches)."""

    epochs: int = field(default=16, metadata={"help": "passes over the training crops", "range": (1, 10_000)})
    batch: int = field(default=256, metadata={"help": "crops per optimiser step", "range": (1, 1_000_000)})
    lr: float = field(default=2e-3, metadata={"help": "peak learning rate (cosine decay to 0)", "range": (0.0, 1.0)})
    weight_decay: float = field(default=0.01, metadata={"help": "AdamW weight decay", "range": (0.0, 1.0), "strict_lower": False})
    augment: bool = field(default=True, metadata={"help": "add augmented copies of every frame (the seed paper's scaling / translation / rotation)"})
    augmented_copies: int = field(default=1, metadata={"help": "augmented copies per frame when augmenting", "range": (1, 100)})
    low_background_keep: float = field(default=0.35, metadata={
        "help": "share of the second-pass proposals that cover no truth box kept for training (most are fragments of "
                "hedges and walls; fewer crops train faster)", "range": (0.0, 1.0)})
    seed: int = field(default=0, metadata={"help": "random seed of augmentation, crops and batches", "range": (0, None), "strict_lower": False})
    threads: int = field(default=1, metadata={"help": "torch CPU threads", "range": (1, 256)})

    def __post_init__(self):
        _params.validate(self)


@dataclass
class Crops:
    """Training crops: point features (R, P, C) float16, global features (R, G), class (R,), proposal boxes
    (R, 7), matched truth boxes (R, 7; NaN when unmatched)."""

    feats: np.ndarray
    glob: np.ndarray
    labels: np.ndarray
    rois: np.ndarray
    truth: np.ndarray

    def __len__(self) -> int:
        return len(self.labels)

    @staticmethod
    def concat(parts: list["Crops"]) -> "Crops":
        """The crops of ``parts`` concatenated into one Crops.

        Parameters
        ----------
        parts : list of Crops
            The crops, in order.

        Returns
        -------
        Crops
            Every field concatenated along the crops.
        """
        return Crops(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("feats", "glob", "labels", "rois", "truth")))


def match_proposals(rois: np.ndarray, roi_labels: np.ndarray, truth: np.ndarray, truth_labels: np.ndarray) -> np.ndarray:
    """The truth box (R, 7) each proposal covers (same class: a car by bird's-eye IoU >= CAR_MATCH_IOU, the
    best; a pedestrian by centre distance < PED_MATCH_DISTANCE, the nearest); NaN rows for none.

    Parameters
    ----------
    rois : numpy.ndarray
        (R, 7) proposal boxes.
    roi_labels : numpy.ndarray
        (R,) class indices of the proposals.
    truth : numpy.ndarray
        (G, 7) truth boxes.
    truth_labels : numpy.ndarray
        (G,) class indices of the truth boxes.

    Returns
    -------
    numpy.ndarray
        (R, 7) matched truth box per proposal, NaN where none.
    """
    from ..boxes import iou_bev

    out = np.full((len(rois), 7), np.nan)
    for cls in range(len(CLASS_NAMES)):
        r, g = np.flatnonzero(roi_labels == cls), np.flatnonzero(truth_labels == cls)
        if len(r) == 0 or len(g) == 0:
            continue
        if cls == 0:
            iou = iou_bev(rois[r], truth[g])
            best = iou.argmax(axis=1)
            ok = iou[np.arange(len(r)), best] >= CAR_MATCH_IOU
        else:
            dist = np.linalg.norm(rois[r, None, :2] - truth[None, g, :2], axis=2)
            best = dist.argmin(axis=1)
            ok = dist[np.arange(len(r)), best] < PED_MATCH_DISTANCE
        out[r[ok]] = truth[g[best[ok]]]
    return out


def frame_crops(model, points: np.ndarray, boxes: np.ndarray, labels: np.ndarray, rng: np.random.Generator,
                low_background_keep: float = 1.0) -> Crops:
    """Proposals of one (possibly augmented) frame, their crops and matched truth; of the second-pass proposals
    that cover no truth box a random ``low_background_keep`` share is kept.

    Parameters
    ----------
    model
        The PointRCNN-style refinement detector; gives the proposals and its configuration.
    points : numpy.ndarray
        (N, 4) points of the frame.
    boxes : numpy.ndarray
        (G, 7) truth boxes.
    labels : numpy.ndarray
        (G,) class indices of the truth boxes.
    rng : numpy.random.Generator
        Draws the background proposals kept and the crops' point samples.
    low_background_keep : float
        Share of the unmatched second-pass proposals kept.

    Returns
    -------
    Crops
        The frame's crops (features, global features, labels, proposals, matched truth).
    """
    from .pointrcnn import crop_inputs

    rois, roi_labels, scores, second, pts, ground = model.proposals(points)
    truth = match_proposals(rois, roi_labels, boxes, labels)
    keep = ~second | np.isfinite(truth[:, 0]) | (rng.random(len(rois)) < low_background_keep)
    rois, roi_labels, scores, second, truth = rois[keep], roi_labels[keep], scores[keep], second[keep], truth[keep]
    feats, glob = crop_inputs(pts, ground, rois, roi_labels, scores, model.cfg, rng, second)
    return Crops(feats.astype(np.float16), glob, roi_labels, rois.astype(np.float32), truth.astype(np.float32))


def build_crops(model, pairs: list[tuple[Path, Path]], tp: RefineTrainParams, progress: bool = False) -> Crops:
    """Crops of every frame of ``pairs`` ((velodyne .bin, boxes .txt), :func:`.data.frame_files`), as recorded
    and, with ``tp.augment``, ``tp.augmented_copies`` augmented copies.

    Parameters
    ----------
    model
        The refinement detector whose proposals are cropped.
    pairs : list of tuple
        (velodyne .bin, boxes .txt) paths per training frame.
    tp : RefineTrainParams
        Seed, augmentation and background sampling settings.
    progress : bool
        Show a progress bar.

    Returns
    -------
    Crops
        The crops of all frames.

    Raises
    ------
    DataError
        Where the frames give no proposal at all.
    """
    from ..augment import augment_frame
    from .data import read_frame

    rng = np.random.default_rng(tp.seed)
    parts = []
    seq = pairs
    if progress:
        from ...progress import progress as bar

        seq = bar(pairs, description="crops")
    for bin_path, box_path in seq:
        f = read_frame(bin_path, box_path)
        pts = f.points.astype(np.float64)
        parts.append(frame_crops(model, pts, f.boxes, f.labels, rng, tp.low_background_keep))
        for _ in range(tp.augmented_copies if tp.augment else 0):
            a_pts, a_boxes, _ = augment_frame(pts, f.boxes, rng)
            parts.append(frame_crops(model, a_pts, a_boxes, f.labels, rng, tp.low_background_keep))
    crops = Crops.concat(parts) if parts else None
    if crops is None or len(crops) == 0:
        raise DataError("no proposals in the training frames: nothing to train the refinement on")
    matched = np.isfinite(crops.truth[:, 0])
    logger.info("%d crops from %d frames (%d matched to a truth box)", len(crops), len(pairs), int(matched.sum()))
    return crops


def confidence_targets(refined: torch.Tensor, truth: torch.Tensor, labels: torch.Tensor, matched: torch.Tensor) -> torch.Tensor:
    """IoU-aware confidence target of each refined box: 0 unmatched, else its 3D IoU with the truth mapped
    linearly from (threshold - 0.15) -> 0 to (threshold + 0.15) -> 1.

    Parameters
    ----------
    refined : torch.Tensor
        (R, 7) refined boxes.
    truth : torch.Tensor
        (R, 7) matched truth boxes (rows of the unmatched are not read).
    labels : torch.Tensor
        (R,) class indices (pick the class's IoU threshold).
    matched : torch.Tensor
        (R,) bool, which boxes have a truth match.

    Returns
    -------
    torch.Tensor
        (R,) targets in [0, 1].
    """
    from .ops import paired_iou3d

    target = torch.zeros(refined.shape[0])
    if bool(matched.any()):
        iou = paired_iou3d(refined[matched], truth[matched])
        thr = torch.tensor(IOU_THRESHOLDS)[labels[matched]]
        target[matched] = ((iou - (thr - 0.15)) / 0.3).clamp(0, 1)
    return target


def batch_losses(model, crops: Crops, idx: np.ndarray) -> dict:
    """Residual and confidence losses of the crops ``idx`` (residuals compared in the network's output scale,
    :data:`.pointrcnn.RESIDUAL_SCALE`, weighted by :data:`REFINE_WEIGHT`).

    Parameters
    ----------
    model : PointRCNN
        The network (train or eval mode).
    crops : Crops
        The training crops.
    idx : numpy.ndarray
        Indices of the batch's crops.

    Returns
    -------
    dict
        'refine' (smooth L1 of the matched crops' residuals; no yaw term for pedestrians) and 'confidence'
        (binary cross-entropy against the IoU-aware target of each refined box), scalar tensors.
    """
    from .losses import masked_l1
    from .pointrcnn import RESIDUAL_SCALE
    from .targets import decode_residuals, encode_residuals

    feats = torch.as_tensor(crops.feats[idx].astype(np.float32))
    glob = torch.as_tensor(crops.glob[idx])
    labels = torch.as_tensor(crops.labels[idx])
    rois = torch.as_tensor(crops.rois[idx])
    truth = torch.as_tensor(crops.truth[idx])
    matched = torch.isfinite(truth[:, 0])
    res, conf = model(feats, glob, labels, torch.hypot(rois[:, 3], rois[:, 4]))
    out = {}
    res_t = torch.zeros_like(res)
    if bool(matched.any()):
        res_t[matched] = encode_residuals(rois[matched], truth[matched])
    # a pedestrian's yaw is not observable (a cylinder of a few points; uniform on the data): no yaw loss for it
    weight = torch.ones_like(res)
    weight[labels == 1, 6] = 0.0
    out["refine"] = REFINE_WEIGHT * masked_l1(weight * res / RESIDUAL_SCALE, weight * res_t / RESIDUAL_SCALE, matched)
    with torch.no_grad():
        target = confidence_targets(decode_residuals(rois, res.detach()), truth, labels, matched)
    out["confidence"] = F.binary_cross_entropy_with_logits(conf, target)
    return out


def fit_refinement(model, crops: Crops, tp: RefineTrainParams, log_every: int = 100, on_epoch=None) -> list[float]:
    """Train ``model`` in place on ``crops`` (AdamW, one-cycle learning rate).

    ``model`` may hold trained weights already (``curbside detect train --init``): training then goes on
    from them with a new learning-rate cycle.

    Parameters
    ----------
    model
        The refinement network.
    crops : Crops
        The training crops (:func:`build_crops`).
    tp : RefineTrainParams
        Epochs, batch size, learning rate, weight decay, threads and seed.
    log_every : int
        Log the running losses every this many steps.
    on_epoch : callable, optional
        Called as ``on_epoch(epoch, model)`` after each epoch (1-based), e.g. to keep snapshots.

    Returns
    -------
    list of float
        The per-step total loss.
    """
    torch.set_num_threads(tp.threads)
    torch.manual_seed(tp.seed)
    rng = np.random.default_rng(tp.seed + 1)
    steps_per_epoch = max(1, math.ceil(len(crops) / tp.batch))
    opt = torch.optim.AdamW(model.parameters(), lr=tp.lr, weight_decay=tp.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=tp.lr, total_steps=tp.epochs * steps_per_epoch, pct_start=0.1)
    model.train()
    history, running, t0 = [], {}, time.time()
    for epoch in range(tp.epochs):
        order = rng.permutation(len(crops))
        for s in range(steps_per_epoch):
            optimiser_step(model, opt, sched, batch_losses(model, crops, order[s * tp.batch:(s + 1) * tp.batch]),
                           history, running)
            if len(history) % log_every == 0:
                parts = " ".join(f"{k} {v / log_every:.4f}" for k, v in running.items())
                logger.info("epoch %d step %d/%d  %s  (%.0f s)", epoch + 1, s + 1, steps_per_epoch, parts, time.time() - t0)
                running = {}
        if on_epoch is not None:
            model.eval()
            on_epoch(epoch + 1, model)
            model.train()
    model.eval()
    return history
