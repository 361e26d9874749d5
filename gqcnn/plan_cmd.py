"""``gqcnn plan MODEL --depth D.npy --intrinsics F [--segmask M.png] [--out PLAN.png]
[--config POLICY.yaml]``.

Plans a grasp with the CEM policy on a depth image (``.npy``, metres, (H, W) or (H, W, 1), holes
as 0 or NaN), prints it as JSON on standard output and, with ``--out``, writes a PNG of the depth
image with the grasp drawn. The intrinsics are our JSON (fx, fy, cx, cy, width, height) or a
gqcnn / perception ``.intr`` file; the mask is an image whose nonzero pixels are the object.
``--config`` reads a :class:`~gqcnn.policy.PolicyConfig` YAML (keys left out keep their defaults,
e.g. ``sampler: {num_samples: 100}``); ``--num-seeds``, ``--iters``, ``--opening`` (the gripper's
``max_width``) and ``--[no-]clearance``, when given, override it.

Exit status: 0 with a grasp, 1 when no grasp was found (the JSON says why), 2 on bad inputs
(``gqcnn: error: ...`` on standard error). :func:`plan_files` is the same as a function.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from dexgen.camera import Intrinsics
from dexgen.command import SEED, int_in
from dexgen.config import ConfigError, load_config, with_overrides
from dexgen.setups import misfits, setup_policy

from .cpu import tune_cpu
from .held_out import model_setup
from .model import GraspQualityModel
from .policy import CEMPolicy, PlanResult, PolicyConfig

log = logging.getLogger(__name__)

DEFAULT_POLICY = PolicyConfig()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", help="model directory (model.pt + model.json)")
    parser.add_argument("--depth", required=True, metavar="DEPTH.npy",
                        help="depth image in metres, (H, W) or (H, W, 1); 0 / NaN are holes")
    parser.add_argument("--intrinsics", required=True, metavar="FILE",
                        help="camera intrinsics: our JSON or a gqcnn .intr file")
    parser.add_argument("--segmask", metavar="MASK.png", help="object mask (nonzero = object)")
    parser.add_argument("--out", metavar="PLAN.png", help="write the grasp drawn on the depth")
    parser.add_argument("--seed", type=SEED, default=0, help="random seed (default 0)")
    parser.add_argument("--config", metavar="POLICY.yaml",
                        help="policy config (YAML, a PolicyConfig; missing keys take the "
                             "defaults); the flags below, when given, override it")
    parser.add_argument("--num-seeds", type=int, default=None,
                        help=f"seed candidates (default {DEFAULT_POLICY.sampler.num_samples})")
    parser.add_argument("--iters", type=int, default=None,
                        help=f"CEM iterations (default {DEFAULT_POLICY.num_iters})")
    parser.add_argument("--opening", type=float, default=None,
                        help="gripper opening (its max_width) in metres (default "
                             f"{DEFAULT_POLICY.sampler.gripper.max_width})")
    parser.add_argument("--clearance", action=argparse.BooleanOptionalAction, default=None,
                        help="cap grasp depths so the opened gripper clears the observed surface "
                             "(default on)")
    parser.add_argument("--bf16", action=argparse.BooleanOptionalAction, default=None,
                        help="bfloat16 inference (default: as the model was saved)")
    parser.add_argument("--threads", type=int_in(1, 1024), default=None, help="torch threads")
    parser.add_argument("--any-setup", action="store_true",
                        help="plan on an image that does not fit the model's setup (its "
                             "intrinsics, size or depth range) instead of refusing it")


def load_depth(path: str | Path) -> np.ndarray:
    """A depth image from a ``.npy`` file (no pickles)."""
    path = Path(path)
    try:
        depth = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: cannot read the depth image ({exc})") from None
    if not isinstance(depth, np.ndarray):
        raise ValueError(f"{path}: expected one array in a .npy file, got {type(depth).__name__}")
    return depth


def load_mask(path: str | Path) -> np.ndarray:
    """(H, W) bool — the nonzero pixels of an image file (any channel of a colour image)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such mask file")
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError(f"{path}: cannot read the mask image")
    if image.ndim == 3:
        image = image[..., :3].max(axis=2)
    return image != 0


