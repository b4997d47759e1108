"""Text point clouds: XYZ / CSV / TXT / PTS, one point per line.

Column names come from a header line (``x,y,z,intensity,red,green,blue``; case-insensitive,
common aliases such as ``X``, ``//X``, ``R``, ``Intensity``, ``scalar_Classification``) or from
``columns="x,y,z,intensity"``. The delimiter (comma, semicolon, tab or spaces) is detected from the
first data line. Leica ``.pts`` files start with a point-count line, which is skipped.

This module also holds the field-name <-> Cloud-column mapping that the PLY and PCD readers
share (:func:`fields_to_cloud`, :func:`cloud_to_fields`): one table of aliases, one rule for
colour depth and for float intensities.

Writing: a header line with the names, comma-separated for ``.csv``, space-separated otherwise;
``.pts`` gets the Leica layout (count line, no header). NaN coordinates are written as ``nan``.
"""
from __future__ import annotations

import io
import logging
import re
from pathlib import Path

import numpy as np

from ..cloud import Cloud
from ..errors import DataError, FormatError, ParameterError
from .registry import Format

logger = logging.getLogger(__name__)

# Field name (lower case, without scalar_/leading //) -> Cloud column. Names not here are kept as is.
ALIASES: dict[str, str] = {
    "x": "x", "y": "y", "z": "z",
    "red": "r", "green": "g", "blue": "b", "r": "r", "g": "g", "b": "b",
    "diffuse_red": "r", "diffuse_green": "g", "diffuse_blue": "b",
    "intensity": "intensity", "i": "intensity", "inten": "intensity",
    "classification": "classification", "class": "classification",
    "gps_time": "gps_time", "gpstime": "gps_time",
    "ring": "ring", "laser_id": "ring",
    "return_number": "return_number", "returnnumber": "return_number",
    "number_of_returns": "number_of_returns", "numberofreturns": "number_of_returns",
}
_COLOUR = ("r", "g", "b")


def canonical_name(name: str) -> str:
    """The Cloud column a field name stands for ('X' -> 'x', 'Red' -> 'r', 'scalar_Intensity' -> 'intensity')."""
    key = name.strip().lstrip("/").strip().lower()
    if key.startswith("scalar_"):
        key = key[len("scalar_"):]
    return ALIASES.get(key, name.strip().lstrip("/").strip())


def _colour_to_u16(channels: list[np.ndarray]) -> tuple[np.ndarray, str]:
    """Stack r, g, b to 16-bit colour; returns the array and the depth found ('8', '16', 'float')."""
    stacked = np.column_stack(channels)
    if stacked.dtype == np.uint16:
        return stacked.copy(), "16"  # a typed 16-bit field (PLY ushort, PCD U2): never guess from the values
    if stacked.dtype == np.uint8:
        return stacked.astype(np.uint16) * 257, "8"
    if stacked.dtype.kind == "f":
        finite = stacked[np.isfinite(stacked)]
        if finite.size and finite.min() >= 0 and finite.max() <= 1.0:
            return np.round(np.nan_to_num(stacked) * 65535).astype(np.uint16), "float"
    stacked = np.nan_to_num(stacked.astype(np.float64))
    if stacked.size and (stacked.min() < 0 or stacked.max() > 65535):
        raise DataError(f"colour values outside 0..65535 (min {stacked.min()}, max {stacked.max()})")
    if stacked.size == 0 or stacked.max() <= 255:
        # 8-bit colour becomes 16-bit by x * 257 (255 -> 65535), the LAS convention
        return (np.round(stacked).astype(np.uint16) * 257).astype(np.uint16), "8"
    return np.round(stacked).astype(np.uint16), "16"


def colour_8bit(rgb: np.ndarray) -> np.ndarray:
    """16-bit Cloud colour as 8 bit (/ 257). Colour whose every value is at most 255 is already 8 bit,
    held in 16-bit fields as many LAS producers write it (PDAL's autzen sample): it is kept as it is,
    not divided to black (a real 16-bit colour that dark, under 0.4 % of full scale, does not occur)."""
    rgb = np.asarray(rgb)
    if rgb.size and rgb.max() <= 255:
        return rgb.astype(np.uint8)
    return np.round(rgb / 257.0).astype(np.uint8)


