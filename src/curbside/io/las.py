"""LAS/LAZ 1.2-1.4 through laspy + lazrs.

Every standard dimension and every extra-bytes dimension becomes a Cloud column; scale,
offset, point format and version ride along in ``cloud.meta`` so a round trip keeps them.
Writing keeps the input's LAS version and point format where the data fit (a LAS 1.2 format 1
file comes back 1.2 format 1, new columns as extra bytes); classes over 31 (curbside's own codes)
need format 6+, so such a cloud is written LAS 1.4 format 6/7/8 with an info log saying why.
``--las-version`` / ``--point-format`` (:func:`add_las_options`, :func:`las_output`) choose.
A cloud from no LAS file is written LAS 1.4 format 6+. Every file gets the classification lookup
naming curbside's codes where curbside assigned them, curbside's provenance VLR
(:mod:`curbside.provenance`) and "curbside X.Y.Z" as generating software.
"""
from __future__ import annotations

import contextlib
import logging
import os
import struct
from pathlib import Path

import numpy as np

from ..cloud import Cloud
from ..errors import FormatError, InputFileError, ParameterError
from ._packer import _Packer, _finite_bounds, fill_record
from .registry import Format

log = logging.getLogger(__name__)

# laspy dimension -> Cloud column, where the names differ or the column is shared (rgb).
_RENAME = {"X": None, "Y": None, "Z": None, "red": None, "green": None, "blue": None}
# Columns that always exist in laspy records but hold nothing unless set; dropped when all zero
# so a KITTI -> LAS -> KITTI trip does not sprout empty columns.
_OPTIONAL_STANDARD = {
    "scan_angle_rank", "scan_angle", "user_data", "point_source_id", "scan_direction_flag",
    "edge_of_flight_line", "synthetic", "key_point", "withheld", "overlap", "scanner_channel",
    "gps_time", "intensity", "return_number", "number_of_returns", "classification", "nir",
}


def _wrap(path, exc) -> InputFileError:
    return FormatError(f"{path}: not a readable LAS/LAZ file ({type(exc).__name__}: {exc}); the file may be truncated or corrupt")


def _crs_of(header):
    try:
        return header.parse_crs()
    except Exception:  # a broken CRS record must not hide the points
        return None


def _header_meta(header, path) -> dict:
    extra = {}
    if header.creation_date is not None:
        extra["acquisition_date"] = header.creation_date.isoformat()
    if int(header.global_encoding.gps_time_type) == 1:
        extra["gps_time_type"] = "standard"  # adjusted standard GPS time (GPS seconds - 1e9)
    return {
        **extra,
        "source": str(path),
        "las_version": str(header.version),
        "las_point_format": int(header.point_format.id),
        "las_scales": np.asarray(header.scales, dtype=np.float64).tolist(),
        "las_offsets": np.asarray(header.offsets, dtype=np.float64).tolist(),
        "las_extra_dims": list(header.point_format.extra_dimension_names),
        "las_extra_descriptions": {d.name: d.description for d in header.point_format.extra_dimensions
                                   if getattr(d, "description", "")},
        "las_point_count": int(header.point_count),
        # The producer's own names of its classes (None: it named none); see _classification_lookup_for.
        "las_class_lookup": _source_class_lookup(header),
        # the record curbside wrote (None: another producer's file); says who assigned the classes
        "curbside_provenance": _provenance_of(header),
        # the source's CRS records (GeoTIFF keys, and WKT where it had both, as autzen), rewritten as they
        # were while the CRS stays (point formats 0-5: pyproj cannot make GeoTIFF keys for a CRS
        # without an EPSG code, and laspy reads such a CRS only from the WKT beside them)
        "las_geotiff_keys": _geotiff_keys(header),
    }


_GEOTIFF_IDS = (34735, 34736, 34737)
_WKT_ID = 2112


def _geotiff_keys(header) -> dict | None:
    if not any(v.user_id == "LASF_Projection" and v.record_id in _GEOTIFF_IDS for v in header.vlrs):
        return None
    vlrs = [v for v in header.vlrs if v.user_id == "LASF_Projection" and v.record_id in (*_GEOTIFF_IDS, _WKT_ID)]
    crs = _crs_of(header)
    if crs is None:
        return None
    return {"wkt": crs.to_wkt(), "vlrs": [[v.record_id, v.description, v.record_data_bytes().hex()] for v in vlrs]}


def _provenance_of(header) -> dict | None:
    from ..provenance import from_las_header

    return from_las_header(header)


def _source_class_lookup(header) -> dict[int, str] | None:
    from laspy.vlrs.known import ClassificationLookupVlr

    for vlr in list(header.vlrs) + list(getattr(header, "evlrs", None) or []):
        if isinstance(vlr, ClassificationLookupVlr):
            return {int(k): str(v) for k, v in vlr.lookups.items()}
    return None


_XYZ_KERNEL_MIN = 100_000  # records from which the numba kernel pays for loading numba


