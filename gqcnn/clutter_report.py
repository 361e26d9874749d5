"""The clutter-removal report: GSR and DR per policy with Wilson intervals, the rounds one by
one, a bar chart (``rates.png``) and a gallery of the GQ-CNN's first steps (``gallery.png``)."""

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
    kinds = list(next(iter(pol.values()))["outcomes"]) if pol else []
    lines += ["\nHow the attempts ended:\n\n| policy | " + " | ".join(kinds) + " |\n",
              "|---|" + "---|" * len(kinds) + "\n"]
    for name, p in pol.items():
        lines.append(f"| {NAMES.get(name, name)} | " + " | ".join(
            str(p["outcomes"][k]) for k in kinds) + " |\n")
    lines += ["\n![GSR and DR](rates.png)\n\n![The GQ-CNN's first steps](gallery.png)\n\n",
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


def save_plots(out: Path, report: dict, gallery: list[dict]) -> None:
    """``rates.png`` (GSR and DR per policy) and ``gallery.png`` (the steps in ``gallery``:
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
