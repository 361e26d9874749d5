"""``dexgen snapshot MESH_DIR --out DIR [--seed S] [--setup NAME_OR_FILE]
[--noise sensor|dexnet|none] [--object ID | --scene pile|packed|bin [--objects N]]``: one image
to plan on.

Samples one state of an object of the mesh folder (:func:`dexgen.scene.state.sample_state` with
the setup's camera, default ``dexnet2``), renders it with Embree and sees it through the image
noise (default ``sensor``, the structured-light model with the setup's constants) exactly as
``gqcnn evaluate`` takes its trial images, and writes into DIR:

* ``depth.npy`` — float32 metres, (H, W); 0 where the sensor returns nothing
* ``mask.png`` — 8-bit, 255 on the object's pixels (the render's, not the noisy image's)
* ``camera.intr`` — the camera's intrinsics in gqcnn's / perception's ``.intr`` JSON
* ``snapshot.json`` — the mesh id, seed, setup, noise and the sampled state
* ``depth.png`` — a picture of the depth image (near = bright, holes purple, the mask outlined)

With ``--scene``, a heap of ``--objects`` objects settled in MuJoCo
(:func:`dexgen.scene.heap.sample_heap`) takes the object's place, the camera drawn from the
state sampler's distribution about the workspace centre; ``mask.png`` holds every object and
``instances.png`` which one (8-bit: 0 none, k + 1 object k of ``snapshot.json``'s ``objects``);
``tsdf.npy`` holds the image fused into the workspace's truncated signed distance volume
(:mod:`dexgen.scene.tsdf`; values and weights, (2, 40, 40, 40)) and ``tsdf.png`` two slices of it.

These are what ``gqcnn plan MODEL --depth DIR/depth.npy --intrinsics DIR/camera.intr
--segmask DIR/mask.png`` and ``gqcnn serve``'s ``POST /plan`` (form fields ``depth``,
``intrinsics``, ``segmask``) read. Every file is written atomically; the same arguments give the
same bytes. The state and the noise have their own random streams of the seed, so the noise
kind does not change the state.
"""

from __future__ import annotations

import argparse
import json
import sys

from dexgen.cli.command import SEED, fail, int_in

#: The files a snapshot writes, in DIR.
FILES = ("depth.npy", "mask.png", "camera.intr", "snapshot.json", "depth.png")


def intr_text(intrinsics) -> str:
    """The intrinsics (:class:`dexgen.hardware.camera.Intrinsics`) as gqcnn's / perception's
    ``.intr`` JSON (``CameraIntrinsics.save``'s fields), which
    :meth:`~dexgen.hardware.camera.Intrinsics.from_file` reads back."""
    i = intrinsics
    return json.dumps({"_frame": "camera", "_fx": float(i.fx), "_fy": float(i.fy),
                       "_cx": float(i.cx), "_cy": float(i.cy), "_skew": 0.0,
                       "_height": int(i.height), "_width": int(i.width), "_K": 0}) + "\n"


def depth_picture(depth, mask):
    """(H, W, 3) uint8 BGR: the depth (near = bright, holes purple) with the mask outlined."""
    import cv2
    import numpy as np

    valid = np.isfinite(depth) & (depth > 0)
    lo, hi = (float(depth[valid].min()), float(depth[valid].max())) if valid.any() else (0, 1)
    grey = np.clip((hi - np.where(valid, depth, hi)) / max(hi - lo, 1e-6), 0, 1) * 215 + 40
    img = cv2.cvtColor(grey.astype(np.uint8), cv2.COLOR_GRAY2BGR)
    img[~valid] = (80, 0, 80)
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(img, contours, -1, (0, 200, 255), 1)
    return img


