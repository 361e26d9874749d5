"""The CEM policy on rendered scenes: a box on the table, seen from above by a Primesense camera;
holes; noise; bad inputs; the ``gqcnn plan`` command (and its ``--config``). The sampler's pieces
are tested in ``test_sampling.py``.

The GQ-CNN is the untrained 'small' network (seeded): it scores, but without training its choice
among the candidates is arbitrary, so the box checks test what the sampler and the opening
guarantee (the centre on the box, the width, the axis across the short side within the friction
cone), and a narrow cone (mu = 0.2) for the axis direction. A model the suite trains on the smoke
dataset checks the axis to 15 degrees.
"""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
import torch
from box_scene import BOX, INTR, OPENING, axis_error_deg, box_scene, with_holes

from dexgen.common.transforms import invert, transform_points
from dexgen.grasps.project import ImageGrasps, ProjectionConfig, grasp_crops
from dexgen.hardware.camera import Intrinsics
from dexgen.image_sampler.depth_image import check_depth_image, inpaint_depth
from dexgen.image_sampler.sampling import (
    SamplerConfig,
    sample_antipodal_filled,
    sample_antipodal_image,
)
from dexgen.scene.noise import apply_depth_noise
from dexgen.scene.sensor import apply_sensor_noise
from gqcnn.cli import main
from gqcnn.model import GraspQualityModel, Normalization, build_model
from gqcnn.policy import (
    CEMPolicy,
    PolicyConfig,
    grasp_pose,
    plan_grasp,
)

CONE_DEG = math.degrees(math.atan(0.8))  # the sampling friction cone


@pytest.fixture(scope="module")
def scene():
    return box_scene()


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return GraspQualityModel(build_model("small"), "small", Normalization(0.6, 0.02, 0.6, 0.02))


@pytest.fixture(scope="module")
def policy(model):
    return CEMPolicy(model)


def _noisy(depth: np.ndarray, seed: int = 0) -> np.ndarray:
    """The Gaussian-process noise of Dex-Net 2.0's training images (sigma 5 mm); the gamma depth
    scale (a global error of ~3 %, 2 cm at 0.65 m) is left out so the 3-D checks stay exact."""
    return apply_depth_noise(depth, np.random.default_rng(seed), gamma_shape=1e12,
                             gamma_scale=1e-12, gp_prob=1.0)


def _check_box_plan(result, scene, max_axis_error_deg: float, z_tol: float = 0.0) -> None:
    assert result.found, result.reason
    r, c = int(round(result.row)), int(round(result.col))
    assert scene["mask"][r, c], "the grasp centre is not on the box"
    assert 0 < result.width <= OPENING
    assert axis_error_deg(result.angle, scene["short_angle"]) <= max_axis_error_deg
    # The 3-D centre lies inside the box's footprint, not above its top (up to the noise of the
    # depth reading at the centre pixel: an error of z_tol along the pixel's ray moves the point
    # sideways by z_tol times the ray's slope, the camera looking straight down).
    p_O = transform_points(invert(scene["X_WO"]) @ scene["X_WC"], result.X_CG[:3, 3])
    slope = math.hypot((result.col - INTR.cx) / INTR.fx, (result.row - INTR.cy) / INTR.fy)
    xy_tol = 1e-3 + z_tol * slope
    assert abs(p_O[0]) <= BOX[0] / 2 + xy_tol and abs(p_O[1]) <= BOX[1] / 2 + xy_tol
    assert p_O[2] <= BOX[2] / 2 + z_tol


# --- the network and the policy ----------------------------------------------------------------


def test_plan_on_box(scene, policy):
    for seed in range(3):
        result = policy.plan(scene["depth"], INTR, seed)
        # Across the short side (the long one cannot fit): within the friction cone (38.7
        # degrees) of the faces' normals, plus the corners' rounded normals.
        _check_box_plan(result, scene, CONE_DEG + 10.0)
        assert result.num_evaluations == 250 + 3 * 50 and result.iterations == 3


