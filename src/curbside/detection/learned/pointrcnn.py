"""Two-stage detector with PointRCNN's canonical refinement (Shi, Wang and Li, CVPR 2019), CPU sized.

**Stage one is training-free, not learned**: the proposals are the baseline's clusters
(:class:`~curbside.detection.baseline.BaselineDetector`) in two passes over one ground map, with
looser rules than the baseline's so that more truth boxes have a proposal near them and stage two
decides what is a car or a person: :data:`PROPOSAL_PARAMS` (fewer points, lower tops, crowded
pedestrians kept) and :data:`LOW_PROPOSAL_PARAMS` (only points up to 2 m on a finer grid: a car
under a tree crown or beside a hedge stands apart there), whose proposals are kept where the first
pass has none of the same class (bird's-eye IoU < :data:`DUPLICATE_IOU`). PointRCNN's own stage
one (a PointNet++ segmentation that proposes a box per foreground point) did not train to a useful
recall on a shared 2-core CPU; the two passes reach ~93 % of the cars and ~93 % of the pedestrians
of validation seeds (a proposal overlapping them; 88 % of the pedestrians while a pedestrian's top
had to reach 0.6 m). An optional third pass (``RefineInferenceParams.car_cell``, off by default) runs
the first pass's rules on a finer grid and keeps its new cars: two cars side by side that merge into
one cluster too wide for a car come apart (validation cars with a proposal 91.4 -> 93.0 %, car R40
71.45 -> 73.28 with 0.25 m, on the session-17 rebuild of the validation seeds).

**Stage two is PointRCNN's canonical 3D box refinement**: for each proposal the points inside its
box enlarged by ``car_enlarge`` / ``ped_enlarge`` (and between ``crop_below`` under and
``crop_above`` over the ground map) are turned into the proposal's canonical frame (origin at its
centre, x along its heading), with per point the canonical coordinates (absolute and relative to
the enlarged box), the height above the ground and the reflectance. A shared MLP and a max pool
(PointNet) give one feature per proposal; beside it go the proposal's class, size, baseline score
and point count, the extent of its object points in its frame (min / max / mean along x and y, top),
and the direction and range of the sensor seen from the proposal in its frame (as PointRCNN feeds
the point's depth): a car seen from one side is hit on that side only, and the net learns on which
side its unseen extent lies (amodal box). Per class, the head regresses the box residuals (PV-RCNN's
canonical coding: centre over the diagonal, log sizes, yaw) and an IoU-aware confidence, trained on
the 3D IoU its own refined box reaches (:mod:`.pointrcnn_train`).

**The centre is voted** (VoteNet, Qi et al. 2019): each pooled object point gives an offset to the
centre and a weight, and the softmax-weighted mean of the moved points plus the head's residual is the
centre. On validation seeds (seed % 5 == 1) the centre error was the largest loss: with the true
centre, 97 % of the matched pedestrians and 87 % of the matched cars would reach the AP threshold,
against 54 % / 65 % refined by the max-pooled head alone; a max pool cannot average the one to five
hits of a pedestrian. Trained alike (a quarter of the crops, 8 epochs), the votes lift the pedestrians
refined to IoU 0.55 from 36 % to 46 % (cars alike: 52 % / 51 %). The session-15 weights (all training
frames, 18 epochs, then 10 more from them with the low pedestrian proposals) reach 72 % of the
validation cars at 0.7 and 71 % of the pedestrians at 0.55 (68 % / 66 % after the first 18 epochs).
The packaged weights are those plus 5 epochs at a peak learning rate of 5e-4 on freshly augmented crops
(seed 1): validation AP11 car / pedestrian 70.80 / 63.98 with one view (session 15's: 70.59 / 61.61).

**At inference** (:class:`~curbside.detection.refine_params.RefineInferenceParams`) each crop is refined in
four views (as is, mirrored across the proposal's x axis, turned by pi, both: :func:`view_crops`) whose
residuals and logits are averaged, and the pedestrians' footprint is shrunk by ``ped_footprint``; on the
validation frames AP11 car / pedestrian went from 70.59 / 61.61 to 71.55 / 65.14 with the session-15 weights
(R40 68.58 / 59.91 -> 71.20 / 64.54), and to 71.73 / 65.31 (R40 73.21 / 64.72) with the packaged ones.
Each refined car is then moved off the ground hits around it (``car_fit``, :mod:`.free_space`: validation
car R40 +2.7, AP11 +0.35, recall at IoU 0.7 +0.03). A pedestrian under a tree crown is scored down (``ped_crown``, ``crown_height``, ``crown_radius``): most of
the pedestrian boxes on no walker are trunks, and the crop does not reach the crown (validation pedestrian AP11
+1.4 / +1.5 on two sets of seeds). Refining the refined boxes once more (a cascade with the same weights:
validation pedestrian AP11 64.82 -> 54.34, cars 71.77 -> 71.39) and fusing overlapping refined cars (their
score-weighted mean centre: car AP11 -0.1 to -0.2; no pedestrian has a second box to fuse) were tried in
session 18 and not kept. Score calibration (logistic regression or boosted trees on the logit, the views'
disagreement, point counts and range, fitted on one half of the validation frames and scored on the other),
score voting instead of NMS, and more views from shifted proposals were tried and gave nothing (pedestrians lost 8 AP11 with the
shifted views: the network leans on the proposal's centre).
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn

from ..baseline import BaselineDetector, BaselineParams
from ..refine_params import VIEWS, RefineInferenceParams
from .config import CLASS_SIZES, RefineConfig
from .free_space import fit_cars
from .ops import nms_per_class
from .targets import decode_residuals

#: stage one: the baseline's clusters with looser rules (more recall; stage two sorts them)
#: (a pedestrian's top may be as low as ``min_height``: seen from 20-50 m off nadir, its one or two hits are often on
#: its legs; on validation seeds, 35 of the 88 pedestrians without a proposal topped out below 0.6 m)
PROPOSAL_PARAMS = BaselineParams(car_min_points=3, car_height=(0.6, 2.7), car_length=(1.5, 7.5), ped_height=(0.3, 2.2),
                                 ped_isolation=0.0, ped_max_extent=1.0)
#: stage one, second pass: points up to 2 m only, on a finer clustering grid
LOW_PROPOSAL_PARAMS = BaselineParams(**{**{f: getattr(PROPOSAL_PARAMS, f) for f in ("car_min_points", "car_length", "ped_height",
                                                                                     "ped_isolation", "ped_max_extent")},
                                        "max_height": 2.0, "car_height": (0.6, 2.0), "cluster_cell": 0.35})
# stage one, optional third pass (``RefineInferenceParams.car_cell`` > 0): the first pass's rules on a finer grid,
# its cars only (on validation seeds, cars without a proposal were often two cars side by side in one 0.5 m cluster,
# too wide for a car; the finer grid's pedestrians are mostly fragments)
def fine_proposal_params(cell: float) -> BaselineParams:
    """The first pass's :data:`PROPOSAL_PARAMS` on clustering cell ``cell``.

    Parameters
    ----------
    cell : float
        The clustering cell, m.

    Returns
    -------
    BaselineParams
        The third pass's settings.
    """
    return BaselineParams(**{**{f: getattr(PROPOSAL_PARAMS, f) for f in ("car_min_points", "car_height", "car_length",
                                                                          "ped_height", "ped_isolation", "ped_max_extent")},
                             "cluster_cell": cell})


#: a later-pass proposal overlapping an earlier one of its class this much (bird's-eye IoU) is a duplicate
DUPLICATE_IOU = 0.5
POINT_FEATURES = 8   # canonical x y z relative to the enlarged half-size, x y z in metres / 3, height, reflectance
#: class one-hot (2), log size / class prior (3), score, log points, sensor direction (3), range, pass (1), and the
#: extent of the object points (x and y min / max, mean x and y, top, log count: 8)
GLOBAL_FEATURES = 20
OBJECT_HEIGHT = 0.3  # m above the ground map: a point higher up is an object point (pooled first, summarised)
OUTPUTS = 8  # per class: 7 residuals and a confidence logit
#: width of the per-point vote MLP; per class it gives each point an offset to the box centre (x, y) and a weight
VOTE_CHANNELS = 64
#: the vote offsets are this times the network's outputs, m (a pedestrian's radius, a car's half width)
VOTE_SCALE = 0.5
#: the network's residual outputs are this times the canonical residuals (:func:`.targets.encode_residuals`), so
#: that typical residuals (a few cm over a car's diagonal) reach the linear part of the smooth L1 loss
RESIDUAL_SCALE = 0.05


def _mlp(sizes) -> nn.Sequential:
    layers = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers)


def _box_frame(xy: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Horizontal coordinates ``xy`` (n, 2) in the frame of ``box`` (x along its heading)."""
    c, s = np.cos(box[6]), np.sin(box[6])
    d = xy - box[:2]
    return np.column_stack([d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c])


