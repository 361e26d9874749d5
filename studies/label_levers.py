"""Label thresholds judged on the same physics-audit trials.

For every audit folder given (``dexgen physics-check ... --out DIR``), the audited grasps are
labelled again under each label variant (``dexgen.audit.labels``: same seeds, same grasps, same
perturbations) and compared with the stored MuJoCo outcomes (strict counting, stable poses).
The first row of each block is the audit's own labels, the second the same config relabelled
(it must equal the first: the check that the trials are the same).

    python -m studies.label_levers data/evaluations/physics_default \
        data/evaluations/physics_pybullet_heldout [--json levers.json]
"""

from __future__ import annotations

import argparse
import json
import logging
import time

from dexgen.audit.labels import judge

VARIANTS: dict[str, dict] = {
    "relabelled (no change)": {},
    "threshold 0.001": {"threshold": 0.001},
    "threshold 0.0015": {"threshold": 0.0015},
}


def _pct(r: dict) -> str:
    return f"{100 * r['value']:.1f}% ({100 * r['ci95'][0]:.1f}–{100 * r['ci95'][1]:.1f}%)"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("audits", nargs="+", help="physics-check output folders")
    ap.add_argument("--json", help="write the tables here")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    everything = {}
    print("| audit | labels | agreement (strict) | precision | recall | TP | FP | FN | TN |")
    print("|---|---|---|---|---|---|---|---|---|")
    for audit in args.audits:
        t0 = time.perf_counter()
        table = judge(audit, VARIANTS)
        everything[audit] = table
        for name, r in table.items():
            c = r["confusion"]
            print(f"| {audit} | {name} | {_pct(r['agreement'])} | {_pct(r['precision'])} | "
                  f"{_pct(r['recall'])} | {c['tp']} | {c['fp']} | {c['fn']} | {c['tn']} |")
        logging.getLogger(__name__).warning("%s: %d variants in %.0f s", audit, len(VARIANTS),
                                            time.perf_counter() - t0)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(everything, f, indent=1)


if __name__ == "__main__":
    main()
