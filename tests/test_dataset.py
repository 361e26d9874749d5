"""Dataset generation: shards, projection, determinism across workers and backends, resume."""

import dataclasses
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from extras import need

from dexgen.cli.main import main
from dexgen.common.config import load_config
from dexgen.common.transforms import look_at, make_pose
from dexgen.dataset.pipeline import DatasetConfig, generate_dataset
from dexgen.dataset.shards import (
    FIELDS,
    HAND_POSE,
    read_shard,
    read_view_image,
    read_views,
    sha256_file,
    write_shard,
)
from dexgen.grasps.project import ProjectionConfig, grasp_crops, project_grasps
from dexgen.hardware.camera import Intrinsics
from dexgen.meshes.procedural import generate_meshes
from dexgen.scene.render import DepthRenderer

DATA_FILES = ("shard_*.h5", "views.h5")


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    root = tmp_path_factory.mktemp("smoke")
    generate_meshes(root / "meshes", 5, seed=0)
    cfg = dataclasses.replace(load_config(DatasetConfig, "configs/smoke.yaml"),
                              meshes_dir=str(root / "meshes"))
    return root, cfg


def digests(folder: Path) -> dict[str, str]:
    return {p.name: sha256_file(p) for pat in DATA_FILES for p in sorted(folder.glob(pat))}


def test_shard_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    data = {k: rng.normal(size=(37, *shape)).astype(dtype) if dtype.startswith("float")
            else rng.integers(0, 5, size=(37, *shape)).astype(dtype)
            for k, (shape, dtype) in FIELDS.items()}
    digest = write_shard(tmp_path / "s.h5", data)
    assert digest == sha256_file(tmp_path / "s.h5")
    back = read_shard(tmp_path / "s.h5")
    assert set(back) == set(data)
    for k in data:
        assert back[k].dtype == data[k].dtype and np.array_equal(back[k], data[k])
    write_shard(tmp_path / "t.h5", data)
    assert sha256_file(tmp_path / "t.h5") == digest  # same data, same bytes


def test_projection_of_known_scene():
    box = trimesh.creation.box((0.03, 0.06, 0.03))
    X_WO = make_pose(np.eye(3), [0.0, 0.0, 0.015])
    X_WC = look_at([0.0, 0.0, 0.6], [0.0, 0.0, 0.0])  # straight down
    intr = Intrinsics()
    depth, mask = DepthRenderer(box).render(X_WO, X_WC, intr)
    centers = np.array([[0.0, 0.0, 0.0], [0.0, 0.01, 0.0]])
    axes = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    ig = project_grasps(centers, axes, X_WO, X_WC, intr, 0.05, mask, ProjectionConfig())
    assert ig.index.tolist() == [0, 1]
    # Camera frame: x_C = world -x... derive the expected pixels from the pose itself.
    p_C = np.linalg.inv(X_WC) @ np.array([0.0, 0.01, 0.015, 1.0])
    assert ig.depth[1] == pytest.approx(p_C[2]) and ig.depth[0] == pytest.approx(0.6 - 0.015)
    assert ig.col[0] == pytest.approx(intr.cx) and ig.row[0] == pytest.approx(intr.cy)
    assert ig.col[1] == pytest.approx(intr.fx * p_C[0] / p_C[2] + intr.cx)
    assert ig.row[1] == pytest.approx(intr.fy * p_C[1] / p_C[2] + intr.cy)
    x_C = np.linalg.inv(X_WC)[:3, :3] @ axes[0]
    assert np.tan(ig.angle[0]) == pytest.approx(x_C[1] / x_C[0], abs=1e-9)
    assert abs(ig.angle[1] - ig.angle[0]) == pytest.approx(np.pi / 2)
    assert ig.width_px[0] == pytest.approx(0.05 * intr.fx / 0.585)
    crops = grasp_crops(depth, ig, ProjectionConfig())
    assert crops.shape == (2, 32, 32, 1)
    # The box top (0.57 m away, 3 cm across the axis: ~28 px of 96, ~9 of 32) is in the middle
    # of crop 0, whose middle row runs along the axis: box top there, table (0.6 m) at the ends.
    mid = crops[0, 16, :, 0]
    assert np.allclose(mid[13:19], 0.57, atol=1e-4) and np.allclose(mid[:4], 0.6, atol=1e-4)
    col = crops[0, :, 16, 0]  # across the axis, along the box's 6 cm side: a longer run of top
    assert np.sum(np.isclose(col, 0.57, atol=1e-4)) > np.sum(np.isclose(mid, 0.57, atol=1e-4))


