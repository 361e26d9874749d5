"""The closed-form two-soft-contact epsilon agrees with the qhull reference."""

from __future__ import annotations

import numpy as np
import pytest

from dexgen.mechanics import soft_pair
from dexgen.mechanics.contacts import ContactModel, primitive_wrenches
from dexgen.mechanics.hull import epsilon_reference
from dexgen.mechanics.soft_pair import epsilon_soft_pair, epsilon_soft_pair_parallel

RTOL, ATOL = 1e-7, 1e-12


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _wrenches(points, normals, mu, m, gamma, origin, scaling=1 / 0.03) -> np.ndarray:
    model = ContactModel(kind="soft", num_cone_faces=m, torsion=gamma)
    return primitive_wrenches(
        points, normals, mu, model, torque_origin=origin, torque_scaling=scaling
    )


def _near_antipodal(rng, n, m, gamma, noise=None, exact=False):
    """(n, 2, 2m, 6) grasps on either side of an object centre, ~3 cm radius."""
    centre = rng.uniform(-0.05, 0.05, size=(n, 3))
    axis = _unit(rng.normal(size=(n, 3)))
    r = rng.uniform(0.02, 0.04, size=(n, 1, 1))
    points = centre[:, None] + np.stack([axis, -axis], 1) * r
    normals = np.stack([-axis, axis], 1)
    if not exact:
        if noise is None:
            noise = rng.uniform(0.02, 0.5, size=(n, 1, 1))
        points = points + rng.normal(scale=0.004, size=(n, 2, 3))
        normals = _unit(normals + noise * rng.normal(size=(n, 2, 3)))
    mu = rng.uniform(0.2, 1.0, size=n)
    return _wrenches(points, normals, mu, m, gamma, centre)


def _random(rng, n, m, gamma):
    """Random contacts and normals: mostly not force closure."""
    centre = rng.uniform(-0.05, 0.05, size=(n, 3))
    points = centre[:, None] + rng.normal(scale=0.03, size=(n, 2, 3))
    normals = _unit(rng.normal(size=(n, 2, 3)))
    return _wrenches(points, normals, rng.uniform(0.1, 1.0, size=n), m, gamma, centre)


