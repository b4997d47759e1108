"""Losses of the learned detectors."""
from __future__ import annotations

import torch
import torch.nn.functional as F


def centernet_focal(logits: torch.Tensor, target: torch.Tensor, alpha: float = 2.0, beta: float = 4.0) -> torch.Tensor:
    """CenterNet's penalty-reduced focal loss on a Gaussian heatmap, normalised by the number of peaks.

    Parameters
    ----------
    logits : torch.Tensor
        Heatmap logits, any shape.
    target : torch.Tensor
        Gaussian target heatmap of the same shape; 1 at the peaks.
    alpha : float
        Focusing exponent on the predicted probability.
    beta : float
        Exponent of the penalty reduction near the peaks, (1 - target) ** beta.

    Returns
    -------
    torch.Tensor
        The scalar loss.
    """
    p = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
    pos = target >= 1.0 - 1e-6
    pos_loss = -torch.log(p) * (1 - p) ** alpha * pos
    neg_loss = -torch.log(1 - p) * p ** alpha * (1 - target) ** beta * (~pos)
    return (pos_loss.sum() + neg_loss.sum()) / pos.sum().clamp(min=1)


def binary_focal(logits: torch.Tensor, target: torch.Tensor, gamma: float = 2.0, alpha: float = 0.25) -> torch.Tensor:
    """Sigmoid focal loss (RetinaNet), summed over the elements, normalised by the number of positives.

    Parameters
    ----------
    logits : torch.Tensor
        Logits, any shape.
    target : torch.Tensor
        0/1 targets of the same shape.
    gamma : float
        Focusing exponent.
    alpha : float
        Weight of the positives (1 - alpha for the negatives).

    Returns
    -------
    torch.Tensor
        The scalar loss.
    """
    p = torch.sigmoid(logits)
    ce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    p_t = p * target + (1 - p) * (1 - target)
    a_t = alpha * target + (1 - alpha) * (1 - target)
    return (a_t * (1 - p_t) ** gamma * ce).sum() / target.sum().clamp(min=1.0)


def masked_l1(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Smooth L1 (beta 1/9, as PV-RCNN) summed over the code and averaged over the rows in ``mask``.

    Parameters
    ----------
    pred, target : torch.Tensor
        (R, C) predicted and target codes.
    mask : torch.Tensor, optional
        (R,) bool, the rows that count; all where None.

    Returns
    -------
    torch.Tensor
        Scalar loss (0, still in the graph, without rows).
    """
    if mask is not None:
        pred, target = pred[mask], target[mask]
    if pred.shape[0] == 0:
        return pred.sum() * 0.0
    return F.smooth_l1_loss(pred, target, beta=1.0 / 9.0, reduction="sum") / pred.shape[0]
