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
