"""The Dex-Net 2.0 state sampler: friction, object, stable pose, planar pose, camera.

A state is everything that fixes one rendered view of one object on the table:

* friction mu ~ N(mean, std) truncated to [min, max] (by rejection with a cap, then clipping);
* the object uniformly over the mesh set;
* the stable pose uniformly over the kept poses, or by their probabilities;
* the planar pose (x, y, theta) ~ U([-t, t]^2 x [0, 2 pi)) on the table;
* the camera at radius r, azimuth phi and polar angle psi (from the table normal), looking at the
  table origin, with the configured intrinsics.

``X_WO = [R_z(theta) | (x, y, 0)] @ X_stable``: the resting pose turned and moved on the table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated

import numpy as np

from dexgen.common.config import NON_NEGATIVE, POSITIVE, Range
from dexgen.common.transforms import look_at, make_pose, rot_z
from dexgen.hardware.camera import Intrinsics
from dexgen.meshes.intake import MeshEntry

MAX_TRUNCATION_DRAWS = 64


@dataclass(frozen=True)
class StateConfig:
    """The Dex-Net 2.0 state sampler; angles in radians, lengths in metres."""

    friction_mean: Annotated[float, NON_NEGATIVE] = 0.5
    friction_std: Annotated[float, NON_NEGATIVE] = 0.1
    friction_min: Annotated[float, NON_NEGATIVE] = 0.0
    friction_max: Annotated[float, NON_NEGATIVE] = 1.0
    #: Draw the stable pose by its probability instead of uniformly over the kept poses.
    pose_by_probability: bool = False
    planar_translation: Annotated[float, NON_NEGATIVE] = 0.1
    camera_radius: Annotated[tuple[float, float], POSITIVE] = (0.65, 0.75)
    camera_azimuth: Annotated[tuple[float, float], Range(ge=-4 * math.pi, le=4 * math.pi)] = (
        0.0, 2.0 * math.pi)
    camera_polar: Annotated[tuple[float, float], Range(ge=0.0, lt=math.pi / 2)] = (
        0.05 * math.pi, 0.1 * math.pi)
    intrinsics: Intrinsics = field(default_factory=Intrinsics)

    def __post_init__(self) -> None:
        for name in ("friction", "camera_radius", "camera_azimuth", "camera_polar"):
            lo, hi = ((self.friction_min, self.friction_max) if name == "friction"
                      else getattr(self, name))
            if lo > hi:
                what = "friction_min, friction_max" if name == "friction" else name
                raise ValueError(f"{what}: the low end {lo} is above the high end {hi}")


@dataclass(frozen=True)
class SceneConfig:
    """What ``dexgen show-state`` needs: the mesh folder and the state sampler."""

    meshes_dir: str = "data/meshes/train"
    state: StateConfig = field(default_factory=StateConfig)


@dataclass(frozen=True)
class State:
    """One sampled state. Poses are 4 x 4 in the world (table) frame."""

    mu: float
    object_index: int
    object_id: str
    pose_index: int
    planar: tuple[float, float, float]  # x, y, theta
    camera: tuple[float, float, float]  # radius, azimuth, polar
    X_WO: np.ndarray
    X_WC: np.ndarray
    intrinsics: Intrinsics

    def describe(self) -> str:
        x, y, th = self.planar
        r, az, pol = self.camera
        return (f"{self.object_id} pose {self.pose_index} | mu {self.mu:.3f} | "
                f"x {x * 100:+.1f} cm y {y * 100:+.1f} cm theta {np.degrees(th):.0f} deg | "
                f"camera r {r:.3f} m az {np.degrees(az):.0f} deg polar {np.degrees(pol):.1f} deg")


def sample_truncated_normal(rng: np.random.Generator, mean: float, std: float, lo: float,
                            hi: float) -> float:
    """One draw of N(mean, std) truncated to [lo, hi] (rejection, capped; then clipped)."""
    if std <= 0:
        return float(np.clip(mean, lo, hi))
    for _ in range(MAX_TRUNCATION_DRAWS):
        v = rng.normal(mean, std)
        if lo <= v <= hi:
            return float(v)
    return float(np.clip(mean, lo, hi))


def sample_friction(rng: np.random.Generator, cfg: StateConfig) -> float:
    """One friction coefficient of the state distribution (``friction_*`` of ``cfg``)."""
    return sample_truncated_normal(rng, cfg.friction_mean, cfg.friction_std, cfg.friction_min,
                                   cfg.friction_max)


def camera_pose(radius: float, azimuth: float, polar: float) -> np.ndarray:
    """X_WC of a camera on the sphere of ``radius`` about the table origin, looking at it."""
    eye = radius * np.array([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth),
                             np.cos(polar)])
    return look_at(eye, np.zeros(3))


def sample_camera(rng: np.random.Generator, cfg: StateConfig) -> tuple[float, float, float]:
    """(radius, azimuth, polar) of a camera from the state distribution, drawn in that order;
    :func:`camera_pose` gives its X_WC."""
    radius = rng.uniform(*cfg.camera_radius)
    azimuth = rng.uniform(*cfg.camera_azimuth)
    polar = rng.uniform(*cfg.camera_polar)
    return float(radius), float(azimuth), float(polar)


def sample_view(rng: np.random.Generator, entry: MeshEntry, object_index: int, pose: int,
                cfg: StateConfig) -> State:
    """Draw the friction, planar pose and camera of a state whose object and pose are given."""
    mu = sample_friction(rng, cfg)
    t = cfg.planar_translation
    x, y = rng.uniform(-t, t, size=2)
    theta = rng.uniform(0.0, 2.0 * np.pi)
    X_WO = make_pose(rot_z(theta), np.array([x, y, 0.0])) @ entry.stable_poses[pose]
    camera = sample_camera(rng, cfg)
    return State(mu, object_index, entry.id, pose, (float(x), float(y), float(theta)),
                 camera, X_WO, camera_pose(*camera), cfg.intrinsics)


def sample_state(rng: np.random.Generator, meshes: list[MeshEntry], cfg: StateConfig) -> State:
    """Draw one state over ``meshes`` (the entries of a mesh manifest)."""
    if not meshes:
        raise ValueError("the mesh set is empty")
    k = int(rng.integers(len(meshes)))
    entry = meshes[k]
    probs = entry.stable_probabilities
    if cfg.pose_by_probability:
        pose = int(rng.choice(len(probs), p=probs / probs.sum()))
    else:
        pose = int(rng.integers(len(probs)))
    return sample_view(rng, entry, k, pose, cfg)
