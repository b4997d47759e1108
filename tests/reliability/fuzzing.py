"""A seeded byte mutator and the samples it mutates: one small file of every format curbside reads.

Used by ``test_fuzz.py`` (a few thousand cases in bounded time) and ``benchmarks/reliability_matrix.py``.
The rule it checks: a reader given any bytes ends in a clean :class:`~curbside.errors.CurbsideError`
or in a correct read (a cloud whose columns all have its length), never another exception or a hang.
"""
from __future__ import annotations

import shutil
import signal
import struct
from collections.abc import Callable
from pathlib import Path

import numpy as np

MSG = "sensor_msgs/msg/PointCloud2"
PCAP_SAMPLE = "velodyne/vlp16_example.pcap"


def _small_cloud(n: int = 200, seed: int = 0):
    from curbside.cloud import Cloud

    rng = np.random.default_rng(seed)
    xyz = rng.uniform(-20, 20, (n, 3)) + [120000.0, 480000.0, 0.0]
    return Cloud(xyz, {"intensity": rng.integers(0, 4000, n).astype(np.uint16),
                       "classification": rng.integers(1, 7, n).astype(np.uint8)}, crs="EPSG:28992")


def _write_bag(path: Path) -> Path:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    from curbside.cloud import Cloud
    from curbside.io import rosbag

    ts = get_typestore(Stores.ROS1_NOETIC)
    rng = np.random.default_rng(1)
    with Writer(path) as writer:
        conn = writer.add_connection("/velodyne_points", MSG, typestore=ts)
        for k in range(2):
            frame = Cloud(rng.normal(size=(40, 3)).astype(np.float32) * 10, intensity=rng.integers(0, 255, 40),
                          ring=rng.integers(0, 16, 40), meta={"stamp": 100.0 + 0.1 * k})
            writer.write(conn, int(frame.meta["stamp"] * 1e9), ts.serialize_ros1(rosbag.cloud_to_message(frame, ts), MSG))
    return path


def make_samples(folder: Path, shared_data: Path | None = None) -> dict[str, Path]:
    """One sample file per format (name -> path); the pcap is the real VLP-16 capture where the
    shared data are present."""
    import curbside
    from curbside.io import kitti

    folder.mkdir(parents=True, exist_ok=True)
    cloud = _small_cloud()
    samples = {}
    for name in ("s.las", "s.laz", "s.copc.laz", "s.ply", "s.pcd", "s.e57", "s.xyz", "s.csv", "s.pts", "s.bin"):
        curbside.write(cloud.copy() if name.endswith((".las", ".laz")) else without_crs(cloud), folder / name)
        samples[name] = folder / name
    kitti.write_label(folder / "s.label", np.arange(200) % 300, np.arange(200) % 7)
    samples["s.label"] = folder / "s.label"
    (folder / "s_label2.txt").write_text(
        "Car 0.00 0 -1.58 587.01 173.33 614.12 200.12 1.65 1.67 3.64 -0.65 1.71 46.70 -1.59\n"
        "Pedestrian 0.00 0 -0.20 712.40 143.00 810.73 307.92 1.89 0.48 1.20 1.84 1.47 8.41 0.01\n")
    samples["label_2"] = folder / "s_label2.txt"
    samples["s.bag"] = _write_bag(folder / "s.bag")
    if shared_data is not None and (shared_data / PCAP_SAMPLE).is_file():
        # the first 20 kB of the real capture: its global header and a few dozen packets
        (folder / "s.pcap").write_bytes((shared_data / PCAP_SAMPLE).read_bytes()[:20_000])
        samples["s.pcap"] = folder / "s.pcap"
    return samples


def without_crs(cloud):
    """The cloud in a sensor frame near 0, without a CRS (formats that hold none; float32 KITTI)."""
    out = cloud.transformed(translation=-np.array([120000.0, 480000.0, 0.0]))
    out.crs = None
    return out


def reader_for(name: str) -> Callable[[Path], object]:
    """The reader a sample's format is checked with."""
    from curbside import io as cio
    from curbside.io import kitti

    if name == "s.label":
        return kitti.read_label
    if name == "label_2":
        return kitti.read_kitti_boxes
    if name == "s.pcap":
        from curbside.io import pcap

        return lambda p: list(pcap.read_frames(p))
    return cio.read


# -- mutations --------------------------------------------------------------------------------
def mutate(data: bytes, rng: np.random.Generator) -> bytes:
    """One to four random edits: flipped bits, random or extreme bytes, a cut, an insertion, a
    duplicated or deleted chunk, a header integer set to 0 / -1 / a huge value."""
    buf = bytearray(data)
    for _ in range(int(rng.integers(1, 5))):
        if not buf:
            buf = bytearray(rng.bytes(int(rng.integers(1, 64))))
            continue
        kind = int(rng.integers(0, 8))
        # edits cluster in the first kilobyte, where the headers are
        at = int(rng.integers(0, min(len(buf), 1024))) if rng.random() < 0.7 else int(rng.integers(0, len(buf)))
        if kind == 0:
            buf[at] ^= 1 << int(rng.integers(0, 8))
        elif kind == 1:
            n = int(rng.integers(1, 16))
            buf[at:at + n] = rng.bytes(n)
        elif kind == 2:
            buf[at:at + 1] = bytes([int(rng.choice([0, 0xFF, 0x7F, 0x80]))])
        elif kind == 3:
            del buf[int(rng.integers(0, len(buf))):]
        elif kind == 4:
            buf[at:at] = rng.bytes(int(rng.integers(1, 64)))
        elif kind == 5:
            n = int(rng.integers(1, 256))
            buf[at:at] = buf[at:at + n]
        elif kind == 6:
            del buf[at:at + int(rng.integers(1, 256))]
        else:
            value = int(rng.choice([0, 0xFFFFFFFF, 0x7FFFFFFF, 0x80000000, 1 << 31 - 3]))
            buf[at:at + 4] = struct.pack("<I", value & 0xFFFFFFFF)
    return bytes(buf)


