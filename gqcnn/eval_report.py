"""The evaluation's report of :func:`gqcnn.evaluate.evaluate`: the summary of its trials
(``report.json``), the Markdown tables (``report.md``) and the plots (``success.png``,
``gallery.png``).

With a physical ground truth the report opens with what holds in MuJoCo (``report["physical"]``:
per policy and for the physical oracle the share of plans that hold with its Wilson interval,
its share of the physical oracle, the analytic success beside it, no grasp, plan time), then
the ranking of the first-round candidates against what holds (``ranking_physics``), then the
analytic tables."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from gqcnn.ranking import ranking_markdown, wilson_interval

POLICIES = ("gqcnn", "logistic", "random", "oracle")
#: Policies in a report only when run: the dense policy (an angular model, ``dense_model``).
EXTRA_POLICIES = ("dense",)
#: With a physical ground truth: a success when any executed first-round candidate holds.
PHYSICAL_ORACLE = "physical_oracle"
#: The report's names: ``oracle`` is the analytic one (the best candidate by the analytic truth).
NAMES = {"gqcnn": "gqcnn (CEM)", "dense": "dense (FC-GQ-CNN)", "logistic": "logistic",
         "random": "random",
         "oracle": "analytic oracle", PHYSICAL_ORACLE: "physical oracle"}


def _pct(k: int, n: int, ci: list[float]) -> str:
    return f"{k / n:.1%} ({k}/{n}; {ci[0]:.1%}–{ci[1]:.1%})" if n else "—"


def _physical_lines(report: dict) -> list[str]:
    ph = report["physical"]
    k = ph["physics_candidates"]
    oracle = (f"the physical oracle: any executed first-round candidate holds (up to {k} per "
              f"trial, a seeded random subset, and the candidates the other policies picked; "
              f"{ph['executed_candidates']} executed)" if k else
              "no first-round candidates executed, so no physical oracle")
    lines = [f"Model `{report.get('model')}`, seed {report['seed']}, image noise "
             f"`{report.get('noise')}`. Success = the planned grasp holds in MuJoCo (settle, "
             f"approach, close, lift, shake; held, nothing touched on the way in); {oracle}. "
             f"Analytic success = robust epsilon > {report['threshold']} at "
             f"{ph['analytic_robust_samples']} robust samples and collision-free. Graspable "
             f"trials: {report.get('graspable_trials')}; poses that turn while settling: "
             f"{ph['unstable_trials']} (executed as settled).", "",
             "| policy | plans that hold in MuJoCo (95 % CI) | of the physical oracle | "
             f"analytic success at {ph['analytic_robust_samples']} robust samples (95 % CI) | "
             "no grasp (all / graspable) | plan time median / p95 (s) |",
             "|---|---|---|---|---|---|"]
    for name, e in ph["policies"].items():
        share = "—" if e["of_physical_oracle"] is None else f"{e['of_physical_oracle']:.2f}"
        lines.append(f"| {NAMES[name]} | {_pct(e['successes'], e['trials'], e['ci95'])} | "
                     f"{share} | {_pct(e['analytic_successes'], e['trials'], e['analytic_ci95'])}"
                     f" | {e['no_grasp_rate']:.1%} / {e['no_grasp_graspable_rate']:.1%} | "
                     f"{e['seconds_median']:.3f} / {e['seconds_p95']:.3f} |")
    if "ranking_physics" in report:
        lines += ["", *ranking_markdown(report["ranking_physics"], (
            f"Against MuJoCo: a random subset of up to {k} first-round candidates per image "
            "executed, strict, images on poses that do not stand left out; `analytic` is the "
            "analytic ground truth's own order (successes, then robust epsilon)."))]
    return lines + ["", f"## The analytic ground truth ({ph['analytic_robust_samples']} robust "
                    "samples)", ""]


def markdown(report: dict) -> str:
    physical = "physical" in report
    lines = [f"# Policy evaluation: {report['trials_run']} trials on {report.get('meshes')}", ""]
    if physical:
        lines += _physical_lines(report)
    else:
        lines += [f"Model `{report.get('model')}`, seed {report['seed']}, image noise "
                  f"`{report.get('noise')}`, success = robust epsilon > {report['threshold']} and "
                  f"collision-free. Graspable trials: {report.get('graspable_trials')} (a sampled "
                  "candidate or a mesh-sampled grasp executed from the camera succeeds).", ""]
    agree = " agrees with MuJoCo (trials with a grasp) |" if physical else ""
    lines += ["| policy | success rate | 95 % CI | precision (q > 0.5) | no grasp (all / "
              f"graspable) | plan time median / p95 (s) |{agree}",
              "|---|---|---|---|---|---|" + ("---|" if physical else "")]
    for name, e in report["policies"].items():
        prec = "—" if e["precision_q_gt_0_5"] is None else \
            f"{e['precision_q_gt_0_5']:.1%} of {e['confident_trials']}"
        lines.append(f"| {NAMES[name]} | {e['success_rate']:.1%} ({e['successes']}/{e['trials']}) "
                     f"| {e['ci95'][0]:.1%}–{e['ci95'][1]:.1%} | {prec} | "
                     f"{e['no_grasp_rate']:.1%} / {e['no_grasp_graspable_rate']:.1%} | "
                     f"{e['seconds_median']:.3f} / {e['seconds_p95']:.3f} |"
                     + (f" {e['physics_agreement']:.1%} |" if physical else ""))
    if "ranking" in report:
        lines += [""] + ranking_markdown(report["ranking"])
    names = list(report["policies"])
    cell = "held in MuJoCo / analytic successes" if physical else "analytic successes"
    lines += ["", f"Per object ({cell}):", "", "| object | trials | " + " | ".join(
        NAMES[p] for p in names) + " |", "|---|---|" + "---|" * len(names)]
    for obj, o in sorted(report["objects"].items()):
        lines.append(f"| {obj} | {o['trials']} | " + " | ".join(
            f"{o['physics'][p]} / {o[p]}" if physical else str(o[p]) for p in names) + " |")
    return "\n".join(lines) + "\n"


def _physical(policies: dict, trials: list[dict], cfg, robust_samples: int) -> dict:
    """The report's headline: per policy (and the physical oracle) what holds in MuJoCo, its
    share of the physical oracle and how often it held where the oracle did not, beside the
    analytic success."""
    oracle = policies.get(PHYSICAL_ORACLE)
    ko = oracle["physics_successes"] if oracle else 0
    out = {}
    for name, e in policies.items():
        beyond = sum(bool(t[name].get("physics_success")) and not t[PHYSICAL_ORACLE][
            "physics_success"] for t in trials) if oracle else None
        out[name] = {"successes": e["physics_successes"], "trials": e["trials"],
                     "success_rate": e["physics_success_rate"], "ci95": e["physics_ci95"],
                     "of_physical_oracle": e["physics_successes"] / ko if ko else None,
                     "beyond_physical_oracle": beyond, "analytic_successes": e["successes"],
                     "analytic_success_rate": e["success_rate"], "analytic_ci95": e["ci95"],
                     **{k: e[k] for k in ("no_grasp_rate", "no_grasp_graspable_rate",
                                          "seconds_median", "seconds_p95")}}
    return {"ruler": "MuJoCo, strict: held after the lift and the shake, nothing touched on "
                     "the approach", "physics_candidates": cfg.executed_candidates,
            "executed_candidates": sum(len(t.get(PHYSICAL_ORACLE, {}).get("executed", ()))
                                       for t in trials),
            "analytic_robust_samples": robust_samples,
            "unstable_trials": sum(any(t[p].get("physics", {}).get("unstable", False)
                                       for p in policies) for t in trials), "policies": out}


def summarize(trials: list[dict], cfg, threshold: float, robust_samples: int = 0) -> dict:
    """Per policy: success rate with its 95 % interval, precision at q > 0.5, no-grasp rate (of
    all trials, and of the graspable ones), planning time median/p95; a per-object table; with
    a physical ground truth the same in MuJoCo (``physical``, the report's headline, with the
    physical oracle). ``robust_samples``: the analytic ground truth's."""
    n = len(trials)
    fit = [t for t in trials if t.get("graspable", True)]
    physical = any("physics_success" in t["gqcnn"] for t in trials)
    names = POLICIES + tuple(p for p in EXTRA_POLICIES if trials and p in trials[0]) + (
        (PHYSICAL_ORACLE,) if any(PHYSICAL_ORACLE in t for t in trials) else ())
    policies = {}
    for name in names:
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
        if physical:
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
        o = objects.setdefault(t["object"], {"trials": 0, **{p: 0 for p in names}})
        o["trials"] += 1
        for p in names:
            o[p] += int(bool(t[p].get("success")))
        if physical:
            ph = o.setdefault("physics", dict.fromkeys(names, 0))
            for p in names:
                ph[p] += int(bool(t[p].get("physics_success")))
    out = {"trials_run": n, "seed": cfg.seed, "threshold": threshold, "noise": cfg.noise.kind,
           "ground_truth": cfg.ground_truth, "robust_samples": cfg.robust_samples,
           "physics_candidates": cfg.executed_candidates,
           "graspable_trials": len(fit), "policies": policies, "objects": objects}
    if physical:
        out["physical"] = _physical(policies, trials, cfg, robust_samples)
    return out


