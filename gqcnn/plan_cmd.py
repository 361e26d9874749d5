"""``gqcnn plan MODEL --depth D.npy --intrinsics F [--segmask M.png] [--out PLAN.png]
[--config POLICY.yaml]``; with a volumetric model ``gqcnn plan MODEL --depth D.npy
--intrinsics F --camera-pose X_WC.json``.

Plans a grasp with the CEM policy on a depth image (``.npy``, metres, (H, W) or (H, W, 1), holes
as 0 or NaN), prints it as JSON on standard output and, with ``--out``, writes a PNG of the depth
image with the grasp drawn. The intrinsics are our JSON (fx, fy, cx, cy, width, height) or a
gqcnn / perception ``.intr`` file; the mask is an image whose nonzero pixels are the object.
``--config`` reads a :class:`~gqcnn.policy.PolicyConfig` YAML (keys left out keep their defaults,
e.g. ``sampler: {num_samples: 100}``); ``--num-seeds``, ``--iters``, ``--opening`` (the gripper's
``max_width``) and ``--[no-]clearance``, when given, override it.

Batch mode: ``--depth`` a folder or a glob of ``.npy`` files plans every image with the model
loaded once (the same intrinsics, and a mask of the same stem from ``--segmask DIR`` when given)
and writes one JSON line per image (``{"file": FILE, ...the plan...}``; a bad image is a line
with its ``error``, the run goes on), and with ``--out DIR`` one PNG per image; a progress bar.
``--server URL`` sends the one image to a ``gqcnn serve`` instead of loading the model here.

Exit status: 0 with a grasp, 1 when no grasp was found (the JSON says why), 2 on bad inputs
(``gqcnn: error: ...`` on standard error); in batch mode 0 when every image was planned (grasp
or not), 2 when any was bad. :func:`plan_files` is one plan as a function.
"""

from __future__ import annotations

import argparse
import glob
import json
import logging
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from dexgen.cli.command import SEED, int_in

if TYPE_CHECKING:
    import numpy as np

    from gqcnn.policy import PlanResult, PolicyConfig

# The heavy modules (numpy, torch, cv2, the planner) are imported inside the functions, so that
# `gqcnn plan --help` and a usage error answer before any of them loads. The defaults the help
# states are gqcnn.planner.DEFAULT_POLICY's (tests/test_commands.py checks they agree).
DEFAULT_NUM_SEEDS = 250
DEFAULT_ITERS = 3

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", nargs="?", default=None,
                        help="model directory (model.pt + model.json); not with --server")
    parser.add_argument("--depth", required=True, metavar="DEPTH.npy",
                        help="depth image in metres, (H, W) or (H, W, 1); 0 / NaN are holes; "
                             "a folder or a glob of them plans each (batch mode)")
    parser.add_argument("--intrinsics", required=True, metavar="FILE",
                        help="camera intrinsics: our JSON or a gqcnn .intr file")
    parser.add_argument("--segmask", metavar="MASK.png", help="object mask (nonzero = object); "
                        "in batch mode a folder of masks named like the depth images")
    parser.add_argument("--out", metavar="PLAN.png", help="write the grasp drawn on the depth "
                        "(batch mode: a folder, one PNG per image)")
    parser.add_argument("--server", metavar="URL", help="plan on a running `gqcnn serve` "
                        "(e.g. http://127.0.0.1:8000) instead of loading the model here")
    parser.add_argument("--seed", type=SEED, default=0, help="random seed (default 0)")
    parser.add_argument("--config", metavar="POLICY.yaml",
                        help="policy config (YAML, a PolicyConfig; missing keys take the "
                             "defaults); the flags below, when given, override it")
    parser.add_argument("--num-seeds", type=int, default=None,
                        help=f"seed candidates (default {DEFAULT_NUM_SEEDS})")
    parser.add_argument("--iters", type=int, default=None,
                        help=f"CEM iterations (default {DEFAULT_ITERS})")
    parser.add_argument("--opening", type=float, default=None,
                        help="gripper opening (its max_width) in metres (default: the model's "
                             "setup's)")
    parser.add_argument("--clearance", action=argparse.BooleanOptionalAction, default=None,
                        help="cap grasp depths so the opened gripper clears the observed surface "
                             "(default on)")
    parser.add_argument("--bf16", action=argparse.BooleanOptionalAction, default=None,
                        help="bfloat16 inference (default: as the model was saved)")
    parser.add_argument("--threads", type=int_in(1, 1024), default=None, help="torch threads")
    parser.add_argument("--camera-pose", metavar="FILE",
                        help="the camera's pose X_WC in the workspace frame (JSON: a 4 x 4 list, "
                             "or an object with X_WC such as dexgen snapshot's snapshot.json); "
                             "a volumetric model needs it")
    parser.add_argument("--any-setup", action="store_true",
                        help="plan on an image that does not fit the model's setup (its "
                             "intrinsics, size or depth range) instead of refusing it")


