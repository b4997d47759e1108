"""PCD (Point Cloud Library) v0.5-0.7: DATA ascii, binary and binary_compressed (read).

Every field becomes a column: ``x y z`` -> xyz, packed ``rgb``/``rgba`` (float32 or uint32 holding
0x00RRGGBB) -> the 16-bit ``rgb`` column (x 257), ``intensity`` -> uint16 (a 0..1 float intensity
is also kept verbatim as ``reflectance`` so it is written back exactly), ``label``, ``ring``,
``time``, normals and anything else by name. ``_`` padding fields are dropped.

Writing: binary by default, ``ascii=True`` for text. Coordinates are float32 when float32 holds them
exactly (what PCL expects), else float64. Colour is packed 8-bit (the format has no 16-bit colour).
"""
from __future__ import annotations

import io
import struct
from pathlib import Path

import numpy as np
from numba import njit

from ..cloud import Cloud
from ..errors import FormatError
from .registry import Format
from .text import cloud_to_fields, colour_8bit, fields_to_cloud, write_header_and_table

_HEADER_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")


def _parse_header(fh, path: Path) -> dict:
    header: dict[str, list[str]] = {}
    while True:
        raw = fh.readline()
        if not raw:
            raise FormatError(f"{path}: PCD header ends before its DATA line; not a PCD file or truncated")
        line = raw.decode("ascii", errors="replace").strip()
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        if key not in _HEADER_KEYS:
            raise FormatError(f"{path}: unexpected PCD header line {line[:60]!r}; not a PCD file")
        header[key] = values
        if key == "DATA":
            break
    for key in ("FIELDS", "SIZE", "TYPE", "WIDTH", "HEIGHT", "DATA"):
        if key not in header:
            raise FormatError(f"{path}: PCD header has no {key} line")
    n = len(header["FIELDS"])
    header.setdefault("COUNT", ["1"] * n)
    if not (len(header["SIZE"]) == len(header["TYPE"]) == len(header["COUNT"]) == n):
        raise FormatError(f"{path}: PCD header FIELDS/SIZE/TYPE/COUNT have different lengths")
    return header


def _field_dtypes(header: dict, path: Path) -> list[tuple[str, str, int]]:
    out = []
    for name, size, typ, count in zip(header["FIELDS"], header["SIZE"], header["TYPE"], header["COUNT"]):
        code = {"F": "f", "I": "i", "U": "u"}.get(typ.upper())
        if code is None or size not in ("1", "2", "4", "8") or (code == "f" and size not in ("4", "8")):
            raise FormatError(f"{path}: PCD field {name!r} has unsupported TYPE {typ} SIZE {size}")
        try:
            n = int(count)
        except ValueError:
            raise FormatError(f"{path}: PCD field {name!r} has COUNT {count[:20]!r}, not a whole number; the header is corrupt") from None
        out.append((name, f"<{code}{size}", n))
    return out


@njit(cache=True)
def _lzf_decompress(src, out_len):
    """LZF (liblzf) decompression, the codec of PCD binary_compressed."""
    out = np.empty(out_len, dtype=np.uint8)
    i = 0
    o = 0
    n = src.size
    while i < n:
        ctrl = src[i]
        i += 1
        if ctrl < 32:  # literal run of ctrl + 1 bytes
            length = ctrl + 1
            if i + length > n or o + length > out_len:
                return out, -1
            out[o:o + length] = src[i:i + length]
            i += length
            o += length
        else:  # back reference
            length = ctrl >> 5
            if length == 7:
                if i >= n:
                    return out, -1
                length += src[i]
                i += 1
            if i >= n:
                return out, -1
            ref = o - ((ctrl & 0x1F) << 8) - src[i] - 1
            i += 1
            length += 2
            if ref < 0 or o + length > out_len:
                return out, -1
            for _ in range(length):  # byte by byte: the source may overlap the output
                out[o] = out[ref]
                o += 1
                ref += 1
    return out, o


