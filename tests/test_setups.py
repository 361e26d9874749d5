"""Setups: one file for the gripper and the camera, loaded strictly, written into the
homes the pipeline reads, recorded in the dataset."""

import dataclasses
import json

import pytest

from dexgen.cli.main import main as dexgen
from dexgen.common.config import ConfigError, load_config
from dexgen.dataset.setups import SETUPS_DIR, apply_setup, load_setup, setup_from_json
from dexgen.dataset.unit import DatasetConfig

GOOD = """name: mine
gripper: {max_width: 0.07}
camera:
  intrinsics: {fx: 400.0, fy: 400.0, cx: 159.5, cy: 119.5, width: 320, height: 240}
  radius: [0.5, 0.6]
"""


def write(tmp_path, text, name="setup.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_shipped_setups_load_and_dexnet2_is_the_defaults():
    names = sorted(p.stem for p in SETUPS_DIR.glob("*.yaml"))
    assert {"dexnet2", "robotiq_d435"} <= set(names)
    assert apply_setup(DatasetConfig(), load_setup("dexnet2")) == DatasetConfig()
    other = load_setup("robotiq_d435")
    cfg = apply_setup(DatasetConfig(), other)
    assert cfg.labels.gripper.max_width == 0.085 and cfg.state.intrinsics.width == 848
    assert cfg.state.camera_radius == (0.4, 0.6) and cfg.labels.robust.finger_radius == 0.011
    assert cfg.on_policy.noise.sensor.baseline == 0.05 == cfg.view_noise.sensor.baseline
    assert setup_from_json(json.loads(json.dumps(other.to_json())), "x") == other


@pytest.mark.parametrize("text, message", [
    (GOOD + "lens: wide\n", r"setup.yaml: unknown key 'lens'"),
    (GOOD.replace("gripper: {max_width: 0.07}", "gripper: {max_width: 0.07, jaws: 2}"),
     r"unknown key 'gripper.jaws'"),
    (GOOD.replace("name: mine\n", ""), r"setup.yaml: missing required key 'name'"),
    (GOOD.replace("gripper: {max_width: 0.07}\n", ""), r"missing required key 'gripper'"),
    ("name: mine\ngripper: {}\ncamera: {radius: [0.5, 0.6]}\n",
     r"missing required key 'camera.intrinsics'"),
    (GOOD.replace("0.07", "-0.07"), r"'gripper.max_width' must be > 0"),
    (GOOD.replace("[0.5, 0.6]", "[0.6, 0.5]"), r"radius: the low end 0.6 is above"),
    (GOOD.replace("name: mine", "name: my setup!"), r"name must be letters"),
])
def test_a_bad_setup_file_names_the_key(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        load_setup(write(tmp_path, text))


def test_an_unknown_setup_name_lists_the_shipped_ones():
    with pytest.raises(ConfigError, match=r"no such setup file \(shipped setups: .*dexnet2"):
        load_setup("yumi_kinect")


def test_a_config_that_sets_what_the_setup_owns_is_refused(tmp_path):
    cfg_path = write(tmp_path, "labels: {gripper: {max_width: 0.04}}\n", "d.yaml")
    cfg = load_config(DatasetConfig, cfg_path)
    with pytest.raises(ConfigError, match=r"d.yaml: 'labels.gripper' is set by the setup "
                                          r"\(s.yaml, 'mine'\)"):
        apply_setup(cfg, load_setup(write(tmp_path, GOOD)), str(cfg_path), "s.yaml")
    # what the config sets to the setup's own value, or leaves alone, is fine
    same = dataclasses.replace(cfg, labels=dataclasses.replace(
        cfg.labels, gripper=dataclasses.replace(cfg.labels.gripper, max_width=0.07)))
    assert apply_setup(same, load_setup(write(tmp_path, GOOD))).labels.gripper.max_width == 0.07


def test_the_dexnet2_setup_gives_byte_for_byte_the_defaults_smoke_dataset(smoke_dataset,
                                                                          tmp_path, capsys):
    data, meshes = smoke_dataset
    cfg = dataclasses.replace(load_config(DatasetConfig, "configs/smoke.yaml"),
                              meshes_dir=str(meshes), shard_size=30)
    from dexgen.common.config import dump_config

    dump_config(cfg, tmp_path / "smoke.yaml")
    assert dexgen(["generate", str(tmp_path / "smoke.yaml"), "--out", str(tmp_path / "ds"),
                   "--setup", "dexnet2"]) == 0
    ref = json.loads((data / "manifest.json").read_text())
    got = json.loads((tmp_path / "ds" / "manifest.json").read_text())
    assert got["config"] == ref["config"] and got["setup"]["name"] == "dexnet2"
    assert "setup" not in ref
    assert [s["sha256"] for s in got["shards"]] == [s["sha256"] for s in ref["shards"]]
    assert got["views_sha256"] == ref["views_sha256"]
    for shard in ref["shards"]:
        assert (tmp_path / "ds" / shard["file"]).read_bytes() == \
            (data / shard["file"]).read_bytes()


def test_generate_with_a_bad_setup_exits_2_and_writes_nothing(tmp_path, capsys):
    bad = write(tmp_path, GOOD + "lens: wide\n")
    status = dexgen(["generate", "configs/smoke.yaml", "--setup", str(bad), "--out",
                     str(tmp_path / "out")])
    assert status == 2 and "unknown key 'lens'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_model_records_its_setup(smoke_model):
    from gqcnn.held_out import model_setup

    meta = json.loads((smoke_model / "model.json").read_text())
    assert meta["setup"]["name"] == "dexnet2"
    assert model_setup(smoke_model) == load_setup("dexnet2")


@pytest.mark.parametrize("change, reason", [
    ({"depth": 2.0}, "the median depth 2.000 m is outside the setup's camera distances 0.65-0.75"),
    ({"depth": 0.3, "fx": 300.0, "fy": 300.0},
     "the median depth 0.300 m is outside the setup's camera distances 0.65-0.75"),
])
def test_a_plan_on_an_image_that_does_not_fit_the_setup_exits_2_unless_told(
        smoke_model, tmp_path, capsys, change, reason):
    import numpy as np

    from dexgen.hardware.camera import Intrinsics
    from gqcnn.cli import main as gqcnn

    change = dict(change)
    depth_m = change.pop("depth", 0.7)
    intr = dataclasses.replace(Intrinsics(), **change)
    depth = np.full((intr.height, intr.width), depth_m, np.float32)
    depth[intr.height // 3: intr.height // 2, intr.width // 3: intr.width // 2] = depth_m - 0.03
    np.save(tmp_path / "depth.npy", depth)
    (tmp_path / "cam.json").write_text(json.dumps(intr.to_dict()))
    args = ["plan", str(smoke_model), "--depth", str(tmp_path / "depth.npy"), "--intrinsics",
            str(tmp_path / "cam.json"), "--num-seeds", "20", "--iters", "1"]
    assert gqcnn(args) == 2
    out, err = capsys.readouterr()
    assert out == "" and "does not fit the model's setup 'dexnet2'" in err and reason in err
    assert "--any-setup plans anyway" in err
    assert gqcnn(args + ["--any-setup"]) in (0, 1)  # planned: a grasp or "no grasp"
    assert json.loads(capsys.readouterr().out)["found"] in (True, False)


def test_show_setup_draws_each_shipped_setup(tmp_path, capsys):
    import matplotlib.image as mpimg

    for name in ("dexnet2", "robotiq_d435"):
        out = tmp_path / f"{name}.png"
        assert dexgen(["show-setup", name, "--out", str(out)]) == 0
        assert mpimg.imread(out).shape[1] > 1000
        assert f"setup '{name}'" in capsys.readouterr().err
    assert dexgen(["show-setup", "nothing", "--out", str(tmp_path / "x.png")]) == 2
    assert "no such setup file" in capsys.readouterr().err and not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("window", [None, 0.128])
def test_metric_crops_of_a_grasp_agree_across_camera_distances(window):
    """A box's grasp seen from 0.5 m and 0.75 m (and through two focal lengths): with a metric
    window the crops, less their centre depth, agree within 0.5 mm (mean absolute difference
    over the 32 x 32 crop; measured 0.09 mm, the resampling of a 1.9x smaller image at the
    box's edges); Dex-Net's pixel crops show the box at two sizes: 4.6 mm."""
    import numpy as np
    import trimesh

    from dexgen.common.transforms import look_at, make_pose, rot_z
    from dexgen.grasps.project import ProjectionConfig, grasp_crops, project_grasps
    from dexgen.hardware.camera import Intrinsics
    from dexgen.scene.render import DepthRenderer

    box = np.array([0.03, 0.05, 0.03])
    X_WO = make_pose(rot_z(0.4), [0.0, 0.0, box[2] / 2])
    renderer = DepthRenderer(trimesh.creation.box(extents=box))
    cfg = ProjectionConfig(crop_window=window)
    crops = []
    for height, fx in ((0.5, 525.0), (0.75, 400.0)):
        intr = Intrinsics(fx=fx, fy=fx)
        X_WC = look_at([0.0, 0.0, height], [0.0, 0.0, 0.0])
        depth, mask = renderer.render(X_WO, X_WC, intr)
        ig = project_grasps(np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0]]), X_WO, X_WC, intr,
                            0.05, np.ones_like(mask), cfg)
        assert len(ig.index) == 1
        crop = grasp_crops(depth, ig, cfg, intr.fx)[0, :, :, 0]
        crops.append(crop - crop[15:17, 15:17].mean())
    diff = float(np.abs(crops[0] - crops[1]).mean())
    if window is None:
        assert diff > 0.002, diff
    else:
        assert diff < 0.0005, diff


