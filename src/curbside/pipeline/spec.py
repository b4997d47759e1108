"""Pipeline files (JSON or YAML), PDAL-style: readers and writers inferred from file names.

    ["tiles/*.laz", {"type": "ground.smrf", "slope": 0.1}, "ground.laz"]

or, with the run's tiling::

    {"pipeline": ["tiles/", {"type": "filters.csf", "cloth_resolution": 1.0}, "out/"],
     "tile_size": 512, "buffer": null, "workers": 2, "scheduler": null}

* strings before the first stage are inputs (files, folders, globs; ``.las``/``.laz``/``.copc.laz``),
  or ``{"type": "readers.las", "filename": ...}``;
* the string after the last stage is the output (a ``.las``/``.laz`` file: merged; a ``.gpkg`` or
  ``.geojson``: the features of one vector stage, ``objects.segment`` or ``markings.extract``,
  merged across tile borders; anything else: a folder of tiles), or ``{"type": "writers.las", "filename": ...}``;
* a stage is ``{"type": NAME, OPTION: VALUE ...}``; its options are the fields of its parameter
  dataclass (``curbside pipeline show`` lists them), checked before anything runs.

Relative paths are taken relative to the pipeline file's folder, as PDAL does.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputFileError, ParameterError
from .stages import ALIASES, STAGES, VECTOR_SUFFIXES, StageChain, make_stage

RUN_KEYS = {"pipeline", "tile_size", "buffer", "workers", "scheduler"}
READERS = {"readers.las", "readers.copc", "readers.laz"}
WRITERS = {"writers.las", "writers.copc", "writers.laz"}


@dataclass(frozen=True)
class PipelineSpec:
    """A validated pipeline: inputs, the stage chain, the output and the run's tiling."""

    source: str
    inputs: tuple[str, ...]
    stages: StageChain
    output: str
    tile_size: float
    buffer: float | None
    workers: int
    scheduler: str | None


def load_pipeline(path) -> PipelineSpec:
    """Read and validate a pipeline file (.json, .yaml or .yml)."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: no such pipeline file")
    text = path.read_text(encoding="utf-8")
    try:
        if path.suffix.lower() in (".yaml", ".yml"):
            import yaml

            doc = yaml.safe_load(text)
        elif path.suffix.lower() == ".json":
            doc = json.loads(text)
        else:
            raise InputFileError(f"{path}: a pipeline file ends in .json, .yaml or .yml")
    except (ValueError, ImportError) as exc:
        raise InputFileError(f"{path}: not a readable pipeline ({type(exc).__name__}: {' '.join(str(exc).split())})") from None
    except Exception as exc:  # yaml.YAMLError and its kin
        if type(exc).__module__.startswith("yaml"):
            raise InputFileError(f"{path}: not valid YAML ({' '.join(str(exc).split())})") from None
        raise
    return parse_pipeline(doc, base=path.parent, source=str(path))


def _resolve(name: str, base: Path) -> str:
    p = Path(name).expanduser()
    return str(p if p.is_absolute() else base / p)


def _filename(item: dict, where: str) -> str:
    if "filename" not in item:
        raise ParameterError(f"{where}: {item['type']} needs a 'filename'")
    extra = sorted(set(item) - {"type", "filename"})
    if extra:
        raise ParameterError(f"{where}: {item['type']} has no option {extra[0]!r} (only 'filename')")
    return str(item["filename"])


def parse_pipeline(doc, base=".", source: str = "<pipeline>") -> PipelineSpec:
    """Validate a pipeline document (a list, or a dict with ``pipeline``); ParameterError naming what is wrong."""
    base = Path(base)
    run = {}
    if isinstance(doc, dict):
        unknown = sorted(set(doc) - RUN_KEYS)
        if unknown:
            raise ParameterError(f"{source}: unknown key {unknown[0]!r}; a pipeline has {', '.join(sorted(RUN_KEYS))}")
        run, doc = doc, doc.get("pipeline")
    if not isinstance(doc, list) or not doc:
        raise ParameterError(f"{source}: a pipeline is a non-empty list of file names and stages")
    inputs, stages, outputs = [], [], []
    for k, item in enumerate(doc):
        where = f"{source}, item {k + 1}"
        if isinstance(item, str):
            (outputs if stages else inputs).append(item)
            continue
        if not isinstance(item, dict) or "type" not in item:
            raise ParameterError(f"{where}: expected a file name or a stage {{'type': ...}}; got {item!r}")
        kind = str(item["type"])
        if kind in READERS:
            inputs.append(_filename(item, where))
        elif kind in WRITERS:
            outputs.append(_filename(item, where))
        else:
            options = {key: value for key, value in item.items() if key != "type"}
            try:
                stages.append(make_stage(kind, options))
            except ParameterError as exc:
                raise ParameterError(f"{where}: {exc}") from None
            except TypeError as exc:  # a value of the wrong type reached the dataclass's range check
                raise ParameterError(f"{where}: stage {kind}: an option has a value of the wrong type ({exc})") from None
    if not inputs:
        raise ParameterError(f"{source}: the pipeline names no input file before its first stage")
    if not stages:
        raise ParameterError(f"{source}: the pipeline has no stage; stages are {', '.join(sorted(STAGES))} "
                             f"(or {', '.join(sorted(ALIASES))})")
    if len(outputs) != 1:
        raise ParameterError(f"{source}: the pipeline needs exactly one output after its last stage; got {len(outputs)}")
    _check_output_kind(stages, outputs[0], source)
    return PipelineSpec(source, tuple(_resolve(i, base) for i in inputs), StageChain(tuple(stages)),
                        _resolve(outputs[0], base), *_run_options(run, source, StageChain(tuple(stages))))


def _check_output_kind(stages: list, output: str, source: str) -> None:
    """A .gpkg/.geojson output is the merged features of one vector stage; a stage that labels no
    points (markings.extract) needs one."""
    vector = Path(output).suffix.lower() in VECTOR_SUFFIXES
    if vector and (len(stages) != 1 or not hasattr(stages[0], "tile_result")):
        names = ", ".join(s.name for s in stages)
        raise ParameterError(f"{source}: a {Path(output).suffix} output holds the features of one vector stage "
                             f"(objects.segment or markings.extract); this pipeline runs {names}: write a .laz instead")
    for stage in stages:
        if getattr(stage, "vector_only", False) and not vector:
            raise ParameterError(f"{source}: stage {stage.name} labels no points; end the pipeline in a .gpkg or "
                                 f".geojson for its {product_of(stage)}")


def product_of(stage) -> str:
    """What a vector stage's features are called (``objects``, ``markings``), as run_vector_tiled names them."""
    return getattr(stage, "product", "objects")


