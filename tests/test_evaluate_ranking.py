"""The ranking gauge's fast bootstrap: each resample's pooled AUC and average precision are
sklearn's on the resample's concatenated candidates."""

import math

import numpy as np
import pytest
from sklearn.metrics import average_precision_score, roc_auc_score

from gqcnn.ranking import BOOTSTRAP, _auc, _pooled_curves, score_metrics


def _images(rng, n, ties):
    out = []
    for _ in range(n):
        m = 0 if rng.random() < 0.1 else int(rng.integers(1, 9))
        s = rng.random(m)
        out.append((rng.random(m) < 0.45, np.round(s, 1) if ties else s))
    return out


@pytest.mark.parametrize("ties", [False, True])
def test_each_resample_is_sklearns_figure(ties):
    rng = np.random.default_rng(4)
    images = _images(rng, 25, ties)
    y = np.concatenate([a for a, _ in images])
    s = np.concatenate([b for _, b in images])
    image = np.repeat(np.arange(len(images)), [len(a) for a, _ in images])
    picks = rng.integers(len(images), size=(40, len(images)))
    picks[0] = 0  # a resample of one image only: one outcome or none, no figure
    auc, ap = _pooled_curves(y, s, image, picks)
    for b, pick in enumerate(picks):
        yb = np.concatenate([images[i][0] for i in pick])
        sb = np.concatenate([images[i][1] for i in pick])
        if 0 < yb.sum() < len(yb):
            assert auc[b] == pytest.approx(roc_auc_score(yb, sb), abs=1e-12)
            assert ap[b] == pytest.approx(average_precision_score(yb, sb), abs=1e-12)
            assert _auc(yb, sb) == pytest.approx(roc_auc_score(yb, sb), abs=1e-12)
        else:
            assert math.isnan(auc[b]) and math.isnan(ap[b]) and math.isnan(_auc(yb, sb))


def test_the_intervals_are_the_slow_bootstraps():
    """The pooled figures' intervals: the percentiles of sklearn's figures over the same
    resamples (the AUC's drawn first, then the average precision's)."""
    rng = np.random.default_rng(9)
    images = _images(rng, 12, True)
    m = score_metrics([a for a, _ in images], [b for _, b in images], seed=5)
    draw = np.random.default_rng(5)
    for key, metric in (("roc_auc_ci95", roc_auc_score),
                        ("average_precision_ci95", average_precision_score)):
        vals = []
        for _ in range(BOOTSTRAP):
            pick = draw.integers(len(images), size=len(images))
            yb = np.concatenate([images[i][0] for i in pick])
            sb = np.concatenate([images[i][1] for i in pick])
            if 0 < yb.sum() < len(yb):
                vals.append(metric(yb, sb))
        assert m[key] == pytest.approx(list(np.percentile(vals, [2.5, 97.5])), abs=1e-12)
