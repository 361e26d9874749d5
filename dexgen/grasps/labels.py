"""The ground truth: what happens to a grasp on an object in a state (Dex-Net's analytic rule).

A grasp succeeds when its jaws, closing along its axis, reach contacts whose robust epsilon
(soft fingers, the state's friction perturbed as in :mod:`dexgen.grasps.robust`) exceeds the label
``threshold`` (Dex-Net's delta = 0.002) and the opened gripper is clear of the object and the
table at the grasp and along a straight approach (:mod:`dexgen.grasps.collision`, python-fcl).
:func:`is_positive` is that rule, stated once; :class:`LabelConfig` is the one home of its
settings, recorded with every dataset (its manifest's ``config.labels``) and read back from there
by training and evaluation (:func:`dataset_labels`).

Two callers, one set of parts:

* :func:`label_object` — the dataset: grasps sampled on the mesh, robust epsilon once per object
  at the mean state friction (0.5, perturbed by sigma 0.1, the same spread as the state sampler's
  friction, so one label serves every state), table-parallel and collision filters per stable
  pose (any of the approach directions clear);
* :func:`grasp_outcomes` — the evaluation (and any later ground truth beside it): given 6-DoF
  grasps ``X_WG`` on the object at ``X_WO`` and the state's friction (or the labels' own,
  ``outcome_friction: mean``), robust epsilon, the approach along each grasp's own z and
  success; :func:`graspable` asks it whether any mesh-sampled grasp, executed top-down from the
  camera, succeeds (the reference for an image planner's "no grasp").
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Annotated

import numpy as np
import trimesh

from dexgen.common.config import NON_NEGATIVE, ConfigError, from_dict
from dexgen.common.transforms import invert
from dexgen.grasps.antipodal import AntipodalConfig, Grasps, sample_antipodal
from dexgen.grasps.collision import CollisionConfig, approach_clear, collision_free
from dexgen.grasps.objects import GraspObject
from dexgen.grasps.robust import RobustConfig, RobustLabels, robust_epsilon
from dexgen.hardware.gripper import GripperConfig

log = logging.getLogger(__name__)


OUTCOME_FRICTIONS = ("state", "mean")


@dataclass(frozen=True)
class LabelConfig:
    """Everything that makes a grasp label."""

    gripper: GripperConfig = field(default_factory=GripperConfig)
    antipodal: AntipodalConfig = field(default_factory=AntipodalConfig)
    robust: RobustConfig = field(default_factory=RobustConfig)
    collision: CollisionConfig = field(default_factory=CollisionConfig)
    #: The friction of the dataset's robust epsilon (the state sampler's mean).
    friction: Annotated[float, NON_NEGATIVE] = 0.5
    #: A grasp is positive when its robust epsilon exceeds this (and it is collision-free).
    threshold: Annotated[float, NON_NEGATIVE] = 0.002
    #: The friction :func:`grasp_outcomes` (the evaluation's ground truth and the image-sampled
    #: datapoints) takes robust epsilon at: "state", the state's own mu (perturbed by the robust
    #: sigma), or "mean", ``friction`` as the mesh-sampled labels do (robust over the state
    #: sampler's spread, so the label does not hang on a friction no image shows).
    outcome_friction: str = "state"

    def __post_init__(self) -> None:
        if self.outcome_friction not in OUTCOME_FRICTIONS:
            raise ValueError(f"outcome_friction must be one of {OUTCOME_FRICTIONS}, got "
                             f"{self.outcome_friction!r}")


def is_positive(robust_eps: np.ndarray, collision_free: np.ndarray | None,
                threshold: float) -> np.ndarray:
    """The label rule: robust epsilon (n,) > threshold and collision-free (n,) bool (None: not
    required)."""
    positive = np.asarray(robust_eps) > threshold
    if collision_free is not None:  # not in place: robust_eps (1, G) broadcasts over poses (P, G)
        positive = positive & np.asarray(collision_free).astype(bool)
    return positive


def dataset_labels(manifest: dict, source: str = "manifest.json") -> LabelConfig:
    """The label config recorded in a dataset manifest (``config.labels``)."""
    try:
        data = manifest["config"]["labels"]
    except (KeyError, TypeError):
        raise ConfigError(f"{source}: the dataset manifest records no label config "
                          "(config.labels)") from None
    return from_dict(LabelConfig, data, f"{source}: config.labels")


def with_robust_samples(labels: LabelConfig, samples: int) -> LabelConfig:
    """``labels`` with robust epsilon from ``samples`` perturbations (0: unchanged)."""
    if not samples:
        return labels
    return dataclasses.replace(labels, robust=dataclasses.replace(labels.robust,
                                                                  num_samples=samples))


@dataclass(frozen=True)
class ObjectLabels:
    """Grasps of one object and their labels; per-pose arrays are (P, G)."""

    grasps: Grasps
    robust: RobustLabels
    table_parallel: np.ndarray
    collision_free: np.ndarray

    def positive(self, threshold: float) -> np.ndarray:
        """(P, G) bool: :func:`is_positive` per stable pose."""
        return is_positive(self.robust.robust_epsilon[None, :], self.collision_free, threshold)

    def positive_rate(self, threshold: float) -> float:
        """Positives among the table-parallel (pose, grasp) pairs: the datapoints."""
        n = int(self.table_parallel.sum())
        return float(self.positive(threshold).sum() / n) if n else float("nan")


def label_object(obj: GraspObject | trimesh.Trimesh, stable_poses: np.ndarray,
                 rng: np.random.Generator, cfg: LabelConfig | None = None,
                 timings: dict[str, float] | None = None) -> ObjectLabels:
    """Sample grasps on ``obj`` (object frame; a mesh is wrapped in a :class:`GraspObject`) and
    label them for every stable pose (P, 4, 4).

    ``timings``, when given, accumulates the seconds of ``grasps_labels`` and ``collisions``.
    """
    cfg = cfg or LabelConfig()
    if not isinstance(obj, GraspObject):
        obj = GraspObject(obj)
    t0 = time.perf_counter()
    grasps = sample_antipodal(obj.mesh, rng, cfg.gripper.max_width, cfg.antipodal, obj.caster)
    labels = robust_epsilon(obj.caster, grasps.centers, grasps.axes, cfg.friction,
                            cfg.gripper.max_width, rng, cfg.robust)
    t1 = time.perf_counter()
    poses = np.asarray(stable_poses, dtype=np.float64).reshape(-1, 4, 4)
    parallel = np.zeros((len(poses), len(grasps)), dtype=bool)
    free = np.zeros_like(parallel)
    for k, X_WO in enumerate(poses):
        parallel[k], free[k] = collision_free(obj.mesh, X_WO, grasps.centers, grasps.axes,
                                              cfg.gripper, cfg.collision,
                                              obj.collider(X_WO, cfg.gripper))
    if timings is not None:
        timings["grasps_labels"] = timings.get("grasps_labels", 0.0) + t1 - t0
        timings["collisions"] = timings.get("collisions", 0.0) + time.perf_counter() - t1
    if len(grasps) == 0:
        log.info("object has no antipodal grasp: no labels")
    return ObjectLabels(grasps, labels, parallel, free)


@dataclass(frozen=True)
class GraspOutcomes:
    """Ground truth of n grasps: robust epsilon (n,), collision-free (n,) bool, success (n,),
    and the robust labels in full (std, nominal epsilon, force closure)."""

    robust_epsilon: np.ndarray
    collision_free: np.ndarray
    success: np.ndarray
    robust: RobustLabels


def grasp_outcomes(obj: GraspObject, X_WO: np.ndarray, mu: float, X_WG: np.ndarray,
                   rng: np.random.Generator, cfg: LabelConfig) -> GraspOutcomes:
    """What happens to grasps X_WG (n, 4, 4) (x_G closing, z_G approach) on ``obj`` at X_WO
    (4, 4) with the state's friction ``mu``: robust epsilon at ``mu`` (at ``cfg.friction`` when
    ``cfg.outcome_friction`` is "mean"), the approach of ``cfg.collision.approach_dist`` along
    each z_G clear, and :func:`is_positive`."""
    X_WG = np.asarray(X_WG, dtype=np.float64).reshape(-1, 4, 4)
    X_OG = invert(X_WO)[None] @ X_WG
    mu = mu if cfg.outcome_friction == "state" else cfg.friction
    labels = robust_epsilon(obj.caster, X_OG[:, :3, 3], X_OG[:, :3, 0], mu,
                            cfg.gripper.max_width, rng, cfg.robust)
    collider = obj.collider(X_WO, cfg.gripper)
    free = np.array([approach_clear(collider, X, cfg.collision.approach_dist,
                                    cfg.collision.approach_step) for X in X_WG], dtype=bool)
    return GraspOutcomes(labels.robust_epsilon, free,
                         is_positive(labels.robust_epsilon, free, cfg.threshold), labels)


def top_down_grasps(grasps: Grasps, X_WO: np.ndarray, X_WC: np.ndarray,
                    max_tilt: float = math.radians(30.0)) -> np.ndarray:
    """X_WG (m, 4, 4) — the object-frame grasps (G of them) executed as the image planner
    executes its grasps: approach z_G along the camera's z, closing axis x_G the grasp's axis
    projected onto the image plane (y_G = z_G x x_G), centre unchanged; only the m grasps
    whose axis lies within ``max_tilt`` radians of the image plane."""
    X_CO = invert(np.asarray(X_WC, np.float64)) @ np.asarray(X_WO, np.float64)
    c_C = grasps.centers @ X_CO[:3, :3].T + X_CO[:3, 3]
    a_C = grasps.axes @ X_CO[:3, :3].T
    keep = np.abs(a_C[:, 2]) <= math.sin(max_tilt) * np.linalg.norm(a_C, axis=1)
    x = a_C[keep] * np.array([1.0, 1.0, 0.0])
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    X_CG = np.tile(np.eye(4), (len(x), 1, 1))
    X_CG[:, :3, 0] = x
    X_CG[:, :3, 1] = np.cross(np.array([0.0, 0.0, 1.0]), x)
    X_CG[:, :3, 2] = np.array([0.0, 0.0, 1.0])
    X_CG[:, :3, 3] = c_C[keep]
    return np.asarray(X_WC, np.float64)[None] @ X_CG


def graspable(obj: GraspObject, grasps: Grasps, X_WO: np.ndarray, X_WC: np.ndarray, mu: float,
              rng: np.random.Generator, cfg: LabelConfig, max_grasps: int = 64) -> bool:
    """Whether the object at X_WO admits a successful grasp seen from the camera at X_WC: any
    of (a random ``max_grasps`` of) its mesh-sampled ``grasps``, as :func:`top_down_grasps`,
    succeeds under :func:`grasp_outcomes` — the reference for "no grasp" of an image planner."""
    X_WG = top_down_grasps(grasps, X_WO, X_WC)
    if len(X_WG) > max_grasps:
        X_WG = X_WG[np.sort(rng.choice(len(X_WG), max_grasps, replace=False))]
    if len(X_WG) == 0:
        return False
    return bool(grasp_outcomes(obj, X_WO, mu, X_WG, rng, cfg).success.any())
