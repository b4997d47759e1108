"""What the voxel vote needs to know about each source: its date, times, colour and attributes.

A source's acquisition date comes from the file (the LAS header's creation date, which curbside
and AHN write as the survey date; ``cloud.meta["acquisition_date"]``) or from the user; a
national tile with neither is refused. Per-point times are used where the file says its
``gps_time`` is adjusted standard GPS time (the LAS global-encoding bit): then every point has
an absolute time; otherwise every point takes the dataset's date.
"""
from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, field

import numpy as np

from ..errors import DataError, ParameterError

# Adjusted standard GPS time (GPS seconds - 1e9) -> POSIX seconds: + 1e9 + GPS epoch - leap seconds.
_GPS_EPOCH_POSIX = 315_964_800.0
GPS_LEAP_SECONDS = 18.0

#: Attributes the metadata criterion counts when they carry information (any non-zero value;
#: classification only when it holds more than "never classified"/"unclassified").
METADATA_FIELDS = ("classification", "intensity", "number_of_returns", "gps_time", "point_source_id",
                   "scan_angle", "user_data", "nir")


def parse_date(text, what: str) -> dt.date:
    """An ISO date (YYYY-MM-DD) or a ParameterError naming ``what``."""
    if isinstance(text, dt.date):
        return text
    try:
        return dt.date.fromisoformat(str(text)[:10])
    except ValueError:
        raise ParameterError(f"{what}: {text!r} is not a date; use YYYY-MM-DD") from None


def date_posix(date: dt.date) -> float:
    """POSIX seconds of midnight UTC on ``date``."""
    return dt.datetime.combine(date, dt.time(0, 0), tzinfo=dt.timezone.utc).timestamp()


def gps_standard_to_posix(gps_time: np.ndarray) -> np.ndarray:
    """POSIX seconds of LAS adjusted standard GPS times (GPS seconds less 1e9), less ``GPS_LEAP_SECONDS``."""
    return np.asarray(gps_time, dtype=np.float64) + 1e9 + _GPS_EPOCH_POSIX - GPS_LEAP_SECONDS


def posix_to_gps_standard(posix: float) -> float:
    """Standard GPS time (GPS seconds less 1e9, LAS's adjusted standard time) of POSIX seconds ``posix``."""
    return float(posix) - 1e9 - _GPS_EPOCH_POSIX + GPS_LEAP_SECONDS


@dataclass
class Source:
    """One input of the harmonisation: id (0 = the scan), name, role, date and what it carries."""

    source_id: int
    name: str
    role: str  # "scan" or "national"
    date: dt.date
    gps_standard: bool = False
    has_rgb: bool = False
    informative: set = field(default_factory=set)

    @property
    def metadata_count(self) -> int:
        """How many informative metadata fields the source carries (the metadata criterion)."""
        return len(self.informative)

    def observe(self, cloud) -> None:
        """Note which attributes of a chunk carry information (called on every chunk)."""
        if "rgb" in cloud and not self.has_rgb:
            self.has_rgb = bool(np.any(cloud["rgb"]))
        for name in METADATA_FIELDS:
            column = cloud.get(name if name != "scan_angle" else ("scan_angle" if "scan_angle" in cloud else "scan_angle_rank"))
            if column is None or name in self.informative:
                continue
            if name == "classification":
                informative = bool(np.any(np.asarray(column) > 1))
            elif name == "number_of_returns":
                informative = bool(np.any(np.asarray(column) > 1))
            else:
                informative = bool(np.any(column))
            if informative:
                self.informative.add(name)

    def point_times(self, cloud) -> np.ndarray:
        """Acquisition time of every point, POSIX seconds (the date where the file gives no absolute time)."""
        if self.gps_standard and "gps_time" in cloud:
            return gps_standard_to_posix(cloud["gps_time"])
        return np.full(len(cloud), date_posix(self.date))

    def to_json(self) -> dict:
        """The source as a JSON-ready dict (id, name, role, date, per-point time, RGB, metadata)."""
        return {"source_id": self.source_id, "name": self.name, "role": self.role, "date": self.date.isoformat(),
                "per_point_time": self.gps_standard, "rgb": self.has_rgb, "metadata": sorted(self.informative)}


def source_for(cloud, source_id: int, name: str, role: str, date=None) -> Source:
    """Describe a source from its first chunk; ``date`` (ISO) wins over the file's own.

    Raises DataError when neither the file nor the user gives a date.

    Parameters
    ----------
    cloud : Cloud
        The source's first chunk (its ``meta`` and columns).
    source_id : int
        0 for the scan, 1.. for the national tiles.
    name : str
        Name in messages and the report.
    role : str
        ``"scan"`` or ``"national"``.
    date : str, optional
        ISO acquisition date given by the user.

    Returns
    -------
    Source
    """
    if date is None:
        date = cloud.meta.get("acquisition_date")
    if date is None:
        fix = "--national-date YYYY-MM-DD" if role == "national" else "the scan's date in its header"
        raise DataError(f"{name}: no acquisition date in the file's header or metadata; give {fix} "
                        "(the recency criterion needs it)")
    src = Source(source_id, name, role, parse_date(date, f"acquisition date of {name}"),
                 gps_standard=cloud.meta.get("gps_time_type") == "standard" and "gps_time" in cloud)
    src.observe(cloud)
    return src
