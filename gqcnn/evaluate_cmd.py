"""The ``gqcnn evaluate`` subcommand: the policy and its baselines on held-out meshes."""

from __future__ import annotations

import argparse
import sys

from dexgen.cli.command import SEED, WORKERS, fail, int_in


def _evaluate(args: argparse.Namespace) -> int:
    from dexgen.common.config import ConfigError, load_config, with_overrides
    from gqcnn.evaluate import EvalConfig, evaluate
    from gqcnn.held_out import HeldOutError

    try:
        cfg = load_config(EvalConfig, args.config) if args.config else EvalConfig()
        overrides = {k: v for k, v in (("trials", args.trials), ("seed", args.seed),
                                       ("ground_truth", args.ground_truth),
                                       ("robust_samples", args.robust_samples),
                                       ("physics_candidates", args.physics_candidates),
                                       ("setup", args.setup),
                                       ("dense_model", args.dense_model)) if v is not None}
        if args.noise is not None:
            overrides["noise"] = {"kind": args.noise}
        if args.camera is not None:
            from dexgen.hardware.camera import Intrinsics

            overrides["camera"] = Intrinsics.from_file(args.camera).to_dict()
        cfg = with_overrides(cfg, overrides)
    except (ConfigError, ValueError) as exc:
        return fail("gqcnn", str(exc))
    try:
        report = evaluate(args.model, args.meshes, args.out, cfg, args.workers)
    except HeldOutError as exc:
        return fail("gqcnn", f"refusing to evaluate on {args.meshes}: {exc}")
    except (ValueError, FileNotFoundError, ImportError) as exc:
        return fail("gqcnn", str(exc))
    sys.stderr.write("".join(summary_lines(report)) + f"report in {args.out}/report.md\n")
    return 0


def summary_lines(report: dict) -> list[str]:
    """The command's summary: with a physical ground truth what holds in MuJoCo first (with its
    share of the physical oracle), the analytic success beside it, and the ranking against
    MuJoCo; else the analytic success."""
    from gqcnn.eval_report import NAMES

    def ci(v: list[float]) -> str:
        return f"[{v[0]:.1%}, {v[1]:.1%}]"

    ph = report.get("physical")
    if ph is None:
        return [f"{NAMES[name]:>15}: success {e['success_rate']:.1%} {ci(e['ci95'])}, no grasp "
                f"{e['no_grasp_rate']:.1%}, plan {e['seconds_median']:.3f} s\n"
                for name, e in report["policies"].items()]
    lines = [f"held in MuJoCo (strict; {ph['physics_candidates']} first-round candidates per "
             f"trial executed), analytic at {ph['analytic_robust_samples']} robust samples:\n"]
    for name, e in ph["policies"].items():
        share = "" if e["of_physical_oracle"] is None else \
            f" ({e['of_physical_oracle']:.2f} of the physical oracle)"
        lines.append(f"{NAMES[name]:>15}: holds {e['success_rate']:.1%} {ci(e['ci95'])}{share}, "
                     f"analytic {e['analytic_success_rate']:.1%} {ci(e['analytic_ci95'])}, no "
                     f"grasp {e['no_grasp_rate']:.1%}, plan {e['seconds_median']:.3f} s\n")
    if "ranking_physics" in report:
        s = report["ranking_physics"]["scores"]
        lines.append("ranking against MuJoCo, within-image AUC: " + ", ".join(
            f"{k} {m['mean_image_auc']:.3f}" for k, m in s.items()) + "\n")
    return lines


def register(sub) -> None:
    e = sub.add_parser("evaluate", help="evaluate the policy and baselines on held-out meshes")
    e.add_argument("model")
    e.add_argument("--meshes", required=True, help="a mesh folder (dexgen meshes import/generate)")
    e.add_argument("--config", metavar="YAML", help="an evaluation config (EvalConfig: trials, "
                   "seed, noise, state, labels, policy); what it omits takes the defaults")
    e.add_argument("--trials", type=int, default=None, help="trials (default: the config's, 100)")
    e.add_argument("--seed", type=SEED, default=None, help="seed (default: the config's, 0)")
    e.add_argument("--noise", choices=("none", "sensor", "dexnet"), default=None,
                   help="planning-image noise: none, the structured-light sensor model, or "
                        "Dex-Net's training noise (default: the config's, sensor)")
    e.add_argument("--ground-truth", choices=("analytic", "physics", "both"), default=None,
                   help="physics (or both, the same): execute every planned grasp and the "
                        "first-round candidates in MuJoCo (extra [physics]); the report opens "
                        "with what holds, beside the physical oracle, the analytic outcome "
                        "beside it (default: the config's, analytic; make evaluate: physics)")
    e.add_argument("--robust-samples", type=int_in(0, 10_000), default=None, metavar="N",
                   help="robust-epsilon samples of the ground truth (default: the config's, 0 = "
                        "the labels' own, 25)")
    e.add_argument("--physics-candidates", type=int_in(0, 100_000), default=None, metavar="K",
                   help="with --ground-truth physics|both: execute up to K first-round "
                        "candidates per trial in MuJoCo (a seeded random subset), rank them "
                        "against what holds and judge the physical oracle by them (default: "
                        "the config's, 8 with a physical ground truth)")
    e.add_argument("--setup", default=None, metavar="NAME_OR_FILE",
                   help="take the trial images with this setup's camera and judge them with "
                        "its gripper (a shipped name or a file; default: the model's setup)")
    e.add_argument("--camera", default=None, metavar="INTRINSICS",
                   help="take the trial images with these intrinsics (our JSON or a .intr), "
                        "resampled to the model camera's focal lengths before planning")
    e.add_argument("--dense-model", default=None, metavar="DIR",
                   help="an angular GQ-CNN (gqcnn train configs/train_angular.yaml): adds the "
                        "dense policy beside the CEM on the same images")
    e.add_argument("--workers", type=WORKERS, default=1,
                   help="trial processes (the same report whatever their number; default 1)")
    e.add_argument("--out", default="data/evaluations/default")
    e.set_defaults(func=_evaluate)