def _global_features(box: np.ndarray, label: int, score: float, count: int, second: bool) -> np.ndarray:
    """Class, size, score, point count and the sensor (the frame's origin) as seen from the proposal, in its frame."""
    to_sensor = -box[:3]
    c, s = np.cos(box[6]), np.sin(box[6])
    local = np.array([to_sensor[0] * c + to_sensor[1] * s, -to_sensor[0] * s + to_sensor[1] * c, to_sensor[2]])
    onehot = np.eye(len(CLASS_SIZES))[label]
    size = np.log(np.maximum(box[3:6], 0.05) / np.asarray(CLASS_SIZES[label]))
    rng = float(np.hypot(box[0], box[1]))
    return np.concatenate([onehot, size, [score, np.log1p(count) / 5.0], local / max(np.linalg.norm(local), 1e-6),
                           [rng / 50.0, float(second)]])


def _extent_features(local_xy: np.ndarray, height: np.ndarray) -> np.ndarray:
    """Where the object points lie in the proposal's frame: x and y min / max and mean (m / 3), the top (m / 2)
    and the log count; the edges a box is regressed from, given to the head directly (zeros for none)."""
    if len(local_xy) == 0:
        return np.zeros(8)
    lo, hi, mean = local_xy.min(axis=0), local_xy.max(axis=0), local_xy.mean(axis=0)
    return np.concatenate([lo / 3.0, hi / 3.0, mean / 3.0, [height.max() / 2.0, np.log1p(len(local_xy)) / 5.0]])


