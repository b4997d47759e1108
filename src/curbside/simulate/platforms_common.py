"""Pieces shared by the airborne (ALS), handheld (phone) and UAV sensor models.

Everything here works on the public scene interface only (``scene.raycast``, ``scene.centerline``,
``scene.ground_height``, ``scene.agents``, ``scene.objects_truth()``, ``scene.markings``), so the
platforms do not depend on how the scene is built.
"""
from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import classes
from ..errors import DataError
from . import truth
from .truth import write_text  # noqa: F401 - platforms write text through pc.write_text

# RD New + NAP height: the national frame of the Dutch AHN and of GNSS control points in the seed paper.
NATIONAL_CRS = "EPSG:7415"
# Where a scene in small local coordinates is placed in RD New when it does not say (central Amsterdam).
DEFAULT_ORIGIN = (121000.0, 487000.0, 0.0)

# Curbside truth class -> class code as AHN delivers it (AHN4/5: 1 other, 2 ground, 6 building, 9 water,
# 26 civil structure). AHN does not split vegetation, so trees and bushes stay 1.
_AHN = {
    classes.GROUND: 2, classes.ROAD: 2, classes.SIDEWALK: 2, classes.CURB: 2, classes.ROAD_MARKING: 2,
    3: 2,  # low vegetation is measured as ground surface in AHN
    classes.BUILDING: 6, 9: 9, 17: 26,
}
# The same with ASPRS vegetation classes kept (AHN6-like products, other national programmes).
_ASPRS = {**_AHN, classes.BUSH: 4, classes.TREE: 5, 3: 3}

CLASS_SCHEMES = ("ahn", "asprs")

# Near-infrared (1064 nm) reflectance per truth class, used for intensity where the scene gives none.
# Asphalt is dark, paint and vegetation bright at 1064 nm.
_REFLECTANCE = {
    classes.GROUND: 0.30, 3: 0.45, classes.BUSH: 0.45, classes.TREE: 0.45, classes.BUILDING: 0.30, 9: 0.02,
    classes.ROAD: 0.12, classes.SIDEWALK: 0.25, classes.CURB: 0.30, classes.ROAD_MARKING: 0.60,
    classes.POLE: 0.35, classes.PEDESTRIAN: 0.30, classes.VEHICLE: 0.40, classes.WALL: 0.30, classes.CONE: 0.60,
}

# Box class names of the seed paper (UAV at 50 m) and KITTI.
BOX_CLASS_NAMES = {classes.VEHICLE: "Car", classes.PEDESTRIAN: "Pedestrian", classes.CONE: "Cone"}


def national_class(truth: np.ndarray, scheme: str = "ahn") -> np.ndarray:
    """Map curbside truth codes to the codes a national ALS product uses (anything else becomes 1).

    Parameters
    ----------
    truth : array of int
        Curbside truth codes.
    scheme : str, optional
        ``"ahn"`` or ``"asprs"`` (CLASS_SCHEMES); another: ParameterError.

    Returns
    -------
    array of uint8
    """
    table = {"ahn": _AHN, "asprs": _ASPRS}.get(scheme)
    if table is None:
        from ..errors import ParameterError

        raise ParameterError(f"unknown class scheme {scheme!r}; use one of {', '.join(CLASS_SCHEMES)}")
    lut = np.ones(256, dtype=np.uint8)
    for code, out in table.items():
        lut[code] = out
    return lut[np.asarray(truth, dtype=np.uint8)]


def reflectance(truth: np.ndarray) -> np.ndarray:
    """Near-infrared reflectance (0-1) of each truth class.

    Parameters
    ----------
    truth : array of int
        Curbside truth codes.

    Returns
    -------
    array of float
    """
    lut = np.full(256, 0.25)
    for code, value in _REFLECTANCE.items():
        lut[code] = value
    return lut[np.asarray(truth, dtype=np.uint8)]


