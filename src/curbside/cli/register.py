"""``curbside register SCAN OUT --control GCP.csv [--crs EPSG:7415]``.

Registers a phone scan (local frame, drifting IMU) to GNSS control points on its road markings
(seed paper 002, section 3.5): marking corners are extracted from the RGB, matched to the control
points without known correspondences (RANSAC), refined by ICP, and the drift is fitted in time
to the control points and the overlap between passes. OUT holds every point of SCAN, in order, in
the control points' CRS; OUT's stem + ``_registration.json`` / ``_registration.png`` hold the
residuals per control point (fit and leave-one-out) and the fitted transform and drift.
"""
from __future__ import annotations

from .args import emit_summary


def add_parser(sub) -> None:
    """Add ``curbside register``'s parser (its options and help) to the subparsers ``sub``."""
    from .. import params
    from ..registration.params import RegistrationParams

    parser = sub.add_parser("register", help="register a local scan to GNSS control points on its road markings",
                            description=__doc__.split("\n\n", 1)[1])
    parser.add_argument("scan", metavar="SCAN", help="scan in its local frame (LAS/LAZ/PLY/E57 with RGB and gps_time)")
    parser.add_argument("output", metavar="OUT", help="registered scan (LAS/LAZ/COPC keep the CRS)")
    parser.add_argument("--control", metavar="GCP.csv", required=True, help="GNSS control points: CSV with a header id,x,y,z")
    parser.add_argument("--crs", default="EPSG:7415", help="CRS of the control points and of OUT (default EPSG:7415, RD New + NAP)")
    parser.add_argument("--control-columns", metavar="X,Y,Z", default="x,y,z",
                        help="coordinate columns of GCP.csv (default x,y,z; gnss_x,gnss_y,gnss_z reads a simulator's GNSS)")
    params.add_arguments(parser, RegistrationParams)
    parser.set_defaults(run=run)


def report_paths(output):
    """(json, png) beside OUT: OUT's stem (without .copc) + ``_registration``."""
    from pathlib import Path

    out = Path(output)
    stem = out.name[: -len(".copc.laz")] if out.name.lower().endswith(".copc.laz") else out.stem
    return out.with_name(stem + "_registration.json"), out.with_name(stem + "_registration.png")


def run(args) -> int:
    """Run ``curbside register`` with the parsed ``args``; returns the exit status."""
    from pathlib import Path

    import curbside
    from .. import params
    from ..errors import ParameterError
    from ..io.registry import check_writable, output_transaction
    from ..registration import plot_residuals, read_control_points, register_scan
    from ..registration.params import RegistrationParams

    p = params.from_args(RegistrationParams, args)
    columns = tuple(c.strip().lower() for c in args.control_columns.split(","))
    if len(columns) != 3:
        raise ParameterError(f"--control-columns {args.control_columns!r}: name three columns, e.g. x,y,z")
    src, dst = Path(args.scan), Path(args.output)
    json_path, png_path = report_paths(dst)
    for path in (dst, json_path, png_path):
        check_writable(path, inputs=[src, args.control])
    control = read_control_points(args.control, crs=args.crs, columns=columns)
    cloud = curbside.read(src)
    registration = register_scan(cloud, control, p)
    out = registration.apply_cloud(cloud)
    with output_transaction(files=[dst, json_path, png_path]):
        curbside.write(out, dst)
        registration.save(json_path)
        plot_residuals(registration, control, png_path)
    s = registration.summary()
    drift = "drift corrected" if registration.drift is not None else "rigid (no gps_time)"
    emit_summary(args, {"points": len(out), "crs": registration.crs.name, "drift_corrected": registration.drift is not None,
                        **s, "output": str(dst), "report": str(json_path), "residuals_png": str(png_path)},
                 f"registered {len(out):,} points to {registration.crs.name} ({drift}); {s['matched']} of {s['control_points']} "
          f"control points on a marking corner: RMSE 3D {s['rmse_3d_m']:.3f} m, leave-one-out {s['loo_rmse_3d_m']:.3f} m "
                 f"(rigid alone {s['rigid_loo_rmse_3d_m']:.3f} m); wrote {dst}, {json_path.name}, {png_path.name}")
    return 0
