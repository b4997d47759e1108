"""Seed paper 002's Tables 3 and 4 for ``curbside harmonise`` runs on simulated scans, and the DTM check.

Table 3 (per source: points, mean 2-D density, average spacing) comes from the run's report.
Table 4 per run:

* relative accuracy of the local data: RMS vertical deviation of the registered carriageway
  points from the plane through the marking corners (the paper's "fictitious linear plane");
  the same figure for the true positions is the floor a perfect registration would reach (the
  road is crowned, not flat);
* road-marking transformation: RMSE 3D of the control-point residuals, and leave-one-out;
* ICP cloud-to-cloud average difference: the registered scan's ground, moved by point-to-plane
  ICP onto the national ground, then the mean distance to the national surface (local planes of
  8 neighbours, :func:`curbside.harmonise.compare.cloud_to_cloud`); before ICP too.

The simulator's truth (``transform.json``: the true local-to-national transform and the IMU
drift) also gives every registered point's true position: the RMSE 3D over all points.

:func:`dtm_holdout` is the DTM figure on real data: a share of the ground points (seeded) is
held out of the DTM and the RMSE of the DTM at those points is reported, with a TIN of the same
points (linear interpolation on a Delaunay triangulation) as the baseline.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..classes import GROUND_FAMILY, ROAD, ROAD_MARKING
from ..errors import DataError, InputFileError

CARRIAGEWAY = (ROAD, ROAD_MARKING)


def load_report(run_dir) -> dict:
    """The ``report.json`` of a ``curbside harmonise`` output folder ``run_dir``; InputFileError when it has none."""
    path = Path(run_dir) / "report.json"
    if not path.is_file():
        raise InputFileError(f"{run_dir}: no report.json; give a folder written by curbside harmonise")
    return json.loads(path.read_text(encoding="utf-8"))


def truth_positions(scan, truth_dir) -> np.ndarray | None:
    """True national coordinates of every scan point (simulator's transform.json), None when absent."""
    from ..simulate.phone import load_transform

    path = Path(truth_dir) / "transform.json"
    if not path.is_file():
        return None
    m, drift, _ = load_transform(path)
    local = drift.remove(scan.xyz, scan["gps_time"])
    return local @ m[:3, :3].T + m[:3, 3]


def registered_positions(scan, report: dict) -> np.ndarray:
    """The scan's points as the run registered them (the scan itself when the run had no registration)."""
    if "registration" not in report:
        return scan.xyz
    from ..registration import Registration

    reg = Registration.from_json(report["registration"])
    return reg.apply(scan.xyz, scan["gps_time"] if reg.drift is not None else None)


def marking_corners(run_dir) -> np.ndarray:
    """Accepted marking corners (national CRS) from the run's markings product: ``markings.gpkg``
    (read with pyogrio), RFC 7946 ``markings.geojson`` (WGS 84, back to the registration's CRS) or
    an older run's GeoJSON in the national CRS; (0, 3) when the run wrote none."""
    run_dir = Path(run_dir)
    for name in ("markings.gpkg", "markings.geojson"):
        path = run_dir / name
        if path.is_file():
            break
    else:
        return np.zeros((0, 3))
    if path.suffix == ".gpkg":
        import pyogrio
        import shapely

        frame = pyogrio.read_dataframe(path)
        if "status" not in frame.columns:  # no markings: an empty layer has no fields
            return np.zeros((0, 3))
        rings = [np.asarray(shapely.get_exterior_ring(g).coords, np.float64)[:-1]
                 for g, status in zip(frame.geometry, frame["status"]) if status == "accepted"]
        return np.concatenate(rings) if rings else np.zeros((0, 3))
    doc = json.loads(path.read_text(encoding="utf-8"))
    rings = [np.asarray(f["geometry"]["coordinates"][0], np.float64)[:-1] for f in doc["features"]
             if f["properties"].get("status") == "accepted"]
    corners = np.concatenate(rings) if rings else np.zeros((0, 3))
    if "crs" not in doc and len(corners):
        corners = _from_rfc7946(corners, run_dir, path)
    return corners


def _from_rfc7946(lonlat_h: np.ndarray, run_dir: Path, path: Path) -> np.ndarray:
    """RFC 7946 positions (longitude, latitude, ellipsoidal height) in the registration's CRS."""
    from pyproj import CRS, Transformer

    from ..errors import FormatError

    wkt = (load_report(run_dir).get("registration") or {}).get("crs")
    if not wkt or lonlat_h.shape[1] < 3:
        raise FormatError(f"{path}: RFC 7946 markings without heights or without a registration CRS in report.json; "
                          "run curbside harmonise with the default --vector-format gpkg to evaluate the markings")
    to_national = Transformer.from_crs("EPSG:4979", CRS.from_user_input(wkt), always_xy=True)
    return np.column_stack(to_national.transform(lonlat_h[:, 0], lonlat_h[:, 1], lonlat_h[:, 2]))


def icp_c2c(scan_ground: np.ndarray, national_ground: np.ndarray, seed: int = 0, points: int = 100_000) -> dict:
    """C2C of the scan's ground to the national ground before and after point-to-plane ICP.

    Parameters
    ----------
    scan_ground : (n, 3) array
        The registered scan's ground points.
    national_ground : (m, 3) array
        The national cloud's ground points (the ICP target).
    seed : int
        Seed of the subsample of the scan.
    points : int
        Most scan points sampled for the ICP.

    Returns
    -------
    dict
        ``before_icp`` and ``after_icp`` C2C statistics, ``icp_translation`` (3,) and the ICP's statistics.
    """
    from ..harmonise.compare import cloud_to_cloud
    from ..registration import apply_transform, estimate_normals, icp_point_to_plane

    rng = np.random.default_rng(seed)
    src = scan_ground[rng.choice(len(scan_ground), min(points, len(scan_ground)), replace=False)]
    before = cloud_to_cloud(src, national_ground)
    centre = national_ground.mean(axis=0)  # ICP in a local frame: national coordinates are 1e5 m
    dst = national_ground - centre
    T, stats = icp_point_to_plane(src - centre, dst, estimate_normals(dst), max_distance=0.5)
    moved = apply_transform(T, src - centre) + centre
    after = cloud_to_cloud(moved, national_ground)
    return {"before_icp": {k: v for k, v in before.items() if k != "distances"},
            "after_icp": {k: v for k, v in after.items() if k != "distances"},
            "icp_translation": T[:3, 3].tolist(), "icp": stats.to_json() if hasattr(stats, "to_json") else str(stats)}


def evaluate_run(run_dir, truth_dir=None) -> dict:
    """Table 3 and Table 4 of one harmonise run on a simulated scan (truth beside the scan or in ``truth_dir``)."""
    import curbside
    from ..harmonise.compare import plane_deviation

    report = load_report(run_dir)
    scan_path = Path(report["inputs"]["scan"])
    truth_dir = Path(truth_dir) if truth_dir else scan_path.parent
    scan = curbside.read(scan_path)
    reg = registered_positions(scan, report)
    truth = truth_positions(scan, truth_dir) if "registration" in report else None
    row = {"run": str(run_dir), "scan": str(scan_path), "table3": report["table3"]}
    if truth is not None:
        err = reg - truth
        row["truth_rmse_3d"] = float(np.sqrt(np.mean(np.sum(err ** 2, axis=1))))
        row["truth_rmse_xyz"] = np.sqrt(np.mean(err ** 2, axis=0)).tolist()
        row["truth_max_3d"] = float(np.linalg.norm(err, axis=1).max())
    road = np.isin(scan["classification"], CARRIAGEWAY) if "classification" in scan else np.ones(len(scan), bool)
    corners = marking_corners(run_dir)
    if len(corners) >= 3 and road.any():
        dev = plane_deviation(reg[road], corners, max_distance=3.0)
        row["relative_accuracy"] = {k: dev[k] for k in ("rmse", "mean", "range", "points")}
        if truth is not None:
            floor = plane_deviation(truth[road], corners, max_distance=3.0)
            row["relative_accuracy_truth"] = {k: floor[k] for k in ("rmse", "mean", "range", "points")}
    summary = report.get("registration", {}).get("summary", {})
    row["marking_to_gnss_rmse_3d"] = summary.get("rmse_3d_m")
    row["marking_to_gnss_loo_rmse_3d"] = summary.get("loo_rmse_3d_m")
    row["marking_to_gnss_rigid_rmse_3d"] = summary.get("rigid_rmse_3d_m")
    national = _national_ground(report["inputs"]["national"], reg)
    ground = np.isin(scan["classification"], GROUND_FAMILY) if "classification" in scan else np.ones(len(scan), bool)
    if len(national) >= 8:
        row["c2c"] = icp_c2c(reg[ground], national)
    return row


def truth_c2c(phone_dir, als_path, seed: int = 0) -> dict:
    """ICP C2C of a simulated phone scan at its TRUE national position against the ALS ground.

    What a perfect registration would give: it separates the sensors' disagreement (phone range
    noise, ALS noise and strip offsets) from the registration's error.
    """
    import curbside

    scan = curbside.read(Path(phone_dir) / "phone.laz")
    truth = truth_positions(scan, phone_dir)
    if truth is None:
        raise InputFileError(f"{phone_dir}: no transform.json; give a `curbside simulate phone` folder")
    ground = np.isin(scan["classification"], GROUND_FAMILY)
    national = _national_ground([als_path], truth)
    return {"phone": str(phone_dir), "als": str(als_path), **icp_c2c(truth[ground], national, seed=seed)}


def _national_ground(paths, near_xyz: np.ndarray) -> np.ndarray:
    import curbside
    from ..harmonise.workflow import in_box

    lo, hi = near_xyz.min(axis=0), near_xyz.max(axis=0)
    box = np.array([lo[0] - 1, lo[1] - 1, hi[0] + 1, hi[1] + 1])
    parts = []
    for p in paths:
        c = curbside.read(p)
        keep = in_box(c.xyz, box) & ((c["classification"] == 2) if "classification" in c else True)
        parts.append(c.xyz[keep])
    return np.concatenate(parts) if parts else np.zeros((0, 3))


def table4_line(row: dict) -> str:
    """One line of Table 4 for an evaluated run ``row``: relative accuracy, marking-to-GNSS, ICP C2C, truth RMSE."""
    rel = row.get("relative_accuracy", {}).get("rmse")
    floor = row.get("relative_accuracy_truth", {}).get("rmse")
    c2c = row.get("c2c", {}).get("after_icp", {}).get("mean")
    pre = row.get("c2c", {}).get("before_icp", {}).get("mean")

    def f(v):
        return "n/a" if v is None else f"{v:.3f}"

    return (f"{Path(row['run']).name}: relative accuracy {f(rel)} m (truth floor {f(floor)}), marking-to-GNSS "
            f"{f(row.get('marking_to_gnss_rmse_3d'))} m (LOO {f(row.get('marking_to_gnss_loo_rmse_3d'))}), "
            f"ICP C2C {f(c2c)} m (before ICP {f(pre)}), truth RMSE 3D {f(row.get('truth_rmse_3d'))} m")


def dtm_holdout(cloud, params=None, folds: int = 10, seed: int = 0) -> dict:
    """k-fold hold-out RMSE of the DTM at ground points left out of it, and of a TIN of the same points.

    The ground points are split at random (seeded) into ``folds`` parts; each part in turn is held
    out, a DTM is built from the rest and sampled (bilinear between pixel centres) at the held-out
    points. Returns the pooled RMSE over every point, the per-fold RMSEs, and the same for the TIN
    baseline (linear interpolation on the Delaunay triangulation of the training points).

    Parameters
    ----------
    cloud : Cloud
        Cloud with ground classes (``params.ground_classes``).
    params : DTMParams, optional
        DTM parameters; None takes the defaults.
    folds : int
        Number of folds.
    seed : int
        Seed of the split into folds.

    Returns
    -------
    dict
        ``rmse``, ``mean_abs``, ``covered`` and ``rmse_per_fold`` of the DTM, ``tin_rmse``,
        ``tin_covered`` and ``tin_rmse_per_fold`` of the TIN, and the ground point count.

    Raises
    ------
    DataError
        With fewer than 10 ground points per fold.
    """
    from scipy.interpolate import LinearNDInterpolator

    from ..harmonise.dtm import DTMBuilder, DTMParams, ground_mask

    params = params or DTMParams()
    idx = np.flatnonzero(ground_mask(cloud, params))
    if len(idx) < 10 * folds:
        raise DataError(f"{len(idx)} ground points: too few to hold {folds} folds out of a DTM")
    fold = np.random.default_rng(seed).permutation(len(idx)) % folds
    errs, tins, per_fold, per_fold_tin = [], [], [], []
    for k in range(folds):
        train, test = cloud.xyz[idx[fold != k]], cloud.xyz[idx[fold == k]]
        builder = DTMBuilder(params, cloud.crs)
        builder.add(train)
        err = builder.finish().sample(test[:, 0], test[:, 1]) - test[:, 2]
        centre = train[:, :2].mean(axis=0)
        tin = LinearNDInterpolator(train[:, :2] - centre, train[:, 2])(test[:, :2] - centre) - test[:, 2]
        errs.append(err)
        tins.append(tin)
        per_fold.append(float(np.sqrt(np.nanmean(err ** 2))))
        per_fold_tin.append(float(np.sqrt(np.nanmean(tin ** 2))))
    err, tin = np.concatenate(errs), np.concatenate(tins)
    ok, tin_ok = np.isfinite(err), np.isfinite(tin)
    return {"ground_points": int(len(idx)), "folds": folds, "seed": seed, "resolution": params.resolution,
            "rmse": float(np.sqrt(np.mean(err[ok] ** 2))), "mean_abs": float(np.mean(np.abs(err[ok]))),
            "covered": float(ok.mean()), "rmse_per_fold": per_fold,
            "tin_rmse": float(np.sqrt(np.mean(tin[tin_ok] ** 2))), "tin_covered": float(tin_ok.mean()),
            "tin_rmse_per_fold": per_fold_tin}


def plot_table4(rows: list[dict], path) -> Path:
    """Grouped bars of Table 4 per run (relative accuracy, marking-to-GNSS, ICP C2C, truth RMSE)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io import atomic_output

    metrics = [("relative accuracy", lambda r: r.get("relative_accuracy", {}).get("rmse")),
               ("truth floor", lambda r: r.get("relative_accuracy_truth", {}).get("rmse")),
               ("marking-GNSS", lambda r: r.get("marking_to_gnss_rmse_3d")),
               ("marking-GNSS LOO", lambda r: r.get("marking_to_gnss_loo_rmse_3d")),
               ("ICP C2C", lambda r: r.get("c2c", {}).get("after_icp", {}).get("mean")),
               ("truth RMSE 3D", lambda r: r.get("truth_rmse_3d"))]
    fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(rows) + 3), 4))
    x = np.arange(len(rows))
    width = 0.8 / len(metrics)
    for k, (name, get) in enumerate(metrics):
        vals = [get(r) if get(r) is not None else np.nan for r in rows]
        ax.bar(x + (k - len(metrics) / 2 + 0.5) * width, vals, width, label=name)
    ax.set_xticks(x, [Path(r["run"]).name for r in rows], fontsize=8)
    ax.set_ylabel("m")
    ax.set_title("Table 4 (seed paper 002) per run", fontsize=10)
    ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return Path(path)
