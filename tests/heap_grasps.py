"""Grasps of the heap and clutter tests."""

from __future__ import annotations

import numpy as np


def top_grasp(x: float, z: float) -> np.ndarray:
    """(4, 4) X_WG — a grasp closing along world x at (x, 0, z), approached from straight
    above."""
    X = np.eye(4)
    X[:3, :3] = np.column_stack([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    X[:3, 3] = [x, 0.0, z]
    return X
