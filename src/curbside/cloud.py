"""The Cloud container: columns of equal length plus a CRS and metadata.

Keep it boring: no processing logic lives here, only masking, concatenation, rigid
transforms and validation of its own invariants.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from ._fit import range_problem
from .errors import DataError

# Standard columns and their dtypes; any other named column is an "extra" column.
STANDARD_DTYPES: dict[str, np.dtype] = {
    "intensity": np.dtype(np.uint16),
    "rgb": np.dtype(np.uint16),
    "classification": np.dtype(np.uint8),
    "gps_time": np.dtype(np.float64),
    "ring": np.dtype(np.uint16),
    "return_number": np.dtype(np.uint8),
    "number_of_returns": np.dtype(np.uint8),
    "instance": np.dtype(np.int32),
}


class Cloud:
    """Points as columns: ``xyz`` float64 (N,3) and any number of named columns of length N.

    ``crs`` is a :class:`pyproj.CRS` or None; ``meta`` carries source name, sensor,
    acquisition datetime and whatever a stage must pass along.
    """

    __slots__ = ("xyz", "columns", "crs", "meta")

    def __init__(self, xyz, columns: Mapping[str, Any] | None = None, crs=None, meta: Mapping | None = None, **kw):
        xyz = np.asarray(xyz, dtype=np.float64)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            if xyz.size == 0:
                xyz = xyz.reshape(0, 3)
            else:
                raise DataError(f"xyz must have shape (N, 3); got {xyz.shape}")
        self.xyz = np.ascontiguousarray(xyz)
        self.columns: dict[str, np.ndarray] = {}
        self.crs = _as_crs(crs)
        self.meta: dict[str, Any] = dict(meta or {})
        for name, values in {**(columns or {}), **kw}.items():
            if values is not None:
                self[name] = values

    # -- columns ---------------------------------------------------------------
    def __len__(self) -> int:
        return self.xyz.shape[0]

    def __contains__(self, name: str) -> bool:
        return name in ("xyz", "x", "y", "z") or name in self.columns

    def __getitem__(self, key):
        """``cloud["classification"]``: a column (``"x"``, ``"y"``, ``"z"``: a coordinate of ``xyz``);
        ``cloud[mask]``, ``cloud[indices]``, ``cloud[a:b]``: a new Cloud of those points, as
        :meth:`subset` (every column, the CRS and meta kept)."""
        if isinstance(key, str):
            return self._column(key)
        if isinstance(key, (int, np.integer)):
            raise DataError(f"cloud[{key}]: select points with a mask, an index array or a slice "
                            f"(cloud[[{key}]] for one point), or name a column")
        index = key if isinstance(key, slice) else np.asarray(key)
        if isinstance(index, np.ndarray):
            if index.dtype == bool and index.shape != (len(self),):
                raise DataError(f"a boolean mask of shape {index.shape} cannot select from {len(self)} points; "
                                f"it needs one value per point")
            if index.dtype != bool and not np.issubdtype(index.dtype, np.integer):
                raise DataError(f"cannot select points with an array of {index.dtype}: use a boolean mask, "
                                "integer indices or a column name")
        try:
            return self.subset(index)
        except IndexError as exc:
            raise DataError(f"point index out of range for {len(self)} points ({exc})") from None

    def _column(self, name: str) -> np.ndarray:
        if name == "xyz":
            return self.xyz
        if name in self.columns:
            return self.columns[name]
        if name in ("x", "y", "z"):
            return self.xyz[:, "xyz".index(name)]
        raise DataError(f"cloud has no {name!r} column; got columns {', '.join(self.column_names)} (and x, y, z)")

    def __setitem__(self, name: str, values) -> None:
        if name == "xyz":
            self.xyz = np.ascontiguousarray(np.asarray(values, dtype=np.float64).reshape(-1, 3))
            return
        arr = np.asarray(values)
        if name in STANDARD_DTYPES:
            problem = range_problem(arr, STANDARD_DTYPES[name])
            if problem:  # the cast would wrap them silently
                raise DataError(f"column {name!r} holds {problem}: rescale or clip it to "
                                f"{STANDARD_DTYPES[name].name} before making the cloud")
            arr = arr.astype(STANDARD_DTYPES[name], copy=False)
        if name == "rgb" and (arr.ndim != 2 or arr.shape[1] != 3):
            raise DataError(f"rgb must have shape (N, 3); got {arr.shape}")
        if arr.shape[0] != len(self):
            raise DataError(f"column {name!r} has {arr.shape[0]} values for {len(self)} points")
        self.columns[name] = arr

    def get(self, name: str, default=None):
        """The column ``name``, or ``default`` when the cloud has none."""
        return self.columns.get(name, default)

    @property
    def column_names(self) -> list[str]:
        """``xyz`` and the names of the other columns, in order."""
        return ["xyz", *self.columns]

    @property
    def x(self) -> np.ndarray:
        """The x coordinates (a view of ``xyz``)."""
        return self.xyz[:, 0]

    @property
    def y(self) -> np.ndarray:
        """The y coordinates (a view of ``xyz``)."""
        return self.xyz[:, 1]

    @property
    def z(self) -> np.ndarray:
        """The z coordinates (a view of ``xyz``)."""
        return self.xyz[:, 2]

    # -- selection and combination ---------------------------------------------
    def subset(self, index) -> "Cloud":
        """A new cloud of the points selected by a boolean mask or an index array."""
        return Cloud(self.xyz[index], {k: v[index] for k, v in self.columns.items()}, self.crs, self.meta)

    __call__ = subset

    def copy(self) -> "Cloud":
        """A deep copy: coordinates, columns and metadata; the CRS object is shared (immutable)."""
        return Cloud(self.xyz.copy(), {k: v.copy() for k, v in self.columns.items()}, self.crs, dict(self.meta))

    @staticmethod
    def concat(clouds: Iterable["Cloud"]) -> "Cloud":
        """Concatenate clouds; columns present in only some clouds are filled with zeros."""
        clouds = [c for c in clouds]
        if not clouds:
            return Cloud(np.empty((0, 3)))
        names: dict[str, np.ndarray] = {}
        for c in clouds:
            for k, v in c.columns.items():
                names.setdefault(k, v)
        crs = clouds[0].crs
        for c in clouds[1:]:
            if (c.crs is None) != (crs is None) or (crs is not None and not c.crs.equals(crs)):
                raise DataError("cannot concatenate clouds in different CRSs; reproject them first")
        cols = {}
        for k, proto in names.items():
            parts = []
            for c in clouds:
                if k in c.columns:
                    parts.append(c.columns[k])
                else:
                    parts.append(np.zeros((len(c),) + proto.shape[1:], dtype=proto.dtype))
            cols[k] = np.concatenate(parts)
        return Cloud(np.concatenate([c.xyz for c in clouds]), cols, crs, clouds[0].meta)

    def transformed(self, rotation=None, translation=None, scale: float = 1.0) -> "Cloud":
        """A copy under x' = scale * R x + t (a rigid or similarity transform)."""
        R = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
        t = np.zeros(3) if translation is None else np.asarray(translation, dtype=np.float64)
        out = self.copy()
        out.xyz = scale * self.xyz @ R.T + t
        return out

    # -- laspy -----------------------------------------------------------------
    @staticmethod
    def from_laspy(las) -> "Cloud":
        """A Cloud from a ``laspy.LasData`` (every dimension, extra bytes, CRS, scale/offset)."""
        from .io.las import record_to_cloud

        return record_to_cloud(las.points, las.header, "laspy")

    def to_laspy(self, point_format: int | None = None):
        """A ``laspy.LasData`` (LAS 1.4, point format 6+) holding this cloud."""
        import laspy

        from .io.las import fill_record, make_header

        header = make_header(self, point_format)
        las = laspy.LasData(header)
        las.points = laspy.ScaleAwarePointRecord.zeros(len(self), header=header)
        fill_record(las.points, self)
        return las

    # -- checks ----------------------------------------------------------------
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(mins, maxs) of the coordinates; a DataError for an empty cloud."""
        if len(self) == 0:
            raise DataError("cloud is empty: it has no bounds")
        return self.xyz.min(axis=0), self.xyz.max(axis=0)

    def check_finite(self, source: str = "cloud") -> "Cloud":
        """Raise a DataError naming how many coordinates are NaN or infinite."""
        # One sum (14 us on 20k points, against 350 us for the per-row test) is finite whenever every value is
        # (NaN and inf propagate); only a non-finite sum (or an overflow) needs the rows counted.
        with np.errstate(over="ignore", invalid="ignore"):
            total = np.sum(self.xyz)
        if np.isfinite(total):
            return self
        bad = ~np.isfinite(self.xyz).all(axis=1)
        if bad.any():
            raise DataError(
                f"{source}: {int(bad.sum())} of {len(self)} points have NaN or infinite coordinates; "
                "remove them first (e.g. cloud.subset(np.isfinite(cloud.xyz).all(axis=1)))"
            )
        return self

    def __repr__(self) -> str:
        crs = self.crs.to_string() if self.crs is not None else "no CRS"
        return f"Cloud({len(self)} points, columns={self.column_names}, crs={crs})"


def _as_crs(crs):
    from .crs import parse_crs

    return None if crs is None else parse_crs(crs)
