"""The volumetric network, its data and its training: quaternion algebra and the quarter-turn
augmentation against rotation matrices, the loss's symmetries, the network's shapes, and a
training run on a small clutter dataset with volumes that resumes to the same weights."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from extras import need

from dexgen.common.transforms import make_pose, pose_to_quaternion, rot_z
from dexgen.scene.tsdf import TSDFConfig, voxel_centres
from gqcnn.volume_data import SceneGrasps, fuse_views, quarter_turn
from gqcnn.volume_net import (
    HALF_TURN_Z,
    VolumeGraspNet,
    at_voxels,
    network_input,
    quaternion_multiply,
    volume_loss,
)


def _rotation(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _random_poses(rng, n):
    from scipy.spatial.transform import Rotation

    R = Rotation.random(n, random_state=int(rng.integers(1 << 30))).as_matrix()
    return [make_pose(R[k], rng.uniform(-0.14, 0.14, 3) + [0, 0, 0.15]) for k in range(n)]


def test_quaternions_and_quarter_turns_agree_with_rotation_matrices():
    """The product composes rotations; a quarter-turned scene's grasps are the grasps turned:
    the voxel holding each grasp centre and the orientation both turn about the workspace's
    vertical axis, and the volume's value at the grasp's voxel goes with it."""
    rng = np.random.default_rng(0)
    a, b = (pose_to_quaternion(X)[3:] for X in _random_poses(rng, 2))
    ab = quaternion_multiply(torch.tensor(a), torch.tensor(b)).numpy()
    assert np.allclose(_rotation(ab), _rotation(a) @ _rotation(b))
    cfg = TSDFConfig(resolution=8)
    poses = _random_poses(rng, 20)
    p = np.array([X[:3, 3] for X in poses])
    voxel = np.floor((p - cfg.origin_W()) / cfg.voxel).astype(np.int64)
    grasps = SceneGrasps(voxel, np.array([pose_to_quaternion(X)[3:] for X in poses],
                                         np.float32), np.zeros(20, np.float32),
                         np.ones(20, np.float32))
    tsdf = rng.uniform(-1, 1, (8, 8, 8)).astype(np.float32)
    centres = voxel_centres(cfg)
    for k in range(4):
        turned, g = quarter_turn(tsdf, grasps, k)
        Rz = rot_z(k * np.pi / 2)[:3, :3]
        for n, X in enumerate(poses):
            assert np.allclose(_rotation(g.quaternion[n]), Rz @ X[:3, :3], atol=1e-5)
            assert turned[tuple(g.voxel[n])] == tsdf[tuple(voxel[n])]
            # the voxel's centre is the turned centre of the original voxel
            assert np.allclose(centres[tuple(g.voxel[n])], Rz @ centres[tuple(voxel[n])])


def test_fusing_stored_views_is_the_seen_mean():
    a = np.array([[[[0.5, np.nan]]], [[[0.1, np.nan]]]], np.float32).reshape(2, 1, 1, 2)
    b = np.array([np.nan, -0.4], np.float32).reshape(1, 1, 1, 2)
    fused = fuse_views(np.concatenate([a, b]))
    assert np.allclose(fused.ravel(), [0.3, -0.4])
    assert np.isnan(fuse_views(a)[0, 0, 1])


def test_the_network_and_its_loss():
    """Outputs at every voxel, unit quaternions where read; the loss is the BCE alone for a
    failed grasp, the same for a held grasp's orientation and its half-turn about the approach,
    and grows with the orientation and width errors."""
    torch.manual_seed(0)
    net = VolumeGraspNet().eval()
    x = network_input(torch.from_numpy(np.where(
        np.random.default_rng(0).random((2, 16, 16, 16)) < 0.1, np.nan, 0.5).astype(np.float32)))
    q, r, w = net(x)
    assert q.shape == (2, 16, 16, 16) and r.shape == (2, 4, 16, 16, 16) and w.shape == q.shape
    with pytest.raises(ValueError, match="multiple of 8"):
        net(torch.zeros(1, 2, 12, 12, 12))
    logit, quat, width = at_voxels((q, r, w), torch.tensor([0, 1]),
                                   torch.tensor([[1, 2, 3], [4, 5, 6]]))
    assert torch.equal(logit, q[[0, 1], [1, 4], [2, 5], [3, 6]])
    assert torch.allclose(quat.norm(dim=1), torch.ones(1), atol=1e-5)
    assert torch.allclose(quat[1], r[1, :, 4, 5, 6] / r[1, :, 4, 5, 6].norm())
    target = torch.nn.functional.normalize(torch.tensor([[0.3, 0.5, -0.2, 0.7]] * 2), dim=1)
    turned = quaternion_multiply(target, torch.tensor(HALF_TURN_Z).expand_as(target))
    z = torch.zeros(2)
    fail = volume_loss(z, quat, width, torch.zeros(2), target, z)
    assert torch.isclose(fail, torch.nn.functional.binary_cross_entropy_with_logits(z, z))
    exact = volume_loss(z, target, z, torch.ones(2), target, z)
    assert torch.isclose(exact, volume_loss(z, turned, z, torch.ones(2), target, z))
    assert torch.isclose(exact, torch.log(torch.tensor(2.0)))  # BCE of logit 0 alone
    off = torch.nn.functional.normalize(target + torch.tensor([0.3, 0, 0.2, 0]), dim=1)
    assert volume_loss(z, off, z, torch.ones(2), target, z) > exact
    assert volume_loss(z, target, z + 0.5, torch.ones(2), target, z) > exact


@pytest.fixture(scope="module")
def volume_dataset(tmp_path_factory):
    need("mujoco", "physics")
    from dexgen.common.config import from_dict
    from dexgen.dataset.pipeline import DatasetConfig, generate_dataset
    from dexgen.meshes.procedural import generate_meshes

    root = tmp_path_factory.mktemp("volumes")
    generate_meshes(root / "meshes", 8, seed=5, family="convex")
    cfg = from_dict(DatasetConfig, {
        "meshes_dir": str(root / "meshes"), "validation_fraction": 0.34,
        "labels": {"robust": {"num_samples": 3}},
        "scene": {"scenes": 3, "views_per_scene": 1, "candidates": 4,
                  "heap": {"kind": "packed", "objects": 3, "settle_time": 0.5},
                  "physics": {}, "volume": {"grasps": 6}}}, "test")
    generate_dataset(cfg, root / "data")
    return root / "data"


def test_training_reads_the_heaps_and_resumes(volume_dataset, smoke_dataset, tmp_path, capsys):
    """Two epochs in one run equal one epoch, a stop and a resume; the model folder loads back
    with its weights verified; `gqcnn train` runs a volumetric config and refuses a dataset
    without volumes."""
    from gqcnn.cli import main as gqcnn
    from gqcnn.volume_data import VolumeDataset
    from gqcnn.volume_train import VolumeTrainConfig, load_volume_model, train_volume

    ds = VolumeDataset(volume_dataset, "train")
    assert len(ds) > 0
    tsdf, g = ds.sample(0)
    assert tsdf.shape == (40, 40, 40) and len(g) > 0
    assert np.all((g.width >= 0) & (g.width <= 1)) and set(np.unique(g.label)) <= {0.0, 1.0}
    cfg = VolumeTrainConfig(epochs=2, batch_scenes=2, channels=(4, 8, 8), threads=1)
    full = train_volume(cfg, volume_dataset, tmp_path / "full")
    train_volume(cfg, volume_dataset, tmp_path / "cut", stop_after_epoch=1)
    resumed = train_volume(cfg, volume_dataset, tmp_path / "cut", resume=True)
    assert [r["train_loss"] for r in resumed] == [r["train_loss"] for r in full]
    a, meta = load_volume_model(tmp_path / "full")
    b, _ = load_volume_model(tmp_path / "cut")
    assert meta["kind"] == "volumetric" and meta["epochs_done"] == 2
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(),
                                                  b.state_dict().values()))
    (tmp_path / "full" / "volume_model.pt").write_bytes(b"broken")
    with pytest.raises(ValueError, match="not the weights"):
        load_volume_model(tmp_path / "full")
    config = tmp_path / "v.yaml"
    config.write_text("kind: volumetric\nepochs: 1\nbatch_scenes: 2\nchannels: [4, 8, 8]\n")
    assert gqcnn(["train", str(config), "--dataset", str(volume_dataset), "--out",
                  str(tmp_path / "cli")]) == 0
    assert "volumetric network" in capsys.readouterr().err
    assert gqcnn(["train", str(config), "--dataset", str(smoke_dataset[0]), "--out",
                  str(tmp_path / "x")]) == 2
    assert "not a clutter dataset" in capsys.readouterr().err


@pytest.fixture(scope="module")
def volume_model(volume_dataset, tmp_path_factory):
    from gqcnn.volume_train import VolumeTrainConfig, train_volume

    out = tmp_path_factory.mktemp("volume_model") / "m"
    train_volume(VolumeTrainConfig(epochs=1, batch_scenes=2, channels=(4, 8, 8), threads=1),
                 volume_dataset, out)
    return out


def test_the_volumetric_policy_plans_clear_grasps_on_a_heap(volume_model, volume_dataset):
    """On a heap image (fused as the clutter protocol does), with every maximum admitted and the
    network's heads set to grasp straight down, the plan points down, is a proper rotation
    centred in the workspace whose opened gripper is clear in the volume, and reports its
    time; no maximum passes a threshold of 1."""
    import json

    from dexgen.common.transforms import look_at
    from dexgen.grasps.volume_sampling import clear_in_volume, free_space, gripper_points
    from dexgen.hardware.camera import Intrinsics
    from dexgen.meshes.intake import load_entry_mesh, read_manifest
    from dexgen.scene.heap import HeapConfig, HeapRenderer, sample_heap
    from gqcnn.volume_policy import VolumePolicy, VolumePolicyConfig

    manifest = json.loads((volume_dataset / "manifest.json").read_text())
    mesh_dir = manifest["meshes_dir"]
    entries = read_manifest(mesh_dir)
    heap = sample_heap(np.random.default_rng(3), mesh_dir, entries,
                       HeapConfig(kind="packed", objects=3, settle_time=0.5))
    meshes = [load_entry_mesh(mesh_dir, entries[i]) for i in heap.object_indices]
    X_WC = look_at(np.array([0.0, 0.0, 0.65]), np.zeros(3))
    intr = Intrinsics()
    depth, _ = HeapRenderer(meshes, heap.X_WO).render(X_WC, intr)
    policy = VolumePolicy(volume_model, VolumePolicyConfig(threshold=0.0, max_tests=100_000))
    # a network too briefly trained to point anywhere: its heads set to grasp straight down
    # (half a turn about x_W), so that clear grasps exist among the maxima
    with torch.no_grad():
        policy.net.heads.weight.zero_()
        policy.net.heads.bias.copy_(torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0, 0.3]))
    plan = policy.plan([depth], intr, [X_WC])
    assert plan.found and plan.maxima > 0
    R = plan.X_WG[:3, :3]
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.isclose(np.linalg.det(R), 1)
    assert np.all(np.abs(plan.X_WG[:2, 3]) < 0.15) and 0 < plan.X_WG[2, 3] < 0.3
    assert np.allclose(plan.X_WG[:3, 2], [0, 0, -1], atol=1e-6)
    vol = policy.fuse([depth], intr, [X_WC])
    points = gripper_points(policy.gripper, 0.05, vol.cfg.voxel / 2)
    assert clear_in_volume(vol, free_space(vol), plan.X_WG[None], points)[0]
    assert 0 <= plan.width <= policy.max_width
    assert plan.seconds["total"] >= plan.seconds["network"] > 0
    none = VolumePolicy(volume_model, VolumePolicyConfig(threshold=1.0)).plan(
        [depth], intr, [X_WC])
    assert not none.found


def test_clutter_runs_the_volumetric_policy(volume_model, smoke_model, tmp_path, capsys):
    from dexgen.meshes.procedural import generate_meshes
    from gqcnn.cli import main as gqcnn

    need("mujoco", "physics")
    generate_meshes(tmp_path / "held", 4, seed=77, family="convex")
    out = tmp_path / "report"
    assert gqcnn(["clutter", str(smoke_model), "--meshes", str(tmp_path / "held"), "--scene",
                  "packed", "--objects", "2", "--rounds", "1", "--policies", "random",
                  "--volume-model", str(volume_model), "--out", str(out)]) == 0
    assert "volumetric:" in capsys.readouterr().err
    assert "| volumetric |" in (out / "report.md").read_text()
    assert gqcnn(["clutter", str(smoke_model), "--meshes", str(tmp_path / "held"),
                  "--policies", "volumetric", "--rounds", "1"]) == 2
    assert "--volume-model" in capsys.readouterr().err


def test_plan_with_a_volumetric_model(volume_model, volume_dataset, tmp_path, capsys):
    """`dexgen snapshot --scene` fuses its image into the workspace's volume (the seen object
    surface at the zero crossing); `gqcnn plan` on it with a volumetric model: the camera pose
    from the snapshot's record, a JSON plan (a grasp in the workspace, or why none), the time spent;
    without the pose, or with a CEM flag, a clear error."""
    import json

    from dexgen.cli.main import main as dexgen
    from gqcnn.cli import main as gqcnn

    manifest = json.loads((volume_dataset / "manifest.json").read_text())
    snap = tmp_path / "snap"
    assert dexgen(["snapshot", manifest["meshes_dir"], "--scene", "packed", "--objects", "3",
                   "--out", str(snap)]) == 0
    # the snapshot's image fused into the workspace's volume: the seen object surface at its
    # zero crossing
    import cv2

    from dexgen.common.transforms import transform_points
    from dexgen.hardware.camera import Intrinsics
    from dexgen.scene.tsdf import TSDFVolume

    record = json.loads((snap / "snapshot.json").read_text())
    instances = cv2.imread(str(snap / "instances.png"), cv2.IMREAD_UNCHANGED)
    tsdf, weight = np.load(snap / "tsdf.npy")
    assert tsdf.shape == (40, 40, 40) and (snap / "tsdf.png").stat().st_size > 1000
    depth = np.load(snap / "depth.npy")
    seen = (instances > 0) & (depth > 0)
    p_C = Intrinsics(**record["intrinsics"]).deproject(depth)[seen]
    ijk = TSDFVolume.empty().voxel_of(transform_points(np.asarray(record["X_WC"]), p_C))
    ijk = ijk[np.all((ijk >= 0) & (ijk < 40), axis=1)]
    assert len(ijk) > 100
    at, w = tsdf[ijk[:, 0], ijk[:, 1], ijk[:, 2]], weight[ijk[:, 0], ijk[:, 1], ijk[:, 2]]
    assert np.mean(w > 0) > 0.9  # the rest read the sensor's holes
    assert np.mean(np.abs(at[w > 0]) < 0.5) > 0.9
    base = ["plan", str(volume_model), "--depth", str(snap / "depth.npy"), "--intrinsics",
            str(snap / "camera.intr")]
    capsys.readouterr()
    code = gqcnn([*base, "--camera-pose", str(snap / "snapshot.json")])
    plan = json.loads(capsys.readouterr().out)
    assert code == (0 if plan["found"] else 1)
    assert plan["seconds"]["total"] > 0
    if plan["found"]:
        assert np.all(np.abs(np.asarray(plan["X_WG"])[:2, 3]) <= 0.15)
    else:
        assert "no grasp found" in plan["message"]
    assert gqcnn(base) == 2
    assert "--camera-pose" in capsys.readouterr().err
    assert gqcnn([*base, "--camera-pose", str(snap / "snapshot.json"), "--iters", "2"]) == 2
    bad = tmp_path / "pose.json"
    bad.write_text("[[1, 0], [0, 1]]")
    assert gqcnn([*base, "--camera-pose", str(bad)]) == 2
    assert "rigid 4 x 4" in capsys.readouterr().err


def test_serve_a_volumetric_model(volume_model, tmp_path):
    """`gqcnn serve` with a volumetric model: /plan takes the camera pose as a file field and
    answers the plan the policy gives in process; without it a 422 naming camera_pose."""
    import httpx
    from test_serve import Server

    from dexgen.common.transforms import look_at
    from dexgen.hardware.camera import Intrinsics
    from gqcnn.serve import create_app
    from gqcnn.volume_policy import VolumePolicy

    intr = Intrinsics()
    depth = np.full((intr.height, intr.width), 0.6, np.float32)
    depth[200:280, 280:360] = 0.55
    X_WC = look_at(np.array([0.0, 0.0, 0.6]), np.zeros(3))
    buf = tmp_path / "d.npy"
    np.save(buf, depth)
    files = {"depth": buf.read_bytes(), "intrinsics": json.dumps(intr.to_dict()).encode()}
    s = Server(create_app(volume_model, queue_size=2))
    try:
        s.wait_ready()
        r = httpx.post(s.url + "/plan", files={**files, "camera_pose": json.dumps(
            X_WC.tolist()).encode()}, timeout=60)
        assert r.status_code == 200, r.text
        here = VolumePolicy(volume_model).plan([depth], intr, [X_WC])
        assert r.json()["found"] == here.found
        if here.found:
            assert np.allclose(r.json()["X_WG"], here.X_WG)
        bad = httpx.post(s.url + "/plan", files=files, timeout=60)
        assert bad.status_code == 422 and bad.json()["field"] == "camera_pose"
        assert httpx.get(s.url + "/model").json()["kind"] == "volumetric"
    finally:
        s.stop()
