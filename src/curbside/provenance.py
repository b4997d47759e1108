"""Provenance: which curbside, which command and which parameters made a product.

A record is a plain JSON-able dict::

    {"software": "curbside", "version": "0.1.0", "command": "curbside objects scan.bin OUT",
     "argv": [...], "parameters": {"ObjectParams": {...}, "options": {...}},
     "created": "2026-12-21T04:30:00+00:00", "python": "3.11.7", "classes_by": "curbside"}

It goes into every LAS/LAZ/COPC file curbside writes (a VLR with user_id ``"curbside"``,
record_id :data:`VLR_RECORD_ID`, the record as UTF-8 JSON; the header's generating software says
``curbside X.Y.Z``), into GeoPackage metadata (:mod:`curbside.io.vector`) and into JSON sidecars
(:func:`stamp`).

The current run's record is a context the CLI sets once per run, which writers pick up without
being handed it::

    # curbside.cli.main.main(), once the arguments are parsed:
    provenance.begin(argv, args)          # argv: the list after "curbside"; args: the Namespace
    # a command that built its params dataclasses may add them by name:
    provenance.add_parameters(csf_params)
    # any writer:
    provenance.current()                  # the record, or None outside a CLI run

Library use without the CLI gets :func:`record` built from nothing but the software version.
"""
from __future__ import annotations

import dataclasses
import datetime as dt
import json
import platform
import shlex
from pathlib import Path

VLR_USER_ID = "curbside"
VLR_RECORD_ID = 1
VLR_DESCRIPTION = "curbside provenance (JSON)"
_MAX_VLR_BYTES = 65535  # a LAS VLR's record length is a uint16

_CURRENT: list[dict] = []


def software() -> str:
    """``"curbside X.Y.Z"``, the LAS header's generating software (32 bytes at most)."""
    from ._version import __version__

    return f"curbside {__version__}"[:32]


def record(command, params=None) -> dict:
    """A provenance record for ``command`` run with ``params``.

    Parameters
    ----------
    command : str or list of str
        The command line ("curbside ground in.laz out.laz") or its argv after ``curbside``.
    params : dataclass, dict, argparse.Namespace, list of dataclasses, or None
        The run's parameters: params dataclasses are stored under their class name, a Namespace
        or dict of options under ``"options"`` (values JSON cannot hold become their str).

    Returns
    -------
    dict
        JSON-able: software, version, command, argv, parameters, created (UTC), python.
    """
    from ._version import __version__

    argv = list(command) if isinstance(command, (list, tuple)) else shlex.split(str(command))
    if argv and argv[0] != "curbside" and not str(argv[0]).endswith("curbside"):
        argv = ["curbside", *argv]
    return {
        "software": "curbside", "version": __version__,
        "command": shlex.join(str(a) for a in argv), "argv": [str(a) for a in argv],
        "parameters": _parameters(params),
        "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "python": platform.python_version(),
    }


def begin(argv, args=None) -> dict:
    """Start the current run's record (the CLI's main calls this once, after parsing); returns it."""
    _CURRENT.clear()
    _CURRENT.append(record(argv, args))
    return _CURRENT[0]


def add_parameters(params) -> None:
    """Add a params dataclass (or several) to the current run's record; nothing outside a run."""
    if _CURRENT:
        _CURRENT[0]["parameters"].update(_parameters(params))


def end() -> None:
    """Forget the current run's record (tests, or a library caller running several commands)."""
    _CURRENT.clear()


def current() -> dict | None:
    """A copy of the current run's record, or None when no CLI run set one."""
    return json.loads(json.dumps(_CURRENT[0])) if _CURRENT else None


def for_output(classes_by: str | None = None) -> dict:
    """The record a writer stamps: the current run's, or a bare one (library use), with
    ``classes_by`` ("curbside" when a curbside stage assigned the classes, else "source")."""
    rec = current() or record([], None)
    if not _CURRENT:
        rec["command"] = None
        rec["argv"] = []
    rec["classes_by"] = classes_by or "source"
    return rec


def stamp(doc: dict) -> dict:
    """``doc`` with the current run's record under ``"provenance"`` (for JSON sidecars)."""
    return {**doc, "provenance": doc.get("provenance") or for_output(doc.get("classes_by"))}


def write_sidecar(doc: dict, path) -> Path:
    """Write ``doc`` as JSON with the provenance stamped in (atomically); returns the path."""
    from .io.registry import atomic_output

    with atomic_output(path) as tmp:
        Path(tmp).write_text(json.dumps(stamp(doc), indent=2, default=str), encoding="utf-8")
    return Path(path)


