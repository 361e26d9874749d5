"""studies.label_jitter: stored rows rebuilt into the grasps they were labelled as, and moved."""

import dataclasses

import numpy as np
import pytest

from dexgen.common.transforms import invert
from dexgen.dataset.shards import HAND_POSE, HAND_POSE_COLUMNS
from dexgen.hardware.camera import Intrinsics
from dexgen.scene.state import camera_pose
from studies.label_jitter import IMAGE, MESH, jittered, rebuilt_grasps


def _stored_rows(rng, X_WC, intr, n=40):
    """Table-parallel grasps near the origin (centres c_W, axes a_W (n, 3)) and their stored
    hand poses (n, 7), as dexgen.grasps.project.project_grasps writes them."""
    c_W = rng.uniform([-0.03, -0.03, 0.0], [0.03, 0.03, 0.04], (n, 3))
    t = rng.uniform(0, 2 * np.pi, n)
    a_W = np.stack([np.cos(t), np.sin(t), np.zeros(n)], axis=1)
    X_CW = invert(X_WC)
    p_C = c_W @ X_CW[:3, :3].T + X_CW[:3, 3]
    a_C = a_W @ X_CW[:3, :3].T
    hp = np.zeros((n, len(HAND_POSE_COLUMNS)))
    hp[:, HAND_POSE["row"]] = intr.fy * p_C[:, 1] / p_C[:, 2] + intr.cy
    hp[:, HAND_POSE["col"]] = intr.fx * p_C[:, 0] / p_C[:, 2] + intr.cx
    hp[:, HAND_POSE["depth"]] = p_C[:, 2]
    hp[:, HAND_POSE["angle"]] = np.arctan2(a_C[:, 1], a_C[:, 0])
    return c_W, a_W, hp


def test_mesh_rows_rebuild_their_table_parallel_grasp():
    rng = np.random.default_rng(0)
    intr = Intrinsics()
    for polar in (0.0, np.radians(9), np.radians(18)):
        X_WC = camera_pose(0.7, rng.uniform(0, 2 * np.pi), polar)
        c_W, a_W, hp = _stored_rows(rng, X_WC, intr)
        X_WG = rebuilt_grasps(hp, X_WC, intr, MESH)
        np.testing.assert_allclose(X_WG[:, :3, 3], c_W, atol=1e-9)
        np.testing.assert_allclose(X_WG[:, :3, 0], a_W, atol=1e-9)
        # An image-sampled row keeps the camera's approach, so its axis lies in the image plane
        # and tilts with the camera.
        X_WG_image = rebuilt_grasps(hp, X_WC, intr, IMAGE)
        np.testing.assert_allclose(X_WG_image[:, :3, 2], np.repeat(X_WC[None, :3, 2], len(hp), 0),
                                   atol=1e-12)
        tilt = np.degrees(np.arcsin(np.abs(X_WG_image[:, 2, 0])))
        assert tilt.max() <= np.degrees(polar) + 1e-6
        if polar > 0:
            assert tilt.max() > 0.3 * np.degrees(polar)


def test_jitter_moves_by_its_sigmas_and_keeps_mesh_axes_table_parallel():
    rng = np.random.default_rng(1)
    intr = Intrinsics()
    X_WC = camera_pose(0.7, 0.3, np.radians(15))
    for source in (MESH, IMAGE):
        _, _, hp = _stored_rows(rng, X_WC, intr, n=3000)
        X_WG = rebuilt_grasps(hp, X_WC, intr, source)
        moved = jittered(X_WG, rng, 2.0, 3.0, source)
        d = (moved[:, :3, 3] - X_WG[:, :3, 3]) * 1e3
        np.testing.assert_allclose(d.std(axis=0), 2.0, rtol=0.08)
        cos = np.clip(np.einsum("ni,ni->n", moved[:, :3, 0], X_WG[:, :3, 0]), -1, 1)
        assert abs(np.degrees(np.arccos(cos)).mean() - 3.0 * np.sqrt(2 / np.pi)) < 0.2
        if source == MESH:
            np.testing.assert_allclose(moved[:, 2, 0], 0.0, atol=1e-12)
        else:
            np.testing.assert_allclose(moved[:, :3, 2], X_WG[:, :3, 2], atol=1e-12)
        assert np.array_equal(jittered(X_WG, rng, 0.0, 0.0, source), X_WG)


@pytest.fixture(scope="module")
def on_policy_dataset(tmp_path_factory):
    """A small dataset with both grasp sources (smoke settings, on-policy rows)."""
    from dexgen.common.config import load_config
    from dexgen.dataset.on_policy import OnPolicyConfig
    from dexgen.dataset.pipeline import DatasetConfig, generate_dataset
    from dexgen.meshes.procedural import generate_meshes

    root = tmp_path_factory.mktemp("label_jitter")
    generate_meshes(root / "meshes", 5, seed=3)
    cfg = dataclasses.replace(load_config(DatasetConfig, "configs/smoke.yaml"),
                              meshes_dir=str(root / "meshes"),
                              on_policy=OnPolicyConfig(per_view=6, views_per_pose=2,
                                                       noise_window=True))
    generate_dataset(cfg, root / "data", workers=1)
    return root / "data"