def crop_inputs(points: np.ndarray, ground: np.ndarray, boxes: np.ndarray, labels: np.ndarray, scores: np.ndarray,
                cfg: RefineConfig, rng: np.random.Generator | None = None, second=None) -> tuple[np.ndarray, np.ndarray]:
    """Canonical point crops of the proposals: point features (R, P, POINT_FEATURES) and global features
    (R, GLOBAL_FEATURES), float32.

    Parameters
    ----------
    points : numpy.ndarray
        (N, 4) the frame's points, x y z reflectance, sensor frame.
    ground : numpy.ndarray
        (N,) the ground height under each point.
    boxes : numpy.ndarray
        (R, 7) the proposals, x y z length width height yaw.
    labels : numpy.ndarray
        (R,) class index of each proposal (0 car, 1 pedestrian).
    scores : numpy.ndarray
        (R,) stage-one score of each proposal.
    cfg : RefineConfig
        Crop sizes (enlargement per class, ``crop_below`` / ``crop_above``, ``pool_points``).
    rng : numpy.random.Generator, optional
        Draws which points a crop with more than ``pool_points`` keeps (object points first); a fixed
        seed when None (inference is deterministic).
    second : numpy.ndarray, optional
        (R,) bool, the proposals of the second (low) pass; none when None.

    Returns
    -------
    feats : numpy.ndarray
        (R, P, POINT_FEATURES) float32 point features of each crop in its proposal's frame (a crop without
        points is all zeros; a short crop repeats its points).
    glob : numpy.ndarray
        (R, GLOBAL_FEATURES) float32 features of each crop: class, size, score, point count, sensor
        direction and range, pass, and the extent of its object points.
    """
    from scipy.spatial import cKDTree

    rng = rng or np.random.default_rng(0)
    r, p = len(boxes), cfg.pool_points
    feats = np.zeros((r, p, POINT_FEATURES), dtype=np.float32)
    glob = np.zeros((r, GLOBAL_FEATURES), dtype=np.float32)
    if r == 0:
        return feats, glob
    enlarge = np.where(np.asarray(labels) == 0, cfg.car_enlarge, cfg.ped_enlarge)
    half = np.column_stack([boxes[:, 3:5] / 2 + enlarge[:, None], boxes[:, 5] / 2 + enlarge])
    near = cKDTree(points[:, :2], balanced_tree=False, compact_nodes=False).query_ball_point(boxes[:, :2], np.hypot(half[:, 0], half[:, 1]))
    height = points[:, 2] - ground
    second = np.zeros(r, dtype=bool) if second is None else np.asarray(second, dtype=bool)
    for k in range(r):
        idx = np.asarray(near[k], dtype=np.int64)
        local = _box_frame(points[idx, :2], boxes[k])
        keep = ((np.abs(local) <= half[k, :2]).all(axis=1) & (height[idx] >= -cfg.crop_below)
                & (height[idx] <= cfg.crop_above))
        idx, local = idx[keep], local[keep]
        above = height[idx] > OBJECT_HEIGHT
        glob[k] = np.concatenate([_global_features(boxes[k], int(labels[k]), float(scores[k]), len(idx), bool(second[k])),
                                  _extent_features(local[above], height[idx][above])])
        if len(idx) == 0:
            continue
        # object points first, ground points fill the rest; a short crop repeats points (the max pool
        # ignores repeats; the vote softmax counts each copy, as it did in training)
        order = np.concatenate([rng.permutation(np.flatnonzero(above)), rng.permutation(np.flatnonzero(~above))])
        order = np.resize(order, p) if len(order) < p else order[:p]
        z = points[idx[order], 2] - boxes[k, 2]
        xyz = np.column_stack([local[order], z])
        feats[k] = np.column_stack([xyz / half[k], xyz / 3.0, height[idx[order]] / 2.0, points[idx[order], 3]])
    return feats, glob


