"""Grasp labels: antipodal sampling, jaw closing, robust epsilon, gripper collisions."""

import numpy as np
import pytest
import trimesh

from dexgen.common.config import ConfigError
from dexgen.common.transforms import make_pose
from dexgen.grasps.antipodal import AntipodalConfig, close_jaws, is_antipodal, sample_antipodal
from dexgen.grasps.collision import approach_frames, collision_free
from dexgen.grasps.labels import (
    LabelConfig,
    dataset_labels,
    grasp_outcomes,
    is_positive,
    label_object,
)
from dexgen.grasps.objects import GraspObject
from dexgen.grasps.robust import RobustConfig, contact_epsilon, robust_epsilon
from dexgen.hardware.gripper import GripperCollider, GripperConfig, gripper_boxes
from dexgen.scene.raycast import MeshRayCaster

CUBE = trimesh.creation.box((0.04, 0.04, 0.04))
CFG = RobustConfig()


def eps_of(mesh, centers, axes, mu=0.5):
    caster = MeshRayCaster(mesh)
    c, a = np.atleast_2d(centers).astype(float), np.atleast_2d(axes).astype(float)
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    return contact_epsilon(caster, c, a, np.full(len(c), mu), 0.05, CFG)


def test_cube_face_centres_versus_edges():
    eps, fc = eps_of(CUBE, [0, 0, 0], [1, 0, 0])
    gamma = 2 / 3 * 0.5 * CFG.finger_radius
    assert fc[0] and eps[0] == pytest.approx(CFG.torque_scaling * gamma, rel=1e-6)
    # Jaws meeting the vertical edges (axis along a face diagonal): no closure.
    eps_edge, fc_edge = eps_of(CUBE, [0, 0, 0], [1, 1, 0])
    assert eps_edge[0] < 0.1 * eps[0] and not fc_edge[0]
    robust = robust_epsilon(MeshRayCaster(CUBE), np.zeros((2, 3)),
                            np.array([[1.0, 0, 0], [1 / 2**0.5, 1 / 2**0.5, 0]]), 0.5, 0.05,
                            np.random.default_rng(0))
    assert robust.robust_epsilon[0] > 0.002 > robust.robust_epsilon[1]
    assert robust.force_closure.tolist() == [True, False]


def test_sphere_diametral_grasps_have_equal_epsilon():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.02)
    rng = np.random.default_rng(1)
    axes = rng.normal(size=(40, 3))
    eps, fc = eps_of(sphere, np.zeros((40, 3)), axes)
    assert fc.all()
    assert eps.std() / eps.mean() < 0.01


def test_jaws_close_on_outermost_points():
    caster = MeshRayCaster(CUBE)
    pts, nrm, valid = close_jaws(caster, np.array([[0.01, 0.005, 0.0]]),
                                 np.array([[1.0, 0, 0]]), 0.05)
    assert valid[0]
    assert np.allclose(pts[0], [[-0.02, 0.005, 0], [0.02, 0.005, 0]], atol=1e-12)
    assert np.allclose(nrm[0], [[1, 0, 0], [-1, 0, 0]])
    # Wider than the opening: invalid.
    _, _, valid = close_jaws(caster, np.zeros((1, 3)), np.array([[1.0, 0, 0]]), 0.03)
    assert not valid[0]


def faces_of(mesh, points):
    """Index of the face each point lies on (brute force over all faces)."""
    tri = mesh.triangles
    out = []
    for p in points:
        bary = trimesh.triangles.points_to_barycentric(tri, np.repeat(p[None], len(tri), 0))
        inside = np.all(bary >= -1e-6, axis=1)
        dist = np.abs(np.einsum("ij,ij->i", mesh.face_normals, p - tri[:, 0]))
        out.append(int(np.argmin(np.where(inside, dist, np.inf))))
    return np.array(out)


def test_sampler_returns_antipodal_pairs_within_opening():
    for mesh in (CUBE, trimesh.creation.cylinder(0.015, 0.06, sections=32),
                 trimesh.creation.capsule(0.05, 0.012)):
        caster = MeshRayCaster(mesh)
        g = sample_antipodal(mesh, np.random.default_rng(2), 0.05, AntipodalConfig(), caster)
        assert 0 < len(g) <= 100
        assert np.all(g.widths <= 0.05) and np.all(g.widths >= 0.0025)
        # Recompute the contact normals independently: the face each contact lies on.
        n_in = -mesh.face_normals[faces_of(mesh, g.contacts.reshape(-1, 3))].reshape(-1, 2, 3)
        assert is_antipodal(g.axes, n_in[:, 0], n_in[:, 1], 0.6 + 1e-6).mean() > 0.97
        assert np.allclose(np.linalg.norm(g.axes, axis=1), 1.0)


