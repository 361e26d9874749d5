"""The volumetric policy: depth images fused into the workspace's TSDF, the volumetric network's
quality, orientation and width at every voxel, and the best grasp among the local maxima of the
quality that the opened gripper reaches clear in the volume.

Voxels that may hold a grasp centre, as the training grasps' centres lie (below a surface point
along the approach): above the table's layer, not seen in front of the surface, and within
``reach`` of the surface band (the seen voxels within half the truncation of it). The quality
is smoothed (a Gaussian of ``smooth_voxels``), its local maxima over a ``nms_voxels`` cube above
``threshold`` are ranked, at most ``max_tests`` of them, and each is tried at its voxel's centre
and moved back along its approach in half-voxel steps up to ``backoff`` (the training grasps
were drawn no deeper than their gripper stays clear); the best that is clear
(:func:`dexgen.grasps.volume_sampling.clear_in_volume`) at its least back-off is the plan, with
the predicted orientation and width.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import numpy as np
import torch

from dexgen.common.config import FRACTION, NON_NEGATIVE, Range
from dexgen.hardware.camera import Intrinsics
from dexgen.hardware.gripper import GripperConfig
from dexgen.scene.tsdf import TSDFConfig, TSDFVolume


@dataclass(frozen=True)
class VolumePolicyConfig:
    """The volumetric policy's selection (VGN: threshold 0.9, 4-voxel maxima, sigma 1)."""

    threshold: Annotated[float, FRACTION] = 0.5
    nms_voxels: Annotated[int, Range(ge=1, le=64)] = 4
    smooth_voxels: Annotated[float, NON_NEGATIVE] = 1.0
    #: A grasp centre lies at most this far from the seen surface (m).
    reach: Annotated[float, NON_NEGATIVE] = 0.045
    #: Local maxima tested for clearance, best first.
    max_tests: Annotated[int, Range(ge=1, le=100_000)] = 64
    #: How far a maximum may move back along its approach to clear the gripper (m).
    backoff: Annotated[float, NON_NEGATIVE] = 0.03


@dataclass
class VolumePlan:
    """A plan: found, X_WG (4, 4) world frame, q, width (m), the voxel, seconds spent
    (fusion, network, selection) and the number of maxima considered."""

    found: bool
    X_WG: np.ndarray | None = None
    q: float = float("nan")
    width: float = float("nan")
    voxel: tuple[int, int, int] | None = None
    seconds: dict = field(default_factory=dict)
    maxima: int = 0


def read_camera_pose(path: str | Path | bytes, name: str = "camera_pose") -> np.ndarray:
    """X_WC (4, 4) from a JSON file (or its bytes, errors naming ``name``): a 4 x 4 list or an
    object with ``X_WC``; ``ValueError`` naming the file otherwise."""
    text = path if isinstance(path, bytes) else None
    path = name if text is not None else path
    try:
        data = json.loads(text if text is not None else Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: cannot read the camera pose ({exc})") from None
    X = data.get("X_WC") if isinstance(data, dict) else data
    try:
        X = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError):
        X = np.zeros(0)
    if X.shape != (4, 4) or not np.all(np.isfinite(X)) or not np.allclose(
            X[:3, :3] @ X[:3, :3].T, np.eye(3), atol=1e-5) or not np.allclose(X[3], [0, 0, 0, 1]):
        raise ValueError(f"{path}: the camera pose must be a rigid 4 x 4 transform X_WC (a list "
                         "of 4 rows, or an object with X_WC)")
    return X


def is_volumetric(model_dir: str | Path | None) -> bool:
    """Whether a model folder holds the volumetric network (its model.json's kind)."""
    if model_dir is None:
        return False
    try:
        return json.loads((Path(model_dir) / "model.json").read_text()).get(
            "kind") == "volumetric"
    except (OSError, json.JSONDecodeError, AttributeError):
        return False