#: columns of the crop features that flip sign when a crop is seen turned or mirrored in its proposal's frame:
#: point features x / half, x / 3 (along the heading) and y / half, y / 3 (across it); global features: the
#: sensor direction's x and y, and the object points' mean x and y (their min / max swap as well)
_POINT_X, _POINT_Y = [0, 3], [1, 4]
_GLOBAL_X, _GLOBAL_Y = [7, 16], [8, 17]
_EXTENT_LO_HI_X, _EXTENT_LO_HI_Y = (12, 14), (13, 15)


def view_crops(feats: np.ndarray, glob: np.ndarray, turned: bool, mirrored: bool) -> tuple[np.ndarray, np.ndarray]:
    """The crops of :func:`crop_inputs` as the proposal turned by pi (x and y negated in its frame) and / or the
    scene mirrored across the proposal's x axis (y negated) would give them, without cutting them again.

    Mirroring the scene across a vertical plane is the same scene for the detector (nothing in the simulated
    world has a handedness), and a box turned by pi is the same box, so each view is another look at one
    proposal (test-time augmentation). A crop without object points keeps its zero extent.

    Parameters
    ----------
    feats : numpy.ndarray
        (R, P, POINT_FEATURES) point features of :func:`crop_inputs`; not changed.
    glob : numpy.ndarray
        (R, GLOBAL_FEATURES) crop features of :func:`crop_inputs`; not changed.
    turned : bool
        Give the crops as the proposal turned by pi would: the x and y columns change sign.
    mirrored : bool
        Give the crops as the scene mirrored across the proposal's x axis would: the y columns change sign
        (turned and mirrored together: only the x columns do).

    Returns
    -------
    feats : numpy.ndarray
        (R, P, POINT_FEATURES) the point features of the view (a copy).
    glob : numpy.ndarray
        (R, GLOBAL_FEATURES) the crop features of the view (a copy): the sensor direction and the object
        points' mean change sign with their axis, and their minimum and maximum swap and change sign.
    """
    feats, glob = feats.copy(), glob.copy()
    for flip, point_cols, glob_cols, (lo, hi) in ((turned, _POINT_X, _GLOBAL_X, _EXTENT_LO_HI_X),
                                                   (turned != mirrored, _POINT_Y, _GLOBAL_Y, _EXTENT_LO_HI_Y)):
        if flip:
            feats[..., point_cols] *= -1
            glob[:, glob_cols] *= -1
            glob[:, [lo, hi]] = -glob[:, [hi, lo]]
    return feats, glob


