"""``curbside objects``: classify the objects of a scene, build labelled object sets, train models.

    curbside objects SCENE OUT_DIR [--model M]         classified LAZ, inventory CSV, footprints (GeoPackage
                                                       or RFC 7946 GeoJSON), top-view PNG
    curbside objects SCENE... OUT_DIR [--tile M] [--workers N] [--scheduler tcp://HOST:PORT]
                                                       the same on the tile engine: several files, a folder, a
                                                       glob, COPC, files larger than memory; each object once
    curbside objects dataset OUT.npz|OUT.csv [--sim-scenes N] [--kitti SCAN.bin] [--labelled SCENE.laz]
    curbside objects train DATASET MODEL [--method M] [--feature-set paper|extended]
"""
from __future__ import annotations

import argparse
from pathlib import Path

from .args import add_max_memory, apply_max_memory, count, emit_summary, seed

USAGE = """curbside objects SCENE... OUT_DIR [--model MODEL] [--vector-format gpkg|geojson] [--crs EPSG:CODE] [segmentation options]
                                [--tile M] [--buffer M] [--workers N] [--scheduler ADDRESS] [--max-object-size M]
       curbside objects dataset OUT.npz|OUT.csv [--sim-scenes N] [--sim-seed S] [--length M]
                                [--kitti SCAN.bin ...] [--labelled SCENE.laz ...]
       curbside objects train DATASET MODEL [--method METHOD] [--feature-set paper|extended] [--classes default|paper]"""