def scene_origin(scene) -> np.ndarray:
    """Offset from scene coordinates to RD New / NAP (EPSG:7415).

    A scene may say where it lies (``scene.origin``); a scene in small local coordinates is placed
    at :data:`DEFAULT_ORIGIN`, one already in RD coordinates gets no offset.

    Parameters
    ----------
    scene : Scene
        The street.

    Returns
    -------
    (3,) array
    """
    origin = getattr(scene, "origin", None)
    if origin is None:
        params = getattr(scene, "params", None)
        origin = getattr(params, "origin", None)
    if origin is not None:
        origin = np.asarray(origin, dtype=np.float64).ravel()
        return np.concatenate([origin, np.zeros(3 - origin.size)]) if origin.size < 3 else origin[:3]
    centre = np.asarray(scene.centerline, dtype=np.float64)[:, :2].mean(axis=0)
    if np.all(np.abs(centre) > 1e4):
        return np.zeros(3)
    return np.asarray(DEFAULT_ORIGIN, dtype=np.float64)


_HIT_FIELDS = ("ray", "distance", "point", "classification", "instance", "color", "reflectance", "normal")


@dataclass
class Hits:
    """Ray hits, masked to the rays that hit something; ``ray`` indexes the rays cast.

    ``reflectance`` is the scene material's near-infrared reflectance where the scene gives one
    (else a per-class table); ``normal`` the surface normal (zeros where the scene gives none).
    """

    ray: np.ndarray
    distance: np.ndarray
    point: np.ndarray
    classification: np.ndarray
    instance: np.ndarray
    color: np.ndarray
    reflectance: np.ndarray
    normal: np.ndarray

    def __len__(self) -> int:
        return self.ray.size

    def subset(self, mask) -> "Hits":
        """The hits selected by ``mask`` (a boolean mask or indices), every field alike.

        Parameters
        ----------
        mask : bool array or int array
            The hits kept.

        Returns
        -------
        Hits
        """
        return Hits(*(getattr(self, f)[mask] for f in _HIT_FIELDS))

    @staticmethod
    def concat(parts: list["Hits"]) -> "Hits":
        """All ``parts`` in one Hits, in order; an empty list gives empty Hits.

        Parameters
        ----------
        parts : list of Hits
            In order.

        Returns
        -------
        Hits
        """
        if not parts:
            return Hits(np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 3)), np.zeros(0, np.uint8),
                        np.zeros(0, np.int32), np.zeros((0, 3), np.uint8), np.zeros(0), np.zeros((0, 3)))
        return Hits(*(np.concatenate([getattr(p, f) for p in parts]) for f in _HIT_FIELDS))

    def incidence_cos(self, directions: np.ndarray) -> np.ndarray:
        """|cos| of the angle between each hit's ray (rows of ``directions``) and the surface normal (1 if unknown).

        Parameters
        ----------
        directions : (N, 3) array
            Each hit's ray direction.

        Returns
        -------
        (N,) array
        """
        n = np.linalg.norm(self.normal, axis=1)
        cos = np.abs((self.normal * directions).sum(axis=1)) / np.where(n > 0, n, 1.0)
        return np.where(n > 0, cos, 1.0)


def cast(scene, origins, directions, max_range: float, time: float = 0.0, chunk: int = 250_000, hints=None) -> Hits:
    """``scene.raycast`` in chunks (bounded memory), keeping only the rays that hit.

    Parameters
    ----------
    scene : Scene
        The scene cast into.
    origins, directions : (N, 3) arrays
        Ray origins and unit directions.
    max_range : float
        Longest ray, m.
    time : float, optional
        Scene time, s (where the moving agents are).
    chunk : int, optional
        Rays per call of ``scene.raycast``.
    hints : (N,) array, optional
        Centerline vertex per ray, passed on to the scene.

    Returns
    -------
    Hits
        One entry per ray that hit, its ray index in ``ray``.
    """
    origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    directions = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    parts = []
    for start in range(0, len(origins), chunk):
        stop = min(start + chunk, len(origins))
        extra = {} if hints is None else {"hints": hints[start:stop]}
        res = scene.raycast(origins[start:stop], directions[start:stop], max_range=float(max_range), time=float(time),
                            **extra)
        hit = np.asarray(res.hit, dtype=bool) & np.isfinite(np.asarray(res.distance))
        idx = np.flatnonzero(hit)
        truth = np.asarray(res.classification, dtype=np.uint8)[idx]
        refl = getattr(res, "reflectance", None)
        refl = reflectance(truth) if refl is None else np.asarray(refl, dtype=np.float64)[idx]
        normal = getattr(res, "normal", None)
        normal = np.zeros((idx.size, 3)) if normal is None else np.asarray(normal, dtype=np.float64).reshape(-1, 3)[idx]
        parts.append(Hits(
            idx + start,
            np.asarray(res.distance, dtype=np.float64)[idx],
            np.asarray(res.point, dtype=np.float64)[idx],
            truth,
            np.asarray(res.instance, dtype=np.int32)[idx],
            np.asarray(res.color, dtype=np.uint8).reshape(-1, 3)[idx],
            refl,
            normal,
        ))
    return Hits.concat(parts)