def test_no_grasp_on_too_wide_object_gives_empty_set():
    big = trimesh.creation.box((0.2, 0.2, 0.2))
    g = sample_antipodal(big, np.random.default_rng(0), 0.05, AntipodalConfig(max_rounds=2))
    assert len(g) == 0


def test_gripper_collisions_with_table_and_object():
    cfg = GripperConfig()
    X_WO = make_pose(np.eye(3), [0, 0, 0.02])
    collider = GripperCollider(cfg, CUBE, X_WO)
    frames = approach_frames(np.array([0, 0, 0.02]), np.array([1.0, 0, 0]), (0.0,))
    X = frames[0]
    assert np.allclose(X[:3, 2], [0, 0, -1])  # approach straight down
    assert not collider.collides(X)  # around the cube, fingertips above the table
    through = X.copy()
    through[2, 3] = -0.01
    assert collider.collides(through)  # through the table
    above = X.copy()
    above[2, 3] = 0.2
    assert not collider.collides(above)
    closed = GripperCollider(cfg, CUBE, X_WO, opening=0.03)
    assert closed.collides(X)  # jaws inside the cube
    assert len(gripper_boxes(cfg)) == 3
    par, free = collision_free(CUBE, X_WO, np.zeros((2, 3)), np.array([[1.0, 0, 0],
                                                                       [0, 0, 1.0]]), cfg)
    assert par.tolist() == [True, False] and free.tolist() == [True, False]


def test_jaws_close_from_outside_whatever_the_centre_on_the_axis():
    caster = MeshRayCaster(CUBE)
    centers = np.array([[0.0, 0, 0], [0.004, 0, 0], [0.01, 0, 0]])
    axes = np.tile([1.0, 0, 0], (3, 1))
    eps, fc = contact_epsilon(caster, centers, axes, np.full(3, 0.5), 0.05, CFG)
    assert fc.all() and eps == pytest.approx(np.full(3, eps[0]))  # the same two contacts


def test_retired_label_options_read_only_at_their_old_defaults():
    # a dataset manifest or model.json written before the options left records them at these
    old = {"robust": {"jaw_landing": False}, "collision": {"clearance": 0.0}}
    assert dataset_labels({"config": {"labels": old}}) == LabelConfig()
    with pytest.raises(ConfigError, match="'robust.jaw_landing' is no longer an option"):
        dataset_labels({"config": {"labels": {"robust": {"jaw_landing": True}}}})
    with pytest.raises(ConfigError, match="'collision.clearance' is no longer an option"):
        dataset_labels({"config": {"labels": {"collision": {"clearance": 0.001}}}})
    with pytest.raises(ConfigError, match="unknown key 'collision.margin'"):
        dataset_labels({"config": {"labels": {"collision": {"margin": 0.0}}}})


def test_same_seed_same_grasps_and_labels():
    mesh = trimesh.creation.cylinder(0.015, 0.05, sections=24)
    poses, _ = mesh.compute_stable_poses()
    cfg = LabelConfig(robust=RobustConfig(num_samples=10))
    a = label_object(mesh, poses[:2], np.random.default_rng(5), cfg)
    b = label_object(mesh, poses[:2], np.random.default_rng(5), cfg)
    c = label_object(mesh, poses[:2], np.random.default_rng(6), cfg)
    assert np.array_equal(a.grasps.centers, b.grasps.centers)
    assert np.array_equal(a.robust.robust_epsilon, b.robust.robust_epsilon)
    assert np.array_equal(a.collision_free, b.collision_free)
    assert not np.array_equal(a.grasps.centers, c.grasps.centers)
    assert a.table_parallel.any() and a.collision_free.any()


def _grasp_frame(center, axis, approach=(0.0, 0.0, -1.0)):
    x = np.asarray(axis, float) / np.linalg.norm(axis)
    z = np.asarray(approach, float)
    return make_pose(np.stack([x, np.cross(z, x), z], axis=1), center)


