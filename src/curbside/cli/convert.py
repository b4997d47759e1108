"""``curbside convert IN OUT [--crs EPSG:...] [--assign-crs EPSG:...] [--las-version V] [--point-format F]``."""
from __future__ import annotations

from .args import add_max_memory, apply_max_memory


def add_parser(sub) -> None:
    parser = sub.add_parser("convert", help="convert between point-cloud formats, optionally reprojecting")
    parser.add_argument("input", help="input file (format from the extension)")
    parser.add_argument("output", help="output file (format from the extension; .copc.laz for COPC)")
    parser.add_argument("--crs", help="reproject to this CRS (e.g. EPSG:7415, compound CRSs included)")
    parser.add_argument("--assign-crs", help="label a file that has no CRS record with this CRS")
    from ..io.las import add_las_options

    add_las_options(parser)
    add_max_memory(parser)
    parser.set_defaults(run=run)


def run(args) -> int:
    from ..io.convert import convert
    from ..io.las import las_output
    from ..io.registry import output_transaction

    apply_max_memory(args)
    # a failed or interrupted run leaves no file or new folder
    with output_transaction(files=[args.output]), las_output(args.las_version, args.point_format):
        report = convert(args.input, args.output, crs=args.crs, assign_crs=args.assign_crs)
    how = "streamed" if report["streamed"] else "in memory"
    print(f"wrote {report['points']} points to {args.output} ({how})")
    return 0
