"""The clutter-removal protocol: a policy clears a heap grasp by grasp, each grasp executed in
MuJoCo.

A round starts from a settled heap (:func:`dexgen.scene.heap.sample_heap`). At each step the
camera takes a depth image of what is left and the policy plans one grasp (X_WG, world frame) or
none. The grasp is executed in the heap (:class:`dexgen.physics.heap.HeapTrialScene`: approach,
close, lift, shake) and judged on the object its jaws close on (the nearest object to the grasp
centre when the jaws meet no single one) with the strict outcome: held, nothing touched on the
way in. A grasp that holds removes its object; every other object stays where the trial left
it, the heap settles again, and objects whose centre left the workspace are removed (``lost``).
A round ends when the heap is empty, when the policy finds no grasp, or after ``max_failures``
failures in a row. Over rounds, **GSR** is the successful grasps over the attempts and **DR** the
objects removed by grasps over the objects placed.

The policies of a model (:class:`ClutterBench`), on the setup's camera looking straight down:
``gqcnn`` (the CEM plan), ``logistic`` (the image sampler's candidate with the best logistic
baseline score), ``random`` (a random candidate) and ``oracle``, the physical oracle: the
candidates of the image sampler tried in random order in a copy of the simulation (the heap as
it is) until one holds, at most ``oracle_tries``; none holding is no grasp. With a volumetric
model, ``volumetric``: the step's image fused into the workspace's TSDF and the volumetric
network's best clear grasp (:class:`gqcnn.volume_policy.VolumePolicy`). With an angular GQ-CNN,
``dense``: the dense policy on the step's image with the heap's mask
(:class:`gqcnn.dense_policy.DensePolicy`). The policies that score their grasp (``gqcnn``,
``dense``, ``volumetric``) return it with its q, recorded per step; with ``min_q`` a grasp
scored below it is no grasp (the round ends), as VGN's quality threshold.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dexgen.grasps.heap_labels import HeapObjects
from dexgen.grasps.labels import LabelConfig
from dexgen.physics.heap import HeapSimulation, HeapTrialScene, heap_body
from dexgen.physics.model import PhysicsConfig
from dexgen.scene.heap import in_workspace
from gqcnn.clutter_report import EXTRA_POLICIES, ORACLE_TRIES, POLICIES

#: Steps of the GQ-CNN kept for the report's gallery (from the first rounds).
GALLERY_STEPS = 12
GALLERY_ROUNDS = 3


@dataclass(frozen=True)
class StepView:
    """What a policy sees at one step: the depth (H, W) float32 and instance (H, W) int16
    images of what is left, the step's seed, and ``trial(X_WG) -> bool``, the grasp's strict
    outcome in a copy of the simulation (for oracles only)."""

    depth: np.ndarray
    instance: np.ndarray
    seed: int
    trial: Callable[[np.ndarray], bool]


#: A policy: the step's view -> a grasp X_WG (4, 4), or (X_WG, q) with the policy's score of it,
#: or None.
Policy = Callable[[StepView], "np.ndarray | tuple[np.ndarray, float] | None"]


@dataclass
class RoundResult:
    """One round: objects placed, attempts, successes, objects lost (left the workspace), how
    it ended, and per step the object judged, whether it held, its outcome, the planning
    seconds and the policy's q (None for a policy without a score)."""

    placed: int
    attempts: int = 0
    successes: int = 0
    lost: int = 0
    ended: str = ""
    steps: list[dict] = field(default_factory=list)

    def row(self) -> dict:
        """The round without its pictures (for the report)."""
        return {"placed": self.placed, "attempts": self.attempts, "successes": self.successes,
                "lost": self.lost, "ended": self.ended,
                "steps": [{k: v for k, v in s.items() if k not in ("depth", "X_WG")}
                          for s in self.steps]}


