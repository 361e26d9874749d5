"""The evaluation's Markdown report (``report.md``) of :func:`gqcnn.evaluate.evaluate`."""

from __future__ import annotations

from .ranking import ranking_markdown

POLICIES = ("gqcnn", "logistic", "random", "oracle")


def markdown(report: dict) -> str:
    lines = [f"# Policy evaluation: {report['trials_run']} trials on {report.get('meshes')}", "",
             f"Model `{report.get('model')}`, seed {report['seed']}, image noise "
             f"`{report.get('noise')}`, success = robust epsilon > {report['threshold']} and "
             f"collision-free. Graspable trials: {report.get('graspable_trials')} (a sampled "
             "candidate or a mesh-sampled grasp executed from the camera succeeds).", "",
             "| policy | success rate | 95 % CI | precision (q > 0.5) | no grasp (all / "
             "graspable) | plan time median / p95 (s) |", "|---|---|---|---|---|---|"]
    for name, e in report["policies"].items():
        prec = "—" if e["precision_q_gt_0_5"] is None else \
            f"{e['precision_q_gt_0_5']:.1%} of {e['confident_trials']}"
        lines.append(f"| {name} | {e['success_rate']:.1%} ({e['successes']}/{e['trials']}) | "
                     f"{e['ci95'][0]:.1%}–{e['ci95'][1]:.1%} | {prec} | "
                     f"{e['no_grasp_rate']:.1%} / {e['no_grasp_graspable_rate']:.1%} | "
                     f"{e['seconds_median']:.3f} / "
                     f"{e['seconds_p95']:.3f} |")
    if any("physics_success_rate" in e for e in report["policies"].values()):
        lines += ["", "The same planned grasps executed in MuJoCo (`dexgen.physics`: approach, "
                  "close, lift, shake; success = held and no contact on the way in) beside the "
                  "analytic ground truth:", "",
                  "| policy | physics success (95 % CI) | analytic success | agreement (trials "
                  "with a grasp) | unstable poses |", "|---|---|---|---|---|"]
        rows = [(name, e) for name, e in report["policies"].items()]
        if report.get("ground_truth") == "physics":
            rows.sort(key=lambda r: -r[1]["physics_success_rate"])
        for name, e in rows:
            lo, hi = e["physics_ci95"]
            lines.append(f"| {name} | {e['physics_success_rate']:.1%} ({lo:.1%}–{hi:.1%}) | "
                         f"{e['success_rate']:.1%} | {e['physics_agreement']:.1%} | "
                         f"{e['physics_unstable']} |")
    if "ranking" in report:
        lines += [""] + ranking_markdown(report["ranking"])
    lines += ["", "| object | trials | " + " | ".join(POLICIES) + " |",
              "|---|---|" + "---|" * len(POLICIES)]
    for obj, o in sorted(report["objects"].items()):
        lines.append(f"| {obj} | {o['trials']} | " + " | ".join(str(o[p]) for p in POLICIES)
                     + " |")
    return "\n".join(lines) + "\n"