def scaled_xyz(points) -> np.ndarray:
    """(N, 3) float64 coordinates of laspy records: ``integer * scale + offset``, as laspy's ``points.x``.

    Big record arrays go through a numba kernel (one pass over the records instead of six strided
    numpy passes); it does the same two roundings (no fused multiply-add), so the values are the same.

    Parameters
    ----------
    points : laspy.ScaleAwarePointRecord
        The records (their raw X, Y, Z with the header's scales and offsets).

    Returns
    -------
    numpy.ndarray
        (N, 3) float64 coordinates.
    """
    n = len(points)
    xyz = np.empty((n, 3), dtype=np.float64)
    scales, offsets = np.asarray(points.scales, np.float64), np.asarray(points.offsets, np.float64)
    raws = [np.asarray(points[raw]) for raw in ("X", "Y", "Z")]
    if n >= _XYZ_KERNEL_MIN and all(r.dtype == np.int32 for r in raws):
        _kernels()["xyz"](*raws, scales, offsets, xyz)
        return xyz
    for k, raw in enumerate(raws):
        np.multiply(raw, scales[k], out=xyz[:, k])
        xyz[:, k] += offsets[k]
    return xyz


def _scale_kernel(x, y, z, scales, offsets, out):  # pragma: no cover - compiled by numba
    for i in range(x.shape[0]):
        out[i, 0] = x[i] * scales[0] + offsets[0]
        out[i, 1] = y[i] * scales[1] + offsets[1]
        out[i, 2] = z[i] * scales[2] + offsets[2]


_KERNELS: dict = {}


def _kernels() -> dict:
    """This module's numba kernels, compiled at first use (``cache=True``), so that importing
    curbside (every command's ``--help``) does not import numba."""
    if not _KERNELS:
        from numba import njit

        _KERNELS["xyz"] = njit(cache=True, nogil=True)(_scale_kernel)
    return _KERNELS


class _BitFields:
    """laspy's bit-field dimensions (``return_number`` ...) of a big record array, as laspy computes them
    (``(parent & mask) >> lsb``, the parent's dtype) but from one contiguous copy of each parent field:
    laspy masks the strided parent once per sub-field, each time streaming every record through memory."""

    def __init__(self, points):
        self.array = getattr(points, "array", None)
        self.sub_fields = getattr(points, "sub_fields_dict", None) or {}
        self.parents: dict[str, np.ndarray] = {}

    def get(self, name: str):
        """The sub-field ``name``'s values, or None where it is not one."""
        from laspy.point.packing import least_significant_bit_set

        if self.array is None or name not in self.sub_fields:
            return None
        parent_name, sub = self.sub_fields[name]
        parent = self.parents.get(parent_name)
        if parent is None:
            parent = self.parents[parent_name] = np.ascontiguousarray(self.array[parent_name])
        return (parent & parent.dtype.type(sub.mask)) >> least_significant_bit_set(sub.mask)


def record_to_cloud(points, header, path, keep_empty: bool = False, xyz=None) -> Cloud:
    """Turn a laspy ScaleAwarePointRecord (or LasData) into a Cloud.

    Scaled coordinates are written straight into one (N, 3) array and plain dimensions are kept
    as views of the record (as laspy itself hands them out): one copy fewer per dimension, which
    is what keeps curbside.read near laspy's own speed (benchmarks/io_bench.py).  ``xyz``: the
    points' coordinates when the caller already has them (the tile engine scales each source
    file's part of a tile with that file's own offsets), used as they are.

    Parameters
    ----------
    points : laspy.ScaleAwarePointRecord or laspy.LasData
        The records.
    header : laspy.LasHeader
        Their header (CRS and metadata).
    path : path-like
        The source file, kept in the metadata.
    keep_empty : bool
        Keep optional standard dimensions that are all zero (chunked reads keep every chunk's columns alike).
    xyz : (N, 3) array, optional
        As above.

    Returns
    -------
    Cloud
    """
    n = len(points)
    if xyz is None:
        xyz = scaled_xyz(points)
    elif xyz.shape != (n, 3):
        raise ValueError(f"record_to_cloud: xyz has shape {xyz.shape} for {n} points")
    cols: dict[str, np.ndarray] = {}
    names = list(points.point_format.dimension_names)
    bits = _BitFields(points) if n >= _XYZ_KERNEL_MIN else None
    for name in names:
        if name in _RENAME:
            continue
        values = bits.get(name) if bits is not None else None
        if values is None:
            values = np.asarray(points[name])
        if name in _OPTIONAL_STANDARD and not keep_empty and name != "classification" and not values.any():
            continue
        if name in ("return_number", "number_of_returns", "classification"):
            values = values.astype(np.uint8, copy=False)
        cols[name] = values
    if "red" in names:
        rgb = np.empty((n, 3), dtype=np.uint16)
        rgb[:, 0], rgb[:, 1], rgb[:, 2] = points["red"], points["green"], points["blue"]
        cols["rgb"] = rgb
    for name in points.point_format.extra_dimension_names:
        cols[name] = np.asarray(points[name])
    return Cloud(xyz, cols, crs=_crs_of(header), meta=_header_meta(header, path))


