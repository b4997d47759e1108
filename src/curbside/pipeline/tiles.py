"""The tile plan: square tiles of a chosen size over a catalogue, each with a buffer (halo).

Tiles are anchored at the catalogue's minimum corner (the same corner an untiled run's grids start
from), so every grid a stage lays over a tile lines up with the grid of the untiled run.  Each
point belongs to the *core* of exactly one tile (half-open boxes ``[x0, x1) x [y0, y1)``); the
buffer around a core is read, used by the stage and dropped, as lidR's ``LAScatalog`` does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError


@dataclass(frozen=True)
class Tile:
    """One tile: its grid position, its core box and its buffered box (xmin, ymin, xmax, ymax)."""

    col: int
    row: int
    core: tuple[float, float, float, float]
    buffered: tuple[float, float, float, float]
    files: tuple[int, ...]  # catalogue indices of the files its buffered box meets
    # the box whose points the tile reads whole; between it and ``buffered`` only each grid cell's
    # lowest point (the plan's reduced ring).  None: the whole buffer is read whole.
    points_box: tuple[float, float, float, float] | None = None

    @property
    def name(self) -> str:
        """The tile's name, ``tile_CCCC_RRRR`` (column, row)."""
        return f"tile_{self.col:04d}_{self.row:04d}"

    def core_mask(self, xy: np.ndarray) -> np.ndarray:
        """True for the points of ``xy`` in this tile's core (half-open, so no point is in two cores)."""
        x0, y0, x1, y1 = self.core
        return (xy[:, 0] >= x0) & (xy[:, 0] < x1) & (xy[:, 1] >= y0) & (xy[:, 1] < y1)

    def buffered_mask(self, xy: np.ndarray) -> np.ndarray:
        """True for the points of ``xy`` in this tile's buffered box (half-open on the high side)."""
        x0, y0, x1, y1 = self.buffered
        return (xy[:, 0] >= x0) & (xy[:, 0] < x1) & (xy[:, 1] >= y0) & (xy[:, 1] < y1)

    def describe(self) -> str:
        """The tile's name and its core box, in one line."""
        x0, y0, x1, y1 = self.core
        return f"{self.name} [{x0:.2f}, {y0:.2f}] - [{x1:.2f}, {y1:.2f}]"


@dataclass(frozen=True)
class TilePlan:
    """All tiles of a run; ``origin`` is the corner the tile grid (and every stage grid) starts at."""

    origin: tuple[float, float]
    tile_size: float
    buffer: float
    tiles: tuple[Tile, ...]
    shape: tuple[int, int] = (0, 0)  # columns, rows of the tile grid over the catalogue's bounds
    # the reduced ring: (point buffer m, cell m) when points beyond ``point_buffer`` of a core are
    # kept only as the lowest point per ``cell`` (see spill.reduce_ring), else None
    ring: tuple[float, float] | None = None

    def __len__(self) -> int:
        return len(self.tiles)


# The largest tile side or buffer taken, m: a 100 km tile holds 1e10 points at 1 point/m2, far more than
# one machine holds as one tile; a larger value is a typo (1e5 for 1e3) or an overflow, not a plan.
MAX_TILING_M = 100_000.0
# The smallest tile of a stage that lays no grid of its own (objects): below a metre a tile holds a
# handful of points and its buffer is all the work.
MIN_TILE_M = 1.0


def check_tile_size(value, align: float = 0.0, option: str = "--tile-size", stage: str = "the stage",
                    where: str = "") -> None:
    """ParameterError in one line naming ``option`` (after ``where``, e.g. a pipeline file) and the range,
    for a tile side that is not a number of metres from the stage's grid block (``align``; MIN_TILE_M
    without one) to MAX_TILING_M.

    Why a lower bound: a tile is a whole number of the stage's grid blocks, so a smaller value was
    silently rounded up to one block (``--tile 0.001`` ran 64 m tiles).

    Parameters
    ----------
    value : float
        The tile side given, m.
    align : float, optional
        The stage's grid block, m (0: none; the floor is then MIN_TILE_M).
    option : str, optional
        The option's name as the user wrote it (``--tile`` or ``--tile-size``).
    stage : str, optional
        The stage's name, for the message.
    where : str, optional
        Where the value came from (a pipeline file), put before the message.
    """
    low = align if align > 0 else MIN_TILE_M
    if isinstance(value, (int, float)) and math.isfinite(value) and low - 1e-9 <= value <= MAX_TILING_M:
        return
    shown = f"{value:g}" if isinstance(value, (int, float)) else repr(value)
    why = (f"{stage} lays its grid in {align:g} m blocks and a tile is a whole number of them" if align > 0 else
           "smaller tiles hold a handful of points each")
    number = isinstance(value, (int, float)) and not math.isnan(value)
    fix = (f"{MAX_TILING_M:g} or less" if number and value > MAX_TILING_M else f"{low:g} or more" if number
           else f"{low:g} to {MAX_TILING_M:g}")
    raise ParameterError(f"{where}{option} {shown}: a tile is {low:g} to {MAX_TILING_M:g} m ({why}); give {option} {fix}")


