"""The state sampler: marginals against their distributions, camera geometry, determinism."""

import math

import numpy as np
import pytest
from scipy import stats

from dexgen.meshes.intake import MeshEntry
from dexgen.scene.state import StateConfig, sample_state


def fake_entries():
    eye = np.repeat(np.eye(4)[None], 3, axis=0)
    return [MeshEntry(f"m{i}", f"m{i}.ply", "", "", "", 1.0, 1.0, (1, 1, 1), eye,
                      np.array([0.6, 0.3, 0.1])) for i in range(4)]


@pytest.fixture(scope="module")
def states():
    rng = np.random.default_rng(0)
    cfg = StateConfig()
    return [sample_state(rng, fake_entries(), cfg) for _ in range(4000)]


def test_marginals(states):
    mu = np.array([s.mu for s in states])
    assert mu.min() >= 0 and mu.max() <= 1
    assert mu.mean() == pytest.approx(0.5, abs=0.006) and mu.std() == pytest.approx(0.1, abs=0.005)
    xy = np.array([s.planar[:2] for s in states])
    theta = np.array([s.planar[2] for s in states])
    cam = np.array([s.camera for s in states])
    for sample, lo, hi in [(xy[:, 0], -0.1, 0.1), (xy[:, 1], -0.1, 0.1), (theta, 0, 2 * math.pi),
                           (cam[:, 0], 0.65, 0.75), (cam[:, 1], 0, 2 * math.pi),
                           (cam[:, 2], 0.05 * math.pi, 0.1 * math.pi)]:
        assert stats.kstest(sample, stats.uniform(lo, hi - lo).cdf).pvalue > 1e-3
    objs = np.bincount([s.object_index for s in states], minlength=4)
    assert stats.chisquare(objs).pvalue > 1e-3
    poses = np.bincount([s.pose_index for s in states], minlength=3)
    assert stats.chisquare(poses).pvalue > 1e-3  # uniform over kept poses by default


def test_pose_by_probability():
    rng = np.random.default_rng(1)
    cfg = StateConfig(pose_by_probability=True)
    poses = np.bincount([sample_state(rng, fake_entries(), cfg).pose_index for _ in range(3000)],
                        minlength=3)
    assert stats.chisquare(poses, 3000 * np.array([0.6, 0.3, 0.1])).pvalue > 1e-3


def test_camera_looks_at_table_origin(states):
    for s in states[:200]:
        X = s.X_WC
        eye, z = X[:3, 3], X[:3, 2]
        assert np.linalg.norm(eye) == pytest.approx(s.camera[0])
        assert np.allclose(z, -eye / np.linalg.norm(eye))
        assert np.allclose(X[:3, :3].T @ X[:3, :3], np.eye(3)) and np.linalg.det(X[:3, :3]) > 0
        polar = math.acos(eye[2] / np.linalg.norm(eye))
        assert polar == pytest.approx(s.camera[2])
        assert np.allclose(s.X_WO[:3, 3], [*s.planar[:2], 0.0])


def test_same_seed_same_state():
    a = sample_state(np.random.default_rng(5), fake_entries(), StateConfig())
    b = sample_state(np.random.default_rng(5), fake_entries(), StateConfig())
    assert a.describe() == b.describe() and np.array_equal(a.X_WC, b.X_WC)