def save_plots(out: Path, report: dict, gallery: list) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    physical = report.get("physical")
    rows = physical["policies"] if physical else report["policies"]
    names = list(rows)
    x = np.arange(len(names))
    bars = [("success_rate", "ci95", "analytic" if not physical else "held in MuJoCo")]
    if physical:
        bars.append(("analytic_success_rate", "analytic_ci95",
                     f"analytic ({physical['analytic_robust_samples']} robust samples)"))
    width = 0.8 / len(bars)
    for j, (rate, ci, label) in enumerate(bars):
        r = np.array([rows[p][rate] for p in names])
        err = np.array([[v - rows[p][ci][0], rows[p][ci][1] - v] for p, v in zip(names, r)]).T
        ax.bar(x + (j - (len(bars) - 1) / 2) * width, r, width, yerr=err, capsize=4,
               label=label)
    ax.set_xticks(x, [NAMES[p] for p in names], fontsize=8)
    ax.set_ylabel("success rate (95 % CI)")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=8)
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
        ok = row["gqcnn"].get("physics_success" if physical else "success")
        if plan.found:
            (r1, c1), (r2, c2) = plan.p1, plan.p2
            ax.plot([c1, c2], [r1, r2], color="lime" if ok else "red", lw=2)
            ax.plot(plan.col, plan.row, "y.")
            ax.set_xlim(plan.col - 80, plan.col + 80)
            ax.set_ylim(plan.row + 60, plan.row - 60)
            verdict = ("holds" if ok else "fails") if physical else (
                "success" if ok else "failure")
            title = f"{row['object']}: q {plan.q:.2f}, {verdict}"
        else:
            title = f"{row['object']}: no grasp"
        ax.set_title(title, fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in np.atleast_1d(axes).ravel()[len(gallery):]:
        ax.axis("off")
    fig.savefig(out / "gallery.png", dpi=90)
    plt.close(fig)

