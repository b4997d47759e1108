"""``curbside dtm IN OUT.tif [--resolution 0.5] [--ground-classes 2,11,64,65,66] [--crs EPSG:7415]``.

A DTM GeoTIFF (Cloud Optimized: tiled, DEFLATE, overviews; float32, nodata -9999, the CRS) from
the ground points of IN, streamed chunk by chunk: each pixel a least-squares plane through its
ground points (through its 3 x 3 neighbourhood where they are few), small gaps filled.
"""
from __future__ import annotations

from .args import emit_summary


def add_parser(sub) -> None:
    """Add ``curbside dtm``'s parser (its options and help) to the subparsers ``sub``."""
    from .. import params
    from ..harmonise.params import DTMParams  # the light module: no numba at parser build

    parser = sub.add_parser("dtm", help="a DTM GeoTIFF (COG) from a cloud's ground points",
                            description=__doc__.split("\n\n", 1)[1])
    parser.add_argument("input", metavar="IN", help="classified point cloud (ground: class 2, or the --ground-classes)")
    parser.add_argument("output", metavar="OUT", help="output GeoTIFF (.tif)")
    parser.add_argument("--crs", help="CRS of IN where its file names none (e.g. EPSG:7415 for an AHN tile)")
    params.add_arguments(parser, DTMParams)
    parser.set_defaults(run=run)


def run(args) -> int:
    """Run ``curbside dtm`` with the parsed ``args``; returns the exit status."""
    from pathlib import Path

    import curbside
    from .. import params
    from ..crs import parse_crs
    from ..errors import CRSError, DataError, ParameterError
    from ..harmonise.dtm import DTMBuilder, ground_mask, write_geotiff
    from ..harmonise.params import DTMParams
    from ..io.registry import check_readable, check_writable

    dtm_params = params.from_args(DTMParams, args)
    src, dst = Path(args.input), Path(args.output)
    if dst.suffix.lower() not in (".tif", ".tiff"):
        raise ParameterError(f"{dst}: the DTM is a GeoTIFF; name it .tif")
    check_readable(src)
    check_writable(dst, inputs=[src])
    crs_given = parse_crs(args.crs) if args.crs else None
    builder, points, crs = DTMBuilder(dtm_params), 0, None
    for chunk in curbside.iter_chunks(src, 2_000_000):
        points += len(chunk)
        if crs is None:
            crs = chunk.crs if chunk.crs is not None else crs_given
        builder.add(chunk.xyz[ground_mask(chunk, dtm_params)])
    if points == 0:
        raise DataError(f"{src} has no points")
    if builder.points == 0:
        raise DataError(f"{src}: none of its {points} points has a ground class ({dtm_params.ground_classes}); "
                        "run `curbside ground IN OUT` first, or name the classes with --ground-classes")
    if crs is None:
        raise CRSError(f"{src} names no CRS; give it with --crs (e.g. EPSG:7415 for RD New + NAP)")
    if crs.is_geographic:
        raise CRSError(f"{src} is in {crs.name} (degrees); a DTM needs a projected CRS in metres: reproject first "
                       "(curbside convert IN OUT --crs EPSG:...)")
    builder.crs = crs
    raster = builder.finish()
    write_geotiff(raster, dst)
    ny, nx = raster.shape
    filled = int(raster.valid().sum())
    emit_summary(args, {"ground_points": int(builder.points), "points": int(points), "width": int(nx), "height": int(ny),
                        "resolution_m": float(raster.resolution), "filled_pixels": filled, "crs": crs.name,
                        "output": str(dst)},
                 f"{builder.points:,} ground points of {points:,} -> {nx} x {ny} pixels at {raster.resolution:g} m "
                 f"({filled:,} with a height), {crs.name}; wrote {dst}")
    return 0