def test_workers_give_identical_datasets_and_inspect(smoke, capsys):
    root, cfg = smoke
    m1 = generate_dataset(cfg, root / "w1", workers=1)
    m2 = generate_dataset(cfg, root / "w2", workers=2)
    assert m1["datapoints"] > 50
    assert digests(root / "w1") == digests(root / "w2")
    strip = ("stage_seconds",)
    assert {k: v for k, v in m1.items() if k not in strip} == \
        {k: v for k, v in m2.items() if k not in strip}
    assert not (root / "w1" / ".units").exists()
    assert main(["inspect", str(root / "w1")]) == 0
    out = capsys.readouterr()
    assert f"{m1['datapoints']} datapoints" in out.out and "checksums verified" in out.err
    # Fields as Dex-Net's, one row per datapoint, labels consistent.
    d = read_shard(root / "w1" / m1["shards"][0]["file"])
    assert d["depth_ims_tf_table"].shape[1:] == (32, 32, 1)
    assert np.all(d["robust_ferrari_canny"] >= 0)
    assert np.all(np.abs(d["hand_poses"][:, HAND_POSE["angle"]]) <= np.pi / 2 + 1e-6)
    assert set(np.unique(d["obj_labels"])) <= set(range(5))
    # Named hand_poses columns agree with the camera intrinsics of each row.
    hp, intr = d["hand_poses"], d["camera_intrs"]
    assert np.allclose(hp[:, HAND_POSE["row_minus_cy"]], hp[:, HAND_POSE["row"]] - intr[:, 3],
                       atol=1e-3)
    assert np.allclose(hp[:, HAND_POSE["col_minus_cx"]], hp[:, HAND_POSE["col"]] - intr[:, 2],
                       atol=1e-3)
    # The view table's reader: one row per rendered view, every datapoint's view among them.
    views = read_views(root / "w1")
    assert len(views.image_labels) == m1["images"] and views.depth is None
    k = views.index(int(d["image_labels"][0]))
    assert views.obj_labels[k] == d["obj_labels"][0]
    assert np.allclose(views.camera_intrs[k], d["camera_intrs"][0])
    assert read_view_image(root / "w1", k) is None  # views were not stored
    # Same command again: nothing to do.
    assert generate_dataset(cfg, root / "w1", workers=1)["datapoints"] == m1["datapoints"]