def test_evaluate_takes_the_models_setup_or_another(smoke_model, tmp_path):
    """By default the trials use the model's setup; --setup takes another setup's camera and
    gripper (the crops stay the model's)."""
    from dexgen.meshes.procedural import generate_meshes
    from gqcnn.evaluate import EvalConfig, evaluate
    from gqcnn.policy import PolicyConfig

    generate_meshes(tmp_path / "heldout", 1, seed=11)
    policy = PolicyConfig(num_gmm_samples=20, num_iters=1)
    own = evaluate(smoke_model, tmp_path / "heldout", tmp_path / "a",
                   EvalConfig(trials=1, policy=policy))
    other = evaluate(smoke_model, tmp_path / "heldout", tmp_path / "b",
                     EvalConfig(trials=1, policy=policy, setup="robotiq_d435"))
    assert own["setup"] == "dexnet2" and other["setup"] == "robotiq_d435"
    assert (own["camera"]["width"], own["opening"]) == (640, 0.05)
    assert (other["camera"]["width"], other["opening"]) == (848, 0.085)
    assert own["trials_run"] == other["trials_run"] == 1


def test_the_policy_plans_with_metric_crops():
    """The CEM policy with a metric crop window (its seeds, its resampled grasps and their
    crops): a plan on the box scene, through the box."""
    import torch
    from box_scene import box_scene

    from dexgen.grasps.project import ProjectionConfig
    from dexgen.hardware.camera import Intrinsics
    from gqcnn.model import GraspQualityModel, Normalization, build_model
    from gqcnn.policy import CEMPolicy, PolicyConfig

    torch.manual_seed(0)
    model = GraspQualityModel(build_model("small"), "small",
                              Normalization(0.6, 0.02, 0.6, 0.03), 0.002)
    scene = box_scene()
    cfg = dataclasses.replace(PolicyConfig(num_iters=2),
                              projection=ProjectionConfig(crop_window=0.128))
    plan = CEMPolicy(model, cfg).plan(scene["depth"], Intrinsics(), 0, scene["mask"])
    assert plan.found and scene["mask"][round(plan.row), round(plan.col)]
    assert plan.crop.shape == (32, 32, 1)


