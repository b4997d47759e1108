"""``curbside pipeline run PIPELINE.json|yaml [--dry-run]`` and ``curbside pipeline show PIPELINE``.

A pipeline chains stages PDAL-style (``["in/*.laz", {"type": "ground.smrf"}, "out.laz"]``) and runs
them tile by tile with buffers, on a local process pool (``--workers N``) or a Dask cluster
(``--scheduler tcp://HOST:PORT`` or DASK_SCHEDULER_ADDRESS).  The whole pipeline is checked
(stages, options, inputs' headers, CRSs, overlaps, buffer) before a point is read; a re-run skips
the tiles already done.
"""
from __future__ import annotations

from .args import workers as _workers


def add_parser(sub) -> None:
    """Add ``curbside pipeline``'s parser and its ``run``/``show`` actions to the subparsers ``sub``."""
    parser = sub.add_parser("pipeline", help="run stages tile by tile over many files (local pool or Dask)",
                            description="Pipelines of stages over tiles with buffers; see 'pipeline show' for what one does.")
    actions = parser.add_subparsers(dest="pipeline_action", metavar="ACTION")
    run_p = actions.add_parser("run", help="run a pipeline file (JSON or YAML)",
                               description="Run a pipeline: inputs, stages and output PDAL-style; tiles with buffers.")
    run_p.add_argument("pipeline", metavar="PIPELINE", help="pipeline file (.json, .yaml or .yml)")
    run_p.add_argument("--dry-run", action="store_true", help="check everything and print the plan; read and write nothing")
    _add_run_options(run_p)
    run_p.set_defaults(run=run)
    show_p = actions.add_parser("show", help="print what a pipeline would do (stages, options, tiles)",
                                description="Validate a pipeline and print its inputs, stages, tiles and output.")
    show_p.add_argument("pipeline", metavar="PIPELINE", help="pipeline file (.json, .yaml or .yml)")
    _add_run_options(show_p)
    show_p.set_defaults(run=show)
    parser.set_defaults(run=lambda args: (parser.print_help(), 2)[1])


def _add_run_options(parser) -> None:
    parser.add_argument("--workers", type=_workers, help="local worker processes (overrides the file's; default 1)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="Dask scheduler, tcp://HOST:PORT (default: DASK_SCHEDULER_ADDRESS, else the local pool)")
    parser.add_argument("--tile-size", type=float, metavar="M", help="tile side, m (overrides the file's; default 512)")
    parser.add_argument("--buffer", type=float, metavar="M", help="tile buffer, m (default: what the stages declare)")


def _spec(args):
    import dataclasses

    from ..pipeline.spec import load_pipeline

    from ..pipeline.tiles import check_buffer, check_tile_size

    spec = load_pipeline(args.pipeline)
    changes = {k: getattr(args, k) for k in ("workers", "scheduler", "tile_size", "buffer") if getattr(args, k, None) is not None}
    if "tile_size" in changes:  # the command line's values are checked as the file's are
        check_tile_size(changes["tile_size"], spec.stages.grid_align(), "--tile-size", spec.stages.name)
    if "buffer" in changes:
        check_buffer(changes["buffer"])
    return dataclasses.replace(spec, **changes) if changes else spec


def _plan(spec):
    from ..pipeline.run import plan_run
    from ..pipeline.spec import product_of, vector_target

    target = vector_target(spec)
    if target is not None:  # laid out as run_vector_tiled lays it: the tiles beside the product
        stage, folder, stem, _ = target
        catalog, plan, _, _ = plan_run(spec.inputs, stage, folder / f"{stem}_{product_of(stage)}.tiles",
                                       spec.tile_size, spec.buffer)
        return catalog, plan
    catalog, plan, _, _ = plan_run(spec.inputs, spec.stages, spec.output, spec.tile_size, spec.buffer)
    return catalog, plan


def _run_vector(args, spec, target) -> int:
    """A pipeline whose output is a .gpkg/.geojson: its one vector stage's features, merged."""
    from ..pipeline.spec import product_of
    from ..pipeline.vector_run import run_vector_tiled
    from .args import emit_summary

    stage, folder, stem, fmt = target
    r = run_vector_tiled(spec.inputs, stage, folder, stem, spec.tile_size, spec.buffer, spec.workers, spec.scheduler,
                         vector_format=fmt)
    lines = [f"{stage.name}: {r.points:,} points, {r.objects} {product_of(stage)} ({r.found} found in {r.tiles} tiles; "
             f"{r.done} run, {r.skipped} already done) on {r.executor} in {r.seconds.get('total', 0.0):.1f} s"]
    lines += [f"  FAILED {f.message()}" for f in r.failed]
    lines += [f"  {kind:8s} {p}" for kind, p in r.products.items()]
    emit_summary(args, {"points": r.points, "features": r.objects, "tiles": r.tiles, "tiles_run": r.done,
                        "skipped": r.skipped, "found_in_tiles": r.found, "truncated": r.truncated,
                        "failed": [f.message() for f in r.failed], "seconds": r.seconds, "executor": r.executor,
                        "products": r.products}, "\n".join(lines))
    return 1 if r.failed else 0


def show(args) -> int:
    """Run ``curbside pipeline show``: print the pipeline's stages and tile plan; returns 0."""
    from ..pipeline.spec import describe

    spec = _spec(args)
    catalog, plan = _plan(spec)
    print("\n".join(describe(spec, plan, catalog)))
    return 0


def run(args) -> int:
    """Run ``curbside pipeline run`` (or its ``--dry-run`` plan) with the parsed ``args``; returns the exit status."""
    from ..pipeline.run import run_tiled
    from ..pipeline.spec import describe, vector_target
    from .args import emit_summary

    spec = _spec(args)
    catalog, plan = _plan(spec)
    if args.dry_run:
        print("\n".join(describe(spec, plan, catalog)))
        print("dry run: nothing read or written")
        return 0
    target = vector_target(spec)
    if target is not None:
        return _run_vector(args, spec, target)
    report = run_tiled(spec.inputs, spec.stages, spec.output, spec.tile_size, spec.buffer, spec.workers, spec.scheduler)
    total = report.seconds.get("total", 0.0)
    lines = [f"{spec.stages.name}: {report.points:,} points in {report.tiles} tiles ({report.done} run, {report.skipped} "
             f"already done) on {report.executor} in {total:.1f} s ({report.points / max(total, 1e-9) / 1e6:.2f} M points/s)"]
    lines += [f"  FAILED {f.message()}" for f in report.failed]
    lines.append(f"wrote {report.outputs[0] if len(report.outputs) == 1 else f'{len(report.outputs)} tiles to {spec.output}'}")
    emit_summary(args, {"points": report.points, "tiles": report.tiles, "tiles_run": report.done, "skipped": report.skipped,
                        "failed": [f.message() for f in report.failed], "seconds": report.seconds,
                        "classes": report.classes, "executor": report.executor}, "\n".join(lines))
    return 1 if report.failed else 0