def take_snapshot(mesh_dir: str, seed: int = 0, setup_name: str = "dexnet2",
                  noise: str = "sensor", object_id: str | None = None):
    """The image of a snapshot: (depth (H, W) float32 m, mask (H, W) bool, intrinsics, its
    record for ``snapshot.json``). Raises ``ConfigError`` for a bad setup, ``ValueError`` /
    ``FileNotFoundError`` naming the mesh folder or the object."""
    import numpy as np

    from dexgen.dataset.setups import load_setup, setup_noise, setup_path, setup_state
    from dexgen.grasps.objects import GraspObject
    from dexgen.meshes.intake import read_manifest
    from dexgen.scene.noise import ImageNoiseConfig
    from dexgen.scene.state import StateConfig, sample_state

    setup = load_setup(setup_name)
    entries = read_manifest(mesh_dir)
    if not entries:
        raise ValueError(f"{mesh_dir}: the mesh folder holds no meshes")
    if object_id is not None:
        chosen = [e for e in entries if e.id == object_id]
        if not chosen:
            ids = ", ".join(e.id for e in entries[:5]) + (", ..." if len(entries) > 5 else "")
            raise ValueError(f"{mesh_dir}: no object '{object_id}' in its manifest (its ids: "
                             f"{ids})")
        entries = chosen
    state_cfg = setup_state(StateConfig(), setup)
    noise_cfg = setup_noise(ImageNoiseConfig(kind=noise), setup)
    r_state, r_noise = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    state = sample_state(r_state, entries, state_cfg)
    obj = GraspObject.load(mesh_dir, entries[state.object_index], verify=True)
    intr = state.intrinsics
    clean, mask = obj.render(state.X_WO, state.X_WC, intr)  # as gqcnn evaluate's trials
    depth = np.asarray(noise_cfg.apply(clean, intr, r_noise), dtype=np.float32)
    radius, azimuth, polar = state.camera
    record = {"mesh_dir": str(mesh_dir), "object": state.object_id, "seed": seed,
              "setup": setup.name, "setup_file": str(setup_path(setup_name)), "noise": noise,
              "stable_pose": state.pose_index, "mu": state.mu,
              "planar": dict(zip(("x", "y", "theta"), state.planar)),
              "camera": {"radius": radius, "azimuth": azimuth, "polar": polar},
              "X_WO": np.asarray(state.X_WO).tolist(), "X_WC": np.asarray(state.X_WC).tolist(),
              "intrinsics": intr.to_dict(), "object_pixels": int(mask.sum()),
              "files": list(FILES)}
    return depth, mask, intr, record


def take_heap_snapshot(mesh_dir: str, kind: str, objects: int, seed: int = 0,
                       setup_name: str = "dexnet2", noise: str = "sensor"):
    """The image of a heap snapshot: ``objects`` objects of the mesh folder settled as ``kind``
    (:func:`dexgen.scene.heap.sample_heap`), seen by the setup's camera from the state
    sampler's distribution about the workspace centre, through the image noise: (depth (H, W)
    float32 m, the instance mask (H, W) int16 (-1 none), intrinsics, its record)."""
    import numpy as np

    from dexgen.dataset.setups import load_setup, setup_noise, setup_path, setup_state
    from dexgen.meshes.intake import load_entry_mesh, read_manifest
    from dexgen.physics.trials import require_physics
    from dexgen.scene.heap import HeapConfig, HeapRenderer, sample_heap
    from dexgen.scene.noise import ImageNoiseConfig
    from dexgen.scene.state import StateConfig, camera_pose, sample_camera

    require_physics()
    setup = load_setup(setup_name)
    entries = read_manifest(mesh_dir)
    cfg = HeapConfig(kind=kind, objects=objects)
    state_cfg = setup_state(StateConfig(), setup)
    noise_cfg = setup_noise(ImageNoiseConfig(kind=noise), setup)
    r_heap, r_cam, r_noise = (np.random.default_rng(s)
                              for s in np.random.SeedSequence(seed).spawn(3))
    heap = sample_heap(r_heap, mesh_dir, entries, cfg)
    if not len(heap):
        raise ValueError(f"{mesh_dir}: no object of the {kind} stayed in the workspace")
    meshes = [load_entry_mesh(mesh_dir, entries[i]) for i in heap.object_indices]
    camera = sample_camera(r_cam, state_cfg)
    X_WC = camera_pose(*camera)
    intr = state_cfg.intrinsics
    clean, instance = HeapRenderer(meshes, heap.X_WO).render(X_WC, intr)
    depth = np.asarray(noise_cfg.apply(clean, intr, r_noise), dtype=np.float32)
    record = {"mesh_dir": str(mesh_dir), "scene": kind, "seed": seed, "setup": setup.name,
              "setup_file": str(setup_path(setup_name)), "noise": noise,
              "objects": [entries[i].id for i in heap.object_indices],
              "left_the_workspace": [entries[i].id for i in heap.removed],
              "camera": dict(zip(("radius", "azimuth", "polar"), camera)),
              "X_WO": np.asarray(heap.X_WO).tolist(), "X_WC": np.asarray(X_WC).tolist(),
              "intrinsics": intr.to_dict(), "object_pixels": int((instance >= 0).sum()),
              "files": list(FILES) + ["instances.png", "tsdf.npy", "tsdf.png"]}
    return depth, instance, intr, record