def add_parser(sub) -> None:
    """Add ``curbside objects``'s parser (its options and help) to the subparsers ``sub``."""
    from ..io.vector import add_vector_options
    from ..objects.segment import SegmentParams
    from ..params import add_arguments

    parser = sub.add_parser(
        "objects", usage=USAGE, help="segment and classify objects (trees, bushes, poles, pedestrians, walls, vehicles)",
        description="Object inventory from street LiDAR (Song et al. raster segmentation + BPNN, and beyond).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("target", metavar="SCENE|dataset|train", help="a point-cloud file, or the word dataset or train")
    parser.add_argument("paths", nargs="*", metavar="PATH",
                        help="[more scenes...] OUT_DIR; or the object-set file; or DATASET MODEL")
    parser.add_argument("--model", default=None, help="classifier file (default: the model shipped with curbside)")
    parser.add_argument("--data-kind", default="auto", choices=["auto", "airborne_tile", "street_frame", "ground_scan"],
                        help="what SCENE is (default: measured from the points); on an airborne tile the producer's "
                             "buildings (class 6) are kept and only the other points are classified")
    add_vector_options(parser)
    parser.add_argument("--crs", metavar="EPSG:CODE",
                        help="CRS of SCENE where its file names none (e.g. a georeferenced scan saved without one): the "
                             "products are placed in it; without a CRS they are sensor-frame metres (frame=sensor)")
    d = parser.add_argument_group("dataset")
    d.add_argument("--sim-scenes", type=count, default=0, help="number of simulated streets to draw objects from")
    d.add_argument("--sim-seed", type=seed, default=0, help="seed of the first simulated street")
    d.add_argument("--length", type=float, default=100.0, help="length of each simulated street, m")
    d.add_argument("--sim-sensor", default="varied", choices=["varied", "street_scan"],
                   help="varied: a multi-beam scanner drawn per seed (default); street_scan: the simulator's own "
                        "mobile-mapping pass (slow)")
    d.add_argument("--no-sweeps", dest="sweeps", action="store_false",
                   help="skip the single KITTI-like sweeps taken every 20 m of each simulated street")
    d.add_argument("--kitti", action="append", default=[], metavar="SCAN.bin",
                   help="SemanticKITTI scan (labels/ beside velodyne/); repeatable")
    d.add_argument("--labelled", action="append", default=[], metavar="SCENE",
                   help="point cloud whose classification column holds curbside truth codes; repeatable")
    d.add_argument("--min-purity", type=float, default=0.5, help="drop objects whose majority class holds less of their points")
    t = parser.add_argument_group("train")
    t.add_argument("--method", default="gradient_boosting",
                   help="bpnn, decision_tree, svm, random_forest or gradient_boosting (default)")
    t.add_argument("--feature-set", default=None, help="paper (5 features) or extended (default for all but bpnn/svm/dt)")
    t.add_argument("--classes", default="default", choices=["default", "paper"],
                   help="default: 5 paper classes + vehicle + other; paper: the paper's 5 classes only")
    t.add_argument("--seed", type=seed, default=0, help="training seed")
    add_max_memory(parser)
    add_arguments(parser, SegmentParams)
    from ..pipeline.object_stage import ObjectTileParams
    from .ground import add_tile_options

    add_tile_options(parser, DEFAULT_TILE)
    add_arguments(parser, ObjectTileParams, only_given=True)  # absent unless given: an untiled run says it is unused
    parser.set_defaults(run=run)


# Street scans hold thousands of points per m2: a smaller tile than the ground's 512 m by default.
DEFAULT_TILE = 128.0
# Memory an untiled objects run holds per point: measured, peak RSS grew 108 bytes a point from 124,668 to
# 497,918 points (SemanticKITTI frames, x y z only); twice that leaves room for a LAS file's other columns.
UNTILED_BYTES_PER_POINT = 250


def run(args) -> int:
    """Run ``curbside objects`` with the parsed ``args``; returns the exit status."""
    from ..errors import ParameterError

    apply_max_memory(args)
    if args.target == "dataset":
        if len(args.paths) != 1:
            raise ParameterError("usage: curbside objects dataset OUT.npz|OUT.csv [sources]")
        from ..io.registry import output_transaction

        with output_transaction(files=[Path(args.paths[0])]):
            return _dataset(args, Path(args.paths[0]))
    if args.target == "train":
        if len(args.paths) != 2:
            raise ParameterError("usage: curbside objects train DATASET MODEL")
        from ..io.registry import output_transaction

        with output_transaction(files=[Path(args.paths[1])]):
            return _train(args, Path(args.paths[0]), Path(args.paths[1]))
    if len(args.paths) < 1:
        raise ParameterError("usage: curbside objects SCENE... OUT_DIR [--model MODEL]")
    from ..io.registry import check_folder_writable, output_folder
    from .ground import tiled_reason

    inputs, out_dir = [args.target] + args.paths[:-1], Path(args.paths[-1])
    if out_dir.exists() and not out_dir.is_dir():
        raise ParameterError(f"{out_dir}: exists and is not a folder; OUT_DIR is the folder for the products")
    check_folder_writable(out_dir)
    reason = tiled_reason(inputs, args, None, UNTILED_BYTES_PER_POINT)
    if reason:
        from .ground import check_tile_options

        check_tile_options(args)  # a typo is one line before anything is read or made
        return _classify_tiled_into(args, inputs, out_dir, reason)
    _max_object_size_untiled(args)
    # the products appear together or not at all; one run at a time into OUT_DIR
    with output_folder(out_dir):
        return _classify(args, Path(args.target), out_dir)


def _max_object_size_untiled(args) -> None:
    """--max-object-size on a scene read whole: checked, and a one-line warning that it has no effect
    (it sizes a tiled run's buffer; a scene read whole sees every object whole)."""
    if not hasattr(args, "max_object_size"):
        return
    import logging

    from ..params import from_args
    from ..pipeline.object_stage import ObjectTileParams

    from_args(ObjectTileParams, args)  # a value out of range is still an error
    logging.getLogger(__name__).warning(
        "--max-object-size %g only sizes a tiled run's buffer; this scene is read whole, so every object is seen whole: "
        "it has no effect here", args.max_object_size)


def _classify_tiled_into(args, inputs, out_dir: Path, reason: str) -> int:
    """_classify_tiled with OUT_DIR made for it: kept on failure when it holds tiles (a re-run resumes from
    them), removed when this run made it and a refusal left no tile in it."""
    import shutil

    from ..errors import CurbsideError
    from ..io.registry import folder_lock

    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        with folder_lock(out_dir):
            return _classify_tiled(args, inputs, out_dir, reason)
    except CurbsideError:
        if created and not any(out_dir.rglob("tile_*.laz")):  # nothing a re-run could resume from
            shutil.rmtree(out_dir, ignore_errors=True)
        raise


def _seg_params(args):
    from ..objects.segment import SegmentParams
    from ..params import from_args

    return from_args(SegmentParams, args)


def _classify(args, scene: Path, out_dir: Path) -> int:
    import time

    from .. import io as cio
    from ..objects.classify import classify_cloud, class_name, keep_buildings, load_model
    from ..objects.inventory import write_products

    if out_dir.exists() and not out_dir.is_dir():
        from ..errors import ParameterError

        raise ParameterError(f"{out_dir}: exists and is not a folder; OUT_DIR is the folder for the products")
    from ..io.registry import check_readable

    check_readable(scene)  # a missing scene is reported before a model is loaded
    model = load_model(args.model)
    cloud = cio.read(scene)
    cloud.check_finite(str(scene))
    _assign_crs(cloud, scene, args.crs)
    stem = scene.name.split(".")[0]
    from ..io.vector import check_placeable, vector_path

    check_placeable(vector_path(out_dir, f"{stem}_objects", args.vector_format), cloud.crs)  # before the work
    from ..datakind import require_metres

    require_metres(cloud, "objects", scene)  # cells, heights and features are metres
    buildings = _airborne_buildings(cloud, scene, args.data_kind)
    t0 = time.perf_counter()
    # the rasters are laid from the scene's corner, as a tiled run lays them (tiles then find the same objects)
    anchor = cloud.xyz[:, :2].min(axis=0) if len(cloud) else None
    if buildings is None:
        result = classify_cloud(cloud, model, _seg_params(args), anchor=anchor)
    else:
        result = keep_buildings(classify_cloud(cloud.subset(~buildings), model, _seg_params(args), anchor=anchor),
                                buildings)
    elapsed = time.perf_counter() - t0
    paths = write_products(cloud, result, out_dir, stem, vector_format=args.vector_format)
    import numpy as np

    counts = dict(zip(*np.unique(result.object_class, return_counts=True))) if result.n_objects else {}
    ranked = sorted(counts.items(), key=lambda kv: -kv[1])
    summary = ", ".join(f"{n} {class_name(c)}" for c, n in ranked) or "none"
    lines = [f"{scene}: {len(cloud):,} points, {result.n_objects} objects ({summary}) in {elapsed:.2f} s"]
    lines += [f"  {kind:8s} {p}" for kind, p in paths.items()]
    emit_summary(args, {"points": len(cloud), "objects": int(result.n_objects),
                        "object_classes": {class_name(c): int(n) for c, n in ranked},
                        "buildings_kept": int(buildings.sum()) if buildings is not None else 0,
                        "seconds": round(elapsed, 3), "products": {k: str(p) for k, p in paths.items()}},
                 "\n".join(lines))
    return 0


def _classify_tiled(args, inputs, out_dir: Path, reason: str) -> int:
    """The scenes tile by tile on the engine (pipeline.vector_run): each object once, merged products."""
    import logging

    from ..errors import ParameterError
    from ..io.vector import check_placeable, vector_path
    from ..objects.classify import load_model
    from ..params import from_args
    from ..pipeline import index_inputs
    from ..pipeline.object_stage import ObjectStage, ObjectTileParams, check_tileable
    from ..pipeline.vector_run import run_vector_tiled
    from .ground import check_tile_for, fitting_tile_size, require_metres_catalog

    if args.crs:
        raise ParameterError(f"--crs labels one scene read whole ({reason} makes this run tiled); label the files "
                             "first (curbside convert IN OUT --assign-crs EPSG:<code>)")
    seg = _seg_params(args)
    check_tileable(seg)
    tile_params = from_args(ObjectTileParams, args)  # its range errors before any input is read
    check_tile_for(ObjectStage(seg, tile_params), args)  # so is a tile out of range
    catalog = index_inputs(inputs)  # headers only: CRSs, overlaps, unreadable files named before any work
    require_metres_catalog(catalog, "objects")
    stem = _stem(inputs)
    check_placeable(vector_path(out_dir, f"{stem}_objects", args.vector_format), catalog.crs)
    load_model(args.model)  # a bad model is reported before the tiles run
    keep = _airborne_buildings_of_first(catalog, args.data_kind)
    stage = ObjectStage(seg, tile_params, args.model, keep)
    workers = args.workers or 1
    tile = args.tile_size or fitting_tile_size(catalog, stage, args.buffer, DEFAULT_TILE, workers, "--max-object-size")
    logging.getLogger(__name__).info("objects on the tile engine (%s)", reason)
    r = run_vector_tiled(inputs, stage, out_dir, stem, tile, args.buffer, workers, args.scheduler,
                         vector_format=args.vector_format)
    lines = [f"{stage.name}: {r.points:,} points, {r.objects} objects ({r.found} found in {r.tiles} tiles of "
             f"{r.tile_size:g} m with a {r.buffer:g} m buffer; {r.done} run, {r.skipped} already done) on {r.executor} "
             f"in {r.seconds.get('total', 0.0):.1f} s"]
    if r.truncated:
        lines.append(f"  {r.truncated} objects reach a tile's buffer edge (larger than --max-object-size "
                     f"{stage.tile_params.max_object_size:g} m): they may differ from an untiled run; raise --max-object-size")
    lines += [f"  FAILED {f.message()}" for f in r.failed]
    lines += [f"  {kind:8s} {p}" for kind, p in r.products.items()]
    classes = _classes_of(r.products.get("csv"))
    emit_summary(args, {"points": r.points, "objects": r.objects, "object_classes": classes, "tiled": reason,
                        "tiles": r.tiles, "tiles_run": r.done, "skipped": r.skipped, "tile_size_m": r.tile_size,
                        "buffer_m": r.buffer, "found_in_tiles": r.found, "truncated": r.truncated,
                        "executor": r.executor, "failed": [f.message() for f in r.failed],
                        "seconds": r.seconds, "products": r.products}, "\n".join(lines))
    return 1 if r.failed else 0


def _stem(inputs) -> str:
    """The products' name: the scene's file name, a folder's name, else 'scene'."""
    if len(inputs) == 1:
        path = Path(inputs[0])
        if path.is_file():
            return path.name.split(".")[0]
        if path.is_dir():
            return path.resolve().name
    return "scene"


def _classes_of(csv) -> dict:
    """Object counts by class from a tiled run's inventory CSV."""
    if not csv:
        return {}
    import csv as _csv

    with open(csv, encoding="utf-8") as fh:
        rows = list(_csv.DictReader(fh))
    counts: dict = {}
    for row in rows:
        counts[row["class"]] = counts.get(row["class"], 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: -kv[1]))