def check_header(path: Path, whole: bool = True) -> None:
    """Check the public header block against the file before laspy trusts it: a VLR count no file
    could hold made laspy loop for ever, and a huge point count made it ask for terabytes.
    ``whole``: the points will be read at once, so their memory is checked against the limit."""
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        head = fh.read(375)
    if len(head) < 227 or head[:4] != b"LASF":
        return  # not LAS at all: laspy's own error says so
    minor = head[25]
    header_size, offset, n_vlrs = struct.unpack_from("<HII", head, 94)
    point_format, record_length, legacy_count = head[104], *struct.unpack_from("<HI", head, 105)
    count = struct.unpack_from("<Q", head, 247)[0] if minor >= 4 and len(head) >= 255 else 0
    count = count or legacy_count
    if not 227 <= header_size <= offset <= size:
        raise FormatError(f"{path}: header size {header_size} and point offset {offset} do not fit a file of {size} "
                          "bytes; the file is truncated or corrupt")
    if n_vlrs * 54 > offset - header_size:  # a VLR header alone is 54 bytes
        raise FormatError(f"{path}: header says {n_vlrs} VLRs but only {offset - header_size} bytes lie before the "
                          "points; the file is corrupt")
    if minor >= 4 and len(head) >= 247:
        first_evlr, n_evlrs = struct.unpack_from("<QI", head, 235)
        if n_evlrs and (first_evlr > size or n_evlrs * 60 > size - first_evlr):  # an EVLR header is 60 bytes
            raise FormatError(f"{path}: header says {n_evlrs} extended VLRs from byte {first_evlr}, more than a file "
                              f"of {size} bytes holds; the file is truncated or corrupt")
    compressed = bool(point_format & 0xC0)
    if compressed:
        _check_chunk_table(path, offset, size, count)
    if not compressed and count * record_length > size - offset:
        raise FormatError(f"{path}: header says {count} points but the file holds room for "
                          f"{(size - offset) // max(record_length, 1)}; the file is truncated")
    if whole:
        from ..params import check_memory

        # the records and the Cloud's columns made from them (coordinates as float64 and the rest)
        check_memory(count * (record_length + 64.0), f"reading {path.name}: {count} points",
                     "stream it instead (curbside convert streams LAS/LAZ/COPC), or the header's point count is corrupt")


def _check_chunk_table(path: Path, offset: int, size: int, count: int) -> None:
    """A LAZ file's chunk table (where the point data begin) must lie inside the file and count no
    more chunks than points: lazrs allocates what it says, and a failed allocation in its Rust
    code aborts the whole process instead of raising."""
    with open(path, "rb") as fh:
        fh.seek(offset)
        raw = fh.read(8)
        if len(raw) < 8:
            raise FormatError(f"{path}: the compressed points end before their chunk table offset; the file is truncated")
        (table,) = struct.unpack("<q", raw)
        if table == -1:
            return  # written by a streaming writer that did not go back: lazrs scans the chunks itself
        if not offset + 8 <= table <= size - 8:
            raise FormatError(f"{path}: LAZ chunk table offset {table} lies outside the file ({size} bytes); "
                              "the file is truncated or corrupt")
        fh.seek(table)
        version, chunks = struct.unpack("<II", fh.read(8))
    if version != 0 or chunks > max(count, 1) or chunks > size:
        raise FormatError(f"{path}: LAZ chunk table says {chunks} chunks for {count} points; the file is corrupt")


def read_las(path: Path, bounds=None) -> Cloud:
    """Read a whole LAS/LAZ file as a Cloud; FormatError when it is corrupt or truncated."""
    import laspy

    check_header(path)
    try:
        with laspy.open(path) as reader:
            las = reader.read()
            header = reader.header
    except (laspy.errors.LaspyException, ValueError, OSError, RuntimeError, struct.error, EOFError, OverflowError) as exc:
        raise _wrap(path, exc) from None
    except MemoryError:
        raise FormatError(f"{path}: its header asks for more memory than there is; the file is corrupt") from None
    if len(las.points) != header.point_count:
        raise FormatError(f"{path}: header says {header.point_count} points but only {len(las.points)} could be read; the file is truncated")
    return record_to_cloud(las.points, header, path)