def test_an_opening_changes_only_the_setups_opening(smoke_model, tmp_path):
    """--opening keeps the setup's jaws and palm (a robotiq model stays a robotiq gripper)."""
    import shutil

    from gqcnn.planner import Planner

    robotiq = load_setup("robotiq_d435")
    copy = tmp_path / "model"
    shutil.copytree(smoke_model, copy)
    meta = json.loads((copy / "model.json").read_text())
    meta["setup"] = robotiq.to_json()
    (copy / "model.json").write_text(json.dumps(meta))
    assert Planner(copy).cfg.sampler.gripper == robotiq.gripper
    narrow = Planner(copy, opening=0.05).cfg.sampler.gripper
    assert narrow == dataclasses.replace(robotiq.gripper, max_width=0.05)
    assert Planner(copy).cfg.projection.crop_window == robotiq.crop_window


def test_bad_depth_arrays_are_input_errors(smoke_model):
    import numpy as np

    from dexgen.hardware.camera import Intrinsics
    from gqcnn.planner import InputError, Names, Planner

    planner = Planner(smoke_model)
    mask = np.ones((480, 640), bool)
    for depth, words in ((np.zeros(640), "(H, W) or (H, W, 1)"),
                         (np.full((480, 640), 700.0), "metres"),
                         (np.full((480, 640), "a"), "d.npy")):
        with pytest.raises(InputError, match=words.replace("(", r"\(").replace(")", r"\)")):
            planner.check(depth, Intrinsics(), mask, Names("d.npy"))


