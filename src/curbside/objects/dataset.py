"""Labelled object sets (features + class labels) from simulated scenes and real labelled scans.

An object set comes from running the same segmentation and features as inference and labelling
each segmented object by the majority truth class of its points (``purity`` = that majority's
share), so a model trains on what it will see: over- and under-segmented pieces included.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import classes as C
from ..errors import DataError, InputFileError
from .features import EXTENDED_FEATURES, feature_columns, object_features
from .segment import SegmentParams, segment_objects

log = logging.getLogger(__name__)

# Truth codes that are not objects (the segmentation should have called them ground).
GROUND_TRUTH_CODES = (C.GROUND, 3, C.ROAD, C.SIDEWALK, C.CURB, C.ROAD_MARKING)
# Curbside truth code -> object class label (the classes the classifiers learn).
_TRUTH_TO_OBJECT = {C.TREE: C.TREE, C.BUSH: C.BUSH, C.POLE: C.POLE, C.PEDESTRIAN: C.PEDESTRIAN,
                    C.WALL: C.WALL, C.BUILDING: C.WALL, C.VEHICLE: C.VEHICLE}

# SemanticKITTI label -> curbside code (vegetation is split by height in :func:`semantickitti_to_curbside`).
SEMANTICKITTI_MAP = {
    10: C.VEHICLE, 13: C.VEHICLE, 18: C.VEHICLE, 20: C.VEHICLE,
    252: C.VEHICLE, 256: C.VEHICLE, 257: C.VEHICLE, 258: C.VEHICLE, 259: C.VEHICLE,
    30: C.PEDESTRIAN, 254: C.PEDESTRIAN,
    40: C.ROAD, 44: C.ROAD, 48: C.SIDEWALK, 49: C.GROUND, 60: C.ROAD_MARKING, 72: C.GROUND,
    50: C.WALL, 51: C.WALL, 52: C.WALL,
    71: C.TREE, 80: C.POLE, 81: C.POLE,
}
SEMANTICKITTI_VEGETATION = 70
TREE_MIN_HEIGHT = 2.0  # vegetation higher above ground is tree, lower is bush


@dataclass
class ObjectDataset:
    """``X`` (n, F) features named ``feature_names``; ``y`` curbside class codes; ``source`` scene of each object."""

    X: np.ndarray
    y: np.ndarray
    feature_names: tuple[str, ...] = EXTENDED_FEATURES
    source: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U32"))
    purity: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self):
        self.X = np.asarray(self.X, dtype=np.float64).reshape(-1, len(self.feature_names))
        self.y = np.asarray(self.y, dtype=np.int64)
        n = len(self.X)
        if len(self.y) != n:
            raise DataError(f"object set has {n} feature rows but {len(self.y)} labels")
        self.source = np.asarray(self.source if len(self.source) else np.full(n, ""), dtype="<U32")
        self.purity = np.asarray(self.purity if len(self.purity) else np.ones(n), dtype=np.float64)

    def __len__(self) -> int:
        return len(self.y)

    def matrix(self, names="extended") -> np.ndarray:
        """The feature columns ``names`` (a feature set's name or a sequence of feature names), in that order."""
        return feature_columns(self.X, self.feature_names, names,
                               lambda missing: f"object set lacks features {', '.join(missing)}; rebuild it with "
                                               "`curbside objects dataset`")

    def subset(self, index) -> "ObjectDataset":
        """The objects at ``index`` (indices or a boolean mask), with their sources and purities."""
        return ObjectDataset(self.X[index], self.y[index], self.feature_names, self.source[index], self.purity[index])

    @staticmethod
    def concat(sets) -> "ObjectDataset":
        """One set of all the non-empty ``sets``, in the first one's feature columns."""
        sets = [s for s in sets if len(s)]
        if not sets:
            return ObjectDataset(np.zeros((0, len(EXTENDED_FEATURES))), np.zeros(0))
        names = sets[0].feature_names
        return ObjectDataset(np.concatenate([s.matrix(names) for s in sets]), np.concatenate([s.y for s in sets]),
                             names, np.concatenate([s.source for s in sets]), np.concatenate([s.purity for s in sets]))

    def class_counts(self) -> dict[int, int]:
        """Objects per class code."""
        codes, counts = np.unique(self.y, return_counts=True)
        return {int(c): int(n) for c, n in zip(codes, counts)}

    # -- files ---------------------------------------------------------------------------------
    def save(self, path) -> Path:
        """Write as ``.npz`` (exact) or ``.csv`` (one row per object, a header of feature names)."""
        from ..io import atomic_output

        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in (".npz", ".csv"):
            raise InputFileError(f"{path}: object sets are written as .npz or .csv")
        with atomic_output(path) as tmp:
            if suffix == ".npz":
                with open(tmp, "wb") as fh:
                    np.savez_compressed(fh, X=self.X, y=self.y, feature_names=np.asarray(self.feature_names),
                                        source=self.source, purity=self.purity)
            else:
                with open(tmp, "w", encoding="utf-8") as fh:
                    fh.write(",".join(["label", "class", "source", "purity", *self.feature_names]) + "\n")
                    for row, label, src, pur in zip(self.X, self.y, self.source, self.purity):
                        vals = ",".join(f"{v:.9g}" for v in row)
                        fh.write(f"{int(label)},{_class_name(label)},{src},{pur:.4f},{vals}\n")
        return path

    @staticmethod
    def load(path) -> "ObjectDataset":
        """Read a set written by :meth:`save` (.npz or .csv); anything else is an InputFileError."""
        path = Path(path)
        if not path.is_file():
            raise InputFileError(f"{path}: no such object set")
        suffix = path.suffix.lower()
        try:
            if suffix == ".npz":
                with np.load(path, allow_pickle=False) as z:
                    return ObjectDataset(z["X"], z["y"], tuple(str(n) for n in z["feature_names"]), z["source"], z["purity"])
            if suffix == ".csv":
                with open(path, encoding="utf-8") as fh:
                    header = fh.readline().strip().split(",")
                    if header[:4] != ["label", "class", "source", "purity"]:
                        raise InputFileError(f"{path}: not a curbside object set (header {header[:4]})")
                    rows = [line.rstrip("\n").split(",") for line in fh if line.strip()]
                y = np.array([int(r[0]) for r in rows], dtype=np.int64)
                src = np.array([r[2] for r in rows], dtype="<U32")
                pur = np.array([float(r[3]) for r in rows])
                X = np.array([[float(v) for v in r[4:]] for r in rows]).reshape(len(rows), len(header) - 4)
                return ObjectDataset(X, y, tuple(header[4:]), src, pur)
        except (KeyError, ValueError, OSError) as exc:
            raise InputFileError(f"{path}: not a readable object set ({type(exc).__name__}: {exc})") from None
        raise InputFileError(f"{path}: object sets are .npz or .csv files")


def _class_name(code) -> str:
    return "other" if int(code) == C.UNCLASSIFIED else C.name_of(int(code))


def truth_to_object_class(codes) -> np.ndarray:
    """Curbside truth codes -> object labels: the 6 object classes, 0 for ground, 1 (other) for the rest."""
    codes = np.asarray(codes, dtype=np.int64)
    lut = np.full(256, C.UNCLASSIFIED, dtype=np.int64)
    for k, v in _TRUTH_TO_OBJECT.items():
        lut[k] = v
    for g in GROUND_TRUTH_CODES:
        lut[g] = 0
    return lut[np.clip(codes, 0, 255)]


def label_objects(instance, truth_class, n_objects: int | None = None):
    """Majority object label of every object 1..n_objects and its purity (share of its points).

    Points whose truth is ground count as "other" only when an object is mostly ground points.
    """
    instance = np.asarray(instance)
    lab = truth_to_object_class(truth_class)
    n_objects = int(instance.max()) if n_objects is None else n_objects
    on = instance > 0
    classes = np.array([0, C.UNCLASSIFIED, *sorted(set(_TRUTH_TO_OBJECT.values()))])
    col = np.searchsorted(classes, lab[on])
    table = np.bincount((instance[on].astype(np.int64) - 1) * len(classes) + col,
                        minlength=n_objects * len(classes)).reshape(n_objects, len(classes))
    total = table.sum(axis=1)
    best = table.argmax(axis=1)
    label = classes[best]
    label = np.where(label == 0, C.UNCLASSIFIED, label)  # a segmented "object" of ground points is clutter
    purity = table[np.arange(n_objects), best] / np.maximum(total, 1)
    return label, purity


def objects_from_cloud(xyz, truth_class, params: SegmentParams | None = None, source: str = "",
                       min_purity: float = 0.5, segmentation=None) -> ObjectDataset:
    """Segment a labelled cloud and return its objects' features with majority truth labels.

    ``segmentation`` (a :class:`Segmentation` of the same points) skips the segmentation step.

    Parameters
    ----------
    xyz : Cloud or array (N, 3)
        The points.
    truth_class : array of int (N,)
        Curbside class code per point.
    params : SegmentParams, optional
        The segmentation's parameters (those of ``segmentation`` when it is given).
    source : str
        Name of the scene, kept per object.
    min_purity : float
        Objects whose majority label holds a smaller share of their points are dropped.
    segmentation : Segmentation, optional
        A segmentation of the same points.

    Returns
    -------
    ObjectDataset
        The extended features, majority label, source and purity of each object kept.
    """
    params = params or SegmentParams()
    xyz = getattr(xyz, "xyz", xyz)
    truth_class = np.asarray(truth_class)
    if len(truth_class) != len(xyz):
        raise DataError(f"{len(xyz)} points but {len(truth_class)} truth labels")
    seg = segmentation if segmentation is not None else segment_objects(xyz, params)
    params = seg.params
    feats = object_features(xyz, seg.instance, seg.n_objects, params.cell_size, seg.height_above_ground)
    if len(feats) == 0:
        return ObjectDataset(np.zeros((0, len(EXTENDED_FEATURES))), np.zeros(0))
    label, purity = label_objects(seg.instance, truth_class, seg.n_objects)
    label, purity = label[feats.ids - 1], purity[feats.ids - 1]
    keep = purity >= min_purity
    return ObjectDataset(feats.values[keep], label[keep], feats.names, np.full(int(keep.sum()), source, dtype="<U32"),
                         purity[keep])


# -- SemanticKITTI --------------------------------------------------------------------------------
def semantickitti_to_curbside(semantic, height_above_ground) -> np.ndarray:
    """SemanticKITTI labels (low 16 bits) -> curbside codes; vegetation by height: tree above 2 m, else bush."""
    semantic = np.asarray(semantic, dtype=np.int64) & 0xFFFF
    lut = np.full(max(int(semantic.max(initial=0)) + 1, 260), C.UNCLASSIFIED, dtype=np.int64)
    for k, v in SEMANTICKITTI_MAP.items():
        lut[k] = v
    codes = lut[semantic]
    veg = semantic == SEMANTICKITTI_VEGETATION
    codes[veg] = np.where(np.asarray(height_above_ground)[veg] > TREE_MIN_HEIGHT, C.TREE, C.BUSH)
    return codes.astype(np.uint8)


def read_semantickitti(bin_path, label_path=None):
    """(xyz (N,3), semantic (N,), instance (N,)) of a SemanticKITTI scan, read with numpy."""
    bin_path = Path(bin_path)
    if label_path is None:
        label_path = bin_path.parent.parent / "labels" / (bin_path.stem + ".label")
    label_path = Path(label_path)
    for p in (bin_path, label_path):
        if not p.is_file():
            raise InputFileError(f"{p}: no such file")
    raw = np.fromfile(bin_path, dtype=np.float32)
    if raw.size % 4:
        raise InputFileError(f"{bin_path}: size is not a multiple of 16 bytes; not a KITTI velodyne scan")
    xyz = raw.reshape(-1, 4)[:, :3].astype(np.float64)
    labels = np.fromfile(label_path, dtype=np.uint32)
    if len(labels) != len(xyz):
        raise InputFileError(f"{label_path}: {len(labels)} labels for {len(xyz)} points")
    return xyz, (labels & 0xFFFF).astype(np.int64), (labels >> 16).astype(np.int64)


def from_semantickitti(bin_path, label_path=None, params: SegmentParams | None = None,
                       min_purity: float = 0.5) -> ObjectDataset:
    """Objects of one SemanticKITTI scan labelled by its point labels (mapped to curbside classes).

    Parameters
    ----------
    bin_path : str or Path
        The velodyne ``.bin`` scan.
    label_path : str or Path, optional
        Its ``.label`` file (default ``../labels/<stem>.label`` beside the scan's folder).
    params : SegmentParams, optional
        The segmentation's parameters.
    min_purity : float
        As in :func:`objects_from_cloud`.

    Returns
    -------
    ObjectDataset
        The scan's objects, their source the scan's file stem.
    """
    params = params or SegmentParams()
    xyz, semantic, _ = read_semantickitti(bin_path, label_path)
    seg = segment_objects(xyz, params)
    truth = semantickitti_to_curbside(semantic, seg.height_above_ground)
    return objects_from_cloud(xyz, truth, params, source=Path(bin_path).stem, min_purity=min_purity, segmentation=seg)


# -- simulated streets ------------------------------------------------------------------------------
def simulated_scene(seed: int, length: float = 100.0, sensor: str = "varied"):
    """A simulated street scan as a Cloud with ``classification`` and ``instance`` truth columns.

    ``sensor="street_scan"`` uses ``curbside.simulate.scan.street_scan`` (the simulator's own merged
    ride); ``"varied"`` (the default, for training and evaluation) scans the simulated street with a
    rotating multi-beam scanner whose beams, field of view, height and stand-off are drawn per seed,
    from dense mobile mapping to a single KITTI-like HDL-64 sweep, so a model learns objects rather
    than one sensor's sampling.
    """
    if sensor == "street_scan":
        try:
            from ..simulate.scan import street_scan
        except ImportError:
            sensor = "varied"
        else:
            return street_scan(seed, length=length)
    if sensor != "varied":
        from ..errors import ParameterError

        raise ParameterError(f"unknown sensor {sensor!r}; use 'varied' or 'street_scan'")
    try:
        from ..simulate.scene import generate_street
    except ImportError as exc:
        raise DataError(f"the street simulator is not available ({exc}); build object sets from labelled scans") from None
    return _varied_scan(generate_street(seed, length=length, params=_busy_params(seed)), seed)


def simulated_sweeps(seed: int, length: float = 100.0, spacing: float = 20.0) -> list:
    """Single KITTI-like sweeps (HDL-64 beam layout, -24.3..+2 deg, 1.6-2.0 m high) along a simulated street.

    Each sweep is its own cloud, so objects appear as one sweep sees them: one-sided, sparse with
    range, and cut at the top where the beams end.
    """
    from ..cloud import Cloud
    from ..simulate.scene import generate_street

    scene = generate_street(seed, length=length, params=_busy_params(seed))
    rng = np.random.default_rng([seed, 777])
    el = np.radians(np.r_[np.linspace(-24.33, -8.53, 32), np.linspace(-8.33, 2.0, 32)])
    az = np.radians(np.arange(0.0, 360.0, 0.17))
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.column_stack([(np.cos(E) * np.cos(A)).ravel(), (np.cos(E) * np.sin(A)).ravel(), np.sin(E).ravel()])
    out = []
    for s in np.arange(rng.uniform(0, spacing), length, spacing):
        pos, _, normal = scene.road_frame([s])
        origin = pos[0] + np.r_[rng.uniform(-1.5, 1.5) * normal[0], rng.uniform(1.6, 2.0)]
        hits = scene.raycast(np.broadcast_to(origin, d.shape), d, max_range=80.0, time=float(rng.uniform(0, 5)))
        h = hits.hit
        xyz = hits.point[h] + rng.normal(0.0, 0.02, (int(h.sum()), 3))
        out.append(Cloud(xyz, {"classification": hits.classification[h], "instance": hits.instance[h]},
                         crs=getattr(scene, "crs", None), meta={"source": f"simulated sweep seed {seed} s={s:.0f} m"}))
    return out


def _busy_params(seed: int):
    from ..simulate.scene import StreetParams

    rng = np.random.default_rng([seed, 17])
    # A busy street: more objects per scan than the simulator's defaults, so object sets fill fast.
    return StreetParams(trees_per_100m=float(rng.uniform(6, 16)), bushes_per_100m=float(rng.uniform(4, 12)),
                        poles_per_100m=float(rng.uniform(5, 12)), pedestrians_per_100m=float(rng.uniform(4, 12)),
                        parked_per_100m=float(rng.uniform(2, 8)))


def _varied_scan(scene, seed: int):
    from ..cloud import Cloud

    rng = np.random.default_rng([seed, 4242])
    rings = int(rng.choice([16, 32, 64]))
    top = float(rng.choice([2.0, 10.0, 15.0]))  # 2 deg: an HDL-64 that cuts tall objects, as in KITTI
    bottom = float(rng.uniform(-25.0, -15.0))
    spacing = float(rng.choice([1.5, 3.0, 6.0, 15.0]))
    height = float(rng.uniform(1.7, 2.5))
    az_step = float(rng.choice([0.2, 0.4])) if rings <= 32 else 0.4
    lateral = float(rng.uniform(-1.5, 1.5))
    s = np.arange(rng.uniform(0, spacing), scene.length, spacing)
    pos, _, normal = scene.road_frame(s)
    origins = pos + np.column_stack([lateral * normal, np.full(len(s), height)])
    el = np.radians(np.linspace(bottom, top, rings))
    az = np.radians(np.arange(0.0, 360.0, az_step))
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.column_stack([(np.cos(E) * np.cos(A)).ravel(), (np.cos(E) * np.sin(A)).ravel(), np.sin(E).ravel()])
    parts = []
    for k in range(0, len(origins), 8):  # bounded memory per batch of positions
        o = origins[k:k + 8]
        hits = scene.raycast(np.repeat(o, len(d), axis=0), np.tile(d, (len(o), 1)), max_range=50.0)
        h = hits.hit
        noise = rng.normal(0.0, 0.015, (int(h.sum()), 3))
        parts.append((hits.point[h] + noise, hits.classification[h], hits.instance[h]))
    xyz = np.concatenate([p[0] for p in parts])
    return Cloud(xyz, {"classification": np.concatenate([p[1] for p in parts]),
                       "instance": np.concatenate([p[2] for p in parts])},
                 crs=getattr(scene, "crs", None),
                 meta={"source": f"simulated street seed {seed}", "sensor": f"{rings} beams {bottom:.0f}..{top:.0f} deg, "
                       f"every {spacing} m, {height:.1f} m high"})


def from_simulation(seeds, length: float = 100.0, params: SegmentParams | None = None,
                    min_purity: float = 0.5, progress: bool = False, sweeps: bool = True,
                    sensor: str = "varied") -> ObjectDataset:
    """Objects of simulated streets labelled by the simulator's truth: per seed, one merged scan
    of varied sensor and (``sweeps``) single KITTI-like sweeps every 20 m.

    Parameters
    ----------
    seeds : iterable of int
        One simulated street per seed.
    length : float
        Street length, m.
    params : SegmentParams, optional
        The segmentation's parameters.
    min_purity : float
        As in :func:`objects_from_cloud`.
    progress : bool
        Report progress over the seeds.
    sweeps : bool
        Add the single sweeps of each street.
    sensor : str
        The merged scan's sensor (:func:`simulated_scene`).

    Returns
    -------
    ObjectDataset
        All the objects, their source ``sim<seed>`` (and ``sim<seed>s<k>`` for sweep k).
    """
    seeds = list(seeds)
    it = seeds
    if progress:
        from ..progress import progress as _progress

        it = _progress(seeds, total=len(seeds), description="simulated scenes")
    sets = []
    for seed in it:
        cloud = simulated_scene(int(seed), length, sensor)
        sets.append(objects_from_cloud(cloud.xyz, cloud["classification"], params, source=f"sim{seed}",
                                       min_purity=min_purity))
        if sweeps:
            for k, sweep in enumerate(simulated_sweeps(int(seed), length)):
                sets.append(objects_from_cloud(sweep.xyz, sweep["classification"], params, source=f"sim{seed}s{k}",
                                               min_purity=min_purity))
    return ObjectDataset.concat(sets)


def paper_mix(dataset: ObjectDataset, seed: int = 0, total: int = 1000) -> ObjectDataset:
    """Draw the paper's experiment: 1,000 objects, 286 walls, 109 poles, 43 pedestrians, 416 trees, 146 bushes."""
    mix = {C.WALL: 286, C.POLE: 109, C.PEDESTRIAN: 43, C.TREE: 416, C.BUSH: 146}
    scale = total / 1000.0
    rng = np.random.default_rng(seed)
    take = []
    for code, n in mix.items():
        n = int(round(n * scale))
        pool = np.flatnonzero(dataset.y == code)
        if len(pool) < n:
            raise DataError(f"the paper's mix needs {n} {_class_name(code)} objects but the object set has {len(pool)}; "
                            "build it from more scenes")
        take.append(rng.choice(pool, n, replace=False))
    return dataset.subset(np.sort(np.concatenate(take)))
