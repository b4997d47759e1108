"""``curbside roads IN OUT``: road / sidewalk / curb split of a frame, a folder of frames or a pcap."""
from __future__ import annotations

import contextlib
import sys
from pathlib import Path

from .args import add_max_memory, apply_max_memory, emit_summary, workers


def add_parser(sub) -> None:
    """Register ``curbside roads``; its parameter options come from :mod:`curbside.roads.params`.

    Parameters
    ----------
    sub : argparse subparsers action
        ``curbside``'s subcommands.
    """
    from ..roads import params as road_params  # light: no numba at start-up

    parser = sub.add_parser("roads", help="split ground into road, sidewalk and curb; curb maps over a ride",
                            description="IN a frame -> OUT classified cloud. IN a folder of frames or a .pcap -> OUT "
                                        "folder: <frame>.laz + frames.csv; with --poses also ride.laz, curbs.geojson, "
                                        "sidewalks.geojson, top_view.png, sidewalk_width.png.")
    parser.add_argument("input", metavar="IN", help="frame file (.bin .las .laz .pcd .ply), folder of frames, or .pcap")
    parser.add_argument("output", metavar="OUT", help="classified cloud (single frame) or output folder")
    parser.add_argument("--poses", metavar="FILE", help="poses.csv (frame,time,x,y,z,roll,pitch,yaw) or a trajectory "
                                                        "CSV (time,x,y,z,roll,pitch,yaw), radians, or a KITTI poses.txt "
                                                        "(camera frame; needs Tr from calib.txt)")
    parser.add_argument("--calib", metavar="FILE", help="with a KITTI poses.txt: the sequence's calib.txt holding Tr "
                                                        "(velodyne -> camera); default: calib.txt beside the poses")
    parser.add_argument("--method", default="paper", choices=["paper", "learned"],
                        help="paper (default): the bicycle paper's geometric split, with curbs and ride fusion; learned: "
                             "the per-point classifier of curbside.semantic, on a frame or a ride (every point gets a class: "
                             "road, sidewalk, ground, wall, pole, tree, bush, vehicle, other; a ride's curbs are read "
                             "off its labels)")
    parser.add_argument("--model", metavar="MODEL", help="with --method learned: a model from `curbside roads train` "
                                                         "(default: the packaged one, trained on SemanticKITTI: non-commercial use)")
    parser.add_argument("--ground", default="csf", choices=["csf", "smrf", "column"],
                        help="ground filter (csf: CSF on the road corridor, a coarse cloth outside; column = use the input's classification)")
    parser.add_argument("--workers", type=workers, default=2,
                        help="worker processes for a folder or pcap (default 2; never more than the CPU cores)")
    parser.add_argument("--data-kind", default="auto", choices=["auto", "airborne_tile", "street_frame", "ground_scan"],
                        help="what the input is (default: measured from the points); roads works on frames from a "
                             "sensor at (0, 0, 0): name street_frame where the measurement misreads one")
    parser.add_argument("--crs", help="CRS of the poses' world frame (default: the crs of the simulator's scene.json beside the poses)")
    add_max_memory(parser)
    road_params.add_arguments(parser)
    parser.set_defaults(run=run)


def run(args) -> int:
    """Split a frame into a classified cloud, or a folder of frames / a pcap into OUT (exit code 0).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        Exit status.
    """
    from ..errors import InputFileError, ParameterError
    from ..roads import params as road_params

    apply_max_memory(args)
    params = road_params.from_args(args)
    src = Path(args.input)
    if not src.exists():
        raise InputFileError(f"{src}: no such file or folder")
    if getattr(args, "calib", None) and not args.poses:
        raise ParameterError("--calib gives a KITTI poses.txt its Tr: add --poses poses.txt, or drop --calib")
    if args.model and args.method != "learned":
        raise ParameterError("--model is the learned classifier's model: add --method learned")
    if src.is_dir() or src.suffix.lower() == ".pcap":
        return _run_ride(args, src, params)
    if args.poses:
        raise InputFileError("--poses needs a folder of frames or a .pcap, not a single frame")
    from ..io.registry import output_transaction

    with output_transaction(files=[Path(args.output)]), _notice_on_compile():
        return _run_frame(args, src, params)


