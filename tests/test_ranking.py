"""The ranking gauge against hand-computed cases."""

import math

import numpy as np
import pytest

from gqcnn.ranking import ranking_metrics, score_metrics, wilson_interval


def test_wilson_interval():
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-3) and hi == pytest.approx(0.5962, abs=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0


def test_ranking_metrics_by_hand():
    # Image A: the score orders its 3 candidates perfectly (the success first): AUC 1.
    # Image B: the score prefers the failure: AUC 0. Image C: all fail (no AUC), 2 candidates.
    # Image D: no candidate at all.
    success = [np.array([1, 0, 0], bool), np.array([0, 1], bool), np.array([0, 0], bool),
               np.zeros(0, bool)]
    q = [np.array([0.9, 0.5, 0.1]), np.array([0.8, 0.2]), np.array([0.3, 0.4]), np.zeros(0)]
    m = score_metrics(success, q)
    assert m["mean_image_auc"] == pytest.approx(0.5) and m["images_with_both_outcomes"] == 2
    # Pooled: positives {0.9, 0.2}, negatives {0.5, 0.1, 0.8, 0.3, 0.4}; pairs won by the
    # positive: 0.9 beats all 5, 0.2 beats only 0.1 -> (5 + 1) / 10.
    assert m["roc_auc"] == pytest.approx(0.6)
    # Average precision: ranked 0.9 (hit), 0.8, 0.5, 0.4, 0.3, 0.2 (hit), 0.1:
    # precision at the hits 1/1 and 2/6 -> (1 + 1/3) / 2.
    assert m["average_precision"] == pytest.approx((1 + 1 / 3) / 2)
    # Top-1: A's best succeeds, B's and C's fail, D has none: 1 of 4.
    assert m["top1_success"] == pytest.approx(0.25) and m["top1_successes"] == 1
    r = ranking_metrics(success, {"gqcnn": q, "perfect": [y.astype(float) for y in success]})
    assert r["oracle_top1_success"] == pytest.approx(0.5)  # A and B have a success
    assert r["random_top1_success"] == pytest.approx((1 / 3 + 1 / 2 + 0) / 4)
    assert r["scores"]["gqcnn"]["top1_of_oracle"] == pytest.approx(0.5)
    assert r["scores"]["perfect"]["top1_of_oracle"] == pytest.approx(1.0)
    assert r["scores"]["perfect"]["mean_image_auc"] == pytest.approx(1.0)
    lo, hi = m["roc_auc_ci95"]
    assert 0.0 <= lo <= hi <= 1.0
    assert r["candidates"] == 7 and r["candidate_success_rate"] == pytest.approx(2 / 7)


def test_ranking_metrics_without_both_outcomes_are_nan():
    m = score_metrics([np.array([0, 0], bool)], [np.array([0.1, 0.2])])
    assert math.isnan(m["roc_auc"]) and math.isnan(m["mean_image_auc"])
    assert m["top1_success"] == 0.0
