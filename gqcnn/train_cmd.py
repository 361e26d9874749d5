"""The ``gqcnn train`` and ``gqcnn analyze`` subcommands."""

from __future__ import annotations

import argparse
import json
import sys


def _fail(message: str) -> int:
    sys.stderr.write(f"gqcnn: error: {message}\n")
    return 2


def _train(args: argparse.Namespace) -> int:
    from dexgen.config import ConfigError, load_config

    from .train import TrainConfig, train

    try:
        cfg = load_config(TrainConfig, args.config)
        result = train(cfg, args.dataset, args.out, resume=args.resume)
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        return _fail(str(exc))
    last = result["history"][-1] if result["history"] else {}
    sys.stderr.write(f"{args.out}: {len(result['history'])} epochs, validation accuracy "
                     f"{last.get('val_accuracy', float('nan')):.3f} (bf16 {result['bf16']})\n")
    return 0


def _analyze(args: argparse.Namespace) -> int:
    from .analysis import analyze

    try:
        summary = analyze(args.model, args.dataset)
    except (ValueError, FileNotFoundError) as exc:
        return _fail(str(exc))
    sys.stdout.write(json.dumps(summary, indent=1) + "\n")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    import dataclasses

    from .evaluate import EvalConfig, HeldOutError, evaluate

    cfg = dataclasses.replace(EvalConfig(), trials=args.trials, seed=args.seed)
    try:
        report = evaluate(args.model, args.meshes, args.out, cfg)
    except HeldOutError as exc:
        return _fail(f"refusing to evaluate on {args.meshes}: {exc}")
    except (ValueError, FileNotFoundError) as exc:
        return _fail(str(exc))
    for name, e in report["policies"].items():
        sys.stderr.write(f"{name:>9}: success {e['success_rate']:.1%} "
                         f"[{e['ci95'][0]:.1%}, {e['ci95'][1]:.1%}], no grasp "
                         f"{e['no_grasp_rate']:.1%}, plan {e['seconds_median']:.3f} s\n")
    sys.stderr.write(f"report in {args.out}/report.md\n")
    return 0


def register(sub) -> None:
    t = sub.add_parser("train", help="train a GQ-CNN on a dexgen dataset")
    t.add_argument("config", help="YAML training config (configs/train.yaml)")
    t.add_argument("--dataset", required=True)
    t.add_argument("--out", required=True, help="model directory")
    t.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    t.set_defaults(func=_train)
    a = sub.add_parser("analyze", help="validation metrics, plots and the baseline")
    a.add_argument("model")
    a.add_argument("dataset")
    a.set_defaults(func=_analyze)
    e = sub.add_parser("evaluate", help="evaluate the policy and baselines on held-out meshes")
    e.add_argument("model")
    e.add_argument("--meshes", required=True, help="a mesh folder (dexgen meshes import/generate)")
    e.add_argument("--trials", type=int, default=100)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--out", default="data/evaluations/default")
    e.set_defaults(func=_evaluate)
