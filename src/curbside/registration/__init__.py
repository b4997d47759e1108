"""Registration of a local scan to national coordinates (seed paper 002, section 3.5).

Marking corners are matched to GNSS control points without known correspondences (RANSAC), the
fit is refined by ICP, and the phone's IMU drift is fitted in time to the control points and to
the overlap between passes; residuals come per control point and leave-one-out.
"""
from .coarse import CoarseMatch, coarse_match
from .control import ControlPoints, read_control_points, write_control_points
from .core import Registration, RegistrationParams, corner_observations, marking_corners, register_scan
from .datum import check_in_area, national_crs, reproject_points
from .drift import DriftModel, apply_corrected, fit_drift
from .icp import ICPStats, apply_transform, estimate_normals, icp_point_to_plane, icp_point_to_point, rigid_fit
from .residuals import leave_one_out, plot_residuals, rigid_leave_one_out

__all__ = [
    "CoarseMatch", "ControlPoints", "DriftModel", "ICPStats", "Registration", "RegistrationParams", "apply_corrected",
    "apply_transform", "check_in_area", "coarse_match", "corner_observations", "estimate_normals", "fit_drift",
    "icp_point_to_plane", "icp_point_to_point", "leave_one_out", "marking_corners", "national_crs", "plot_residuals",
    "read_control_points", "register_scan", "reproject_points", "rigid_fit", "rigid_leave_one_out", "write_control_points",
]
