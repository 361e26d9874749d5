"""Property tests of the grasp-mechanics library: invariances, monotonicity, batch vs reference."""

import numpy as np
import pytest

from dexgen.mechanics.closure import antipodal_closure, force_closure, form_closure
from dexgen.mechanics.contacts import (
    ContactModel,
    friction_cone_edges,
    grasp_matrix,
    primitive_wrenches,
    tangent_basis,
)
from dexgen.mechanics.evaluate import evaluate_grasps, parse_grasps
from dexgen.mechanics.hull import (
    ball_in_hull_batch,
    convex_hull,
    epsilon_reference,
    facet_distances,
    hull_measures,
)
from dexgen.mechanics.measures import q_decoupled, q_mnf, q_tom

HARD = ContactModel("hard", 8)
SOFT = ContactModel("soft", 8, torsion=0.004)


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_contacts(rng, n, dim, spread=0.3):
    """n contacts on a unit circle/sphere with inward normals perturbed by ``spread``."""
    p = unit(rng.normal(size=(n, dim)))
    return p, unit(-p + spread * rng.normal(size=(n, dim)))


def test_cone_edges_and_basis():
    rng = np.random.default_rng(1)
    n = unit(rng.normal(size=(50, 3)))
    t1, t2 = tangent_basis(n)
    frame = np.stack([t1, t2, n], axis=-1)
    assert np.allclose(frame.transpose(0, 2, 1) @ frame, np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(frame), 1.0)
    edges = friction_cone_edges(n, 0.5, 8)
    assert edges.shape == (50, 8, 3)
    # Not normalised: unit normal component, tangential length mu.
    assert np.allclose(np.einsum("bkd,bd->bk", edges, n), 1.0)
    assert np.allclose(np.linalg.norm(edges - n[:, None], axis=-1), 0.5)


def test_wrench_scaling_and_origin_are_explicit():
    p = np.array([[0.1, 0.0, 0.0], [-0.1, 0.0, 0.0]])
    n = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    w1 = primitive_wrenches(p, n, 0.5, HARD, torque_scaling=1.0)
    w10 = primitive_wrenches(p, n, 0.5, HARD, torque_scaling=10.0)
    assert np.allclose(w10[..., 3:], 10 * w1[..., 3:]) and np.allclose(w10[..., :3], w1[..., :3])
    shifted = primitive_wrenches(p + 1.0, n, 0.5, HARD, torque_origin=np.ones(3))
    assert np.allclose(shifted, w1)


def test_epsilon_independent_of_contact_order():
    rng = np.random.default_rng(2)
    for _ in range(50):
        p, n = random_contacts(rng, 4, 3)
        w = primitive_wrenches(p, n, 0.6, HARD)
        perm = rng.permutation(4)
        assert epsilon_reference(w)[0] == pytest.approx(epsilon_reference(w[perm])[0], rel=1e-9)


@pytest.mark.parametrize("power", ["sum", "each"])
def test_epsilon_scales_linearly_with_force_limit(power):
    rng = np.random.default_rng(3)
    for _ in range(30):
        p, n = random_contacts(rng, 3, 2)
        w = primitive_wrenches(p, n, 0.5, HARD)
        e1 = epsilon_reference(w, power)[0]
        e3 = epsilon_reference(3.7 * w, power)[0]
        assert e3 == pytest.approx(3.7 * e1, rel=1e-9, abs=1e-12)


def test_epsilon_never_decreases_when_a_contact_is_added():
    rng = np.random.default_rng(4)
    grew = 0
    for _ in range(60):
        p, n = random_contacts(rng, 4, 3, spread=0.5)
        w = primitive_wrenches(p, n, 0.4, SOFT)
        before = epsilon_reference(w[:3])[0]
        after = epsilon_reference(w)[0]
        assert after >= before - 1e-12
        grew += after > before
    assert grew > 10


def test_independent_sources_contain_common_source():
    rng = np.random.default_rng(5)
    for _ in range(30):
        p, n = random_contacts(rng, 3, 2)
        w = primitive_wrenches(p, n, 0.5, HARD)
        assert epsilon_reference(w, "each")[0] >= epsilon_reference(w, "sum")[0] - 1e-12


