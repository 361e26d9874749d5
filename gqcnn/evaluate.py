"""Policy evaluation on held-out meshes: success in MuJoCo and analytically, baselines, a report.

Each trial samples a state with a held-out mesh (:func:`dexgen.scene.state.sample_state`), renders
its depth image, adds the image noise (the structured-light sensor model by default), and plans
with every policy on that same image:

* ``gqcnn`` — the CEM policy (:mod:`gqcnn.policy`) with the trained GQ-CNN;
* ``random`` — a uniformly random antipodal candidate of the image sampler;
* ``logistic`` — the candidate with the best logistic-regression baseline score;
* ``oracle`` — the analytic oracle: the candidate with the best analytic ground truth;
* ``dense`` (with ``dense_model``, an angular GQ-CNN) — the dense policy
  (:mod:`gqcnn.dense_policy`): every grid cell, angle and depth of the image scored at once.

The physical ruler (``ground_truth`` "physics" or "both", extra [physics]): every policy's grasp
is executed in MuJoCo (:mod:`dexgen.physics.trials`: settle, approach, close, lift, shake;
success = held with a clean approach), and so are up to ``physics_candidates`` of the first
round's candidates (a seeded random subset, ranked against what holds). The ``physical_oracle``
succeeds on a trial when any executed first-round candidate holds (that subset and the
candidates the logistic, random and analytic-oracle policies picked): what the sampler offered.

The analytic ground truth (:func:`dexgen.grasps.labels.grasp_outcomes`, the rule the dataset's
labels follow): the planned image grasp becomes a 3-D grasp (``X_WG = X_WC X_CG``, approach
along the camera's z), its jaws close on the true mesh, its robust epsilon is computed at the
state's friction, and the opened gripper is checked against the object and the table at the
grasp and along the approach (python-fcl). Success = robust epsilon > delta and collision-free.
The label settings are those of the model's training dataset unless the config names its own;
the image sampler uses the same gripper.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import time
from pathlib import Path

import numpy as np

from dexgen.common.files import output_dir, write_json, write_text
from dexgen.common.progress import progress_bar
from dexgen.common.transforms import invert
from dexgen.common.workers import process_pool
from dexgen.grasps.antipodal import Grasps, sample_antipodal
from dexgen.grasps.labels import grasp_outcomes, graspable, with_robust_samples
from dexgen.grasps.objects import ObjectCache
from dexgen.grasps.project import grasp_crops
from dexgen.image_sampler.depth_image import check_depth_image, inpaint_depth
from dexgen.image_sampler.resample import resample_to_focal
from dexgen.image_sampler.sampling import sample_antipodal_filled
from dexgen.meshes.intake import read_manifest as read_meshes
from dexgen.scene.state import sample_state
from gqcnn.baseline import LogisticBaseline
from gqcnn.cpu import tune_cpu
from gqcnn.eval_config import EvalConfig
from gqcnn.eval_report import EXTRA_POLICIES, POLICIES, markdown, save_plots, summarize
from gqcnn.held_out import check_held_out, model_labels, with_setup
from gqcnn.model import GraspQualityModel
from gqcnn.policy import CEMPolicy
from gqcnn.ranking import ranking_metrics

log = logging.getLogger(__name__)
REFERENCE_STREAM = 7  # the mesh grasps of the graspable reference


class TrialBench:
    """What every trial reads (the model, its baseline and policy, the meshes, the ground
    truth), built once per process; :meth:`run` is one trial."""

    def __init__(self, model_dir: str | Path, meshes_dir: str | Path, cfg: EvalConfig) -> None:
        self.cfg, self.meshes_dir = cfg, Path(meshes_dir)
        self.entries = read_meshes(meshes_dir)
        self.labels = labels = with_robust_samples(cfg.labels or model_labels(model_dir),
                                                   cfg.robust_samples)
        self.baseline = LogisticBaseline.load(model_dir)
        self.policy_cfg = dataclasses.replace(cfg.policy, sampler=dataclasses.replace(
            cfg.policy.sampler, gripper=labels.gripper))
        self.policy = CEMPolicy(GraspQualityModel.load(model_dir), self.policy_cfg)
        self.policy_cfg = self.policy.cfg  # the model's crops
        self.dense = None
        if cfg.dense_model is not None:
            from gqcnn.dense_policy import DensePolicy

            self.dense = DensePolicy.load(cfg.dense_model, self.policy_cfg.sampler)
        self.objects = ObjectCache(meshes_dir, self.entries)
        self.physical = cfg.ground_truth != "analytic"
        if self.physical:
            from dexgen.physics.trials import require_physics

            require_physics()

    @functools.cache  # noqa: B019 - one bench per process, alive for the whole run
    def scene(self, index: int):
        """The MuJoCo scene of object ``index`` (its decomposition cached next to the meshes)."""
        from dexgen.physics.trials import mesh_folder_scene

        return mesh_folder_scene(self.meshes_dir, self.objects[index].mesh,
                                 self.entries[index].sha256, self.labels.gripper, self.cfg.physics)

    @functools.cache  # noqa: B019
    def mesh_grasps(self, index: int) -> Grasps:
        """The antipodal grasps of object ``index`` (its own stream: the same in every trial)."""
        rng = np.random.default_rng([self.cfg.seed, REFERENCE_STREAM, index])
        obj = self.objects[index]
        return sample_antipodal(obj.mesh, rng, self.labels.gripper.max_width,
                                self.labels.antipodal, obj.caster)

    def execute(self, state, row: dict, plans: dict, X_C: np.ndarray | None, truth,
                seed: np.random.SeedSequence) -> tuple[np.ndarray, np.ndarray | None]:
        """The trial in MuJoCo: every policy's grasp (``row[name]["physics"]``; ``plans`` the
        planners' own, by name), up to
        ``executed_candidates`` of the first round's candidates X_C (n, 4, 4) (a random subset
        from ``seed``) and ``row["physical_oracle"]``: a success when any executed first-round
        candidate holds (the subset and the picks of the other policies), its pick the held one
        the analytic ``truth`` rates best (else the best executed one). Returns the subset's
        indices and strict outcomes for the ranking (None when the pose does not stand)."""
        scene, K = self.scene(state.object_index), self.cfg.executed_candidates
        X_OW, n = invert(state.X_WO), 0 if X_C is None else len(X_C)
        done: dict[int, object] = {}  # candidate index -> its trial (each executed once)

        def execute(X_CG: np.ndarray):
            return scene.trial(state.X_WO, X_OW @ state.X_WC @ X_CG, state.mu)

        for name in POLICIES + tuple(p for p in EXTRA_POLICIES if p in row):
            e = row[name]
            if not e["found"]:
                e["physics_success"] = False
                continue
            k = e.get("index")  # a planner's plan is no first-round candidate
            if k is not None and k not in done:
                done[k] = execute(X_C[k])
            res = execute(plans[name].X_CG) if k is None else done[k]
            e["physics"], e["physics_success"] = res.to_json(), res.strict
        if not K:
            return np.zeros(0, int), None
        subset = np.sort(np.random.default_rng(seed).choice(n, min(K, n), replace=False)) \
            if n else np.zeros(0, int)
        for i in subset.tolist():
            if i not in done:
                done[i] = execute(X_C[i])
        held = [i for i in sorted(done) if done[i].strict]
        oracle = {"found": bool(n), "seconds": row["random"]["seconds"], "executed": sorted(
            done), "held": held, "success": False, "physics_success": bool(held)}
        if done:
            quality = np.where(truth.success, 1.0, 0.0) + truth.robust_epsilon
            k = max(held or sorted(done), key=lambda i: quality[i])
            oracle.update(index=k, robust_epsilon=float(truth.robust_epsilon[k]),
                          collision_free=bool(truth.collision_free[k]),
                          success=bool(truth.success[k]), physics=done[k].to_json())
        row["physical_oracle"] = oracle
        if n and scene.settle(state.X_WO, state.mu)[1] > scene.cfg.unstable_deg:
            return subset, None  # left out of the ranking
        return subset, np.array([done[i].strict for i in subset.tolist()], bool)

    def run(self, t: int) -> tuple[dict, dict[str, np.ndarray], tuple | None]:
        """Trial ``t`` from its own random streams: (its report row, the first round's
        candidates' ground truth and scores for the ranking, (image, plan) for the gallery
        or None)."""
        cfg, labels, policy, policy_cfg = self.cfg, self.labels, self.policy, self.policy_cfg
        ss = np.random.SeedSequence([cfg.seed, t])
        r_state, r_noise, r_plan, r_cand, r_pick, r_gt, r_ref = (np.random.default_rng(s)
                                                                 for s in ss.spawn(7))
        state = sample_state(r_state, self.entries, cfg.state)
        obj = self.objects[state.object_index]
        intr = cfg.camera or state.intrinsics
        depth, mask = obj.render(state.X_WO, state.X_WC, intr)
        image = cfg.noise.apply(depth, intr, r_noise)
        if cfg.camera is not None:  # to the model's pixel grid, as gqcnn plan does
            image, intr, mask = resample_to_focal(image, intr, state.intrinsics.fx,
                                                  state.intrinsics.fy, mask)
        row = {"trial": t, "object": state.object_id, "mu": state.mu}
        t0 = time.perf_counter()
        d, m = check_depth_image(image, intr, mask)
        filled = inpaint_depth(d, policy_cfg.sampler.inpaint_scale)  # once, for every policy
        t_fill = time.perf_counter() - t0
        plan = policy.plan_filled(filled, intr, r_plan, m, observed=d > 0)
        row["gqcnn"] = {"found": plan.found, "seconds": time.perf_counter() - t0,
                        "q": plan.q if plan.found else None}
        plans = {"gqcnn": plan}
        if self.dense is not None:
            t0 = time.perf_counter()
            plans["dense"] = self.dense.plan_filled(filled, intr, None, m)
            row["dense"] = {"found": plans["dense"].found,
                            "seconds": t_fill + time.perf_counter() - t0,
                            "q": plans["dense"].q if plans["dense"].found else None,
                            "grasps_scored": plans["dense"].num_evaluations}
        t0 = time.perf_counter()
        cands = sample_antipodal_filled(filled, intr, r_cand, m, policy_cfg.sampler,
                                        policy_cfg.projection, observed=d > 0)
        t_cand = t_fill + time.perf_counter() - t0
        n = len(cands)
        row["candidates"] = n
        ranked = dict.fromkeys(RANKED + (PHYSICS_RANKED if cfg.executed_candidates else ()),
                               np.zeros(0))
        X_C = truth = None
        if n:
            X_C = cands.poses(intr)
            truth = grasp_outcomes(obj, state.X_WO, state.mu, state.X_WC[None] @ X_C, r_gt,
                                   labels)
            eps_all, free_all, succ_all = truth.robust_epsilon, truth.collision_free, \
                truth.success
            crops = grasp_crops(filled, cands.image_grasps(intr, labels.gripper.max_width),
                                policy_cfg.projection, intr.fx)
            t0 = time.perf_counter()
            q_lr = self.baseline.predict(crops[..., 0], cands.depth)
            k_lr = int(np.argmax(q_lr))
            row["logistic"] = {"found": True, "q": float(q_lr[k_lr]),
                               "seconds": t_cand + time.perf_counter() - t0, "index": k_lr}
            k_rand = int(r_pick.integers(n))
            row["random"] = {"found": True, "seconds": t_cand, "index": k_rand}
            quality = np.where(succ_all, 1.0, 0.0) + eps_all  # successes first, then epsilon
            k_or = int(np.argmax(quality))
            row["oracle"] = {"found": True, "seconds": t_cand, "index": k_or}
            for name in ("logistic", "random", "oracle"):
                k = row[name]["index"]
                row[name].update(robust_epsilon=float(eps_all[k]), collision_free=bool(
                    free_all[k]), success=bool(succ_all[k]))
            row["candidate_success_rate"] = float(succ_all.mean())
            q_gq = policy.score(filled, cands, intr)[0]  # the GQ-CNN on the same candidates
            ranked = {"success": np.asarray(succ_all), "gqcnn": np.asarray(q_gq),
                      "logistic": np.asarray(q_lr)}
        else:
            for name in ("logistic", "random", "oracle"):
                row[name] = {"found": False, "seconds": t_cand, "success": False}
        for name, p in plans.items():
            if p.found:
                g = grasp_outcomes(obj, state.X_WO, state.mu, state.X_WC[None] @ p.X_CG[None],
                                   r_gt if name == "gqcnn" else np.random.default_rng(
                                       [cfg.seed, t, 1]), labels)
                row[name].update(robust_epsilon=float(g.robust_epsilon[0]),
                                 collision_free=bool(g.collision_free[0]),
                                 success=bool(g.success[0]))
            else:
                row[name].update(success=False, reason=p.reason)
        if self.physical:
            sub, held = self.execute(state, row, plans, X_C, truth, ss.spawn(1)[0])
            if cfg.executed_candidates and n:  # None: left out of the ranking
                ranked.update(dict.fromkeys(PHYSICS_RANKED) if held is None else {
                    "physics_success": held, "physics_gqcnn": ranked["gqcnn"][sub],
                    "physics_logistic": ranked["logistic"][sub],
                    "physics_analytic": quality[sub]})
        # Graspable: a sampled candidate succeeds, or else one of the mesh's own grasps would.
        row["graspable"] = bool(row["oracle"]["success"]) or graspable(
            obj, self.mesh_grasps(state.object_index), state.X_WO, state.X_WC, state.mu, r_ref,
            labels)
        return row, ranked, ((image, plan) if t < GALLERY else None)


#: Per trial, the first round's candidates: ground truth and scores (:func:`ranking_metrics`),
#: and with ``physics_candidates`` the executed subset's outcomes and scores.
RANKED = ("success", "gqcnn", "logistic")
PHYSICS_RANKED = ("physics_success", "physics_gqcnn", "physics_logistic", "physics_analytic")

#: Trials drawn in the report's gallery (the first ones).
GALLERY = 12
_BENCH: TrialBench | None = None


def _start_worker(model_dir: str, meshes_dir: str, cfg: EvalConfig) -> None:
    """Pool initializer: one torch thread and this process's own bench."""
    import torch

    global _BENCH
    torch.set_num_threads(1)
    tune_cpu()
    _BENCH = TrialBench(model_dir, meshes_dir, cfg)


