"""What every ground filter shares: the result type, the DTM grid and the checks at the door.

A filter takes an (N, 3) float64 array of projected coordinates in metres and returns a
:class:`GroundResult`: a boolean ground mask in input order, the surface it fitted (a
:class:`DTMGrid`) where the method makes one, its name, its parameters and timings.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError, ParameterError

MIN_POINTS = 3


@dataclass(frozen=True)
class DTMGrid:
    """A node-registered height grid: ``heights[j, i]`` is the height at
    ``(origin[0] + i * resolution, origin[1] + j * resolution)``; NaN where unknown.

    Row 0 is the southern-most row (y grows with j), as in the cloth of CSF.
    """

    origin: tuple[float, float]
    resolution: float
    heights: np.ndarray
    crs: Any = None

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx) of the height grid."""
        return self.heights.shape

    def node_coordinates(self) -> tuple[np.ndarray, np.ndarray]:
        """x of every column and y of every row.

        Returns
        -------
        x : (nx,) float array
            The columns' x, m.
        y : (ny,) float array
            The rows' y, m.
        """
        ny, nx = self.heights.shape
        return (self.origin[0] + self.resolution * np.arange(nx), self.origin[1] + self.resolution * np.arange(ny))

    def sample(self, x, y) -> np.ndarray:
        """Bilinear height at (x, y); positions outside the grid take the nearest edge value.

        Parameters
        ----------
        x, y : float or array
            Positions, m (broadcast together).

        Returns
        -------
        float array
            The heights, shaped as ``x`` and ``y``.
        """
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        ny, nx = self.heights.shape
        fx = np.clip((x - self.origin[0]) / self.resolution, 0.0, nx - 1.0)
        fy = np.clip((y - self.origin[1]) / self.resolution, 0.0, ny - 1.0)
        i0 = np.minimum(fx.astype(np.int64), max(nx - 2, 0))
        j0 = np.minimum(fy.astype(np.int64), max(ny - 2, 0))
        i1 = np.minimum(i0 + 1, nx - 1)
        j1 = np.minimum(j0 + 1, ny - 1)
        tx = fx - i0
        ty = fy - j0
        h = self.heights
        return (h[j0, i0] * (1 - tx) * (1 - ty) + h[j0, i1] * tx * (1 - ty)
                + h[j1, i0] * (1 - tx) * ty + h[j1, i1] * tx * ty)

    def to_raster(self):
        """The grid as a north-up :class:`curbside.harmonise.dtm.Raster` (cells centred on the
        nodes, row 0 the northern-most, NaN as nodata).

        Returns
        -------
        Raster
            The heights (nodata -9999), with this grid's resolution and CRS.
        """
        from ..harmonise.dtm import Raster

        ny, _ = self.heights.shape
        r = self.resolution
        nodata = -9999.0
        heights = np.where(np.isfinite(self.heights), self.heights, nodata)[::-1]
        return Raster(np.ascontiguousarray(heights), self.origin[0] - 0.5 * r,
                      self.origin[1] + (ny - 1) * r + 0.5 * r, r, self.crs, nodata)

    def write(self, path) -> Path:
        """Write as a Cloud Optimized GeoTIFF (``.tif``: float32, CRS, nodata -9999, tiled, through
        :func:`curbside.harmonise.dtm.write_geotiff`), ESRI ASCII grid (``.asc``, cell centres on
        the nodes, CRS in a ``.prj``) or ``.npz``.

        Parameters
        ----------
        path : str or Path
            The file; its suffix picks the format (ParameterError for another).

        Returns
        -------
        Path
            The file written.
        """
        from ..io import atomic_output

        path = Path(path)
        suffix = path.suffix.lower()
        if suffix in (".tif", ".tiff"):
            from ..harmonise.dtm import write_geotiff

            return write_geotiff(self.to_raster(), path, source="curbside ground")
        if suffix == ".npz":
            with atomic_output(path) as tmp:
                with open(tmp, "wb") as fh:
                    np.savez_compressed(fh, heights=self.heights, origin=np.asarray(self.origin),
                                        resolution=np.float64(self.resolution),
                                        crs=np.str_(self.crs.to_wkt() if self.crs is not None else ""))
            return path
        if suffix != ".asc":
            raise ParameterError(f"{path}: name the DTM .tif (GeoTIFF), .asc (ESRI ASCII grid) or .npz")
        ny, nx = self.heights.shape
        nodata = -9999.0
        grid = np.where(np.isfinite(self.heights), self.heights, nodata)[::-1]  # ASC rows run north to south
        with atomic_output(path) as tmp:
            with open(tmp, "w") as fh:
                fh.write(f"ncols {nx}\nnrows {ny}\nxllcenter {self.origin[0]:.6f}\nyllcenter {self.origin[1]:.6f}\n"
                         f"cellsize {self.resolution:.6f}\nnodata_value {nodata:g}\n")
                np.savetxt(fh, grid, fmt="%.3f")
        if self.crs is not None:
            with atomic_output(path.with_suffix(".prj")) as tmp:
                Path(tmp).write_text(self.crs.to_wkt("WKT1_ESRI"))
        return path

    @staticmethod
    def read(path) -> "DTMGrid":
        """Read back a grid written by :meth:`write`.

        Parameters
        ----------
        path : str or Path
            A ``.tif``/``.tiff``, ``.npz`` or ``.asc`` file (with its ``.prj`` where there is one).

        Returns
        -------
        DTMGrid
            The grid, NaN where the file has nodata.
        """
        path = Path(path)
        if path.suffix.lower() in (".tif", ".tiff"):
            from ..harmonise.dtm import read_geotiff

            raster = read_geotiff(path)
            r = raster.resolution
            heights = np.where(raster.valid(), raster.heights, np.nan).astype(np.float64)[::-1].copy()
            ny = heights.shape[0]
            return DTMGrid((raster.x0 + 0.5 * r, raster.y_top - (ny - 1) * r - 0.5 * r), r, heights, crs=raster.crs)
        if path.suffix.lower() == ".npz":
            with np.load(path) as data:
                crs = str(data["crs"]) or None
                return DTMGrid(tuple(float(v) for v in data["origin"]), float(data["resolution"]),
                               data["heights"].copy(), crs=_crs_or_none(crs))
        header = {}
        with open(path) as fh:
            for _ in range(6):
                key, value = fh.readline().split()
                header[key.lower()] = float(value)
            grid = np.loadtxt(fh, ndmin=2)[::-1].copy()
        grid[grid == header.get("nodata_value", -9999.0)] = np.nan
        prj = path.with_suffix(".prj")
        return DTMGrid((header["xllcenter"], header["yllcenter"]), header["cellsize"], grid,
                       crs=_crs_or_none(prj.read_text()) if prj.exists() else None)