def test_ground_truth_of_known_grasps_on_a_box():
    box = trimesh.creation.box((0.03, 0.08, 0.04))  # 3 cm across, 8 cm long, 4 cm tall
    X_WO = make_pose(np.eye(3), [0.0, 0.0, 0.02])
    X = np.stack([_grasp_frame([0, 0, 0.025], [1, 0, 0]),  # across the 3 cm side: success
                  _grasp_frame([0, 0, 0.025], [0, 1, 0]),  # along the 8 cm side: too wide
                  _grasp_frame([0, 0, 0.002], [1, 0, 0]),  # fingertips through the table
                  _grasp_frame([0, 0, 0.025], [1, 1, 0])])  # jaws on the vertical edges
    obj = GraspObject(box)
    out = grasp_outcomes(obj, X_WO, 0.5, X, np.random.default_rng(0), LabelConfig())
    eps, free = out.robust_epsilon, out.collision_free
    assert out.success.tolist() == [True, False, False, False]
    assert eps[0] > 0.002 and free[0]
    assert eps[1] == 0.0  # the jaws cannot close on 8 cm
    assert not free[2] and eps[2] > 0.002  # good contacts, but the gripper hits the table
    assert eps[3] < 0.002
    assert np.array_equal(out.success, is_positive(eps, free, LabelConfig().threshold))
    # A stricter threshold in the one label config turns the success into a failure.
    strict = LabelConfig(threshold=1.0)
    out2 = grasp_outcomes(obj, X_WO, 0.5, X[:1], np.random.default_rng(0), strict)
    assert not out2.success[0]
    # The collider of a pose is built once per object and gripper.
    assert obj.collider(X_WO, LabelConfig().gripper) is obj.collider(X_WO, LabelConfig().gripper)


def test_top_down_grasps_are_the_planners_frames():
    """Mesh grasps executed top-down from a tilted camera: right-handed orthonormal frames,
    approach z_G along the camera's z, closing axis x_G in the image plane and within the
    tilt limit of the grasp's own axis, centres unchanged; axes steeper than 30 deg dropped."""
    import math

    from dexgen.common.transforms import invert, look_at, make_pose, rot_z
    from dexgen.grasps.antipodal import Grasps
    from dexgen.grasps.labels import top_down_grasps

    rng = np.random.default_rng(0)
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    centers = rng.uniform(-0.02, 0.02, (200, 3))
    grasps = Grasps(centers, axes, np.full(200, 0.03), np.zeros((200, 2, 3)))
    X_WO = make_pose(rot_z(0.7)[:3, :3], [0.01, 0.0, 0.02])
    X_WC = look_at([0.2, 0.1, 0.65], [0.0, 0.0, 0.0])
    X_WG = top_down_grasps(grasps, X_WO, X_WC)
    a_C = (invert(X_WC) @ X_WO)[:3, :3] @ axes.T
    keep = np.abs(a_C[2]) <= math.sin(math.radians(30.0))
    assert len(X_WG) == keep.sum() and 0 < len(X_WG) < 200
    X_CG = invert(X_WC)[None] @ X_WG
    R = X_CG[:, :3, :3]
    np.testing.assert_allclose(R.transpose(0, 2, 1) @ R, np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(R[:, :, 2], np.broadcast_to([0.0, 0.0, 1.0], (len(R), 3)),
                               atol=1e-12)
    np.testing.assert_allclose(R[:, 2, 0], 0.0, atol=1e-12)
    cos = np.abs(np.sum(R[:, :, 0] * a_C[:, keep].T, axis=1))
    assert np.all(cos >= math.cos(math.radians(30.0)) - 1e-12)
    p_W = (X_WO[:3, :3] @ centers[keep].T).T + X_WO[:3, 3]
    np.testing.assert_allclose(X_WG[:, :3, 3], p_W, atol=1e-12)


def test_outcome_friction_state_or_mean():
    """"state" takes robust epsilon at the state's friction, "mean" at the labels' own (the
    mesh-sampled labels' rule): then the state's friction changes nothing."""
    box = trimesh.creation.box((0.03, 0.08, 0.04))
    X_WO = make_pose(np.eye(3), [0.0, 0.0, 0.02])
    X = np.stack([_grasp_frame([0, 0, 0.025], [1, 0, 0]),
                  _grasp_frame([0.004, 0, 0.02], [1, 0, 0])])
    obj = GraspObject(box)

    def eps(mu, cfg):
        return grasp_outcomes(obj, X_WO, mu, X, np.random.default_rng(3), cfg).robust_epsilon

    state, mean = LabelConfig(), LabelConfig(outcome_friction="mean")
    assert state.outcome_friction == "state"  # the default, as before
    assert np.all(eps(0.3, state) < eps(0.7, state))  # torsion 2/3 mu r grows with mu
    assert np.array_equal(eps(0.3, mean), eps(0.7, mean))
    assert np.array_equal(eps(0.3, mean), eps(mean.friction, state))
    with pytest.raises(ValueError, match="outcome_friction"):
        LabelConfig(outcome_friction="trial")
