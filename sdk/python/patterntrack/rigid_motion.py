"""Rotations and rigid poses: log/exp maps, and poses between (or beyond) two poses.

4x4 homogeneous poses (x_a = R x_b + t, metres), rotation vectors in radians.
"""

from __future__ import annotations

import math

import numpy as np


def rotation_angle(R: np.ndarray) -> float:
    return math.acos(float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def log_rotation(R: np.ndarray) -> np.ndarray:
    """Axis times angle (rad) of a rotation matrix."""
    angle = rotation_angle(R)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-9:
        return 0.5 * w
    if math.pi - angle < 1e-6:  # half turn: axis from the symmetric part
        axis = np.sqrt(np.clip((np.diag(R) + 1.0) / 2.0, 0.0, None))
        k = int(np.argmax(axis))
        axis *= np.sign(np.where(np.arange(3) == k, 1.0, R[k] + R[:, k]))
        return angle * axis / np.linalg.norm(axis)
    return angle / (2.0 * math.sin(angle)) * w


def exp_rotation(v: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.eye(3)
    k = v / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def interpolate_pose(T0: np.ndarray, T1: np.ndarray, s: float) -> np.ndarray:
    """The pose a fraction s of the way from T0 to T1 (geodesic rotation, linear
    translation); s outside [0, 1] extrapolates at constant velocity."""
    T = np.eye(4)
    T[:3, :3] = T0[:3, :3] @ exp_rotation(s * log_rotation(T0[:3, :3].T @ T1[:3, :3]))
    T[:3, 3] = (1.0 - s) * T0[:3, 3] + s * T1[:3, 3]
    return T