def draw_plan(depth: np.ndarray, result: PlanResult) -> np.ndarray:
    """(H, W, 3) uint8 BGR — the depth image (near = bright, holes purple) with the grasp: the
    jaws (green, the opening at the grasp depth), the axis, the endpoints (red), the centre (blue)
    and q, depth and width."""
    d = np.asarray(depth, dtype=np.float64)
    d = d[..., 0] if d.ndim == 3 else d
    valid = np.isfinite(d) & (d > 0)
    lo, hi = (float(d[valid].min()), float(d[valid].max())) if valid.any() else (0.0, 1.0)
    grey = np.clip((hi - np.where(valid, d, hi)) / max(hi - lo, 1e-6), 0, 1) * 215 + 40
    img = cv2.cvtColor(grey.astype(np.uint8), cv2.COLOR_GRAY2BGR)
    img[~valid] = (80, 0, 80)  # holes in purple
    if not result.found:
        cv2.putText(img, "no grasp found", (10, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.7,
                    (0, 0, 255), 2, cv2.LINE_AA)
        return img
    c, s = math.cos(result.angle), math.sin(result.angle)
    axis = np.array([c, s])  # (x = col, y = row)
    centre = np.array([result.col, result.row])
    half = result.width_px / 2.0
    jaw = 0.25 * half * np.array([-s, c])

    def pt(p: np.ndarray) -> tuple[int, int]:
        return int(round(p[0])), int(round(p[1]))

    cv2.line(img, pt(centre - half * axis), pt(centre + half * axis), (0, 200, 0), 1, cv2.LINE_AA)
    for sign in (-1.0, 1.0):
        end = centre + sign * half * axis
        cv2.line(img, pt(end - jaw), pt(end + jaw), (0, 255, 0), 2, cv2.LINE_AA)
    for p in (result.p1, result.p2):
        cv2.circle(img, (int(round(p[1])), int(round(p[0]))), 2, (0, 0, 255), -1, cv2.LINE_AA)
    cv2.circle(img, pt(centre), 3, (255, 0, 0), -1, cv2.LINE_AA)
    cv2.putText(img, f"q={result.q:.3f} z={result.depth:.3f}m w={result.width * 100:.1f}cm",
                (10, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 255, 255), 1, cv2.LINE_AA)
    return img


def write_png(path: str | Path, image: np.ndarray) -> None:
    path = Path(path)
    try:
        ok = cv2.imwrite(str(path), image)
    except cv2.error as exc:
        raise ValueError(f"{path}: cannot write the image ({exc})") from None
    if not ok:
        raise ValueError(f"{path}: cannot write the image")


def plan_files(model_dir: str | Path, depth_path: str | Path, intrinsics_path: str | Path,
               mask_path: str | Path | None = None, out_path: str | Path | None = None,
               seed: int = 0, cfg: PolicyConfig = DEFAULT_POLICY,
               bf16: bool | None = None, any_setup: bool = False) -> PlanResult:
    """Plan on files, as ``gqcnn plan``; raises ``ValueError`` naming the file or the problem.
    The model's setup (:func:`gqcnn.held_out.model_setup`) gives the gripper unless ``cfg``
    names another, and an image that does not fit it (intrinsics, size, depth range) is refused
    unless ``any_setup`` (then a warning)."""
    intrinsics = Intrinsics.from_file(intrinsics_path)
    depth = load_depth(depth_path)
    mask = load_mask(mask_path) if mask_path is not None else None
    d_shape = np.shape(depth)[:2]
    if depth.ndim in (2, 3) and (intrinsics.height, intrinsics.width) != d_shape:
        raise ValueError(f"{intrinsics_path}: intrinsics are for {intrinsics.width} x "
                         f"{intrinsics.height} images but {depth_path} is {d_shape[1]} x "
                         f"{d_shape[0]} (width x height)")
    if mask is not None and mask.shape != d_shape:
        raise ValueError(f"{mask_path}: the mask is {mask.shape[1]} x {mask.shape[0]} but "
                         f"{depth_path} is {d_shape[1]} x {d_shape[0]} (width x height)")
    model = GraspQualityModel.load(model_dir)
    setup = model_setup(model_dir)
    if setup is not None:
        own_gripper = cfg.sampler.gripper != DEFAULT_POLICY.sampler.gripper  # --opening, config
        cfg = setup_policy(cfg, setup, keep_gripper=own_gripper)
        valid = np.isfinite(depth) & (depth > 0)
        median = float(np.median(depth[valid])) if valid.any() else 0.0
        why = misfits(setup, intrinsics, median)
        if why:
            text = (f"{depth_path}: the image does not fit the model's setup "
                    f"'{setup.name}': {'; '.join(why)}")
            if not any_setup:
                raise ValueError(text + " (--any-setup plans anyway)")
            log.warning("%s; planning anyway (--any-setup)", text)
    t0 = time.perf_counter()
    try:
        result = CEMPolicy(model, cfg, bf16=bf16).plan(depth, intrinsics, seed, mask)
    except ValueError as exc:
        raise ValueError(f"{depth_path}: {exc}") from None
    log.info("planned in %.3f s", time.perf_counter() - t0)
    if out_path is not None:
        write_png(out_path, draw_plan(depth, result))
    return result


def policy_config(args: argparse.Namespace) -> PolicyConfig:
    """The policy of ``gqcnn plan``: ``--config`` (or the defaults) with the flags given on top;
    raises ``ConfigError`` for a bad file (naming it and the key), ``ValueError`` for a bad
    flag value."""
    cfg = DEFAULT_POLICY if args.config is None else load_config(PolicyConfig, args.config)
    sampler = {k: v for k, v in (("num_samples", args.num_seeds), ("clearance", args.clearance))
               if v is not None}
    if args.opening is not None:
        sampler["gripper"] = {"max_width": args.opening}
    over = {"sampler": sampler, **({"num_iters": args.iters} if args.iters is not None else {})}
    return with_overrides(cfg, over)


def run(args: argparse.Namespace) -> int:
    try:
        if args.threads is not None:
            if args.threads < 1:
                raise ValueError(f"--threads must be >= 1, got {args.threads}")
            torch.set_num_threads(args.threads)
        tune_cpu()
        cfg = policy_config(args)
        result = plan_files(args.model, args.depth, args.intrinsics, args.segmask, args.out,
                            args.seed, cfg, args.bf16, args.any_setup)
    except ConfigError as exc:  # names the file (or the command line) and the key
        print(f"gqcnn: error: {exc}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError) as exc:
        print(f"gqcnn: error: {exc}", file=sys.stderr)
        return 2
    print(result.to_json())
    return 0 if result.found else 1