def test_corrupted_and_truncated_shards_are_reported(smoke, capsys, tmp_path):
    root, cfg = smoke
    folder = tmp_path / "ds"
    generate_dataset(dataclasses.replace(cfg, shard_size=40), folder)
    shards = sorted(folder.glob("shard_*.h5"))
    assert len(shards) >= 2
    raw = bytearray(shards[0].read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    shards[0].write_bytes(bytes(raw))
    with open(shards[1], "r+b") as fh:
        fh.truncate(100)
    assert main(["inspect", str(folder)]) == 1
    err = capsys.readouterr().err
    assert shards[0].name in err and shards[1].name in err and "checksum" in err


def test_every_file_of_a_dataset_is_verified(smoke, capsys, tmp_path):
    """views.h5 has a checksum; a stray or duplicated shard, a shard listed twice and a
    malformed manifest are reported; a resumed generate refuses a damaged dataset."""
    import shutil

    root, cfg = smoke
    folder = tmp_path / "ds"
    cfg = dataclasses.replace(cfg, shard_size=40)
    manifest = generate_dataset(cfg, folder)
    assert manifest["views_sha256"] == sha256_file(folder / "views.h5")
    assert main(["inspect", str(folder)]) == 0
    capsys.readouterr()
    pristine = tmp_path / "pristine"
    shutil.copytree(folder, pristine)

    def reset():
        shutil.rmtree(folder)
        shutil.copytree(pristine, folder)

    raw = bytearray((folder / "views.h5").read_bytes())
    raw[len(raw) // 2] ^= 0x01
    (folder / "views.h5").write_bytes(bytes(raw))
    assert main(["inspect", str(folder)]) == 1
    assert "views.h5: checksum mismatch" in capsys.readouterr().err
    with pytest.raises(ValueError, match="complete but damaged"):
        generate_dataset(cfg, folder)
    reset()
    shutil.copy(folder / "shard_00000.h5", folder / "shard_00000 (copy).h5")
    (folder / "shard_00099.h5").write_bytes(b"stray")
    assert main(["inspect", str(folder)]) == 1
    err = capsys.readouterr().err
    assert "shard_00000 (copy).h5: not in the manifest (a copy of shard_00000.h5)" in err
    assert "shard_00099.h5: not in the manifest (a stray file)" in err
    reset()
    m = json.loads((folder / "manifest.json").read_text())
    m["shards"].append(m["shards"][0])
    (folder / "manifest.json").write_text(json.dumps(m))
    assert main(["inspect", str(folder)]) == 1
    assert "shard_00000.h5: listed twice" in capsys.readouterr().err
    for bad, message in (({}, "not a dexgen dataset manifest"),
                         ([], "not a dexgen dataset manifest"),
                         ({**m, "shards": {}}, "'shards' is missing or not a list"),
                         ({**m, "datapoints": "many"}, "'datapoints' is missing or not an integer"),
                         ({**m, "shards": [{"file": "../x.h5", "count": 1, "sha256": ""}]},
                          "shards\\[0\\].file must be a file name")):
        (folder / "manifest.json").write_text(json.dumps(bad))
        assert main(["inspect", str(folder)]) == 2
        err = capsys.readouterr().err
        assert "manifest.json" in err and "Traceback" not in err
        import re
        assert re.search(message, err), err


def test_killed_run_resumes_to_the_same_dataset(smoke, tmp_path):
    root, cfg = smoke
    reference = generate_dataset(cfg, tmp_path / "ref")
    cfg_path = tmp_path / "smoke.yaml"
    from dexgen.common.config import dump_config

    dump_config(cfg, cfg_path)
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "dexgen.cli.main", "generate", str(cfg_path),
                             "--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while time.time() < deadline:
        if len(list((out / ".units").glob("0*.npz"))) >= 2:
            break
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    units = sorted((out / ".units").glob("0*.npz"))
    assert 2 <= len(units) < 5 and not (out / "manifest.json").exists()
    with open(units[0], "r+b") as fh:  # a unit cut short is redone, not trusted
        fh.truncate(64)
    again = generate_dataset(cfg, out)
    assert again["datapoints"] == reference["datapoints"]
    assert digests(out) == digests(tmp_path / "ref")


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(c) for c in text.split()]


def _alive(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "\nState:\tZ" not in status


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_workers_end_with_a_killed_parent(smoke, tmp_path):
    root, cfg = smoke
    cfg_path = tmp_path / "smoke.yaml"
    from dexgen.common.config import dump_config

    dump_config(cfg, cfg_path)
    proc = subprocess.Popen([sys.executable, "-m", "dexgen.cli.main", "generate", str(cfg_path),
                             "--out", str(tmp_path / "ds"), "--workers", "2"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    workers: list[int] = []
    while time.time() < deadline and len(workers) < 2:
        workers = _children(proc.pid)
        time.sleep(0.01)
    assert len(workers) >= 2, "the pool's workers never started"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 20
    while time.time() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.05)
    assert not any(_alive(w) for w in workers)


def test_ray_backend_matches_process_pool(smoke, tmp_path):
    need("ray", "ray")
    root, cfg = smoke
    generate_dataset(cfg, tmp_path / "pool", workers=2)
    generate_dataset(cfg, tmp_path / "ray", workers=2, backend="ray")
    assert digests(tmp_path / "ray") == digests(tmp_path / "pool")
    manifest = json.loads((tmp_path / "ray" / "manifest.json").read_text())
    assert manifest["datapoints"] > 0


def test_changed_config_is_refused(smoke, tmp_path):
    root, cfg = smoke
    generate_dataset(cfg, tmp_path / "a")
    with pytest.raises(ValueError, match="another config"):
        generate_dataset(dataclasses.replace(cfg, views_per_pose=3), tmp_path / "a")
    h = hashlib.sha256((tmp_path / "a" / "manifest.json").read_bytes()).hexdigest()
    assert h
    # a field added since the dataset was made, at its default, is the same config (a manifest
    # without on_policy.physics_draws), and so is a removed one at its old default (one with
    # on_policy.robust_samples 0): complete for today's config, not "another config"
    path = tmp_path / "a" / "manifest.json"
    manifest = json.loads(path.read_text())
    del manifest["config"]["on_policy"]["physics_draws"]
    manifest["config"]["on_policy"]["robust_samples"] = 0
    path.write_text(json.dumps(manifest))
    assert generate_dataset(cfg, tmp_path / "a")["datapoints"] == manifest["datapoints"]
    with pytest.raises(ValueError, match="another config"):
        generate_dataset(dataclasses.replace(cfg, views_per_pose=3), tmp_path / "a")


def test_stored_views_read_back(smoke, tmp_path):
    root, cfg = smoke
    m = generate_dataset(dataclasses.replace(cfg, store_views=True, max_objects=2),
                         tmp_path / "sv")
    views = read_views(tmp_path / "sv", images=True)
    assert views.depth.shape == (m["images"], 480, 640) and views.mask.shape == views.depth.shape
    depth, mask = read_view_image(tmp_path / "sv", 1)
    assert np.array_equal(depth, views.depth[1]) and mask.dtype == bool and mask.any()
    assert np.all(depth[mask] > 0)
