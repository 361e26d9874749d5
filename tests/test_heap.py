"""Heaps in MuJoCo: objects come to rest on the table and on each other, the same seed gives the
same heap, packed footprints do not overlap, and bad settings are refused by name."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from extras import need
from heap_grasps import top_grasp

from dexgen.common.config import from_dict
from dexgen.meshes.intake import load_entry_mesh
from dexgen.physics.model import PhysicsConfig


def test_a_box_dropped_on_a_box_rests_on_it():
    need("mujoco", "physics")
    from dexgen.physics.heap import HeapSimulation, heap_body

    a = trimesh.creation.box(extents=[0.08, 0.06, 0.04])
    b = trimesh.creation.box(extents=[0.05, 0.05, 0.03])
    sim = HeapSimulation([heap_body(a, PhysicsConfig()), heap_body(b, PhysicsConfig())])
    X0 = np.tile(np.eye(4), (2, 1, 1))
    X0[0, 2, 3], X0[1, 2, 3] = 0.021, 0.12
    X = sim.settle(X0, 1.0)
    assert X[0, 2, 3] == pytest.approx(0.02, abs=2e-3)
    assert X[1, 2, 3] == pytest.approx(0.04 + 0.015, abs=2e-3)
    assert np.allclose(X[:, :2, 3], 0.0, atol=2e-3)  # dropped straight: nothing slid off


def test_walls_hold_and_release(convex_meshes):
    from dexgen.physics.heap import HeapSimulation, heap_body

    root, entries = convex_meshes
    bodies = [heap_body(load_entry_mesh(root, e), PhysicsConfig()) for e in entries[:2]]
    sim = HeapSimulation(bodies, walls=(0.05, 0.1))
    X0 = np.tile(np.eye(4), (2, 1, 1))
    X0[:, 2, 3] = [0.1, 0.25]
    X = sim.settle(X0, 1.0)
    assert np.abs(X[:, :2, 3]).max() < 0.05  # inside the walls
    sim.walls(False)
    assert sim.run(0.5).shape == (2, 4, 4)


@pytest.mark.parametrize("kind", ["pile", "packed", "bin"])
def test_heaps_rest_in_the_workspace_and_repeat(convex_meshes, kind):
    from dexgen.physics.heap import HeapSimulation, heap_body
    from dexgen.scene.heap import HeapConfig, sample_heap

    root, entries = convex_meshes
    cfg = HeapConfig(kind=kind, objects=4)
    heap = sample_heap(np.random.default_rng(5), root, entries, cfg)
    again = sample_heap(np.random.default_rng(5), root, entries, cfg)
    assert np.array_equal(heap.X_WO, again.X_WO)
    assert np.array_equal(heap.object_indices, again.object_indices)
    assert len(heap) + len(heap.removed) <= 4 and len(heap) >= 1
    assert np.abs(heap.X_WO[:, :2, 3]).max() <= cfg.workspace / 2
    meshes = [load_entry_mesh(root, entries[i]) for i in heap.object_indices]
    for X, m in zip(heap.X_WO, meshes):
        lowest = (m.vertices @ X[:3, :3].T + X[:3, 3])[:, 2].min()
        assert lowest > -3e-3  # on the table or on another object, not through the table
    # At rest: another half second (the bin's walls kept) moves no object by more than 2 mm.
    walls = (cfg.bin_size / 2, cfg.wall_height) if kind == "bin" else None
    sim = HeapSimulation([heap_body(m, cfg.physics) for m in meshes], walls=walls)
    start = sim.settle(heap.X_WO, 0.0)
    later = sim.run(0.5)
    assert np.abs(later[:, :3, 3] - start[:, :3, 3]).max() < 2e-3


def test_packed_footprints_do_not_overlap(convex_meshes):
    from dexgen.scene.heap import HeapConfig, _packed_poses

    root, entries = convex_meshes
    meshes = [load_entry_mesh(root, e) for e in entries]
    X, keep = _packed_poses(np.random.default_rng(0), entries, meshes, HeapConfig(kind="packed"))
    placed = [m for m, k in zip(meshes, keep) if k]
    assert len(placed) == len(X) >= 3
    boxes = [trimesh.transform_points(m.vertices, x)[:, :2] for m, x in zip(placed, X)]
    centres = [0.5 * (b.min(0) + b.max(0)) for b in boxes]
    radii = [np.linalg.norm(b - c, axis=1).max() for b, c in zip(boxes, centres)]
    for i in range(len(boxes)):
        for j in range(i):
            assert np.linalg.norm(centres[i] - centres[j]) >= radii[i] + radii[j] - 1e-9


def test_bad_heap_settings_name_the_field():
    from dexgen.scene.heap import HeapConfig

    with pytest.raises(ValueError, match="kind"):
        HeapConfig(kind="tower")
    with pytest.raises(ValueError, match="objects"):
        from_dict(HeapConfig, {"objects": 0}, "heap.yaml")


def test_heap_render_separates_two_boxes_side_by_side():
    from dexgen.common.transforms import look_at, make_pose
    from dexgen.hardware.camera import Intrinsics
    from dexgen.scene.heap import HeapRenderer
    from dexgen.scene.render import DepthRenderer

    boxes = [trimesh.creation.box(extents=[0.04, 0.06, 0.05]),
             trimesh.creation.box(extents=[0.04, 0.06, 0.03])]
    X_WO = np.array([make_pose(np.eye(3), [-0.03, 0.0, 0.025]),
                     make_pose(np.eye(3), [0.03, 0.0, 0.015])])
    X_WC = look_at([0.0, 0.0, 0.6], [0.0, 0.0, 0.0])
    intr = Intrinsics()
    depth, instance = HeapRenderer(boxes, X_WO).render(X_WC, intr)
    cam = np.linalg.inv(X_WC)
    for k, (X, top) in enumerate(zip(X_WO, (0.05, 0.03))):
        p_C = cam[:3, :3] @ X[:3, 3] + cam[:3, 3]
        col, row = np.round(intr.project(p_C[None])[0]).astype(int)
        assert instance[row, col] == k
        assert depth[row, col] == pytest.approx(0.6 - top, abs=1e-5)
    assert instance[5, 5] == -1 and depth[5, 5] == pytest.approx(0.6, abs=1e-6)  # the table
    assert (instance == 0).sum() > 500 and (instance == 1).sum() > 500
    # One object alone: the heap renderer and the object's own agree.
    d1, i1 = HeapRenderer(boxes[:1], X_WO[:1]).render(X_WC, intr)
    d0, m0, f0 = DepthRenderer(boxes[0]).render_faces(X_WO[0], X_WC, intr)
    assert np.allclose(d1, d0, atol=1e-6)
    assert ((i1 == 0) != m0).mean() < 1e-3
    assert np.all((f0 >= 0) == m0) and f0.max() < len(boxes[0].faces)


def test_show_scene_draws_a_heap(convex_meshes, tmp_path, capsys):
    import cv2

    from dexgen.cli.main import main as dexgen

    root, _ = convex_meshes
    out = tmp_path / "heap.png"
    assert dexgen(["show-scene", str(root), "--out", str(out), "--kind", "packed",
                   "--objects", "3", "--seed", "1"]) == 0
    image = cv2.imread(str(out))
    assert image is not None and image.shape[1] > 1000
    assert "objects settled" in capsys.readouterr().err
    # A missing mesh folder is an error naming it, not a traceback.
    assert dexgen(["show-scene", str(tmp_path / "none"), "--out", str(out)]) == 2
    assert str(tmp_path / "none") in capsys.readouterr().err



def test_a_grasp_between_two_boxes_side_by_side_is_a_collision():
    from dexgen.common.transforms import make_pose
    from dexgen.grasps.heap_labels import HeapObjects

    boxes = [trimesh.creation.box(extents=[0.04, 0.06, 0.08]) for _ in range(2)]
    beside = np.array([make_pose(np.eye(3), [-0.03, 0.0, 0.04]),
                       make_pose(np.eye(3), [0.03, 0.0, 0.04])])
    apart = beside.copy()
    apart[1, 0, 3] = 0.25
    X_WG = np.array([top_grasp(-0.03, 0.06), top_grasp(0.0, 0.06)])
    rng = np.random.default_rng(0)
    alone = HeapObjects(boxes, apart).outcomes(X_WG[:1], 0.5, rng)
    # Box 0 alone: the jaws close on it, across its parallel faces, from a clear approach.
    assert alone.target.tolist() == [0] and alone.collision_free.all() and alone.success.all()
    heap = HeapObjects(boxes, beside).outcomes(X_WG, 0.5, rng)
    # Between the two: the jaws come down inside both boxes, and close on two objects.
    assert heap.target[1] == -1 and not heap.collision_free[1] and not heap.success[1]


def test_the_policy_plans_on_a_heap_image(convex_meshes, trained_model):
    """A GQ-CNN plans on a packed heap's image: the grasp centre lies on an object, and the heap
    labeller finds the jaws closing on that object."""
    from dexgen.common.transforms import make_pose
    from dexgen.grasps.heap_labels import HeapObjects
    from dexgen.hardware.camera import Intrinsics
    from dexgen.scene.heap import HeapConfig, HeapRenderer, sample_heap
    from gqcnn.model import GraspQualityModel
    from gqcnn.policy import CEMPolicy

    root, entries = convex_meshes
    heap = sample_heap(np.random.default_rng(2), root, entries,
                       HeapConfig(kind="packed", objects=4))
    meshes = [load_entry_mesh(root, entries[i]) for i in heap.object_indices]
    X_WC = make_pose(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 0.7])
    intr = Intrinsics()
    depth, instance = HeapRenderer(meshes, heap.X_WO).render(X_WC, intr)
    policy = CEMPolicy(GraspQualityModel.load(trained_model))
    labeller = HeapObjects(meshes, heap.X_WO)
    on_target = 0
    for seed in range(3):
        plan = policy.plan(depth, intr, seed)
        assert plan.found, plan.reason
        k = instance[int(round(plan.row)), int(round(plan.col))]
        assert k >= 0, "the grasp centre is not on an object"
        out = labeller.outcomes((X_WC @ plan.X_CG)[None], 0.5, np.random.default_rng(seed))
        on_target += int(out.target[0] == k)
    assert on_target >= 2


def test_trials_in_a_heap_judge_the_target_and_its_neighbours():
    need("mujoco", "physics")
    from dexgen.common.transforms import make_pose
    from dexgen.physics.heap import HeapTrialScene, heap_body

    boxes = [trimesh.creation.box(extents=[0.04, 0.06, 0.08]) for _ in range(2)]
    bodies = [heap_body(b, PhysicsConfig()) for b in boxes]
    apart = np.array([make_pose(np.eye(3), [-0.03, 0.0, 0.04]),
                      make_pose(np.eye(3), [0.25, 0.0, 0.04])])
    beside = apart.copy()
    beside[1, 0, 3] = 0.03
    held = HeapTrialScene(bodies, apart).trial_on(0, top_grasp(-0.03, 0.06), 0.5)
    assert held.held and held.strict and held.rise >= 0.1
    scene = HeapTrialScene(bodies, beside)
    between = scene.trial_on(0, top_grasp(0.0, 0.06), 0.5)
    assert between.approach_contact and not between.strict
    # The same grasp on box 0 with box 1 beside it: a neighbour 2 cm away leaves it clear.
    again = scene.trial_on(0, top_grasp(-0.03, 0.06), 0.5)
    assert again.strict, again


def test_plan_on_a_heap_snapshot_lands_on_an_object(convex_meshes, trained_model, tmp_path,
                                                    capsys):
    """`dexgen snapshot --scene` writes a sensor image of a heap with its masks; `gqcnn plan`
    on it with the segmask returns a grasp whose centre lies on one of the heap's objects."""
    import json

    import cv2

    from dexgen.cli.main import main as dexgen
    from gqcnn.cli import main as gqcnn

    root, _ = convex_meshes
    snap = tmp_path / "snap"
    assert dexgen(["snapshot", str(root), "--scene", "packed", "--objects", "3", "--seed", "1",
                   "--out", str(snap)]) == 0
    record = json.loads((snap / "snapshot.json").read_text())
    instances = cv2.imread(str(snap / "instances.png"), cv2.IMREAD_UNCHANGED)
    mask = cv2.imread(str(snap / "mask.png"), cv2.IMREAD_UNCHANGED)
    assert set(np.unique(instances)) == set(range(len(record["objects"]) + 1))
    assert np.array_equal(mask > 0, instances > 0)
    capsys.readouterr()
    assert gqcnn(["plan", str(trained_model), "--depth", str(snap / "depth.npy"),
                  "--intrinsics", str(snap / "camera.intr"), "--segmask", str(snap / "mask.png"),
                  "--any-setup"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert plan["found"], plan
    assert instances[int(round(plan["row"])), int(round(plan["col"]))] > 0
    assert dexgen(["snapshot", str(root), "--scene", "pile", "--object", "x", "--out",
                   str(tmp_path / "bad")]) == 2