@dataclass(frozen=True)
class RoadAxis:
    """The street's principal direction: centre, along-track unit u, across-track unit v (left of u)."""

    centre: np.ndarray
    u: np.ndarray
    v: np.ndarray
    along: tuple[float, float]
    across: tuple[float, float]


def road_axis(scene) -> RoadAxis:
    """Principal axis of the centerline in plan, with the centerline's extent along and across it.

    Parameters
    ----------
    scene : Scene
        The street.

    Returns
    -------
    RoadAxis
    """
    xy = np.asarray(scene.centerline, dtype=np.float64)[:, :2]
    if len(xy) < 2:
        raise DataError("scene centerline has fewer than 2 vertices; cannot orient the survey")
    return principal_axis(xy)


def principal_axis(xy: np.ndarray) -> RoadAxis:
    """Principal axis of plan points (a polyline's vertices, in order: u points from the first to
    the last), with their extent along and across it.

    Parameters
    ----------
    xy : (N, 2) array
        Plan points, in order.

    Returns
    -------
    RoadAxis
    """
    centre = xy.mean(axis=0)
    _, _, vt = np.linalg.svd(xy - centre, full_matrices=False)
    u = vt[0] / np.linalg.norm(vt[0])
    if np.dot(xy[-1] - xy[0], u) < 0:
        u = -u
    v = np.array([-u[1], u[0]])
    a = (xy - centre) @ u
    b = (xy - centre) @ v
    return RoadAxis(centre, u, v, (float(a.min()), float(a.max())), (float(b.min()), float(b.max())))


def rot_z(angle: float) -> np.ndarray:
    """The 3x3 rotation by ``angle`` (rad) about z.

    Parameters
    ----------
    angle : float
        Radians, anticlockwise seen from above.

    Returns
    -------
    (3, 3) array
    """
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_zyx(yaw, pitch, roll) -> np.ndarray:
    """Rotation R = Rz(yaw) Ry(pitch) Rx(roll) (body to world, x forward, y left, z up).

    Parameters
    ----------
    yaw, pitch, roll : float
        Radians.

    Returns
    -------
    (3, 3) array
    """
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def homogeneous(rotation, translation) -> np.ndarray:
    """The 4x4 transform with 3x3 ``rotation`` and ``translation``.

    Parameters
    ----------
    rotation : (3, 3) array
        The rotation.
    translation : (3,) array
        The translation.

    Returns
    -------
    (4, 4) array
    """
    m = np.eye(4)
    m[:3, :3] = rotation
    m[:3, 3] = translation
    return m


def rgb16(color_u8: np.ndarray) -> np.ndarray:
    """8-bit scene colour to the 16-bit LAS convention (255 -> 65535).

    Parameters
    ----------
    color_u8 : array of uint8
        Colours, 0-255.

    Returns
    -------
    array of uint16
    """
    return np.asarray(color_u8, dtype=np.uint16) * np.uint16(257)


def smooth_random_curve(rng: np.random.Generator, times: np.ndarray, correlation_s: float) -> np.ndarray:
    """A smooth random function of time, 0 at the first sample, max |value| = 1 (all-zero if constant).

    Integrated white noise smoothed with a Gaussian of ``correlation_s`` seconds: it wanders like
    an inertial drift (grows from zero, no return to zero).

    Parameters
    ----------
    rng : numpy.random.Generator
        The noise.
    times : (N,) array
        Sample times, s.
    correlation_s : float
        The smoothing Gaussian's width, s.

    Returns
    -------
    (N,) array
    """
    times = np.asarray(times, dtype=np.float64)
    if times.size < 2:
        return np.zeros(times.size)
    step = np.diff(times, prepend=times[0])
    walk = np.cumsum(rng.standard_normal(times.size) * np.sqrt(np.maximum(step, 1e-9)))
    dt = max(float(np.median(np.diff(times))), 1e-6)
    from scipy.ndimage import gaussian_filter1d

    smooth = gaussian_filter1d(walk, sigma=max(correlation_s / dt, 1e-3), mode="nearest")
    smooth = smooth - smooth[0]
    peak = np.abs(smooth).max()
    return smooth / peak if peak > 0 else smooth


