"""Cloud columns -> packed LAS point records, for the LAS/LAZ writer (:mod:`curbside.io.las`) and
the COPC writer (:mod:`curbside.io.copc`) alike.

:func:`fill_record` is the reference: laspy's per-field setters, which round and check each
strided field. :class:`_Packer` gives the same bytes from contiguous columns (each field written
once, coordinates quantised in one numba pass) and hands anything unusual to ``fill_record``, so
errors and results stay its own. Both writers import this module; it imports neither, so the
packer makes no import cycle between them. numba is imported at the packer's first use only.
"""
from __future__ import annotations

import numpy as np

from .._fit import range_problem
from ..errors import FormatError


def fill_record(points, cloud, bounds=None) -> None:
    """Copy a cloud's columns into a laspy record (scaled xyz, standard and extra dims).

    Parameters
    ----------
    points : laspy.ScaleAwarePointRecord
        ``len(cloud)`` zeroed records of the output's header; filled in place.
    cloud : Cloud
        The points.
    bounds : (lo, hi), optional
        The cloud's coordinate bounds when already known.

    Returns
    -------
    None
        FormatError where a coordinate overflows the header's scale and offset or a value does not
        fit a legacy bit field.
    """
    _check_fits(cloud, points, bounds)
    points.x = cloud.xyz[:, 0]
    points.y = cloud.xyz[:, 1]
    points.z = cloud.xyz[:, 2]
    names = set(points.point_format.dimension_names)
    for name, values in cloud.columns.items():
        if name == "rgb":
            points.red, points.green, points.blue = values[:, 0], values[:, 1], values[:, 2]
        elif name == "scan_angle_rank" and "scan_angle" in names:
            # LAS 1.4 scan_angle is in 0.006 degree units; scan_angle_rank in whole degrees
            points.scan_angle = np.round(np.asarray(values, dtype=np.float64) / 0.006).astype(np.int16)
        elif name == "scan_angle" and "scan_angle_rank" in names:
            rank = np.round(np.asarray(values, dtype=np.float64) * 0.006)
            points.scan_angle_rank = np.clip(rank, -90, 90).astype(np.int8)
        elif name in _LEGACY_BITS and name in names and points.point_format.id < 6:
            _fill_bits(points, name, values)
        elif np.asarray(values).ndim == 2:
            for k in range(values.shape[1]):
                _check_record_field(points, f"{name}_{k}", values[:, k])
                points[f"{name}_{k}"] = values[:, k]
        elif name in names:
            _check_record_field(points, name, values)
            points[name] = values


def _check_record_field(points, name: str, values) -> None:
    """:func:`check_field_range` for a whole-field dimension of ``points`` (bit fields: laspy checks those)."""
    field = points.array.dtype.fields.get(name)
    if field is not None:
        check_field_range(name, values, field[0])


def check_field_range(name: str, values, dtype) -> None:
    """A FormatError naming the column where its values do not fit the LAS field's integer type
    (:func:`curbside._fit.range_problem`: numpy's cast would wrap them without a word). The Cloud's
    standard columns (rgb, intensity, classification, ...) are checked when they are set; this
    catches the others (user_data, point_source_id, extra dimensions).

    Parameters
    ----------
    name : str
        The column (the field) name, for the message.
    values : array_like
        The column's values.
    dtype : numpy.dtype
        The field's type in the record.
    """
    problem = range_problem(values, dtype)
    if problem:
        raise FormatError(f"column {name!r} holds {problem}, which its LAS field cannot hold: "
                          "rescale or clip the column before writing")


_LEGACY_BITS = {"classification": 31, "return_number": 7, "number_of_returns": 7}


def _fill_bits(points, name: str, values) -> None:
    """A point format 0-5 bit field: a value it cannot hold is a one-line error, not laspy's overflow."""
    values = np.asarray(values)
    limit = _LEGACY_BITS[name]
    if len(values) and int(values.max()) > limit:
        raise FormatError(f"{name} {int(values.max())} does not fit point format {points.point_format.id} "
                          f"(0-{limit}): write point format 6 or more (--point-format 6, LAS 1.4)")
    points[name] = values


