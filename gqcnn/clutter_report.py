"""The clutter-removal report: GSR and DR per policy with Wilson intervals, what a quality
threshold would give the scoring policies, the rounds one by one, a bar chart (``rates.png``),
the threshold curve (``thresholds.png``) and a gallery of the GQ-CNN's first steps
(``gallery.png``)."""

from __future__ import annotations

import math
from pathlib import Path

POLICIES = ("gqcnn", "logistic", "random", "oracle")
#: Policies run only when asked for: the volumetric network (a volumetric model folder) and
#: the dense policy (an angular GQ-CNN).
EXTRA_POLICIES = ("volumetric", "dense")
#: Candidates the physical oracle tries per step at most.
ORACLE_TRIES = 64
NAMES = {"gqcnn": "gqcnn (CEM)", "logistic": "logistic", "random": "random",
         "oracle": "physical oracle", "volumetric": "volumetric",
         "dense": "dense (FC-GQ-CNN)"}
#: The heights above the table the gallery's grey scale spans (m).
HEIGHTS = 0.12
ENDED = {"cleared": "clear", "no grasp": "none"}
#: The quality thresholds of the report's threshold table.
THRESHOLDS = (0.5, 0.6, 0.7, 0.8, 0.9, 0.95)


def rates(rounds: list) -> dict:
    """GSR (successes / attempts) and DR (removed / placed), pooled over ``rounds``
    (:class:`gqcnn.clutter.RoundResult`)."""
    attempts = sum(r.attempts for r in rounds)
    successes = sum(r.successes for r in rounds)
    placed = sum(r.placed for r in rounds)
    return {"rounds": len(rounds), "attempts": attempts, "successes": successes,
            "placed": placed, "lost": sum(r.lost for r in rounds),
            "gsr": successes / attempts if attempts else float("nan"),
            "dr": successes / placed if placed else float("nan")}


def threshold_rates(rounds_table: list[dict], min_q: float) -> dict:
    """GSR and DR of the same rounds had the policy refused grasps scored below ``min_q``: each
    round stops at its first attempt with ``q < min_q`` (everything before it is what happened;
    valid for thresholds at or above the run's own). Rows of ``rounds_table`` as
    :meth:`gqcnn.clutter.RoundResult.row`, every step with its q."""
    attempts = successes = placed = 0
    for row in rounds_table:
        placed += row["placed"]
        for step in row["steps"]:
            if step["q"] < min_q:
                break
            attempts += 1
            successes += int(step["held"])
    return {"min_q": min_q, "attempts": attempts, "successes": successes, "placed": placed,
            "gsr": successes / attempts if attempts else float("nan"),
            "dr": successes / placed if placed else float("nan")}


def scored_policies(report: dict) -> list[str]:
    """The report's policies whose every step carries a q (the scoring ones)."""
    return [n for n, p in report["policies"].items()
            if all(s.get("q") is not None for r in p["rounds_table"] for s in r["steps"])
            and any(r["steps"] for r in p["rounds_table"])]


def with_intervals(report: dict) -> dict:
    """The report with ``gsr_ci95`` and ``dr_ci95`` (95 % Wilson) on every policy."""
    from dexgen.common.stats import wilson_interval

    for p in report["policies"].values():
        p["gsr_ci95"] = list(wilson_interval(p["successes"], p["attempts"]))
        p["dr_ci95"] = list(wilson_interval(p["successes"], p["placed"]))
    return report


def _pct(v: float) -> str:
    return "–" if v != v else f"{v:.1%}"