def iter_las_chunks(path: Path, n_points: int, prefetch: bool = False):
    """Yield a LAS/LAZ file as Clouds of ``n_points`` points; FormatError when it is corrupt or truncated.

    ``prefetch``: decompress in a forked child process, one chunk ahead of the caller (see
    :func:`_prefetched_records`), so the caller's work on a chunk overlaps the decoding of the next
    on a second core. lazrs holds the GIL while it decompresses a chunk, so a thread cannot do this.
    Where forking is unsafe or impossible (:func:`_fork_unsafe`: not Linux, no "fork" start method,
    or other Python threads running when the first chunk is asked for) it decodes in process. The
    Clouds are the same either way.

    Parameters
    ----------
    path : pathlib.Path
        The LAS/LAZ file.
    n_points : int
        Points per chunk (the last may hold fewer).
    prefetch : bool
        Decode one chunk ahead in a forked child where that is safe.

    Returns
    -------
    iterator of Cloud
        The file's points in file order, chunk by chunk.
    """
    import laspy

    check_header(path, whole=False)
    try:
        reader = laspy.open(path)
    except (laspy.errors.LaspyException, ValueError, OSError, struct.error, OverflowError) as exc:
        raise _wrap(path, exc) from None
    except MemoryError:
        raise FormatError(f"{path}: its header asks for more memory than there is; the file is corrupt") from None
    with reader:
        header = reader.header
        seen = 0
        # a daemonic process (a worker pool's) may not start children: it decodes in process
        prefetch = prefetch and not _in_daemon() and header.point_count > n_points
        why = _fork_unsafe() if prefetch else None
        if why:
            log.debug("%s: decoding in process, not in a forked child: %s", path, why)
            prefetch = False
        records = _prefetched_records(path, n_points, header) if prefetch else reader.chunk_iterator(n_points)
        try:
            for chunk in records:
                seen += len(chunk)
                yield record_to_cloud(chunk, header, path, keep_empty=True)
        except (laspy.errors.LaspyException, ValueError, OSError, RuntimeError, struct.error, OverflowError) as exc:
            raise _wrap(path, exc) from None
        finally:
            if prefetch:
                records.close()
        if seen != header.point_count:
            raise FormatError(f"{path}: header says {header.point_count} points but only {seen} could be read; the file is truncated")


def _prefetched_records(path: Path, n_points: int, header):
    """laspy records of ``path``, ``n_points`` at a time, decompressed by a forked child process.

    The child decodes chunk k + 1 while the caller works on chunk k. It hands each chunk's raw
    records over through a shared anonymous mapping made before the fork (one slot of
    ``n_points`` records): it writes the slot, says so on a pipe, and waits until this side has
    copied the records out (one memcpy, about 10 ms per 2 M points; sending them through the pipe
    itself cost 0.2 CPU-s per 2 M points here). The child decodes with lazrs's single-threaded
    decoder: one core decodes, the other runs the caller. Fork, not spawn: spawn re-imports the
    caller's ``__main__``; the child touches only laspy, the slot and the pipe. An error in the
    child is raised here as the same exception type with its message (the caller wraps it).
    """
    import mmap
    import multiprocessing as mp

    import laspy

    dtype = header.point_format.dtype()
    slot = mmap.mmap(-1, max(1, int(n_points) * dtype.itemsize))  # MAP_SHARED | MAP_ANONYMOUS: the child sees it
    ctx = mp.get_context("fork")
    ours, theirs = ctx.Pipe(duplex=True)
    child = ctx.Process(target=_decode_worker, args=(theirs, slot, str(path), int(n_points)), daemon=True,
                        name="curbside-laz-decode")
    child.start()
    theirs.close()
    try:
        while True:
            kind, value = ours.recv()
            if kind == "done":
                return
            if kind == "error":
                raise _rebuilt(*value)
            array = np.frombuffer(slot, dtype=dtype, count=value).copy()
            try:
                ours.send(("free", None))  # the child may fill the slot again
            except OSError:  # it has sent its last chunk and gone: "done" (or EOF) is waiting
                pass
            yield laspy.ScaleAwarePointRecord(array, header.point_format, header.scales, header.offsets)
    except EOFError:
        raise OSError(f"the process decoding {path} ended without a word (exit code {child.exitcode})") from None
    finally:
        ours.close()
        if child.is_alive():
            child.terminate()
        child.join()
        slot.close()


def _decode_worker(conn, slot, path: str, n_points: int) -> None:
    """The child of :func:`_prefetched_records`: per chunk, wait until ``slot`` is free, write the
    chunk's records there and send ("chunk", n); then ("done", None); on an error ("error", (type, message))."""
    import laspy

    try:
        with laspy.open(path, laz_backend=laspy.LazBackend.Lazrs) as reader:
            first = True
            for chunk in reader.chunk_iterator(n_points):
                raw = np.ascontiguousarray(chunk.array).view(np.uint8)
                if not first and conn.recv()[0] != "free":
                    return
                first = False
                np.frombuffer(slot, dtype=np.uint8, count=raw.size)[:] = raw
                conn.send(("chunk", len(chunk)))
        conn.send(("done", None))
    except (BrokenPipeError, EOFError, KeyboardInterrupt):
        pass  # the reader stopped early: nothing to tell
    except BaseException as exc:  # noqa: BLE001 - every error goes to the reader, which raises it
        kind = exc.__class__ if isinstance(exc, Exception) and _picklable(exc.__class__) else RuntimeError
        try:
            conn.send(("error", (kind, str(exc))))
        except OSError:
            pass
    finally:
        conn.close()


def _rebuilt(exc_type, message: str) -> BaseException:
    """The child's exception, rebuilt from its type and message (RuntimeError naming the type where
    the type takes other arguments)."""
    try:
        return exc_type(message)
    except Exception:
        return RuntimeError(f"{exc_type.__name__}: {message}")