def _finite_bounds(cloud):
    """(lo, hi) of xyz, column by column, raising DataError on NaN/inf.

    min/max propagate NaN and keep inf, so finite bounds prove every coordinate finite:
    cheaper than np.isfinite over all N x 3 values on a 10 M-point write. Column by column
    because numpy's axis-0 reduction of an (n, 3) array is 16x slower (26 against 1.7 ms on
    1 M points), with the same values.
    """
    if len(cloud) == 0:
        return np.zeros(3), np.zeros(3)
    xyz = cloud.xyz
    lo = np.array([xyz[:, a].min() for a in range(3)])
    hi = np.array([xyz[:, a].max() for a in range(3)])
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        cloud.check_finite(cloud.meta.get("source", "cloud"))
    return lo, hi


def _check_fits(cloud, points, bounds=None) -> None:
    if len(cloud) == 0:
        return
    lo, hi = _finite_bounds(cloud) if bounds is None else bounds
    header_scales = np.asarray(points.scales)
    header_offsets = np.asarray(points.offsets)
    ints_lo = (lo - header_offsets) / header_scales
    ints_hi = (hi - header_offsets) / header_scales
    if (np.minimum(ints_lo, ints_hi) < -(2**31)).any() or (np.maximum(ints_lo, ints_hi) > 2**31 - 1).any():
        raise FormatError(
            "coordinates do not fit the LAS scale/offset (int32 overflow); "
            f"bounds {lo.round(3).tolist()} .. {hi.round(3).tolist()} with scales {header_scales.tolist()} "
            f"and offsets {header_offsets.tolist()}: pass larger scales or other offsets"
        )