def markdown(report: dict) -> str:
    """report.md of a :func:`gqcnn.clutter_run.run_clutter` report (with intervals)."""
    scene, pol = report["scene"], report["policies"]
    lines = [f"# Clutter removal: {report['rounds']} rounds of {scene['kind']} heaps of "
             f"{scene['objects']} objects\n\n",
             f"Model `{report['model']}`, objects `{report['meshes']}`, seed {report['seed']}, "
             f"{report['workers']} worker(s), {report['seconds'] / 60:.1f} min. GSR = "
             "successful grasps / attempts; DR = objects removed by grasps / objects placed "
             "(95 % Wilson intervals); a grasp succeeds when it holds in MuJoCo with nothing "
             "touched on the way in; a round ends when the heap is clear, no grasp is found, or "
             f"after {report['max_failures']} failures in a row. The physical oracle tries up "
             f"to {report['oracle_tries']} of the image sampler's candidates in a copy of the "
             "simulation and takes the first that holds.\n\n",
             "| policy | GSR (95 % CI) | DR (95 % CI) | attempts | objects placed | lost | "
             "plan s (median) |\n", "|---|---|---|---|---|---|---|\n"]
    for name, p in pol.items():
        g, d = p["gsr_ci95"], p["dr_ci95"]
        t = p["plan_seconds_median"]
        lines.append(f"| {NAMES.get(name, name)} | {_pct(p['gsr'])} ({g[0]:.1%}–{g[1]:.1%}) | "
                     f"{_pct(p['dr'])} ({d[0]:.1%}–{d[1]:.1%}) | {p['attempts']} | "
                     f"{p['placed']} | {p['lost']} | {'–' if t is None else f'{t:.2f}'} |\n")
    oracle = pol.get("oracle")
    for name, label in (("gqcnn", "GQ-CNN"), ("dense", "Dense"), ("volumetric", "Volumetric")):
        if oracle and name in pol and oracle["successes"]:
            gq = pol[name]
            lines.append(f"\n{label} / physical oracle: GSR {gq['gsr'] / oracle['gsr']:.2f}, DR "
                         f"{gq['dr'] / oracle['dr']:.2f}.\n")
    scored = scored_policies(report)
    taus = [t for t in THRESHOLDS if t >= report.get("min_q", 0.0)]
    if scored and taus:
        lines += [f"\nHad the scoring policies refused grasps with q below a threshold (each "
                  f"round stopped at its first such attempt; run at min_q "
                  f"{report.get('min_q', 0.0):g}):\n\n| policy | " + " | ".join(
                      f"q ≥ {t:g}: GSR / DR" for t in taus) + " |\n",
                  "|---|" + "---|" * len(taus) + "\n"]
        for name in scored:
            cells = [threshold_rates(pol[name]["rounds_table"], t) for t in taus]
            lines.append(f"| {NAMES.get(name, name)} | " + " | ".join(
                f"{_pct(c['gsr'])} / {_pct(c['dr'])}" for c in cells) + " |\n")
    kinds = list(next(iter(pol.values()))["outcomes"]) if pol else []
    lines += ["\nHow the attempts ended:\n\n| policy | " + " | ".join(kinds) + " |\n",
              "|---|" + "---|" * len(kinds) + "\n"]
    for name, p in pol.items():
        lines.append(f"| {NAMES.get(name, name)} | " + " | ".join(
            str(p["outcomes"][k]) for k in kinds) + " |\n")
    lines += ["\n![GSR and DR](rates.png)\n\n"
              + ("![GSR and DR by threshold](thresholds.png)\n\n" if scored else "")
              + "![The GQ-CNN's first steps](gallery.png)\n\n",
              "## Rounds\n\nPer policy: successes / attempts, how the round ended (clear, none "
              "= no grasp found, 2 fail = failures in a row), objects lost.\n\n",
              "| round | placed | " + " | ".join(NAMES.get(n, n) for n in pol) + " |\n",
              "|---|---|" + "---|" * len(pol) + "\n"]
    tables = [p["rounds_table"] for p in pol.values()]
    for r, rows in enumerate(zip(*tables)):
        cells = []
        for row in rows:
            ended = ENDED.get(row["ended"], row["ended"].replace(" failures in a row", " fail"))
            lost = f", {row['lost']} lost" if row["lost"] else ""
            cells.append(f"{row['successes']}/{row['attempts']} {ended}{lost}")
        lines.append(f"| {r} | {rows[0]['placed']} | " + " | ".join(cells) + " |\n")
    return "".join(lines)


