"""Training loop of the learned detectors on a CPU: one window of one frame per step.

A step draws a frame, applies the seed paper's augmentation when asked
(:func:`curbside.detection.augment.augment_frame`), cuts a window of ``window`` metres along x
(centred near a random box most of the time, so steps see objects), and runs both stages with
their losses. The networks are fully convolutional / point-based, so a window trains the same
weights the full frame uses.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from ... import params as _params
from ...errors import DataError, ParameterError
from .bev import Grid
from .config import LearnedConfig
from .data import Frame, crop_frame

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrainParams:
    """Optimisation settings (AdamW with a one-cycle learning rate, as OpenPCDet's KITTI recipes)."""

    steps: int = field(default=6000, metadata={"help": "optimiser steps (one window of one frame each)", "range": (1, 10_000_000)})
    lr: float = field(default=2e-3, metadata={"help": "peak learning rate", "range": (0.0, 1.0)})
    weight_decay: float = field(default=0.01, metadata={"help": "AdamW weight decay", "range": (0.0, 1.0), "strict_lower": False})
    window: float = field(default=32.0, metadata={"help": "length along x of a training window, m (a multiple of 4 pillars)", "range": (3.2, 1000.0)})
    augment: bool = field(default=True, metadata={"help": "apply the seed paper's scaling / translation / rotation"})
    seed: int = field(default=0, metadata={"help": "random seed of frame order, windows and augmentation", "range": (0, None), "strict_lower": False})
    threads: int = field(default=1, metadata={"help": "torch CPU threads", "range": (1, 256)})

    def __post_init__(self):
        _params.validate(self)


def draw_window(rng: np.random.Generator, frame_boxes: np.ndarray, cfg: LearnedConfig, window: float) -> Grid:
    """A training window: ``window`` m along x (whole pillars, a multiple of 4), full y range.

    Mostly (85 %) centred near a random truth box, otherwise anywhere in the range; on the full grid's lattice.

    Parameters
    ----------
    rng : numpy.random.Generator
        Draws the window's position.
    frame_boxes : numpy.ndarray
        (M, 7) truth boxes of the frame.
    cfg : LearnedConfig
        Range and pillar size.
    window : float
        Window length along x (m).

    Returns
    -------
    Grid
        The window's pillar grid.
    """
    cols = max(4, int(round(window / cfg.pillar / 4)) * 4)
    rows = cfg.grid_shape[0]
    width = cols * cfg.pillar
    lo, hi = cfg.x_min, cfg.x_max - width
    if len(frame_boxes) and rng.random() < 0.85:
        centre = frame_boxes[rng.integers(len(frame_boxes)), 0] + rng.uniform(-0.4, 0.4) * width
        x0 = centre - width / 2
    else:
        x0 = rng.uniform(lo, hi)
    x0 = float(np.clip(x0, lo, hi))
    x0 = cfg.x_min + round((x0 - cfg.x_min) / cfg.pillar) * cfg.pillar  # on the full grid's pillar lattice
    return Grid(x0, cols, cfg.y_min, rows, cfg.pillar)


def prepare_step(frame: Frame, rng: np.random.Generator, cfg: LearnedConfig, tp: TrainParams):
    """Points, boxes and labels (torch) of one augmented training window, and its grid.

    Parameters
    ----------
    frame : Frame
        A training frame (points, boxes, labels).
    rng : numpy.random.Generator
        Draws the augmentation and the window.
    cfg : LearnedConfig
        The detector's configuration.
    tp : TrainParams
        Gives ``augment`` and ``window``.

    Returns
    -------
    tuple
        (points (N, 4), boxes (G, 7), labels (G,), Grid).
    """
    pts, boxes = frame.points, frame.boxes
    if tp.augment:
        from ..augment import augment_frame

        pts, boxes, _ = augment_frame(pts, boxes, rng)
    grid = draw_window(rng, boxes, cfg, tp.window)
    pts, boxes, labels = crop_frame(pts, boxes, frame.labels, grid.x0, grid.x1)
    inside_y = (boxes[:, 1] >= grid.y0) & (boxes[:, 1] < grid.y1)
    return (torch.as_tensor(pts, dtype=torch.float32), torch.as_tensor(boxes[inside_y], dtype=torch.float32),
            torch.as_tensor(labels[inside_y]), grid)


def optimiser_step(model, opt, sched, losses: dict, history: list, running: dict) -> None:
    """One step on the sum of ``losses`` (gradients clipped to norm 10), the scheduler stepped; the
    total appended to ``history`` and each loss added to ``running`` (for the log lines).

    Parameters
    ----------
    model : torch.nn.Module
        The network being trained.
    opt, sched
        Its optimiser and learning-rate scheduler.
    losses : dict
        Name -> scalar loss tensor of this batch.
    history, running : list, dict
        Updated in place: every step's total, and per-loss sums since the last log line.
    """
    total = sum(losses.values())
    opt.zero_grad()
    total.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
    opt.step()
    sched.step()
    history.append(float(total.detach()))
    for k, v in losses.items():
        running[k] = running.get(k, 0.0) + float(v.detach())


def fit(model, frames: list[Frame], tp: TrainParams, loss_fn, log_every: int = 50):
    """Train ``model`` in place over ``tp.steps`` steps (AdamW, one-cycle learning rate), one window per step.

    Parameters
    ----------
    model
        The network; ``model.cfg`` is its LearnedConfig.
    frames : list of Frame
        The training frames.
    tp : TrainParams
        Steps, window, learning rate, weight decay, threads, seed, augmentation.
    loss_fn : callable
        ``loss_fn(model, points, boxes, labels, grid, gen)`` returns a dict of losses.
    log_every : int
        Log the running losses every this many steps.

    Returns
    -------
    list of float
        The per-step total loss history.
    """
    if not frames:
        raise DataError("no training frames")
    if tp.window > model.cfg.x_max - model.cfg.x_min:
        raise ParameterError(f"window {tp.window} m is longer than the detection range")
    torch.set_num_threads(tp.threads)
    torch.manual_seed(tp.seed)
    rng = np.random.default_rng(tp.seed)
    gen = torch.Generator().manual_seed(tp.seed)
    opt = torch.optim.AdamW(model.parameters(), lr=tp.lr, weight_decay=tp.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=tp.lr, total_steps=tp.steps, pct_start=0.3)
    model.train()
    history, t0, running = [], time.time(), {}
    for step in range(tp.steps):
        frame = frames[int(rng.integers(len(frames)))]
        pts, boxes, labels, grid = prepare_step(frame, rng, model.cfg, tp)
        if pts.shape[0] < 8:
            sched.step()
            continue
        optimiser_step(model, opt, sched, loss_fn(model, pts, boxes, labels, grid, gen), history, running)
        if (step + 1) % log_every == 0:
            parts = " ".join(f"{k} {v / log_every:.3f}" for k, v in running.items())
            logger.info("step %d/%d  %s  (%.2f s/step)", step + 1, tp.steps, parts, (time.time() - t0) / (step + 1))
            running = {}
    recalibrate_batchnorm(model, frames, seed=tp.seed)
    model.eval()
    return history


@torch.no_grad()
def recalibrate_batchnorm(model, frames: list[Frame], count: int = 120, seed: int = 0) -> int:
    """Re-estimate the BatchNorm statistics on whole, unaugmented training frames ("precise BN", as
    fvcore's ``update_bn_stats``): training saw one augmented window per step, and the running averages of
    those batch statistics leave the inference-time features (a whole frame, as recorded) off scale.

    Parameters
    ----------
    model
        The network (its ``stage1`` is run on the frames).
    frames : list of Frame
        The training frames.
    count : int
        Most frames used.
    seed : int
        Seeds the choice of frames.

    Returns
    -------
    int
        The number of frames used (0 when the model has no BatchNorm or no stage one).
    """
    norms = [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    stage1 = getattr(model, "stage1", None)
    if not norms or stage1 is None:
        return 0
    from .bev import full_grid

    saved = [m.momentum for m in norms]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # cumulative average over the frames below
    model.train()
    order = np.random.default_rng(seed).permutation(len(frames))[:count]
    for k in order:
        stage1(torch.as_tensor(frames[k].points, dtype=torch.float32), full_grid(model.cfg))
    for m, mom in zip(norms, saved):
        m.momentum = mom
    model.eval()
    logger.info("BatchNorm statistics re-estimated on %d whole training frames", len(order))
    return len(order)