def _airborne_buildings_of_first(catalog, given: str) -> bool:
    """Whether the tiles keep class 6 as buildings: the first file measured (or --data-kind), as an untiled run does."""
    if given not in (None, "auto", "airborne_tile"):
        return False
    import curbside
    from ..params import check_memory

    first = catalog.files[0]
    check_memory(first.point_count * UNTILED_BYTES_PER_POINT, f"--data-kind auto measures {first.path} whole ({first.point_count:,} points)",
                 "give --data-kind")
    return _airborne_buildings(curbside.read(first.path), Path(first.path), given) is not None


def _assign_crs(cloud, scene: Path, given) -> None:
    """Give ``cloud`` the CRS named by ``--crs`` (a file without one); refuse one that contradicts the file's."""
    if not given:
        return
    from ..crs import parse_crs
    from ..errors import CRSError

    crs = parse_crs(given)
    if cloud.crs is not None and not cloud.crs.equals(crs):
        raise CRSError(f"{scene}: its file names {cloud.crs.name}, and --crs names {crs.name}; --crs only labels a scan "
                       "without a CRS: drop --crs, or reproject first (curbside convert IN OUT --crs EPSG:<code>)")
    cloud.crs = crs


def _airborne_buildings(cloud, scene: Path, given: str):
    """None for a street scan; on an airborne tile, the mask of the producer's building points.

    The classifier learnt street objects seen from the side: from above a roof is a wide crown,
    and 7,738 of the 11,992 building points of the AHN tile became tree.  So on an airborne tile
    the producer's buildings (class 6) keep their class and are left out of the segmentation; a
    tile without them is refused (DataKindError) naming why."""
    import logging

    import numpy as np

    from .. import classes
    from ..datakind import AIRBORNE_TILE, DataKindError, resolve

    kind = resolve(cloud, given)
    if kind.kind != AIRBORNE_TILE:
        return None
    codes = cloud.get("classification")
    buildings = np.zeros(len(cloud), bool) if codes is None else np.asarray(codes) == classes.BUILDING
    if not buildings.any():
        raise DataKindError(
            f"{scene}: objects classifies street objects seen from the side, and this is {kind.summary()}; from above "
            "its roofs look like tree crowns and it has no building class (6) to keep: classify its buildings first "
            "(class 6), give a street scan, or --data-kind ground_scan to classify it anyway")
    logging.getLogger(__name__).warning(
        "%s: %s; its %d building points (class 6) keep their class and only the other points are classified "
        "(the classifier learnt street objects seen from the side)", scene, kind.summary(), int(buildings.sum()))
    return buildings


