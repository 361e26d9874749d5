"""The image antipodal sampler and the CEM policy on rendered scenes: a box on the table, seen from
above by a Primesense camera; holes; bad inputs; the ``gqcnn plan`` command.

The GQ-CNN is the untrained 'small' network (seeded): it scores, but without training its choice
among the candidates is arbitrary, so the box checks test what the sampler and the opening
guarantee (the centre on the box, the width, the axis across the short side within the friction
cone), and a narrow cone (mu = 0.2) for the axis direction. When the project's trained model is
present (``data/models/default``) the axis is also checked to 15 degrees with it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import trimesh

from dexgen.camera import Intrinsics
from dexgen.noise import apply_depth_noise
from dexgen.project import ImageGrasps, ProjectionConfig, grasp_crops, project_grasps
from dexgen.render import DepthRenderer
from dexgen.transforms import invert, look_at, make_pose, rot_z, transform_points
from gqcnn.cli import main
from gqcnn.model import GraspQualityModel, Normalization, build_model
from gqcnn.policy import (
    CEMPolicy,
    PolicyConfig,
    grasp_pose,
    inference_model,
    plan_grasp,
)
from gqcnn.sampling import (
    SamplerConfig,
    candidates_from_features,
    centre_depth,
    check_depth_image,
    depth_edges,
    inpaint_depth,
    sample_antipodal_image,
)

INTR = Intrinsics()  # Primesense, 640 x 480
BOX = np.array([0.03, 0.08, 0.03])  # the 8 cm side cannot fit the 5 cm opening
YAW = 0.5
OPENING = 0.05
TRAINED = Path(__file__).resolve().parents[1] / "data" / "models" / "default"
CONE_DEG = math.degrees(math.atan(0.8))  # the sampling friction cone


def _axis_error_deg(angle: np.ndarray, reference: float) -> np.ndarray:
    """Angle between undirected image axes, degrees in [0, 90]."""
    return np.degrees(np.abs((np.asarray(angle) - reference + np.pi / 2) % np.pi - np.pi / 2))


@pytest.fixture(scope="module")
def scene():
    X_WO = make_pose(rot_z(YAW), [0.02, -0.01, BOX[2] / 2])
    X_WC = look_at([0.0, 0.0, 0.65], [0.0, 0.0, 0.0])
    depth, mask = DepthRenderer(trimesh.creation.box(extents=BOX)).render(X_WO, X_WC, INTR)
    # The box's short side (object x) as an image grasp, by the dataset's projection.
    ig = project_grasps(np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0]]), X_WO, X_WC, INTR,
                        OPENING, np.ones_like(mask), ProjectionConfig())
    return {"depth": depth, "mask": mask, "X_WO": X_WO, "X_WC": X_WC,
            "short_angle": float(ig.angle[0])}


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return GraspQualityModel(build_model("small"), "small", Normalization(0.6, 0.02, 0.6, 0.02))


@pytest.fixture(scope="module")
def policy(model):
    return CEMPolicy(model)


def _holes(depth: np.ndarray, seed: int = 0) -> np.ndarray:
    """A sensor-like copy: 5 % dropped pixels (0), a NaN patch over the box edge and the table,
    a zero shadow band, as (H, W, 1)."""
    rng = np.random.default_rng(seed)
    d = depth.copy()
    d[rng.random(d.shape) < 0.05] = 0.0
    d[230:250, 300:330] = np.nan
    d[100:110, :] = 0.0
    return d[..., None]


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
    assert _axis_error_deg(result.angle, scene["short_angle"]) <= max_axis_error_deg
    # The 3-D centre lies inside the box's footprint, not above its top (up to the noise of the
    # depth reading at the centre pixel).
    p_O = transform_points(invert(scene["X_WO"]) @ scene["X_WC"], result.X_CG[:3, 3])
    assert abs(p_O[0]) <= BOX[0] / 2 + 1e-3 and abs(p_O[1]) <= BOX[1] / 2 + 1e-3
    assert p_O[2] <= BOX[2] / 2 + z_tol


# --- the sampler -------------------------------------------------------------------------------


def test_depth_edges_match_numpy_gradient(scene):
    depth = scene["depth"]
    edges, normals = depth_edges(depth, 0.0025, 1.0)
    smooth = cv2.GaussianBlur(depth, (0, 0), 1.0, borderType=cv2.BORDER_REPLICATE)
    g_row, g_col = np.gradient(smooth.astype(np.float64))
    mag = np.hypot(g_row, g_col)
    ref = np.argwhere(mag > 0.0025)
    assert len(ref) > 200 and np.array_equal(edges, ref)
    ref_n = np.stack([g_row, g_col], -1)[ref[:, 0], ref[:, 1]] / mag[ref[:, 0], ref[:, 1], None]
    np.testing.assert_allclose(normals, ref_n, atol=1e-4)
    # Box edges are on the box or right next to it; normals point away from it (depth grows).
    assert cv2.dilate(scene["mask"].astype(np.uint8), np.ones((5, 5)))[tuple(edges.T)].all()


@pytest.mark.parametrize("mu", [0.8, 0.3])
def test_every_candidate_is_antipodal(scene, mu):
    depth, mask = scene["depth"], scene["mask"]
    cfg = SamplerConfig(friction_coef=mu)
    cands = sample_antipodal_image(depth, INTR, np.random.default_rng(1), mask, cfg)
    assert len(cands) == cfg.num_samples
    # The stored normals are the image's edge normals at the contacts.
    edges, normals = depth_edges(depth, cfg.depth_grad_thresh, cfg.smooth_sigma_px)
    lookup = {tuple(p): n for p, n in zip(edges.tolist(), normals)}
    for p, n in ((cands.p1, cands.n1), (cands.p2, cands.n2)):
        np.testing.assert_allclose(np.array([lookup[tuple(q)] for q in p.astype(int).tolist()]),
                                   n)
    # Antipodal under mu, by angles: n1 within atan(mu) of -v, n2 of v.
    v = cands.p2 - cands.p1
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    half_cone = math.atan(mu)
    assert np.all(np.arccos(np.clip(np.sum(cands.n1 * -v, 1), -1, 1)) <= half_cone + 1e-9)
    assert np.all(np.arccos(np.clip(np.sum(cands.n2 * v, 1), -1, 1)) <= half_cone + 1e-9)
    # Within the opening at the grasp depth, centres on the box and inside the crop margin.
    assert np.all(cands.width <= cfg.opening)
    px_dist = np.linalg.norm(cands.p2 - cands.p1, axis=1)
    assert np.all(px_dist <= cfg.opening * INTR.fx / cands.depth + 1e-9)
    assert mask[np.round(cands.row).astype(int), np.round(cands.col).astype(int)].all()
    margin = cfg.margin_px()
    assert np.all((cands.row >= margin) & (cands.row < INTR.height - margin))
    assert np.all((cands.col >= margin) & (cands.col < INTR.width - margin))
    # Grasp depth in [d_centre + 0.005, d_centre + 0.04], below the top of the box.
    offset = cands.depth - centre_depth(depth, cands.row, cands.col)
    assert np.all((offset >= 0.005 - 1e-9) & (offset <= 0.04 + 1e-9))
    # Antipodal pairs on a 3 x 8 cm box run across its short side.
    error = _axis_error_deg(cands.angle, scene["short_angle"])
    assert np.median(error) < math.degrees(half_cone)
    assert error.max() < 50.0


def test_antipodal_pairs_match_brute_force(scene):
    """The k-d tree pair search finds exactly the antipodal pairs of an all-pairs search."""
    depth, mask = scene["depth"], scene["mask"]
    cfg = SamplerConfig(max_pairs=10**7)  # no thinning
    cands = sample_antipodal_image(depth, INTR, np.random.default_rng(0), mask, cfg)
    edges, normals = depth_edges(depth, cfg.depth_grad_thresh, cfg.smooth_sigma_px)
    near = cv2.dilate(mask.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    keep = near[edges[:, 0], edges[:, 1]]
    p, n = edges[keep].astype(float), normals[keep]
    assert cands.num_edge_pixels == len(p) < cfg.max_edge_pixels
    i, j = np.triu_indices(len(p), 1)
    d = p[j] - p[i]
    dist = np.linalg.norm(d, axis=1)
    radius = cfg.opening * INTR.fx / (np.quantile(depth, 0.001) + cfg.min_depth_offset)
    v = d / dist[:, None]
    cone = math.atan(cfg.friction_coef)
    ok = (dist <= radius) & (dist >= cfg.min_dist_px)
    ok &= np.arccos(np.clip(np.sum(n[i] * -v, 1), -1, 1)) <= cone
    ok &= np.arccos(np.clip(np.sum(n[j] * v, 1), -1, 1)) <= cone
    assert cands.num_pairs == int(ok.sum()) > 1000


def test_sampler_is_bounded_on_noise():
    """Every pixel an edge: the caps bound the work, the candidates stay antipodal."""
    rng = np.random.default_rng(0)
    noise = rng.uniform(0.5, 0.7, (480, 640)).astype(np.float32)
    # (no jaw clearance: on pure noise there is a near surface under every jaw)
    cfg = SamplerConfig(smooth_sigma_px=0.0, max_smoothing_rounds=1, max_edge_pixels=3000,
                        max_pairs=50_000, clearance=False)
    cands = sample_antipodal_image(noise, INTR, rng, None, cfg)
    assert cands.num_edge_pixels > 100_000 and cands.num_pairs <= cfg.max_pairs
    assert 0 < len(cands) <= cfg.num_samples
    v = cands.p2 - cands.p1
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    cos_cone = math.cos(math.atan(cfg.friction_coef))
    assert np.all(np.sum(cands.n1 * -v, 1) >= cos_cone - 1e-12)
    assert np.all(np.sum(cands.n2 * v, 1) >= cos_cone - 1e-12)


def test_resampled_candidates_are_validated(scene):
    depth, mask = scene["depth"], scene["mask"]
    r, c = np.argwhere(mask).mean(axis=0)
    # On the box across it (kept), too wide (dropped), off the box (dropped), in the margin.
    f = np.array([[r, c - 10, r, c + 10, 0.0],
                  [r, c - 40, r, c + 40, 0.63],
                  [r + 80, c - 10, r + 80, c + 10, 0.63],
                  [5.0, 5.0, 5.0, 25.0, 0.63],
                  [np.nan, c, r, c + 5, 0.63]])
    cands = candidates_from_features(f, depth, INTR, mask)
    assert len(cands) == 1
    # The depth is clipped into [d_centre + 0.005, d_centre + 0.04].
    assert cands.depth[0] == pytest.approx(depth[int(round(r)), int(round(c))] + 0.005)
    assert cands.angle[0] == pytest.approx(0.0)


def test_candidates_clear_the_table_and_the_box_in_truth(scene):
    """With jaw clearance (default) every sampled grasp's opened gripper clears the box and the
    table along its approach (python-fcl, the evaluation's test); without it, grasp depths down
    to 4 cm below the box top put jaws into the table."""
    from dexgen.collision import approach_clear
    from dexgen.gripper import GripperCollider, GripperConfig

    collider = GripperCollider(GripperConfig(), trimesh.creation.box(extents=BOX), scene["X_WO"])
    free = {}
    for clearance in (True, False):
        cfg = SamplerConfig(clearance=clearance)
        cands = sample_antipodal_image(scene["depth"], INTR, np.random.default_rng(0), None, cfg)
        assert len(cands) > 20
        free[clearance] = np.array([
            approach_clear(collider, scene["X_WC"] @ grasp_pose(r, c, a, d, INTR), 0.1, 0.005)
            for r, c, a, d in zip(cands.row, cands.col, cands.angle, cands.depth)])
    assert free[True].all()
    assert free[False].mean() < 0.9
    # A mesh gripper has no box footprint: the plain depth range, all finite.
    mesh_cfg = SamplerConfig(gripper=GripperConfig(mesh_file="gripper.stl"))
    cm = sample_antipodal_image(scene["depth"], INTR, np.random.default_rng(0), None, mesh_cfg)
    d_c = centre_depth(inpaint_depth(scene["depth"]), cm.row, cm.col)
    assert len(cm) > 20 and np.all((cm.depth >= d_c + 0.005 - 1e-9) & (cm.depth <= d_c + 0.04))
    # Resampled (CEM) grasps are clipped the same way: a feature asking for 4 cm below the top.
    r, c = np.argwhere(scene["mask"]).mean(axis=0)
    d = scene["depth"][int(round(r)), int(round(c))]
    f = np.array([[r, c - 12, r, c + 12, d + 0.04]])
    cl = candidates_from_features(f, scene["depth"], INTR, scene["mask"])
    assert len(cl) == 1 and cl.depth[0] < d + 0.03
    assert approach_clear(collider, scene["X_WC"] @ grasp_pose(cl.row[0], cl.col[0], cl.angle[0],
                                                              cl.depth[0], INTR), 0.1, 0.005)


def test_candidates_clear_a_thin_fin_under_a_tilted_camera():
    """A 4 mm fin 10 cm tall beside a low box, seen 18 degrees off vertical: every candidate's
    opened gripper clears both along its approach (python-fcl)."""
    from dexgen.collision import approach_clear
    from dexgen.gripper import GripperCollider, GripperConfig

    fin = trimesh.creation.box(extents=(0.004, 0.08, 0.10))
    fin.apply_translation([0.03, 0.0, 0.05])
    low = trimesh.creation.box(extents=(0.03, 0.08, 0.02))
    low.apply_translation([0.0, 0.0, 0.01])
    mesh = trimesh.util.concatenate([low, fin])
    X_WO = make_pose(rot_z(0.3), [0.0, 0.0, 0.0])
    polar = 0.1 * np.pi
    X_WC = look_at([0.7 * np.sin(polar), 0.0, 0.7 * np.cos(polar)], [0.0, 0.0, 0.0])
    depth, _ = DepthRenderer(mesh).render(X_WO, X_WC, INTR)
    cands = sample_antipodal_image(depth, INTR, np.random.default_rng(0))
    assert len(cands) > 50
    collider = GripperCollider(GripperConfig(), mesh, X_WO)
    assert all(approach_clear(collider, X_WC @ grasp_pose(r, c, a, d, INTR), 0.1, 0.005)
               for r, c, a, d in zip(cands.row, cands.col, cands.angle, cands.depth))


def test_inpaint_fills_holes_and_keeps_readings(scene):
    holes = _holes(scene["depth"])[..., 0]
    d, _ = check_depth_image(holes, INTR)
    filled = inpaint_depth(d)
    assert np.all(np.isfinite(filled) & (filled > 0))
    valid = d > 0
    assert np.array_equal(filled[valid], d[valid])
    # Holes on the flat table are filled with the table's depth.
    table_hole = ~valid & ~cv2.dilate(scene["mask"].astype(np.uint8), np.ones((15, 15))).astype(
        bool)
    assert np.abs(filled[table_hole] - scene["depth"][table_hole]).max() < 2e-3


# --- the network and the policy ----------------------------------------------------------------


@pytest.mark.parametrize("variant", ["paper", "small"])
def test_inference_model_predicts_like_the_model(variant):
    torch.manual_seed(0)
    gq = GraspQualityModel(build_model(variant), variant, Normalization(0.6, 0.02, 0.6, 0.02))
    rng = np.random.default_rng(0)
    crops = (0.6 + 0.03 * rng.random((16, 32, 32, 1))).astype(np.float32)
    z = rng.uniform(0.55, 0.7, 16).astype(np.float32)
    assert inference_model(gq, bf16=False) is gq
    fast = inference_model(gq, bf16=True)
    assert fast.bf16 and next(fast.model.parameters()).dtype == torch.bfloat16
    gq.bf16 = True  # autocast, the weights cast on every call
    np.testing.assert_allclose(fast.predict(crops, z), gq.predict(crops, z), atol=1e-4)
    assert next(gq.model.parameters()).dtype == torch.float32  # the model is left alone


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
        errors.append(_axis_error_deg(result.angle, scene["short_angle"]))
    assert np.median(errors) <= 15.0


@pytest.mark.skipif(not (TRAINED / "model.json").is_file(),
                    reason=f"no trained model in {TRAINED} (make the dataset and train)")
def test_trained_network_grasps_across_the_short_side(scene):
    """With a trained GQ-CNN (the project's default model, when present) the chosen axis is
    close to the box's short side, not just inside the friction cone."""
    pol = CEMPolicy(GraspQualityModel.load(TRAINED))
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
    assert _axis_error_deg(math.atan2(tip[1] - uv[1], tip[0] - uv[0]), result.angle) < 1e-6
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


def test_plan_with_holes_and_table(scene, policy):
    holes = _holes(scene["depth"])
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
    np.save(d / "depth.npy", _holes(scene["depth"]))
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
    ]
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
