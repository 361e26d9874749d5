"""SE(3) helpers: poses are 4 x 4 homogeneous arrays named by frames (``X_WC``: camera in world).

The world is the table frame (z up, table top at z = 0); the camera frame is OpenCV's (x right,
y down, z forward).
"""

from __future__ import annotations

import numpy as np


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4 x 4 pose from a rotation (3, 3) and a translation (3,)."""
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = t
    return X


def invert(X_AB: np.ndarray) -> np.ndarray:
    """X_BA from X_AB (..., 4, 4), using R^T rather than a general inverse."""
    X = np.asarray(X_AB, dtype=np.float64)
    R = X[..., :3, :3]
    t = X[..., :3, 3]
    out = np.zeros_like(X)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def transform_points(X_AB: np.ndarray, p_B: np.ndarray) -> np.ndarray:
    """Points (..., 3) in frame B expressed in frame A."""
    X = np.asarray(X_AB, dtype=np.float64)
    return np.asarray(p_B, dtype=np.float64) @ X[:3, :3].T + X[:3, 3]


def rotate_vectors(X_AB: np.ndarray, v_B: np.ndarray) -> np.ndarray:
    """Directions (..., 3) in frame B expressed in frame A (rotation only)."""
    return np.asarray(v_B, dtype=np.float64) @ np.asarray(X_AB, dtype=np.float64)[:3, :3].T


def rot_z(theta: float) -> np.ndarray:
    """Rotation (3, 3) by ``theta`` radians about z."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def look_at(eye_W: np.ndarray, target_W: np.ndarray, up_W=(0.0, 0.0, 1.0)) -> np.ndarray:
    """X_WC of an OpenCV camera at ``eye_W`` whose z axis points at ``target_W``.

    The image's y axis (down) is aligned with ``-up`` as far as possible; when the view is parallel
    to ``up`` the world x axis is used instead.
    """
    eye = np.asarray(eye_W, dtype=np.float64)
    z = np.asarray(target_W, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    up = np.asarray(up_W, dtype=np.float64)
    x = np.cross(z, -up) if abs(np.dot(z, up)) < 1 - 1e-9 else np.cross(z, [0.0, -1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_pose(np.stack([x, y, z], axis=1), eye)


def pose_to_quaternion(X: np.ndarray) -> np.ndarray:
    """(7,) translation + unit quaternion (w, x, y, z) of a pose, w >= 0."""
    R = np.asarray(X, dtype=np.float64)[:3, :3]
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.zeros(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q) / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    return np.r_[np.asarray(X)[:3, 3], q]
