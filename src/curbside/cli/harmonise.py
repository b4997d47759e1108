"""``curbside harmonise SCAN NATIONAL... --out DIR [--control GCP.csv] [--weights recency=0.4,rgb=0.2,resolution=0.2,metadata=0.2] [--national-date YYYY-MM-DD]``.

Seed paper 002 end to end: road markings from the scan's RGB, registration to the GNSS control
points with the IMU drift corrected (with --control; without it SCAN must already be in the
national CRS), voxel harmonisation with the national tiles, the DTM. DIR gets
harmonised.copc.laz (CRS; provenance as extra dimensions source_id, harmonise_decision,
source_index), dtm.tif, markings.gpkg (--vector-format geojson: RFC 7946 markings.geojson),
report.json and the pictures (plane deviation, cross-profiles, residual vectors).
"""
from __future__ import annotations

from .args import emit_summary


def add_parser(sub) -> None:
    """Add ``curbside harmonise``'s parser (its options and help) to the subparsers ``sub``."""
    from .. import params
    from ..harmonise.params import HarmoniseParams  # the light module: no numba at parser build
    from ..io.vector import add_vector_options

    parser = sub.add_parser("harmonise", help="register a phone scan and harmonise it with national ALS tiles (COPC + DTM)",
                            description=__doc__.split("\n\n", 1)[1])
    parser.add_argument("scan", metavar="SCAN", help="the scan (LAS/LAZ/PLY/E57 ...), local frame with --control")
    parser.add_argument("nationals", metavar="NATIONAL", nargs="+", help="national ALS tile(s) (LAS/LAZ/COPC)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--control", metavar="GCP.csv", help="GNSS control points (CSV id,x,y,z) on marking corners")
    parser.add_argument("--crs", default="EPSG:7415",
                        help="CRS of the control points and of national tiles that name none (default EPSG:7415)")
    parser.add_argument("--weights", default="recency=0.4,rgb=0.2,resolution=0.2,metadata=0.2",
                        help="criterion weights of the voxel vote, summing to 1 (default recency=0.4,rgb=0.2,"
                             "resolution=0.2,metadata=0.2)")
    parser.add_argument("--national-date", action="append", metavar="YYYY-MM-DD", default=[],
                        help="acquisition date of a national tile whose file carries none (once for all tiles, "
                             "or once per tile in order)")
    parser.add_argument("--scan-date", metavar="YYYY-MM-DD", help="acquisition date of the scan if its file carries none")
    parser.add_argument("--dtm-resolution", type=float, default=0.5, help="DTM pixel size, m (default 0.5)")
    parser.add_argument("--fit-points", type=int, default=6_000_000,
                        help="scan points sampled for the markings and the registration fit (default 6000000)")
    parser.add_argument("--no-pictures", action="store_true", help="skip the PNG pictures")
    add_vector_options(parser)
    params.add_arguments(parser, HarmoniseParams)
    parser.set_defaults(run=run)


def run(args) -> int:
    """Run ``curbside harmonise`` with the parsed ``args``; returns the exit status."""
    from pathlib import Path

    from .. import params
    from ..crs import parse_crs
    from ..errors import InputFileError, ParameterError
    from ..harmonise.params import DTMParams, HarmoniseParams
    from ..harmonise.pipeline import FileInputs
    from ..harmonise.products import run_harmonise
    from ..harmonise.score import parse_weights
    from ..harmonise.sources import parse_date
    from ..io.registry import check_readable

    weights = parse_weights(args.weights)
    harm_params = params.from_args(HarmoniseParams, args)
    dtm_params = DTMParams(resolution=args.dtm_resolution) if args.dtm_resolution > 0 else None
    if dtm_params is None:
        raise ParameterError(f"--dtm-resolution {args.dtm_resolution}: must be a positive pixel size in metres")
    dates = [parse_date(d, "--national-date").isoformat() for d in args.national_date]
    if len(dates) not in (0, 1, len(args.nationals)):
        raise ParameterError(f"--national-date given {len(dates)} times for {len(args.nationals)} tiles: give it once "
                             "(every tile) or once per tile")
    scan = check_readable(args.scan)
    nationals = [check_readable(p) for p in args.nationals]
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputFileError(f"--out {out}: is a file; give a folder")
    if args.control:
        check_readable(args.control)
    inputs = FileInputs(scan, nationals, dates, args.scan_date, parse_crs(args.crs))
    report = run_harmonise(inputs, out, control=args.control, weights=weights, params=harm_params,
                           dtm_params=dtm_params, fit_points=args.fit_points, pictures=not args.no_pictures,
                           vector_format=args.vector_format)
    pts = report["points"]
    kept = sum(v["kept"] for v in pts.values())
    vox = report["voxels"]
    lines = [f"harmonised {kept:,} points ({pts['0']['kept']:,} of {pts['0']['points']:,} scan points kept); "
             f"{vox['contested']:,} of {vox['national_voxels']:,} national voxels contested, weights {report['weights']}"]
    if "registration" in report:
        s = report["registration"]["summary"]
        loo = s.get("loo_rmse_3d_m")
        lines.append(f"registration: {s['matched']} of {s['control_points']} control points, RMSE 3D {s['rmse_3d_m']:.3f} m"
                     + (f", leave-one-out {loo:.3f} m" if loo is not None else ""))
    c2c = report.get("quality", {}).get("c2c_to_national", {})
    if "mean" in c2c:
        lines.append(f"cloud-to-cloud to the national points: mean {c2c['mean']:.3f} m over {c2c['points']:,} sampled points")
    lines.append(f"wrote {out}/: " + ", ".join(Path(p).name for p in report["outputs"].values() if p))
    emit_summary(args, {"points_kept": kept, "points": pts, "voxels": vox, "weights": report["weights"],
                        "registration": report.get("registration", {}).get("summary"), "c2c_to_national": c2c or None,
                        "files": report["outputs"]}, "\n".join(lines))
    return 0