def test_degenerate_sets_give_zero_not_exceptions():
    flat = np.zeros((10, 6))
    flat[:, :5] = np.random.default_rng(6).normal(size=(10, 5))
    cases = [flat, np.zeros((8, 6)), np.ones((3, 6)), np.full((8, 3), np.nan),
             np.repeat(np.eye(6)[:1], 20, axis=0), np.zeros((0, 3))]
    for w in cases:
        assert hull_measures(w) == (0.0, False, 0.0)
        assert epsilon_reference(w[None] if w.size else np.zeros((1, 0, 3))) == (0.0, False)
    # Two hard spatial fingers cannot resist torque about their axis: rank 5, never closure.
    p = np.array([[0.0, 0, 0.02], [0, 0, -0.02]])
    n = np.array([[0.0, 0, -1], [0, 0, 1]])
    assert epsilon_reference(primitive_wrenches(p, n, 1.0, HARD)) == (0.0, False)
    assert epsilon_reference(primitive_wrenches(p, n, 1.0, SOFT))[1]


def test_antipodal_test_agrees_with_hull_test():
    rng = np.random.default_rng(7)
    for dim, model, faces in [(2, HARD, None), (3, SOFT, 8), (3, ContactModel("soft", 5, 0.01), 5)]:
        for _ in range(300):
            p, n = random_contacts(rng, 2, dim, spread=0.6)
            mu = rng.uniform(0.1, 1.0)
            w = primitive_wrenches(p, n, mu, model)
            assert antipodal_closure(p, n, mu, faces) == epsilon_reference(w)[1]


def test_form_closure_lp_agrees_with_frictionless_hull_test():
    rng = np.random.default_rng(8)
    agree = []
    for dim, ncon in [(2, 4), (2, 5), (3, 7), (3, 8)]:
        p = unit(rng.normal(size=(200, ncon, dim)))
        n = unit(-p + 0.4 * rng.normal(size=p.shape))
        lp = form_closure(p, n)
        hull = force_closure(primitive_wrenches(p, n, 0.0, ContactModel("frictionless")))
        agree.append(np.array_equal(lp, hull))
        assert lp.any() and not lp.all()
    assert all(agree)


def test_batched_evaluation_matches_one_at_a_time_reference():
    rng = np.random.default_rng(9)
    items, ref = [], []
    for i in range(1200):
        dim = 2 if i % 2 else 3
        ncon = int(rng.integers(2, 5))
        p, n = random_contacts(rng, ncon, dim, spread=0.4)
        mu = float(rng.uniform(0.0, 0.9)) if i % 5 else 0.0
        soft = dim == 3 and i % 3 == 0
        d = {"points": p.tolist(), "normals": n.tolist(), "mu": mu, "soft_fingers": soft,
             "num_cone_faces": 6, "torque_scaling": 1.5, "torsion": 0.05}
        items.append(d)
        kind = "soft" if soft else ("frictionless" if mu == 0 else "hard")
        model = ContactModel(kind, 6, 0.05)
        w = primitive_wrenches(np.array(d["points"]), np.array(d["normals"]), mu, model,
                               torque_scaling=1.5)
        g = grasp_matrix(np.array(d["points"]), np.array(d["normals"]), model, torque_scaling=1.5)
        eps, fc = epsilon_reference(w)
        hull = convex_hull(w.reshape(-1, w.shape[-1]))
        vol = 0.0 if hull is None else hull.volume
        ref.append((eps, fc, vol, np.linalg.svd(g, compute_uv=False).min()))
    out = evaluate_grasps(parse_grasps(items), workers=1)
    for r, (eps, fc, vol, smin) in zip(out, ref):
        assert r["force_closure"] == fc
        assert r["epsilon"] == pytest.approx(eps, rel=1e-9, abs=1e-12)
        assert r["volume"] == pytest.approx(vol, rel=1e-9, abs=1e-12)
        if r["msv"] > 0:
            assert r["msv"] == pytest.approx(smin, rel=1e-9)
    assert 0.2 < np.mean([r["force_closure"] for r in out]) < 0.9