def colour_for_writing(rgb: np.ndarray, bits: str | None) -> np.ndarray:
    """16-bit Cloud colour back to the depth a file holds: '8' -> uint8, 'float' -> 0..1, else uint16."""
    if bits is None:
        bits = "8" if not (rgb % 257).any() else "16"
    if bits == "8":
        return colour_8bit(rgb)
    if bits == "float":
        return (rgb / 65535.0).astype(np.float32)
    return rgb.astype(np.uint16)


def _intensity_columns(values: np.ndarray) -> tuple[dict[str, np.ndarray], str]:
    """Intensity to the standard uint16 column; a fractional float keeps its exact values too.

    Returns the columns and the rule used ('int', 'unit' for 0..1 floats, 'scaled').
    """
    if values.dtype.kind in "ui" or values.dtype == bool:
        if values.size and (values.min() < 0 or values.max() > 65535):
            return {"intensity": np.clip(values, 0, 65535).astype(np.uint16), "intensity_raw": values}, "scaled"
        return {"intensity": values.astype(np.uint16)}, "int"
    finite = np.nan_to_num(values.astype(np.float64))
    if finite.size == 0 or (finite.min() >= 0 and finite.max() <= 65535 and not (finite % 1).any()):
        return {"intensity": finite.astype(np.uint16)}, "int"
    if finite.min() >= 0 and finite.max() <= 1.0:
        # 0..1 reflectance (PCL, KITTI): scaled to the uint16 column, the float kept verbatim
        return {"intensity": np.round(finite * 65535).astype(np.uint16), "reflectance": values.astype(np.float32)}, "unit"
    lo, hi = finite.min(), finite.max()
    scaled = np.round((finite - lo) / (hi - lo) * 65535) if hi > lo else np.zeros_like(finite)
    return {"intensity": scaled.astype(np.uint16), "intensity_raw": values}, "scaled"


def fields_to_cloud(fields: dict[str, np.ndarray], path, meta: dict | None = None) -> Cloud:
    """Build a Cloud from named per-point arrays (any names; aliases resolved, extras kept as columns).

    ``meta`` gets ``rgb_bits`` and ``intensity_rule`` so a writer can give the file its own encoding back.
    """
    meta = dict(meta or {})
    by_canon: dict[str, np.ndarray] = {}
    original: dict[str, str] = {}
    for name, values in fields.items():
        canon = canonical_name(name)
        if canon in by_canon:  # a duplicate alias (e.g. 'r' and 'red'): keep the second under its own name
            canon = name
        by_canon[canon] = np.asarray(values)
        original[canon] = name
    missing = [c for c in "xyz" if c not in by_canon]
    if missing:
        raise FormatError(f"{path}: no {'/'.join(missing)} field; got fields {', '.join(fields) or 'none'}")
    xyz = np.column_stack([by_canon.pop(c).astype(np.float64) for c in "xyz"])
    cols: dict[str, np.ndarray] = {}
    if all(c in by_canon for c in _COLOUR):
        try:
            cols["rgb"], meta["rgb_bits"] = _colour_to_u16([by_canon.pop(c) for c in _COLOUR])
        except DataError as exc:
            raise FormatError(f"{path}: {exc}") from None
    for name, values in by_canon.items():
        if name == "intensity":
            icols, meta["intensity_rule"] = _intensity_columns(values)
            meta["intensity_dtype"] = values.dtype.str
            for k, v in icols.items():
                cols.setdefault(k, v)
        elif name == "classification" and values.dtype.kind in "uif":
            ok = np.nan_to_num(values.astype(np.float64))
            if ok.size and (ok.min() < 0 or ok.max() > 255 or (ok % 1).any()):
                cols[original[name]] = values  # not a class code: keep under its own name
            else:
                cols["classification"] = ok.astype(np.uint8)
        elif name in ("ring", "return_number", "number_of_returns") and values.dtype.kind == "f":
            cols[name] = np.nan_to_num(values).astype(np.int64)
        else:
            cols.setdefault(name, values)
    return Cloud(xyz, cols, meta=meta)


