"""``curbside report DIR [-o report.html] [--title T]``: an offline, interactive HTML page of a run's products.

DIR is a folder a command wrote (or one of its output files): its clouds get a 3D view, its clouds
and vector layers top-view maps (one per frame), its JSON metrics, CSV tables and pictures a place,
and every product a link. The page works with no network (plotly.js is inlined).
"""
from __future__ import annotations


def add_parser(sub) -> None:
    """Add ``curbside report``'s parser (its options and help) to the subparsers ``sub``."""
    from .. import params
    from ..report.page import ReportLimits

    parser = sub.add_parser("report", help="write an interactive offline HTML report of a folder's products",
                            description=__doc__.split("\n\n", 1)[1].strip())
    parser.add_argument("folder", metavar="DIR", help="a folder a curbside command wrote, or one of its outputs")
    parser.add_argument("-o", "--output", metavar="HTML", help="the page to write (default DIR/report.html)")
    parser.add_argument("--title", help="the page's title (default: 'curbside report: <folder name>')")
    params.add_arguments(parser, ReportLimits)
    parser.set_defaults(run=run)


def run(args) -> int:
    """Run ``curbside report`` with the parsed ``args``; returns the exit status."""
    from pathlib import Path

    from .. import params
    from ..errors import ParameterError
    from ..report import build_report
    from .args import emit_summary
    from ..report.page import ReportLimits

    limits = params.from_args(ReportLimits, args)
    if args.output and not str(args.output).lower().endswith((".html", ".htm")):
        raise ParameterError(f"-o {args.output}: the report is an HTML page; name a .html file")
    if args.output and Path(args.output).is_dir():
        raise ParameterError(f"-o {args.output} is a folder; name the .html file to write")
    page = build_report(args.folder, args.title, limits, output=args.output)
    size = page.stat().st_size
    emit_summary(args, {"report_html": str(page), "bytes": size}, f"report: {page} ({size / 1e6:.1f} MB)")
    return 0
