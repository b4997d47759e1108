"""A full disk, a read-only folder: every writing command gives one line, leaves nothing partial
and keeps its input; a re-run with room succeeds."""
from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest

from .conftest import assert_clean_error, digest, listing, run_cli

FILLER = "filler"


@contextlib.contextmanager
def _tmpfs(folder: Path, options: str):
    folder.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.decode().strip() or 'not root'})")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=False)


@pytest.fixture
def full_disk(tmp_path):
    """A 1 MB tmpfs filled up (files and folders can still be made, not a byte written)."""
    with _tmpfs(tmp_path / "disk", "size=1m") as disk:
        with open(disk / FILLER, "wb") as fh, contextlib.suppress(OSError):
            fh.write(b"\0" * (2 << 20))
        yield disk


@pytest.fixture
def read_only(tmp_path):
    with _tmpfs(tmp_path / "ro", "ro,size=1m") as folder:
        yield folder


def _cases(inputs, ride, ride_out, out: Path):
    """(name, argv) of every writing command, writing under ``out``."""
    tile = inputs / "tile.laz"
    return [
        ("convert-las", ["convert", tile, out / "new" / "o.las"]),
        ("convert-laz", ["convert", inputs / "tile.las", out / "o.laz"]),
        ("convert-copc", ["convert", tile, out / "o.copc.laz"]),
        ("convert-ply", ["convert", tile, out / "o.ply"]),
        ("ground", ["ground", tile, out / "g.laz"]),
        ("ground-dtm", ["ground", tile, out / "g.laz", "--dtm", out / "g.asc"]),
        ("roads-frame", ["roads", ride / "velodyne" / "000000.bin", out / "r.laz"]),
        ("roads-ride", ["roads", ride / "velodyne", out / "OUT", "--poses", ride / "poses.csv", "--workers", "1"]),
        ("objects", ["objects", tile, out / "objects"]),
        ("simulate", ["simulate", "ride", "--frames", "1", "--out", out / "sim"]),
        ("evaluate-roads", ["evaluate", "roads", ride_out, ride, "--out", out / "eval" / "roads"]),
    ]


CASE_NAMES = [c[0] for c in _cases(Path("."), Path("."), Path("."), Path("."))]


@pytest.mark.parametrize("name", CASE_NAMES)
def test_full_disk(capsys, inputs, ride, ride_out, full_disk, name):
    argv = dict(_cases(inputs, ride, ride_out, full_disk))[name]
    before = digest(inputs), digest(ride), digest(ride_out)
    code, _, err = run_cli(capsys, *argv)
    assert_clean_error(code, err, "no space left on device writing", "free space or choose another folder")
    assert listing(full_disk) == [FILLER]
    assert (digest(inputs), digest(ride), digest(ride_out)) == before


def test_full_disk_then_room_again(capsys, inputs, full_disk):
    code, _, err = run_cli(capsys, "convert", inputs / "tile.laz", full_disk / "o.las")
    assert code == 2 and listing(full_disk) == [FILLER]
    (full_disk / FILLER).unlink()
    code, _, err = run_cli(capsys, "convert", inputs / "tile.laz", full_disk / "o.las")
    assert code == 0, err
    assert listing(full_disk) == ["o.las"]


@pytest.fixture
def dev_full(monkeypatch):
    """Every temporary output whose name ends in one of the given suffixes is /dev/full (ENOSPC on write)."""
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full on this system")
    from curbside.io import registry

    real = tempfile.mkstemp
    suffixes: list[str] = []

    def mkstemp(prefix="", suffix="", dir=None):
        fd, name = real(prefix=prefix, suffix=suffix, dir=dir)
        if any(suffix.endswith(s) for s in suffixes):
            os.close(fd)
            os.unlink(name)
            os.symlink("/dev/full", name)
            fd = os.open(name, os.O_WRONLY)
        return fd, name

    monkeypatch.setattr(registry.tempfile, "mkstemp", mkstemp)
    return suffixes


def test_dtm_write_fails_leaves_no_out_laz(capsys, inputs, tmp_path, dev_full):
    """ground --dtm on a disk that fills up while the DTM is written: OUT.laz, written first, goes too."""
    dev_full.append(".asc")
    code, _, err = run_cli(capsys, "ground", inputs / "tile.laz", tmp_path / "o.laz", "--dtm", tmp_path / "o.asc")
    assert_clean_error(code, err, "no space left on device writing", "o.asc")
    assert listing(tmp_path) == []


def test_dtm_write_fails_restores_the_earlier_out(capsys, inputs, tmp_path, dev_full):
    shutil.copy(inputs / "tile.laz", tmp_path / "o.laz")
    before = digest(tmp_path / "o.laz")
    dev_full.append(".asc")
    code, _, err = run_cli(capsys, "ground", inputs / "tile.laz", tmp_path / "o.laz", "--dtm", tmp_path / "o.asc")
    assert code == 2
    assert listing(tmp_path) == ["o.laz"] and digest(tmp_path / "o.laz") == before


@pytest.mark.parametrize("suffix", [".laz", ".las", ".ply", ".copc.laz"])
def test_enospc_writer_one_line(capsys, inputs, tmp_path, dev_full, suffix):
    dev_full.append(suffix)
    code, _, err = run_cli(capsys, "convert", inputs / "tile.laz", tmp_path / f"o{suffix}")
    assert_clean_error(code, err, "no space left on device writing", f"o{suffix}")
    assert listing(tmp_path) == []


@pytest.mark.parametrize("name", ["convert-las", "ground", "roads-ride", "objects", "simulate"])
def test_read_only_folder(capsys, inputs, ride, ride_out, read_only, name):
    argv = dict(_cases(inputs, ride, ride_out, read_only))[name]
    code, _, err = run_cli(capsys, *argv)
    assert_clean_error(code, err, "read-only file system", "choose another folder")
    assert listing(read_only) == []