def cloud_to_fields(cloud: Cloud, colour_names=("red", "green", "blue")) -> dict[str, np.ndarray]:
    """Named per-point arrays for a writer: x, y, z, colour as its source depth, every other column."""
    fields: dict[str, np.ndarray] = {"x": cloud.xyz[:, 0], "y": cloud.xyz[:, 1], "z": cloud.xyz[:, 2]}
    rule = cloud.meta.get("intensity_rule")
    src_dtype = cloud.meta.get("intensity_dtype")
    for name, values in cloud.columns.items():
        values = np.asarray(values)
        if name == "rgb":
            out = colour_for_writing(values, cloud.meta.get("rgb_bits"))
            for k, cname in enumerate(colour_names):
                fields[cname] = out[:, k]
        elif name == "intensity" and rule == "unit" and "reflectance" in cloud.columns:
            fields["intensity"] = np.asarray(cloud.columns["reflectance"])
        elif name == "intensity" and rule == "scaled" and "intensity_raw" in cloud.columns:
            fields["intensity"] = np.asarray(cloud.columns["intensity_raw"])
        elif name == "intensity" and src_dtype and np.dtype(src_dtype).kind == "f":
            fields["intensity"] = values.astype(np.dtype(src_dtype))
        elif name in ("reflectance",) and rule == "unit" or name == "intensity_raw" and rule == "scaled":
            continue  # already written as the intensity field
        elif values.ndim == 2:
            for k in range(values.shape[1]):
                fields[f"{name}_{k}"] = values[:, k]
        elif values.dtype.kind in "uifb":
            fields[name] = values
        else:
            raise DataError(f"column {name!r} has dtype {values.dtype}; only numeric columns can be written")
    return fields


# -- reading ----------------------------------------------------------------------------------
_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*([eE][+-]?\d+)?|\.\d+([eE][+-]?\d+)?|nan|inf|-inf)$", re.IGNORECASE)


def _detect_delimiter(line: str) -> str | None:
    for delim in (",", ";", "\t"):
        if delim in line:
            return delim
    return None  # runs of spaces


def _split(line: str, delim: str | None) -> list[str]:
    return [t.strip() for t in (line.split(delim) if delim else line.split())]


def _parse_columns(columns) -> list[str]:
    if isinstance(columns, str):
        names = [c.strip() for c in re.split(r"[,\s;]+", columns) if c.strip()]
    else:
        names = [str(c) for c in columns]
    if not names:
        raise ParameterError("columns is empty; give e.g. columns='x,y,z,intensity'")
    return names


_PTS_DEFAULTS = {3: "x y z", 4: "x y z intensity", 6: "x y z r g b", 7: "x y z intensity r g b"}


