"""Harmonisation of a scan with national ALS tiles, and the products (seed paper 002, sections 3.6).

    >>> result = harmonise(phone_national, [ahn], weights=Weights())       # in memory
    >>> result.cloud["source_id"], result.cloud["harmonise_decision"]
    >>> report = harmonise_files("phone.laz", ["ahn.laz"], "out/", registration=reg)   # streamed
    >>> dtm = build_dtm(cloud, DTMParams(resolution=0.5)); write_geotiff(dtm, "dtm.tif")

Modules: :mod:`.params` (the stage's parameters, light: no numba), :mod:`.voxel` (the common
grid, numba kernels), :mod:`.score` (the vote), :mod:`.sources` (dates, times, attributes),
:mod:`.engine` (streamed voxel harmonisation), :mod:`.stats` (Table 3), :mod:`.dtm` (GeoTIFF
DTM), :mod:`.compare` (cloud-to-cloud, plane deviation, profiles), :mod:`.workflow` (files in,
products out), :mod:`.plots` (Figures 5-7).

The package's names load on first use (PEP 562), so ``import curbside.harmonise.params`` (the
CLI's start-up) does not import the engine or numba.
"""
from __future__ import annotations

from .params import DTMParams, HarmoniseParams

#: exported name -> the submodule that defines it
_LAZY = {"DECISION": "engine", "SOURCE_ID": "engine", "SOURCE_INDEX": "engine", "Schema": "engine",
         "VoxelHarmoniser": "engine", "CRITERIA": "score", "Weights": "score", "parse_weights": "score",
         "VoxelGrid": "voxel", "voxel_downsample": "voxel", "HarmoniseResult": "workflow", "harmonise": "workflow"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["HarmoniseParams", "DTMParams", "Weights", "parse_weights", "CRITERIA", "VoxelGrid", "voxel_downsample",
           "VoxelHarmoniser", "Schema", "harmonise", "HarmoniseResult", "SOURCE_ID", "DECISION", "SOURCE_INDEX"]
