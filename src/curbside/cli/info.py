"""``curbside info FILE... [--json] [--format FMT]``: points, bounds, dimensions, CRS, classes, density.

Several files and glob patterns (``'tiles/*.laz'``, expanded here when the shell did not) are
described one after the other; ``-`` reads the file from standard input, named by ``--format``.
"""
from __future__ import annotations

from .args import emit_summary, input_path


def add_parser(sub) -> None:
    """Add ``curbside info``'s parser (its options and help) to the subparsers ``sub``."""
    parser = sub.add_parser("info", help="describe point-cloud files (like pdal info)",
                            description="Describe point-cloud files: points, bounds, dimensions, CRS, classes, "
                                        "density. With --json, one JSON object on stdout.")
    parser.add_argument("files", nargs="+", metavar="FILE",
                        help="LAS/LAZ/COPC/PLY/PCD/E57/XYZ/KITTI .bin/pcap/bag; a glob pattern ('tiles/*.laz'); "
                             "- for standard input (with --format)")
    parser.add_argument("--format", metavar="FMT",
                        help="the files' format, for standard input or a file without its extension "
                             "(las, laz, copc, ply, pcd, e57, xyz, kitti, pcap)")
    parser.set_defaults(run=run)


def expand_inputs(names: list[str]) -> list[str]:
    """The files named, with glob patterns expanded (sorted); a pattern matching nothing is an error."""
    import glob
    from pathlib import Path

    from ..errors import InputFileError

    files: list[str] = []
    for name in names:
        if name != "-" and glob.has_magic(name) and not Path(name).exists():
            matches = sorted(glob.glob(name, recursive=True))
            if not matches:
                raise InputFileError(f"{name}: no file matches this pattern; check the folder and the extension")
            files += matches
        else:
            files.append(name)
    return files


def run(args) -> int:
    """Run ``curbside info`` with the parsed ``args``; returns the exit status."""
    import sys

    from ..errors import CurbsideError
    from ..io.summary import format_summary, summarize

    files = expand_inputs(args.files)
    infos, errors = [], []
    for name in files:
        try:
            with input_path(name, args.format) as (path, fmt):
                info = summarize(path, format=fmt)
            info["file"] = name  # "-" for standard input, not the temporary copy
        except CurbsideError as exc:
            if len(files) == 1:
                raise
            print(f"curbside info: error: {exc}", file=sys.stderr)  # the other files are still described
            errors.append({"file": name, "error": str(exc)})
            continue
        infos.append(info)
        emit_summary(args, {}, ("\n" if len(infos) > 1 else "") + format_summary(info))
    if len(files) == 1:
        emit_summary(args, infos[0])
    else:
        emit_summary(args, {"files": infos, **({"errors": errors} if errors else {})})
    return 2 if errors else 0