class _TextLayout:
    """What the first lines tell: names, delimiter, how many lines precede the data."""

    def __init__(self, path: Path, columns=None):
        self.path = path
        self.is_pts = path.suffix.lower() == ".pts"
        try:
            with open(path, encoding="utf-8", errors="strict") as fh:
                head = [fh.readline() for _ in range(3)]
        except UnicodeDecodeError:
            raise FormatError(f"{path}: not a text point cloud (binary content); give the right extension") from None
        self.skip = 0
        lines = [ln for ln in head]
        while lines and not lines[0].strip():
            lines.pop(0)
            self.skip += 1
        if not lines:
            raise FormatError(f"{path}: no lines with points")
        first = lines[0].strip()
        self.point_count = None
        if self.is_pts and re.fullmatch(r"\d+", first):
            self.point_count = int(first)
            self.skip += 1
            lines.pop(0)
            first = lines[0].strip() if lines else ""
        self.delimiter = _detect_delimiter(first)
        tokens = _split(first, self.delimiter)
        self.header = not all(_NUMBER.match(t) for t in tokens if t) or first.startswith(("#", "//"))
        if self.header:
            self.skip += 1
            data_line = lines[1].strip() if len(lines) > 1 else ""
            if data_line:
                self.delimiter = _detect_delimiter(data_line)
            header_tokens = [t for t in _split(first.lstrip("#/").strip(), _detect_delimiter(first)) if t]
            n_data = len(_split(data_line, self.delimiter)) if data_line else len(header_tokens)
        else:
            header_tokens = None
            n_data = len([t for t in tokens if t])
        if columns is not None:
            self.names = _parse_columns(columns)
        elif header_tokens is not None:
            self.names = header_tokens
        elif self.is_pts and n_data in _PTS_DEFAULTS:
            self.names = _PTS_DEFAULTS[n_data].split()
        elif n_data >= 3:
            self.names = ["x", "y", "z"] + [f"column_{k}" for k in range(3, n_data)]
        else:
            raise FormatError(f"{path}: lines have {n_data} values; a point needs at least x y z")
        if len(self.names) != n_data:
            raise FormatError(
                f"{path}: {len(self.names)} column names ({', '.join(self.names)}) for {n_data} values per line; "
                "pass columns='x,y,z,...' naming every value"
            )

    def parse(self, block: str, first_line: int) -> dict[str, np.ndarray]:
        """The columns of one block of text lines (``first_line`` numbers them in errors)."""
        if not block.strip():
            return {name: np.zeros(0) for name in self.names}
        try:
            data = np.loadtxt(io.StringIO(block), delimiter=self.delimiter, ndmin=2, dtype=np.float64, comments=("#", "//"))
        except ValueError as exc:
            raise FormatError(f"{self.path}: unreadable values near line {first_line}: {str(exc).splitlines()[0]}") from None
        if data.size == 0:
            data = data.reshape(0, len(self.names))
        if data.shape[1] != len(self.names):
            raise FormatError(f"{self.path}: {data.shape[1]} values per line near line {first_line}, expected {len(self.names)}")
        fields = {}
        for k, name in enumerate(self.names):
            col = data[:, k]
            canon = canonical_name(name)
            if canon in ("r", "g", "b", "classification", "ring", "return_number", "number_of_returns") and not (np.nan_to_num(col) % 1).any():
                col = col.astype(np.int64)
            elif canon == "intensity" and not (np.nan_to_num(col) % 1).any():
                col = col.astype(np.int64)
            fields[name] = col
        return fields


def _to_cloud(layout: _TextLayout, fields, path) -> Cloud:
    if layout.is_pts and "intensity" in fields and fields["intensity"].size and fields["intensity"].min() < 0:
        # Leica PTS intensity runs -2048..2047: shifted to 0..4095 so it fits the uint16 column
        fields["intensity"] = fields["intensity"] + 2048
        return fields_to_cloud(fields, path, meta={"source": str(path), "text_columns": layout.names, "pts_intensity_shift": 2048})
    return fields_to_cloud(fields, path, meta={"source": str(path), "text_columns": layout.names})


def _iter_blocks(path: Path, layout: _TextLayout, n_lines: int):
    with open(path, encoding="utf-8") as fh:
        for _ in range(layout.skip):
            fh.readline()
        line_no = layout.skip + 1
        while True:
            lines = []
            for line in fh:
                if line.strip():
                    lines.append(line)
                    if len(lines) >= n_lines:
                        break
            if not lines:
                return
            yield "".join(lines), line_no
            line_no += len(lines)
            if len(lines) < n_lines:
                return


def read_text(path: Path, columns=None) -> Cloud:
    """Read a whole text cloud; ``columns`` names every value of a line when the file has no header."""
    path = Path(path)
    layout = _TextLayout(path, columns)
    parts = [layout.parse(block, line) for block, line in _iter_blocks(path, layout, 1_000_000)]
    if not parts:  # a header alone is an empty cloud (what writing an empty cloud gives)
        parts = [layout.parse("", layout.skip + 1)]
    fields = {k: np.concatenate([p[k] for p in parts]) for k in layout.names}
    return _to_cloud(layout, fields, path)