def grid_density(xy: np.ndarray, cell: float = 1.0, mask_cells=None) -> tuple[np.ndarray, np.ndarray]:
    """Points per m2 in square cells: (cell indices (K,2), density (K,)).

    Parameters
    ----------
    xy : (N, 2 or more) array
        Plan coordinates.
    cell : float, optional
        Cell side, m.
    mask_cells : optional
        Not read.

    Returns
    -------
    cells : (K, 2) int64 array
    density : (K,) array
        Points per m2.
    """
    ij = np.floor(np.asarray(xy)[:, :2] / cell).astype(np.int64)
    if ij.size == 0:
        return np.zeros((0, 2), np.int64), np.zeros(0)
    cells, counts = np.unique(ij, axis=0, return_counts=True)
    return cells, counts / (cell * cell)


class GroundDensity:
    """Open-ground density accumulated chunk by chunk (a streamed survey never holds all its points).

    Cells of ``cell`` m on the grid aligned to 0, kept only when they lie fully inside ``inner`` =
    (xmin, ymin, xmax, ymax); a cell touched by any point not on open ground (road, sidewalk,
    terrain, marking) is left out, so the figure is the sensor's ground sampling density, as the
    AHN specification states it.  Memory is two arrays over the inner cells.
    """

    def __init__(self, inner: tuple, cell: float = 2.0):
        x0, y0, x1, y1 = inner
        self.cell = cell
        self.i0, self.j0 = int(np.ceil(x0 / cell - 1e-9)), int(np.ceil(y0 / cell - 1e-9))
        self.nx = max(int(np.floor(x1 / cell + 1e-9)) - self.i0, 0)
        self.ny = max(int(np.floor(y1 / cell + 1e-9)) - self.j0, 0)
        self.counts = np.zeros(self.nx * self.ny, np.int64)
        self.bad = np.zeros(self.nx * self.ny, bool)

    def add(self, xy: np.ndarray, truth: np.ndarray) -> None:
        """Count the points ``xy`` in their inner cells; a point of another class than open ground
        (``truth``) leaves its cell out.

        Parameters
        ----------
        xy : (N, 2 or more) array
            Plan coordinates.
        truth : (N,) array of int
            Their truth codes.
        """
        if not len(xy) or not self.counts.size:
            return
        i = np.floor(xy[:, 0] / self.cell).astype(np.int64) - self.i0
        j = np.floor(xy[:, 1] / self.cell).astype(np.int64) - self.j0
        ok = (i >= 0) & (i < self.nx) & (j >= 0) & (j < self.ny)
        flat = j[ok] * self.nx + i[ok]
        self.counts += np.bincount(flat, minlength=self.counts.size)
        ground = np.isin(truth[ok], [classes.GROUND, classes.ROAD, classes.SIDEWALK, classes.ROAD_MARKING, 3])
        self.bad[flat[~ground]] = True

    def centres(self, flat: np.ndarray) -> np.ndarray:
        """Centres (K, 2) of the cells with flat indices ``flat``.

        Parameters
        ----------
        flat : (K,) int array
            Flat cell indices.

        Returns
        -------
        (K, 2) array
        """
        i, j = flat % max(self.nx, 1), flat // max(self.nx, 1)
        return np.column_stack([(self.i0 + i + 0.5) * self.cell, (self.j0 + j + 0.5) * self.cell])

    def occupied(self) -> np.ndarray:
        """Flat indices of the cells that hold points."""
        return np.flatnonzero(self.counts)

    def density(self, inside=None) -> float:
        """The median; ``inside`` (cell centres (K, 2) -> bool (K,)) also leaves out cells that lie
        partly outside a survey whose outline is not the ``inner`` rectangle (a street corridor).

        Parameters
        ----------
        inside : callable, optional
            Cell centres (K, 2) -> bool (K,).

        Returns
        -------
        float
            Points per m2.
        """
        keep = (self.counts > 0) & ~self.bad
        if inside is not None and keep.any():
            flat = np.flatnonzero(keep)
            keep[flat[~np.asarray(inside(self.centres(flat)), dtype=bool)]] = False
        return float(np.median(self.counts[keep]) / (self.cell * self.cell)) if keep.any() else 0.0