def test_ball_in_hull_batch_matches_qhull():
    rng = np.random.default_rng(10)
    for q in (2, 3):
        pts = rng.normal(size=(300, 9, q)) + rng.normal(scale=0.7, size=(300, 1, q))
        fast = ball_in_hull_batch(pts)
        for b in range(len(pts)):
            hull = convex_hull(pts[b])
            d = facet_distances(hull).min()
            assert fast[b] == pytest.approx(max(d, 0.0), abs=1e-12)


def test_task_ellipsoid_and_minimum_normal_force():
    p = np.array([[1.0, 0.0], [-1.0, 0.0]])
    n = np.array([[-1.0, 0.0], [1.0, 0.0]])
    cw = primitive_wrenches(p, n, 0.5, HARD)
    space = cw.reshape(-1, 3)
    eps = epsilon_reference(cw)[0]
    assert q_tom(space, np.ones(3)) == pytest.approx(eps)  # a unit ball: Q_TOM = epsilon
    assert q_tom(space, 2.0 * np.ones(3)) == pytest.approx(eps / 2)
    # Holding a weight of 1 along -y needs tangential forces 1 in total: normal forces 1 / mu = 2.
    nf = np.einsum("nkd,nd->nk", cw[..., :2], n)
    assert q_mnf(cw, nf, np.array([0.0, 1.0, 0.0])) == pytest.approx(0.5)
    assert q_mnf(cw, nf, np.array([0.0, 0.0, 5.0])) > 0
    qf, qt = q_decoupled(space, 2)
    assert qf > 0 and qt > 0


def test_dexnet_soft_finger_columns():
    p = np.array([[0.0, 0, 0.02], [0, 0, -0.02]])
    n = np.array([[0.0, 0, -1], [0, 0, 1]])
    model = ContactModel("soft", 8, dexnet=True, finger_radius=0.01)
    w = primitive_wrenches(p, n, 0.5, model, torque_scaling=3.0)
    assert w.shape == (2, 10, 6)
    mag = np.pi * 0.01**2 * 0.5 * 3.0
    assert np.allclose(w[:, 8, :3], 0) and np.allclose(w[:, 8, 3:], mag * n)
    assert np.allclose(w[:, 9, 3:], -mag * n)
    assert np.allclose(w[:, :8], primitive_wrenches(p, n, 0.5, HARD, torque_scaling=3.0))


def test_hand_configuration_and_orthogonality_measures():
    from dexgen.mechanics.measures import (
        hand_object_jacobian,
        q_dsc,
        q_orthogonality,
        q_pfj,
        q_sfp,
        q_uot,
        q_vme,
    )

    # Two planar hard fingers (G is 3 x 4) driven by identity joint Jacobians: H = pinv(G^T).
    p = np.array([[1.0, 0.0], [-1.0, 0.0]])
    n = np.array([[-1.0, 0.0], [1.0, 0.0]])
    g = grasp_matrix(p, n, HARD)
    h = hand_object_jacobian(g, np.eye(4))
    sv = np.linalg.svd(np.linalg.pinv(g.T), compute_uv=False)
    assert q_dsc(h) == pytest.approx(sv.min()) and q_vme(h) == pytest.approx(np.prod(sv))
    assert q_uot(h) == pytest.approx(sv.max() / sv.min())
    assert q_uot(hand_object_jacobian(g, np.diag([1.0, 1.0, 1.0, 0.0]))) > q_uot(h)
    assert q_pfj([0.1, -0.2], [0.0, 0.0]) == pytest.approx(0.05)
    assert q_pfj([0.5, 0.0], [0.0, 0.0], [-1.0, -1.0], [1.0, 1.0]) == pytest.approx(0.0625)
    assert q_sfp(np.array([[0.2, 0.4], [0.2, 0.4]]), [0, 0], [1, 1]) == 0.0
    assert q_orthogonality([0, 0, 1], [0, 0, 1]) == pytest.approx(0.0)
    assert q_orthogonality([0, 0, 1], [1, 0, 0]) == pytest.approx(0.0)
    assert q_orthogonality([0, 0, 1], [1, 0, 1]) == pytest.approx(np.pi / 4)
    assert q_orthogonality([0, 0, 1], [np.sin(0.2), 0, np.cos(0.2)]) == pytest.approx(0.2)
