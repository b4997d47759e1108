"""Ride level on real data (issue 14): `curbside roads` over SemanticKITTI sequence 00 with its poses,
both methods, scored against the labelled points of all its frames in plan view.

Sequence 00 (frames 000000-000009, one second of an urban drive) was tuned on by nothing here: the
learned model is trained on the other shared sequences (01, 02, 03, 05: frames 0 and 5 each; the
packaged model saw 00 and is not used), the paper's split runs with its defaults, and the
products' rules (:func:`curbside.roads.fusion.learned_summary`) were written before this scoring.

Truth: the ten scans' labelled points, placed with the poses (KITTI poses.txt, velodyne = Tr from
the KITTI odometry calib of sequences 00-02, :data:`TR_00`: the shared calib.txt holds P0-P3 only),
binned on a 0.2 m plan grid; a cell's class is the majority of its ground points (road = 40 road +
60 lane marking, sidewalk = 48, other ground = 44 parking, 49, 72 terrain: curbside.semantic's
mapping), "off ground" where it holds only other points. Cells without points are not scored.

Scored where the products are made: the stretch of road between the first and last frame's
station (the ride's curb lines and sidewalk polygons run from frame to frame, about 7 m here), out
to ``max_lateral`` (20 m) either side; road and sidewalk of ride.laz also over everything the scans
cover (``all``).

* sidewalk polygon IoU: cells inside the sidewalk polygons vs truth sidewalk cells;
* road / sidewalk IoU of ride.laz: each cell's majority class of the ride's classified points;
* curb lines: distance of their points (every 0.1 m) to the labelled kerb (edges between sidewalk
  cells and road or parking cells), median and 90th percentile, and the share of the labelled kerb
  within 0.5 m of a curb line (recall), per side.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/real_ride.py   # both methods: the rides 1-2 min; the first
                                                                  # run also trains the held-out model (minutes,
                                                                  # kept as /work/data/ride/model_without_00.joblib)
    .venv/bin/python benchmarks/real_ride.py --reuse              # score the last run's outputs again

Outputs go to /work/data/ride/real_{paper,learned} (the same products `curbside roads` writes).
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

DATA = Path(os.environ.get("CURBSIDE_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")) / "semantickitti"
WORK = Path("/work/data/ride")
CELL = 0.2
#: Tr (velodyne -> left camera) of KITTI odometry sequences 00, 01, 02 (and 13-21), the calib.txt's
#: ``Tr:`` line of the KITTI odometry benchmark (the shared calib.txt lacks it).
TR_00 = ("4.276802385584e-04 -9.999672484946e-01 -8.084491683471e-03 -1.198459927713e-02 "
         "-7.210626507497e-03 8.081198471645e-03 -9.999413164504e-01 -5.403984729748e-02 "
         "9.999738645903e-01 4.859485810390e-04 -7.206933692422e-03 -2.921968648686e-01")
TRAIN_SEQUENCES = ("01", "02", "03", "05")
ROAD, SIDEWALK, OTHER, OFF = 1, 2, 3, 4  # truth / prediction cell classes
KITTI_GROUND = {40: ROAD, 60: ROAD, 48: SIDEWALK, 44: OTHER, 49: OTHER, 72: OTHER}


def write_calib(seq: Path, out: Path) -> Path:
    """The sequence's calib.txt plus the Tr line, in ``out`` (never in the shared data).

    Parameters
    ----------
    seq : Path
        The sequence folder.
    out : Path
        Where the calib.txt goes.

    Returns
    -------
    Path
        The written file.
    """
    out.mkdir(parents=True, exist_ok=True)
    text = (seq / "calib.txt").read_text().rstrip("\n") + f"\nTr: {TR_00}\n"
    path = out / "calib.txt"
    path.write_text(text)
    return path


def loso_model(path: Path, retrain: bool) -> Path:
    """A learned model trained on the other shared sequences only (00 held out).

    Parameters
    ----------
    path : Path
        The model file (reused where it exists).
    retrain : bool
        Train even where it exists.

    Returns
    -------
    Path
    """
    if path.is_file() and not retrain:
        return path
    from curbside.semantic import train

    scans = [f for s in TRAIN_SEQUENCES for f in sorted((DATA / "sequences" / s / "velodyne").glob("*.bin"))]
    t0 = time.perf_counter()
    train(scans, path, description="benchmarks/real_ride.py: SemanticKITTI 01 02 03 05, 00 held out")
    print(f"trained {path} on {len(scans)} scans of {', '.join(TRAIN_SEQUENCES)} in {time.perf_counter() - t0:.0f} s")
    return path


def run_rides(seq: Path, calib: Path, model: Path, methods) -> dict:
    """`curbside roads` (run_ride) over the sequence with its KITTI poses, per method.

    Parameters
    ----------
    seq : Path
        The sequence folder.
    calib : Path
        Its calib.txt with the Tr line.
    model : Path
        The learned method's model.
    methods : list of str
        ``paper``, ``learned``.

    Returns
    -------
    dict of str to Path
        Each method's output folder.
    """
    from curbside.roads.ride import run_ride

    outs = {}
    for method in methods:
        out = WORK / f"real_{method}"
        t0 = time.perf_counter()
        run_ride(seq / "velodyne", out, seq / "poses.txt", method=method, model=model if method == "learned" else None,
                 calib=calib, workers=2)
        print(f"{method}: ride in {time.perf_counter() - t0:.0f} s -> {out}")
        outs[method] = out
    return outs


def truth_points(seq: Path, calib: Path):
    """World xyz and SemanticKITTI labels of all the sequence's scans, and the poses.

    Parameters
    ----------
    seq : Path
        The sequence folder.
    calib : Path
        Its calib.txt with the Tr line.

    Returns
    -------
    xyz : (n, 3) array
    labels : (n,) array
    poses : (frames, 4, 4) array
    """
    from curbside.io.kitti import read_bin
    from curbside.io.poses import read_kitti_poses

    poses = read_kitti_poses(seq / "poses.txt", calib)
    xyz, lab = [], []
    for i, f in enumerate(sorted((seq / "velodyne").glob("*.bin"))):
        c = read_bin(f)
        xyz.append(c.xyz @ poses.matrices[i, :3, :3].T + poses.matrices[i, :3, 3])
        lab.append(np.asarray(c["semantic_label"]) & 0xFFFF)
    return np.concatenate(xyz), np.concatenate(lab), poses.matrices


class Grid:
    """A 0.2 m plan grid over the ride's points."""

    def __init__(self, xy: np.ndarray, cell: float = CELL):
        self.cell = cell
        self.lo = np.floor(xy.min(axis=0) / cell) * cell - 5.0
        hi = xy.max(axis=0) + 5.0
        self.shape = tuple(int(v) for v in np.ceil((hi - self.lo) / cell))

    def index(self, xy: np.ndarray) -> np.ndarray:
        """Flat cell index of each plan point (clipped to the grid).

        Parameters
        ----------
        xy : (n, 2) array

        Returns
        -------
        (n,) int64 array
        """
        ij = np.floor((xy - self.lo) / self.cell).astype(np.int64)
        ij = np.clip(ij, 0, np.array(self.shape) - 1)
        return ij[:, 0] * self.shape[1] + ij[:, 1]

    def centers(self) -> np.ndarray:
        i, j = np.divmod(np.arange(self.shape[0] * self.shape[1]), self.shape[1])
        return self.lo + (np.column_stack([i, j]) + 0.5) * self.cell

    def majority(self, xy: np.ndarray, cls: np.ndarray, n_classes: int = 5) -> np.ndarray:
        """Per cell: the majority ground class (1-3), OFF where only other points, 0 where none.

        Parameters
        ----------
        xy : (n, 2) array
            Plan points.
        cls : (n,) int array
            Their cell classes (ROAD, SIDEWALK, OTHER, OFF; 0 no vote).
        n_classes : int, optional
            Class count.

        Returns
        -------
        (H, W) int array
        """
        n = self.shape[0] * self.shape[1]
        idx = self.index(xy)
        counts = np.zeros((n, n_classes), np.int64)
        np.add.at(counts, (idx, cls), 1)
        ground = counts[:, 1:4]
        out = np.where(ground.sum(1) > 0, 1 + ground.argmax(1), np.where(counts[:, OFF] > 0, OFF, 0))
        return out.reshape(self.shape)