def open_ground_density(xyz: np.ndarray, truth: np.ndarray, cell: float = 2.0, inner: tuple | None = None) -> float:
    """Median points per m2 over cells whose every point is on open ground (road, sidewalk, terrain, marking).

    Cells touched by any other class (a tree crown, a car, a wall) are left out, so the figure is
    the sensor's ground sampling density, as the AHN specification states it.

    Parameters
    ----------
    xyz : (N, 3) array
        Points.
    truth : (N,) array
        Their truth classes.
    cell : float, optional
        Cell size, m.
    inner : tuple, optional
        (xmin, ymin, xmax, ymax): keep only cells fully inside (avoids partly covered edge cells);
        None: the points' bounds widened to whole cells.

    Returns
    -------
    float
        Points per m2; 0 for no points.
    """
    if len(xyz) == 0:
        return 0.0
    if inner is None:
        lo, hi = xyz[:, :2].min(axis=0), xyz[:, :2].max(axis=0)
        inner = (np.floor(lo[0] / cell) * cell, np.floor(lo[1] / cell) * cell,
                 (np.floor(hi[0] / cell) + 1) * cell, (np.floor(hi[1] / cell) + 1) * cell)
    acc = GroundDensity(inner, cell)
    acc.add(xyz[:, :2], truth)
    return acc.density()


# -- boxes ------------------------------------------------------------------------------------
def box_to_sensor(box, sensor_to_world: np.ndarray) -> np.ndarray:
    """World box (cx, cy, cz, length, width, height, yaw) into a level sensor frame (yaw only).

    The sensor is assumed gimbal-levelled (roll = pitch = 0), so boxes stay upright in its frame.

    Parameters
    ----------
    box : sequence of 7 floats
        World box (cx, cy, cz, length, width, height, yaw).
    sensor_to_world : (4, 4) array
        The sensor's pose.

    Returns
    -------
    (7,) array
    """
    cx, cy, cz, length, width, height, yaw = (float(v) for v in box)
    R = sensor_to_world[:3, :3]
    centre = R.T @ (np.array([cx, cy, cz]) - sensor_to_world[:3, 3])
    sensor_yaw = np.arctan2(R[1, 0], R[0, 0])
    rel = (yaw - sensor_yaw + np.pi) % (2 * np.pi) - np.pi
    return np.array([*centre, length, width, height, rel])


def points_in_box(points: np.ndarray, box, margin: float = 0.0) -> np.ndarray:
    """Boolean mask of points inside an upright box (cx, cy, cz, length, width, height, yaw).

    Parameters
    ----------
    points : (N, 3) array
        The points.
    box : sequence of 7 floats
        (cx, cy, cz, length, width, height, yaw).
    margin : float, optional
        Grows the box on every side, m.

    Returns
    -------
    (N,) bool array
    """
    cx, cy, cz, length, width, height, yaw = (float(v) for v in box)
    d = np.asarray(points, dtype=np.float64) - [cx, cy, cz]
    c, s = np.cos(yaw), np.sin(yaw)
    a = d[:, 0] * c + d[:, 1] * s
    b = -d[:, 0] * s + d[:, 1] * c
    return (np.abs(a) <= length / 2 + margin) & (np.abs(b) <= width / 2 + margin) & (np.abs(d[:, 2]) <= height / 2 + margin)


def seed_box_line(class_name: str, box) -> str:
    """One line of the UAV seed paper's label text: ``<class> <w> <l> <h> <R> <x> <y> <z>`` (centre, radians).

    Parameters
    ----------
    class_name : str
        The object's class.
    box : sequence of 7 floats
        (cx, cy, cz, length, width, height, yaw).

    Returns
    -------
    str
    """
    x, y, z, length, width, height, yaw = (float(v) for v in box)
    return f"{class_name} {width:.3f} {length:.3f} {height:.3f} {yaw:.5f} {x:.3f} {y:.3f} {z:.3f}"


