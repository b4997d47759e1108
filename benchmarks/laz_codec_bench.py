"""The LAZ codec's own ceiling (issue 15): how many points per second 2 cores can read and write as LAZ
with no work between the two, for each LAZ backend laspy has here.

Issue 15 asks ground filtering of a 200 M-point airborne file at >= 3 M points/s on 2 cores, LAZ read
and LAZ write included.  This script decodes and re-encodes the real AHN tile in ../shared/data/ahn
(LAS 1.2 point format 1, like AHN4's LAS 1.4 point format 1 with point-wise LASzip items) in one
process, in memory, ``--rounds`` times per backend, and prints the CPU microseconds per point of each
and ``2 / (decode + encode)``: the points per second two fully busy cores reach doing nothing but the
codec.  Backends: lazrs (laspy's default, the one curbside declares), lazrs' parallel backend, and
LASzip's own library (``pip install laszip``, the codec PDAL uses) when it is installed.

    python benchmarks/laz_codec_bench.py [--rounds 60] [--file F.laz]

Session 20, load < 3 both times, two states of this VM about 2x apart in speed: at 01:30 UTC lazrs decode
0.57-0.59 + encode 0.38-0.43 us per point -> 1.95-2.11 M points/s on 2 cores (LASzip 1.75); at 03:52-03:55
decode 0.32-0.43 + encode 0.19-0.21 -> 3.2-3.9 M points/s (LASzip 3.34).  The tile engine, SMRF between
the two, reached 1.39 and 2.12 M points/s on 201 M points in those two states (benchmarks/scale_bench.py
--sheets 68 --tile 512 --workers 2 --merged --methods smrf --skip agreement,dask,simulate).
"""
from __future__ import annotations

import argparse
import io
import os
import time
from pathlib import Path

import laspy

AHN_TILE = Path(__file__).resolve().parents[2] / "shared" / "data" / "ahn" / "ahn_2386_9702.laz"
BACKENDS = {"lazrs": laspy.LazBackend.Lazrs, "lazrs-parallel": laspy.LazBackend.LazrsParallel,
            "laszip": laspy.LazBackend.Laszip}


def codec_times(raw: bytes, backend, rounds: int) -> tuple[float, float, int]:
    """(decode, encode) CPU microseconds per point of ``rounds`` in-memory passes, and the point count."""
    las = laspy.read(io.BytesIO(raw), laz_backend=backend)
    n = len(las.points)
    t = time.process_time()
    for _ in range(rounds):
        laspy.read(io.BytesIO(raw), laz_backend=backend)
    decode = (time.process_time() - t) / (n * rounds) * 1e6
    t = time.process_time()
    for _ in range(rounds):
        las.write(io.BytesIO(), do_compress=True, laz_backend=backend)
    encode = (time.process_time() - t) / (n * rounds) * 1e6
    return decode, encode, n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--file", type=Path, default=AHN_TILE, help="a LAZ file (default: the shared AHN tile)")
    ap.add_argument("--rounds", type=int, default=60)
    args = ap.parse_args()
    if not args.file.exists():
        raise SystemExit(f"{args.file}: not found; give --file with a LAZ file")
    raw = args.file.read_bytes()
    print(f"{args.file.name}, {args.rounds} rounds, load average {os.getloadavg()[0]:.1f}")
    for name, backend in BACKENDS.items():
        if not backend.is_available():
            print(f"  {name:15s} not installed here")
            continue
        decode, encode, n = codec_times(raw, backend, args.rounds)
        print(f"  {name:15s} point format {laspy.read(io.BytesIO(raw)).header.point_format.id}, {n:,} points: decode "
              f"{decode:.3f} + encode {encode:.3f} us per point -> codec-only ceiling {2 / (decode + encode):.2f} "
              f"M points/s on 2 cores")


if __name__ == "__main__":
    main()