def truth_classes(labels: np.ndarray) -> np.ndarray:
    """Cell class (KITTI_GROUND, OFF, 0 for unlabelled) of each SemanticKITTI label.

    Parameters
    ----------
    labels : (n,) int array

    Returns
    -------
    (n,) int64 array
    """
    out = np.full(labels.shape, OFF, np.int64)
    for k, v in KITTI_GROUND.items():
        out[labels == k] = v
    out[labels == 0] = 0  # unlabelled: no vote
    return out


def predicted_classes(codes: np.ndarray) -> np.ndarray:
    """Cell class (ROAD, SIDEWALK, OTHER, OFF) of each curbside code.

    Parameters
    ----------
    codes : (n,) int array

    Returns
    -------
    (n,) int64 array
    """
    from curbside import classes as C

    out = np.full(codes.shape, OFF, np.int64)
    out[codes == C.ROAD] = ROAD
    out[codes == C.ROAD_MARKING] = ROAD
    out[codes == C.SIDEWALK] = SIDEWALK
    out[np.isin(codes, (C.GROUND, C.CURB))] = OTHER
    return out


def stretch_mask(grid: Grid, poses: np.ndarray, max_lateral: float, extend: float = 0.0) -> np.ndarray:
    """Cells between the first and last frame's station (along the poses' course; ``extend`` metres
    further each way, straight on), within max_lateral.

    Parameters
    ----------
    grid : Grid
    poses : (frames, 4, 4) array
    max_lateral : float
        Largest distance from the course, m.
    extend : float, optional
        Metres past the first and last pose, m.

    Returns
    -------
    (H, W) bool array
    """
    from curbside.roads.track import road_track, track_arc

    track, _ = road_track(poses)
    arc = track_arc(track)
    dense = np.linspace(0, arc[-1], max(int(arc[-1] / 0.1), 2))
    line = np.column_stack([np.interp(dense, arc, track[:, k]) for k in (0, 1)])
    if extend > 0:
        t0, t1 = line[1] - line[0], line[-1] - line[-2]
        steps = np.arange(1, int(extend / 0.1) + 1)[:, None] * 0.1
        line = np.vstack([line[0] - steps[::-1] * t0 / np.linalg.norm(t0), line,
                          line[-1] + steps * t1 / np.linalg.norm(t1)])
    c = grid.centers()
    from scipy.spatial import cKDTree

    dist, k = cKDTree(line).query(c)
    t = np.gradient(line, axis=0)[k]
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    along = np.sum((c - line[k]) * t, axis=1)
    inside = (dist <= max_lateral) & ~(((k == 0) & (along < -1e-9)) | ((k == len(line) - 1) & (along > 1e-9)))
    return inside.reshape(grid.shape)