class _Packer:
    """Clouds -> packed LAS records of one header, as ``las.fill_record`` fills them, without laspy's
    per-field views: those check, mask and round each field on the strided record array (a fifth of
    the writer's time); here bit fields are composed in contiguous arrays and each record field is
    written once. Anything unusual (non-finite or overflowing coordinates, columns laspy would
    refuse or rename) goes through ``fill_record`` itself, so errors and results stay its own.
    """

    def __init__(self, header):
        from laspy.point.dims import get_sub_fields_dict

        self.header = header
        self.dtype = header.point_format.dtype()
        self.names = set(self.dtype.names)
        self.scales = np.asarray(header.scales, np.float64)
        self.offsets = np.asarray(header.offsets, np.float64)
        self.sub_fields = {}  # bit field name -> (parent field, mask, lowest bit)
        for name, (parent, sub) in get_sub_fields_dict(header.point_format.id).items():
            self.sub_fields[name] = (parent, sub.mask, (sub.mask & -sub.mask).bit_length() - 1)

    def pack(self, cloud) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(records, lo, hi): the cloud's packed records and their real coordinates' bounds (3,)."""
        array = np.zeros(len(cloud), self.dtype)
        if not len(cloud):
            return array, np.full(3, np.inf), np.full(3, -np.inf)
        lo_int, hi_int, ok = _kernels()["quantise"](cloud.xyz, self.scales, self.offsets, array["X"], array["Y"], array["Z"])
        if not (ok and self._fill_columns(array, cloud)):
            array = self._laspy_pack(cloud)
            lo_int = np.array([array[a].min() for a in "XYZ"], np.float64)
            hi_int = np.array([array[a].max() for a in "XYZ"], np.float64)
        # the bounds as laspy computes stored coordinates (integer * scale + offset)
        ends = np.stack([lo_int * self.scales + self.offsets, hi_int * self.scales + self.offsets])
        return array, ends.min(axis=0), ends.max(axis=0)

    def _fill_columns(self, array: np.ndarray, cloud) -> bool:
        """Fill every non-coordinate field; False where only laspy knows what to do."""
        composed: dict[str, np.ndarray] = {}
        moves: list[tuple[str, np.ndarray]] = []  # (field, values), in the order fill_record assigns them
        for name, values in cloud.columns.items():
            values = np.asarray(values)
            if name == "rgb":
                if "red" not in self.names:
                    return False  # a format without colour: fill_record's business (it refuses)
                moves.extend((colour, values[:, k]) for k, colour in enumerate(("red", "green", "blue")))
            elif name in self.sub_fields:
                parent, mask, lsb = self.sub_fields[name]
                if values.dtype.kind not in "ub" or int(values.max()) > mask >> lsb:
                    return False  # laspy raises its OverflowError on these (negative values too)
                part = values.astype(np.uint8) << np.uint8(lsb)
                composed[parent] = part if parent not in composed else composed[parent] | part
            elif name == "scan_angle_rank" and "scan_angle" in self.names:
                moves.append(("scan_angle", np.round(values.astype(np.float64) / 0.006).astype(np.int16)))
            elif values.ndim == 2:
                if any(f"{name}_{k}" not in self.names for k in range(values.shape[1])):
                    return False
                for k in range(values.shape[1]):
                    check_field_range(f"{name}_{k}", values[:, k], self.dtype.fields[f"{name}_{k}"][0])
                moves.extend((f"{name}_{k}", values[:, k]) for k in range(values.shape[1]))
            elif name in self.names:
                check_field_range(name, values, self.dtype.fields[name][0])
                moves.append((name, values))
            elif name in ("scan_angle", "return_number", "number_of_returns"):
                return False  # a legacy layout: not a COPC one
        moves.extend(composed.items())
        _assign_blocked(array, moves)
        return True

    def _laspy_pack(self, cloud) -> np.ndarray:
        import laspy

        record = laspy.ScaleAwarePointRecord.zeros(len(cloud), header=self.header)
        fill_record(record, cloud)
        return record.array


_BLOCK_RECORDS = 8192  # records filled field by field while they sit in the cache (about 400 KiB)


def _assign_blocked(array: np.ndarray, moves: list) -> None:
    """``array[field] = values`` for each (field, values) of ``moves``, in that order, a block of
    records at a time: a whole-array pass per field streamed every record through memory once per
    field (one pass cost 2.5 ns a point, memory-bound); by blocks each record is fetched once."""
    views = [(array[field], values) for field, values in moves]
    n = len(array)
    if n <= _BLOCK_RECORDS:
        for dst, src in views:
            dst[...] = src
        return
    for a in range(0, n, _BLOCK_RECORDS):
        b = a + _BLOCK_RECORDS
        for dst, src in views:
            dst[a:b] = src[a:b]


def _quantise_kernel(xyz, scales, offsets, x_out, y_out, z_out):
    """Stored integer coordinates as laspy computes them (``round((v - offset) / scale)``, half to even)
    and their per-axis min and max; ``ok`` False on a non-finite or int32-overflowing coordinate.
    The three axes are written in one step per point, without a branch on the axis (it was one of
    the writer's costlier loops)."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    sx, sy, sz = scales[0], scales[1], scales[2]
    ox, oy, oz = offsets[0], offsets[1], offsets[2]
    for i in range(xyz.shape[0]):
        vx = np.rint((xyz[i, 0] - ox) / sx)
        vy = np.rint((xyz[i, 1] - oy) / sy)
        vz = np.rint((xyz[i, 2] - oz) / sz)
        # NaN fails every comparison
        if not (vx >= -2147483648.0 and vx <= 2147483647.0 and vy >= -2147483648.0 and vy <= 2147483647.0
                and vz >= -2147483648.0 and vz <= 2147483647.0):
            return lo, hi, False
        lo[0] = min(lo[0], vx)
        hi[0] = max(hi[0], vx)
        lo[1] = min(lo[1], vy)
        hi[1] = max(hi[1], vy)
        lo[2] = min(lo[2], vz)
        hi[2] = max(hi[2], vz)
        x_out[i] = np.int32(vx)
        y_out[i] = np.int32(vy)
        z_out[i] = np.int32(vz)
    return lo, hi, True


_KERNELS: dict = {}


def _kernels() -> dict:
    """This module's numba kernels, compiled at first use (``cache=True``): importing io.las (every
    command's ``--help``) does not import numba."""
    if not _KERNELS:
        from numba import njit

        _KERNELS["quantise"] = njit(cache=True, nogil=True)(_quantise_kernel)
    return _KERNELS
