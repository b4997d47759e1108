"""Stage one of the PV-RCNN-style detector: ground-relative voxel/pillar encoding, a 2D BEV backbone
and a centre-heatmap proposal head.

PV-RCNN's backbone is a sparse 3D convolution network (spconv) over 5 cm voxels whose output is
flattened to a BEV map. On a CPU without spconv, and for a scene seen from 50 m (cars and
pedestrians on a flat street, a few to a few hundred points each), the voxels here are pillars of
``pillar`` metres with a point-wise MLP (PointPillars) plus the point counts of ``height_slices``
voxel layers above a coarse ground map, so the voxel grid's vertical structure reaches the 2D
backbone as channels. Proposals come from a class heatmap at stride 2 (CenterPoint-style, anchor-free).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from .config import CLASS_SIZES, YAW_PERIOD_FACTOR, LearnedConfig

SLICE_HEIGHT = 0.5  # m, thickness of the voxel layers above the ground
SLICE_BOTTOM = -0.5  # m, lowest layer's floor relative to the ground map
ALTITUDE = 50.0  # m, the nominal flying height: z + ALTITUDE is roughly the height above the street
PILLAR_CHANNELS = 16
BEV_CHANNELS = 48
REG_CHANNELS = 8  # dx, dy (cells), z above ground, log l, log w, log h, sin(k yaw), cos(k yaw)


@dataclass
class Grid:
    """The BEV window a forward pass covers: x from ``x0`` over ``cols`` pillars, y over the configured range."""

    x0: float
    cols: int
    y0: float
    rows: int
    pillar: float

    @property
    def x1(self) -> float:
        """Upper x edge (m) of the grid.

        Returns
        -------
        float
            ``x0 + cols * pillar``.
        """
        return self.x0 + self.cols * self.pillar

    @property
    def y1(self) -> float:
        """Upper y edge (m) of the grid.

        Returns
        -------
        float
            ``y0 + rows * pillar``.
        """
        return self.y0 + self.rows * self.pillar


@dataclass
class Encoded:
    """Stage-one intermediate results a second stage reuses."""

    points: torch.Tensor  # (N, 4) x y z reflectance, inside the grid
    height: torch.Tensor  # (N,) height above the ground map
    ground: torch.Tensor  # (Hg, Wg) ground map
    pillar_xyz: torch.Tensor  # (P, 3) centres of non-empty pillars (mean height of their points)
    pillar_features: torch.Tensor  # (P, C)
    bev: torch.Tensor  # (BEV_CHANNELS, rows / 2, cols / 2)
    heatmap: torch.Tensor  # (classes, rows / 2, cols / 2) logits
    regression: torch.Tensor  # (REG_CHANNELS, rows / 2, cols / 2)
    grid: Grid


def full_grid(cfg: LearnedConfig) -> Grid:
    """The whole detection range of ``cfg`` as one pillar grid (what inference runs on).

    Parameters
    ----------
    cfg : LearnedConfig
        The range (x_min, y_min, grid_shape) and pillar size.

    Returns
    -------
    Grid
        The grid.
    """
    rows, cols = cfg.grid_shape
    return Grid(cfg.x_min, cols, cfg.y_min, rows, cfg.pillar)


def ground_map(points: torch.Tensor, grid: Grid, cell: float) -> torch.Tensor:
    """Coarse ground height (Hg, Wg): lowest point per cell, opened (min then max filter) to clear cars
    and people, empty cells filled from their neighbours (or the median of the filled cells).

    Parameters
    ----------
    points : torch.Tensor
        (N, >= 3) points inside ``grid``.
    grid : Grid
        The pillar grid the map covers.
    cell : float
        The ground map's cell, m.

    Returns
    -------
    torch.Tensor
        (Hg, Wg) ground height per cell.
    """
    wg = max(1, int(round(grid.cols * grid.pillar / cell)))
    hg = max(1, int(round(grid.rows * grid.pillar / cell)))
    gi = ((points[:, 0] - grid.x0) / cell).long().clamp(0, wg - 1)
    gj = ((points[:, 1] - grid.y0) / cell).long().clamp(0, hg - 1)
    g = torch.full((hg * wg,), float("inf"))
    g = g.scatter_reduce(0, gj * wg + gi, points[:, 2], reduce="amin").view(1, 1, hg, wg)
    low = -F.max_pool2d(-g, 3, 1, 1)  # min filter: a car's roof cell takes its neighbours' ground
    low = torch.where(torch.isfinite(low), low, torch.full_like(low, float("-inf")))
    opened = F.max_pool2d(low, 3, 1, 1)  # max filter: back up to the local ground on slopes
    opened = torch.where(torch.isfinite(opened), torch.minimum(opened, torch.where(torch.isfinite(g), g, opened)), opened)
    filled = opened
    for _ in range(6):
        if bool(torch.isfinite(filled).all()):
            break
        grown = F.max_pool2d(filled, 3, 1, 1)
        filled = torch.where(torch.isfinite(filled), filled, grown)
    finite = torch.isfinite(filled)
    fallback = filled[finite].median() if bool(finite.any()) else torch.tensor(-ALTITUDE)
    return torch.where(finite, filled, fallback).view(hg, wg)


def sample_ground(ground: torch.Tensor, xy: torch.Tensor, grid: Grid, cell: float) -> torch.Tensor:
    """Ground height under metric points ``xy`` (M, 2), bilinear in the ground map.

    Parameters
    ----------
    ground : torch.Tensor
        (Hg, Wg) ground height map.
    xy : torch.Tensor
        (M, 2) metric positions.
    grid : Grid
        The pillar grid the map was made on (its origin).
    cell : float
        The ground map's cell size (m).

    Returns
    -------
    torch.Tensor
        (M,) ground heights.
    """
    from .ops import bev_sample

    return bev_sample(ground[None], xy, (grid.x0, grid.y0), cell)[:, 0]


class PillarEncoder(nn.Module):
    """Point-wise MLP and max over each pillar, plus per-pillar point counts in voxel layers above the ground."""

    def __init__(self, cfg: LearnedConfig):
        super().__init__()
        self.cfg = cfg
        self.mlp = nn.Sequential(nn.Linear(7, PILLAR_CHANNELS, bias=False), nn.BatchNorm1d(PILLAR_CHANNELS), nn.ReLU())
        self.out_channels = PILLAR_CHANNELS + cfg.height_slices

    def forward(self, points: torch.Tensor, grid: Grid):
        """Points (N, 4) x y z reflectance -> (points (N', 4) inside ``grid``, height (N',), ground map (Hg, Wg),
        pillar centres (P, 3), pillar features (P, PILLAR_CHANNELS), BEV image (out_channels, rows, cols)).

        Parameters
        ----------
        points : torch.Tensor
            (N, 4) x y z reflectance.
        grid : Grid
            The pillar grid; points outside it are dropped.

        Returns
        -------
        tuple of torch.Tensor
            (points (N', 4), height above the ground map (N',), ground map (Hg, Wg), pillar centres (P, 3),
            pillar features (P, PILLAR_CHANNELS), BEV image (out_channels, rows, cols)).
        """
        cfg = self.cfg
        inside = ((points[:, 0] >= grid.x0) & (points[:, 0] < grid.x1) & (points[:, 1] >= grid.y0) & (points[:, 1] < grid.y1))
        points = points[inside]
        ground = ground_map(points, grid, cfg.ground_cell)
        height = points[:, 2] - sample_ground(ground, points[:, :2], grid, cfg.ground_cell)
        col = ((points[:, 0] - grid.x0) / grid.pillar).long().clamp(0, grid.cols - 1)
        row = ((points[:, 1] - grid.y0) / grid.pillar).long().clamp(0, grid.rows - 1)
        flat = row * grid.cols + col
        cells, inverse, counts = torch.unique(flat, return_inverse=True, return_counts=True)
        n_p = cells.numel()
        mean_h = torch.zeros(n_p).index_add_(0, inverse, height) / counts
        mean_z = torch.zeros(n_p).index_add_(0, inverse, points[:, 2]) / counts
        cx = grid.x0 + (cells % grid.cols + 0.5) * grid.pillar
        cy = grid.y0 + (cells // grid.cols + 0.5) * grid.pillar
        feats = torch.stack([
            height, (points[:, 2] + ALTITUDE) / 5.0, points[:, 3],
            (points[:, 0] - cx[inverse]) / grid.pillar, (points[:, 1] - cy[inverse]) / grid.pillar,
            height - mean_h[inverse], torch.hypot(points[:, 0], points[:, 1]) / 100.0,
        ], dim=1)
        point_feats = self.mlp(feats)
        pillar_feats = torch.zeros(n_p, PILLAR_CHANNELS).scatter_reduce(
            0, inverse[:, None].expand(-1, PILLAR_CHANNELS), point_feats, reduce="amax", include_self=False)
        layer = ((height - SLICE_BOTTOM) / SLICE_HEIGHT).floor().long()
        in_layers = (layer >= 0) & (layer < cfg.height_slices)
        occupancy = torch.zeros(n_p * cfg.height_slices)
        occupancy.index_add_(0, (inverse * cfg.height_slices + layer)[in_layers], torch.ones(int(in_layers.sum())))
        occupancy = torch.log1p(occupancy.view(n_p, cfg.height_slices))
        bev = torch.zeros(grid.rows * grid.cols, self.out_channels)
        bev[cells] = torch.cat([pillar_feats, occupancy], dim=1)
        bev = bev.t().reshape(self.out_channels, grid.rows, grid.cols)
        pillar_xyz = torch.stack([cx, cy, mean_z], dim=1)
        return points, height, ground, pillar_xyz, pillar_feats, bev


def _conv(c_in: int, c_out: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU())


class BEVBackbone(nn.Module):
    """Two 2D stages (stride 2 and 4 of the pillar grid), the deeper one upsampled and concatenated."""

    def __init__(self, c_in: int):
        super().__init__()
        self.block1 = nn.Sequential(_conv(c_in, 24, 2), _conv(24, 24))
        self.block2 = nn.Sequential(_conv(24, 48, 2), _conv(48, 48), _conv(48, 48))
        self.up2 = nn.Sequential(nn.ConvTranspose2d(48, 24, 2, 2, bias=False), nn.BatchNorm2d(24), nn.ReLU())
        self.out_channels = BEV_CHANNELS

    def forward(self, bev: torch.Tensor) -> torch.Tensor:
        """BEV image (c_in, rows, cols) -> features (BEV_CHANNELS, rows / 2, cols / 2).

        Parameters
        ----------
        bev : torch.Tensor
            (c_in, rows, cols) the pillar image.

        Returns
        -------
        torch.Tensor
            (BEV_CHANNELS, rows / 2, cols / 2) features.
        """
        x1 = self.block1(bev[None])
        x2 = self.up2(self.block2(x1))
        return torch.cat([x1, x2], dim=1)[0]


class CenterHead(nn.Module):
    """Class heatmap and box regression per stride-2 cell."""

    def __init__(self, c_in: int, classes: int):
        super().__init__()
        self.shared = nn.Sequential(nn.Conv2d(c_in, 32, 1, bias=False), nn.BatchNorm2d(32), nn.ReLU())
        self.heatmap = nn.Conv2d(32, classes, 1)
        self.regression = nn.Conv2d(32, REG_CHANNELS, 1)
        nn.init.constant_(self.heatmap.bias, -2.19)  # CenterNet's prior: sigmoid = 0.1

    def forward(self, bev: torch.Tensor):
        """BEV features (c_in, H, W) -> (heatmap logits (classes, H, W), box regression (REG_CHANNELS, H, W)).

        Parameters
        ----------
        bev : torch.Tensor
            (c_in, H, W) BEV features.

        Returns
        -------
        tuple of torch.Tensor
            (heatmap logits (classes, H, W), box regression (REG_CHANNELS, H, W)).
        """
        x = self.shared(bev[None])
        return self.heatmap(x)[0], self.regression(x)[0]


class Stage1(nn.Module):
    """Encoder, backbone and proposal head: ``forward(points, grid) -> Encoded``."""

    def __init__(self, cfg: LearnedConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = PillarEncoder(cfg)
        self.backbone = BEVBackbone(self.encoder.out_channels)
        self.head = CenterHead(self.backbone.out_channels, len(CLASS_SIZES))

    def forward(self, points: torch.Tensor, grid: Grid) -> Encoded:
        """Points (N, 4) x y z reflectance on ``grid`` -> :class:`Encoded` (its fields give the shapes).

        Parameters
        ----------
        points : torch.Tensor
            (N, 4) x y z reflectance.
        grid : Grid
            The pillar grid (a training window or :func:`full_grid`).

        Returns
        -------
        Encoded
            The encoder's, backbone's and head's outputs.
        """
        pts, height, ground, pillar_xyz, pillar_feats, bev_in = self.encoder(points, grid)
        bev = self.backbone(bev_in)
        heat, reg = self.head(bev)
        return Encoded(pts, height, ground, pillar_xyz, pillar_feats, bev, heat, reg, grid)


def decode_cells(enc: Encoded, cfg: LearnedConfig, rows: torch.Tensor, cols: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Boxes (K, 7) from the regression at stride-2 cells (rows, cols) for the given class labels.

    Parameters
    ----------
    enc : Encoded
        Stage one's output (regression map, ground map, grid).
    cfg : LearnedConfig
        Gives the ground map's cell size.
    rows, cols : torch.Tensor
        (K,) long stride-2 cell indices.
    labels : torch.Tensor
        (K,) long class indices (pick each class's size prior and yaw period).

    Returns
    -------
    torch.Tensor
        (K, 7) boxes (cx, cy, cz, length, width, height, yaw).
    """
    cell = 2 * enc.grid.pillar
    reg = enc.regression[:, rows, cols].t()
    x = enc.grid.x0 + (cols.float() + 0.5 + reg[:, 0]) * cell
    y = enc.grid.y0 + (rows.float() + 0.5 + reg[:, 1]) * cell
    ground = sample_ground(enc.ground, torch.stack([x, y], dim=1), enc.grid, cfg.ground_cell)
    sizes = torch.tensor(CLASS_SIZES)[labels]
    dims = sizes * torch.exp(reg[:, 3:6].clamp(-3, 3))
    k = torch.tensor(YAW_PERIOD_FACTOR, dtype=torch.float32)[labels]
    yaw = torch.atan2(reg[:, 6], reg[:, 7]) / k
    return torch.stack([x, y, ground + reg[:, 2], dims[:, 0], dims[:, 1], dims[:, 2], yaw], dim=1)


def proposals(enc: Encoded, cfg: LearnedConfig, count: int, threshold: float):
    """Top ``count`` heatmap peaks (3x3 local maxima) above ``threshold``.

    Parameters
    ----------
    enc : Encoded
        Stage one's output.
    cfg : LearnedConfig
        The detector's configuration.
    count : int
        Most peaks taken.
    threshold : float
        Smallest sigmoid heatmap score kept.

    Returns
    -------
    tuple of torch.Tensor
        (boxes (K, 7), scores (K,), labels (K,) long).
    """
    heat = torch.sigmoid(enc.heatmap)
    peaks = heat * (F.max_pool2d(heat[None], 3, 1, 1)[0] == heat)
    classes, rows, cols = peaks.shape
    scores, flat = torch.topk(peaks.reshape(-1), min(count, peaks.numel()))
    keep = scores > threshold
    scores, flat = scores[keep], flat[keep]
    labels = flat // (rows * cols)
    rem = flat % (rows * cols)
    boxes = decode_cells(enc, cfg, rem // cols, rem % cols, labels)
    return boxes, scores, labels