def iou(pred: np.ndarray, truth: np.ndarray) -> float:
    """Intersection over union of two masks (NaN where both are empty).

    Parameters
    ----------
    pred, truth : bool arrays

    Returns
    -------
    float
    """
    union = np.sum(pred | truth)
    return float(np.sum(pred & truth) / union) if union else float("nan")


def polygon_cells(grid: Grid, features: list[dict]) -> np.ndarray:
    """Cells whose centre lies in a sidewalk polygon.

    Parameters
    ----------
    grid : Grid
    features : list of dict
        GeoJSON polygon features.

    Returns
    -------
    (H, W) bool array
    """
    from matplotlib.path import Path as MPath

    c = grid.centers()
    inside = np.zeros(len(c), bool)
    for f in features:
        ring = np.asarray(f["geometry"]["coordinates"][0])[:, :2]
        inside |= MPath(ring).contains_points(c)
    return inside.reshape(grid.shape)


def kerb_points(grid: Grid, truth: np.ndarray) -> np.ndarray:
    """Midpoints of the edges between truth sidewalk cells and road or parking/other ground cells.

    Parameters
    ----------
    grid : Grid
    truth : (H, W) int array
        Truth cell classes.

    Returns
    -------
    (k, 2) array
    """
    walk = truth == SIDEWALK
    low = (truth == ROAD) | (truth == OTHER)
    c = grid.centers().reshape(grid.shape + (2,))
    pts = []
    for di, dj in ((1, 0), (0, 1)):
        a, b = walk[: walk.shape[0] - di, : walk.shape[1] - dj], low[di:, dj:]
        a2, b2 = low[: low.shape[0] - di, : low.shape[1] - dj], walk[di:, dj:]
        edge = (a & b) | (a2 & b2)
        pts.append(0.5 * (c[: c.shape[0] - di, : c.shape[1] - dj][edge] + c[di:, dj:][edge]))
    return np.concatenate(pts)