def test_plan_axis_with_a_narrow_cone(scene, model):
    cfg = PolicyConfig(sampler=SamplerConfig(friction_coef=0.2))  # a cone of 11.3 degrees
    pol = CEMPolicy(model, cfg)
    errors = []
    for seed in range(4):
        result = pol.plan(scene["depth"], INTR, seed, scene["mask"])
        _check_box_plan(result, scene, 20.0)
        errors.append(axis_error_deg(result.angle, scene["short_angle"]))
    assert np.median(errors) <= 15.0


def test_trained_network_grasps_across_the_short_side(scene, trained_model):
    """With a trained GQ-CNN (the suite's, trained on the smoke dataset) the chosen axis is close
    to the box's short side, not just inside the friction cone (untrained networks miss it by up
    to 35 degrees on these seeds)."""
    pol = CEMPolicy(GraspQualityModel.load(trained_model))
    for seed in range(3):
        for depth in (scene["depth"], _noisy(scene["depth"], seed)):
            _check_box_plan(pol.plan(depth, INTR, seed), scene, 15.0, z_tol=0.015)


def test_plan_with_a_single_seed(scene, model):
    cfg = PolicyConfig(sampler=SamplerConfig(num_samples=1), num_gmm_samples=2)
    result = CEMPolicy(model, cfg).plan(scene["depth"], INTR, 0, scene["mask"])
    assert result.found and result.iterations == 3 and result.num_evaluations <= 7
    assert scene["mask"][round(result.row), round(result.col)]