def parse_seed_box_line(line: str) -> tuple[str, np.ndarray]:
    """Inverse of :func:`seed_box_line`: (class name, (x, y, z, length, width, height, yaw)).

    Parameters
    ----------
    line : str
        As :func:`seed_box_line` writes it.

    Returns
    -------
    class_name : str
    box : (7,) array
    """
    tokens = line.split()
    if len(tokens) != 8:
        from ..errors import FormatError

        raise FormatError(f"a seed box line has 8 values <class> <w> <l> <h> <R> <x> <y> <z>; got {line.strip()!r}")
    w, length, h, yaw, x, y, z = (float(t) for t in tokens[1:])
    return tokens[0], np.array([x, y, z, length, w, h, yaw])


# Sensor frame (x forward, y left, z up) -> KITTI camera axes (x right, y down, z forward).
SENSOR_TO_KITTI_CAMERA = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def kitti_box(class_name: str, box) -> dict:
    """A sensor-frame box as a KITTI label_2 dict (camera axes from :data:`SENSOR_TO_KITTI_CAMERA`,
    location = bottom centre, rotation_y = -yaw - pi/2), for :func:`curbside.io.kitti.write_kitti_boxes`.

    Parameters
    ----------
    class_name : str
        The object's class.
    box : sequence of 7 floats
        Sensor-frame (cx, cy, cz, length, width, height, yaw).

    Returns
    -------
    dict
    """
    x, y, z, length, width, height, yaw = (float(v) for v in box)
    bottom = SENSOR_TO_KITTI_CAMERA @ np.array([x, y, z - height / 2.0])
    ry = (-yaw - np.pi / 2 + np.pi) % (2 * np.pi) - np.pi
    return {"type": class_name, "truncated": 0.0, "occluded": 0, "alpha": -10.0, "bbox": [0.0, 0.0, 0.0, 0.0],
            "dimensions": [height, width, length], "location": bottom.tolist(), "rotation_y": ry}


def kitti_calib_text() -> str:
    """calib.txt for :func:`curbside.io.kitti.read_calib`: identity projections, Tr_velo_to_cam the axis swap."""
    p = " ".join(f"{v:.12e}" for v in np.hstack([np.eye(3), np.zeros((3, 1))]).ravel())
    tr = " ".join(f"{v:.12e}" for v in np.hstack([SENSOR_TO_KITTI_CAMERA, np.zeros((3, 1))]).ravel())
    r0 = " ".join(f"{v:.12e}" for v in np.eye(3).ravel())
    lines = [f"P{k}: {p}" for k in range(4)] + [f"R0_rect: {r0}", f"Tr_velo_to_cam: {tr}", f"Tr_imu_to_velo: {p}"]
    return "\n".join(lines) + "\n"


def readme(title: str, seed: int, summary: list[str], body: str) -> str:
    """README.md of one platform run: what was generated (the run's summary), then the file table.

    Parameters
    ----------
    title : str
        The heading.
    seed : int
        The run's seed.
    summary : list of str
        One bullet each.
    body : str
        The rest (the file table).

    Returns
    -------
    str
    """
    from .._version import __version__

    lines = [f"# {title} (curbside {__version__})", "", f"Seed {seed}.", ""]
    lines += [f"- {line}" for line in summary]
    return "\n".join(lines) + "\n\n" + body


def scene_json(scene) -> dict | None:
    """The scene's own description (``scene.to_json()``) where it has one, for ``scene.json``.

    Parameters
    ----------
    scene : Scene or object
        The street.

    Returns
    -------
    dict or None
    """
    to_json = getattr(scene, "to_json", None)
    return to_json() if callable(to_json) else None


# -- files ------------------------------------------------------------------------------------
def write_json(path, obj) -> Path:
    """Write ``obj`` as indented JSON to ``path`` (through ``truth.write_json``); returns the path.

    Parameters
    ----------
    path : path-like
        The file.
    obj : JSON-able
        The content.

    Returns
    -------
    Path
    """
    return truth.write_json(path, obj, indent=2)


def write_csv(path, header: list[str], rows) -> Path:
    """The simulator's CSV writer, with trailing zeros trimmed (control points, flight lines).

    Parameters
    ----------
    path : path-like
        The file.
    header : list of str
        Column names.
    rows : iterable of sequences
        The rows.

    Returns
    -------
    Path
    """
    return truth.write_csv(path, header, rows, fmt=_csv_value)


def _csv_value(v):
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.6f}".rstrip("0").rstrip(".") if np.isfinite(v) else str(float(v))
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    return v