def write_snapshot(out_dir, depth, mask, intrinsics, record) -> None:
    """The files of :data:`FILES` in ``out_dir``, each written atomically; with an instance
    mask (int16, -1 none) for ``mask`` (a heap), also ``instances.png`` (0 none, k + 1 object
    k), ``tsdf.npy`` (2, 40, 40, 40) float32 (the image fused into the workspace's volume,
    :mod:`dexgen.scene.tsdf`: its values and weights) and ``tsdf.png`` (two slices)."""
    import cv2
    import numpy as np

    from dexgen.common.files import atomic_path, output_dir, write_json, write_text

    out = output_dir(out_dir, "snapshot folder")
    with atomic_path(out / "depth.npy") as tmp:
        with open(tmp, "wb") as fh:
            np.save(fh, depth, allow_pickle=False)
    images = []
    if mask.dtype != bool:  # an instance mask: a heap, also its volume
        from dexgen.scene.tsdf import fuse, tsdf_picture

        images.append(("instances.png", (mask.astype(np.int32) + 1).astype(np.uint8)))
        mask = mask >= 0
        vol = fuse([depth], intrinsics, [np.asarray(record["X_WC"])])
        with atomic_path(out / "tsdf.npy") as tmp:
            with open(tmp, "wb") as fh:
                np.save(fh, np.stack([vol.tsdf, vol.weight]), allow_pickle=False)
        images.append(("tsdf.png", tsdf_picture(vol)))
    images += [("mask.png", np.where(mask, 255, 0).astype(np.uint8)),
               ("depth.png", depth_picture(depth, mask))]
    for name, image in images:
        ok, png = cv2.imencode(".png", image)
        if not ok:
            raise ValueError(f"{out / name}: cannot encode the image")
        with atomic_path(out / name) as tmp:
            tmp.write_bytes(png.tobytes())
    write_text(out / "camera.intr", intr_text(intrinsics))
    write_json(out / "snapshot.json", record)


def run(args: argparse.Namespace) -> int:
    from dexgen.common.config import ConfigError
    from dexgen.common.files import output_dir

    try:
        output_dir(args.out, "snapshot folder", create=False)  # before the work
        if args.scene is not None:
            if args.object is not None:
                raise ValueError("--object picks one object; a --scene heap draws its own")
            depth, mask, intr, record = take_heap_snapshot(args.mesh_dir, args.scene,
                                                           args.objects, args.seed, args.setup,
                                                           args.noise)
        else:
            depth, mask, intr, record = take_snapshot(args.mesh_dir, args.seed, args.setup,
                                                      args.noise, args.object)
        write_snapshot(args.out, depth, mask, intr, record)
    except (ConfigError, FileNotFoundError, ValueError, ImportError) as exc:
        return fail("dexgen", str(exc))
    if args.scene is not None:
        sys.stderr.write(f"wrote {args.out}: a {args.scene} of {len(record['objects'])} "
                         f"objects, {intr.width} x {intr.height}, {record['object_pixels']} "
                         f"object pixels, {args.noise} noise (setup {record['setup']})\n")
        return 0
    sys.stderr.write(f"wrote {args.out}: {record['object']} pose {record['stable_pose']}, "
                     f"{intr.width} x {intr.height}, {record['object_pixels']} object pixels, "
                     f"{args.noise} noise (setup {record['setup']})\n")
    return 0


def register(sub) -> None:
    s = sub.add_parser("snapshot", help="one rendered, noisy depth image of an object with its "
                       "mask and intrinsics: what gqcnn plan and gqcnn serve read")
    s.add_argument("mesh_dir", help="a mesh folder (dexgen meshes import/generate)")
    s.add_argument("--out", required=True, help="folder for depth.npy, mask.png, camera.intr, "
                   "snapshot.json and depth.png")
    s.add_argument("--seed", type=SEED, default=0, help="the state's and the noise's seed")
    s.add_argument("--setup", default="dexnet2", metavar="NAME_OR_FILE",
                   help="the camera: a shipped setup (dexnet2, robotiq_d435) or a setup YAML "
                        "file (default dexnet2)")
    s.add_argument("--noise", choices=("sensor", "dexnet", "none"), default="sensor",
                   help="the image noise: the structured-light sensor model (default, as gqcnn "
                        "evaluate's images), Dex-Net's training noise, or none")
    s.add_argument("--object", default=None, metavar="ID",
                   help="this object of the folder (its manifest id) instead of a random one")
    s.add_argument("--scene", choices=("pile", "packed", "bin"), default=None,
                   help="a heap of --objects objects settled in MuJoCo instead of one object "
                        "(extra [physics]); adds instances.png (0 none, k + 1 object k)")
    s.add_argument("--objects", type=int_in(1, 25), default=5,
                   help="objects in a --scene heap (default 5)")
    s.set_defaults(func=run)
