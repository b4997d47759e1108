"""Format conversion with optional reprojection; streams LAS/LAZ/COPC so big files fit in memory."""
from __future__ import annotations

import logging
from pathlib import Path

from ..errors import CRSError, InputFileError
from .registry import atomic_output, check_readable, check_writable, detect_format, iter_chunks, read, write

log = logging.getLogger(__name__)

STREAMING_INPUTS = ("las", "copc")
CHUNK_POINTS = 2_000_000


def convert(src, dst, crs=None, assign_crs=None, chunk_points: int = CHUNK_POINTS) -> dict:
    """Convert ``src`` to ``dst`` (formats from the extensions); returns a small report.

    ``assign_crs`` labels a file that has no CRS record; ``crs`` reprojects to that CRS.

    Parameters
    ----------
    src, dst : str or Path
        Input and output files; ``dst`` may not be ``src``.
    crs : optional
        Reproject to this CRS (anything :func:`curbside.crs.parse_crs` reads).
    assign_crs : optional
        Label a file without a CRS with this one; a file that has another is refused.
    chunk_points : int
        Points per chunk where the input streams into LAS/LAZ or COPC.

    Returns
    -------
    dict
        ``points`` written and whether the conversion ``streamed``.
    """
    from ..crs import parse_crs, reproject

    src, dst = Path(src), Path(dst)
    check_readable(src)
    in_fmt, out_fmt = detect_format(src), detect_format(dst)
    check_writable(dst, inputs=[src])  # fail before the work, not after it
    target = parse_crs(crs) if crs is not None else None
    assigned = parse_crs(assign_crs) if assign_crs is not None else None

    def prepare(cloud):
        if assigned is not None:
            if cloud.crs is not None and not cloud.crs.equals(assigned):
                raise CRSError(
                    f"{src}: already has CRS {cloud.crs.name}; --assign-crs only labels files without one "
                    "(use --crs to reproject)"
                )
            cloud.crs = assigned
        if target is not None:
            cloud = reproject(cloud, target)
        return cloud

    if in_fmt in STREAMING_INPUTS and out_fmt in ("las", "copc"):
        return _convert_streaming(src, dst, out_fmt, prepare, chunk_points)
    cloud = prepare(read(src))
    write(cloud, dst)
    return {"points": len(cloud), "streamed": False}


def _convert_streaming(src: Path, dst: Path, out_fmt: str, prepare, chunk_points: int) -> dict:
    chunks = (prepare(c) for c in iter_chunks(src, chunk_points))
    if out_fmt == "copc":

        from .copc import write_copc_streaming

        # header bounds are not passed on: stale headers are common, and the writer finds the
        # true bounds from its own spill at the cost of one pass
        n = write_copc_streaming(chunks, dst)  # writes atomically itself
        return {"points": int(n), "streamed": True}
    from .las import LasStreamWriter

    n = 0
    with atomic_output(dst) as tmp:
        writer = None
        try:
            for chunk in chunks:
                if writer is None:
                    writer = LasStreamWriter(tmp, chunk)
                writer.write(chunk)
                n += len(chunk)
        finally:
            if writer is not None:
                writer.close()
        if writer is None:
            raise InputFileError(f"{src}: holds no points; nothing to convert")
    return {"points": n, "streamed": True}