GPS_EPOCH = _dt.datetime(1980, 1, 6, tzinfo=_dt.timezone.utc)
GPS_LEAP_SECONDS = 18  # GPS - UTC since 2017-01-01


def adjusted_standard_gps_time(when: _dt.datetime) -> float:
    """Adjusted standard GPS time (GPS seconds since 1980-01-06 minus 1e9) of a UTC datetime.

    Parameters
    ----------
    when : datetime.datetime
        UTC (a naive datetime is taken as UTC).

    Returns
    -------
    float
        Seconds.
    """
    if when.tzinfo is None:
        when = when.replace(tzinfo=_dt.timezone.utc)
    return (when - GPS_EPOCH).total_seconds() + GPS_LEAP_SECONDS - 1e9


def parse_date(text: str) -> _dt.date:
    """``text`` as a date (ISO YYYY-MM-DD); anything else raises ParameterError.

    Parameters
    ----------
    text : str
        YYYY-MM-DD.

    Returns
    -------
    datetime.date
    """
    try:
        return _dt.date.fromisoformat(str(text))
    except ValueError:
        from ..errors import ParameterError

        raise ParameterError(f"acquisition date {text!r} is not an ISO date (YYYY-MM-DD)") from None


# -- street geometry from the centerline --------------------------------------------------------
@dataclass(frozen=True)
class Polyline:
    """A plan polyline with arclength: positions, unit tangents and left normals at any s."""

    xy: np.ndarray
    s: np.ndarray

    @classmethod
    def of(cls, points) -> "Polyline":
        """The polyline through the plan (x, y) of ``points``, repeated vertices dropped (fewer than 2: DataError).

        Parameters
        ----------
        points : (N, 2 or more) array
            Vertices.

        Returns
        -------
        Polyline
        """
        xy = np.asarray(points, dtype=np.float64)[:, :2]
        keep = np.concatenate([[True], np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1e-9])
        xy = xy[keep]
        if len(xy) < 2:
            raise DataError("polyline needs at least 2 distinct vertices")
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
        return cls(xy, s)

    @property
    def length(self) -> float:
        """Arclength of the whole polyline, m."""
        return float(self.s[-1])

    def at(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position (N,2), tangent (N,2), left normal (N,2)) at arclengths ``s`` (clamped).

        Parameters
        ----------
        s : array of float
            Arclengths, m.

        Returns
        -------
        position, tangent, normal : (N, 2) arrays
        """
        s = np.clip(np.atleast_1d(np.asarray(s, dtype=np.float64)), 0.0, self.length)
        seg = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.s) - 2)
        d = self.xy[seg + 1] - self.xy[seg]
        seg_len = self.s[seg + 1] - self.s[seg]
        tangent = d / seg_len[:, None]
        pos = self.xy[seg] + tangent * (s - self.s[seg])[:, None]
        normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
        return pos, tangent, normal

    def to_world(self, s, offset) -> np.ndarray:
        """Plan position ``offset`` metres left of the polyline at arclength ``s``.

        Parameters
        ----------
        s : array of float
            Arclengths, m.
        offset : array of float
            Left offsets, m.

        Returns
        -------
        (N, 2) array
        """
        pos, _, normal = self.at(s)
        return pos + normal * np.atleast_1d(np.asarray(offset, dtype=np.float64))[:, None]

    def project(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """(arclength, signed left offset) of plan points, by nearest segment.

        Parameters
        ----------
        xy : (N, 2 or more) array
            Plan points.

        Returns
        -------
        arclength, offset : (N,) arrays
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        a, b = self.xy[:-1], self.xy[1:]
        d = b - a
        L2 = (d ** 2).sum(axis=1)
        w = np.clip(((xy[:, None, :] - a[None]) * d[None]).sum(axis=2) / L2[None], 0.0, 1.0)
        foot = a[None] + w[..., None] * d[None]
        dist2 = ((xy[:, None, :] - foot) ** 2).sum(axis=2)
        k = dist2.argmin(axis=1)
        rows = np.arange(len(xy))
        s = self.s[k] + w[rows, k] * np.sqrt(L2[k])
        t = d[k] / np.sqrt(L2[k])[:, None]
        rel = xy - foot[rows, k]
        offset = t[:, 0] * rel[:, 1] - t[:, 1] * rel[:, 0]
        return s, offset