class HeapStep:
    """The heap at one step: grasps executed on it in MuJoCo (each grasp once; the same grasp
    asked again, by the oracle and then for real, is the same deterministic trial)."""

    def __init__(self, meshes: list, bodies: list, X_WO: np.ndarray, labels: LabelConfig,
                 physics: PhysicsConfig, friction: float) -> None:
        self.meshes, self.bodies, self.X_WO = meshes, bodies, X_WO
        self.labels, self.physics, self.friction = labels, physics, friction
        self._done: dict[bytes, tuple[int, str, np.ndarray]] = {}
        self._scene: HeapTrialScene | None = None
        self._objects = HeapObjects(meshes, X_WO, labels)

    def execute(self, X_WG: np.ndarray) -> tuple[int, str, np.ndarray]:
        """(the object judged, the trial's :func:`outcome`, every object's pose X_WO (N, 4, 4)
        after the trial)."""
        X_WG = np.asarray(X_WG, dtype=np.float64)
        key = X_WG.tobytes()
        if key not in self._done:
            if self._scene is None:
                self._scene = HeapTrialScene(self.bodies, self.X_WO, self.labels.gripper,
                                             self.physics)
            k = int(self._objects.judged(X_WG)[0])
            result = self._scene.trial_on(k, X_WG, self.friction)
            self._done[key] = (k, outcome(result), self._scene.poses())
        return self._done[key]

    def held(self, X_WG: np.ndarray) -> bool:
        return self.execute(X_WG)[1] == HELD


HELD = "held"
#: How a trial ends, in the order :func:`outcome` checks.
OUTCOMES = (HELD, "touched an object on the way in", "touched the table on the way in",
            "not lifted", "dropped")


def outcome(result) -> str:
    """One of :data:`OUTCOMES` for a :class:`dexgen.physics.trials.TrialResult`."""
    if result.strict:
        return HELD
    if result.approach_contact:
        return OUTCOMES[1]
    if result.approach_table:
        return OUTCOMES[2]
    return OUTCOMES[3] if not result.lifted else OUTCOMES[4]


def clutter_round(meshes: list, X_WO: np.ndarray, render: Callable, policy: Policy,
                  friction: float = 0.5, max_failures: int = 2, settle_time: float = 1.5,
                  physics: PhysicsConfig | None = None, seed: int = 0,
                  bodies: list | None = None, workspace: float = 0.30,
                  labels: LabelConfig | None = None, record: bool = False) -> RoundResult:
    """Clear the heap of ``meshes`` at X_WO (N, 4, 4) with ``policy``; ``render(meshes, X_WO)``
    gives the step's (depth, instance) images. ``bodies``, the meshes' MuJoCo bodies when
    already built (:func:`dexgen.physics.heap.heap_body`), are reused; ``labels`` gives the
    gripper; ``record`` keeps each step's depth image and grasp (for pictures)."""
    physics = physics or PhysicsConfig()
    labels = labels or LabelConfig()
    meshes, X_WO = list(meshes), np.asarray(X_WO, dtype=np.float64).reshape(-1, 4, 4)
    bodies = list(bodies) if bodies is not None else [heap_body(m, physics) for m in meshes]
    result = RoundResult(placed=len(meshes))
    failures = step = 0
    while meshes:
        depth, instance = render(meshes, X_WO)
        heap = HeapStep(meshes, bodies, X_WO, labels, physics, friction)
        t0 = time.perf_counter()
        pick = policy(StepView(depth, instance, seed * 1000 + step, heap.held))
        seconds = time.perf_counter() - t0
        step += 1
        if pick is None:
            result.ended = "no grasp"
            return result
        X_WG, q = pick if isinstance(pick, tuple) else (pick, None)
        result.attempts += 1
        k, how, after = heap.execute(X_WG)
        held = how == HELD
        row = {"object": k, "held": held, "outcome": how, "seconds": seconds,
               "q": None if q is None else float(q)}
        if record:
            row.update(depth=depth, X_WG=np.asarray(X_WG, dtype=np.float64))
        result.steps.append(row)
        failures = 0 if held else failures + 1
        result.successes += int(held)
        if failures >= max_failures:
            result.ended = f"{max_failures} failures in a row"
            return result
        keep = [j for j in range(len(meshes)) if not (held and j == k)]
        meshes, bodies = [meshes[j] for j in keep], [bodies[j] for j in keep]
        if not meshes:
            break
        X_WO = HeapSimulation(bodies, physics).settle(after[keep], settle_time, friction)
        inside = in_workspace(X_WO, workspace)
        result.lost += int((~inside).sum())
        meshes = [m for m, i in zip(meshes, inside) if i]
        bodies = [b for b, i in zip(bodies, inside) if i]
        X_WO = X_WO[inside]
    result.ended = "cleared"
    return result


