"""The structured-light sensor model against its own formulas: axial sigma on flat planes, the
disparity quantisation steps, the projector shadow beside a rendered box (side and width), the
surface angle of a tilted plane, dropout and range, determinism, the output contract, configs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from dexgen.common.transforms import invert, look_at, make_pose, rot_z, transform_points
from dexgen.hardware.camera import Intrinsics
from dexgen.scene.render import DepthRenderer
from dexgen.scene.sensor import (
    SensorConfig,
    apply_sensor_noise,
    axial_sigma,
    depth_edges,
    lateral_sigma_px,
    projector_shadow,
    save_sensor_picture,
    surface_angle,
)

INTR = Intrinsics()  # Primesense, 640 x 480, fx = 525 px
SMALL = Intrinsics(fx=525.0, fy=525.0, cx=159.5, cy=119.5, width=320, height=240)
#: Only the axial noise (and, unless turned off, the quantisation).
AXIAL_ONLY = SensorConfig(dropout=0.0, edge_dropout=0.0, lateral_a=0.0, lateral_b=0.0)


def _plane(z: float, intr: Intrinsics = INTR) -> np.ndarray:
    return np.full((intr.height, intr.width), z, dtype=np.float32)


@pytest.mark.parametrize("z", [0.5, 1.0])
def test_axial_sigma_on_a_fronto_parallel_plane(z):
    cfg = dataclasses.replace(AXIAL_ONLY, disparity_steps_per_px=0)
    noisy = apply_sensor_noise(_plane(z), INTR, np.random.default_rng(1), cfg)
    assert np.all(noisy > 0)
    expected = cfg.axial_a + cfg.axial_b * (z - cfg.axial_z0) ** 2  # Nguyen et al. 2012
    assert abs(noisy.std() / expected - 1.0) < 0.1
    assert abs(noisy.mean() - z) < 4 * expected / np.sqrt(noisy.size)
    # Every pixel of the plane is seen at under 60 deg (the corners at 37 deg): no steep term.
    theta = surface_angle(_plane(z), INTR)
    assert theta.max() < np.radians(40)
    assert np.allclose(axial_sigma(np.float32(z), theta, cfg), expected)


def test_noise_formulas_at_reference_values():
    """Nguyen, Izadi & Lovell 2012, with the numbers written out."""
    cfg = SensorConfig()
    theta = np.radians([30.0, 70.0])
    sigma = axial_sigma(np.array([1.0, 1.0]), theta, cfg)
    assert np.allclose(sigma[0], 0.0012 + 0.0019 * 0.6**2)  # below 60 deg: no angle term
    assert np.allclose(sigma[1], 0.0012 + 0.0019 * 0.6**2 + 0.0001 * theta[1] ** 2
                       / (np.pi / 2 - theta[1]) ** 2)  # 3.1 mm
    assert np.allclose(lateral_sigma_px(np.radians([0.0, 45.0]), cfg), [0.8, 0.835])


def test_disparity_quantisation_steps_at_1m():
    cfg = AXIAL_ONLY
    noisy = apply_sensor_noise(_plane(1.0), INTR, np.random.default_rng(2), cfg)
    fb = INTR.fx * cfg.baseline
    levels = np.unique(noisy)
    assert 5 <= len(levels) <= 12  # sigma 1.9 mm, steps 3.2 mm
    # Every reading is a disparity multiple of 1/8 px ...
    d8 = fb * 8 / levels.astype(np.float64)
    assert np.abs(d8 - np.rint(d8)).max() < 1e-3
    # ... and neighbouring levels are f b / d^2 / 8 apart.
    mid = 0.5 * (levels[1:] + levels[:-1])
    step = (fb / mid) ** -2 * fb / 8
    assert np.allclose(np.diff(levels), step, rtol=0.02)
    assert abs(step[len(step) // 2] - 1.0 / (8 * fb)) < 1e-4  # z^2 / (8 f b) = 3.2 mm at 1 m
    # The total spread is the axial noise and the quantisation's step^2 / 12.
    sigma = cfg.axial_a + cfg.axial_b * 0.6**2
    assert abs(noisy.std() / np.hypot(sigma, 1.0 / (8 * fb) / np.sqrt(12)) - 1.0) < 0.1


def _box_on_table() -> tuple[np.ndarray, np.ndarray]:
    """A 10 x 10 x 20 cm box under a camera 0.8 m above the table, looking straight down."""
    X_WO = make_pose(rot_z(0.0), [0.0, 0.0, 0.1])
    X_WC = look_at([0.0, 0.0, 0.8], [0.0, 0.0, 0.0])
    mesh = trimesh.creation.box(extents=(0.1, 0.1, 0.2))
    return DepthRenderer(mesh).render(X_WO, X_WC, SMALL)


def test_projector_shadow_lies_beside_the_box_away_from_the_projector():
    depth, mask = _box_on_table()
    assert np.allclose(depth[mask], 0.6, atol=1e-6) and np.allclose(depth[~mask], 0.8, atol=1e-6)
    cfg = dataclasses.replace(AXIAL_ONLY, disparity_steps_per_px=0)
    noisy = apply_sensor_noise(depth, SMALL, np.random.default_rng(3), cfg)
    fb = SMALL.fx * cfg.baseline
    expected = fb * (1 / 0.6 - 1 / 0.8)  # 16.4 px
    rows = np.flatnonzero(mask.any(axis=1))[10:-10]  # away from the box's corners
    for r in rows:
        c0, c1 = np.flatnonzero(mask[r])[[0, -1]]
        assert np.all(noisy[r, c0:c1 + 1] > 0)  # the box top is lit
        left = noisy[r, :c0] == 0
        width = c0 - (np.flatnonzero(~left)[-1] + 1)  # the run of zeros ending at the box
        assert abs(width - expected) <= 1.0
        assert left.sum() == width  # nothing else left of the box
        assert np.all(noisy[r, c1 + 1:] > 0)  # the projector's side: no shadow
    # The shadow test alone, on the clean image: the same band.
    shadow = projector_shadow(depth, SMALL.fx, cfg.baseline)
    assert np.array_equal(shadow[rows], (noisy == 0)[rows])


def test_projector_shadow_against_rays_to_the_projector():
    """Reference: a table pixel is in shadow iff the segment from its point to the projector
    (camera frame (b, 0, 0)) passes through the box (slab test, float64)."""
    depth, mask = _box_on_table()
    X_CW = invert(look_at([0.0, 0.0, 0.8], [0.0, 0.0, 0.0]))
    corners_C = transform_points(X_CW, trimesh.creation.box(extents=(0.1, 0.1, 0.2)).vertices
                                 + [0.0, 0.0, 0.1])
    lo, hi = corners_C.min(axis=0), corners_C.max(axis=0)  # the box is axis-aligned in C
    p_C = SMALL.deproject(depth)
    o_C = np.array([SensorConfig().baseline, 0.0, 0.0])
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - o_C) / (p_C - o_C), (hi - o_C) / (p_C - o_C)
    t_in = np.nanmax(np.minimum(t1, t2), axis=-1)
    t_out = np.nanmin(np.maximum(t1, t2), axis=-1)
    hidden = ~mask & (t_in < t_out) & (t_in < 1.0 - 1e-6) & (t_out > 0.0)
    assert hidden.sum() > 1000
    shadow = projector_shadow(depth, SMALL.fx, SensorConfig().baseline)
    assert np.array_equal(shadow, hidden)


def test_default_model_on_the_box_scene():
    depth, mask = _box_on_table()
    cfg = SensorConfig()
    noisy = apply_sensor_noise(depth, SMALL, np.random.default_rng(4), cfg)
    rows = np.flatnonzero(mask.any(axis=1))[10:-10]
    c0, c1 = np.flatnonzero(mask.any(axis=0))[[0, -1]]
    left = (noisy[rows, c0 - 20:c0] == 0).mean()
    right = (noisy[rows, c1 + 1:c1 + 21] == 0).mean()
    assert left > 0.7 and right < 0.1
    # Holes along the box outline, seldom elsewhere.
    edges = depth_edges(depth, SMALL.fx * cfg.baseline, cfg.edge_disparity_px)
    assert (noisy[edges & mask] == 0).mean() > 0.15
    assert (noisy[:, c1 + 30:] == 0).mean() < 0.01


def test_surface_angle_of_a_tilted_plane():
    alpha = np.radians(50.0)
    n_C = np.array([np.sin(alpha), 0.0, -np.cos(alpha)])  # the plane n . p = -0.7 cos(alpha)
    rays = SMALL.pixel_rays()
    depth = (-0.7 * np.cos(alpha) / (rays @ n_C)).astype(np.float32)
    theta = surface_angle(depth, SMALL)
    expected = np.arccos(np.abs(rays @ n_C) / np.linalg.norm(rays, axis=-1))
    assert np.abs(theta - expected).max() < np.radians(0.5)
    assert abs(theta[120, 160] - alpha) < np.radians(0.5)
    # The one-sided differences keep an edge pixel on its own surface: a parallel plane 10 cm
    # nearer on the right half.
    step = depth.copy()
    step[:, 160:] = (-0.6 * np.cos(alpha) / (rays @ n_C))[:, 160:]
    assert np.abs(surface_angle(step, SMALL) - expected).max() < np.radians(0.5)


def test_dropout_rate_and_working_range():
    cfg = dataclasses.replace(SensorConfig(), dropout=0.002)
    noisy = apply_sensor_noise(_plane(0.7), INTR, np.random.default_rng(5), cfg)
    assert abs((noisy == 0).mean() - 0.002) < 0.0005  # binomial std 4e-5 on 307 200 pixels
    for z in (0.3, 4.5):
        assert not apply_sensor_noise(_plane(z), INTR, np.random.default_rng(6)).any()


def _tilted_box_scene() -> np.ndarray:
    X_WO = make_pose(rot_z(0.4), [0.01, -0.02, 0.025])
    X_WC = look_at([0.15, -0.1, 0.6], [0.0, 0.0, 0.0])
    return DepthRenderer(trimesh.creation.box(extents=(0.12, 0.08, 0.05))).render(
        X_WO, X_WC, SMALL)[0]


def test_determinism_contract_and_closeness_away_from_edges():
    depth = _tilted_box_scene()
    before = depth.copy()
    a = apply_sensor_noise(depth, SMALL, np.random.default_rng(7))
    b = apply_sensor_noise(depth, SMALL, np.random.default_rng(7))
    c = apply_sensor_noise(depth, SMALL, np.random.default_rng(8))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.array_equal(depth, before)  # the input is not changed
    assert a.shape == depth.shape and a.dtype == np.float32 and np.all(np.isfinite(a))
    cfg = SensorConfig()
    valid = a > 0
    assert np.all((a[valid] >= cfg.min_range) & (a[valid] <= cfg.max_range))
    assert 0.001 < (~valid).mean() < 0.2
    # Away from depth edges (of the image without its shadow and grazing pixels) every valid
    # reading is within 6 sigma and half a step of the truth.
    fb = SMALL.fx * cfg.baseline
    theta = surface_angle(depth, SMALL)
    lit = ~projector_shadow(depth, SMALL.fx, cfg.baseline) & (theta <= cfg.max_angle)
    edges = depth_edges(np.where(lit, depth, 0.0), fb, cfg.edge_disparity_px)
    k = 2 * cfg.jitter_radius_px + 3
    near = np.zeros_like(edges)
    for dr in range(-k // 2, k // 2 + 1):
        for dc in range(-k // 2, k // 2 + 1):
            near |= np.roll(edges, (dr, dc), axis=(0, 1))
    far = valid & ~near
    assert far.sum() > 0.8 * far.size
    bound = 6 * axial_sigma(depth[far], theta[far], cfg) + 0.5 * depth[far] ** 2 / (8 * fb) + 1e-5
    assert np.all(np.abs(a[far] - depth[far]) <= bound)
    # Pixels without a clean reading (NaN, 0) stay invalid, never NaN, but for the edge jitter
    # (at most jitter_radius_px).
    holes = depth.copy()
    holes[:20] = np.nan
    holes[20:40] = 0.0
    out = apply_sensor_noise(holes, SMALL, np.random.default_rng(9))
    assert np.all(np.isfinite(out)) and not out[:40 - cfg.jitter_radius_px].any()
    assert out[40 - cfg.jitter_radius_px:40].any()


def test_shape_mismatch_is_an_error():
    with pytest.raises(ValueError, match="intrinsics"):
        apply_sensor_noise(_plane(0.7, SMALL), INTR, np.random.default_rng(0))


@pytest.mark.parametrize("field, value", [
    ("axial_a", -0.001), ("axial_b", -1.0), ("lateral_a", -0.8), ("baseline", 0.0),
    ("baseline", -0.075), ("dropout", 1.5), ("edge_dropout", -0.1), ("max_angle", 2.0),
    ("axial_c", float("nan")), ("disparity_steps_per_px", -8),
])
def test_bad_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        SensorConfig(**{field: value})
    with pytest.raises(ValueError, match="min_range"):
        SensorConfig(min_range=2.0, max_range=1.0)


def test_picture_is_written(tmp_path):
    depth = _tilted_box_scene()
    noisy = apply_sensor_noise(depth, SMALL, np.random.default_rng(0))
    path = tmp_path / "sensor.png"
    save_sensor_picture(depth, noisy, path, "box", crop=(40, 200, 60, 260))
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_image_noise_by_name_and_the_evaluation_config():
    from dexgen.common.config import ConfigError, from_dict
    from dexgen.scene.noise import IMAGE_NOISE, ImageNoiseConfig, apply_image_noise
    from gqcnn.evaluate import EvalConfig

    depth = np.full((48, 64), 0.7, np.float32)
    intr = Intrinsics(fx=60.0, fy=60.0, cx=31.5, cy=23.5, width=64, height=48)
    assert apply_image_noise("none", depth, intr, np.random.default_rng(0)) is depth
    for kind in ("sensor", "dexnet"):
        a = apply_image_noise(kind, depth, intr, np.random.default_rng(1))
        b = apply_image_noise(kind, depth, intr, np.random.default_rng(1))
        assert np.array_equal(a, b) and not np.array_equal(a, depth)
    with pytest.raises(ValueError, match="image noise must be one of"):
        apply_image_noise("kinect", depth, intr, np.random.default_rng(0))
    assert set(IMAGE_NOISE) == {"none", "sensor", "dexnet"}
    with pytest.raises(ValueError, match="noise must be one of"):
        ImageNoiseConfig(kind="gaussian")
    # One config shape for the evaluation and the on-policy data, loaded from YAML.
    cfg = from_dict(EvalConfig, {"noise": {"kind": "dexnet"}})
    assert cfg.noise == ImageNoiseConfig(kind="dexnet") and EvalConfig().noise.kind == "sensor"
    with pytest.raises(ConfigError, match="noise must be one of"):
        from_dict(EvalConfig, {"noise": {"kind": "gaussian"}}, "eval.yaml")