def draw_plan(depth: np.ndarray, result: PlanResult) -> np.ndarray:
    """(H, W, 3) uint8 BGR — the depth image (near = bright, holes purple) with the grasp: the
    jaws (green, the opening at the grasp depth), the axis, the endpoints (red), the centre (blue)
    and q, depth and width."""
    import cv2
    import numpy as np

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


def plan_picture(planner, depth: np.ndarray, intrinsics, mask, result: PlanResult
                 ) -> np.ndarray:
    """The picture of a plan (:func:`draw_plan`); with the dense policy, beside it the dense
    map's best score of each cell over the image (:func:`gqcnn.dense_policy.dense_picture`)."""
    from gqcnn.dense_policy import DensePolicy

    img = draw_plan(depth, result)
    if not isinstance(planner.policy, DensePolicy):
        return img
    import numpy as np

    from dexgen.image_sampler.depth_image import check_depth_image, inpaint_depth
    from gqcnn.dense_policy import dense_picture, foreground

    d, m = check_depth_image(depth, intrinsics, mask)
    filled = inpaint_depth(d, planner.cfg.sampler.inpaint_scale)
    m = foreground(filled, intrinsics) if m is None else m
    dm = planner.policy.score_map(filled, m)
    fits = planner.policy.fitting(dm, filled, intrinsics, m) if dm.grasps else None
    return np.concatenate([img, dense_picture(filled, dm, result, fits)], axis=1)


def write_png(path: str | Path, image: np.ndarray) -> None:
    import cv2

    path = Path(path)
    try:
        ok = cv2.imwrite(str(path), image)
    except cv2.error as exc:
        raise ValueError(f"{path}: cannot write the image ({exc})") from None
    if not ok:
        raise ValueError(f"{path}: cannot write the image")


def plan_files(model_dir: str | Path, depth_path: str | Path, intrinsics_path: str | Path,
               mask_path: str | Path | None = None, out_path: str | Path | None = None,
               seed: int = 0, cfg: PolicyConfig | None = None,
               bf16: bool | None = None, any_setup: bool = False,
               opening: float | None = None) -> PlanResult:
    """Plan on files, as ``gqcnn plan``; raises ``ValueError`` naming the file or the problem.
    The model's setup gives the gripper and the crops (:class:`gqcnn.planner.Planner`), and an
    image that does not fit it is refused unless ``any_setup``; ``cfg`` None is the default
    policy."""
    from gqcnn.planner import DEFAULT_POLICY, Names, Planner, read_depth, read_intrinsics, read_mask

    cfg = DEFAULT_POLICY if cfg is None else cfg
    intrinsics = read_intrinsics(intrinsics_path, str(intrinsics_path))
    depth = read_depth(depth_path, str(depth_path))
    mask = read_mask(mask_path, str(mask_path)) if mask_path is not None else None
    planner = Planner(model_dir, cfg, bf16, any_setup, opening)
    t0 = time.perf_counter()
    result = planner.plan(depth, intrinsics, mask, seed,
                          Names(str(depth_path), str(intrinsics_path), str(mask_path)))
    log.info("planned in %.3f s", time.perf_counter() - t0)
    if out_path is not None:
        write_png(out_path, plan_picture(planner, depth, intrinsics, mask, result))
    return result


def plan_volume_files(args: argparse.Namespace) -> dict:
    """``gqcnn plan`` with a volumetric model: the depth image fused into the model's volume
    from the camera pose, the policy's plan as a dict (X_WG in the workspace frame)."""
    from gqcnn.planner import read_depth, read_intrinsics
    from gqcnn.volume_policy import VolumePolicy, read_camera_pose

    if args.camera_pose is None:
        raise ValueError("a volumetric model plans in the workspace's volume: give the "
                         "camera's pose with --camera-pose FILE")
    for flag in ("segmask", "config", "num_seeds", "iters", "clearance", "bf16", "out"):
        if getattr(args, flag) is not None:
            raise ValueError(f"--{flag.replace('_', '-')} is the CEM policy's; a volumetric "
                             "model does not take it")
    intrinsics = read_intrinsics(args.intrinsics, str(args.intrinsics))
    depth = read_depth(args.depth, str(args.depth))
    if depth.shape[:2] != (intrinsics.height, intrinsics.width):
        raise ValueError(f"{args.depth}: a {depth.shape[1]} x {depth.shape[0]} image, the "
                         f"intrinsics are {intrinsics.width} x {intrinsics.height}")
    policy = VolumePolicy(args.model)
    plan = policy.plan([depth[..., 0] if depth.ndim == 3 else depth], intrinsics,
                       [read_camera_pose(args.camera_pose)])
    out = {"found": plan.found, "maxima": plan.maxima, "seconds": plan.seconds}
    if plan.found:
        out |= {"q": plan.q, "width": plan.width, "X_WG": plan.X_WG.tolist(),
                "voxel": list(plan.voxel)}
    else:
        out["message"] = "no grasp found: no local maximum of the quality above the " \
            f"threshold ({policy.cfg.threshold}) with the gripper clear"
    return out