def _fork_unsafe() -> str | None:
    """Why this process should not fork a decoder now, or None where it may.

    A forked child holds only the forking thread: a lock another thread held at the fork (the
    logging lock, a queue's) stays locked in the child for ever, so forking with other threads
    running can deadlock. There is no fork on Windows, and macOS's system libraries are not safe
    across a fork without an exec.
    """
    import multiprocessing as mp
    import sys
    import threading

    if not sys.platform.startswith("linux"):
        return f"the platform is {sys.platform}, and the decoder forks on Linux only"
    if "fork" not in mp.get_all_start_methods():
        return "this Python has no 'fork' start method"
    if threading.active_count() > 1:
        return f"{threading.active_count()} threads are running, and forking with threads can deadlock the child"
    return None


def _in_daemon() -> bool:
    import multiprocessing as mp

    return bool(mp.current_process().daemon)


def _picklable(kind) -> bool:
    import pickle

    try:
        pickle.dumps(kind)
        return True
    except Exception:
        return False


# -- writing: version and point format ------------------------------------------------------
# Point formats laspy writes per LAS version (1.0 files are written as 1.1, the oldest laspy writes).
_FORMATS_OF_VERSION = {"1.1": (0, 1), "1.2": (0, 1, 2, 3), "1.3": tuple(range(6)), "1.4": tuple(range(11))}
_HAS_RGB = {2, 3, 5, 7, 8, 10}
_HAS_GPS = {1, 3, 4, 5, 6, 7, 8, 9, 10}
_HAS_NIR = {8, 10}
# a legacy format's 1.4 counterpart (same fields, wider classes and returns); COPC takes 6/7/8 only
_MODERN_OF = {0: 6, 1: 6, 2: 7, 3: 7, 4: 9, 5: 10}
_COPC_OF = {0: 6, 1: 6, 2: 7, 3: 7, 4: 6, 5: 7, 6: 6, 7: 7, 8: 8, 9: 6, 10: 8}

_OUTPUT: list[dict] = []  # the CLI's --las-version / --point-format for this run (las_output)


def add_las_options(parser) -> None:
    """Add ``--las-version`` and ``--point-format`` to a command's parser; pass the parsed values to
    :func:`las_output` around the command's writes (``with las_output(args.las_version, args.point_format):``)."""
    group = parser.add_argument_group("LAS output (default: the input's version and point format where the data fit)")
    group.add_argument("--las-version", choices=sorted(_FORMATS_OF_VERSION), default=None,
                       help="LAS version of LAS/LAZ outputs (COPC is always 1.4)")
    group.add_argument("--point-format", type=int, choices=range(11), default=None, metavar="0-10",
                       help="LAS point data record format of LAS/LAZ outputs (COPC: 6, 7 or 8)")


@contextlib.contextmanager
def las_output(version: str | None = None, point_format: int | None = None):
    """Within the block, LAS/LAZ writers use this version / point format unless a call names its own."""
    if version is not None and str(version) not in _FORMATS_OF_VERSION:
        raise ParameterError(f"--las-version {version}: laspy writes LAS {', '.join(_FORMATS_OF_VERSION)}")
    if version is not None and point_format is not None and int(point_format) not in _FORMATS_OF_VERSION[str(version)]:
        raise ParameterError(f"--point-format {point_format} does not exist in LAS {version} (it has "
                             f"{', '.join(map(str, _FORMATS_OF_VERSION[str(version)]))})")
    _OUTPUT.append({"version": version, "point_format": point_format})
    try:
        yield
    finally:
        _OUTPUT.pop()


def _needs_modern(cloud: Cloud) -> str | None:
    """Why the cloud needs point format 6+ (classes over 31, more than 7 returns), or None."""
    for name, limit, what in (("classification", 31, "classes"), ("return_number", 7, "return numbers"),
                              ("number_of_returns", 7, "return counts")):
        if name in cloud and len(cloud):
            top = int(np.max(cloud[name]))
            if top > limit:
                return f"{what} up to {top} (point formats 0-5 hold {limit} at most)"
    return None


def _fitted(pf: int, cloud: Cloud) -> int:
    """``pf`` widened to carry the cloud's colour, GPS time and NIR (a format with those fields)."""
    has_rgb, has_gps, has_nir = "rgb" in cloud, "gps_time" in cloud, "nir" in cloud
    if pf >= 6:
        if has_nir and pf not in _HAS_NIR:
            return 8 if pf in (6, 7) else 10
        if has_rgb and pf not in _HAS_RGB:
            return 7 if pf == 6 else 8 if pf == 9 else pf
        return pf
    if has_nir:
        return 10 if pf in (4, 5) else 8
    if has_rgb and pf not in _HAS_RGB:
        pf = {0: 2, 1: 3, 4: 5}[pf]
    if has_gps and pf not in _HAS_GPS:
        pf = {0: 1, 2: 3}[pf]
    return pf