def quaternion_matrix(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of a unit quaternion (w, x, y, z)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def candidate_voxels(vol: TSDFVolume, reach: float) -> np.ndarray:
    """(R, R, R) bool — the voxels that may hold a grasp centre: above the floor's layer, not
    seen in front of the surface (behind it, or unseen), within ``reach`` of the seen surface
    band."""
    from scipy import ndimage

    band = (vol.weight > 0) & (np.abs(vol.tsdf) < 0.5)
    if not band.any():
        return np.zeros_like(band)
    dist = ndimage.distance_transform_edt(~band) * vol.cfg.voxel
    ok = (dist <= reach) & ~((vol.weight > 0) & (vol.tsdf > 0))
    ok[:, :, 0] = False
    return ok


class VolumePolicy:
    """``plan(depths, intrinsics, X_WCs) -> VolumePlan`` with a volumetric model folder
    (:func:`gqcnn.volume_train.load_volume_model`)."""

    def __init__(self, model_dir, cfg: VolumePolicyConfig = VolumePolicyConfig(),
                 gripper: GripperConfig | None = None) -> None:
        from dexgen.common.config import from_dict
        from gqcnn.volume_train import load_volume_model

        self.net, self.meta = load_volume_model(model_dir)
        self.tsdf_cfg = from_dict(TSDFConfig, self.meta["tsdf"], f"{model_dir}: tsdf")
        self.max_width = float(self.meta["max_width"])
        self.cfg = cfg
        self.gripper = gripper or GripperConfig(max_width=self.max_width)
        from dexgen.grasps.volume_sampling import VolumeSamplerConfig, gripper_points

        # the sampler's clearance test, as the training grasps passed it (a voxel apart: the
        # occupancy is the voxel's anyway)
        self._points = gripper_points(self.gripper, VolumeSamplerConfig().sweep,
                                      self.tsdf_cfg.voxel)

    def fuse(self, depths: list[np.ndarray], intrinsics: Intrinsics,
             X_WCs: list[np.ndarray]) -> TSDFVolume:
        """The images (each (H, W) metres, 0 or NaN holes) fused into the model's volume."""
        from dexgen.scene.tsdf import fuse

        return fuse(depths, intrinsics, X_WCs, self.tsdf_cfg)

    def plan(self, depths: list[np.ndarray], intrinsics: Intrinsics,
             X_WCs: list[np.ndarray]) -> VolumePlan:
        t0 = time.perf_counter()
        vol = self.fuse(depths, intrinsics, X_WCs)
        return self.plan_volume(vol, t0)

    def plan_volume(self, vol: TSDFVolume, t0: float | None = None) -> VolumePlan:
        """Plan on a fused volume."""
        from scipy import ndimage

        from dexgen.grasps.volume_sampling import clear_in_volume, free_space
        from gqcnn.volume_net import network_input

        t0 = time.perf_counter() if t0 is None else t0
        t1 = time.perf_counter()
        tsdf = np.where(vol.weight > 0, vol.tsdf, np.nan).astype(np.float32)
        with torch.inference_mode():
            logit, quat, width = self.net(network_input(torch.from_numpy(tsdf[None])))
        q = torch.sigmoid(logit[0]).numpy()
        quat, width = quat[0].numpy(), width[0].numpy()
        t2 = time.perf_counter()
        cfg = self.cfg
        if cfg.smooth_voxels > 0:
            q = ndimage.gaussian_filter(q, cfg.smooth_voxels)
        q = np.where(candidate_voxels(vol, cfg.reach), q, 0.0)
        peak = (q == ndimage.maximum_filter(q, size=cfg.nms_voxels)) & (q > cfg.threshold)
        idx = np.argwhere(peak)
        order = np.argsort(-q[tuple(idx.T)], kind="stable")[:cfg.max_tests]
        idx = idx[order]
        plan = VolumePlan(False, maxima=len(idx))
        if len(idx):
            X = np.tile(np.eye(4), (len(idx), 1, 1))
            for n, (i, j, k) in enumerate(idx):
                X[n, :3, :3] = quaternion_matrix(quat[:, i, j, k])
            centre = vol.origin_W + (idx + 0.5) * vol.cfg.voxel
            free = free_space(vol)
            backs = np.arange(0.0, cfg.backoff + 1e-9, vol.cfg.voxel / 2)
            clear = np.zeros((len(backs), len(idx)), dtype=bool)
            for b, back in enumerate(backs):
                X[:, :3, 3] = centre - back * X[:, :3, 2]
                clear[b] = clear_in_volume(vol, free, X, self._points)
            hit = np.flatnonzero(clear.any(axis=0))
            if len(hit):  # the best maximum that clears, at its least back-off
                n = int(hit[0])
                b = int(np.argmax(clear[:, n]))
                X[n, :3, 3] = centre[n] - backs[b] * X[n, :3, 2]
                i, j, k = (int(v) for v in idx[n])
                plan = VolumePlan(True, X[n].copy(), float(q[i, j, k]),
                                  float(np.clip(width[i, j, k], 0, 1) * self.max_width),
                                  (i, j, k), maxima=len(idx))
        t3 = time.perf_counter()
        plan.seconds = {"fusion": t1 - t0, "network": t2 - t1, "selection": t3 - t2,
                        "total": t3 - t0}
        return plan
