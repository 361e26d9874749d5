"""The ``gqcnn train``, ``baseline``, ``analyze`` and ``evaluate`` subcommands."""

from __future__ import annotations

import argparse
import json
import sys

from dexgen.command import SEED, WORKERS, fail, int_in


def _fail(message: str) -> int:
    return fail("gqcnn", message)


def _train(args: argparse.Namespace) -> int:
    from dexgen.config import ConfigError, load_config, with_overrides

    from .train import TrainConfig, train

    try:
        cfg = load_config(TrainConfig, args.config)
        if args.init_from is not None:
            cfg = with_overrides(cfg, {"init_from": args.init_from})
        result = train(cfg, args.dataset, args.out, resume=args.resume)
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        return _fail(str(exc))
    last = result.history[-1] if result.history else {}
    sys.stderr.write(f"{args.out}: {len(result.history)} epochs, validation accuracy "
                     f"{last.get('val_accuracy', float('nan')):.3f} (bf16 {result.bf16})\n")
    return 0


def _baseline(args: argparse.Namespace) -> int:
    from .analysis import training_config
    from .baseline import BASELINE_FILE, fit_baseline
    from .train import split_datasets

    try:
        tc = training_config(args.model)
        fit_baseline(split_datasets(tc, args.dataset)[0], tc.baseline_rows).save(
            f"{args.model}/{BASELINE_FILE}")
    except (ValueError, FileNotFoundError) as exc:
        return _fail(str(exc))
    sys.stderr.write(f"wrote {args.model}/{BASELINE_FILE}\n")
    return 0


def _analyze(args: argparse.Namespace) -> int:
    from .analysis import analyze

    try:
        summary = analyze(args.model, args.dataset, against=args.against)
    except (ValueError, FileNotFoundError) as exc:
        return _fail(str(exc))
    sys.stdout.write(json.dumps(summary, indent=1) + "\n")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from dexgen.config import ConfigError, load_config, with_overrides

    from .evaluate import EvalConfig, evaluate
    from .held_out import HeldOutError

    try:
        cfg = load_config(EvalConfig, args.config) if args.config else EvalConfig()
        overrides = {k: v for k, v in (("trials", args.trials), ("seed", args.seed),
                                       ("ground_truth", args.ground_truth),
                                       ("robust_samples", args.robust_samples),
                                       ("physics_candidates", args.physics_candidates),
                                       ("setup", args.setup)) if v is not None}
        if args.noise is not None:
            overrides["noise"] = {"kind": args.noise}
        cfg = with_overrides(cfg, overrides)
    except (ConfigError, ValueError) as exc:
        return _fail(str(exc))
    try:
        report = evaluate(args.model, args.meshes, args.out, cfg, args.workers)
    except HeldOutError as exc:
        return _fail(f"refusing to evaluate on {args.meshes}: {exc}")
    except (ValueError, FileNotFoundError, ImportError) as exc:
        return _fail(str(exc))
    for name, e in report["policies"].items():
        phys = (f", physics {e['physics_success_rate']:.1%}" if "physics_success_rate" in e
                else "")
        sys.stderr.write(f"{name:>9}: success {e['success_rate']:.1%} "
                         f"[{e['ci95'][0]:.1%}, {e['ci95'][1]:.1%}]{phys}, no grasp "
                         f"{e['no_grasp_rate']:.1%}, plan {e['seconds_median']:.3f} s\n")
    sys.stderr.write(f"report in {args.out}/report.md\n")
    return 0


def register(sub) -> None:
    t = sub.add_parser("train", help="train a GQ-CNN on a dexgen dataset")
    t.add_argument("config", help="YAML training config (configs/train.yaml)")
    t.add_argument("--dataset", required=True)
    t.add_argument("--out", required=True, help="model directory")
    t.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    t.add_argument("--init-from", default=None, metavar="MODEL",
                   help="fine-tune this model (overrides the config's init_from)")
    t.set_defaults(func=_train)
    b = sub.add_parser("baseline", help="(re)fit the logistic-regression baseline of a model "
                       "(training does this when it ends)")
    b.add_argument("model")
    b.add_argument("dataset")
    b.set_defaults(func=_baseline)
    a = sub.add_parser("analyze", help="validation metrics and plots of a model and its baseline")
    a.add_argument("model")
    a.add_argument("dataset")
    a.add_argument("--against", metavar="MODEL", default=None,
                   help="a second model scored on the same validation rows: the paired "
                   "difference of their within-image AUCs (b − a, bootstrap over the views)")
    a.set_defaults(func=_analyze)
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
                   help="also execute every planned grasp in MuJoCo (physics, both; extra "
                        "[physics]) and report both outcomes (default: the config's, analytic)")
    e.add_argument("--robust-samples", type=int_in(0, 10_000), default=None, metavar="N",
                   help="robust-epsilon samples of the ground truth (default: the config's, 0 = "
                        "the labels' own, 25)")
    e.add_argument("--physics-candidates", type=int_in(0, 100_000), default=None, metavar="K",
                   help="with --ground-truth physics|both: also execute up to K first-round "
                        "candidates per trial in MuJoCo and rank them against what holds "
                        "(default: the config's, 0)")
    e.add_argument("--setup", default=None, metavar="NAME_OR_FILE",
                   help="take the trial images with this setup's camera and judge them with "
                        "its gripper (a shipped name or a file; default: the model's setup)")
    e.add_argument("--workers", type=WORKERS, default=1,
                   help="trial processes (the same report whatever their number; default 1)")
    e.add_argument("--out", default="data/evaluations/default")
    e.set_defaults(func=_evaluate)
