"""Rotations and poses shared by every stage that moves points between frames.

One convention everywhere: a pose (roll, pitch, yaw), radians, maps sensor to world as
R = Rz(yaw) Ry(pitch) Rx(roll), the aerospace/GNSS-INS order.
"""
from __future__ import annotations

import numpy as np


def rotation_rpy(roll, pitch, yaw) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll); array arguments give (..., 3, 3)."""
    roll, pitch, yaw = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (roll, pitch, yaw)))
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    R = np.empty(roll.shape + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def rpy_from_rotation(R) -> np.ndarray:
    """(roll, pitch, yaw) of R = Rz(yaw) Ry(pitch) Rx(roll); (..., 3)."""
    R = np.asarray(R, dtype=np.float64)
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def pose_matrices(x, y, z, roll, pitch, yaw) -> np.ndarray:
    """(N, 4, 4) sensor-to-world matrices from pose columns.

    Parameters
    ----------
    x, y, z : array (N,) or float
        Sensor positions.
    roll, pitch, yaw : array (N,) or float
        Orientations in radians, composed as :func:`rotation_rpy` does.

    Returns
    -------
    array (N, 4, 4)
        ``[R t; 0 1]`` per pose.
    """
    x = np.atleast_1d(np.asarray(x, dtype=np.float64))
    m = np.zeros((len(x), 4, 4))
    m[:, :3, :3] = rotation_rpy(np.atleast_1d(roll), np.atleast_1d(pitch), np.atleast_1d(yaw))
    m[:, 0, 3], m[:, 1, 3], m[:, 2, 3] = x, np.atleast_1d(y), np.atleast_1d(z)
    m[:, 3, 3] = 1.0
    return m
