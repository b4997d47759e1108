"""A georeferenced, labelled cloud of a whole street, for training object classifiers.

A mobile-mapping pass: the VLP-16 model of :mod:`curbside.simulate.ride` is driven along the street
twice (once near each road edge, so both sides are seen closely), tilted forward-down so that its
16 rings sweep the road and roadside objects up to their tops, every frame is merged in the world
frame and the result is thinned on a voxel grid. Moving agents appear where they were when seen,
as they do in real mobile mapping. Columns: classification and instance (truth), intensity,
gps_time, ring, rgb (scene colour, 16 bit).
"""
from __future__ import annotations

import logging
import math

import numpy as np

from ..cloud import Cloud
from ..errors import ParameterError
from .ride import RideParams, _crs, rotation_zyx, simulate_ride
from .scene import Scene, StreetParams, generate_street

logger = logging.getLogger(__name__)


# object-rich streets for classifier training (per 100 m)
TRAINING_STREET = StreetParams(trees_per_100m=10.0, bushes_per_100m=10.0, poles_per_100m=8.0, parked_per_100m=8.0,
                               pedestrians_per_100m=10.0, walls_per_100m=5.0, cones_per_100m=4.0,
                               moving_cars_per_100m=1.5, walkers_per_100m=4.0)


def street_scan(seed: int, length: float = 100.0, params: StreetParams | None = None, scene: Scene | None = None,
                frame_step: int = 3, voxel: float = 0.05, tilt_deg: float = 20.0, height: float = 2.2,
                keep_range: float = 30.0) -> Cloud:
    """Scan a street of ``length`` m (generated from ``seed`` unless ``scene`` is given).

    ``params`` defaults to :data:`TRAINING_STREET` (many objects of every class). ``frame_step``
    keeps every n-th frame of each pass; ``keep_range`` (m) drops the sparse far returns of each
    frame; ``voxel`` (m) keeps one point per voxel (0 keeps every point); ``tilt_deg`` pitches the
    sensor down so that its rings also reach object tops.

    Parameters
    ----------
    seed : int
        Seed of the street and the rides.
    length : float, optional
        Street length, m.
    params : StreetParams, optional
        Street settings; None: TRAINING_STREET.
    scene : Scene, optional
        Scan this scene instead of generating one.
    frame_step : int, optional
        Keep every n-th frame (at least 1).
    voxel : float, optional
        Voxel size of the thinning, m; 0: none.
    tilt_deg : float, optional
        Forward-down pitch of the sensor, degrees.
    height : float, optional
        Sensor mount height, m.
    keep_range : float, optional
        Farthest return kept, m.

    Returns
    -------
    Cloud
        The frames of two rides (street edge and road) in world coordinates, coloured, in the scene's CRS.
    """
    if frame_step < 1:
        raise ParameterError(f"frame_step must be at least 1; got {frame_step}")
    if voxel < 0 or keep_range <= 0:
        raise ParameterError(f"voxel must be >= 0 and keep_range > 0; got {voxel}, {keep_range}")
    scene = scene if scene is not None else generate_street(seed, length, params or TRAINING_STREET)
    parts = []
    for k, position in enumerate(("edge", "road")):
        rp = RideParams(position=position, mount_height=height, speed_min=2.5, speed_max=3.5, dropout=0.0,
                        noisy_poses=False, roll_wobble_deg=0.0, pitch_wobble_deg=0.0, lateral_wander=0.3,
                        edge_distance=1.0, start_station=1.0)
        ride = simulate_ride(scene, seed + 101 * (k + 1), rp)
        # tilt forward-down: the sensor's -15..+15 degree fan then reaches from the road to ~35 degrees up
        tilt = rotation_zyx(0.0, math.radians(tilt_deg), 0.0)
        ride.poses[:, :3, :3] = ride.poses[:, :3, :3] @ tilt
        if k == 1:  # the second pass rides the far lane the other way round: mirror it to the left side
            _mirror_pass(ride, scene)
        for f in range(0, ride.n_frames, frame_step):
            frame = ride.frame(f)
            frame = frame.subset(np.einsum("ij,ij->i", frame.xyz, frame.xyz) <= keep_range ** 2)
            pose = ride.poses[f]
            world = frame.transformed(pose[:3, :3], pose[:3, 3])
            world["rgb"] = np.zeros((len(world), 3), np.uint16)
            parts.append(world)
    cloud = Cloud.concat(parts)
    cloud = Cloud(cloud.xyz, cloud.columns, crs=_crs(scene.crs), meta=cloud.meta)
    cloud = _colour(cloud, scene)
    if voxel > 0 and len(cloud):
        ijk = np.floor((cloud.xyz - cloud.xyz.min(axis=0)) / voxel).astype(np.int64)
        dims = ijk.max(axis=0) + 1
        key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
        _, first = np.unique(key, return_index=True)
        cloud = cloud.subset(np.sort(first))
    cloud.meta = {"source": "curbside.simulate.scan.street_scan", "seed": int(seed), "length": scene.length,
                  "sensor": "velodyne_vlp16 (mobile mapping, tilted)", "voxel": voxel, "crs": scene.crs}
    logger.info("street scan: %d points", len(cloud))
    return cloud


def _mirror_pass(ride, scene: Scene) -> None:
    """Move a pass to the left lane (same direction of travel, mirrored offsets), keeping z on the road."""
    s = ride.stations
    d = -ride.offsets
    xy = scene.to_world(s, d)
    z = scene.surface_height(s, d) + ride.mount_height
    ride.poses[:, 0, 3], ride.poses[:, 1, 3], ride.poses[:, 2, 3] = xy[:, 0], xy[:, 1], z
    ride.offsets = d


def _colour(cloud: Cloud, scene: Scene) -> Cloud:
    """Scene colour of each point: its object's colour, or its ground class's material colour."""
    if len(cloud) == 0:
        return cloud
    from .scene import MATERIAL_RGB

    rgb = np.zeros((len(cloud), 3), np.uint16)
    inst = cloud["instance"]
    colours = {}
    for o in scene.objects:
        colours[o["instance"]] = o["prims"][-1][9]
    for a in scene.agents:
        colours[a.track_id] = getattr(a, "color", (120, 120, 125))
    has = inst > 0
    if has.any():
        ids, inv = np.unique(inst[has], return_inverse=True)
        lut = np.array([colours.get(int(i), (128, 128, 128)) for i in ids], dtype=np.uint16)
        rgb[has] = lut[inv] * 257
    ground = ~has
    if ground.any():
        from .geometry import M_ASPHALT, M_CONCRETE, M_CURBSTONE, M_GRASS, M_PAINT
        cls = cloud["classification"][ground]
        mat = np.select([cls == 11, cls == 64, cls == 65, cls == 66], [M_ASPHALT, M_CONCRETE, M_CURBSTONE, M_PAINT], M_GRASS)
        rgb[ground] = MATERIAL_RGB[mat].astype(np.uint16) * 257
    cloud["rgb"] = rgb
    return cloud