def test_plan_pose_and_crop(scene, policy):
    result = policy.plan(scene["depth"], INTR, 3)
    X = result.X_CG
    np.testing.assert_allclose(X[:3, :3].T @ X[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(X[:3, :3]) == pytest.approx(1.0)
    np.testing.assert_allclose(X[:3, 2], [0, 0, 1])  # top-down along the view
    uv = INTR.project(X[:3, 3])
    np.testing.assert_allclose(uv, [result.col, result.row], atol=1e-9)
    assert X[2, 3] == pytest.approx(result.depth)
    # The closing axis seen in the image is the plan's angle.
    tip = INTR.project(X[:3, 3] + 0.01 * X[:3, 0])
    assert axis_error_deg(math.atan2(tip[1] - uv[1], tip[0] - uv[0]), result.angle) < 1e-6
    np.testing.assert_allclose(grasp_pose(result.row, result.col, result.angle, result.depth,
                                          INTR), X)
    # The crop is exactly the training crop of this grasp.
    ig = ImageGrasps(np.arange(1), np.array([result.row]), np.array([result.col]),
                     np.array([result.angle]), np.array([result.depth]),
                     np.array([result.width_px]))
    np.testing.assert_array_equal(result.crop, grasp_crops(scene["depth"], ig,
                                                           ProjectionConfig())[0])
    assert result.width_px == pytest.approx(OPENING * INTR.fx / result.depth)


def test_same_seed_same_plan(scene, model, policy):
    a = policy.plan(scene["depth"], INTR, 7, scene["mask"])
    b = plan_grasp(model, scene["depth"], INTR, np.random.default_rng(7), scene["mask"])
    assert a.to_dict() == b.to_dict()
    np.testing.assert_array_equal(a.crop, b.crop)
    c = policy.plan(scene["depth"], INTR, 8, scene["mask"])
    assert c.to_dict() != a.to_dict()


def test_plan_filled_is_plan_on_the_inpainted_image(scene, policy):
    """A caller that inpaints once (the evaluation) gets the plan of ``plan`` from
    ``plan_filled`` and the seeds of the sampler from the same filled image."""
    holes = with_holes(scene["depth"])
    d, m = check_depth_image(holes, INTR, scene["mask"])
    filled = inpaint_depth(d, policy.cfg.sampler.inpaint_scale)
    for mask in (None, m):
        a = policy.plan(holes, INTR, 5, mask)
        b = policy.plan_filled(filled, INTR, np.random.default_rng(5), mask, observed=d > 0)
        assert a.found and a.to_dict() == b.to_dict()
        np.testing.assert_array_equal(a.crop, b.crop)
    c = sample_antipodal_filled(filled, INTR, np.random.default_rng(1), m, policy.cfg.sampler,
                                observed=d > 0)
    ref = sample_antipodal_image(holes, INTR, np.random.default_rng(1), scene["mask"],
                                 policy.cfg.sampler)
    np.testing.assert_array_equal(c.p1, ref.p1)
    np.testing.assert_array_equal(c.depth, ref.depth)
    empty = policy.plan_filled(filled, INTR, 0, np.zeros_like(m))
    assert not empty.found and "mask is empty" in empty.reason

def test_plan_with_holes_and_table(scene, policy):
    holes = with_holes(scene["depth"])
    assert holes.shape == (480, 640, 1) and np.isnan(holes).any() and (holes == 0).any()
    for mask in (None, scene["mask"]):
        result = policy.plan(holes, INTR, 0, mask)
        _check_box_plan(result, scene, CONE_DEG + 10.0)


def test_noisy_image_smooths_more_and_stays_on_the_box(scene, policy):
    """Dex-Net's training noise (sigma 5 mm, sqrt(2) px) makes edges everywhere at 1 px of
    smoothing; the sampler smooths more and keeps its candidates on the box, with no mask."""
    noisy = _noisy(scene["depth"])
    cands = sample_antipodal_image(noisy, INTR, np.random.default_rng(0))
    assert cands.smoothing_px > 1.0 and len(cands) == 250
    assert scene["mask"][np.round(cands.row).astype(int), np.round(cands.col).astype(int)].all()
    assert np.all(cands.width <= OPENING)
    result = policy.plan(noisy, INTR, 0)
    _check_box_plan(result, scene, CONE_DEG + 20.0, z_tol=0.015)  # 3 sigma of the noise


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sensor_noised_box_plans_through_its_short_side(scene, policy, seed):
    """The structured-light sensor model (axial noise, quantised disparity, holes along the
    edges and in the projector's shadow) on the box: a plan across its short side."""
    noisy = apply_sensor_noise(scene["depth"], INTR, np.random.default_rng(seed))
    assert (noisy == 0).sum() > 100  # the model did punch holes along the box's edges
    for mask in (None, scene["mask"]):
        _check_box_plan(policy.plan(noisy, INTR, seed, mask), scene, CONE_DEG + 10.0,
                        z_tol=0.005)


def test_no_grasp_is_a_result(scene, policy, model):
    # Antipodal pairs but no centre inside a 300 px margin: a result naming what is required.
    narrow = CEMPolicy(model, PolicyConfig(sampler=SamplerConfig(border_margin_px=300)))
    result = narrow.plan(scene["depth"], INTR, 0)
    assert not result.found and "inside the image margin" in result.reason
    assert "clear of the observed surface" in result.reason
    table = np.full((480, 640), 0.7, np.float32)
    result = policy.plan(table, INTR, 0)
    assert not result.found and result.reason.startswith("no grasp found")
    assert json.loads(result.to_json())["found"] is False
    empty = policy.plan(scene["depth"], INTR, 0, np.zeros((480, 640), bool))
    assert not empty.found and "mask is empty" in empty.reason


@pytest.mark.parametrize("depth, intr, mask, message", [
    (np.zeros((480, 640, 3)), INTR, None, "must be (H, W) or (H, W, 1)"),
    (np.zeros(640), INTR, None, "must be (H, W) or (H, W, 1)"),
    (np.full((480, 640), np.nan), INTR, None, "no finite value"),
    (np.zeros((480, 640)), INTR, None, "no positive depth"),
    (np.full((480, 640), 0.6), Intrinsics(width=320, height=240), None, "320 x 240"),
    (np.full((480, 640), 0.6), INTR, np.ones((240, 320)), "mask must be (H, W)"),
    (np.full((480, 640), 650.0), INTR, None, "metres"),
])
def test_bad_inputs_raise(policy, depth, intr, mask, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        policy.plan(depth, intr, 0, mask)


# --- the command -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def files(tmp_path_factory, scene, model):
    d = tmp_path_factory.mktemp("plan")
    model.save(d / "model")
    np.save(d / "depth.npy", with_holes(scene["depth"]))
    cv2.imwrite(str(d / "mask.png"), scene["mask"].astype(np.uint8) * 255)
    (d / "camera.json").write_text(json.dumps(INTR.to_dict()))
    intr = {"_frame": "primesense_overhead", "_fx": INTR.fx, "_fy": INTR.fy, "_cx": INTR.cx,
            "_cy": INTR.cy, "_skew": 0.0, "_height": INTR.height, "_width": INTR.width,
            "_K": INTR.K.tolist()}
    (d / "primesense.intr").write_text(json.dumps(intr))
    return d


def _plan_cli(capsys, files, *extra):
    status = main(["plan", str(files / "model"), "--depth", str(files / "depth.npy"),
                   "--intrinsics", str(files / "camera.json"), *map(str, extra)])
    out, err = capsys.readouterr()
    return status, out, err


def test_cli_plans_and_draws(capsys, files, scene):
    out_png = files / "plan.png"
    status, out, err = _plan_cli(capsys, files, "--segmask", files / "mask.png", "--out",
                                 out_png)
    assert status == 0, err
    plan = json.loads(out)
    assert plan["found"] and scene["mask"][round(plan["row"]), round(plan["col"])]
    assert plan["width"] <= OPENING and np.array(plan["X_CG"]).shape == (4, 4)
    image = cv2.imread(str(out_png))
    assert image.shape == (480, 640, 3) and (image[..., 1] > image[..., 0] + 100).any()
    # A gqcnn .intr file gives the same plan.
    status = main(["plan", str(files / "model"), "--depth", str(files / "depth.npy"),
                   "--intrinsics", str(files / "primesense.intr"), "--segmask",
                   str(files / "mask.png")])
    out_intr, _ = capsys.readouterr()
    assert status == 0 and json.loads(out_intr) == plan


def test_cli_bad_inputs_exit_with_a_message(capsys, files, tmp_path):
    np.save(tmp_path / "rgb.npy", np.zeros((480, 640, 3), np.float32))
    np.save(tmp_path / "nan.npy", np.full((480, 640), np.nan, np.float32))
    np.save(tmp_path / "zero.npy", np.zeros((480, 640), np.float32))
    (tmp_path / "small.json").write_text(json.dumps(Intrinsics(width=320, height=240).to_dict()))
    cv2.imwrite(str(tmp_path / "small.png"), np.ones((240, 320), np.uint8))
    depth, intr, model = files / "depth.npy", files / "camera.json", files / "model"
    cases = [
        ([model, "--depth", tmp_path / "rgb.npy", "--intrinsics", intr], "(H, W) or (H, W, 1)"),
        ([model, "--depth", tmp_path / "nan.npy", "--intrinsics", intr], "no finite value"),
        ([model, "--depth", tmp_path / "zero.npy", "--intrinsics", intr], "no positive depth"),
        ([model, "--depth", depth, "--intrinsics", tmp_path / "small.json"], "small.json"),
        ([model, "--depth", depth, "--intrinsics", intr, "--segmask", tmp_path / "small.png"],
         "small.png"),
        ([model, "--depth", tmp_path / "missing.npy", "--intrinsics", intr], "missing.npy"),
        ([tmp_path / "nomodel", "--depth", depth, "--intrinsics", intr], "nomodel"),
        ([model, "--depth", depth, "--intrinsics", tmp_path / "none.intr"], "none.intr"),
        ([model, "--depth", tmp_path / "km.npy", "--intrinsics", intr], "kilometres"),
    ]
    np.save(tmp_path / "km.npy", np.full((480, 640), 0.0007, np.float32))
    np.save(tmp_path / "empty.npy", np.zeros((0, 0), np.float32))
    np.save(tmp_path / "pickled.npy", np.array([{"depth": 1}], dtype=object), allow_pickle=True)
    (tmp_path / "text.npy").write_text("0.7 0.7 0.7\n")
    (tmp_path / "text.png").write_text("not an image\n")
    cases += [
        ([model, "--depth", tmp_path / "empty.npy", "--intrinsics", intr], "empty.npy"),
        ([model, "--depth", tmp_path / "pickled.npy", "--intrinsics", intr],
         "pickled.npy: cannot read the depth image"),
        ([model, "--depth", tmp_path / "text.npy", "--intrinsics", intr],
         "text.npy: cannot read the depth image"),
        ([model, "--depth", depth, "--intrinsics", intr, "--segmask", tmp_path / "text.png"],
         "text.png: cannot read the mask image"),
    ]
    good = Intrinsics().to_dict()
    for name, change, message in (("inf", {"fx": "inf"}, "'fx' must be a finite number"),
                                  ("nan", {"cx": "nan"}, "'cx' must be a finite number"),
                                  ("null", {"fy": None}, "'fy' must be a number, got None"),
                                  ("far", {"cx": 1e6}, "'cx' must be >= -100000"),
                                  ("off", {"cy": 900.0}, "'cy' = 900 lies outside"),
                                  ("half", {"width": 640.5}, "'width' must be an integer")):
        text = json.dumps({**good, **change}).replace('"inf"', "Infinity").replace(
            '"nan"', "NaN")
        (tmp_path / f"{name}.json").write_text(text)
        cases.append(([model, "--depth", depth, "--intrinsics", tmp_path / f"{name}.json"],
                      message))
    (tmp_path / "list.json").write_text("[1, 2]")
    cases.append(([model, "--depth", depth, "--intrinsics", tmp_path / "list.json"],
                  "must be a JSON object"))
    for args, message in cases:
        status = main(["plan", *map(str, args)])
        out, err = capsys.readouterr()
        assert status == 2 and out == "", (args, err)
        assert err.startswith("gqcnn: error: ") and message in err, (args, err)
        assert "Traceback" not in err


def test_cli_no_grasp(capsys, files, tmp_path):
    np.save(tmp_path / "table.npy", np.full((480, 640), 0.7, np.float32))
    status = main(["plan", str(files / "model"), "--depth", str(tmp_path / "table.npy"),
                   "--intrinsics", str(files / "camera.json"), "--out",
                   str(tmp_path / "none.png")])
    out, _ = capsys.readouterr()
    assert status == 1 and json.loads(out)["found"] is False
    assert (tmp_path / "none.png").is_file()


def test_cli_config_file(capsys, files, tmp_path):
    """``--config`` takes a partial PolicyConfig YAML (the rest default); flags override it; an
    unknown key or a bad value exits 2 naming the key or the file."""
    partial = tmp_path / "policy.yaml"
    partial.write_text("sampler: {num_samples: 100}\nnum_gmm_samples: 20\n")
    status, out, err = _plan_cli(capsys, files, "--config", partial)
    assert status == 0, err
    plan = json.loads(out)
    assert plan["num_candidates"] <= 100 and plan["num_evaluations"] <= 100 + 3 * 20
    assert plan["iterations"] == 3
    status, out, err = _plan_cli(capsys, files, "--config", partial, "--iters", 1,
                                 "--num-seeds", 30, "--opening", 0.045)
    assert status == 0, err
    plan = json.loads(out)
    assert plan["iterations"] == 1 and plan["num_evaluations"] <= 30 + 20
    assert plan["width"] <= 0.045 and plan["width_px"] == pytest.approx(
        0.045 * INTR.fx / plan["depth"])
    for text, message in (("sampler: {num_samples: 100, bogus: 1}\n", "'sampler.bogus'"),
                          ("num_iterations: 2\n", "'num_iterations'"),
                          ("sampler: {num_samples: 0}\n", "'sampler.num_samples' must be >= 1"),
                          ("sampler: [1, 2]\n", "'sampler'")):
        bad = tmp_path / "bad.yaml"
        bad.write_text(text)
        status, out, err = _plan_cli(capsys, files, "--config", bad)
        assert status == 2 and out == "", err
        assert err.startswith("gqcnn: error: ") and message in err and "bad.yaml" in err, err
        assert "Traceback" not in err
    status, _, err = _plan_cli(capsys, files, "--config", tmp_path / "missing.yaml")
    assert status == 2 and "missing.yaml" in err