def _dataset(args, out: Path) -> int:
    from .. import io as cio
    from ..errors import ParameterError
    from ..objects import dataset as ds

    params = _seg_params(args)
    sets = []
    if args.sim_scenes:
        seeds = range(args.sim_seed, args.sim_seed + args.sim_scenes)
        sets.append(ds.from_simulation(seeds, args.length, params, args.min_purity, progress=True,
                                       sweeps=args.sweeps, sensor=args.sim_sensor))
    for scan in args.kitti:
        sets.append(ds.from_semantickitti(scan, None, params, args.min_purity))
    for path in args.labelled:
        cloud = cio.read(path)
        sets.append(ds.objects_from_cloud(cloud.xyz, cloud["classification"], params, Path(path).stem, args.min_purity))
    if not sets:
        raise ParameterError("no sources: give --sim-scenes N, --kitti SCAN.bin or --labelled SCENE")
    data = ds.ObjectDataset.concat(sets)
    data.save(out)
    counts = ", ".join(f"{n} {ds._class_name(c)}" for c, n in sorted(data.class_counts().items()))
    emit_summary(args, {"dataset": str(out), "objects": len(data), "features": len(data.feature_names),
                        "class_counts": {ds._class_name(c): int(n) for c, n in sorted(data.class_counts().items())}},
                 f"{out}: {len(data)} objects ({counts}), {len(data.feature_names)} features")
    return 0


