"""A behaviour fingerprint: what the main jobs produce for fixed seeds, to compare two versions.

``python -m benchmarks.fingerprint --out fp.json`` builds, in a temporary folder, 8 procedural
training meshes and 4 held-out ones, then records

* the sha256 of every file of the smoke dataset (``configs/smoke.yaml``, 30-row shards) and of a
  variant with noisy images and stored views;
* the trained weights of ``configs/train_smoke.yaml`` on it (sha256 of every tensor), the
  training history without its timings, and the logistic baseline;
* 12 plans of the CEM policy with that model on rendered views (fixed seeds, noise on half,
  a mask on a third) and the image sampler's candidates on the same views;
* a 6-trial evaluation on the held-out meshes with Dex-Net's label settings and image noise
  (every trial's outcomes, not its timings; the ranking gauge added since is left out).

``--compare REF.json`` prints what differs from a reference fingerprint and exits 1 if anything
does. Refactors that must not change behaviour are checked this way (about 3 min on 2 cores).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import logging
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

log = logging.getLogger(__name__)


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _files(folder: Path) -> dict[str, str]:
    """sha256 of every file; the manifest's without its timings (``stage_seconds``) and with the
    temporary folder's name taken out of its paths."""
    out = {}
    for p in sorted(folder.iterdir()):
        if p.name == "manifest.json":
            manifest = json.loads(p.read_text().replace(str(folder.parent), "<root>"))
            manifest.pop("stage_seconds", None)
            out[p.name] = _sha(json.dumps(manifest, sort_keys=True).encode())
        elif p.is_file():
            out[p.name] = _sha(p.read_bytes())
    return out


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items() if k != "seconds"}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float):
        return repr(x)
    return x


def datasets(root: Path) -> dict:
    from dexgen.common.config import load_config
    from dexgen.dataset.pipeline import DatasetConfig, generate_dataset
    from dexgen.scene.noise import ImageNoiseConfig

    cfg = dataclasses.replace(load_config(DatasetConfig, "configs/smoke.yaml"),
                              meshes_dir=str(root / "meshes"), shard_size=30)
    generate_dataset(cfg, root / "data", workers=1)
    noisy = dataclasses.replace(cfg, view_noise=ImageNoiseConfig(kind="dexnet"),
                                store_views=True)
    generate_dataset(noisy, root / "noisy", workers=1)
    return {"smoke": _files(root / "data"), "smoke_noisy_views": _files(root / "noisy")}


def training(root: Path) -> dict:
    from dexgen.common.config import load_config
    from gqcnn.analysis import analyze
    from gqcnn.train import TrainConfig, train

    torch.set_num_threads(2)
    cfg = load_config(TrainConfig, "configs/train_smoke.yaml")
    result = train(cfg, root / "data", root / "model")
    state = torch.load(root / "model" / "model.pt", weights_only=True)
    weights = {k: _sha(v.numpy().tobytes()) for k, v in state.items()}
    history = [{k: v for k, v in row.items() if k not in ("samples_per_s", "seconds")}
               for row in result.history]
    analyze(root / "model", root / "data")
    base = json.loads((root / "model" / "baseline_logistic.json").read_text())
    return {"weights": weights, "history": _jsonable(history),
            "baseline_sha256": _sha(json.dumps(base, sort_keys=True).encode())}


def plans(root: Path) -> dict:
    from dexgen.common.config import load_config
    from dexgen.dataset.pipeline import DatasetConfig
    from dexgen.image_sampler.sampling import sample_antipodal_image
    from dexgen.meshes.intake import load_entry_mesh, read_manifest
    from dexgen.scene.noise import apply_depth_noise
    from dexgen.scene.render import DepthRenderer
    from dexgen.scene.state import sample_state
    from gqcnn.model import GraspQualityModel
    from gqcnn.policy import CEMPolicy

    entries = read_manifest(root / "meshes")
    state_cfg = load_config(DatasetConfig, "configs/smoke.yaml").state
    policy = CEMPolicy(GraspQualityModel.load(root / "model"))
    out = []
    for t in range(12):
        rng = np.random.default_rng([7, t])
        s = sample_state(rng, entries, state_cfg)
        mesh = load_entry_mesh(root / "meshes", entries[s.object_index])
        depth, mask = DepthRenderer(mesh).render(s.X_WO, s.X_WC, s.intrinsics)
        if t % 2:
            depth = apply_depth_noise(depth, rng)
        m = mask if t % 3 == 0 else None
        cands = sample_antipodal_image(depth, s.intrinsics, np.random.default_rng(t), m)
        digest = _sha(b"".join(np.ascontiguousarray(getattr(cands, k)).tobytes() for k in
                               ("p1", "p2", "n1", "n2", "row", "col", "angle", "depth", "width")))
        plan = policy.plan(depth, s.intrinsics, t, m)
        out.append({"candidates": len(cands), "candidates_sha256": digest,
                    "plan": _jsonable(plan.to_dict())})
    return {"plans": out}


def evaluation(root: Path) -> dict:
    from dexgen.grasps.labels import LabelConfig
    from dexgen.scene.noise import ImageNoiseConfig
    from gqcnn.evaluate import EvalConfig, evaluate

    # Dex-Net's label settings (not the smoke dataset's 10 robust samples) as the ground truth,
    # Dex-Net's image noise (the evaluation's default until the sensor model).
    cfg = EvalConfig(trials=6, labels=LabelConfig(), noise=ImageNoiseConfig(kind="dexnet"))
    report = json.loads(json.dumps(evaluate(root / "model", root / "heldout", root / "eval",
                                            cfg)))
    trials = json.loads((root / "eval" / "report.json").read_text())["trials"]
    return {"trials": _jsonable(trials),
            "success": {k: v["successes"] for k, v in report["policies"].items()}}


def fingerprint() -> dict:
    from dexgen.meshes.procedural import generate_meshes

    with tempfile.TemporaryDirectory(prefix="fingerprint_") as tmp:
        root = Path(tmp)
        generate_meshes(root / "meshes", 8, seed=0)
        generate_meshes(root / "heldout", 4, seed=1)
        fp = {}
        for name, part in (("datasets", datasets), ("training", training), ("plans", plans),
                           ("evaluation", evaluation)):
            log.info("fingerprint: %s", name)
            fp[name] = part(root)
    return fp


def differences(a, b, where: str = "") -> list[str]:
    """Paths at which two fingerprints differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{where}/{k}: only in {'reference' if k in b else 'this run'}")
            else:
                out += differences(a[k], b[k], f"{where}/{k}")
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in differences(x, y, f"{where}[{i}]")]
    return [] if a == b else [f"{where}: {b!r} -> {a!r}"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", help="write the fingerprint here (JSON)")
    p.add_argument("--compare", help="a reference fingerprint to compare with")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    fp = fingerprint()
    if args.out:
        Path(args.out).write_text(json.dumps(fp, indent=1))
    if args.compare:
        diff = differences(fp, json.loads(Path(args.compare).read_text()))
        for d in diff:
            log.info("differs: %s", d)
        log.info("%d differences from %s", len(diff), args.compare)
        return 1 if diff else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