def choose_format(cloud: Cloud, point_format: int | None = None, version: str | None = None,
                  copc: bool = False) -> tuple[int, str]:
    """The (point format, LAS version) a write of ``cloud`` gets.

    Requested values (arguments, else :func:`las_output`) win and are checked against the data; otherwise
    the input's own version and format (``meta["las_version"]``, ``["las_point_format"]``) are kept, widened
    where the cloud gained colour, GPS time or NIR, and moved to LAS 1.4 format 6+ (with an info log saying
    why) where its classes or returns no longer fit formats 0-5. A cloud from no LAS file gets 1.4 / 6+.
    COPC is always LAS 1.4 format 6, 7 or 8.

    Parameters
    ----------
    cloud : Cloud
        The cloud to write.
    point_format : int, optional
        Requested point format.
    version : str, optional
        Requested LAS version (e.g. ``"1.2"``).
    copc : bool
        Choose for a COPC file.

    Returns
    -------
    (int, str)
        Point format and LAS version.

    Raises
    ------
    ParameterError
        When the requested format or version cannot hold the cloud's classes, returns or fields.
    """
    asked = _OUTPUT[-1] if _OUTPUT else {}
    requested_pf = point_format if point_format is not None else asked.get("point_format")
    requested_v = version if version is not None else asked.get("version")
    if copc:
        _check_copc_request(requested_v, requested_pf)
    why_modern = _needs_modern(cloud)
    if requested_pf is not None:
        pf = int(requested_pf)
        if pf < 6 and why_modern:
            raise ParameterError(f"--point-format {pf} cannot hold this cloud's {why_modern}: use --point-format 6 or more")
    else:
        source = cloud.meta.get("las_point_format")
        pf = _fitted(int(source) if source is not None else 6, cloud)
        if requested_v is not None and str(requested_v) != "1.4" and pf >= 6:
            pf = _fitted(1 if "gps_time" in cloud else 0, cloud)  # the legacy format with the same fields
            if why_modern:
                raise ParameterError(f"--las-version {requested_v} cannot hold this cloud's {why_modern}: use --las-version 1.4")
        elif pf < 6 and why_modern:
            log.info("writing LAS 1.4 point format %d instead of the input's format %d: the cloud has %s",
                     _MODERN_OF[pf], pf, why_modern)
            pf = _MODERN_OF[pf]
    if copc:
        return _COPC_OF[pf], "1.4"
    return pf, _version_for(pf, requested_v, cloud.meta.get("las_version"))


def _check_copc_request(version, point_format) -> None:
    wrong = ([f"--las-version {version}"] if version not in (None, "1.4") else []) + \
            ([f"--point-format {point_format}"] if point_format not in (None, 6, 7, 8) else [])
    if wrong:
        raise ParameterError(f"COPC is LAS 1.4 with point format 6, 7 or 8 (the COPC 1.0 spec), not {' '.join(wrong)}")


def _version_for(pf: int, requested: str | None, source: str | None) -> str:
    if requested is not None:
        if pf not in _FORMATS_OF_VERSION[str(requested)]:
            raise ParameterError(f"point format {pf} does not exist in LAS {requested} (it has "
                                 f"{', '.join(map(str, _FORMATS_OF_VERSION[str(requested)]))}): choose --point-format too")
        return str(requested)
    source = "1.1" if source == "1.0" else source  # laspy writes 1.1 and later
    if source in _FORMATS_OF_VERSION and pf in _FORMATS_OF_VERSION[source]:
        return source
    return next(v for v in ("1.2", "1.3", "1.4") if pf in _FORMATS_OF_VERSION[v])


def _classification_lookup_for(cloud: Cloud):
    """The LAS 1.4 Classification Lookup VLR a written file gets (15 ASCII chars a name), or None.

    Classes curbside assigned (``meta["classes_by"] == "curbside"``, set by the ground, road and
    object stages), or a cloud from no LAS file (a simulation, a KITTI scan), get curbside's names.
    A LAS file's classes passed through unchanged (a conversion) keep their producer's names, or no
    lookup where the producer wrote none: curbside's names on another producer's codes would
    mislabel them (65 is curbside's curb, and anyone's user-defined class). Names use spaces, not
    underscores: readers (laspy included) keep only letters, digits, spaces.
    """
    from laspy.vlrs.known import ClassificationLookupVlr

    from ..classes import BY_CODE, CURBSIDE_CODES

    lookup = ClassificationLookupVlr()
    if cloud.meta.get("classes_by") != "curbside" and "las_class_lookup" in cloud.meta:
        source = cloud.meta["las_class_lookup"]
        if not source:
            return None
        for code, name in sorted(source.items()):
            lookup[int(code)] = str(name)[:15]
        return lookup
    # Only the user-definable codes (64+): 0-63 are ASPRS's and named by the spec, and curbside's
    # short names there ("bush" for medium vegetation) would contradict it.
    for code in CURBSIDE_CODES:
        lookup[code] = BY_CODE[code].name.replace("_", " ")[:15]
    return lookup


