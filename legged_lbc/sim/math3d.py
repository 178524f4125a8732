"""Vectorized rotation helpers on (N, 4) quaternions in MuJoCo's (w, x, y, z) order."""

from __future__ import annotations

import numpy as np


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(N, 4) wxyz unit quaternions → (N, 3, 3) rotation matrices (body → world)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    r = np.empty((q.shape[0], 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - w * z)
    r[:, 0, 2] = 2 * (x * z + w * y)
    r[:, 1, 0] = 2 * (x * y + w * z)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - w * x)
    r[:, 2, 0] = 2 * (x * z - w * y)
    r[:, 2, 1] = 2 * (y * z + w * x)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def rotate_inverse(rot: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Express world vectors v (N, 3) in the body frame of rotations rot (N, 3, 3)."""
    return np.einsum("nji,nj->ni", rot, v)


def yaw_of(rot: np.ndarray) -> np.ndarray:
    """Heading angle (N,) of the body x axis projected on the horizontal plane."""
    return np.arctan2(rot[:, 1, 0], rot[:, 0, 0])


def yaw_quat(yaw: np.ndarray) -> np.ndarray:
    """(N,) yaw angles → (N, 4) wxyz quaternions about world z."""
    q = np.zeros((yaw.shape[0], 4))
    q[:, 0] = np.cos(yaw / 2)
    q[:, 3] = np.sin(yaw / 2)
    return q
