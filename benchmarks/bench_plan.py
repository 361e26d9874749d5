"""Planning time of the CEM policy per depth image, per GQ-CNN variant, fp32 and bf16, and of the
dense policy beside it, in one run.

Scenes: rendered 640 x 480 Primesense depth images, a camera 0.6 to 0.7 m above the table with a
small tilt, of boxes (2 to 4 cm by 5 to 10 cm) and procedural objects (in a stable pose), half of
them with Dex-Net's depth noise and 3 % dropped pixels (holes); no mask (the table in view).
Each plan is the whole policy: validation, inpainting, antipodal sampling (250 seeds), 3 CEM
iterations of 50 (about 400 network evaluations), crops, the GQ-CNN in one batch per iteration.

Configurations, interleaved scene by scene so that load from other processes falls on all alike:
each variant ('paper', 'gqcnn', 'small') in fp32 and in bf16 (bf16 weights under CPU autocast;
AMX where the CPU has it), in fp32 with the score averaged over 4 mirror images of each crop
(``PolicyConfig.symmetric_views``), and 'paper' in bf16 by autocast alone (the fp32 weights
cast on every call) for reference; the dense policy (:mod:`gqcnn.dense_policy`, the 'small'
angular GQ-CNN's fully convolutional form, 16 angle and 16 depth bins) on the whole image (its
table-plane foreground as the mask) and with the object's mask. Printed: median, 95th
percentile and minimum seconds per plan, the network's share of it, grasps scored per plan
(network evaluations; the dense map's every cell, angle and depth), grasps found, and the
speed-up over the reference.
The networks are untrained (seeded): timing does not depend on the weights. On a machine shared
with other processes the median and p95 include their load (the load average is printed); the
minimum is the steadier number. The bf16 configurations run where the CPU runs bf16 natively (AMX
or AVX-512 BF16, where a model trained with ``precision: auto`` plans in bf16); elsewhere
autocast emulates it over 10x slower and every model plans in fp32, so they are left out unless
``--bf16 on``.

Run: ``python -m benchmarks.bench_plan [--scenes 20] [--repeats 1] [--threads 2] [--bf16 on]``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "2")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
import trimesh  # noqa: E402

from dexgen.common.transforms import look_at, make_pose, rot_z  # noqa: E402
from dexgen.hardware.camera import Intrinsics  # noqa: E402
from dexgen.meshes.intake import MeshConfig, MeshError, process_mesh  # noqa: E402
from dexgen.meshes.procedural import generate_object  # noqa: E402
from dexgen.scene.noise import apply_depth_noise  # noqa: E402
from dexgen.scene.render import DepthRenderer  # noqa: E402
from gqcnn.cpu import tune_cpu  # noqa: E402
from gqcnn.dense import AngularModel, build_angular  # noqa: E402
from gqcnn.dense_policy import DensePolicy  # noqa: E402
from gqcnn.model import GraspQualityModel, Normalization, build_model  # noqa: E402
from gqcnn.policy import CEMPolicy, PolicyConfig  # noqa: E402
from gqcnn.train import cpu_has_bf16  # noqa: E402

INTR = Intrinsics()


def make_scenes(count: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """``count`` (depth image (H, W) float32, object mask (H, W) bool): boxes and procedural
    objects on the table."""
    rng = np.random.default_rng(seed)
    scenes = []
    index = 0
    while len(scenes) < count:
        k = len(scenes)
        if k % 2 == 0:
            ext = [rng.uniform(0.02, 0.04), rng.uniform(0.05, 0.1), rng.uniform(0.02, 0.05)]
            mesh, X_TO = trimesh.creation.box(extents=ext), make_pose(np.eye(3), [0, 0, ext[2] / 2])
        else:
            _, raw = generate_object(seed, index, complexity=2)
            index += 1
            try:
                mesh, _, poses, _ = process_mesh(raw, MeshConfig(target_min_extent=0.03))
            except MeshError:
                continue
            X_TO = poses[0]
        X_WO = make_pose(rot_z(rng.uniform(0, 2 * np.pi)),
                         [*rng.uniform(-0.04, 0.04, 2), 0.0]) @ X_TO
        height, tilt, azimuth = rng.uniform(0.6, 0.7), rng.uniform(0, 0.15), rng.uniform(0, 6.3)
        eye = [height * np.sin(tilt) * np.cos(azimuth), height * np.sin(tilt) * np.sin(azimuth),
               height * np.cos(tilt)]
        depth, mask = DepthRenderer(mesh).render(X_WO, look_at(eye, [0.0, 0.0, 0.0]), INTR)
        if k % 4 >= 2:  # a sensor-like image: noise and holes
            depth = apply_depth_noise(depth, rng)
            depth[rng.random(depth.shape) < 0.03] = 0.0
        scenes.append((depth.astype(np.float32), mask.astype(bool)))
    return scenes


def cpu_flags() -> str:
    """The bf16-relevant CPU features (Linux), e.g. 'avx512_bf16 amx_bf16'."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line.split(":")[1].split() for line in f if line.startswith("flags")),
                         [])
    except OSError:
        return "flags unknown"
    return " ".join(x for x in ("avx512f", "avx512_bf16", "amx_bf16") if x in flags) or "no avx512"