def _groups(dataset, r, views, cfg, obj):
    """relabel_object's groups of one object and, per group, its rows (indices)."""
    groups, rows = [], []
    for im in np.unique(r["image_labels"][r["obj_labels"] == obj]):
        v = views.index(int(im))
        intr = views.intrinsics(v, cfg.state.intrinsics)
        for source in (MESH, IMAGE):
            sel = np.flatnonzero((r["image_labels"] == im) & (r["grasp_source"] == source))
            if len(sel):
                groups.append((views.X_WO[v], views.X_WC[v], float(views.mu[v]), intr, source,
                               r["hand_poses"][sel].astype(np.float64)))
                rows.append(sel)
    return groups, rows


def test_stored_rows_relabel_as_they_were_labelled(on_policy_dataset, smoke_model, capsys):
    from dexgen.dataset.shards import read_manifest, read_views
    from dexgen.dataset.unit import dataset_config
    from dexgen.grasps.labels import grasp_outcomes
    from dexgen.grasps.objects import GraspObject
    from dexgen.meshes.intake import read_manifest as read_meshes
    from studies.label_jitter import dataset_rows, relabel_object
    from studies.label_noise import read_rows

    dataset = on_policy_dataset
    manifest = read_manifest(dataset)
    cfg = dataset_config(manifest)
    r, views = dataset_rows(dataset), read_views(dataset)
    stored = read_rows(dataset, ("ferrari_canny",))[1]["ferrari_canny"]
    free = r["collision_free"] > 0
    meshes = {e.id: e for e in read_meshes(cfg.meshes_dir)}
    agree = {MESH: [], IMAGE: []}
    for obj in np.unique(r["obj_labels"]):
        groups, rows = _groups(dataset, r, views, cfg, obj)
        out = relabel_object((dataset, int(obj), groups, [(0.0, 0.0)], 1, 0, 0))
        thing = GraspObject.load(cfg.meshes_dir, meshes[manifest["objects"][obj]["id"]])
        for (X_WO, X_WC, mu, intr, source, hp), sel, (replay, jit) in zip(groups, rows, out):
            relabel = jit[0, 0, 1]
            agree[source].append((relabel >= 0) == free[sel])
            assert not replay[0][~free[sel]].any()
            if source == IMAGE:
                # The evaluation's ground truth of the rebuilt grasps: the same collisions and
                # the same unperturbed epsilon as when the row was made.
                truth = grasp_outcomes(thing, X_WO, mu, rebuilt_grasps(hp, X_WC, intr, IMAGE),
                                       np.random.default_rng(0), cfg.labels)
                np.testing.assert_array_equal(truth.collision_free, free[sel])
                np.testing.assert_allclose(truth.robust.epsilon, stored[sel], rtol=1e-3,
                                           atol=1e-6)
    assert len(agree[IMAGE]) and len(agree[MESH])
    # A mesh-sampled grasp is rebuilt exactly table-parallel (it was within 5 degrees of it):
    # its collisions are nearly always the stored ones.
    assert np.concatenate(agree[MESH]).mean() >= 0.95


def test_model_figures_score_the_chosen_validation_rows(smoke_dataset, smoke_model, capsys):
    from dexgen.dataset.shards import read_manifest
    from studies.label_jitter import dataset_rows, model_figures

    dataset, _ = smoke_dataset
    r = dataset_rows(dataset)
    val = [o["index"] for o in read_manifest(dataset)["objects"] if o["split"] == "validation"]
    rows = np.flatnonzero(np.isin(r["obj_labels"], val[:1]))
    refs = {"eps > 0": r["robust_ferrari_canny"] > 0.0,
            "none": np.zeros(len(r["image_labels"]), bool)}
    model_figures(str(smoke_model), dataset, rows, refs, r["image_labels"], r["grasp_source"])
    out = capsys.readouterr().out
    assert "against eps > 0: accuracy mesh-sampled" in out
    assert "against none: accuracy mesh-sampled" in out
    train_rows = np.flatnonzero(~np.isin(r["obj_labels"], val))
    with pytest.raises(SystemExit, match="not in its validation split"):
        model_figures(str(smoke_model), dataset, train_rows[:5], refs, r["image_labels"],
                      r["grasp_source"])


def test_plug_in_figures_and_their_limit_by_hand():
    from studies.label_jitter import limit_of, plug_in

    k = np.array([1, 2, 3, 5])
    assert abs(limit_of(k, 0.9 - 0.2 / np.arange(1, 6)) - 0.9) < 1e-12
    y = np.array([True, True, False, False])
    replay = np.array([True, False, False, True])
    # Two draws per row: labels (rows 1, 1), (1, 0), (0, 0), (1, 0); robust epsilon below.
    level = np.array([[[1, 1, 0, 1], [0.004, 0.003, -1.0, 0.002]],
                      [[1, 0, 0, 0], [0.005, 0.001, 0.001, 0.001]]], float)
    acc, auc, img = plug_in(y, replay, level, [np.array([0, 1, 2, 3])])
    # Majorities 1, tie -> replay 0, 0, tie -> replay 1: right on rows 0 and 2.
    assert acc == 0.5
    # Scores 1 + 4.5e-6, 0.5 + 2e-6, 0 + 0.5e-6, 0.5 + 1.5e-6: positives above negatives.
    assert auc == 1.0 and img == 1.0
    assert np.isnan(plug_in(y, replay, level, [])[2])