class Hang(Exception):
    """A reader ran past its time limit."""


def _alarm(signum, frame):
    raise Hang()


def check_one(reader, path: Path, time_limit: float = 5.0) -> str | None:
    """None when ``reader(path)`` ends in a CurbsideError or a consistent read; else what went wrong."""
    from curbside.cloud import Cloud
    from curbside.errors import CurbsideError

    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, time_limit)
    try:
        result = reader(path)
    except CurbsideError as exc:
        text = str(exc)
        return None if "\n" not in text and text else f"CurbsideError not one line: {text!r}"
    except Hang:
        return f"no answer in {time_limit:g} s"
    except Exception as exc:  # noqa: BLE001 - any other exception is what the fuzzer looks for
        return f"{type(exc).__name__}: {str(exc)[:200]}"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    clouds = result if isinstance(result, list) else [result]
    for cloud in clouds:
        if isinstance(cloud, Cloud):
            n = len(cloud)
            bad = [k for k in cloud.column_names if len(cloud[k]) != n]
            if bad or cloud.xyz.shape != (n, 3):
                return f"inconsistent cloud: columns {bad} differ from {n} points"
    return None


def _keep(work: Path, target: Path, case: int) -> Path:
    keep = work / "failures" / f"{case:05d}_{target.name}"
    keep.parent.mkdir(exist_ok=True)
    shutil.copy(target, keep)
    return keep


def fuzz(samples: dict[str, Path], cases_per_sample: int, seed: int, work: Path, skip: int = 0) -> tuple[int, list[str]]:
    """Mutate every sample ``cases_per_sample`` times (the first ``skip`` cases of the whole run are
    drawn but not read); return (cases tried, failures). ``work/current`` names the case being read,
    so a parent can tell which one killed the process."""
    failures, tried, index = [], 0, 0
    work.mkdir(parents=True, exist_ok=True)
    for k, (name, path) in enumerate(sorted(samples.items())):
        rng = np.random.default_rng([seed, k])
        data = path.read_bytes()
        reader = reader_for(name)
        target = work / path.name
        for case in range(cases_per_sample):
            mutated = mutate(data, rng)  # drawn even when skipped: each case's bytes depend on the seed only
            index += 1
            if index <= skip:
                continue
            target.write_bytes(mutated)
            (work / "current").write_text(f"{index}\t{name}\t{case}\t{target}")
            tried += 1
            problem = check_one(reader, target)
            if problem is not None:
                failures.append(f"{name} case {case}: {problem} (bytes kept in {_keep(work, target, case)})")
    return tried, failures


MEMORY_LIMIT = 8 * 2 ** 30  # address space of the fuzzing process: a runaway allocation fails, not the machine


def fuzz_isolated(samples_dir: Path, cases_per_sample: int, seed: int, work: Path, timeout: float = 600.0,
                  shared_data: Path | None = None) -> tuple[int, list[str]]:
    """:func:`fuzz` in a child process, so that a reader that kills its process (an abort in a
    compiled library) is a reported failure, not the end of the run; the child resumes after it."""
    import json
    import os
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[2]
    tried, failures, skip = 0, [], 0
    work.mkdir(parents=True, exist_ok=True)
    while True:
        (work / "current").unlink(missing_ok=True)
        code = ("import json, sys; from pathlib import Path; import tests.reliability.fuzzing as f; "
                "f.limit_memory(); s = f.make_samples(Path(sys.argv[1]), Path(sys.argv[5]) if sys.argv[5] else None); "
                "n, fail = f.fuzz(s, int(sys.argv[2]), int(sys.argv[3]), Path(sys.argv[4]), int(sys.argv[6])); "
                "print(json.dumps([n, fail]))")
        args = [sys.executable, "-c", code, str(samples_dir), str(cases_per_sample), str(seed), str(work),
                str(shared_data or ""), str(skip)]
        env = {**os.environ, "PYTHONPATH": str(root) + os.pathsep + os.environ.get("PYTHONPATH", "")}
        done = subprocess.run(args, cwd=root, env=env, capture_output=True, text=True, timeout=timeout)
        if done.returncode == 0:
            n, more = json.loads(done.stdout.strip().splitlines()[-1])
            return tried + n, failures + more
        current = work / "current"
        if not current.exists():
            raise RuntimeError(f"the fuzzing process failed before any case: {done.stderr[-2000:]}")
        index, name, case, target = current.read_text().split("\t")
        died = f"signal {-done.returncode}" if done.returncode < 0 else f"exit {done.returncode}"
        last = (done.stderr.strip().splitlines() or ["?"])[0][:160]
        failures.append(f"{name} case {case}: the process died ({died}: {last}) "
                        f"(bytes kept in {_keep(work, Path(target), int(case))})")
        tried += int(index) - skip
        skip = int(index)


def limit_memory(limit: int = MEMORY_LIMIT) -> None:
    """Cap this process's address space (Linux), so a reader's runaway allocation fails at once."""
    import resource

    try:
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    except (ValueError, OSError):
        pass