class TimedModel:
    """Wraps a GraspQualityModel's ``predict`` (or an AngularModel's ``dense``) to add up its
    wall time and evaluations."""

    def __init__(self, model) -> None:
        self.model, self.seconds, self.evaluations = model, 0.0, 0
        self.crop_size, self.net, self.norm = (getattr(model, k, None) for k in (
            "crop_size", "net", "norm"))

    def dense(self, image, depths):
        t0 = time.perf_counter()
        out = self.model.dense(image, depths)
        self.seconds += time.perf_counter() - t0
        self.evaluations += out.size
        return out

    def predict(self, crops, depths, batch: int = 512):
        t0 = time.perf_counter()
        out = self.model.predict(crops, depths, batch)
        self.seconds += time.perf_counter() - t0
        self.evaluations += len(out)
        return out


def build_policies(variants: list[str], with_bf16: bool = True
                   ) -> dict[str, tuple[CEMPolicy, TimedModel]]:
    policies = {}
    for variant in variants:
        torch.manual_seed(0)
        model = GraspQualityModel(build_model(variant).to(memory_format=torch.channels_last),
                                  variant, Normalization(0.6, 0.02, 0.6, 0.02))
        for bf16 in (False, True) if with_bf16 else (False,):
            policies[f"{variant} {'bf16' if bf16 else 'fp32'}"] = CEMPolicy(model, bf16=bf16)
        # The mean score over a crop's 4 mirror images (the policy's symmetric_views).
        policies[f"{variant} fp32, 4 views"] = CEMPolicy(model, PolicyConfig(symmetric_views=4),
                                                         bf16=False)
        # bf16 by autocast alone: the fp32 weights cast on every call
        if variant == "paper" and with_bf16:
            policy = CEMPolicy(model)
            policy.model = model.with_network(bf16=True)
            policies["paper bf16 autocast only"] = policy
    torch.manual_seed(0)
    angular = AngularModel(build_angular("small", 16).eval(), "small",
                           Normalization(0.6, 0.02, 0.6, 0.02), 64)
    for name in (DENSE_WHOLE, DENSE_MASK):
        policies[name] = DensePolicy(angular)
    out = {}
    for name, policy in policies.items():
        timed = TimedModel(policy.model)
        policy.model = timed
        out[name] = (policy, timed)
    return out


