"""``dexgen concat`` and ``dexgen recrop``: new datasets made from existing ones."""

from __future__ import annotations

import argparse
import logging

from dexgen.cli.command import WORKERS, fail, int_in

log = logging.getLogger("dexgen")


def _concat(args: argparse.Namespace) -> int:
    from dexgen.dataset.concat import concat_datasets
    from dexgen.dataset.shards import ShardError

    try:
        m = concat_datasets(args.out, args.src_dirs, args.meshes)
    except (ShardError, FileNotFoundError, ValueError) as exc:
        return fail("dexgen", str(exc))
    log.info("%s: %d datapoints, %d objects (%d validation), %d images", args.out,
             m["datapoints"], len(m["objects"]), len(m["split"]["validation"]), m["images"])
    return 0


def _recrop(args: argparse.Namespace) -> int:
    from dexgen.dataset.recrop import recrop_dataset
    from dexgen.dataset.shards import ShardError

    if args.crop_size is None and args.out_size is None and not args.no_rotate:
        return fail("dexgen", "recrop: give --crop-size, --out-size and/or --no-rotate")
    try:
        recrop_dataset(args.src, args.out, args.crop_size, args.out_size, args.meshes,
                       args.workers, rotate=False if args.no_rotate else None)
    except (ShardError, FileNotFoundError, ValueError) as exc:
        return fail("dexgen", str(exc))
    return 0


def register(sub) -> None:
    cc = sub.add_parser("concat", help="one dataset from several made with the same settings "
                                       "on different objects (each object keeps its split)")
    cc.add_argument("out")
    cc.add_argument("src_dirs", nargs="+")
    cc.add_argument("--meshes", required=True,
                    help="a mesh folder holding every object (dexgen meshes merge)")
    cc.set_defaults(func=_concat)
    rc = sub.add_parser("recrop", help="a dataset's crops cut again at another size, every "
                                       "label kept (the views rendered again, no relabelling)")
    rc.add_argument("src")
    rc.add_argument("out")
    rc.add_argument("--crop-size", type=int_in(2, 4096), default=None,
                    help="image pixels each crop cuts (projection.crop_size; Dex-Net: 96; not "
                         "for metric crops, whose crop_window sets it)")
    rc.add_argument("--out-size", type=int_in(2, 1024), default=None,
                    help="the crop's side in the dataset, the network's input (Dex-Net: 32)")
    rc.add_argument("--no-rotate", action="store_true",
                    help="cut the crops as the image lies, not turned to the grasp axis (the "
                         "training data of a GQ-CNN with angular bins, gqcnn train "
                         "configs/train_angular.yaml)")
    rc.add_argument("--meshes", default=None, help="the objects' mesh folder (default: the "
                                                   "source's meshes_dir)")
    rc.add_argument("--workers", type=WORKERS, default=1)
    rc.set_defaults(func=_recrop)