def _run_ride(args, src: Path, params) -> int:
    """A folder of frames or a pcap into OUT: one run at a time per OUT (a lock), and a run that fails
    or is interrupted leaves OUT as it was (the frames it wrote are removed, earlier ones restored)."""
    from ..errors import InputFileError
    from ..io.registry import check_folder_writable, output_folder
    from ..roads import ride

    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise InputFileError(f"{out}: is a file; for a folder of frames or a .pcap, OUT is the folder for the "
                             "per-frame results: give a folder name")
    check_folder_writable(out)
    if src.is_dir():  # the first frame says what the folder holds (an airborne tile is refused before any work)
        from ..roads.frames import list_frames, read_frame

        first = list_frames(src)[0]
        _require_street_frame(read_frame(first), first, args.data_kind)
    with output_folder(out), _notice_on_compile():  # once the folder is ours: a refused run says nothing else
        info = ride.run_ride(src, out, args.poses, params, ground=args.ground, crs=args.crs, workers=args.workers,
                             method=args.method, model=args.model, calib=args.calib)
    lines = [f"{info['frames']} frames -> {args.output}/ (frames.csv; frame sides by status {info['status_counts']})"]
    products = {key: str(info[key]) for key in ("ride_laz", "curbs", "sidewalks", "top_view", "sidewalk_width")
                if key in info}
    lines += [f"  {key}: {value}" for key, value in products.items()]
    emit_summary(args, {"mode": "ride", "frames": int(info["frames"]), "status_counts": dict(info["status_counts"]),
                        "products": products}, "\n".join(lines))
    return 0


def _require_street_frame(cloud, path, data_kind: str) -> None:
    """Refuse, in one line that says what the data is, a cloud that is not a frame from a sensor at the
    origin (an airborne tile gave 'too_few_points' and exit 0)."""
    from ..datakind import require

    require(cloud, expects="street_frame", command="roads", path=path, given=data_kind)


def _run_frame(args, src: Path, params) -> int:
    """One frame into one classified cloud."""
    from ..roads.frame_ground import ground_function
    from ..roads.frames import read_frame
    from ..roads.split import split_frame

    from .. import write
    from ..io.registry import check_writable

    out = Path(args.output)
    check_writable(out, inputs=[src])
    cloud = read_frame(src)
    cloud.check_finite(str(src))  # counted over the whole scan, before the ground filter takes its corridor
    _require_street_frame(cloud, src, args.data_kind)
    if args.method == "learned":
        return _write_learned(args, cloud, src, out)
    mask = ground_function(args.ground)(cloud)
    if args.ground == "column" and not mask.any():
        from .. import classes
        from ..errors import DataError

        raise DataError(f"{src}: --ground column found no ground classes {classes.GROUND_FAMILY} in its classification; "
                        "classify it first (curbside ground) or use --ground csf")
    result = split_frame(cloud, mask, params.split, branch=params.branch)
    cloud = result.apply(cloud)
    cloud.columns.pop("semantic_label", None)
    write(cloud, out)
    lines = [f"{src.name}: {result.status}, {int(mask.sum())} ground of {len(cloud)} points -> {out}"]
    sides = {}
    for side in result.sides.values():
        extra = f", curb at {side.curb_offset:.2f} m, {side.curb_height:.2f} m high" if side.sidewalk else ""
        lines.append(f"  {side.side}: {side.status}, sidewalk {'yes' if side.sidewalk else 'no'}{extra}")
        sides[side.side] = {"status": side.status, "sidewalk": bool(side.sidewalk),
                            **({"curb_offset_m": float(side.curb_offset), "curb_height_m": float(side.curb_height)}
                               if side.sidewalk else {})}
    emit_summary(args, {"mode": "frame", "method": "paper", "status": result.status, "points": len(cloud),
                        "ground_points": int(mask.sum()), "sides": sides, "output": str(out)}, "\n".join(lines))
    return 0


def _write_learned(args, cloud, src: Path, out: Path) -> int:
    """A frame classified point by point by the learned model (curbside.semantic), every point kept."""
    import numpy as np

    from .. import classes, semantic, write

    codes = semantic.classify(cloud, model=args.model)
    cloud["classification"] = codes
    cloud.columns.pop("semantic_label", None)
    write(cloud, out)
    counts = np.bincount(codes, minlength=256)
    shown = ", ".join(f"{classes.name_of(c)} {counts[c]}" for c in np.flatnonzero(counts))
    emit_summary(args, {"mode": "frame", "method": "learned", "points": len(cloud), "output": str(out),
                        "classes": {str(c): {"name": classes.name_of(c), "count": int(counts[c])}
                                    for c in np.flatnonzero(counts)}},
                 f"{src.name}: learned classes of {len(cloud)} points -> {out} ({shown})")
    return 0


@contextlib.contextmanager
def _notice_on_compile():
    """Say so when numba starts compiling in this process (the split's kernels are compiled on first
    use and cached), or a first run sits silent for most of a minute.

    numba's event API (``numba.core.event``, "numba:compile") reports real compilations only, not
    kernels loaded from its cache. Compilations in a ride's worker processes are not seen here.
    """
    from numba.core import event

    class _Once(event.Listener):
        said = False

        def on_start(self, ev):
            if not self.said:
                self.said = True
                print("curbside roads: compiling the road split's kernels on first use (about a minute, once; "
                      "cached after)", file=sys.stderr, flush=True)

        def on_end(self, ev):
            pass

    with event.install_listener("numba:compile", _Once()):
        yield
