"""The logistic-regression baseline of the lecture notes: a grid of heights around the grasp.

Features (lecture 14, "Consider simple grid of features"): the crop averaged down to a
``grid x grid`` grid of heights relative to the grasp depth (``z - depth``, metres), the grasp
depth itself, and a constant bias term of 1. The model is ``p(y = 1 | x) = sigma(theta^T x)``,
trained by gradient descent on the cross-entropy ``E(theta)`` with the lecture's update
``theta_new = theta_old - beta * sum_i (sigma(theta^T x_i) - y_i) x_i`` (here averaged over the
batch and on standardised features, which only rescales beta).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexgen.common.files import write_json

#: The baseline's file in a model directory, written by training (or ``gqcnn baseline``).
BASELINE_FILE = "baseline_logistic.json"


#: The side of the baseline's grid of block-averaged heights (the crop's side a multiple).
GRID = 8


def sigmoid(t: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * t))


def gradient(theta: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The lecture's gradient of E: sum_i (sigma(theta^T x_i) - y_i) x_i. x : (N, F), y : (N,)."""
    return (sigmoid(x @ theta) - y) @ x


def gradient_step(theta: np.ndarray, x: np.ndarray, y: np.ndarray, beta: float) -> np.ndarray:
    """theta_new = theta_old - beta * grad E(theta_old)."""
    return theta - beta * gradient(theta, x, y)


def height_features(images: np.ndarray, depths: np.ndarray, grid: int = GRID) -> np.ndarray:
    """(N, grid^2 + 2) features: block-averaged heights above the grasp depth, the depth, 1."""
    im = np.asarray(images, dtype=np.float64)
    n, s = im.shape[0], im.shape[1]
    if s % grid:
        raise ValueError(f"crop size {s} is not a multiple of the grid {grid}")
    b = s // grid
    blocks = im.reshape(n, grid, b, grid, b).mean(axis=(2, 4)).reshape(n, -1)
    rel = np.asarray(depths, dtype=np.float64)[:, None] - blocks  # heights above the grasp depth
    return np.concatenate([rel, np.asarray(depths, dtype=np.float64)[:, None],
                           np.ones((n, 1))], axis=1)


@dataclass
class LogisticBaseline:
    """Standardised height-grid features and their weights."""

    mean: np.ndarray
    std: np.ndarray
    theta: np.ndarray
    grid: int = GRID

    def features(self, images: np.ndarray, depths: np.ndarray) -> np.ndarray:
        x = height_features(images, depths, self.grid)
        x[:, :-1] = (x[:, :-1] - self.mean) / self.std
        return x

    def predict(self, images: np.ndarray, depths: np.ndarray) -> np.ndarray:
        """P(success) (N,)."""
        return sigmoid(self.features(images, depths) @ self.theta)

    def save(self, path: str | Path) -> None:
        write_json(path, {"grid": self.grid, "mean": self.mean.tolist(),
                          "std": self.std.tolist(), "theta": self.theta.tolist()}, indent=None)

    @classmethod
    def load(cls, path: str | Path) -> LogisticBaseline:
        """The baseline saved at ``path`` (a file, or a model directory holding one)."""
        path = Path(path)
        if path.is_dir():
            path = path / BASELINE_FILE
        try:
            d = json.loads(path.read_text())
            return cls(np.array(d["mean"]), np.array(d["std"]), np.array(d["theta"]), d["grid"])
        except FileNotFoundError:
            raise ValueError(f"{path}: missing; train the model again or run `gqcnn baseline "
                             "MODEL DATASET`") from None
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{path}: not a logistic baseline ({exc})") from None


def fit_logistic(images: np.ndarray, depths: np.ndarray, labels: np.ndarray, grid: int = GRID,
                 iterations: int = 500, beta: float = 1.0) -> LogisticBaseline:
    """Full-batch gradient descent (mean gradient, step ``beta``) on standardised features."""
    x = height_features(images, depths, grid)
    mean, std = x[:, :-1].mean(axis=0), x[:, :-1].std(axis=0) + 1e-12
    x[:, :-1] = (x[:, :-1] - mean) / std
    y = np.asarray(labels, dtype=np.float64)
    theta = np.zeros(x.shape[1])
    for _ in range(iterations):
        theta = gradient_step(theta, x, y, beta / len(y))
    return LogisticBaseline(mean, std, theta, grid)


def fit_baseline(ds, rows: int = 100_000) -> LogisticBaseline:
    """The baseline fitted on the first ``rows`` rows (shard order) of a training split
    (a :class:`gqcnn.data.ShardDataset`)."""
    from gqcnn.data import collect

    images, depths, labels = collect(ds, rows)
    return fit_logistic(images, depths, labels)
