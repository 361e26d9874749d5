"""The ``gqcnn train`` and ``baseline`` subcommands."""

from __future__ import annotations

import argparse
import sys

from dexgen.cli.command import fail


def _fail(message: str) -> int:
    return fail("gqcnn", message)


def _config_kind(path: str) -> str | None:
    """The ``kind`` a training YAML names (None: a GQ-CNN run, or a file load_config will
    refuse by name)."""
    import yaml

    try:
        data = yaml.safe_load(open(path).read())
    except (OSError, yaml.YAMLError):
        return None
    return data.get("kind") if isinstance(data, dict) else None


def _train_network(args: argparse.Namespace, kind: str) -> int:
    """``gqcnn train`` of the volumetric network or the angular GQ-CNN (a config's kind)."""
    from dexgen.common.config import ConfigError, load_config, with_overrides

    if kind == "volumetric":
        from gqcnn.volume_train import VolumeTrainConfig as Config
        from gqcnn.volume_train import train_volume as run
        name, second = "the volumetric network", "val_ap"
    else:
        from gqcnn.dense_train import AngularTrainConfig as Config
        from gqcnn.dense_train import train_angular as run
        name, second = "the angular GQ-CNN", "val_accuracy"
    try:
        if args.init_from is not None and kind == "volumetric":
            raise ValueError("--init-from fine-tunes a GQ-CNN; a volumetric run starts afresh")
        cfg = load_config(Config, args.config)
        if args.init_from is not None:
            cfg = with_overrides(cfg, {"init_from": args.init_from})
        history = run(cfg, args.dataset, args.out, resume=args.resume)
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        return _fail(str(exc))
    last = history[-1] if history else {}
    sys.stderr.write(f"{args.out}: {len(history)} epochs of {name}, validation AUC "
                     f"{last.get('val_auc', float('nan')):.3f}, {second.removeprefix('val_')} "
                     f"{last.get(second, float('nan')):.3f}\n")
    return 0


def _train(args: argparse.Namespace) -> int:
    from dexgen.common.config import ConfigError, load_config, with_overrides
    from gqcnn.train import TrainConfig, train

    kind = _config_kind(args.config)
    if kind in ("volumetric", "angular"):
        return _train_network(args, kind)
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
    from gqcnn.analysis import training_config
    from gqcnn.baseline import BASELINE_FILE, fit_baseline
    from gqcnn.train import split_datasets

    try:
        tc = training_config(args.model)
        fit_baseline(split_datasets(tc, args.dataset)[0], tc.baseline_rows).save(
            f"{args.model}/{BASELINE_FILE}")
    except (ValueError, FileNotFoundError) as exc:
        return _fail(str(exc))
    sys.stderr.write(f"wrote {args.model}/{BASELINE_FILE}\n")
    return 0


def register(sub) -> None:
    t = sub.add_parser("train", help="train a GQ-CNN on a dexgen dataset, or the volumetric "
                       "network (a config with kind: volumetric) on a clutter dataset with "
                       "volumes")
    t.add_argument("config", help="YAML training config (configs/train.yaml; "
                   "configs/volume_train.yaml for the volumetric network)")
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
