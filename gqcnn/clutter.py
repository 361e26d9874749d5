"""The clutter-removal protocol: a policy clears a heap grasp by grasp, each grasp executed in
MuJoCo.

A round starts from a settled heap (:func:`dexgen.scene.heap.sample_heap`). At each step the
camera takes a depth image of what is left, the policy plans one grasp (X_WG, world frame) or
none, the grasp is executed on the object its jaws close on (:class:`dexgen.physics.heap.
HeapTrialScene`, the strict outcome: held, nothing touched on the way in); a grasp that holds
removes its object and the rest settle again. A round ends when the heap is empty, when the
policy finds no grasp, or after ``max_failures`` failures in a row. Over rounds, **GSR** is the
successful grasps over the attempts and **DR** the objects removed by grasps over the objects
placed. Simplification: a failed grasp leaves the heap as it was (its trial runs on a copy).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dexgen.grasps.heap_labels import HeapObjects
from dexgen.physics.heap import HeapSimulation, HeapTrialScene, heap_body
from dexgen.physics.model import PhysicsConfig

#: A policy: (depth (H, W), instance mask (H, W), step seed) -> a grasp X_WG (4, 4) or None.
Policy = Callable[[np.ndarray, np.ndarray, int], "np.ndarray | None"]


@dataclass
class RoundResult:
    """One round: objects placed, attempts, successes, removed objects, how it ended, and per
    step (object grasped or -1, held)."""

    placed: int
    attempts: int = 0
    successes: int = 0
    ended: str = ""
    steps: list[dict] = field(default_factory=list)


def clutter_round(meshes: list, X_WO: np.ndarray, render: Callable, policy: Policy,
                  friction: float = 0.5, max_failures: int = 2, settle_time: float = 1.5,
                  physics: PhysicsConfig | None = None, seed: int = 0,
                  bodies: list | None = None) -> RoundResult:
    """Clear the heap of ``meshes`` at X_WO (N, 4, 4) with ``policy``; ``render(meshes, X_WO)``
    gives the step's (depth, instance) images. ``bodies``, the meshes' MuJoCo bodies when
    already built (:func:`dexgen.physics.heap.heap_body`), are reused."""
    physics = physics or PhysicsConfig()
    meshes, X_WO = list(meshes), np.asarray(X_WO, dtype=np.float64).reshape(-1, 4, 4)
    bodies = list(bodies) if bodies is not None else [heap_body(m, physics) for m in meshes]
    result = RoundResult(placed=len(meshes))
    failures = step = 0
    while meshes:
        depth, instance = render(meshes, X_WO)
        X_WG = policy(depth, instance, seed * 1000 + step)
        step += 1
        if X_WG is None:
            result.ended = "no grasp"
            return result
        result.attempts += 1
        target = int(HeapObjects(meshes, X_WO).targets(np.asarray(X_WG)[None])[0])
        held = target >= 0 and HeapTrialScene(bodies, X_WO, cfg=physics).trial_on(
            target, X_WG, friction).strict
        result.steps.append({"object": target, "held": bool(held)})
        if held:
            result.successes += 1
            failures = 0
            keep = [k for k in range(len(meshes)) if k != target]
            meshes, bodies, X_WO = [meshes[k] for k in keep], [bodies[k] for k in keep], X_WO[keep]
            if meshes:
                X_WO = HeapSimulation(bodies, physics).settle(X_WO, settle_time, friction)
        else:
            failures += 1
            if failures >= max_failures:
                result.ended = f"{max_failures} failures in a row"
                return result
    result.ended = "cleared"
    return result


def rates(rounds: list[RoundResult]) -> dict:
    """GSR (successes / attempts) and DR (removed / placed), pooled over ``rounds``."""
    attempts = sum(r.attempts for r in rounds)
    successes = sum(r.successes for r in rounds)
    placed = sum(r.placed for r in rounds)
    return {"rounds": len(rounds), "attempts": attempts, "successes": successes,
            "placed": placed, "gsr": successes / attempts if attempts else float("nan"),
            "dr": successes / placed if placed else float("nan")}


def image_policies(model_dir, names=("gqcnn", "random")) -> tuple[dict, object, np.ndarray]:
    """The policies ``names`` of the model ``model_dir`` as clutter policies on its setup's
    camera looking straight down from the middle of its distance range: (name -> policy, the
    camera's intrinsics, X_WC (4, 4)). Each policy puts the setup's image noise on the clean
    depth (seeded per step), fills it as the evaluation does, and returns X_WG or None:
    ``gqcnn`` the CEM plan, ``random`` a random candidate of the image sampler."""
    from dexgen.common.transforms import make_pose
    from dexgen.image_sampler.depth_image import check_depth_image, inpaint_depth
    from dexgen.image_sampler.sampling import sample_antipodal_filled
    from gqcnn.evaluate import EvalConfig
    from gqcnn.held_out import model_labels, with_setup
    from gqcnn.model import GraspQualityModel
    from gqcnn.policy import CEMPolicy

    cfg, setup = with_setup(EvalConfig(), model_dir)
    labels = cfg.labels or model_labels(model_dir)
    intr = cfg.state.intrinsics
    height = 0.5 * (cfg.state.camera_radius[0] + cfg.state.camera_radius[1])
    X_WC = make_pose(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, height])
    policy_cfg = dataclasses.replace(cfg.policy, sampler=dataclasses.replace(
        cfg.policy.sampler, gripper=labels.gripper))
    cem = CEMPolicy(GraspQualityModel.load(model_dir), policy_cfg)
    sampler, projection = cem.cfg.sampler, cem.cfg.projection

    def prepared(depth, instance, seed):
        rng = np.random.default_rng([seed, 1])
        image = cfg.noise.apply(depth, intr, rng)
        d, m = check_depth_image(image, intr, instance >= 0)
        return inpaint_depth(d, sampler.inpaint_scale), m, d > 0

    def gqcnn_policy(depth, instance, seed):
        filled, m, observed = prepared(depth, instance, seed)
        plan = cem.plan_filled(filled, intr, np.random.default_rng([seed, 2]), m, observed)
        return X_WC @ plan.X_CG if plan.found else None

    def random_policy(depth, instance, seed):
        filled, m, observed = prepared(depth, instance, seed)
        rng = np.random.default_rng([seed, 3])
        cands = sample_antipodal_filled(filled, intr, rng, m, sampler, projection,
                                        observed=observed)
        if not len(cands):
            return None
        return X_WC @ cands.poses(intr)[int(rng.integers(len(cands)))]

    known = {"gqcnn": gqcnn_policy, "random": random_policy}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"unknown clutter policies {unknown}; expected some of {list(known)}")
    return {n: known[n] for n in names}, intr, X_WC


def run_clutter(model_dir, mesh_dir, scene, rounds: int, seed: int = 0,
                names=("gqcnn", "random"), max_failures: int = 2) -> dict:
    """``rounds`` rounds of clutter removal per policy on heaps of ``mesh_dir`` drawn by
    ``scene`` (:class:`dexgen.scene.heap.HeapConfig`); every policy clears the same heaps.
    Returns {"policies": {name: rates + "rounds": [per-round rows]}}."""
    from dexgen.common.progress import progress_bar
    from dexgen.meshes.intake import load_entry_mesh, read_manifest
    from dexgen.physics.trials import CACHE
    from dexgen.scene.heap import HeapRenderer, sample_heap

    policies, intr, X_WC = image_policies(model_dir, names)
    entries = read_manifest(mesh_dir)
    results: dict[str, list[RoundResult]] = {n: [] for n in policies}
    cache = Path(mesh_dir) / CACHE

    def render(meshes, X):
        return HeapRenderer(meshes, X).render(X_WC, intr)

    with progress_bar(rounds, "clutter", "round") as bar:
        for r in range(rounds):
            heap = sample_heap(np.random.default_rng([seed, r]), mesh_dir, entries, scene)
            picked = [entries[i] for i in heap.object_indices]
            meshes = [load_entry_mesh(mesh_dir, e) for e in picked]
            bodies = [heap_body(m, scene.physics, cache, e.sha256)
                      for m, e in zip(meshes, picked)]
            for name, policy in policies.items():
                results[name].append(clutter_round(
                    meshes, heap.X_WO, render, policy, scene.friction, max_failures,
                    scene.settle_time, scene.physics, seed=r, bodies=bodies))
            bar.update(1)
            bar.set_postfix(**{n: f"{rates(v)['gsr']:.0%}" for n, v in results.items()})
    out = {}
    for name, rs in results.items():
        out[name] = rates(rs) | {"rounds_table": [
            {"round": i, "placed": x.placed, "attempts": x.attempts, "successes": x.successes,
             "ended": x.ended} for i, x in enumerate(rs)]}
    return {"scene": scene.kind, "objects": scene.objects, "rounds": rounds, "seed": seed,
            "policies": out}
