"""Harmonisation of a scan with national ALS tiles, and the products (seed paper 002, sections 3.6).

    >>> result = harmonise(phone_national, [ahn], weights=Weights())       # in memory
    >>> result.cloud["source_id"], result.cloud["harmonise_decision"]
    >>> report = harmonise_files("phone.laz", ["ahn.laz"], "out/", registration=reg)   # streamed
    >>> dtm = build_dtm(cloud, DTMParams(resolution=0.5)); write_geotiff(dtm, "dtm.tif")

Modules: :mod:`.voxel` (the common grid), :mod:`.score` (the vote), :mod:`.sources` (dates,
times, attributes), :mod:`.engine` (streamed voxel harmonisation), :mod:`.stats` (Table 3),
:mod:`.dtm` (GeoTIFF DTM), :mod:`.compare` (cloud-to-cloud, plane deviation, profiles),
:mod:`.workflow` (files in, products out), :mod:`.plots` (Figures 5-7).
"""
from __future__ import annotations

from .engine import DECISION, SOURCE_ID, SOURCE_INDEX, HarmoniseParams, Schema, VoxelHarmoniser
from .score import CRITERIA, Weights, parse_weights
from .voxel import VoxelGrid, voxel_downsample
from .workflow import HarmoniseResult, harmonise

__all__ = ["HarmoniseParams", "Weights", "parse_weights", "CRITERIA", "VoxelGrid", "voxel_downsample",
           "VoxelHarmoniser", "Schema", "harmonise", "HarmoniseResult", "SOURCE_ID", "DECISION", "SOURCE_INDEX"]