def _reference(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    out = [epsilon_reference(g, power="sum") for g in w]
    return np.array([e for e, _ in out]), np.array([c for _, c in out])


def _check(w: np.ndarray, atol: float = ATOL) -> np.ndarray:
    """Assert agreement with the reference; returns ``fast``."""
    eps, closure, fast = epsilon_soft_pair(w)
    ref_eps, ref_closure = _reference(w)
    assert eps.shape == closure.shape == fast.shape == (len(w),)
    assert eps.dtype == np.float64 and closure.dtype == bool and fast.dtype == bool
    np.testing.assert_array_equal(closure, ref_closure)
    np.testing.assert_allclose(eps, ref_eps, rtol=RTOL, atol=atol)
    return fast


def _torsion_bound(w: np.ndarray) -> float:
    """The error bound PARALLEL_TOL |tau| of nearly opposite normals (|tau| <= max |w|)."""
    return soft_pair.PARALLEL_TOL * float(np.abs(w).max())


def test_matches_reference_on_mixed_grasps():
    rng = np.random.default_rng(20240611)
    ms = rng.choice([4, 6, 8], size=1020)
    kinds = rng.choice(["near", "tiny", "random", "antipodal", "no-torsion"], size=1020,
                       p=[0.6, 0.1, 0.16, 0.07, 0.07])  # fmt: skip
    total, closed = 0, 0
    for m in (4, 6, 8):
        for kind in ("near", "tiny", "random", "antipodal", "no-torsion"):
            n = int(np.sum((ms == m) & (kinds == kind)))
            gamma = float(rng.uniform(0.001, 0.02))
            if kind == "near":
                w = _near_antipodal(rng, n, m, gamma)
            elif kind == "tiny":  # nearly antipodal: normals off by 1e-9 .. 1e-3
                w = _near_antipodal(rng, n, m, gamma, noise=10 ** rng.uniform(-9, -3, (n, 1, 1)))
            elif kind == "random":
                w = _random(rng, n, m, gamma)
            elif kind == "antipodal":
                w = _near_antipodal(rng, n, m, gamma, exact=True)
            else:
                w = _near_antipodal(rng, n, m, 0.0)
            fast = _check(w, atol=_torsion_bound(w) if kind == "tiny" else ATOL)
            if kind == "antipodal":
                assert fast.all()  # opposite normals: the prism-over-Q path
            if kind == "no-torsion":
                assert not fast.any()  # degenerate: qhull reference
            total += n
            closed += int(_reference(w)[1].sum())
    assert total >= 1000
    assert 0.2 < closed / total < 0.9  # a real mix of closed and open grasps


def test_nearly_opposite_normals_take_the_parallel_path():
    """Pairs on two parallel faces, opposite only to rounding (1e-9 .. 1e-7: what the image
    sampler's pairs give): no qhull, and within PARALLEL_TOL |tau| of it."""
    rng = np.random.default_rng(17)
    for m in (4, 8):
        axis = _unit(rng.normal(size=(40, 3)))
        off = _unit(np.cross(axis, rng.normal(size=(40, 3))))
        tilt = 10 ** rng.uniform(-9, -7, (40, 1))
        points = np.zeros((40, 2, 3))  # torques about the contacts' own midpoint
        points[:, 0], points[:, 1] = -0.03 * axis, 0.03 * axis
        normals = np.stack([axis, _unit(-axis + tilt * off)], 1)
        w = _wrenches(points, normals, 0.5, m, 0.005, np.zeros((40, 3)))
        fast = _check(w, atol=_torsion_bound(w))
        assert fast.all()
        assert soft_pair._fast_block(w)[2].sum() < len(w)  # the general path cannot


def test_fast_path_on_generic_grasps():
    rng = np.random.default_rng(7)
    for m in (4, 6, 8):
        w = _near_antipodal(rng, 2000, m, 0.005)
        assert epsilon_soft_pair(w)[2].mean() > 0.9
        _check(w[:40])


def test_generic_affine_prisms():
    """Random affine images of the prism: the flats meet in a point (not the physical skew case)."""
    rng = np.random.default_rng(3)
    m = 6
    t = 2 * np.pi * np.arange(m) / m
    ring = np.stack([np.cos(t), np.sin(t)], 1)
    prism = np.concatenate([np.c_[ring, np.ones(m)], np.c_[ring, -np.ones(m)]])  # (2m, 3)
    centres = rng.normal(scale=0.3, size=(200, 2, 6))
    dirs = rng.normal(size=(200, 2, 6, 3))
    w = centres[:, :, None] + np.einsum("bixk,jk->bijx", dirs, prism)
    fast = _check(w)
    assert fast.mean() > 0.9


def test_other_torque_scaling_and_friction():
    rng = np.random.default_rng(11)
    n = 60
    centre = np.zeros((n, 3))
    axis = _unit(rng.normal(size=(n, 3)))
    points = np.stack([axis, -axis], 1) * 0.05 + rng.normal(scale=0.01, size=(n, 2, 3))
    normals = _unit(np.stack([-axis, axis], 1) + 0.3 * rng.normal(size=(n, 2, 3)))
    for mu, gamma, scaling in ((0.05, 0.001, 1.0), (1.5, 0.05, 10.0), (0.5, 1e-5, 1 / 0.03)):
        _check(_wrenches(points, normals, mu, 6, gamma, centre, scaling))


def test_degenerate_inputs():
    rng = np.random.default_rng(5)
    w = _near_antipodal(rng, 6, 8, 0.005)
    w[1, 0, 3, 2] = np.nan
    w[2, 1, 0, 4] = np.inf
    eps, closure, fast = epsilon_soft_pair(w)
    assert not fast[1] and not fast[2] and fast[[0, 3, 4, 5]].all()
    assert eps[1] == eps[2] == 0.0 and not closure[1] and not closure[2]
    model = ContactModel(kind="soft", num_cone_faces=8, torsion=0.005)
    p = rng.normal(scale=0.03, size=(5, 2, 3))
    w_no_friction = primitive_wrenches(p, _unit(-p), 0.0, model, torque_scaling=1 / 0.03)
    assert not _check(w_no_friction).any()
    assert not _check(_random(rng, 5, 2, 0.005)).any()  # m = 2: no prism
    eps, closure, fast = epsilon_soft_pair(np.zeros((0, 2, 16, 6)))
    assert eps.shape == closure.shape == fast.shape == (0,)
    with pytest.raises(ValueError):
        epsilon_soft_pair(np.zeros((3, 16, 6)))


@pytest.mark.parametrize("start_method", [None, "spawn"])
def test_parallel_matches_serial(monkeypatch, start_method):
    rng = np.random.default_rng(9)
    w = np.concatenate(
        [_near_antipodal(rng, 1200, 8, 0.005), _near_antipodal(rng, 10, 8, 0.005, exact=True)]
    )
    monkeypatch.setattr(soft_pair, "CHUNK", 400)
    serial = epsilon_soft_pair(w)
    parallel = epsilon_soft_pair_parallel(w, workers=2, start_method=start_method)
    for a, b in zip(serial, parallel, strict=True):
        np.testing.assert_array_equal(a, b)
    assert serial[2][-10:].all()  # exactly antipodal: the opposite-normals path


def test_opposite_normals_take_the_prism_path_and_match_reference():
    """Parallel faces (n2 = -n1), tilted axes and exactly antipodal pairs: exact and fast."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(11)
    b = 300
    n1 = Rotation.random(b, random_state=2).apply([1.0, 0.0, 0.0])
    ctr = rng.normal(0, 0.01, (b, 3))
    off = rng.normal(0, 0.01, (b, 3))
    off[:100] = 0.0  # exactly antipodal
    p = np.stack([ctr - 0.02 * n1 + 0.5 * off, ctr + 0.02 * n1 - 0.5 * off], axis=1)
    n = np.stack([n1, -n1], axis=1)
    mu = rng.uniform(0.1, 1.0, b)
    for scaling in (1.0, 30.0):
        w = primitive_wrenches(p, n, mu, ContactModel("soft", 8, torsion=0.0033),
                               torque_scaling=scaling)
        eps, fc, fast = epsilon_soft_pair(w)
        assert fast.all()
        ref = np.array([epsilon_reference(x) for x in w])
        np.testing.assert_allclose(eps, ref[:, 0], rtol=1e-7, atol=1e-12)
        assert np.array_equal(fc, ref[:, 1].astype(bool))
        assert 0.3 < fc.mean() < 1.0