def curb_scores(lines: list[dict], kerb: np.ndarray, reach: float = 0.5) -> dict:
    """Median / p90 distance of curb line points (every 0.1 m) to the labelled kerb, and the kerb's recall.

    Parameters
    ----------
    lines : list of dict
        GeoJSON line features.
    kerb : (k, 2) array
        Labelled kerb points.
    reach : float, optional
        A kerb point within this of a line counts as found, m.

    Returns
    -------
    dict
        median_m, p90_m, kerb_recall, line_m.
    """
    from scipy.spatial import cKDTree

    pts = []
    for f in lines:
        v = np.asarray(f["geometry"]["coordinates"])[:, :2]
        for a, b in zip(v[:-1], v[1:]):
            n = max(int(np.linalg.norm(b - a) / 0.1), 1)
            pts.append(a + (b - a) * np.linspace(0, 1, n, endpoint=False)[:, None])
    if not pts or not len(kerb):
        return {"median_m": float("nan"), "p90_m": float("nan"), "kerb_recall": 0.0, "line_m": 0.0}
    pts = np.concatenate(pts)
    d = cKDTree(kerb).query(pts)[0]
    back = cKDTree(pts).query(kerb)[0]
    return {"median_m": float(np.median(d)), "p90_m": float(np.percentile(d, 90)),
            "kerb_recall": float(np.mean(back <= reach)), "line_m": 0.1 * len(pts)}


def score(out: Path, grid: Grid, truth: np.ndarray, stretch: np.ndarray, corridor: np.ndarray, poses: np.ndarray) -> dict:
    """The figures of one method's OUT folder.

    Parameters
    ----------
    out : Path
        The method's ride output.
    grid : Grid
    truth : (H, W) int array
        Truth cell classes.
    stretch, corridor : (H, W) bool arrays
        The scored areas.
    poses : (frames, 4, 4) array

    Returns
    -------
    dict
    """
    import curbside

    ride = curbside.read(out / "ride.laz")
    pred = grid.majority(ride.xyz[:, :2], predicted_classes(np.asarray(ride["classification"])))
    scored = truth > 0
    res = {}
    for where, m in (("stretch", scored & stretch), ("corridor", scored & corridor), ("all", scored & (pred > 0))):
        res[f"road_iou_{where}"] = iou((pred == ROAD) & m, (truth == ROAD) & m)
        res[f"sidewalk_iou_{where}"] = iou((pred == SIDEWALK) & m, (truth == SIDEWALK) & m)
    walks = json.loads((out / "sidewalks.geojson").read_text())["features"]
    poly = polygon_cells(grid, walks)
    m = scored & stretch
    res["sidewalk_polygon_iou"] = iou(poly & m, (truth == SIDEWALK) & m)
    res["sidewalk_polygon_m2"] = float(np.sum(poly) * CELL * CELL)
    curbs = json.loads((out / "curbs.geojson").read_text())["features"]
    kerb = kerb_points(grid, np.where(stretch, truth, 0))
    for side in ("left", "right"):
        lines = [f for f in curbs if f["properties"]["side"] == side]
        kerb_side = kerb[_side_of(kerb, poses) == side] if len(kerb) else kerb
        res[f"curb_{side}"] = curb_scores(lines, kerb_side)
    return res


