"""Inputs for the reliability tests: small files made here (a LAS tile, a short simulated ride), and
helpers that say whether a run left anything behind or changed its input."""
from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest


def pytest_configure(config):
    config.addinivalue_line("markers", "fuzz: readers fed mutated bytes (bounded time, runs in CI)")


def digest(path) -> dict[str, str]:
    """sha256 of a file, or of every file under a folder (relative name -> hash)."""
    path = Path(path)
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return {str(p.relative_to(path) if path.is_dir() else p.name): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def product_digest(path) -> dict[str, str]:
    """What each product holds (relative name -> hash), leaving out its provenance record, which
    names the command line and so differs between runs into other folders
    (:func:`curbside.provenance.content_digest`)."""
    from curbside.provenance import content_digest

    path = Path(path)
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return {str(p.relative_to(path) if path.is_dir() else p.name): content_digest(p) for p in files}


def listing(folder) -> list[str]:
    """Every entry under ``folder``, hidden ones included (relative names, sorted)."""
    folder = Path(folder)
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*")) if folder.exists() else []


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    """``curbside ARGV`` in this process: (exit code, stdout, stderr)."""
    from curbside.cli.main import main

    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def error_lines(err: str) -> list[str]:
    """stderr's lines but the progress notice a first run prints while numba compiles (a cold cache, as
    on a fresh clone): that notice is not part of the error."""
    return [line for line in err.splitlines() if line.strip() and "on first use" not in line]


def assert_clean_error(code: int, err: str, *words: str) -> None:
    """Exit 2 with one line on stderr, no traceback, naming ``words``."""
    assert code == 2, err
    assert len(error_lines(err)) == 1, err
    assert "Traceback" not in err
    for word in words:
        assert word.lower() in err.lower(), (word, err)


def tile_cloud(seed: int = 0, crs="EPSG:28992", n_side: int = 60):
    """A 30 x 30 m metric tile: gently sloping ground, a box building and a pole, with classes."""
    from curbside.cloud import Cloud

    rng = np.random.default_rng(seed)
    g = np.linspace(0.0, 30.0, n_side)
    gx, gy = (a.ravel() for a in np.meshgrid(g, g))
    ground = np.column_stack([gx, gy, 0.02 * gx + rng.normal(0, 0.02, gx.size)])
    bx, by = (a.ravel() for a in np.meshgrid(np.linspace(8, 14, 25), np.linspace(8, 14, 25)))
    roof = np.column_stack([bx, by, np.full(bx.size, 6.0)])
    zz = np.linspace(0.2, 6.0, 30)
    pole = np.column_stack([np.full(zz.size, 22.0), np.full(zz.size, 20.0), zz])
    xyz = np.vstack([ground, roof, pole]) + [120000.0, 480000.0, 1.0]
    cls = np.concatenate([np.full(len(ground), 2), np.full(len(roof), 6), np.full(len(pole), 1)]).astype(np.uint8)
    return Cloud(xyz, {"classification": cls, "intensity": rng.integers(0, 4000, len(xyz)).astype(np.uint16)}, crs=crs)


@pytest.fixture(scope="session")
def inputs(tmp_path_factory) -> Path:
    """A folder of small inputs: tile.laz / tile.las / tile.ply (EPSG:28992), deg4326.laz, feet.laz."""
    import curbside

    folder = tmp_path_factory.mktemp("inputs")
    cloud = tile_cloud()
    for name in ("tile.laz", "tile.las", "tile.ply", "tile.copc.laz"):
        curbside.write(cloud, folder / name)
    degrees = tile_cloud(crs="EPSG:4326")
    degrees.xyz[:, :2] = degrees.xyz[:, :2] / 1e5 * [0.01, 0.01] + [4.9, 52.3]
    curbside.write(degrees, folder / "deg4326.laz")
    curbside.write(tile_cloud(crs="EPSG:2994"), folder / "feet.laz")  # NAD83(HARN) / Oregon Lambert (ft)
    return folder


@pytest.fixture(scope="session")
def ride(tmp_path_factory) -> Path:
    """A simulated 5-frame VLP-16 ride (velodyne/, labels/, poses.csv, frame_truth.csv)."""
    from curbside.cli.main import main

    folder = tmp_path_factory.mktemp("ride") / "ride"
    assert main(["simulate", "ride", "--frames", "5", "--seed", "3", "--out", str(folder)]) == 0
    return folder


@pytest.fixture(scope="session")
def ride_out(ride, tmp_path_factory) -> Path:
    """``curbside roads`` of the ride with its poses, one worker."""
    from curbside.cli.main import main

    out = tmp_path_factory.mktemp("ride_out") / "out"
    assert main(["roads", str(ride / "velodyne"), str(out), "--poses", str(ride / "poses.csv"), "--workers", "1"]) == 0
    return out
