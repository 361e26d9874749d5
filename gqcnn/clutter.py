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

from collections.abc import Callable
from dataclasses import dataclass, field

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
