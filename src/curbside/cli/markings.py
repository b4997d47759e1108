"""``curbside markings SCAN OUT.geojson``: road-marking rectangles in SCAN's frame with a status.

Each polygon carries ``status`` (accepted, rejected, missing), ``kind`` (dash, solid, other),
``length``, ``width``, ``heading_deg`` and ``source`` (rgb or intensity).  The marking parameters
come from :class:`curbside.markings.MarkingParams` (``--standard``, ``--min-contrast`` ...).
"""
from __future__ import annotations

from .args import emit_summary


def add_parser(sub) -> None:
    """Add ``curbside markings``'s parser (its options and help) to the subparsers ``sub``.

    Parameters
    ----------
    sub : argparse subparsers action
        ``curbside``'s subcommands.
    """
    from .. import params
    from ..markings.params import MarkingParams

    parser = sub.add_parser(
        "markings", help="road markings from RGB (or LiDAR intensity) as GeoJSON rectangles",
        description="Extract road markings (seed paper 002): top-down raster at 0.02 m, white pixels against the "
                    "local background, one best-fit rectangle per marking, and the dash pattern check. OUT gets a "
                    "polygon per marking in SCAN's frame with status accepted, rejected or missing.")
    parser.add_argument("input", metavar="SCAN", help="point cloud with RGB or intensity (LAS/LAZ/PLY/E57 ...)")
    parser.add_argument("output", metavar="OUT", help="GeoJSON file to write")
    params.add_arguments(parser, MarkingParams)
    parser.set_defaults(run=run)


def run(args) -> int:
    """Run ``curbside markings`` with the parsed ``args``.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (input, output and the MarkingParams options).

    Returns
    -------
    int
        Exit status (0; a DataError where no marking is accepted, before anything is written).
    """
    from pathlib import Path

    import curbside
    from .. import params
    from ..errors import DataError
    from ..io.registry import check_writable
    from ..markings import extract_markings, write_geojson
    from ..markings.params import MarkingParams

    p = params.from_args(MarkingParams, args)
    src, dst = Path(args.input), Path(args.output)
    check_writable(dst, inputs=[src])
    cloud = curbside.read(src)
    if len(cloud) == 0:
        raise DataError(f"{src}: the scan holds no points")
    result = extract_markings(cloud, p)
    if not result.accepted:
        found = len(result.markings)
        raise DataError(f"no markings found in {src}: {found} white patch{'es' if found != 1 else ''} but none shaped "
                        f"like a {p.standard} marking (try --standard, --min-contrast or --source)"
                        if found else f"no markings found in {src}: nothing on the road is brighter than "
                        f"{p.min_contrast:g} x its surroundings ({result.source})")
    write_geojson(result, dst)
    emit_summary(args, {"source": result.source, "standard": result.standard,
                        **{status: len(result.by_status(status)) for status in ("accepted", "rejected", "missing")},
                        "seconds": round(float(result.timings["total"]), 3), "output": str(dst)},
                 f"{result.summary()} in {result.timings['total']:.1f} s; wrote {dst}")
    return 0