def read_pcd(path: Path) -> Cloud:
    """Read a PCD file (ascii, binary or binary_compressed) into a Cloud."""
    path = Path(path)
    with open(path, "rb") as fh:
        header = _parse_header(fh, path)
        fields = _field_dtypes(header, path)
        try:
            width, height = int(header["WIDTH"][0]), int(header["HEIGHT"][0])
            n_points = int(header["POINTS"][0]) if "POINTS" in header else width * height
        except (ValueError, IndexError):
            raise FormatError(f"{path}: PCD WIDTH/HEIGHT/POINTS are not integers") from None
        dtype = np.dtype([(name, code, (count,) if count > 1 else ()) for name, code, count in _uniq(fields)])
        mode = header["DATA"][0].lower()
        body = fh.read()
    if mode == "ascii":
        data = _read_ascii(body, dtype, n_points, path)
    elif mode == "binary":
        need = n_points * dtype.itemsize
        if len(body) < need:
            raise FormatError(f"{path}: header says {n_points} points ({need} bytes) but only {len(body)} bytes follow; the file is truncated")
        data = np.frombuffer(body[:need], dtype=dtype)
    elif mode == "binary_compressed":
        data = _read_compressed(body, dtype, n_points, path)
    else:
        raise FormatError(f"{path}: unknown PCD DATA mode {mode!r} (ascii, binary, binary_compressed)")
    columns: dict[str, np.ndarray] = {}
    for name in data.dtype.names:
        if name.startswith("_"):
            continue  # PCL padding
        values = np.ascontiguousarray(data[name])
        if name.lower() in ("rgb", "rgba") and values.ndim == 1 and values.dtype.itemsize == 4:
            packed = values.view(np.uint32)
            columns["red"] = ((packed >> 16) & 0xFF).astype(np.uint8)
            columns["green"] = ((packed >> 8) & 0xFF).astype(np.uint8)
            columns["blue"] = (packed & 0xFF).astype(np.uint8)
            if name.lower() == "rgba" and ((packed >> 24) & 0xFF).any():
                columns["alpha"] = ((packed >> 24) & 0xFF).astype(np.uint8)
        else:
            columns[name] = values
    types = {name: code for name, code, _ in fields}
    try:
        viewpoint = [float(v) for v in header.get("VIEWPOINT", [0, 0, 0, 1, 0, 0, 0])]
    except ValueError:
        raise FormatError(f"{path}: VIEWPOINT {' '.join(map(str, header['VIEWPOINT']))[:40]!r} is not seven numbers; "
                          "the header is corrupt") from None
    meta = {"source": str(path), "pcd_types": types, "pcd_width": width, "pcd_height": height, "pcd_viewpoint": viewpoint,
            "pcd_data": mode}
    cloud = fields_to_cloud(columns, path, meta)
    cloud.meta["rgb_bits"] = "8" if "rgb" in cloud else cloud.meta.get("rgb_bits")
    return cloud


def _uniq(fields):
    """PCL writes several '_' padding fields; give them distinct names so the dtype is valid."""
    seen: dict[str, int] = {}
    for name, code, count in fields:
        k = seen.get(name, 0)
        seen[name] = k + 1
        yield (name if k == 0 else f"{name}{k}", code, count)


def _read_ascii(body: bytes, dtype: np.dtype, n_points: int, path: Path) -> np.ndarray:
    widths = [int(np.prod(dtype[n].shape)) or 1 for n in dtype.names]
    if n_points == 0:
        return np.zeros(0, dtype=dtype)
    if not body.strip():
        raise FormatError(f"{path}: header says {n_points} points but only 0 lines follow; the file is truncated")
    try:
        table = np.loadtxt(io.BytesIO(body), dtype=np.float64, ndmin=2, max_rows=n_points)
    except ValueError as exc:
        raise FormatError(f"{path}: unreadable PCD values ({str(exc).splitlines()[0]})") from None
    if len(table) < n_points:
        raise FormatError(f"{path}: header says {n_points} points but only {len(table)} lines follow; the file is truncated")
    if table.shape[1] != sum(widths):
        raise FormatError(f"{path}: PCD lines have {table.shape[1]} values, header declares {sum(widths)}")
    out = np.empty(n_points, dtype=dtype)
    col = 0
    for name, w in zip(dtype.names, widths):
        base = dtype[name].base
        values = table[:, col:col + w] if dtype[name].shape else table[:, col]
        if name.lower() in ("rgb", "rgba") and base.kind == "f":
            # ascii PCL writes packed colour as the float's decimal text; the bits are the colour
            out[name] = values.astype(np.float32)
        else:
            out[name] = values.astype(base)
        col += w
    return out


