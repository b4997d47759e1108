"""A ride's frames in: a folder of frame files (or its velodyne/ sub-folder) or a Velodyne .pcap."""
from __future__ import annotations

from pathlib import Path

from ..cloud import Cloud
from ..errors import InputFileError
from ..io.registry import visible_files
from ..io import read

FRAME_EXTENSIONS = (".bin", ".las", ".laz", ".pcd", ".ply")


def read_frame(path) -> Cloud:
    """One frame; KITTI scans are read without their label files (those are the truth, not input).

    Parameters
    ----------
    path : path-like
        A frame file (KITTI .bin, LAS/LAZ, PLY, ...).

    Returns
    -------
    Cloud
    """
    path = Path(path)
    if path.suffix.lower() == ".bin":
        from ..io.kitti import read_bin

        return read_bin(path, labels=False)
    return read(path)


def list_frames(folder) -> list[Path]:
    """Frame files of a folder (or of its velodyne/ sub-folder, the simulator's and KITTI's layout), by name.

    Parameters
    ----------
    folder : path-like
        The folder.

    Returns
    -------
    list of Path
    """
    folder = Path(folder)
    if (folder / "velodyne").is_dir():
        folder = folder / "velodyne"
    files = visible_files(folder, FRAME_EXTENSIONS)
    if not files:
        raise InputFileError(f"{folder}: no frames ({', '.join(FRAME_EXTENSIONS)} files) in this folder")
    return files


def iter_input_frames(path):
    """(frames, count, names) of a folder of frames or a Velodyne .pcap (one frame per rotation).

    Parameters
    ----------
    path : path-like
        A folder of frames or a ``.pcap``.

    Returns
    -------
    frames : iterator of (name, Cloud)
    count : int or None
        None for a pcap (not known before it is read).
    names : list of str or None
    """
    path = Path(path)
    if path.is_dir():
        files = list_frames(path)
        return ((f.stem, read_frame(f)) for f in files), len(files), [f.stem for f in files]
    if path.suffix.lower() == ".pcap":
        from ..io.pcap import read_frames

        return ((f"{i:06d}", c) for i, c in enumerate(read_frames(path))), None, None
    raise InputFileError(f"{path}: expected a folder of frames or a .pcap for a ride")
