"""A model loaded once, planning many images: what ``gqcnn plan`` (one image or a folder) and
``gqcnn serve`` (every request) share.

:class:`Planner` loads the model, resolves the policy for its setup (the setup's gripper and
crops unless the policy config names its own gripper) and plans one image at a time with
:meth:`Planner.plan`, after checking the inputs against each other and against the setup. It
holds no per-image state: plans on several threads at once share the network, each with its own
random stream (``seed``). Bad input raises :class:`InputError`, which names the input (a file,
or a form field of the server) and says what is wrong.
"""

from __future__ import annotations

import io
import logging
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from dexgen.common.config import with_overrides
from dexgen.dataset.setups import misfits, other_focal_lengths, setup_policy
from dexgen.hardware.camera import Intrinsics
from dexgen.image_sampler.depth_image import check_depth_image
from dexgen.image_sampler.resample import resample_to_focal, source_pixels
from gqcnn.held_out import model_setup
from gqcnn.model import GraspQualityModel
from gqcnn.policy import CEMPolicy, PlanResult, PolicyConfig

log = logging.getLogger(__name__)

DEFAULT_POLICY = PolicyConfig()


class InputError(ValueError):
    """A bad input; ``field`` names it (depth, intrinsics, segmask)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


def read_depth(source: str | Path | bytes, name: str) -> np.ndarray:
    """A depth image from a ``.npy`` file or its bytes (no pickles); ``name`` for errors."""
    try:
        data = source if isinstance(source, bytes) else Path(source).read_bytes()
        if not data.startswith(b"\x93NUMPY"):
            raise ValueError("not a .npy file: it does not begin with numpy's magic bytes")
        depth = np.load(io.BytesIO(data), allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise InputError("depth", f"{name}: cannot read the depth image ({why})") from None
    if not isinstance(depth, np.ndarray):
        raise InputError("depth", f"{name}: expected one array in a .npy file, got "
                                  f"{type(depth).__name__}")
    return depth


def read_mask(source: str | Path | bytes, name: str) -> np.ndarray:
    """(H, W) bool — the nonzero pixels of an image file or its bytes (any channel of a colour
    image)."""
    if isinstance(source, bytes):
        image = cv2.imdecode(np.frombuffer(source, np.uint8), cv2.IMREAD_UNCHANGED) \
            if source else None
    else:
        if not Path(source).is_file():
            raise InputError("segmask", f"{name}: no such mask file")
        image = cv2.imread(str(source), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError("segmask", f"{name}: cannot read the mask image")
    if image.ndim == 3:
        image = image[..., :3].max(axis=2)
    return image != 0


def read_intrinsics(source: str | Path | bytes, name: str) -> Intrinsics:
    """Intrinsics from our JSON or a gqcnn ``.intr`` file, or its bytes."""
    try:
        if isinstance(source, bytes):
            return Intrinsics.from_text(source.decode("utf-8", errors="replace"), name)
        return Intrinsics.from_file(source)
    except ValueError as exc:
        raise InputError("intrinsics", str(exc)) from None


@dataclass(frozen=True)
class Names:
    """What the inputs are called in error messages (file paths, or form fields)."""

    depth: str = "depth"
    intrinsics: str = "intrinsics"
    segmask: str = "segmask"


class Planner:
    """The model of ``model_dir`` and its policy (see the module docstring)."""

    def __init__(self, model_dir: str | Path, cfg: PolicyConfig = DEFAULT_POLICY,
                 bf16: bool | None = None, any_setup: bool = False,
                 opening: float | None = None) -> None:
        """``opening`` (m) changes only the opening of the gripper (the setup's, or the
        config's when it names its own)."""
        from gqcnn.dense import AngularModel, is_angular

        self.model_dir = Path(model_dir)
        dense = is_angular(model_dir)
        self.model = (AngularModel if dense else GraspQualityModel).load(model_dir)
        self.setup = model_setup(model_dir)
        if self.setup is not None:
            own_gripper = cfg.sampler.gripper != DEFAULT_POLICY.sampler.gripper
            cfg = setup_policy(cfg, self.setup, keep_gripper=own_gripper)
        if opening is not None:
            cfg = with_overrides(cfg, {"sampler": {"gripper": {"max_width": opening}}})
        self.any_setup = any_setup
        if dense:  # an angular GQ-CNN: the dense policy with the same image sampler checks
            from gqcnn.dense_policy import DensePolicy, DensePolicyConfig

            self.policy = DensePolicy(self.model, DensePolicyConfig(sampler=cfg.sampler))
            self.cfg = cfg
        else:
            self.policy = CEMPolicy(self.model, cfg, bf16=bf16)
            self.cfg = self.policy.cfg  # the model's crops

    def check(self, depth: np.ndarray, intrinsics: Intrinsics, mask: np.ndarray | None,
              names: Names = Names()) -> None:
        """Raise :class:`InputError` when the inputs do not fit each other or the setup."""
        shape = np.shape(depth)
        if len(shape) in (2, 3):
            d_shape = shape[:2]
            if (intrinsics.height, intrinsics.width) != d_shape:
                raise InputError("intrinsics", f"{names.intrinsics}: intrinsics are for "
                                 f"{intrinsics.width} x {intrinsics.height} images but "
                                 f"{names.depth} is {d_shape[1]} x {d_shape[0]} (width x "
                                 "height)")
            if mask is not None and mask.shape != d_shape:
                raise InputError("segmask", f"{names.segmask}: the mask is {mask.shape[1]} x "
                                 f"{mask.shape[0]} but {names.depth} is {d_shape[1]} x "
                                 f"{d_shape[0]} (width x height)")
        try:  # shape, finite values, units: the planner's own checks, with the file named
            d, _ = check_depth_image(depth, intrinsics, mask)
        except (ValueError, TypeError) as exc:
            raise InputError("depth", f"{names.depth}: {exc}") from None
        if self.setup is None:
            return
        valid = d > 0
        median = float(np.median(d[valid])) if valid.any() else 0.0
        why = misfits(self.setup, intrinsics, median)
        if why:
            text = (f"{names.depth}: the image does not fit the model's setup "
                    f"'{self.setup.name}': {'; '.join(why)}")
            if not self.any_setup:
                raise InputError("depth", text + " (--any-setup plans anyway)")
            log.warning("%s; planning anyway (--any-setup)", text)

    def plan(self, depth: np.ndarray, intrinsics: Intrinsics, mask: np.ndarray | None = None,
             seed: int = 0, names: Names = Names()) -> PlanResult:
        """The plan of one image (see :meth:`gqcnn.policy.CEMPolicy.plan`), after
        :meth:`check`; an image of other focal lengths than the setup camera's is planned on
        resampled to them (:mod:`dexgen.image_sampler.resample`) and the plan returned in its
        own pixels (``--any-setup``: planned as it is)."""
        self.check(depth, intrinsics, mask, names)
        other = None if self.setup is None or self.any_setup else other_focal_lengths(
            self.setup, intrinsics)
        try:
            if other is None:
                return self.policy.plan(depth, intrinsics, seed, mask)
            want = self.setup.camera.intrinsics
            log.info("%s: %s: resampled to the setup's focal lengths", names.depth, other)
            d, intr, m = resample_to_focal(np.asarray(depth, dtype=np.float32), intrinsics,
                                           want.fx, want.fy, mask)
            return in_source_pixels(self.policy.plan(d, intr, seed, m), intrinsics, intr)
        except ValueError as exc:
            raise InputError("depth", f"{names.depth}: {exc}") from None


def in_source_pixels(plan: PlanResult, source: Intrinsics, resampled: Intrinsics
                     ) -> PlanResult:
    """A plan made on a resampled image (:func:`dexgen.image_sampler.resample.
    resample_to_focal`) in the source image's pixels: centre, jaw endpoints, angle and opening
    in pixels; the 3-D grasp X_CG, the same rays, unchanged."""
    import dataclasses
    import math

    if not plan.found:
        return plan
    (r, r1, r2), (c, c1, c2) = source_pixels([plan.row, plan.p1[0], plan.p2[0]],
                                             [plan.col, plan.p1[1], plan.p2[1]], source,
                                             resampled)
    angle = math.atan2(r2 - r1, c2 - c1)  # wrapped to (-pi/2, pi/2] as the planner's
    if angle > math.pi / 2:
        angle -= math.pi
    elif angle <= -math.pi / 2:
        angle += math.pi
    return dataclasses.replace(plan, row=float(r), col=float(c), angle=angle,
                               p1=np.array([r1, c1]), p2=np.array([r2, c2]),
                               width_px=plan.width_px * source.fx / resampled.fx)
