"""The network's scores as the policy takes them: the bf16 inference copy against the model, and
the mean over a crop's mirror images (``PolicyConfig.symmetric_views``). The networks are untrained
and seeded."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gqcnn.model import GraspQualityModel, Normalization, build_model
from gqcnn.policy import PolicyConfig, inference_model, symmetric_scores


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return GraspQualityModel(build_model("small"), "small", Normalization(0.6, 0.02, 0.6, 0.02))


@pytest.mark.parametrize("variant", ["paper", "small"])
def test_inference_model_predicts_like_the_model(variant):
    torch.manual_seed(0)
    gq = GraspQualityModel(build_model(variant), variant, Normalization(0.6, 0.02, 0.6, 0.02))
    rng = np.random.default_rng(0)
    crops = (0.6 + 0.03 * rng.random((16, 32, 32, 1))).astype(np.float32)
    z = rng.uniform(0.55, 0.7, 16).astype(np.float32)
    assert inference_model(gq, bf16=False) is gq
    fast = inference_model(gq, bf16=True)
    assert fast.bf16 and next(fast.model.parameters()).dtype == torch.bfloat16
    gq.bf16 = True  # autocast, the weights cast on every call
    np.testing.assert_allclose(fast.predict(crops, z), gq.predict(crops, z), atol=1e-4)
    assert next(gq.model.parameters()).dtype == torch.float32  # the model is left alone


def test_symmetric_scores_average_the_mirror_images(model):
    rng = np.random.default_rng(1)
    crops = (0.6 + 0.03 * rng.random((8, 32, 32, 1))).astype(np.float32)
    z = rng.uniform(0.55, 0.7, 8).astype(np.float32)
    turned = np.ascontiguousarray(crops[:, ::-1, ::-1])
    mirrored = np.ascontiguousarray(crops[:, :, ::-1])
    np.testing.assert_array_equal(symmetric_scores(model, crops, z, 1), model.predict(crops, z))
    two = symmetric_scores(model, crops, z, 2)
    np.testing.assert_allclose(two, (model.predict(crops, z) + model.predict(turned, z)) / 2,
                               atol=1e-6)
    # The untrained network is not symmetric, the averages are: a turned (or, with 4 views, a
    # mirrored) crop scores the same.
    assert np.abs(model.predict(turned, z) - model.predict(crops, z)).max() > 1e-4
    np.testing.assert_allclose(symmetric_scores(model, turned, z, 2), two, atol=1e-6)
    four = symmetric_scores(model, crops, z, 4)
    np.testing.assert_allclose(symmetric_scores(model, mirrored, z, 4), four, atol=1e-6)
    with pytest.raises(ValueError, match="symmetric_views"):
        PolicyConfig(symmetric_views=3)
