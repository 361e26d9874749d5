"""The image antipodal sampler and its pieces on rendered scenes: a box on the table, seen from
above by a Primesense camera; depth edges, antipodal pairs, jaw clearance, inpainting, the box
gripper's layout and the crop margin.

The policy and the ``gqcnn plan`` command are tested in ``test_policy.py``.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import trimesh
from box_scene import BOX, INTR, OPENING, axis_error_deg, box_scene, with_holes

from dexgen.common.transforms import look_at, make_pose, rot_z
from dexgen.grasps.project import ProjectionConfig, crop_margin_px, project_grasps
from dexgen.hardware.gripper import GripperConfig, box_layout, gripper_boxes
from dexgen.image_sampler.candidates import concat_candidates, empty_candidates
from dexgen.image_sampler.depth_image import check_depth_image, inpaint_depth
from dexgen.image_sampler.edges import centre_depth, depth_edges, image_edges, valid_centres
from dexgen.image_sampler.sampling import SamplerConfig, sample_antipodal_image
from dexgen.scene.render import DepthRenderer
from gqcnn.policy import candidates_from_features, grasp_pose


@pytest.fixture(scope="module")
def scene():
    return box_scene()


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
    assert np.all(cands.width <= cfg.gripper.max_width)
    px_dist = np.linalg.norm(cands.p2 - cands.p1, axis=1)
    assert np.all(px_dist <= cfg.gripper.max_width * INTR.fx / cands.depth + 1e-9)
    assert mask[np.round(cands.row).astype(int), np.round(cands.col).astype(int)].all()
    margin = cfg.margin_px()
    assert np.all((cands.row >= margin) & (cands.row < INTR.height - margin))
    assert np.all((cands.col >= margin) & (cands.col < INTR.width - margin))
    # Grasp depth in [d_centre + 0.005, d_centre + 0.04], below the top of the box (the shallow
    # floor of flat parts is only for images with too few such candidates).
    offset = cands.depth - centre_depth(depth, cands.row, cands.col)
    assert np.all((offset >= 0.005 - 1e-9) & (offset <= 0.04 + 1e-9))
    # Antipodal pairs on a 3 x 8 cm box run across its short side.
    error = axis_error_deg(cands.angle, scene["short_angle"])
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
    radius = cfg.gripper.max_width * INTR.fx / (np.quantile(depth, 0.001) + cfg.min_depth_offset)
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
    from dexgen.grasps.collision import approach_clear
    from dexgen.hardware.gripper import GripperCollider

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
    from dexgen.grasps.collision import approach_clear
    from dexgen.hardware.gripper import GripperCollider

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
    holes = with_holes(scene["depth"])[..., 0]
    d, _ = check_depth_image(holes, INTR)
    filled = inpaint_depth(d)
    assert np.all(np.isfinite(filled) & (filled > 0))
    valid = d > 0
    assert np.array_equal(filled[valid], d[valid])
    # Holes on the flat table are filled with the table's depth.
    table_hole = ~valid & ~cv2.dilate(scene["mask"].astype(np.uint8), np.ones((15, 15))).astype(
        bool)
    assert np.abs(filled[table_hole] - scene["depth"][table_hole]).max() < 2e-3


# --- the layout of the box gripper, the crop margin, the candidate record ----------------------


@pytest.mark.parametrize("opening", [None, 0.03])
def test_box_layout_is_the_gripper_boxes(opening):
    """gripper_boxes (the evaluation's collision boxes) and the clearance test share one layout;
    each part's bottom is stored exactly (jaw tips tip_depth, palm tip_depth - jaw length)."""
    cfg = GripperConfig()
    parts = box_layout(cfg, opening)
    assert [p.kind for p in parts] == ["jaw", "jaw", "palm"]
    t, _, length = cfg.jaw_size
    assert [p.bottom for p in parts] == [cfg.tip_depth] * 2 + [cfg.tip_depth - length]
    w = cfg.max_width if opening is None else opening
    assert [p.centre[0] for p in parts] == [-(w / 2 + t / 2), w / 2 + t / 2, 0.0]
    assert (cfg.max_width / 2 + t / 2) == (cfg.max_width + t) / 2  # the default's 0.0275
    for part, (ext, X) in zip(parts, gripper_boxes(cfg, opening)):
        np.testing.assert_array_equal(ext, part.extents)
        np.testing.assert_array_equal(X[:3, 3], part.centre)
        assert part.centre[2] + part.extents[2] / 2 == pytest.approx(part.bottom, abs=1e-15)
    assert parts[2].extents[0] == max(cfg.palm_size[0], w + 2 * t)


def test_crop_margin_is_one_rule(scene):
    proj = ProjectionConfig()
    assert SamplerConfig().margin_px(proj) == crop_margin_px(proj) == 48 * math.sqrt(2.0)
    assert SamplerConfig(border_margin_px=10).margin_px(proj) == 10.0
    # project_grasps keeps a centre exactly as far in as the sampler does.
    m = crop_margin_px(proj)
    X_WC = scene["X_WC"]
    ok = np.ones((INTR.height, INTR.width), bool)
    for col, inside in ((m, True), (m - 0.01, False)):
        x = (col - INTR.cx) / INTR.fx * 0.65  # a point on the table at that column
        c_W = (X_WC @ np.array([x, 0.0, 0.65, 1.0]))[:3]
        ig = project_grasps(c_W[None], np.array([[1.0, 0.0, 0.0]]), np.eye(4), X_WC, INTR,
                            OPENING, ok, proj)
        assert len(ig.index) == int(inside)
        assert valid_centres(np.array([240.0]), np.array([col]), ok.shape, m, None)[0] == inside


def test_image_edges_smooth_more_on_noise():
    rng = np.random.default_rng(0)
    noise = rng.uniform(0.6, 0.7, (120, 160)).astype(np.float32)
    edges, normals, sigma = image_edges(noise, 0.0025, 1.0, 0.02, 1.0, 3)
    assert sigma == 3.0 and len(edges) == len(normals)
    np.testing.assert_array_equal(edges, depth_edges(noise, 0.0025, 3.0)[0])
    flat = np.full((120, 160), 0.6, np.float32)
    assert image_edges(flat, 0.0025, 1.0, 0.02, 1.0, 3)[2] == 1.0


def test_concat_candidates(scene):
    cands = sample_antipodal_image(scene["depth"], INTR, np.random.default_rng(0), scene["mask"],
                                   SamplerConfig(num_samples=20))
    both = concat_candidates([cands, empty_candidates(), cands.take(np.arange(5))])
    assert len(both) == 25 and both.num_pairs == 0
    np.testing.assert_array_equal(both.p1, np.vstack([cands.p1, cands.p1[:5]]))
    np.testing.assert_array_equal(both.depth, np.concatenate([cands.depth, cands.depth[:5]]))


def test_opening_is_the_grippers(scene):
    """The sampler takes its opening from its gripper: a 4 cm gripper grasps the 3 cm side, a
    2.5 cm one finds antipodal pairs but none that fit."""
    for width, fits in ((0.04, True), (0.025, False)):
        cfg = SamplerConfig(gripper=GripperConfig(max_width=width))
        cands = sample_antipodal_image(scene["depth"], INTR, np.random.default_rng(0), None, cfg)
        assert (len(cands) > 0) == fits and cands.num_pairs > 0
        assert np.all(cands.width <= width)
        ig = cands.image_grasps(INTR, cfg.gripper.max_width)
        np.testing.assert_allclose(ig.width_px, width * INTR.fx / cands.depth)