def iter_text_chunks(path: Path, n_points: int, columns=None):
    """Yield Clouds of at most ``n_points`` lines; memory stays bounded by the chunk."""
    path = Path(path)
    layout = _TextLayout(path, columns)
    empty = True
    for block, line in _iter_blocks(path, layout, n_points):
        empty = False
        yield _to_cloud(layout, layout.parse(block, line), path)
    if empty:  # a header alone: one empty chunk, checked like read_text checks it
        yield _to_cloud(layout, layout.parse("", layout.skip + 1), path)


# -- writing ----------------------------------------------------------------------------------
def _fmt_for(values: np.ndarray, decimals: int) -> str:
    if values.dtype.kind in "uib":
        return "%d"
    if values.dtype == np.float32:
        return "%.9g"  # enough digits to give the same float32 back
    return "%.17g"  # and the same float64 back (only coordinates are rounded to `decimals`)


def write_text(cloud: Cloud, path: Path, delimiter: str | None = None, decimals: int = 6) -> None:
    """Write a header line and one point per line; coordinates with ``decimals`` decimals (metres).

    Parameters
    ----------
    cloud : Cloud
        The points and their columns.
    path : Path
        The file; a ``.pts`` file gets a point count as header and its own column set.
    delimiter : str, optional
        Column separator; default "," for ``.csv``, a space otherwise.
    decimals : int
        Decimals of the coordinates (and of float columns).
    """
    path = Path(path)
    is_pts = path.suffix.lower() == ".pts"
    if delimiter is None:
        delimiter = "," if path.suffix.lower() == ".csv" else " "
    fields = cloud_to_fields(cloud)
    if is_pts:
        fields = _pts_fields(cloud, fields)
    names = list(fields)
    fmts = [f"%.{decimals}f"] * 3 + [_fmt_for(np.asarray(fields[n]), decimals) for n in names[3:]]
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        if is_pts:
            fh.write(f"{len(cloud)}\n")
        else:
            fh.write(delimiter.join(names) + "\n")
        step = 200_000
        for start in range(0, len(cloud), step):
            stop = min(start + step, len(cloud))
            columns = [np.asarray(fields[n][start:stop]) for n in names]
            rows = zip(*[_format_column(c, f) for c, f in zip(columns, fmts)])
            fh.write("".join(delimiter.join(r) + "\n" for r in rows))


def _pts_fields(cloud: Cloud, fields: dict) -> dict:
    """Leica PTS holds x y z [intensity] [r g b] in that order; other columns cannot be kept."""
    out = {k: fields[k] for k in ("x", "y", "z")}
    if "intensity" in fields:
        values = np.asarray(fields["intensity"])
        out["intensity"] = values.astype(np.int64) - 2048 if cloud.meta.get("pts_intensity_shift") else values
    if "red" in fields:
        out.update({k: fields[k] for k in ("red", "green", "blue")})
    dropped = [k for k in fields if k not in out]
    if dropped:
        logger.warning("PTS holds only x y z intensity r g b; not written: %s (use .csv to keep them)", ", ".join(dropped))
    return out


def write_header_and_table(path: Path, header: list[str], table: np.ndarray, ascii: bool) -> None:
    """Write an ASCII header, one line per entry, then ``table``'s rows: as raw little-endian
    bytes, or as text with integers as ``%d`` and floats with the digits that round-trip their
    width (9 for float32, 17 for float64). PLY and PCD share this layout after their headers.

    Parameters
    ----------
    path : Path
        The file to write.
    header : list of str
        Header lines, without newlines.
    table : structured array
        One row per point.
    ascii : bool
        Text rows (True) or raw bytes (False).
    """
    with open(path, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        if not ascii:
            fh.write(table.tobytes())
            return
        fmts = []
        for name in table.dtype.names:
            field = table.dtype[name]
            fmts.append("%d" if field.kind in "ui" else ("%.9g" if field.itemsize == 4 else "%.17g"))
        np.savetxt(fh, table, fmt=fmts, delimiter=" ")


def _format_column(values: np.ndarray, fmt: str) -> list[str]:
    if fmt == "%d":
        return values.astype(np.int64).astype(str).tolist()
    return np.char.mod(fmt, values).tolist()


FORMAT = Format(name="xyz", read=read_text, write=write_text, iter_chunks=iter_text_chunks)