def _crs_or_none(text):
    if not text:
        return None
    from pyproj import CRS

    return CRS.from_user_input(text)


@dataclass
class GroundResult:
    """Output of a ground filter: ``mask[i]`` is True where input point i is ground."""

    mask: np.ndarray
    method: str
    surface: DTMGrid | None = None
    params: Any = None
    timings: dict[str, float] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def n_ground(self) -> int:
        """How many points the filter called ground."""
        return int(np.count_nonzero(self.mask))

    @property
    def ground_fraction(self) -> float:
        """Share of the points called ground (0 for an empty cloud)."""
        return self.n_ground / max(len(self.mask), 1)

    def summary(self) -> str:
        """One line: method, ground points of all, their share and the total time.

        Returns
        -------
        str
            E.g. ``"smrf: 20710 of 38010 points ground (54.5 %) in 4823.9 ms"``.
        """
        total = sum(self.timings.values())
        return (f"{self.method}: {self.n_ground} of {len(self.mask)} points ground "
                f"({100 * self.ground_fraction:.1f} %) in {1000 * total:.1f} ms")


def coordinates(cloud, stage: str) -> np.ndarray:
    """The (N, 3) float64 coordinates of a Cloud or array, checked: enough points, finite, metres.

    Parameters
    ----------
    cloud : Cloud or (N, 3) array
        The points.
    stage : str
        The filter's name, for the errors.

    Returns
    -------
    (N, 3) float64 array
        The coordinates (DataError for too few, non-finite or ill-shaped ones; a Cloud in degrees or
        feet is refused).
    """
    from ..cloud import Cloud

    if isinstance(cloud, Cloud):
        from ..crs import require_projected

        require_projected(cloud, f"{stage} (cloth, cells and thresholds in metres)")  # degrees or feet
        xyz = cloud.xyz
    else:
        xyz = np.asarray(cloud, dtype=np.float64)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise DataError(f"{stage}: expected a Cloud or an (N, 3) array of x, y, z; got shape {xyz.shape}")
    if xyz.shape[0] < MIN_POINTS:
        raise DataError(f"{stage}: cloud has {xyz.shape[0]} points; ground filtering needs at least {MIN_POINTS}")
    if np.isfinite(xyz.sum()):  # fast path: a NaN or inf anywhere makes the sum non-finite
        return np.ascontiguousarray(xyz, dtype=np.float64)
    bad = ~np.isfinite(xyz).all(axis=1)
    if bad.any():
        raise DataError(f"{stage}: {int(bad.sum())} of {xyz.shape[0]} points have NaN or infinite coordinates; "
                        "remove them first (e.g. cloud.subset(np.isfinite(cloud.xyz).all(axis=1)))")
    return np.ascontiguousarray(xyz, dtype=np.float64)