def test_evaluate_keeps_the_configs_own_camera_unless_given_a_setup(smoke_model, tmp_path):
    from dexgen.meshes.procedural import generate_meshes
    from dexgen.scene.state import StateConfig
    from gqcnn.evaluate import EvalConfig, evaluate
    from gqcnn.policy import PolicyConfig

    generate_meshes(tmp_path / "heldout", 1, seed=11)
    cfg = EvalConfig(trials=1, policy=PolicyConfig(num_gmm_samples=20, num_iters=1),
                     state=StateConfig(camera_radius=(0.6, 0.62)))
    kept = evaluate(smoke_model, tmp_path / "heldout", tmp_path / "a", cfg)
    assert kept["camera_radius"] == [0.6, 0.62]
    other = evaluate(smoke_model, tmp_path / "heldout", tmp_path / "b",
                     dataclasses.replace(cfg, setup="robotiq_d435"))
    assert other["camera_radius"] == [0.4, 0.6]


def test_another_cameras_image_is_resampled_to_the_models_focal_lengths(smoke_model):
    """A box seen by a camera of other focal lengths and size: resampled to the setup's
    focal lengths it matches a render through the resampled intrinsics (nearest pixels: within
    1 mm on 97 % of the pixels), and the plan made on it maps back to the image's own pixels,
    where its centre, angle and depth give the same 3-D grasp."""
    import numpy as np
    import trimesh

    from dexgen.common.transforms import look_at, make_pose
    from dexgen.hardware.camera import Intrinsics
    from dexgen.image_sampler.candidates import grasp_pose
    from dexgen.image_sampler.resample import resample_to_focal
    from dexgen.scene.render import DepthRenderer
    from gqcnn.model import GraspQualityModel
    from gqcnn.planner import in_source_pixels
    from gqcnn.policy import CEMPolicy

    box = trimesh.creation.box(extents=[0.03, 0.07, 0.04])
    X_WO = make_pose(np.eye(3), [0.0, 0.0, 0.02])
    X_WC = look_at([0.05, 0.02, 0.7], [0.0, 0.0, 0.0])
    source = Intrinsics(fx=446.8, fy=433.0, cx=423.5, cy=239.5, width=848, height=480)
    renderer = DepthRenderer(box)
    depth, mask = renderer.render(X_WO, X_WC, source)
    d, intr, m = resample_to_focal(depth, source, 525.0, 525.0, mask)
    assert abs(intr.fx - 525.0) < 1.0 and abs(intr.fy - 525.0) < 1.0
    assert d.shape == (intr.height, intr.width) == m.shape
    direct, direct_mask = renderer.render(X_WO, X_WC, intr)
    close = np.abs(d - direct) < 1e-3
    assert close.mean() > 0.97 and np.mean(m == direct_mask) > 0.97
    policy = CEMPolicy(GraspQualityModel.load(smoke_model))
    resampled = policy.plan(d, intr, 0, m)
    assert resampled.found
    back = in_source_pixels(resampled, source, intr)
    X = grasp_pose(back.row, back.col, back.angle, back.depth, source)
    assert np.linalg.norm(X[:3, 3] - resampled.X_CG[:3, 3]) < 2e-3
    assert abs(X[:3, 0] @ resampled.X_CG[:3, 0]) > np.cos(np.radians(3))
    assert mask[int(round(back.row)), int(round(back.col))]


def test_a_plan_on_another_cameras_image_comes_back_in_its_pixels(smoke_model, tmp_path, capsys,
                                                                  caplog):
    """`gqcnn plan` on a D435-like image of a box at the model's distance: resampled (said in
    the log), planned, and the grasp centre reported in the image's own pixels, on the box."""
    import numpy as np
    import trimesh

    from dexgen.common.transforms import look_at, make_pose
    from dexgen.hardware.camera import Intrinsics
    from dexgen.scene.render import DepthRenderer
    from gqcnn.cli import main as gqcnn

    source = Intrinsics(fx=446.8, fy=433.0, cx=423.5, cy=239.5, width=848, height=480)
    depth, mask = DepthRenderer(trimesh.creation.box(extents=[0.03, 0.07, 0.04])).render(
        make_pose(np.eye(3), [0.0, 0.0, 0.02]), look_at([0.0, 0.03, 0.7], [0.0, 0.0, 0.0]),
        source)
    np.save(tmp_path / "depth.npy", depth)
    (tmp_path / "cam.json").write_text(json.dumps(source.to_dict()))
    with caplog.at_level("INFO", logger="gqcnn.planner"):
        assert gqcnn(["plan", str(smoke_model), "--depth", str(tmp_path / "depth.npy"),
                      "--intrinsics", str(tmp_path / "cam.json")]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert "resampled to the setup's focal lengths" in caplog.text
    assert "fx = 446.8 px" in caplog.text
    assert mask[int(round(plan["row"])), int(round(plan["col"]))]