#: The dense policy's two configurations: the whole image, and the object's mask given.
DENSE_WHOLE, DENSE_MASK = "dense small fp32, whole image", "dense small fp32, object mask"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=1, help="plans per scene and config")
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--variants", nargs="+", default=["paper", "gqcnn", "small"])
    parser.add_argument("--bf16", choices=("auto", "on", "off"), default="auto",
                        help="plan in bf16 too (auto: where the CPU runs it natively)")
    args = parser.parse_args()
    with_bf16 = args.bf16 == "on" or (args.bf16 == "auto" and cpu_has_bf16())
    torch.set_num_threads(args.threads)
    tune_cpu()  # as `gqcnn plan` does

    t0 = time.perf_counter()
    scenes = make_scenes(args.scenes)
    print(f"{len(scenes)} scenes rendered in {time.perf_counter() - t0:.1f} s; torch threads "
          f"{torch.get_num_threads()}, {os.cpu_count()} CPUs ({cpu_flags()}), torch "
          f"{torch.__version__}; load average before: {os.getloadavg()[0]:.2f}")
    if not with_bf16:
        print("bf16 not timed: emulated on this CPU, where every model plans in fp32 "
              "(--bf16 on times it)")
    policies = build_policies(args.variants, with_bf16)
    for policy, _ in policies.values():  # warm-up (oneDNN primitives, caches)
        policy.plan(scenes[0][0], INTR, 0)
    times = {name: [] for name in policies}
    found = dict.fromkeys(policies, 0)
    for _, timed in policies.values():
        timed.seconds, timed.evaluations = 0.0, 0
    for rep in range(args.repeats):
        for k, (depth, mask) in enumerate(scenes):
            for name, (policy, _) in policies.items():
                t = time.perf_counter()
                result = policy.plan(depth, INTR, 1000 * rep + k,
                                     mask if name == DENSE_MASK else None)
                times[name].append(time.perf_counter() - t)
                found[name] += result.found

    load = os.getloadavg()[0]
    busy = " (above the torch threads: other processes shared the cores)" if (
        load > args.threads + 0.5) else ""
    print(f"load average after: {load:.2f}{busy}")
    print(f"\n{'configuration':<34} {'median s':>9} {'p95 s':>7} {'min s':>7} {'net %':>6} "
          f"{'grasps':>8} {'found':>6} {'speed-up':>9}")
    medians = {name: float(np.median(t)) for name, t in times.items()}
    for name, (_, timed) in policies.items():
        t = np.asarray(times[name])
        ref = medians.get(f"{name} autocast only")
        speedup = f"{ref / medians[name]:8.2f}x" if ref else ""
        if name.endswith(", 4 views"):  # the cost of the mirror images: relative to 1 view
            speedup = f"{medians[name] / medians[name.removesuffix(', 4 views')]:8.2f}/"
        if name.startswith("dense") and "small fp32" in medians:  # over the CEM's time
            speedup = f"{medians[name] / medians['small fp32']:8.2f}/"
        print(f"{name:<34} {medians[name]:9.3f} {np.percentile(t, 95):7.3f} {t.min():7.3f} "
              f"{100 * timed.seconds / t.sum():6.1f} {timed.evaluations / len(t):8.0f} "
              f"{found[name]:>3}/{len(t):<2} {speedup:>9}")
    if "small fp32" in medians:
        cem = policies["small fp32"][1].evaluations / len(times["small fp32"])
        for name in (DENSE_WHOLE, DENSE_MASK):
            g = policies[name][1].evaluations / len(times[name])
            print(f"{name}: {g / cem:,.0f}x the grasps the CEM ('small fp32') scores, in "
                  f"{medians[name] / medians['small fp32']:.2f} of its median time")
    print("\nspeed-up: bf16 weights cast once over bf16 autocast alone (the same arithmetic); "
          "'4 views' rows: time per plan over the same variant's fp32 with 1 view (x/); dense "
          "rows: over the CEM's 'small fp32' (x/). Dense targets: >= 1,000x the CEM's grasps "
          "in at most its time (whole image), <= 0.05 s with an object's mask. "
          "Target: <= 0.5 s per plan; Dex-Net 2.0's CEM policy: 2.5 s per plan on a desktop "
          "with a GPU.")


if __name__ == "__main__":
    main()