def _train(args, dataset_path: Path, model_path: Path) -> int:
    import numpy as np

    from ..errors import DataError
    from ..evaluation.objects import accuracy_table, stratified_split
    from ..objects.classify import DEFAULT_CLASSES, PAPER_CLASSES, ObjectClassifier, save_model
    from ..objects.dataset import ObjectDataset

    data = ObjectDataset.load(dataset_path)
    keep_classes = PAPER_CLASSES if args.classes == "paper" else DEFAULT_CLASSES
    data = data.subset(np.isin(data.y, keep_classes))
    if len(data) < 10:
        raise DataError(f"{dataset_path}: only {len(data)} objects of the {args.classes} classes; need at least 10")
    fset = args.feature_set or ("paper" if args.method in ("bpnn", "decision_tree", "svm") else "extended")
    # Hold out a fifth to report an honest accuracy, then train on everything.
    counts = np.bincount(np.unique(data.y, return_inverse=True)[1])
    if counts.min() >= 2 and len(data) >= 25:
        train, test = stratified_split(data.y, max(len(np.unique(data.y)), len(data) // 5), args.seed)
        probe = ObjectClassifier(args.method, fset, random_state=args.seed).fit(data.matrix(fset)[train], data.y[train])
        acc = accuracy_table(data.y[test], probe.predict(data.matrix(fset)[test]), keep_classes)
        emit_summary(args, {"held_out": {"objects": len(test), "accuracy": float(acc["overall"]),
                                         "per_class": {k: float(v) for k, v in acc["per_class"].items() if v == v}}},
                     f"held-out accuracy {100 * acc['overall']:.1f}% on {len(test)} objects: "
                     + ", ".join(f"{k} {100 * v:.0f}%" for k, v in acc["per_class"].items() if v == v))
    model = ObjectClassifier(args.method, fset, random_state=args.seed).fit(data.matrix(fset), data.y)
    save_model(model, model_path, description=f"{args.method} on {fset} features from {dataset_path.name}, {len(data)} objects")
    emit_summary(args, {"model": str(model_path), "method": args.method, "feature_set": fset,
                        "features": len(model.feature_names_), "objects": len(data),
                        "classes": [str(c) for c in model.classes_]},
                 f"{model_path}: {args.method} on {len(model.feature_names_)} {fset} features, {len(data)} objects, "
                 f"classes {', '.join(str(c) for c in model.classes_)}")
    return 0
