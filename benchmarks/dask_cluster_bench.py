"""A Dask cluster started from the command line, as a cluster user would, against the local pool.

Starts ``dask scheduler`` and two ``dask worker`` processes (one process, one thread each), writes a
pipeline file over a mosaic of the real AHN tile (copies moved by whole sheets, see
scale_bench.py), then runs the same command both ways, alternated ``--rounds`` times (the shared
machine's load changes by the minute):

    curbside pipeline run ahn.json --workers 2
    curbside pipeline run ahn.json --scheduler tcp://127.0.0.1:PORT

and prints the times, the best-of and per-round ratios (issue 15's target: within 15 %) and whether the two runs'
tile files hold the same points and labels (the LAZ files differ only in the provenance record's
creation time, which is when each run started).  Then kills one worker mid-run and shows that
no tile goes missing.  Run:

    nice -n 10 python benchmarks/dask_cluster_bench.py --sheets 10 --work /work/data/h8/dask
"""
from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scale_bench import AHN_TILE, replicate  # noqa: E402

BIN = Path(sys.executable).parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_cluster(port: int, logs: Path) -> list[subprocess.Popen]:
    """``dask scheduler`` and two ``dask worker`` processes, as a user types them."""
    logs.mkdir(parents=True, exist_ok=True)
    address = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], stdout=open(logs / "scheduler.log", "w"), stderr=subprocess.STDOUT)]
    time.sleep(3)
    for k in range(2):
        procs.append(subprocess.Popen([str(BIN / "dask"), "worker", address, "--nworkers", "1", "--nthreads", "1",
                                       "--no-dashboard", "--name", f"w{k}"],
                                      stdout=open(logs / f"worker{k}.log", "w"), stderr=subprocess.STDOUT))
    from distributed import Client

    with Client(address, timeout=60) as client:
        client.wait_for_workers(2, timeout=120)
    return procs


def curbside(*argv) -> tuple[float, str]:
    t0 = time.perf_counter()
    done = subprocess.run([str(BIN / "curbside"), *argv], capture_output=True, text=True)
    if done.returncode not in (0, 1):
        raise SystemExit(f"curbside {' '.join(argv)} failed ({done.returncode}): {done.stderr.strip()[-2000:]}")
    return time.perf_counter() - t0, done.stdout.strip()


def point_digests(folder: Path) -> dict:
    """Per tile file: a hash of its point records (header and VLRs left out)."""
    import laspy

    out = {}
    for p in sorted(folder.glob("tile_*.laz")):
        las = laspy.read(p)
        out[p.name] = hashlib.sha256(las.points.array.tobytes()).hexdigest()
    return out


def output_of(work: Path, name: str) -> str:
    """The tiles and points a run wrote, from its provenance sidecar."""
    doc = json.loads((work / name / "provenance.json").read_text())
    return f"{doc['points']:,} points in {doc['tiles']} tiles, seconds {doc['seconds']}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sheets", type=int, default=10, help="N x N copies of the AHN tile (43,536 points each)")
    parser.add_argument("--tile", type=float, default=256.0)
    parser.add_argument("--method", default="smrf", choices=["smrf", "csf"])
    parser.add_argument("--work", type=Path, default=Path("/tmp/curbside_dask_bench"))
    parser.add_argument("--rounds", type=int, default=2, help="alternated local / Dask runs")
    args = parser.parse_args()
    mosaic = replicate(AHN_TILE, args.work / f"mosaic_{args.sheets}", args.sheets)[0].parent
    stage = {"type": f"ground.{args.method}", **({"slope": 0.1} if args.method == "smrf" else {"slope_scalar": 1.0})}
    for name in ("local", "dask", "killed"):
        shutil.rmtree(args.work / name, ignore_errors=True)
        (args.work / f"{name}.json").write_text(json.dumps({"pipeline": [str(mosaic), stage, str(args.work / name)],
                                                             "tile_size": args.tile}))
    port = free_port()
    procs = start_cluster(port, args.work / "logs")
    address = f"tcp://127.0.0.1:{port}"
    try:
        # alternated rounds (the shared machine's load changes by the minute); each run starts afresh
        times: dict = {"local": [], "dask": []}
        for _ in range(args.rounds):
            for name, extra in (("local", ["--workers", "2"]), ("dask", ["--scheduler", address])):
                shutil.rmtree(args.work / name, ignore_errors=True)
                seconds, output = curbside("pipeline", "run", str(args.work / f"{name}.json"), *extra)
                times[name].append(seconds)
        print(f"local pool (--workers 2): {', '.join(f'{t:.1f}' for t in times['local'])} s\n  {output_of(args.work, 'local')}")
        print(f"dask (scheduler + 2 workers from the command line): {', '.join(f'{t:.1f}' for t in times['dask'])} s")
        dask_s, local_s = min(times["dask"]), min(times["local"])
        pairs = [d / loc for d, loc in zip(times["dask"], times["local"])]
        same = point_digests(args.work / "local") == point_digests(args.work / "dask")
        print(f"ratio dask / local: best-of {dask_s / local_s:.3f}, per round {', '.join(f'{r:.3f}' for r in pairs)} "
              f"(target <= 1.15); same points and labels in every tile: {same}")
        # a worker killed mid-run: its tiles are rerun on the other worker, none is missing
        run = subprocess.Popen([str(BIN / "curbside"), "pipeline", "run", str(args.work / "killed.json"), "--scheduler", address],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(max(3.0, 0.4 * dask_s))
        procs[1].send_signal(signal.SIGKILL)
        out, err = run.communicate()
        n_tiles = len(list((args.work / "dask").glob("tile_*.laz")))
        killed = point_digests(args.work / "killed") == point_digests(args.work / "dask")
        print(f"worker w0 SIGKILLed mid-run: exit {run.returncode}, {len(list((args.work / 'killed').glob('tile_*.laz')))} "
              f"of {n_tiles} tiles written, same points as the undisturbed run: {killed}\n  {out.strip() or err.strip()[-500:]}")
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
    return 0


if __name__ == "__main__":
    sys.exit(main())
