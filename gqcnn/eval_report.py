"""The evaluation's report of :func:`gqcnn.evaluate.evaluate`: the summary of its trials
(``report.json``), the Markdown table (``report.md``) and the plots (``success.png``,
``gallery.png``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .ranking import ranking_markdown, wilson_interval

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
    if "ranking_physics" in report:
        lines += ["", "The same ranking against MuJoCo (a random subset of up to "
                  f"{report['physics_candidates']} candidates per image executed, strict; images "
                  "on poses that do not stand left out; `analytic`: the analytic ground truth's "
                  "own order, successes first, then robust epsilon):", ""]
        lines += ranking_markdown(report["ranking_physics"])
    lines += ["", "| object | trials | " + " | ".join(POLICIES) + " |",
              "|---|---|" + "---|" * len(POLICIES)]
    for obj, o in sorted(report["objects"].items()):
        lines.append(f"| {obj} | {o['trials']} | " + " | ".join(str(o[p]) for p in POLICIES)
                     + " |")
    return "\n".join(lines) + "\n"


def summarize(trials: list[dict], cfg, threshold: float) -> dict:
    """Per policy: success rate with its 95 % interval, precision at q > 0.5, no-grasp rate (of
    all trials, and of the graspable ones), planning time median/p95; a per-object table."""
    n = len(trials)
    fit = [t for t in trials if t.get("graspable", True)]
    policies = {}
    for name in POLICIES:
        succ = [bool(t[name].get("success")) for t in trials]
        found = [bool(t[name].get("found")) for t in trials]
        secs = np.array([t[name]["seconds"] for t in trials])
        k = int(sum(succ))
        lo, hi = wilson_interval(k, n)
        entry = {"success_rate": k / n if n else float("nan"), "ci95": [lo, hi], "successes": k,
                 "trials": n, "no_grasp_rate": 1 - sum(found) / n if n else float("nan"),
                 "seconds_median": float(np.median(secs)) if n else float("nan"),
                 "seconds_p95": float(np.percentile(secs, 95)) if n else float("nan")}
        confident = [s for t, s in zip(trials, succ) if (t[name].get("q") or 0) > 0.5]
        entry["precision_q_gt_0_5"] = (sum(confident) / len(confident) if confident
                                       else None)
        entry["confident_trials"] = len(confident)
        if any("physics_success" in t[name] for t in trials):
            phys = [bool(t[name].get("physics_success")) for t in trials]
            kp = int(sum(phys))
            entry["physics_success_rate"] = kp / n if n else float("nan")
            entry["physics_ci95"] = list(wilson_interval(kp, n))
            entry["physics_successes"] = kp
            tried = [(a, b) for t, a, b in zip(trials, succ, phys) if t[name].get("found")]
            entry["physics_agreement"] = (sum(a == b for a, b in tried) / len(tried) if tried
                                          else float("nan"))
            entry["physics_unstable"] = sum(bool(t[name].get("physics", {}).get("unstable"))
                                            for t in trials)
        missed = sum(not t[name].get("found") for t in fit)
        entry["no_grasp_graspable_rate"] = missed / len(fit) if fit else float("nan")
        policies[name] = entry
    objects: dict[str, dict] = {}
    for t in trials:
        o = objects.setdefault(t["object"], {"trials": 0, **{p: 0 for p in POLICIES}})
        o["trials"] += 1
        for p in POLICIES:
            o[p] += int(bool(t[p].get("success")))
    return {"trials_run": n, "seed": cfg.seed, "threshold": threshold, "noise": cfg.noise.kind,
            "ground_truth": cfg.ground_truth, "robust_samples": cfg.robust_samples,
            "physics_candidates": cfg.physics_candidates,
            "graspable_trials": len(fit), "policies": policies, "objects": objects}


def save_plots(out: Path, report: dict, gallery: list) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    names = list(report["policies"])
    rates = [report["policies"][p]["success_rate"] for p in names]
    err = np.array([[r - report["policies"][p]["ci95"][0], report["policies"][p]["ci95"][1] - r]
                    for p, r in zip(names, rates)]).T
    ax.bar(names, rates, yerr=err, capsize=5, color=["tab:blue", "tab:orange", "tab:gray",
                                                     "tab:green"])
    ax.set_ylabel("success rate (95 % CI)")
    ax.set_ylim(0, 1)
    ax.set_title(f"{report['trials_run']} trials on held-out meshes")
    fig.savefig(out / "success.png", dpi=100)
    plt.close(fig)
    if not gallery:
        return
    cols = 4
    rows = math.ceil(len(gallery) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.4 * rows), constrained_layout=True)
    for ax, (image, plan, row) in zip(np.atleast_1d(axes).ravel(), gallery):
        valid = image > 0
        lo, hi = np.percentile(image[valid], [1, 99]) if valid.any() else (0, 1)
        ax.imshow(np.where(valid, image, np.nan), cmap="gray_r", vmin=lo, vmax=hi)
        ok = row["gqcnn"].get("success")
        if plan.found:
            (r1, c1), (r2, c2) = plan.p1, plan.p2
            ax.plot([c1, c2], [r1, r2], color="lime" if ok else "red", lw=2)
            ax.plot(plan.col, plan.row, "y.")
            ax.set_xlim(plan.col - 80, plan.col + 80)
            ax.set_ylim(plan.row + 60, plan.row - 60)
            title = f"{row['object']}: q {plan.q:.2f}, {'success' if ok else 'failure'}"
        else:
            title = f"{row['object']}: no grasp"
        ax.set_title(title, fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in np.atleast_1d(axes).ravel()[len(gallery):]:
        ax.axis("off")
    fig.savefig(out / "gallery.png", dpi=90)
    plt.close(fig)

