"""PLY (Stanford polygon file): ascii, binary_little_endian and binary_big_endian vertex elements.

Written by hand on numpy structured dtypes rather than through plyfile/open3d: a point cloud uses
only the ``vertex`` element, a structured dtype reads and writes that element in one
``np.frombuffer``/``tobytes`` call, and it spares the project a dependency for ~200 lines.

Every scalar vertex property becomes a column (``x y z`` -> xyz, ``red green blue`` -> rgb, the rest
by name through :func:`curbside.io.text.fields_to_cloud`); other elements (faces, edges) that
follow the vertices are skipped. List properties on the vertex element are not supported.
Writing is binary little-endian by default (``ascii=True`` for text); colour is written as uchar
when every value is an 8-bit one (x * 257), else as ushort, so no colour is lost.
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ..cloud import Cloud
from ..errors import FormatError
from .registry import Format
from .text import cloud_to_fields, fields_to_cloud, write_header_and_table

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_NAMES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int", "u4": "uint", "f4": "float", "f8": "double"}


class _Element:
    def __init__(self, name: str, count: int):
        self.name, self.count = name, count
        self.properties: list[tuple[str, str]] = []  # (name, numpy code) or (name, "list:<count>:<item>")


def _parse_header(fh, path: Path):
    magic = fh.readline()
    if magic.strip() != b"ply":
        raise FormatError(f"{path}: not a PLY file (first line is not 'ply')")
    fmt = None
    elements: list[_Element] = []
    while True:
        raw = fh.readline()
        if not raw:
            raise FormatError(f"{path}: PLY header has no 'end_header' line; the file is truncated")
        tokens = raw.decode("ascii", errors="replace").split()
        if not tokens or tokens[0] in ("comment", "obj_info"):
            continue
        if tokens[0] == "end_header":
            break
        try:
            if tokens[0] == "format":
                fmt = tokens[1]
            elif tokens[0] == "element":
                elements.append(_Element(tokens[1], int(tokens[2])))
            elif tokens[0] == "property":
                if not elements:
                    raise ValueError("property before any element")
                if tokens[1] == "list":
                    elements[-1].properties.append((tokens[4], f"list:{_TYPES[tokens[2]]}:{_TYPES[tokens[3]]}"))
                else:
                    elements[-1].properties.append((tokens[2], _TYPES[tokens[1]]))
            else:
                raise ValueError(f"unknown header keyword {tokens[0]!r}")
        except (IndexError, KeyError, ValueError) as exc:
            raise FormatError(f"{path}: bad PLY header line {raw.strip()[:60]!r} ({exc})") from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise FormatError(f"{path}: unknown PLY format {fmt!r}")
    vertex = next((e for e in elements if e.name == "vertex"), None)
    if vertex is None:
        raise FormatError(f"{path}: PLY has no vertex element")
    return fmt, elements, vertex


def read_ply(path: Path) -> Cloud:
    """Read the vertex element of a PLY file into a Cloud (any int/float property becomes a column)."""
    path = Path(path)
    with open(path, "rb") as fh:
        fmt, elements, vertex = _parse_header(fh, path)
        if elements[0] is not vertex:
            # elements before the vertices would have to be parsed to skip them; real files put vertices first
            raise FormatError(f"{path}: PLY element {elements[0].name!r} precedes the vertices; not supported")
        lists = [n for n, t in vertex.properties if t.startswith("list")]
        if lists:
            raise FormatError(f"{path}: vertex list properties ({', '.join(lists)}) are not supported")
        order = "<" if fmt != "binary_big_endian" else ">"
        try:
            dtype = np.dtype([(n, order + t) for n, t in vertex.properties])
        except (ValueError, TypeError) as exc:  # a property named twice, a name numpy refuses
            raise FormatError(f"{path}: PLY vertex properties are not a valid record ({exc}); the header is corrupt") from None
        if fmt == "ascii":
            data = _read_ascii_vertices(fh, vertex, dtype, path)
        else:
            need = vertex.count * dtype.itemsize
            buf = fh.read(need)
            if len(buf) < need:
                raise FormatError(
                    f"{path}: header says {vertex.count} vertices ({need} bytes) but only {len(buf)} bytes follow; the file is truncated"
                )
            data = np.frombuffer(buf, dtype=dtype)
    fields = {n: data[n].astype(data.dtype[n].newbyteorder("=")) for n in data.dtype.names}
    meta = {"source": str(path), "ply_format": fmt, "ply_types": {n: t for n, t in vertex.properties}}
    return fields_to_cloud(fields, path, meta)


def _read_ascii_vertices(fh, vertex: _Element, dtype: np.dtype, path: Path) -> np.ndarray:
    lines = []
    for _ in range(vertex.count):
        line = fh.readline()
        if not line:
            break
        lines.append(line)
    if len(lines) < vertex.count:
        raise FormatError(f"{path}: header says {vertex.count} vertices but only {len(lines)} lines follow; the file is truncated")
    if not lines:
        return np.zeros(0, dtype=dtype)
    try:
        table = np.loadtxt(io.BytesIO(b"".join(lines)), dtype=np.float64, ndmin=2)
    except ValueError as exc:
        raise FormatError(f"{path}: unreadable vertex values ({str(exc).splitlines()[0]})") from None
    if table.shape[1] != len(dtype.names):
        raise FormatError(f"{path}: vertex lines have {table.shape[1]} values, header declares {len(dtype.names)} properties")
    out = np.empty(len(table), dtype=dtype)
    for k, name in enumerate(dtype.names):
        out[name] = table[:, k]
    return out


def write_ply(cloud: Cloud, path: Path, ascii: bool = False) -> None:
    """Write a PLY vertex element: binary little-endian (default) or ``ascii=True``."""
    fields = cloud_to_fields(cloud)
    names = list(fields)
    types = cloud.meta.get("ply_types", {}) if cloud.meta.get("ply_format") else {}
    dtype = []
    for name in names:
        values = np.asarray(fields[name])
        code = values.dtype.str[1:]
        if values.dtype == np.bool_:
            code = "u1"
        if name in ("x", "y", "z"):
            # float32 only where it came from float32 and still holds every value exactly
            exact32 = np.array_equal(values.astype(np.float32).astype(np.float64), values, equal_nan=True)
            code = "f4" if types.get(name) == "f4" and exact32 else "f8"
        if code == "i8" or code == "u8":
            code = "i4" if code == "i8" else "u4"
            if values.size and (values.min() < np.iinfo(code).min or values.max() > np.iinfo(code).max):
                code = "f8"
        if code not in _NAMES:
            code = "f8"
        dtype.append((name, "<" + code))
    dtype = np.dtype(dtype)
    table = np.empty(len(cloud), dtype=dtype)
    for name in names:
        table[name] = fields[name]
    header = ["ply", f"format {'ascii' if ascii else 'binary_little_endian'} 1.0", "comment written by curbside",
              f"element vertex {len(cloud)}"]
    header += [f"property {_NAMES[dtype[n].str[1:]]} {n}" for n in names]
    header.append("end_header")
    write_header_and_table(path, header, table, ascii)


FORMAT = Format(name="ply", read=read_ply, write=write_ply)