def check_buffer(value, option: str = "--buffer") -> None:
    """ParameterError in one line naming ``option`` and the range, for a buffer that is not a number of
    metres from 0 to MAX_TILING_M (NaN and infinity included)."""
    if isinstance(value, (int, float)) and math.isfinite(value) and 0 <= value <= MAX_TILING_M:
        return
    shown = f"{value:g}" if isinstance(value, (int, float)) else repr(value)
    lower = f"lower {option}, or " if isinstance(value, (int, float)) and value > MAX_TILING_M else ""
    raise ParameterError(f"{option} {shown}: a buffer is 0 to {MAX_TILING_M:g} m; {lower}leave it out for the buffer "
                         "the stage declares")


def round_up(value: float, step: float) -> float:
    """``value`` rounded up to a whole number of ``step`` (step <= 0: unchanged)."""
    if step <= 0:
        return value
    return math.ceil(value / step - 1e-9) * step


def plan_tiles(catalog, tile_size: float, buffer: float, align: float = 0.0, ring=None) -> TilePlan:
    """Lay square tiles of ``tile_size`` m with a ``buffer`` m halo over the catalogue.

    Parameters
    ----------
    catalog : Catalog
        The indexed inputs.
    tile_size, buffer : float
        Core side and halo width, m.
    align : float
        The stage's grid alignment, m: tile size and buffer are rounded up to whole multiples so
        the stage's grid on a tile lines up with its grid on the whole area.
    ring : (point_buffer, cell), optional
        Read points whole only within ``point_buffer`` m of a core, and between that and the
        buffer only the lowest point of each ``cell`` m grid cell (a stage whose reach beyond
        ``point_buffer`` is through its grid of lowest points alone: SMRF).

    Returns
    -------
    TilePlan
        Tiles in row-major order (south to north, west to east); tiles whose core meets no input
        file are left out.
    """
    check_tile_size(tile_size, align)
    check_buffer(buffer)
    tile_size, buffer = round_up(tile_size, align), round_up(buffer, align)
    if ring is not None and not (0 <= ring[0] < buffer and ring[1] > 0):
        ring = None  # the points' reach covers the whole buffer: nothing to reduce
    xmin, ymin, xmax, ymax = catalog.bounds
    ncols = int(math.floor((xmax - xmin) / tile_size)) + 1
    nrows = int(math.floor((ymax - ymin) / tile_size)) + 1
    if ncols * nrows > 10_000_000:
        raise ParameterError(f"a {tile_size:g} m tile over {xmax - xmin:.0f} x {ymax - ymin:.0f} m gives {ncols} x {nrows} "
                             "tiles; use a larger --tile-size")
    tiles = []
    for row in range(nrows):
        for col in range(ncols):
            x0, y0 = xmin + col * tile_size, ymin + row * tile_size
            core = (x0, y0, x0 + tile_size, y0 + tile_size)
            if not catalog.files_in((core[0], core[1], core[2] - 1e-9, core[3] - 1e-9)):
                continue
            buffered = (x0 - buffer, y0 - buffer, core[2] + buffer, core[3] + buffer)
            files = tuple(catalog.files_in(buffered))
            inner = None if ring is None else (x0 - ring[0], y0 - ring[0], core[2] + ring[0], core[3] + ring[0])
            tiles.append(Tile(col, row, core, buffered, files, inner))
    return TilePlan((xmin, ymin), tile_size, buffer, tuple(tiles), (ncols, nrows), ring)