def depth_files(spec: str) -> list[Path] | None:
    """The depth images of a batch (a folder's ``.npy`` files, or a glob), sorted; None for a
    single file."""
    p = Path(spec)
    if p.is_dir():
        return sorted(p.glob("*.npy"))
    if any(c in spec for c in "*?[") and not p.exists():
        return sorted(Path(f) for f in glob.glob(spec))
    return None


def plan_batch(args: argparse.Namespace, cfg: PolicyConfig, files: list[Path]) -> int:
    """Batch mode (see the module docstring): one JSON line per image on standard output."""
    from dexgen.common.files import output_dir
    from dexgen.common.progress import progress_bar
    from gqcnn.planner import Names, Planner, read_depth, read_intrinsics, read_mask

    if not files:
        raise ValueError(f"{args.depth}: no .npy depth images")
    intrinsics = read_intrinsics(args.intrinsics, args.intrinsics)
    planner = Planner(args.model, cfg, args.bf16, args.any_setup, args.opening)
    out = output_dir(args.out, "plan folder") if args.out else None
    bad = 0
    bar = progress_bar(len(files), "plan", "image")
    for f in files:
        line: dict = {"file": str(f)}
        try:
            depth = read_depth(f, str(f))
            mask_path = Path(args.segmask) / f"{f.stem}.png" if args.segmask else None
            mask = read_mask(mask_path, str(mask_path)) if mask_path else None
            result = planner.plan(depth, intrinsics, mask, args.seed,
                                  Names(str(f), args.intrinsics, str(mask_path)))
            line.update(result.to_dict())
            if out is not None:
                write_png(out / f"{f.stem}.png",
                          plan_picture(planner, depth, intrinsics, mask, result))
        except ValueError as exc:
            bad += 1
            line["error"] = str(exc)
        except Exception as exc:  # noqa: BLE001 - one bad image never stops a batch
            bad += 1
            line["error"] = f"{f}: {type(exc).__name__}: {exc}"
        sys.stdout.write(json.dumps(line) + "\n")
        sys.stdout.flush()
        bar.update()
    bar.close()
    if bad:
        sys.stderr.write(f"gqcnn: error: {bad} of {len(files)} images could not be planned "
                         "(their lines say why)\n")
    return 2 if bad else 0


def policy_config(args: argparse.Namespace) -> PolicyConfig:
    """The policy of ``gqcnn plan``: ``--config`` (or the defaults) with the flags given on top;
    raises ``ConfigError`` for a bad file (naming it and the key), ``ValueError`` for a bad
    flag value."""
    from dexgen.common.config import load_config, with_overrides
    from gqcnn.planner import DEFAULT_POLICY
    from gqcnn.policy import PolicyConfig

    cfg = DEFAULT_POLICY if args.config is None else load_config(PolicyConfig, args.config)
    sampler = {k: v for k, v in (("num_samples", args.num_seeds), ("clearance", args.clearance))
               if v is not None}
    over = {"sampler": sampler, **({"num_iters": args.iters} if args.iters is not None else {})}
    return with_overrides(cfg, over)


def run(args: argparse.Namespace) -> int:
    import torch

    from dexgen.common.config import ConfigError
    from gqcnn.cpu import tune_cpu
    from gqcnn.planner import InputError, read_depth

    try:
        if args.threads is not None:
            torch.set_num_threads(args.threads)
        tune_cpu()
        cfg = policy_config(args)
        if (args.model is None) == (args.server is None):
            raise ValueError("give a model directory or --server URL (one of them)")
        from gqcnn.volume_policy import is_volumetric

        if is_volumetric(args.model):
            result = plan_volume_files(args)
            sys.stdout.write(json.dumps(result) + "\n")
            return 0 if result["found"] else 1
        if args.camera_pose is not None:
            raise ValueError("--camera-pose is for a volumetric model; the GQ-CNN plans in "
                             "the image")
        if args.server:
            from gqcnn.client import plan_on_server

            for flag in ("config", "num_seeds", "iters", "opening", "clearance", "bf16",
                         "threads"):
                if getattr(args, flag) is not None:
                    raise ValueError(f"--{flag.replace('_', '-')} is the server's setting "
                                     "(gqcnn serve), not the client's")
            if args.any_setup:
                raise ValueError("--any-setup is the server's setting (gqcnn serve "
                                 "--any-setup)")

            result = plan_on_server(args.server, args.depth, args.intrinsics, args.segmask,
                                    args.seed)
            if args.out is not None:
                write_png(args.out, draw_plan(read_depth(args.depth, args.depth), result))
        else:
            files = depth_files(args.depth)
            if files is not None:
                return plan_batch(args, cfg, files)
            result = plan_files(args.model, args.depth, args.intrinsics, args.segmask,
                                args.out, args.seed, cfg, args.bf16, args.any_setup,
                                args.opening)
    except (ConfigError, InputError, ValueError, FileNotFoundError) as exc:
        sys.stderr.write(f"gqcnn: error: {exc}\n")
        return 2
    sys.stdout.write(result.to_json() + "\n")
    return 0 if result.found else 1
