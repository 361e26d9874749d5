"""How well a score ranks the sampled candidates of each image: the gauge of the policy.

For every evaluation trial the image sampler's first round of candidates is scored by each
policy score (the GQ-CNN, the logistic baseline) and judged by the ground truth. From the
per-image arrays (success (n,) bool, score (n,)) :func:`ranking_metrics` gives, per score:

* ``roc_auc`` and ``average_precision`` over all candidates of all images pooled;
* ``mean_image_auc``: the ROC AUC within each image that has both outcomes, averaged (how well
  the score picks among the candidates one image offers, which is what a planner needs);
* ``top1_success``: the share of images whose best-scored candidate succeeds (images without
  candidates count as failures), beside ``random`` (the expected success of a uniformly drawn
  candidate, the mean success rate per image) and ``oracle`` (an image with any successful
  candidate), and ``top1_of_oracle`` = top1 / oracle.

Intervals: Wilson for the rates, a seeded bootstrap (1,000 resamples, 2.5 and 97.5 percentiles)
over images for the pooled AUC and AP, and over the per-image AUCs for their mean. The pooled
figures' resamples are computed from one sort of all candidates, a picked image's candidates
weighted by how often it was picked: each is sklearn's figure on the resample's concatenated
candidates, ~20x faster (the evaluation's 50,000 candidates took over a minute).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import rankdata
from sklearn.metrics import average_precision_score, roc_auc_score

from dexgen.common.stats import wilson_interval

__all__ = ["paired_image_auc", "ranking_markdown", "ranking_metrics", "score_metrics",
           "wilson_interval"]


def _auc(y: np.ndarray, s: np.ndarray) -> float:
    """ROC AUC of outcomes y (n,) bool and scores s (n,), ties counted half (sklearn's value,
    from the Mann-Whitney statistic: equal AUCs are equal floats)."""
    y = np.asarray(y, bool)
    pos = int(y.sum())
    neg = len(y) - pos
    if not (pos and neg):
        return float("nan")
    return float((rankdata(s)[y].sum() - pos * (pos + 1) / 2) / (pos * neg))


def _auc_sklearn(y: np.ndarray, s: np.ndarray) -> float:
    return float(roc_auc_score(y, s)) if 0 < y.sum() < len(y) else float("nan")


def _ap(y: np.ndarray, s: np.ndarray) -> float:
    return float(average_precision_score(y, s)) if 0 < y.sum() < len(y) else float("nan")


def _pooled(images: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    ys = [y for y, _ in images if len(y)]
    ss = [s for y, s in images if len(y)]
    if not ys:
        return np.zeros(0, bool), np.zeros(0)
    return np.concatenate(ys).astype(bool), np.concatenate(ss).astype(np.float64)


def _mean_image_auc(images: list[tuple[np.ndarray, np.ndarray]]) -> tuple[float, int]:
    aucs = [_auc(y, s) for y, s in images if len(y) and 0 < np.sum(y) < len(y)]
    return (float(np.mean(aucs)) if aucs else float("nan")), len(aucs)


#: Bootstrap resamples of every interval.
BOOTSTRAP = 1000


def _bootstrap(images, stat, rng: np.random.Generator, n: int = BOOTSTRAP) -> list[float]:
    """95 % percentile interval of ``stat(images)`` over resamples of the images."""
    if len(images) < 2:
        return [float("nan"), float("nan")]
    vals = []
    for _ in range(n):
        pick = rng.integers(len(images), size=len(images))
        v = stat([images[i] for i in pick])
        if math.isfinite(v):
            vals.append(v)
    if not vals:
        return [float("nan"), float("nan")]
    lo, hi = np.percentile(vals, [2.5, 97.5])
    return [float(lo), float(hi)]


def _pooled_curves(y: np.ndarray, s: np.ndarray, image: np.ndarray, picks: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The pooled ROC AUC and average precision of each bootstrap resample of the images: the
    candidates' outcomes y (N,) bool, scores s (N,) and images ``image`` (N,) int, the resamples'
    image picks (B, n_images). A picked image's candidates count as often as it was picked,
    which is what sklearn gives the resample's concatenated candidates; NaN where a resample
    lacks either outcome. (B,) each."""
    order = np.argsort(-s, kind="stable")
    y, image = y[order], image[order]
    ends = np.r_[np.flatnonzero(np.diff(s[order])), len(s) - 1]  # the distinct thresholds
    auc, ap = np.full(len(picks), np.nan), np.full(len(picks), np.nan)
    batch = max(1, 4_000_000 // max(len(s), 1))
    n_images = picks.shape[1]
    for b0 in range(0, len(picks), batch):
        w = np.stack([np.bincount(p, minlength=n_images) for p in picks[b0:b0 + batch]]
                     ).astype(np.float64)[:, image]  # (b, N): each candidate's multiplicity
        tps = np.cumsum(w * y, axis=1)[:, ends]
        fps = np.cumsum(w * ~y, axis=1)[:, ends]
        pos, neg = tps[:, -1:], fps[:, -1:]
        ok = (pos[:, 0] > 0) & (neg[:, 0] > 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            tpr = np.c_[np.zeros(len(w)), tps / pos]
            fpr = np.c_[np.zeros(len(w)), fps / neg]
            precision = np.where(tps + fps > 0, tps / np.maximum(tps + fps, 1e-300), 0.0)
        area = np.sum(np.diff(fpr, axis=1) * (tpr[:, 1:] + tpr[:, :-1]) / 2, axis=1)
        prec = np.sum(np.diff(tpr, axis=1) * precision, axis=1)
        auc[b0:b0 + batch] = np.where(ok, area, np.nan)
        ap[b0:b0 + batch] = np.where(ok, prec, np.nan)
    return auc, ap


def _interval(values: np.ndarray) -> list[float]:
    """95 % percentile interval of the finite values (NaN, NaN when there are none)."""
    v = values[np.isfinite(values)]
    if not len(v):
        return [float("nan"), float("nan")]
    lo, hi = np.percentile(v, [2.5, 97.5])
    return [float(lo), float(hi)]


def score_metrics(success: list[np.ndarray], scores: list[np.ndarray],
                  seed: int = 0) -> dict:
    """Ranking metrics of one score: per image ``success`` (n_i,) bool and ``scores`` (n_i,)."""
    images = [(np.asarray(y, bool), np.asarray(s, np.float64)) for y, s in zip(success, scores)]
    rng = np.random.default_rng(seed)
    y, s = _pooled(images)
    mean_auc, counted = _mean_image_auc(images)
    # Per-image AUCs once: their bootstrap is a resampling of these values.
    per_image = np.array([_auc(yi, si) for yi, si in images if len(yi) and 0 < yi.sum() < len(yi)])
    top1 = sum(bool(yi[int(np.argmax(si))]) for yi, si in images if len(yi))
    n = len(images)
    # The pooled figures' bootstraps (the AUC's resamples drawn first, then the AP's), computed
    # from one sort of the candidates
    pooled_ci = [[float("nan")] * 2] * 2
    if n >= 2:
        image = np.repeat(np.arange(n), [len(yi) for yi, _ in images])
        for j in range(2):
            picks = np.stack([rng.integers(n, size=n) for _ in range(BOOTSTRAP)])
            pooled_ci[j] = _interval(_pooled_curves(y, s, image, picks)[j])
    return {
        "roc_auc": _auc(y, s),
        "roc_auc_ci95": pooled_ci[0],
        "average_precision": _ap(y, s),
        "average_precision_ci95": pooled_ci[1],
        "mean_image_auc": mean_auc,
        "mean_image_auc_ci95": _bootstrap(list(per_image), lambda v: float(np.mean(v)), rng),
        "images_with_both_outcomes": counted,
        "top1_success": top1 / n if n else float("nan"),
        "top1_ci95": list(wilson_interval(top1, n)),
        "top1_successes": top1,
    }


def paired_image_auc(success: list[np.ndarray], scores_a: list[np.ndarray],
                     scores_b: list[np.ndarray], seed: int = 0, n: int = 2000) -> dict:
    """Two scores of the same candidates compared image by image: per image ``success``
    (n_i,) bool and each score (n_i,). Over the images with both outcomes, each score's mean
    within-image AUC, their difference b − a and its 95 % interval from a seeded bootstrap of
    the per-image differences (the images shared, so the interval is far tighter than the two
    scores' own intervals side by side), and the share of images where b ranks better."""
    both = [i for i, y in enumerate(success) if 0 < np.sum(y) < len(y)]
    # sklearn's AUC here: the shares of images where one score ranks better count the images
    # whose two AUCs differ by rounding alone as they always have
    a = np.array([_auc_sklearn(np.asarray(success[i], bool), np.asarray(scores_a[i]))
                  for i in both])
    b = np.array([_auc_sklearn(np.asarray(success[i], bool), np.asarray(scores_b[i]))
                  for i in both])
    d = b - a
    out = {"images_with_both_outcomes": len(both),
           "mean_image_auc_a": float(a.mean()) if len(a) else float("nan"),
           "mean_image_auc_b": float(b.mean()) if len(b) else float("nan"),
           "difference": float(d.mean()) if len(d) else float("nan"),
           "difference_ci95": [float("nan"), float("nan")],
           "b_better_share": float(np.mean(d > 0)) if len(d) else float("nan"),
           "a_better_share": float(np.mean(d < 0)) if len(d) else float("nan")}
    if len(d) >= 2:
        rng = np.random.default_rng(seed)
        means = d[rng.integers(len(d), size=(n, len(d)))].mean(axis=1)
        out["difference_ci95"] = [float(v) for v in np.percentile(means, [2.5, 97.5])]
    return out


def ranking_metrics(success: list[np.ndarray], scores: dict[str, list[np.ndarray]],
                    seed: int = 0) -> dict:
    """Per score name its :func:`score_metrics`, plus the random and oracle references of the
    same images (``success`` per image, (n_i,) bool; images may have no candidate)."""
    n = len(success)
    oracle = sum(bool(np.any(y)) for y in success)
    random = float(sum(float(np.mean(y)) for y in success if len(y)))
    out = {"images": n, "candidates": int(sum(len(y) for y in success)),
           "candidate_success_rate": (float(np.mean(np.concatenate(success)))
                                      if any(len(y) for y in success) else float("nan")),
           "random_top1_success": random / n if n else float("nan"),
           "oracle_top1_success": oracle / n if n else float("nan"),
           "oracle_ci95": list(wilson_interval(oracle, n)), "scores": {}}
    for name, s in scores.items():
        m = score_metrics(success, s, seed)
        m["top1_of_oracle"] = m["top1_successes"] / oracle if oracle else float("nan")
        out["scores"][name] = m
    return out


def ranking_markdown(r: dict, caption: str = "") -> list[str]:
    """The report's ranking table (lines of Markdown) of :func:`ranking_metrics`' result, its
    paragraph opened by ``caption``."""

    def ci(v: list[float], pct: bool = False) -> str:
        return "—" if not all(map(math.isfinite, v)) else (
            f"{v[0]:.1%}–{v[1]:.1%}" if pct else f"{v[0]:.3f}–{v[1]:.3f}")

    lines = [f"{caption + ' ' if caption else ''}Ranking of the sampler's first-round "
             f"candidates ({r['candidates']} in "
             f"{r['images']} images, {r['candidate_success_rate']:.1%} succeed): random top-1 "
             f"{r['random_top1_success']:.1%}, oracle {r['oracle_top1_success']:.1%}.", "",
             "| score | ROC AUC (95 % CI) | average precision | mean within-image AUC (95 % CI) "
             "| top-1 success (95 % CI) | of oracle |", "|---|---|---|---|---|---|"]
    for name, m in r["scores"].items():
        lines.append(f"| {name} | {m['roc_auc']:.3f} ({ci(m['roc_auc_ci95'])}) | "
                     f"{m['average_precision']:.3f} | {m['mean_image_auc']:.3f} "
                     f"({ci(m['mean_image_auc_ci95'])}) | {m['top1_success']:.1%} "
                     f"({ci(m['top1_ci95'], True)}) | {m['top1_of_oracle']:.2f} |")
    return lines