def make_header(cloud: Cloud, point_format: int | None = None, scales=None, offsets=None, crs=None, bounds=None,
                version: str | None = None, copc: bool = False):
    """A LAS header for ``cloud``: version and point format from :func:`choose_format`, scale/offset kept
    from the source, the CRS (WKT for formats 6+, GeoTIFF keys for 0-5), the classification lookup and
    curbside's provenance VLR; the generating software says "curbside X.Y.Z".

    Parameters
    ----------
    cloud : Cloud
        The points to write (or the first chunk of a stream).
    point_format, version : optional
        Requested point format / LAS version (else :func:`las_output`'s, else the input's).
    scales, offsets : array-like, optional
        Default: the source's, else 1 mm and the floored minimum.
    crs : pyproj.CRS, optional
        Default: ``cloud.crs``.
    bounds : (mins, maxs), optional
        The data's bounds, when known (saves a pass).
    copc : bool
        A COPC header: LAS 1.4, point format 6, 7 or 8.

    Returns
    -------
    laspy.LasHeader
    """
    import laspy

    from ..provenance import for_output, las_vlr, software

    asked_version = version
    pf, version = choose_format(cloud, point_format, version, copc=copc)
    header = laspy.LasHeader(point_format=pf, version=version)
    header.generating_software = software()
    _add_extra_dims(header, cloud)
    if scales is None:
        scales = cloud.meta.get("las_scales") or [0.001, 0.001, 0.001]
    if offsets is None:
        offsets = cloud.meta.get("las_offsets")
        if offsets is None:
            offsets = np.floor((bounds or _finite_bounds(cloud))[0])
    header.scales = np.asarray(scales, dtype=np.float64)
    header.offsets = np.asarray(offsets, dtype=np.float64)
    crs = cloud.crs if crs is None else crs
    if crs is not None and not _add_crs(header, crs, cloud.meta.get("las_geotiff_keys")):
        if version_asked(asked_version):
            raise FormatError(f"the CRS {crs.name} has no GeoTIFF-key form (no EPSG code), which LAS {version} needs; "
                              "write LAS 1.4 (--las-version 1.4), where it is stored as WKT")
        log.info("writing LAS 1.4 point format %d instead of LAS %s: the CRS %s has no GeoTIFF-key form (no EPSG code), "
                 "LAS 1.4 stores it as WKT", pf, version, crs.name)
        return make_header(cloud, pf, scales, offsets, crs, bounds, version="1.4", copc=copc)
    if pf >= 6:
        # LAS 1.4: formats 6-10 must use WKT, so the bit is set even when the CRS is unknown (no WKT
        # VLR then: there is no CRS to write); copclib refuses a COPC file without it
        header.global_encoding.wkt = True
    _stamp_acquisition(header, cloud.meta)
    lookup = _classification_lookup_for(cloud)
    if lookup is not None:
        header.vlrs.append(lookup)
    header.vlrs.append(las_vlr(for_output(cloud.meta.get("classes_by"))))
    return header


def _add_extra_dims(header, cloud: Cloud) -> None:
    """Every column the point format has no field for becomes an extra-bytes dimension."""
    import laspy

    standard = set(header.point_format.dimension_names)
    described = cloud.meta.get("las_extra_descriptions") or {}  # the source's words for its extra bytes
    for name, values in cloud.columns.items():
        if name in standard or name == "rgb" or name in _SCAN_ANGLES and (_SCAN_ANGLES & standard):
            continue
        values = np.asarray(values)
        kind = _extra_bytes_type(name, values.dtype)
        if values.ndim == 2:
            for k in range(values.shape[1]):
                header.add_extra_dim(laspy.ExtraBytesParams(name=f"{name}_{k}", type=kind,
                                                            description=str(described.get(f"{name}_{k}", ""))[:31]))
        else:
            header.add_extra_dim(laspy.ExtraBytesParams(name=name, type=kind,
                                                        description=str(described.get(name, ""))[:31]))


def _extra_bytes_type(name: str, dtype: np.dtype) -> np.dtype:
    """The extra-bytes type of a column: its own; a bool column as uint8 (0/1, LAS has no bool type);
    a one-line error for a type LAS cannot store (laspy's own error only names a type letter)."""
    if dtype == np.bool_:
        return np.dtype(np.uint8)
    if dtype.kind not in "iuf" or dtype.itemsize > 8:
        raise FormatError(f"column {name!r} has type {dtype}, which LAS extra bytes cannot hold "
                          "(they take integers and floats): cast it to a numeric type or drop it before writing")
    return dtype


_SCAN_ANGLES = {"scan_angle", "scan_angle_rank"}  # one field in two units: converted, never an extra dim