# -- LAS -------------------------------------------------------------------------------------
def las_vlr(rec: dict):
    """The provenance record as a laspy VLR (user_id "curbside"); parameters are cut, with a
    note, in the rare case the JSON outgrows a VLR (64 KiB)."""
    from laspy import VLR

    payload = json.dumps(rec, separators=(",", ":"), default=str).encode("utf-8")
    if len(payload) > _MAX_VLR_BYTES:
        rec = {**rec, "parameters": {"truncated": "the parameters did not fit a LAS VLR (64 KiB)"}}
        payload = json.dumps(rec, separators=(",", ":"), default=str).encode("utf-8")[:_MAX_VLR_BYTES]
    return VLR(user_id=VLR_USER_ID, record_id=VLR_RECORD_ID, description=VLR_DESCRIPTION, record_data=payload)


def from_las_header(header) -> dict | None:
    """The curbside provenance record of a laspy header, or None (no such VLR, or not JSON)."""
    for vlr in list(header.vlrs) + list(getattr(header, "evlrs", None) or []):
        if getattr(vlr, "user_id", "") == VLR_USER_ID and getattr(vlr, "record_id", None) == VLR_RECORD_ID:
            data = getattr(vlr, "record_data", None)
            if data is None:
                data = vlr.record_data_bytes()
            try:
                return json.loads(bytes(data).decode("utf-8"))
            except (ValueError, UnicodeDecodeError):
                return None
    return None


# -- helpers -----------------------------------------------------------------------------------
def _parameters(params) -> dict:
    if params is None:
        return {}
    if dataclasses.is_dataclass(params) and not isinstance(params, type):
        return {type(params).__name__: _json_safe(dataclasses.asdict(params))}
    if isinstance(params, (list, tuple)):
        out: dict = {}
        for p in params:
            out.update(_parameters(p))
        return out
    items = vars(params) if hasattr(params, "__dict__") and not isinstance(params, dict) else dict(params)
    options = {k: _json_safe(v) for k, v in items.items() if not k.startswith("_") and not callable(v)}
    return {"options": options}


def _json_safe(value):
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set)):
        return [_json_safe(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _json_safe(dataclasses.asdict(value))
    if hasattr(value, "item") and getattr(value, "ndim", 1) == 0:
        return value.item()  # a numpy scalar
    return str(value)  # a Path, a CRS, an enum


# -- comparing products ------------------------------------------------------------------------
def content_digest(path) -> str:
    """SHA-256 of what a product holds, leaving out its provenance (the command line and the time).

    Two runs with other output paths or ``--workers`` write different provenance, so their files
    differ byte for byte while holding the same points and features. This digest is what a
    determinism check compares: LAS/LAZ/COPC by header values, VLRs/EVLRs (not curbside's record,
    nor COPC's offsets, which move with the record's length) and point records in file order;
    GeoPackage by CRS, geometries and attributes; JSON without its ``"provenance"`` member; any other
    file by its bytes.
    """
    import hashlib

    path = Path(path)
    name = path.name.lower()
    h = hashlib.sha256()
    if name.endswith((".las", ".laz")):
        _las_content(path, h)
    elif name.endswith(".gpkg"):
        _gpkg_content(path, h)
    elif name.endswith((".json", ".geojson")):
        doc = json.loads(path.read_text(encoding="utf-8"))
        if isinstance(doc, dict):
            doc.pop("provenance", None)
        h.update(json.dumps(doc, sort_keys=True).encode())
    else:
        h.update(path.read_bytes())
    return h.hexdigest()


def _las_content(path: Path, h) -> None:
    import laspy

    with laspy.open(path) as reader:
        header = reader.header
        points = reader.read().points
    h.update(repr((str(header.version), header.point_format.id, header.point_format.num_extra_bytes,
                   header.scales.tolist(), header.offsets.tolist(), header.mins.tolist(), header.maxs.tolist(),
                   header.point_count, header.generating_software, str(header.creation_date))).encode())
    for vlr in list(header.vlrs) + list(header.evlrs or []):
        if vlr.user_id == VLR_USER_ID or vlr.user_id == "copc":  # the record; COPC's byte offsets
            continue
        h.update(f"{vlr.user_id}/{vlr.record_id}".encode())
        h.update(vlr.record_data_bytes())
    h.update(points.array.tobytes())


def _gpkg_content(path: Path, h) -> None:
    import pyogrio
    import pyogrio.raw

    for layer, _ in pyogrio.list_layers(str(path)):
        meta, _, geometry, fields = pyogrio.raw.read(str(path), layer=layer)
        h.update(f"{layer}|{meta['crs']}|{list(meta['fields'])}".encode())
        for wkb in geometry if geometry is not None else []:
            h.update(bytes(wkb) if wkb is not None else b"-")
        for column in fields:
            h.update(repr(column.tolist()).encode())