# A grid beyond this many cells is a parameter mistake (a 1 mm cell over a street), not a job:
# refuse it with a message instead of asking the allocator for terabytes.
MAX_GRID_CELLS = 200_000_000


def grid_index(xyz: np.ndarray, cell: float, stage: str, origin=None):
    """Square-cell indices of points: (ix, iy, nx, ny, origin); ParameterError when the grid is absurd.

    Parameters
    ----------
    xyz : (n, 3) array
        Points.
    cell : float
        Cell size, m.
    stage : str
        Name of the calling stage, for the messages.
    origin : (2,) array, optional
        The grid's low corner; None takes the points' plan minimum.

    Returns
    -------
    ix, iy : (n,) int64 arrays
        Each point's cell column and row.
    nx, ny : int
        Grid size in cells.
    origin : (2,) array
        The low corner used.

    Raises
    ------
    ParameterError
        When the grid has more than ``MAX_GRID_CELLS`` cells (or would not fit in memory).
    """
    lo = xyz[:, :2].min(axis=0) if origin is None else np.asarray(origin, dtype=np.float64)
    extent = xyz[:, :2].max(axis=0) - lo
    nx, ny = (int(v) + 1 for v in np.floor(extent / cell))
    from ..params import check_memory

    # cell index, order and start per point; a few arrays of 8 bytes per cell (starts, values, seeds)
    check_memory(24.0 * len(xyz) + 40.0 * nx * ny, f"{stage}: a {cell:g} m cell over {extent[0]:.0f} x {extent[1]:.0f} m "
                 f"({nx} x {ny} cells)", "use a larger cell (or tile the area)")
    if nx * ny > MAX_GRID_CELLS:
        raise ParameterError(
            f"{stage}: a {cell:g} m cell over {extent[0]:.0f} x {extent[1]:.0f} m gives {nx} x {ny} cells; "
            "use a larger cell (or tile the area)"
        )
    ix = np.floor((xyz[:, 0] - lo[0]) / cell).astype(np.int64)
    iy = np.floor((xyz[:, 1] - lo[1]) / cell).astype(np.int64)
    return ix, iy, nx, ny, lo