def _read_compressed(body: bytes, dtype: np.dtype, n_points: int, path: Path) -> np.ndarray:
    if len(body) < 8:
        raise FormatError(f"{path}: binary_compressed PCD has no size words; the file is truncated")
    compressed_size, raw_size = struct.unpack("<II", body[:8])
    if len(body) - 8 < compressed_size:
        raise FormatError(f"{path}: compressed block is {compressed_size} bytes but only {len(body) - 8} follow; the file is truncated")
    if raw_size != n_points * dtype.itemsize:
        raise FormatError(f"{path}: uncompressed size {raw_size} does not match {n_points} points of {dtype.itemsize} bytes")
    raw, produced = _lzf_decompress(np.frombuffer(body[8:8 + compressed_size], dtype=np.uint8), raw_size)
    if produced != raw_size:
        raise FormatError(f"{path}: LZF data is corrupt (decoded {max(produced, 0)} of {raw_size} bytes)")
    # binary_compressed stores each field as one contiguous column (structure of arrays)
    out = np.empty(n_points, dtype=dtype)
    offset = 0
    for name in dtype.names:
        field = dtype[name]
        nbytes = n_points * field.itemsize
        out[name] = np.frombuffer(raw[offset:offset + nbytes].tobytes(), dtype=field.base).reshape((n_points, *field.shape))
        offset += nbytes
    return out


def write_pcd(cloud: Cloud, path: Path, ascii: bool = False) -> None:
    """Write PCD v0.7: DATA binary (default) or ``ascii=True``."""
    fields = cloud_to_fields(cloud)
    for c in ("red", "green", "blue"):
        fields.pop(c, None)
    if "rgb" in cloud:
        rgb8 = colour_8bit(cloud["rgb"]).astype(np.uint32)
        packed = (rgb8[:, 0] << 16) | (rgb8[:, 1] << 8) | rgb8[:, 2]
        alpha = cloud.get("alpha")
        if alpha is not None:
            packed |= np.asarray(alpha).astype(np.uint32) << 24
            fields.pop("alpha", None)
        # PCL's convention: rgb as float32 bits (top byte 0, so never NaN), rgba as uint32
        if alpha is not None:
            fields["rgba"] = packed
        else:
            fields["rgb"] = packed.view(np.float32)
    names, codes = [], []
    for name, values in fields.items():
        values = np.asarray(values)
        code = values.dtype.str[1:]
        if values.dtype == np.bool_:
            code = "u1"
        if name in ("x", "y", "z"):
            exact32 = np.array_equal(values.astype(np.float32).astype(np.float64), values, equal_nan=True)
            code = "f4" if exact32 else "f8"
        names.append(name)
        codes.append(code)
    dtype = np.dtype([(n, "<" + c) for n, c in zip(names, codes)])
    table = np.empty(len(cloud), dtype=dtype)
    for name in names:
        table[name] = fields[name]
    viewpoint = cloud.meta.get("pcd_viewpoint", [0, 0, 0, 1, 0, 0, 0])
    width, height = len(cloud), 1
    if len(cloud) and cloud.meta.get("pcd_width", 0) * cloud.meta.get("pcd_height", 0) == len(cloud):
        width, height = cloud.meta["pcd_width"], cloud.meta["pcd_height"]  # keep an organised cloud organised
    header = [
        "# .PCD v0.7 - Point Cloud Data file format (written by curbside)",
        "VERSION 0.7",
        "FIELDS " + " ".join(names),
        "SIZE " + " ".join(c[1:] for c in codes),
        "TYPE " + " ".join(c[0].upper() for c in codes),
        "COUNT " + " ".join("1" for _ in names),
        f"WIDTH {width}",
        f"HEIGHT {height}",
        "VIEWPOINT " + " ".join(f"{float(v):g}" for v in viewpoint),
        f"POINTS {len(cloud)}",
        f"DATA {'ascii' if ascii else 'binary'}",
    ]
    write_header_and_table(path, header, table, ascii)


FORMAT = Format(name="pcd", read=read_pcd, write=write_pcd)
