"""The image sampler on hand-made hard objects seen through the sensor model: a flat clamp-like
part (1.2 cm thick: the jaws must stop shallow to clear the table), a thin round handle with a
heavy head, and a bottle wider than the opening, lying and standing (only its neck fits). On
each, from a camera straight above and one tilted by 10 degrees, the sampler must find
candidates and the ground truth (:func:`dexgen.grasps.labels.grasp_outcomes`) must call one of them
a
success; and :func:`dexgen.grasps.labels.graspable`, the evaluation's reference, must agree that the
object is graspable, while a box wider than the opening in every direction is not. Blurred
depth (a real camera's) hides the clamp's edges: the mask's boundary stands in.

A limit of the grasp family, not of the sampler: the planner's grasps approach along the
camera's z, so a tilted view tilts the closing axis against the table; across the 1.4 cm arms
of the 1.2 cm thick clamp a 15 degree tilt raises one contact by 3.7 mm, over its top, and from
some directions no such grasp holds (the reference agrees)."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
import trimesh
from hard_cases import INTR, camera, cases, resting

from dexgen.grasps.antipodal import sample_antipodal
from dexgen.grasps.labels import LabelConfig, grasp_outcomes, graspable
from dexgen.grasps.objects import GraspObject
from dexgen.image_sampler.edges import centre_depth, mask_edges
from dexgen.image_sampler.sampling import SamplerConfig, sample_antipodal_image
from dexgen.scene.sensor import apply_sensor_noise

CASES = cases()
LABELS = LabelConfig()
SAMPLER = dataclasses.replace(SamplerConfig(), num_samples=60)


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("polar", [0.0, 10.0])
def test_sampler_finds_a_good_grasp_on_sensor_images(name, polar):
    mesh, X_WO = CASES[name]
    obj = GraspObject(mesh)
    X_WC = camera(polar, 70.0)
    depth, mask = obj.render(X_WO, X_WC, INTR)
    rng = np.random.default_rng(3)
    noisy = apply_sensor_noise(depth, INTR, rng)
    cands = sample_antipodal_image(noisy, INTR, rng, mask, SAMPLER)
    assert len(cands) > 0, name
    truth = grasp_outcomes(obj, X_WO, 0.5, X_WC[None] @ cands.poses(INTR), rng, LABELS)
    assert truth.success.any(), f"{name}: none of {len(cands)} candidates succeeds"


def test_flat_part_grasps_rise_to_the_floor_only_when_needed():
    """On the 1.2 cm clamp no pair clears the table at d_centre + 5 mm: every candidate lies in
    the shallow range [d_centre + 2 mm, d_centre + 5 mm]; on the tall handle none does."""
    for name, shallow in (("clamp", True), ("handle", False)):
        mesh, X_WO = CASES[name]
        depth, mask = GraspObject(mesh).render(X_WO, camera(0.0), INTR)
        cands = sample_antipodal_image(depth, INTR, np.random.default_rng(0), mask, SAMPLER)
        assert len(cands) > 0
        offset = cands.depth - centre_depth(depth, cands.row, cands.col)
        assert np.all(offset >= SAMPLER.min_depth_floor - 1e-9)
        assert np.all(offset < SAMPLER.min_depth_offset) == shallow, name
        assert shallow or np.all(offset >= SAMPLER.min_depth_offset - 1e-9)


def test_blurred_flat_part_falls_back_to_the_mask_boundary():
    """Real depth blurs edges: a Gaussian of 2.5 px lowers the clamp's 1.2 cm step below the
    0.0025 m/px gradient threshold, so its depth edges give no candidate; the mask's boundary
    does, and one of them succeeds."""
    mesh, X_WO = CASES["clamp"]
    obj = GraspObject(mesh)
    X_WC = camera(0.0)
    depth, mask = obj.render(X_WO, X_WC, INTR)
    rng = np.random.default_rng(0)
    blurred = apply_sensor_noise(cv2.GaussianBlur(depth, (0, 0), 2.5), INTR, rng)
    off = dataclasses.replace(SAMPLER, mask_edge_fallback=False)
    assert len(sample_antipodal_image(blurred, INTR, np.random.default_rng(1), mask, off)) == 0
    cands = sample_antipodal_image(blurred, INTR, np.random.default_rng(1), mask, SAMPLER)
    assert len(cands) > 0
    assert mask[np.round(cands.row).astype(int), np.round(cands.col).astype(int)].all()
    truth = grasp_outcomes(obj, X_WO, 0.5, X_WC[None] @ cands.poses(INTR), rng, LABELS)
    assert truth.success.any()


def test_mask_edges_point_out_of_a_disc():
    yy, xx = np.mgrid[:120, :160]
    disc = (yy - 60.0) ** 2 + (xx - 80.0) ** 2 <= 30.0**2
    px, normals = mask_edges(disc)
    assert len(px) > 100 and disc[px[:, 0], px[:, 1]].all()
    radial = px - np.array([60.0, 80.0])
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert np.min(np.sum(normals * radial, axis=1)) > 0.95


def test_graspable_reference():
    rng = np.random.default_rng(0)
    for name in ("clamp", "bottle_lying"):
        mesh, X_WO = CASES[name]
        obj = GraspObject(mesh)
        grasps = sample_antipodal(mesh, rng, LABELS.gripper.max_width, LABELS.antipodal,
                                  obj.caster)
        assert graspable(obj, grasps, X_WO, camera(0.0), 0.5, rng, LABELS), name
    wide = trimesh.creation.box(extents=(0.07, 0.08, 0.03))  # wider than 5 cm every way
    obj = GraspObject(wide)
    grasps = sample_antipodal(wide, rng, 0.09, LABELS.antipodal, obj.caster)
    assert len(grasps) > 0  # antipodal pairs exist, the gripper is too narrow for them
    assert not graspable(obj, grasps, resting(wide, np.eye(3)), camera(0.0), 0.5, rng, LABELS)