def unview_residuals(res: torch.Tensor, turned: bool, mirrored: bool) -> torch.Tensor:
    """Residuals (R, 7) regressed from a view of :func:`view_crops`, written against the proposal as it is:
    turned, the centre offset along and across the heading changes sign (the box turned back by pi is the same
    box, so the yaw residual stands); mirrored, the offset across it and the yaw residual do.

    Parameters
    ----------
    res : torch.Tensor
        (R, 7) residuals (:func:`.targets.encode_residuals` coding) regressed from the view; not changed.
    turned, mirrored : bool
        The view they were regressed from, as given to :func:`view_crops`.

    Returns
    -------
    torch.Tensor
        (R, 7) the residuals against the proposal as it is (a copy).
    """
    res = res.clone()
    if turned:
        res[:, 0] = -res[:, 0]
    if turned != mirrored:
        res[:, 1] = -res[:, 1]
    if mirrored:
        res[:, 6] = -res[:, 6]
    return res


class PointRCNN(nn.Module):
    """Cluster proposals, then canonical point refinement: ``detect(points)``."""

    name = "pointrcnn"

    def __init__(self, cfg: RefineConfig | None = None):
        super().__init__()
        self.cfg = cfg or RefineConfig()
        self.point_mlp = _mlp((POINT_FEATURES, *self.cfg.point_channels))
        self.head = _mlp((self.cfg.point_channels[-1] + GLOBAL_FEATURES, *self.cfg.head_channels))
        self.out = nn.Linear(self.cfg.head_channels[-1], OUTPUTS * len(CLASS_SIZES))
        # the vote MLP's first layer on [point feature, crop feature]: split, so the crop's part is computed once
        self.vote_point = nn.Linear(self.cfg.point_channels[-1], VOTE_CHANNELS)
        self.vote_crop = nn.Linear(self.cfg.point_channels[-1] + GLOBAL_FEATURES, VOTE_CHANNELS, bias=False)
        self.vote_out = nn.Linear(VOTE_CHANNELS, 3 * len(CLASS_SIZES))
        for layer in (self.out, self.vote_out):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)
        self.use_votes = True
        self.inference = RefineInferenceParams()
        self.proposer = BaselineDetector(PROPOSAL_PARAMS)
        self.low_proposer = BaselineDetector(LOW_PROPOSAL_PARAMS)

    def forward(self, feats: torch.Tensor, glob: torch.Tensor, labels: torch.Tensor,
                diag: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Residuals (R, 7) and confidence logits (R,) of crops ``feats`` (R, P, C) / ``glob`` (R, G) of class
        ``labels`` (R,) whose proposals have bird's-eye diagonals ``diag`` (R,), m.

        The centre is voted (VoteNet, Qi et al. 2019): each pooled point, with its own feature beside the crop's
        pooled one, gives an offset to the centre and a weight; the centre is the softmax-weighted mean of the
        points moved by their offsets, and the head adds a residual to it. A max pool alone cannot average
        the one to five hits of a pedestrian, whose mean is where its centre lies.

        Parameters
        ----------
        feats : torch.Tensor
            (R, P, C) per-point features of each crop, in its proposal's frame.
        glob : torch.Tensor
            (R, G) per-crop features (class, size, baseline score, extent, sensor direction and range).
        labels : torch.Tensor
            (R,) class index of each proposal: which class's outputs are read.
        diag : torch.Tensor
            (R,) bird's-eye diagonal of each proposal, m (scales the voted offsets).

        Returns
        -------
        tuple of torch.Tensor
            Box residuals (R, 7) and confidence logits (R,).
        """
        point = self.point_mlp(feats)
        x = point.max(dim=1).values
        rows = torch.arange(feats.shape[0])
        y = self.out(self.head(torch.cat([x, glob], dim=1))).reshape(-1, len(CLASS_SIZES), OUTPUTS)[rows, labels]
        xy = y[:, :2] * RESIDUAL_SCALE
        if self.use_votes:
            hidden = torch.relu(self.vote_point(point) + self.vote_crop(torch.cat([x, glob], dim=1))[:, None, :])
            votes = self.vote_out(hidden).reshape(*feats.shape[:2], len(CLASS_SIZES), 3)[rows, :, labels]
            # only object points vote (feats[..., 6] is the height above the ground / 2); a crop without any keeps
            # its proposal's centre
            is_object = feats[..., 6] > OBJECT_HEIGHT / 2.0
            weight = torch.softmax(votes[..., 2].masked_fill(~is_object, -1e4), dim=1) * is_object
            # feats[..., 3:5] are the canonical x y in metres / 3 (crop_inputs)
            centre = (weight[..., None] * (3.0 * feats[..., 3:5] + VOTE_SCALE * votes[..., :2])).sum(dim=1)
            xy = xy + centre / diag[:, None]
        # a pedestrian keeps its proposal's yaw: a few points on a head and shoulders do not show it
        yaw = torch.where(labels == 1, torch.zeros_like(y[:, 6]), y[:, 6])[:, None]
        return torch.cat([xy, torch.cat([y[:, 2:6], yaw], dim=1) * RESIDUAL_SCALE], dim=1), y[:, 7]

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        """As :meth:`torch.nn.Module.load_state_dict`; weights without the vote layers (trained before them)
        load with the votes off, so they give the boxes they were trained to give.

        Parameters
        ----------
        state_dict : dict
            Parameter name -> tensor, as :meth:`state_dict` gives it.
        strict, assign : bool
            As :meth:`torch.nn.Module.load_state_dict`.

        Returns
        -------
        NamedTuple
            The missing and unexpected keys, as :meth:`torch.nn.Module.load_state_dict` gives them.
        """
        self.use_votes = "vote_out.weight" in state_dict
        if not self.use_votes:
            own = super().state_dict()
            state_dict = {**{k: v for k, v in own.items() if k.startswith("vote")}, **state_dict}
        return super().load_state_dict(state_dict, strict, assign)

    def state_dict(self, *args, **kwargs):
        """As :meth:`torch.nn.Module.state_dict`, without the vote layers while the votes are off: the
        presence of ``vote_out.weight`` is what turns them on when the file is loaded again.

        Parameters
        ----------
        *args, **kwargs
            As :meth:`torch.nn.Module.state_dict` (``prefix`` is honoured when the vote layers are dropped).

        Returns
        -------
        dict
            Parameter name -> tensor.
        """
        state = super().state_dict(*args, **kwargs)
        if not self.use_votes:
            prefix = kwargs.get("prefix", "")
            for key in [k for k in state if k[len(prefix):].startswith("vote")]:
                del state[key]
        return state

    def proposals(self, points: np.ndarray):
        """Stage one: proposal boxes (R, 7), class indices (R,), scores (R,), second-pass flags (R,), and the
        frame's points and their ground height.

        Parameters
        ----------
        points : numpy.ndarray
            (N, 4) one frame's points, x y z reflectance, sensor frame.

        Returns
        -------
        boxes : numpy.ndarray
            (R, 7) proposals: the first pass's, then the second (low) pass's that no first-pass proposal of
            their class overlaps by ``DUPLICATE_IOU`` (bird's-eye IoU), then (``self.inference.car_cell`` > 0)
            the third pass's cars that no earlier car proposal overlaps so.
        labels : numpy.ndarray
            (R,) int64 class index (0 car, 1 pedestrian).
        scores : numpy.ndarray
            (R,) the baseline's scores.
        second : numpy.ndarray
            (R,) bool, True for the second-pass proposals (the third pass's follow the first pass's rules: False).
        pts : numpy.ndarray
            (N', 4) the points within the proposer's range (+ 10 m), which the crops are cut from.
        ground : numpy.ndarray
            (N',) the ground height under each of ``pts``.
        """
        from ..baseline import ground_heights
        from ..boxes import iou_bev

        p = self.proposer.params
        pts = points[np.hypot(points[:, 0], points[:, 1]) <= p.max_range + 10.0]
        if len(pts) == 0:
            return np.zeros((0, 7)), np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0, dtype=bool), pts, np.zeros(0)
        ground, local = ground_heights(pts, p.ground_cell, (p.ground_window, p.ped_ground_window))
        first, low = self.proposer.detect_clusters(pts, ground, local), self.low_proposer.detect_clusters(pts, ground, local)
        keep = np.ones(len(low), dtype=bool)
        for cls in ("Car", "Pedestrian"):
            a, b = first.labels == cls, np.flatnonzero(low.labels == cls)
            if a.any() and len(b):
                keep[b] = iou_bev(low.boxes[b], first.boxes[a]).max(axis=1) < DUPLICATE_IOU
        low = low.subset(keep)
        fine = self._fine_cars(pts, ground, local, np.vstack([first.boxes, low.boxes]), np.r_[first.labels, low.labels])
        boxes = np.vstack([first.boxes, low.boxes, fine.boxes])
        labels = np.array([0 if lab == "Car" else 1 for lab in np.r_[first.labels, low.labels, fine.labels]], dtype=np.int64)
        # the third pass follows the first pass's rules: flagged as first-pass proposals
        second = np.r_[np.zeros(len(first), dtype=bool), np.ones(len(low), dtype=bool), np.zeros(len(fine), dtype=bool)]
        return boxes, labels, np.r_[first.scores, low.scores, fine.scores], second, pts, ground

    def _fine_cars(self, pts: np.ndarray, ground: np.ndarray, local: np.ndarray, boxes: np.ndarray, labels: np.ndarray):
        """The third pass's car proposals (``self.inference.car_cell``; none when 0) that no earlier car proposal
        overlaps by ``DUPLICATE_IOU`` (bird's-eye IoU)."""
        from ..base import Detections
        from ..boxes import iou_bev

        cell = self.inference.car_cell
        if cell <= 0:
            return Detections()
        fine = BaselineDetector(fine_proposal_params(cell)).detect_clusters(pts, ground, local)
        fine = fine.subset(fine.labels == "Car")
        cars = boxes[labels == "Car"]
        if len(fine) and len(cars):
            fine = fine.subset(iou_bev(fine.boxes, cars).max(axis=1) < DUPLICATE_IOU)
        return fine

    @torch.no_grad()
    def refine(self, points: np.ndarray, ground: np.ndarray, boxes: np.ndarray, labels: np.ndarray, scores: np.ndarray,
               second: np.ndarray | None = None, views: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Stage two: refined boxes (R, 7) and confidence logits (R,) of the proposals ``boxes`` (R, 7).

        With ``views`` > 1 (default ``self.inference.views``) each crop is also seen mirrored and / or turned by pi
        (:func:`view_crops`); the residuals, written back against the proposal (:func:`unview_residuals`), and the
        logits are averaged over the views (the crop is cut once, the network runs on all views in one batch).
        A pedestrian's length and width are then multiplied by ``self.inference.ped_footprint``.

        Parameters
        ----------
        points : numpy.ndarray
            (N, 4) the frame's points (``pts`` of :meth:`proposals`).
        ground : numpy.ndarray
            (N,) the ground height under each point.
        boxes : numpy.ndarray
            (R, 7) the proposals.
        labels : numpy.ndarray
            (R,) their class index (0 car, 1 pedestrian).
        scores : numpy.ndarray
            (R,) their stage-one score.
        second : numpy.ndarray, optional
            (R,) bool, the second-pass proposals; none when None.
        views : int, optional
            1, 2 or 4 (:class:`~curbside.detection.refine_params.RefineInferenceParams`); ``self.inference.views``
            when None.

        Returns
        -------
        refined : torch.Tensor
            (R, 7) refined boxes, pedestrians' footprint shrunk by ``self.inference.ped_footprint``.
        logits : torch.Tensor
            (R,) confidence logits, the mean over the views.
        """
        views = self.inference.views if views is None else RefineInferenceParams(views=views).views
        if len(boxes) == 0:
            return torch.zeros(0, 7), torch.zeros(0)
        feats, glob = crop_inputs(points, ground, boxes, labels, scores, self.cfg, second=second)
        seen = [view_crops(feats, glob, turned, mirrored) for turned, mirrored in VIEWS[:views]]
        rois = torch.as_tensor(boxes, dtype=torch.float32)
        r = len(boxes)
        res, conf = self(torch.as_tensor(np.concatenate([f for f, _ in seen])), torch.as_tensor(np.concatenate([g for _, g in seen])),
                         torch.as_tensor(labels).repeat(views), torch.hypot(rois[:, 3], rois[:, 4]).repeat(views))
        res = torch.stack([unview_residuals(res[k * r:(k + 1) * r], *VIEWS[k]) for k in range(views)]).mean(dim=0)
        refined = decode_residuals(rois, res)
        refined[torch.as_tensor(labels) == 1, 3:5] *= self.inference.ped_footprint
        return refined, conf.reshape(views, r).mean(dim=0)

    @torch.no_grad()
    def detect(self, points: torch.Tensor):
        """Boxes (M, 7), scores (M,), labels (M,) for one frame of points (N, 4) (eval mode).

        Parameters
        ----------
        points : torch.Tensor
            (N, 4) one frame's points, x y z reflectance, sensor frame.

        Returns
        -------
        boxes : torch.Tensor
            (M, 7) refined boxes with a confidence of at least ``cfg.score_threshold``, after NMS per class.
        scores : torch.Tensor
            (M,) their confidence (sigmoid of the mean logit; a pedestrian's times ``inference.ped_crown`` where
            it stands under a crown).
        labels : torch.Tensor
            (M,) int64 class index (0 car, 1 pedestrian).
        """
        from ..base import check_points

        boxes, labels, scores, second, pts, ground = self.proposals(check_points(points.double().numpy()))
        if len(boxes) == 0:
            return torch.zeros(0, 7), torch.zeros(0), torch.zeros(0, dtype=torch.long)
        refined, conf = self.refine(pts, ground, boxes, labels, scores, second)
        lab = torch.as_tensor(labels)
        score = torch.sigmoid(conf)
        keep = torch.nonzero(score >= self.cfg.score_threshold).flatten()
        refined, score, lab = refined[keep], score[keep], lab[keep]
        # the fit leaves the scores alone, so only the boxes over the threshold need it (the same boxes as fitting all)
        refined = torch.as_tensor(fit_cars(refined.double().numpy(), lab.numpy(), pts, ground, self.inference),
                                  dtype=refined.dtype)
        keep = nms_per_class(refined, score, lab, self.cfg.nms_iou)
        refined, score, lab = refined[keep], score[keep], lab[keep]
        return refined, self._crown_scores(refined, score, lab, pts, ground), lab

    def _crown_scores(self, boxes: torch.Tensor, scores: torch.Tensor, labels: torch.Tensor, pts: np.ndarray,
                      ground: np.ndarray) -> torch.Tensor:
        """``scores`` with those of the pedestrians under a crown (``self.inference.crown_height``,
        ``crown_radius``) multiplied by ``self.inference.ped_crown``."""
        from scipy.spatial import cKDTree

        peds = torch.nonzero(labels == 1).flatten()
        high = pts[pts[:, 2] - ground > self.inference.crown_height, :2]
        if self.inference.ped_crown == 1.0 or len(peds) == 0 or len(high) == 0:
            return scores
        near = cKDTree(high).query_ball_point(boxes[peds, :2].double().numpy(), self.inference.crown_radius)
        under = torch.as_tensor([len(n) > 0 for n in near])
        scores = scores.clone()
        scores[peds[under]] *= self.inference.ped_crown
        return scores