def _threshold_plot(out: Path, report: dict, plt) -> None:
    """``thresholds.png``: DR against GSR of each scoring policy as its threshold rises from the
    run's own, the physical oracle's point beside (when run)."""
    import numpy as np

    scored = scored_policies(report)
    if not scored:
        return
    pol = report["policies"]
    taus = np.linspace(report.get("min_q", 0.0), 1.0, 41)
    fig, ax = plt.subplots(figsize=(5.5, 4.5), constrained_layout=True)
    for name in scored:
        pts = [threshold_rates(pol[name]["rounds_table"], float(t)) for t in taus]
        ax.plot([p["gsr"] for p in pts], [p["dr"] for p in pts], marker=".",
                label=NAMES.get(name, name))
        for t in (float(taus[0]), *THRESHOLDS):
            if t >= taus[0]:
                p = threshold_rates(pol[name]["rounds_table"], t)
                ax.annotate(f"{t:g}", (p["gsr"], p["dr"]), fontsize=7)
    if "oracle" in pol:
        ax.plot([pol["oracle"]["gsr"]], [pol["oracle"]["dr"]], "k*", ms=10,
                label=NAMES["oracle"])
    ax.set_xlabel("GSR")
    ax.set_ylabel("DR")
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("refusing grasps below a q threshold (labels: the threshold)", fontsize=9)
    fig.savefig(out / "thresholds.png", dpi=100)
    plt.close(fig)


def save_plots(out: Path, report: dict, gallery: list[dict]) -> None:
    """``rates.png`` (GSR and DR per policy), ``thresholds.png`` (:func:`_threshold_plot`) and
    ``gallery.png`` (the steps in ``gallery``:
    the depth image with the grasp's jaws drawn, green when it held)."""
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dexgen.hardware.camera import Intrinsics

    pol = report["policies"]
    names = list(pol)
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    x = np.arange(len(names))
    for j, (key, label) in enumerate((("gsr", "GSR"), ("dr", "DR"))):
        v = np.array([pol[n][key] for n in names], dtype=float)
        ci = np.array([pol[n][f"{key}_ci95"] for n in names], dtype=float)
        err = np.clip(np.stack([v - ci[:, 0], ci[:, 1] - v]), 0, None)
        ax.bar(x + (j - 0.5) * 0.4, np.nan_to_num(v), 0.4, yerr=np.nan_to_num(err), capsize=4,
               label=label)
    ax.set_xticks(x, [NAMES.get(n, n) for n in names], fontsize=8)
    ax.set_ylim(0, 1)
    ax.set_ylabel("rate (95 % CI)")
    ax.legend(fontsize=8)
    scene = report["scene"]
    ax.set_title(f"{report['rounds']} rounds, {scene['kind']} heaps of {scene['objects']}")
    fig.savefig(out / "rates.png", dpi=100)
    plt.close(fig)
    _threshold_plot(out, report, plt)
    if not gallery:
        return
    intr = Intrinsics(**report["camera"])
    X_CW = np.linalg.inv(np.asarray(report["X_WC"]))
    half = report["opening"] / 2
    w = scene["workspace"] / 2
    corners = intr.project((np.array([[-w, -w, 0, 1], [w, w, 0, 1]]) @ X_CW.T)[:, :3])
    (u0, v0), (u1, v1) = corners.min(axis=0), corners.max(axis=0)
    cols = 4
    rows = math.ceil(len(gallery) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), constrained_layout=True)
    for ax, step in zip(np.atleast_1d(axes).ravel(), gallery):
        depth = step["depth"]
        valid = depth > 0
        table = float(np.percentile(depth[valid], 99)) if valid.any() else 1.0
        ax.imshow(np.where(valid, depth, np.nan), cmap="gray_r", vmin=table - HEIGHTS,
                  vmax=table + 0.005)
        X_CG = X_CW @ step["X_WG"]
        c, a = X_CG[:3, 3], X_CG[:3, 0]
        (ua, va), (ub, vb) = intr.project(np.stack([c - half * a, c + half * a]))
        ax.plot([ua, ub], [va, vb], color="lime" if step["held"] else "red", lw=2)
        ax.set_xlim(u0, u1)
        ax.set_ylim(v1, v0)
        ax.set_title(f"round {step['round']}, step {step['step']}: object {step['object']}, "
                     f"{'holds' if step['held'] else 'fails'}", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in np.atleast_1d(axes).ravel()[len(gallery):]:
        ax.axis("off")
    fig.savefig(out / "gallery.png", dpi=80)
    plt.close(fig)
