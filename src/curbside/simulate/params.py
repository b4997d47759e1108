"""Parameters of the simulator: the generated street, the bicycle ride's VLP-16 and the car's HDL-64E.

A light module: it imports only the standard library and :mod:`curbside.params`, so the CLI can
build ``curbside simulate``'s options from these declarations without importing numpy-heavy code
or numba (the ray-casting kernels load with :mod:`curbside.simulate.scene`).

    from curbside.simulate.params import RideParams, StreetParams, sensor_params
    scene = generate_street(3, 200.0, StreetParams(road_width=7.0))
    car = sensor_params("hdl64")(speed_max=10.0)   # DriveParams: an HDL-64E on a car roof

The airborne, phone and UAV platforms keep their Params beside their models (``als``, ``phone``,
``uav``): the CLI builds no options from them.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import ClassVar

from .. import params as _params
from ..errors import ParameterError

__all__ = ["StreetParams", "RideParams", "DriveParams", "SENSORS", "sensor_params", "declare"]


def declare(default=None, help="", range=None, draw=None, positive=False, **extra):
    """A field of the simulator's parameter dataclasses (street, ride, ALS, phone, UAV), with the
    metadata that :mod:`curbside.params` reads for validation and the CLI.

    Parameters
    ----------
    default : object
        The field's default (None: unset; a street field with ``draw`` is then drawn).
    help : str
        The option's help text.
    range : (lo, hi), optional
        Valid values; the lower bound is included unless ``positive``.
    draw : (lo, hi), optional
        The range an unset street field is drawn from.
    positive : bool
        Refuse ``lo`` itself (for lo = 0: a rate, a length).
    **extra
        More metadata keys (``per_stretch``).

    Returns
    -------
    dataclasses.Field
    """
    meta = {"help": help}
    if range is not None:
        meta["range"] = range
        meta["strict_lower"] = bool(positive)
    if draw is not None:
        meta["draw"] = draw
    meta.update(extra)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class StreetParams:
    """Street generator parameters; a field left None is drawn at random from its ``draw`` range.

    Dutch design practice for road markings (CROW: 3 m dashes, 9 m gaps, 0.15 m lines), 2 %
    crossfall, curbs 6-20 cm.
    """

    road_width: float = declare(None, "carriageway width, m", (2.0, 30.0), (5.0, 12.0))
    crossfall: float = declare(0.02, "crown crossfall of the road (fraction)", (0.0, 0.1))
    max_grade: float = declare(None, "amplitude of the longitudinal slope (fraction)", (0.0, 0.15), (0.0, 0.04))
    curve_fraction: float = declare(None, "share of the length in curves", (0.0, 1.0), (0.0, 0.6))
    min_curve_radius: float = declare(60.0, "smallest curve radius, m", (20.0, 5000.0))
    junctions_per_km: float = declare(None, "side-street junctions per km", (0.0, 50.0), (2.0, 8.0))
    sidewalk_sides: str = declare(None, "sidewalks on 'none', 'left', 'right', 'both' sides; unset: varies per stretch")
    stretch_length: float = declare(None, "mean length of a stretch with one sidewalk layout, m", (5.0, 5000.0), (40.0, 120.0))
    sidewalk_width: float = declare(None, "sidewalk width, m (unset: drawn 1.5-4 per stretch)", (0.5, 10.0), per_stretch=(1.5, 4.0))
    curb_height: float = declare(None, "curb step height, m (unset: drawn 0.06-0.20 per stretch)", (0.0, 0.5), per_stretch=(0.06, 0.20))
    sidewalk_slope: float = declare(0.015, "sidewalk cross slope rising away from the road (fraction)", (0.0, 0.1))
    ramps_per_100m: float = declare(None, "driveways and curb ramps (no step) per 100 m and side", (0.0, 20.0), (0.5, 2.5))
    ramp_width: float = declare(None, "width across the sidewalk over which a ramp rises, m", (0.2, 4.0), (0.6, 1.5))
    terrain_slope: float = declare(None, "terrain slope away from the street (fraction)", (-0.2, 0.2), (-0.02, 0.04))
    marking_worn: float = declare(None, "share of markings with worn paint", (0.0, 1.0), (0.05, 0.3))
    marking_missing: float = declare(None, "share of dashes / edge pieces missing", (0.0, 1.0), (0.0, 0.1))
    white_patches_per_100m: float = declare(None, "white patches on the road that are not markings, per 100 m", (0.0, 50.0), (0.5, 2.0))
    building_frontage: float = declare(None, "share of each side lined with buildings", (0.0, 1.0), (0.3, 0.9))
    walls_per_100m: float = declare(None, "garden walls and fences per 100 m", (0.0, 50.0), (1.0, 4.0))
    trees_per_100m: float = declare(None, "trees per 100 m", (0.0, 100.0), (3.0, 10.0))
    bushes_per_100m: float = declare(None, "bushes and hedges per 100 m", (0.0, 100.0), (3.0, 10.0))
    poles_per_100m: float = declare(None, "lamp posts and sign poles per 100 m", (0.0, 100.0), (3.0, 8.0))
    parked_per_100m: float = declare(None, "parked cars and vans per 100 m", (0.0, 100.0), (1.0, 8.0))
    # not drawn: unset, a street has none (the default streets stay as they were)
    parking_lane_width: float = declare(None, "parking lane along each kerb, at road height, labelled other ground "
                                              "(SemanticKITTI's parking) and taking most parked cars, m (unset: none)",
                                        (1.0, 5.0))
    pedestrians_per_100m: float = declare(None, "standing pedestrians per 100 m", (0.0, 100.0), (2.0, 8.0))
    cones_per_100m: float = declare(None, "traffic cones per 100 m", (0.0, 100.0), (0.5, 5.0))
    moving_cars_per_100m: float = declare(None, "moving cars per 100 m", (0.0, 20.0), (0.3, 1.2))
    walkers_per_100m: float = declare(None, "walking pedestrians per 100 m", (0.0, 50.0), (1.0, 4.0))

    def __post_init__(self):
        _params.validate(self)
        if self.sidewalk_sides not in (None, "none", "left", "right", "both"):
            raise ParameterError(f"StreetParams.sidewalk_sides = {self.sidewalk_sides!r}; use none, left, right or both")

    def resolved(self, rng) -> "StreetParams":
        """A copy with every unset drawable field drawn from its range (``rng``: a numpy Generator).

        Parameters
        ----------
        rng : numpy.random.Generator
            Draws the unset fields.

        Returns
        -------
        StreetParams
        """
        values = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is None and "draw" in f.metadata:
                lo, hi = f.metadata["draw"]
                v = float(rng.uniform(lo, hi))
            values[f.name] = v
        return StreetParams(**values)


@dataclass(frozen=True)
class RideParams:
    """VLP-16 on a bicycle (seed paper 000; VLP-16 data sheet). Angles in degrees at this edge."""

    # which laser head (curbside.simulate.ride.SENSOR_ELEVATIONS_DEG); a class constant, not a field,
    # so the VLP-16 ride's scene.json stays what it was before the HDL-64E was added
    sensor: ClassVar[str] = "vlp16"
    platform: ClassVar[str] = "bicycle"
    # swerving round an obstacle on the road: start this far before it, m, and ease the offset in
    # over this length of travel, m (class constants for the same reason as ``sensor``)
    swerve_approach: ClassVar[float] = 3.0
    swerve_ease: ClassVar[float] = 6.0
    swerve_envelope: ClassVar[bool] = False
    swerve_edge_margin: ClassVar[float] = 0.3  # m kept from the left road edge at most
    # street left ahead of the last frame by cli.simulate.ride_length: a fixed 15 m (what every VLP-16
    # ride has had), or as much as lies behind the first frame (start_station) and 10 m more
    tail_as_start: ClassVar[bool] = False

    speed_min: float = declare(3.0, "slowest riding speed, m/s", (0.1, 20.0))
    speed_max: float = declare(6.0, "fastest riding speed, m/s", (0.1, 20.0))
    mount_height: float = declare(None, "sensor height above the road, m (unset: drawn 1.2-1.5)", (0.3, 5.0))
    position: str = declare(None, "'edge' (near the right road edge) or 'road' (right lane); unset: drawn")
    edge_distance: float = declare(0.8, "distance from the right road edge when riding the edge, m", (0.2, 3.0))
    lateral_wander: float = declare(0.15, "amplitude of the slow lateral wander, m", (0.0, 2.0))
    roll_wobble_deg: float = declare(2.0, "roll wobble amplitude, degrees", (0.0, 20.0))
    pitch_wobble_deg: float = declare(0.8, "pitch wobble amplitude, degrees", (0.0, 20.0))
    wobble_hz: float = declare(0.8, "main wobble frequency, Hz", (0.01, 10.0))
    frame_rate: float = declare(10.0, "rotation rate = frames per second, Hz (VLP-16: 5-20)", (1.0, 20.0))
    azimuth_step_deg: float = declare(0.2, "azimuth resolution, degrees (VLP-16: 0.2 at 10 Hz)", (0.01, 5.0))
    max_range: float = declare(100.0, "maximum range, m", (1.0, 1000.0))
    min_range: float = declare(0.4, "minimum range, m (closer returns are dropped)", (0.0, 10.0))
    range_noise: float = declare(0.03, "range noise (1 sigma), m", (0.0, 1.0))
    dropout: float = declare(0.02, "share of returns randomly lost", (0.0, 1.0))
    noisy_poses: bool = declare(True, "also give poses with GNSS/INS errors (poses_noisy.csv)")
    gnss_sigma_xy: float = declare(0.02, "GNSS/INS horizontal position error (1 sigma), m", (0.0, 100.0))
    gnss_sigma_z: float = declare(0.04, "GNSS/INS vertical position error (1 sigma), m", (0.0, 100.0))
    attitude_sigma_deg: float = declare(0.05, "INS roll/pitch error (1 sigma), degrees", (0.0, 10.0))
    heading_sigma_deg: float = declare(0.2, "INS heading error (1 sigma), degrees", (0.0, 10.0))
    motion_distortion: bool = declare(False, "move the sensor during the sweep (points stay in the frame-start sensor frame)")
    start_station: float = declare(5.0, "station where the ride starts, m", (-1000.0, 1e6))
    ideal: bool = declare(False, "no noise, no dropouts, no wobble (geometry tests)")

    def __post_init__(self):
        _params.validate(self)
        if self.speed_min > self.speed_max:
            raise ParameterError(f"RideParams.speed_min {self.speed_min} exceeds speed_max {self.speed_max}")
        if self.position not in (None, "edge", "road"):
            raise ParameterError(f"RideParams.position = {self.position!r}; use 'edge' or 'road'")

    @property
    def columns(self) -> int:
        """Azimuth columns of one rotation."""
        return int(round(360.0 / self.azimuth_step_deg))

    def curve_roll(self, speed, curvature):
        """Roll in a curve, radians (numpy arrays in, array out): a bicycle leans into the curve.

        Parameters
        ----------
        speed : float or array
            Speed, m/s.
        curvature : float or array
            Curvature of the path, 1/m (left positive).

        Returns
        -------
        float or array
            Roll, radians.
        """
        import numpy as np

        return -np.arctan(speed ** 2 * curvature / 9.81)


@dataclass(frozen=True)
class DriveParams(RideParams):
    """Velodyne HDL-64E S2 on a car roof, as KITTI mounts it (Geiger et al. 2013; HDL-64E S2 manual).

    64 lasers from +2.0 to -24.9 degrees (upper block of 32 about 1/3 degree apart, lower block about
    1/2 degree apart), 10 Hz, 120 m range, 2 cm range noise; the sensor 1.73 m above the road; the
    car drives the right traffic lane at urban speed (KITTI's city drives: 20-45 km/h). The azimuth
    step is the 0.17 degrees a KITTI frame holds (about 2,100 returns per laser and rotation,
    ~120,000 points per frame), not the 0.09 degrees of the data sheet, so simulated frames have the
    density of the real scans they are trained with.
    """

    sensor: ClassVar[str] = "hdl64"
    platform: ClassVar[str] = "car"
    # a car changes its lateral place over tens of metres: a bicycle's 6 m at 10 m/s would turn
    # the car 35 degrees off the street's axis (and the envelope eases in before the clearance is due)
    swerve_approach: ClassVar[float] = 20.0
    swerve_ease: ClassVar[float] = 30.0
    swerve_envelope: ClassVar[bool] = True
    swerve_edge_margin: ClassVar[float] = 1.1  # the car's half width and 20 cm
    tail_as_start: ClassVar[bool] = True  # a car's 120 m range reaches 40 m behind as far ahead

    speed_min: float = declare(6.0, "slowest driving speed, m/s", (0.1, 20.0))
    speed_max: float = declare(12.0, "fastest driving speed, m/s", (0.1, 20.0))
    mount_height: float = declare(1.73, "sensor height above the road, m (KITTI: 1.73)", (0.3, 5.0))
    position: str = declare("road", "'road' (right traffic lane) or 'edge' (near the right road edge)")
    edge_distance: float = declare(1.2, "distance from the right road edge when driving the edge, m", (0.2, 3.0))
    lateral_wander: float = declare(0.2, "amplitude of the slow lateral wander in the lane, m", (0.0, 2.0))
    roll_wobble_deg: float = declare(0.3, "body roll wobble amplitude, degrees", (0.0, 20.0))
    pitch_wobble_deg: float = declare(0.3, "body pitch wobble amplitude, degrees", (0.0, 20.0))
    wobble_hz: float = declare(1.3, "main body wobble frequency (suspension), Hz", (0.01, 10.0))
    azimuth_step_deg: float = declare(0.17, "azimuth resolution, degrees (KITTI frames: ~0.17; data sheet: 0.09)", (0.01, 5.0))
    max_range: float = declare(120.0, "maximum range, m (HDL-64E S2: 120)", (1.0, 1000.0))
    min_range: float = declare(0.9, "minimum range, m (closer returns are dropped)", (0.0, 10.0))
    range_noise: float = declare(0.02, "range noise (1 sigma), m (HDL-64E S2: < 2 cm)", (0.0, 1.0))
    start_station: float = declare(40.0, "station where the drive starts, m (the street reaches as far behind the car)", (-1000.0, 1e6))
    body_roll_deg_per_g: float = declare(4.0, "body roll outward per g of lateral acceleration, degrees", (0.0, 20.0))

    def curve_roll(self, speed, curvature):
        """Roll in a curve, radians: a car body rolls outward, in proportion to the lateral acceleration.

        Parameters
        ----------
        speed, curvature
            As in :meth:`RideParams.curve_roll`.

        Returns
        -------
        float or array
            Roll, radians.
        """
        return math.radians(self.body_roll_deg_per_g) * speed ** 2 * curvature / 9.81


SENSORS = {"vlp16": RideParams, "hdl64": DriveParams}  # sensor name -> its platform's parameters


def sensor_params(name: str) -> type[RideParams]:
    """The parameter class of sensor ``name`` (``vlp16``: bicycle, ``hdl64``: car); unknown: ParameterError.

    Parameters
    ----------
    name : str
        A key of SENSORS.

    Returns
    -------
    type
        RideParams or DriveParams.
    """
    try:
        return SENSORS[name]
    except (KeyError, TypeError):
        raise ParameterError(f"unknown sensor {name!r}; choose one of {', '.join(SENSORS)} "
                             "(vlp16: Velodyne VLP-16 on a bicycle, hdl64: Velodyne HDL-64E S2 on a car)") from None