def vector_target(spec: "PipelineSpec"):
    """(stage, folder, stem, vector format) when the output is a vector product, else None: the
    features go to ``<folder>/<stem>_<product>.<format>`` (a name already ending in ``_<product>``
    keeps it)."""
    out = Path(spec.output)
    fmt = VECTOR_SUFFIXES.get(out.suffix.lower())
    if fmt is None:
        return None
    stage = spec.stages.stages[0]
    stem = out.name[: -len(out.suffix)]
    suffix = f"_{product_of(stage)}"
    if stem.endswith(suffix) and len(stem) > len(suffix):
        stem = stem[: -len(suffix)]
    return stage, out.parent, stem, fmt


def _run_options(run: dict, source: str, chain: StageChain):
    from .run import DEFAULT_TILE_SIZE
    from .tiles import check_buffer, check_tile_size

    def number(key, default, kind=float):
        value = run.get(key, default)
        if value is None:
            return None
        try:
            if isinstance(value, bool):  # YAML's yes / JSON's true would pass as 1
                raise TypeError(value)
            value = float(value)
        except (TypeError, ValueError, OverflowError):
            raise ParameterError(f"{source}: {key} = {run[key]!r} is not a number") from None
        if kind is int:
            if not value.is_integer():  # int() would cut 2.7 to 2 without a word (inf, nan too)
                raise ParameterError(f"{source}: {key} = {run[key]!r} is not a whole number: give {key} as an integer "
                                     f"(e.g. {max(1, math.floor(value)) if math.isfinite(value) else 1})")
            value = int(value)
        if kind is int and value < 1:
            raise ParameterError(f"{source}: {key} = {value!r} must be >= 1")
        return value

    tile = number("tile_size", DEFAULT_TILE_SIZE)
    check_tile_size(tile, chain.grid_align(), "tile_size", chain.name, f"{source}: ")  # ranges named as the file names them
    buffer = number("buffer", None)
    if buffer is not None:
        check_buffer(buffer, f"{source}: buffer")
    workers = number("workers", 1, kind=int)
    scheduler = run.get("scheduler")
    return tile, buffer, workers, None if scheduler is None else str(scheduler)


def describe(spec: PipelineSpec, plan=None, catalog=None) -> list[str]:
    """What the pipeline would do, line by line (``curbside pipeline show`` / ``run --dry-run``)."""
    lines = [f"pipeline {spec.source}"]
    if catalog is not None:
        lines.append(f"  read   {len(catalog.files)} files, {catalog.point_count:,} points (headers only)"
                     + (f", CRS {catalog.crs.name}" if catalog.crs is not None else ", no CRS"))
        for f in catalog.files[:5]:
            lines.append(f"           {f.path} ({f.point_count:,} points{', COPC' if f.is_copc else ''})")
        if len(catalog.files) > 5:
            lines.append(f"           ... and {len(catalog.files) - 5} more")
    else:
        lines += [f"  read   {i}" for i in spec.inputs]
    for stage in spec.stages.stages:
        d = stage.describe()
        options = ", ".join(f"{k}={v}" for k, v in d["params"].items())
        lines.append(f"  stage  {d['stage']} (buffer {d['buffer_m']:g} m): {options}")
    if plan is not None:
        lines.append(f"  tiles  {len(plan)} of {plan.tile_size:g} m with a {plan.buffer:g} m buffer "
                     f"(origin {plan.origin[0]:.2f}, {plan.origin[1]:.2f})")
    where = f"Dask scheduler {spec.scheduler}" if spec.scheduler else f"{spec.workers} local worker(s)"
    lines.append(f"  run    on {where}")
    target = vector_target(spec)
    if target is not None:
        stage, folder, stem, fmt = target
        lines.append(f"  write  {folder / f'{stem}_{product_of(stage)}.{fmt}'} (features merged across tile borders, each "
                     f"kept once) and the products beside it")
        return lines
    merged = Path(spec.output).suffix.lower() in (".las", ".laz")
    lines.append(f"  write  {spec.output} ({'one merged file' if merged else 'one file per tile'}, provenance sidecar)")
    return lines