class ClutterBench:
    """What every round reads, built once per process: the model's policies ``names`` on its
    setup's camera looking straight down from the middle of its distance range (``X_WC``,
    ``intr``), the model's gripper, the mesh folder and the heap settings. Each policy puts the
    setup's image noise on the clean depth (seeded per step) and fills it as the evaluation
    does; the scoring policies give no grasp below ``min_q``."""

    def __init__(self, model_dir, mesh_dir, scene, names=POLICIES,
                 oracle_tries: int = ORACLE_TRIES, max_failures: int = 2,
                 models: dict | None = None, min_q: float = 0.0) -> None:
        from dexgen.common.transforms import make_pose
        from dexgen.meshes.intake import read_manifest
        from dexgen.physics.trials import require_physics
        from gqcnn.baseline import LogisticBaseline
        from gqcnn.evaluate import EvalConfig
        from gqcnn.held_out import model_labels, with_setup
        from gqcnn.model import GraspQualityModel
        from gqcnn.policy import CEMPolicy

        unknown = [n for n in names if n not in POLICIES + EXTRA_POLICIES]
        if unknown:
            raise ValueError(f"unknown clutter policies {unknown}; expected some of "
                             f"{list(POLICIES + EXTRA_POLICIES)}")
        models = models or {}
        if {n for n in names if n in EXTRA_POLICIES} != set(models):
            raise ValueError(f"the policies {list(EXTRA_POLICIES)} and their model folders go "
                             f"together (policies {list(names)}, models for {list(models)})")
        require_physics()
        self.mesh_dir, self.scene, self.names = Path(mesh_dir), scene, tuple(names)
        self.entries = read_manifest(mesh_dir)
        self.oracle_tries, self.max_failures = oracle_tries, max_failures
        if not 0.0 <= min_q <= 1.0:
            raise ValueError(f"min_q must lie in [0, 1], got {min_q}")
        self.min_q = float(min_q)
        cfg, _ = with_setup(EvalConfig(), model_dir)
        self.noise, self.labels = cfg.noise, cfg.labels or model_labels(model_dir)
        self.intr = cfg.state.intrinsics
        height = 0.5 * (cfg.state.camera_radius[0] + cfg.state.camera_radius[1])
        self.X_WC = make_pose(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, height])
        policy_cfg = dataclasses.replace(cfg.policy, sampler=dataclasses.replace(
            cfg.policy.sampler, gripper=self.labels.gripper))
        self.cem = CEMPolicy(GraspQualityModel.load(model_dir), policy_cfg)
        self.baseline = LogisticBaseline.load(model_dir) if "logistic" in names else None
        if "volumetric" in models:
            from gqcnn.volume_policy import VolumePolicy

            self.volume = VolumePolicy(models["volumetric"], gripper=self.labels.gripper)
        if "dense" in models:
            from gqcnn.dense_policy import DensePolicy

            self.dense = DensePolicy.load(models["dense"], self.cem.cfg.sampler)
        self.policies: dict[str, Policy] = {n: getattr(self, f"_{n}") for n in names}

    # -- the policies --
    def _prepared(self, view: StepView):
        from dexgen.image_sampler.depth_image import check_depth_image, inpaint_depth

        rng = np.random.default_rng([view.seed, 1])
        image = self.noise.apply(view.depth, self.intr, rng)
        d, m = check_depth_image(image, self.intr, view.instance >= 0)
        return inpaint_depth(d, self.cem.cfg.sampler.inpaint_scale), m, d > 0

    def _candidates(self, view: StepView, stream: int):
        from dexgen.image_sampler.sampling import sample_antipodal_filled

        filled, m, observed = self._prepared(view)
        rng = np.random.default_rng([view.seed, stream])
        cands = sample_antipodal_filled(filled, self.intr, rng, m, self.cem.cfg.sampler,
                                        self.cem.cfg.projection, observed=observed)
        return filled, cands, rng

    def _scored(self, plan, X_WG):
        """(X_WG, q) of a found plan scored at least ``min_q``, else None."""
        return (X_WG, float(plan.q)) if plan.found and plan.q >= self.min_q else None

    def _gqcnn(self, view: StepView):
        filled, m, observed = self._prepared(view)
        plan = self.cem.plan_filled(filled, self.intr, np.random.default_rng([view.seed, 2]),
                                    m, observed)
        return self._scored(plan, self.X_WC @ plan.X_CG if plan.found else None)

    def _dense(self, view: StepView):
        filled, m, _ = self._prepared(view)
        plan = self.dense.plan_filled(filled, self.intr, None, m)
        return self._scored(plan, self.X_WC @ plan.X_CG if plan.found else None)

    def _random(self, view: StepView):
        _, cands, rng = self._candidates(view, 3)
        if not len(cands):
            return None
        return self.X_WC @ cands.poses(self.intr)[int(rng.integers(len(cands)))]

    def _logistic(self, view: StepView):
        from dexgen.grasps.project import grasp_crops

        filled, cands, _ = self._candidates(view, 4)
        if not len(cands):
            return None
        crops = grasp_crops(filled, cands.image_grasps(self.intr, self.labels.gripper.max_width),
                            self.cem.cfg.projection, self.intr.fx)
        q = self.baseline.predict(crops[..., 0], cands.depth)
        return self.X_WC @ cands.poses(self.intr)[int(np.argmax(q))]

    def _volumetric(self, view: StepView):
        from dexgen.image_sampler.depth_image import check_depth_image

        rng = np.random.default_rng([view.seed, 1])  # the same noisy image as the others'
        d, _ = check_depth_image(self.noise.apply(view.depth, self.intr, rng), self.intr, None)
        plan = self.volume.plan([d], self.intr, [self.X_WC])
        return self._scored(plan, plan.X_WG)

    def _oracle(self, view: StepView):
        _, cands, rng = self._candidates(view, 5)
        if not len(cands):
            return None
        X_WG = self.X_WC[None] @ cands.poses(self.intr)
        for i in rng.permutation(len(cands))[:self.oracle_tries]:
            if view.trial(X_WG[i]):
                return X_WG[i]
        return None

    # -- rounds --
    def render(self, meshes, X_WO):
        from dexgen.scene.heap import HeapRenderer

        return HeapRenderer(meshes, X_WO).render(self.X_WC, self.intr)

    def round(self, r: int, seed: int) -> dict[str, RoundResult]:
        """Round ``r``: its heap (from ``seed`` and ``r``) cleared by every policy."""
        from dexgen.meshes.intake import load_entry_mesh
        from dexgen.physics.trials import CACHE
        from dexgen.scene.heap import sample_heap

        scene = self.scene
        heap = sample_heap(np.random.default_rng([seed, r]), self.mesh_dir, self.entries, scene)
        picked = [self.entries[i] for i in heap.object_indices]
        meshes = [load_entry_mesh(self.mesh_dir, e) for e in picked]
        cache = self.mesh_dir / CACHE
        bodies = [heap_body(m, scene.physics, cache, e.sha256) for m, e in zip(meshes, picked)]
        return {name: clutter_round(
            meshes, heap.X_WO, self.render, policy, scene.friction, self.max_failures,
            scene.settle_time, scene.physics, seed=r, bodies=bodies, workspace=scene.workspace,
            labels=self.labels, record=name == "gqcnn" and r < GALLERY_ROUNDS)
            for name, policy in self.policies.items()}