def _worker_trial(t: int):
    return _BENCH.run(t)


def evaluate(model_dir: str | Path, meshes_dir: str | Path, out_dir: str | Path,
             cfg: EvalConfig | None = None, workers: int = 1) -> dict:
    """Run the trials (in ``workers`` processes; the same report whatever their number) and
    write ``report.json``, ``report.md``, ``success.png`` and ``gallery.png`` into
    ``out_dir``; returns the report."""
    import torch

    cfg = cfg or EvalConfig()
    out = output_dir(out_dir, "evaluation folder", create=False)  # checked before the work
    tune_cpu()
    entries = read_meshes(meshes_dir)
    near_duplicates = check_held_out(model_dir, entries, meshes_dir)
    if cfg.dense_model is not None:  # held out from the dense policy's network too
        near_duplicates += check_held_out(cfg.dense_model, entries, meshes_dir)
    cfg, setup = with_setup(cfg, model_dir)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in every worker: plans identical whatever the worker count
    bench = TrialBench(model_dir, meshes_dir, cfg)  # loads and checks everything up front
    labels = bench.labels
    trials, gallery = [], []
    ranked: dict[str, list[np.ndarray]] = {k: [] for k in RANKED + (
        PHYSICS_RANKED if cfg.executed_candidates else ())}
    bar = progress_bar(cfg.trials, "trials", "trial")
    shown = "physics_success" if bench.physical else "success"
    pool = None
    if workers > 1:
        pool = process_pool(workers, _start_worker, (str(model_dir), str(meshes_dir), cfg))
        results = pool.map(_worker_trial, range(cfg.trials))
    else:
        results = map(bench.run, range(cfg.trials))
    try:
        for row, cands, picture in results:
            trials.append(row)
            for key in ranked:
                if cands[key] is not None:  # None: left out (a pose that does not stand)
                    ranked[key].append(cands[key])
            if picture is not None:
                gallery.append((picture[0], picture[1], row))
            bar.set_postfix(gqcnn=f"{np.mean([r['gqcnn'][shown] for r in trials]):.0%}")
            bar.update()
    finally:
        torch.set_num_threads(threads)
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    bar.close()
    report = summarize(trials, cfg, labels.threshold, labels.robust.num_samples)
    report["ranking"] = ranking_metrics([y.astype(bool) for y in ranked["success"]],
                                        {k: ranked[k] for k in ("gqcnn", "logistic")}, cfg.seed)
    if cfg.executed_candidates:
        report["ranking_physics"] = ranking_metrics(
            ranked["physics_success"], {k: ranked[f"physics_{k}"] for k in (
                "gqcnn", "logistic", "analytic")}, cfg.seed)
    out.mkdir(parents=True, exist_ok=True)
    report["model"], report["meshes"] = str(model_dir), str(meshes_dir)
    report["near_duplicates"] = near_duplicates
    report["setup"] = setup.name if setup is not None else None
    report["camera"] = dataclasses.asdict(cfg.state.intrinsics)
    report["trial_camera"] = None if cfg.camera is None else dataclasses.asdict(cfg.camera)
    report["camera_radius"] = list(cfg.state.camera_radius)
    report["opening"] = labels.gripper.max_width
    write_json(out / "report.json", {**report, "trials": trials})
    write_text(out / "report.md", markdown(report))
    save_plots(out, report, gallery)
    return report