def _side_of(xy: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """'left' / 'right' of each point relative to the nearest pose's heading."""
    from scipy.spatial import cKDTree

    k = cKDTree(poses[:, :2, 3]).query(xy)[1]
    fwd = poses[k, :2, 0]
    rel = xy - poses[k, :2, 3]
    return np.where(fwd[:, 0] * rel[:, 1] - fwd[:, 1] * rel[:, 0] > 0, "left", "right")


def main(argv=None) -> int:
    """Run the rides and print (and with --json write) the figures.

    Parameters
    ----------
    argv : list of str, optional
        The command line; None: ``sys.argv``.

    Returns
    -------
    int
        Exit status.
    """
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sequence", default="00")
    ap.add_argument("--methods", default="paper,learned")
    ap.add_argument("--reuse", action="store_true", help="score the outputs of the last run, do not rerun")
    ap.add_argument("--retrain", action="store_true", help="retrain the held-out model")
    ap.add_argument("--json", help="also write the figures here")
    args = ap.parse_args(argv)
    seq = DATA / "sequences" / args.sequence
    calib = write_calib(seq, WORK / f"kitti{args.sequence}")
    methods = args.methods.split(",")
    if args.reuse:
        outs = {m: WORK / f"real_{m}" for m in methods}
    else:
        model = loso_model(WORK / f"model_without_{args.sequence}.joblib", args.retrain) if "learned" in methods else None
        outs = run_rides(seq, calib, model, methods)
    xyz, labels, poses = truth_points(seq, calib)
    grid = Grid(xyz[:, :2])
    truth = grid.majority(xyz[:, :2], truth_classes(labels))
    stretch = stretch_mask(grid, poses, 20.0)
    corridor = stretch_mask(grid, poses, 20.0, extend=20.0)
    figures = {m: score(o, grid, truth, stretch, corridor, poses) for m, o in outs.items()}
    area = {k: np.sum(v & (truth > 0)) * CELL * CELL for k, v in (("stretch", stretch), ("corridor", corridor))}
    print(f"\nSemanticKITTI {args.sequence}, {len(poses)} frames, 0.2 m plan grid; stretch = between the first and "
          f"last frame's station, 20 m either side ({area['stretch']:.0f} m2 scored); corridor = the stretch 20 m longer "
          f"each way ({area['corridor']:.0f} m2); all = every cell the scans hit")
    head = ("method", "road IoU stretch / corridor / all", "sidewalk IoU stretch / corridor / all", "sidewalk polygon IoU",
            "curb L median/p90 m, recall", "curb R median/p90 m, recall")
    print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    for m, f in figures.items():
        cl, cr = f["curb_left"], f["curb_right"]
        print(f"| {m} | {f['road_iou_stretch']:.3f} / {f['road_iou_corridor']:.3f} / {f['road_iou_all']:.3f} | "
              f"{f['sidewalk_iou_stretch']:.3f} / {f['sidewalk_iou_corridor']:.3f} / {f['sidewalk_iou_all']:.3f} | "
              f"{f['sidewalk_polygon_iou']:.3f} | "
              f"{cl['median_m']:.2f}/{cl['p90_m']:.2f}, {cl['kerb_recall']:.2f} | "
              f"{cr['median_m']:.2f}/{cr['p90_m']:.2f}, {cr['kerb_recall']:.2f} |")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
