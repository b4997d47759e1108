"""``curbside convert IN OUT [--format FMT] [--crs EPSG:...] [--assign-crs EPSG:...] [--las-version V] [--point-format F]``.

``IN`` may be ``-``: the file comes on standard input, its format named by ``--format``.
"""
from __future__ import annotations

import contextlib

from .args import add_max_memory, apply_max_memory, emit_summary, input_path


def add_parser(sub) -> None:
    """Add ``curbside convert``'s parser (its options and help) to the subparsers ``sub``."""
    parser = sub.add_parser("convert", help="convert between point-cloud formats, optionally reprojecting")
    parser.add_argument("input", help="input file (format from the extension); - for standard input (with --format)")
    parser.add_argument("output", help="output file (format from the extension; .copc.laz for COPC)")
    parser.add_argument("--format", metavar="FMT",
                        help="the input's format, for standard input or a file without its extension "
                             "(las, laz, copc, ply, pcd, e57, xyz, kitti)")
    parser.add_argument("--crs", help="reproject to this CRS (e.g. EPSG:7415, compound CRSs included)")
    parser.add_argument("--assign-crs", help="label a file that has no CRS record with this CRS")
    from ..io.las import add_las_options

    add_las_options(parser)
    add_max_memory(parser)
    parser.set_defaults(run=run)


def _format_of(path) -> str | None:
    """The format ``path``'s extension says, or None for an extension curbside does not know."""
    from ..errors import InputFileError
    from ..io.registry import detect_format

    try:
        return detect_format(path)
    except InputFileError:
        return None


@contextlib.contextmanager
def _named_for(path, fmt: str | None, typed: str | None):
    """Yield a name for ``path`` whose extension says ``fmt``.

    io.convert takes the input's format from its extension only, so a file of a named format
    (standard input's copy, or a file without its extension) is reached through a symbolic link
    that carries one: the file itself is neither renamed nor copied."""
    import tempfile
    from pathlib import Path

    if fmt is None or _format_of(path) == fmt:
        yield path
        return
    ext = "." + typed.strip().lower().lstrip(".") if typed else ""
    if _format_of(Path("input" + ext)) != fmt:
        from ..io.registry import _FORMATS  # the registry keeps the extensions of each format here

        ext = _FORMATS[fmt][1][0]
    with tempfile.TemporaryDirectory(prefix="curbside-convert-") as folder:
        link = Path(folder) / ("input" + ext)
        link.symlink_to(Path(path).resolve())
        yield link


def run(args) -> int:
    """Run ``curbside convert`` with the parsed ``args``; returns the exit status."""
    from ..io.convert import convert
    from ..io.las import las_output
    from ..io.registry import output_transaction

    apply_max_memory(args)
    with input_path(args.input, args.format) as (path, fmt), _named_for(path, fmt, args.format) as source:
        # a failed or interrupted run leaves no file or new folder
        with output_transaction(files=[args.output]), las_output(args.las_version, args.point_format):
            report = convert(source, args.output, crs=args.crs, assign_crs=args.assign_crs)
    how = "streamed" if report["streamed"] else "in memory"
    emit_summary(args, {"input": args.input, "output": str(args.output), "points": int(report["points"]),
                        "streamed": bool(report["streamed"])},
                 f"wrote {report['points']} points to {args.output} ({how})")
    return 0
