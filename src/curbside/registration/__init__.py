"""Registration of a local scan to national coordinates (seed paper 002, section 3.5).

Marking corners are matched to GNSS control points without known correspondences (RANSAC), the
fit is refined by ICP, and the phone's IMU drift is fitted in time to the control points and to
the overlap between passes; residuals come per control point and leave-one-out.

The names below are imported at first use (PEP 562): ``curbside --help`` reads only
:mod:`.params`, and the stage (NumPy, SciPy, matplotlib) loads when something is registered.
"""
from __future__ import annotations

from importlib import import_module

from .params import RegistrationParams

_WHERE = {
    "CoarseMatch": "coarse", "coarse_match": "coarse",
    "ControlPoints": "control", "read_control_points": "control", "write_control_points": "control",
    "Registration": "core", "corner_observations": "core", "marking_corners": "core", "register_scan": "core",
    "check_in_area": "datum", "national_crs": "datum", "reproject_points": "datum",
    "DriftModel": "drift", "apply_corrected": "drift", "fit_drift": "drift",
    "ICPStats": "icp", "apply_transform": "icp", "estimate_normals": "icp", "icp_point_to_plane": "icp",
    "icp_point_to_point": "icp", "rigid_fit": "icp",
    "leave_one_out": "residuals", "plot_residuals": "residuals", "rigid_leave_one_out": "residuals",
}

__all__ = sorted([*_WHERE, "RegistrationParams"], key=str.lower)


def __getattr__(name: str):
    """The public name ``name`` from the submodule that defines it (imported now, kept after)."""
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(f".{_WHERE[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_WHERE))
