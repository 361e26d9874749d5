"""TSDF fusion against analytic shapes: Embree renders of a box and a sphere on the table, fused
into the clutter workspace's volume, compared with their exact signed distances."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from dexgen.common.transforms import look_at, make_pose
from dexgen.hardware.camera import Intrinsics
from dexgen.scene.render import DepthRenderer
from dexgen.scene.tsdf import TSDFConfig, TSDFVolume, fuse, voxel_centres

CFG = TSDFConfig()  # 0.30 m, 40 voxels of 7.5 mm, truncation 3 cm
INTR = Intrinsics()
TOP = look_at(np.array([0.0, 0.0, 0.6]), np.zeros(3))
#: Side views at 45 degrees from four azimuths.
SIDES = [look_at(0.6 * np.array([np.cos(a) * np.sqrt(0.5), np.sin(a) * np.sqrt(0.5),
                                 np.sqrt(0.5)]), np.zeros(3)) for a in np.arange(4) * np.pi / 2]


def _box_sdf(p: np.ndarray, half: np.ndarray, centre: np.ndarray) -> np.ndarray:
    q = np.abs(p - centre) - half
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)


def _render(mesh: trimesh.Trimesh, X_WC: np.ndarray) -> np.ndarray:
    depth, _ = DepthRenderer(mesh).render(np.eye(4), X_WC, INTR, table=True)
    return depth


BOX_HALF = np.array([0.06, 0.05, 0.045])
BOX_CENTRE = np.array([0.02, -0.01, 0.045])
BOX = trimesh.creation.box(2 * BOX_HALF, make_pose(np.eye(3), BOX_CENTRE))
SPHERE_R, SPHERE_C = 0.05, np.array([-0.03, 0.02, 0.05])
SPHERE = trimesh.creation.icosphere(5, SPHERE_R).apply_translation(SPHERE_C)


def _scene_sdf(p: np.ndarray, shape: str) -> np.ndarray:
    """Exact signed distance to the shape and the table (z = 0) together."""
    own = (_box_sdf(p, BOX_HALF, BOX_CENTRE) if shape == "box"
           else np.linalg.norm(p - SPHERE_C, axis=-1) - SPHERE_R)
    return np.minimum(own, p[..., 2])


@pytest.mark.parametrize("shape", ["box", "sphere"])
def test_top_view_matches_the_exact_signed_distance(shape: str) -> None:
    """Seen from above, every voxel in front of an upward-facing surface (the box's top, the
    sphere's cap within 25 degrees of the view, the table away from the shape) within the
    truncation holds its distance to the surface within one voxel."""
    mesh = BOX if shape == "box" else SPHERE
    vol = fuse([_render(mesh, TOP)], INTR, [TOP], CFG)
    p = voxel_centres(CFG)
    exact = _scene_sdf(p, shape)
    if shape == "box":
        over = np.all(np.abs(p[..., :2] - BOX_CENTRE[:2]) < BOX_HALF[:2] - CFG.truncation,
                      axis=-1) & (p[..., 2] > BOX_CENTRE[2] + BOX_HALF[2])
    else:
        r = p - SPHERE_C
        over = (r[..., 2] > np.cos(np.radians(25)) * np.linalg.norm(r, axis=-1))
    table = np.linalg.norm(p[..., :2] - (BOX_CENTRE if shape == "box" else SPHERE_C)[:2],
                           axis=-1) > 0.12
    near = (exact > 0) & (exact < CFG.truncation * 0.95) & (over | table)
    assert near.sum() > 50
    assert np.all(vol.weight[near] == 1)
    err = np.abs(vol.signed_distance()[near] - exact[near])
    assert err.max() < CFG.voxel, err.max()
    # Far in front of the surface the value saturates at +1.
    far = (exact > 2 * CFG.truncation) & (p[..., 2] < 0.25)
    assert np.allclose(vol.tsdf[far & (vol.weight > 0)], 1.0)


def test_views_fill_the_sides_and_keep_the_inside_unseen() -> None:
    """Five views see the box's sides: every seen voxel more than a voxel from the surface has
    the sign of its exact distance, the voxels deep inside the box are never updated, and a
    second identical view leaves the values (a mean) unchanged and the weights doubled."""
    views = [TOP, *SIDES]
    vol = fuse([_render(BOX, X) for X in views], INTR, views, CFG)
    p = voxel_centres(CFG)
    exact = _scene_sdf(p, "box")
    deep = _box_sdf(p, BOX_HALF, BOX_CENTRE) < -CFG.truncation
    assert deep.any() and np.all(vol.weight[deep] == 0)
    # The surface within a voxel: every seen voxel more than a voxel from it has its sign
    # (projective distances from oblique views differ in size, not in sign).
    seen = (vol.weight > 0) & (np.abs(exact) > CFG.voxel)
    inside = seen & (exact < 0)
    assert inside.sum() > 100 and (seen & (exact > 0)).sum() > 1000
    assert np.array_equal(np.sign(vol.tsdf[seen]), np.sign(exact[seen]))
    again = TSDFVolume.empty(CFG)
    for X in [TOP, TOP]:
        again.integrate(_render(BOX, X), INTR, X)
    once = fuse([_render(BOX, TOP)], INTR, [TOP], CFG)
    assert np.allclose(again.tsdf, once.tsdf, atol=1e-6)
    assert np.array_equal(again.weight, 2 * once.weight)


def test_holes_and_bad_inputs() -> None:
    """Pixels without a reading update nothing; a depth image of the wrong size and a missing
    pose are refused by name."""
    vol = TSDFVolume.empty(CFG)
    vol.integrate(np.zeros((INTR.height, INTR.width)), INTR, TOP)
    assert not vol.weight.any()
    nan = np.full((INTR.height, INTR.width), np.nan)
    vol.integrate(nan, INTR, TOP)
    assert not vol.weight.any()
    with pytest.raises(ValueError, match="depth image is"):
        vol.integrate(np.zeros((10, 10)), INTR, TOP)
    with pytest.raises(ValueError, match="one camera pose per depth image"):
        fuse([np.zeros((INTR.height, INTR.width))], INTR, [], CFG)


def test_voxel_indexing_round_trips() -> None:
    """voxel_of maps every voxel centre to its own index."""
    vol = TSDFVolume.empty(TSDFConfig(resolution=8))
    c = voxel_centres(vol.cfg).reshape(-1, 3)
    idx = np.stack(np.meshgrid(*[np.arange(8)] * 3, indexing="ij"), -1).reshape(-1, 3)
    assert np.array_equal(vol.voxel_of(c), idx)


def test_volume_grasps_straddle_what_fits_and_skip_what_does_not() -> None:
    """Top-down grasps drawn on the fused volume of a 3 cm post land over it, pointing down,
    their centres 0.5-4 cm below its top and the opened gripper clear of it and the table; a
    12 cm square slab, wider than the 5 cm opening across its sides, offers grasps only across
    its corners; six-DoF grasps approach
    against the surface normal, never more than the tilt allowed from straight down."""
    from dexgen.grasps.volume_sampling import VolumeSamplerConfig, sample_volume_grasps

    views = [TOP, *SIDES]
    post = trimesh.creation.box((0.03, 0.03, 0.08), make_pose(np.eye(3), [0.0, 0.0, 0.04]))
    vol = fuse([_render(post, X) for X in views], INTR, views, CFG)
    rng = np.random.default_rng(0)
    X = sample_volume_grasps(vol, 20, rng)
    assert len(X) == 20
    assert np.allclose(X[:, :3, 2], [0.0, 0.0, -1.0])
    assert np.all(np.abs(X[:, :2, 3]) < 0.015 + CFG.voxel)
    below_top = 0.08 - X[:, 2, 3]
    assert np.all((below_top > 0.005 - CFG.voxel) & (below_top < 0.04 + CFG.voxel))
    slab = trimesh.creation.box((0.12, 0.12, 0.04), make_pose(np.eye(3), [0.0, 0.0, 0.02]))
    vol = fuse([_render(slab, X) for X in views], INTR, views, CFG)
    X = sample_volume_grasps(vol, 20, rng)
    corners = np.array([[sx * 0.06, sy * 0.06] for sx in (-1, 1) for sy in (-1, 1)])
    # only across a corner, where a chord of the slab is narrower than the opening
    assert np.all(np.linalg.norm(X[:, None, :2, 3] - corners[None], axis=2).min(axis=1) < 0.03)
    sphere = fuse([_render(SPHERE, X) for X in views], INTR, views, CFG)
    cfg = VolumeSamplerConfig(orientation="six_dof", max_tilt_deg=45.0)
    X = sample_volume_grasps(sphere, 20, rng, cfg)
    assert len(X) > 0
    assert np.all(X[:, 2, 2] <= -np.cos(np.radians(45.0)) + 1e-9)
    # each approach points at the sphere's centre, as its surface normal does (within 25 deg)
    to_centre = SPHERE_C - (X[:, :3, 3] - 0.02 * X[:, :3, 2])
    to_centre /= np.linalg.norm(to_centre, axis=1, keepdims=True)
    assert np.all(np.einsum("ni,ni->n", to_centre, X[:, :3, 2]) > np.cos(np.radians(25)))
    with pytest.raises(ValueError, match="orientation"):
        VolumeSamplerConfig(orientation="sideways")