def _add_crs(header, crs, source_keys: dict | None) -> bool:
    """Write the CRS: WKT for formats 6+ (the spec's rule); GeoTIFF keys for 0-5 (what LAS 1.2 readers
    understand): the source's own while the CRS is the source's, else pyproj's; in a LAS 1.4 file WKT
    where there is no GeoTIFF form. False: a LAS 1.1-1.3 file cannot hold this CRS."""
    import laspy

    if header.point_format.id < 6 and source_keys and crs.to_wkt() == source_keys["wkt"]:
        for record_id, description, data in source_keys["vlrs"]:
            header.vlrs.append(laspy.VLR("LASF_Projection", int(record_id), str(description), bytes.fromhex(data)))
        return True
    try:
        header.add_crs(crs)
    except Exception:  # pyproj has no GeoTIFF keys for it (a CRS without an EPSG code)
        if str(header.version) != "1.4":
            return False
        header.add_crs(crs, keep_compatibility=False)
        header.global_encoding.wkt = True
    return True


def version_asked(version: str | None) -> bool:
    """Whether the LAS version was chosen by the caller or ``--las-version`` (not kept from the input)."""
    return version is not None or bool(_OUTPUT and _OUTPUT[-1].get("version"))


def _stamp_acquisition(header, meta: dict) -> None:
    """Acquisition date -> the header's creation date (day of year), GPS time type -> global encoding."""
    import datetime as dt

    import laspy

    when = meta.get("acquisition_date")
    if when is not None:
        try:
            header.creation_date = when if isinstance(when, dt.date) else dt.date.fromisoformat(str(when)[:10])
        except ValueError:
            raise FormatError(f"meta['acquisition_date'] = {when!r} is not an ISO date (YYYY-MM-DD)") from None
    if meta.get("gps_time_type") == "standard":
        header.global_encoding.gps_time_type = laspy.header.GpsTimeType.STANDARD


def write_las(cloud: Cloud, path: Path, point_format: int | None = None, scales=None, offsets=None,
              version: str | None = None) -> None:
    """Write ``cloud`` as LAS/LAZ (compressed by the ``.laz`` extension); see :func:`make_header`.

    Parameters
    ----------
    cloud : Cloud
        The points.
    path : Path
        Output ``.las`` or ``.laz``.
    point_format : int, optional
        LAS point format; None: :func:`choose_format`.
    scales, offsets : (3,) arrays, optional
        LAS scales and offsets; None takes the cloud's own or defaults.
    version : str, optional
        LAS version; None: :func:`choose_format`.

    Returns
    -------
    None
    """
    import laspy

    bounds = _finite_bounds(cloud)
    header = make_header(cloud, point_format, scales, offsets, bounds=bounds, version=version)
    las = laspy.LasData(header)
    las.points = packed_record(cloud, header, bounds)
    las.write(str(path), do_compress=str(path).lower().endswith(".laz"))


_PACK_MIN = 100_000  # points from which the packer (numba) pays for loading numba


def packed_record(cloud: Cloud, header, bounds=None):
    """``cloud``'s points as a new laspy record of ``header``, byte for byte the record that
    :func:`fill_record` makes of ``len(cloud)`` zeroed records of ``header``.

    From ``_PACK_MIN`` points in point formats 6-10 it is packed by
    :class:`curbside.io._packer._Packer` (each field written once from contiguous columns,
    coordinates quantised in one numba pass; laspy's per-field setters round and check each
    strided field, which made writing an uncompressed LAS cost as much as decoding a LAZ); smaller
    clouds, legacy formats and anything the packer does not know (overflowing coordinates, odd
    columns) go through ``fill_record`` itself, so errors are its own.

    Parameters
    ----------
    cloud : Cloud
        The points.
    header : laspy.LasHeader
        The output's header (point format, scales, offsets, extra dimensions).
    bounds : (lo, hi), optional
        The cloud's coordinate bounds when already known.

    Returns
    -------
    laspy.ScaleAwarePointRecord
        ``len(cloud)`` records in ``header``'s point format with its scales and offsets, in the
        cloud's order: stored integer coordinates ``round((xyz - offset) / scale)``, every column
        in its field or extra dimension, every other field zero.
    """
    import laspy

    if len(cloud) >= _PACK_MIN and header.point_format.id >= 6:
        array, _, _ = _Packer(header).pack(cloud)
        return laspy.ScaleAwarePointRecord(array, header.point_format, header.scales, header.offsets)
    record = laspy.ScaleAwarePointRecord.zeros(len(cloud), header=header)
    fill_record(record, cloud, bounds)
    return record


class LasStreamWriter:
    """Append Clouds chunk by chunk to one LAS/LAZ file (bounded memory for big converts)."""

    def __init__(self, path: Path, template: Cloud, point_format=None, scales=None, offsets=None, crs=None,
                 version: str | None = None):
        import laspy

        self.header = make_header(template, point_format, scales, offsets, crs, version=version)
        self._writer = laspy.open(str(path), mode="w", header=self.header, do_compress=str(path).lower().endswith(".laz"))

    def write(self, cloud: Cloud) -> None:
        """Append the points of ``cloud`` (with this file's header, scales and offsets)."""
        self._writer.write_points(packed_record(cloud, self.header))

    def close(self) -> None:
        """Close the file (laspy writes the final header)."""
        self._writer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


FORMAT = Format(name="las", read=read_las, write=write_las, iter_chunks=iter_las_chunks)
