"""``curbside info FILE [--json]``: points, bounds, dimensions, CRS, classes, density."""
from __future__ import annotations


def add_parser(sub) -> None:
    parser = sub.add_parser("info", help="describe a point-cloud file (like pdal info)")
    parser.add_argument("file", help="LAS/LAZ/COPC/PLY/PCD/E57/XYZ/KITTI .bin/pcap/bag")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    parser.set_defaults(run=run)


def run(args) -> int:
    import json

    from ..io.summary import format_summary, summarize

    info = summarize(args.file)
    if args.json:
        info = dict(info)
        if info.get("crs"):
            info["crs"] = {k: v for k, v in info["crs"].items()}
        print(json.dumps(info, indent=2, default=str))
    else:
        print(format_summary(info))
    return 0
