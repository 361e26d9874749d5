"""Ray-cast depth against analytic references: a box (slab intersection), the table plane, a
sphere's silhouette, masks and determinism; the Embree scene the renderer shares with the ray
caster (one BVH, pickling, the hit-refinement rule)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import trimesh

from dexgen.common.transforms import invert, look_at, make_pose, rot_z
from dexgen.hardware.camera import Intrinsics
from dexgen.scene import embree
from dexgen.scene.embree import EmbreeMesh
from dexgen.scene.raycast import MeshRayCaster
from dexgen.scene.render import DepthRenderer, render_depth

INTR = Intrinsics(fx=525.0, fy=525.0, cx=159.5, cy=119.5, width=320, height=240)
EXTENTS = np.array([0.12, 0.08, 0.05])


def _rot_x(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rays_W(X_WC: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Camera centre (3,) and z = 1 pixel rays (H, W, 3) in the world, in float64."""
    d_C = intrinsics.pixel_rays()
    return X_WC[:3, 3], d_C @ X_WC[:3, :3].T


def _table_depth(X_WC: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """(H, W) float64 camera z of the plane z = 0 along every pixel ray (inf if none)."""
    o_W, d_W = _rays_W(X_WC, intrinsics)
    t = -o_W[2] / d_W[..., 2]
    return np.where(t > 0, t, np.inf)


def _box_depth(X_WO: np.ndarray, X_WC: np.ndarray, intrinsics: Intrinsics,
               extents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slab test in float64: (entry t (H, W), inf where missed; margin (H, W) by which the ray
    is inside the box's silhouette, in units of t, small near silhouette edges)."""
    o_W, d_W = _rays_W(X_WC, intrinsics)
    X_OW = invert(X_WO)
    o_O = X_OW[:3, :3] @ o_W + X_OW[:3, 3]
    d_O = d_W @ X_OW[:3, :3].T
    half = extents / 2
    with np.errstate(divide="ignore"):
        t1 = (-half - o_O) / d_O
        t2 = (half - o_O) / d_O
    t_in = np.minimum(t1, t2).max(axis=-1)
    t_out = np.maximum(t1, t2).min(axis=-1)
    hit = (t_in <= t_out) & (t_in > 0)
    return np.where(hit, t_in, np.inf), t_out - t_in


@pytest.fixture(scope="module")
def box_scene():
    mesh = trimesh.creation.box(extents=EXTENTS)
    # On the table, turned about z; a camera above it with a tilt.
    X_WO = make_pose(rot_z(0.4), [0.01, -0.02, EXTENTS[2] / 2])
    X_WC = look_at([0.15, -0.1, 0.6], [0.0, 0.0, 0.0])
    return DepthRenderer(mesh), X_WO, X_WC


def test_box_depth_matches_slab_intersection(box_scene):
    renderer, X_WO, X_WC = box_scene
    depth, mask = renderer.render(X_WO, X_WC, INTR, dtype=np.float64)
    t_box, margin = _box_depth(X_WO, X_WC, INTR, EXTENTS)
    t_table = _table_depth(X_WC, INTR)
    expected_mask = t_box < t_table
    assert expected_mask.sum() > 2000  # the box covers a good part of the image
    # Masks agree except where a ray passes within ~1e-6 m of a box edge.
    clear = margin > 1e-5
    assert np.array_equal(mask[clear], expected_mask[clear])
    both = mask & expected_mask
    assert np.abs(depth[both] - t_box[both]).max() < 1e-5
    # In float64 the refinement on the hit triangle's plane leaves only rounding (Embree's own
    # float32 distance is off by ~1e-7 m).
    assert np.abs(depth[both] - t_box[both]).max() < 1e-12
    # Float32 output: the same, rounded.
    depth32, mask32 = renderer.render(X_WO, X_WC, INTR)
    assert depth32.dtype == np.float32 and np.array_equal(mask32, mask)
    assert np.abs(depth32[both] - t_box[both]).max() < 1e-5


@pytest.mark.parametrize("z", [0.15, 0.0])  # in the air; half sunk into the table
def test_general_pose_box(box_scene, z):
    renderer, _, X_WC = box_scene
    X_WO = make_pose(rot_z(-0.7) @ _rot_x(0.5), [-0.02, 0.03, z])
    depth, mask = renderer.render(X_WO, X_WC, INTR, dtype=np.float64)
    t_box, margin = _box_depth(X_WO, X_WC, INTR, EXTENTS)
    t_table = _table_depth(X_WC, INTR)
    expected_mask = t_box < t_table
    # Away from the box's edges and from where it pierces the table, the masks agree.
    clear = (margin > 1e-5) & (np.abs(t_box - t_table) > 1e-5)
    assert np.array_equal(mask[clear], expected_mask[clear])
    both = mask & expected_mask
    assert both.sum() > 1000
    assert np.abs(depth[both] - t_box[both]).max() < 1e-5
    np.testing.assert_allclose(depth[~mask], t_table[~mask], rtol=1e-9)


def test_horizon_in_view():
    # A camera looking level: the rays above the horizon miss the table and read 0.
    mesh = trimesh.creation.box(extents=EXTENTS)
    X_WO = make_pose(np.eye(3), [0.5, 0.0, EXTENTS[2] / 2])
    X_WC = look_at([0.0, 0.0, 0.05], [1.0, 0.0, 0.05])
    depth, mask = render_depth(mesh, X_WO, X_WC, INTR, dtype=np.float64)
    t_table = _table_depth(X_WC, INTR)
    sky = ~np.isfinite(t_table)
    assert sky.mean() > 0.4 and not mask[sky].all()
    assert np.all(depth[sky & ~mask] == 0)
    np.testing.assert_allclose(depth[~sky & ~mask], t_table[~sky & ~mask], rtol=1e-9)
    t_box, _ = _box_depth(X_WO, X_WC, INTR, EXTENTS)
    assert mask.sum() > 100
    assert np.abs(depth[mask] - t_box[mask]).max() < 1e-5


def test_table_depth_is_exact(box_scene):
    renderer, X_WO, X_WC = box_scene
    depth, mask = renderer.render(X_WO, X_WC, INTR, dtype=np.float64)
    t_table = _table_depth(X_WC, INTR)
    table_px = ~mask
    assert np.all(np.isfinite(t_table[table_px]))
    np.testing.assert_allclose(depth[table_px], t_table[table_px], rtol=1e-9, atol=0)
    depth32, _ = renderer.render(X_WO, X_WC, INTR)
    np.testing.assert_allclose(depth32[table_px], t_table[table_px], rtol=6e-8, atol=0)


def test_without_table_misses_are_zero(box_scene):
    renderer, X_WO, X_WC = box_scene
    depth, mask = renderer.render(X_WO, X_WC, INTR, table=False)
    assert np.all(depth[~mask] == 0)
    assert np.all(depth[mask] > 0)
    depth_t, mask_t = renderer.render(X_WO, X_WC, INTR)
    assert np.array_equal(mask, mask_t)  # the box sits on the table: nothing hidden
    assert np.array_equal(depth[mask], depth_t[mask])


def test_table_hides_the_part_below_it():
    mesh = trimesh.creation.box(extents=EXTENTS)
    X_WO = make_pose(np.eye(3), [0.0, 0.0, -0.2])  # entirely under the table
    X_WC = look_at([0.0, 0.0, 0.5], [0.0, 0.0, 0.0])
    depth, mask = render_depth(mesh, X_WO, X_WC, INTR)
    assert not mask.any()
    np.testing.assert_allclose(depth, _table_depth(X_WC, INTR), rtol=1e-7)


def test_sphere_silhouette_radius():
    radius, distance = 0.05, 0.5
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=radius)
    intr = Intrinsics()  # Primesense 640 x 480
    X_WO = make_pose(np.eye(3), [0.0, 0.0, radius])
    X_WC = look_at([0.0, 0.0, radius + distance], [0.0, 0.0, radius])
    depth, mask = DepthRenderer(mesh).render(X_WO, X_WC, intr)
    # A sphere at distance D on the optical axis projects to a circle of radius
    # f * r / sqrt(D^2 - r^2) pixels (the tangent cone's half-angle is asin(r / D)).
    r_px = intr.fx * radius / np.sqrt(distance**2 - radius**2)
    rows, cols = np.nonzero(mask)
    r_area = np.sqrt(mask.sum() / np.pi)
    r_max = np.hypot(rows - intr.cy, cols - intr.cx).max()
    assert abs(r_area - r_px) < 1.0
    assert abs(r_max - r_px) < 1.0
    # The nearest point is the pole, at camera z = D - r.
    assert abs(depth[mask].min() - (distance - radius)) < 1e-4
    # Inside the silhouette the depth follows the sphere within the facets' sag (~1e-5 m), which
    # grows along grazing rays near the rim.
    d_C = intr.pixel_rays()[mask]
    b = d_C[:, 2] * distance
    a = np.einsum("ij,ij->i", d_C, d_C)
    disc = b**2 - a * (distance**2 - radius**2)
    ok = disc > 0
    t_sphere = (b[ok] - np.sqrt(disc[ok])) / a[ok]
    error = np.abs(depth[mask][ok] - t_sphere)
    inner = np.hypot(rows - intr.cy, cols - intr.cx)[ok] < 0.8 * r_px
    assert error[inner].max() < 5e-5
    assert error.max() < 1e-3


def test_same_inputs_same_image(box_scene):
    renderer, X_WO, X_WC = box_scene
    d1, m1 = renderer.render(X_WO, X_WC, INTR)
    d2, m2 = renderer.render(X_WO, X_WC, INTR)
    d3, m3 = render_depth(trimesh.creation.box(extents=EXTENTS), X_WO, X_WC, INTR)
    assert np.array_equal(d1, d2) and np.array_equal(m1, m2)
    assert np.array_equal(d1, d3) and np.array_equal(m1, m3)


def test_pickle_round_trip(box_scene):
    renderer, X_WO, X_WC = box_scene
    copy = pickle.loads(pickle.dumps(renderer))
    d1, m1 = renderer.render(X_WO, X_WC, INTR)
    d2, m2 = copy.render(X_WO, X_WC, INTR)
    assert np.array_equal(d1, d2) and np.array_equal(m1, m2)


def test_culling_does_not_change_the_image(box_scene, monkeypatch):
    renderer, X_WO, X_WC = box_scene
    d1, m1 = renderer.render(X_WO, X_WC, INTR)
    monkeypatch.setattr(renderer, "_cull_rect",
                        lambda X_CO, intr: (0, intr.height, 0, intr.width))
    d2, m2 = renderer.render(X_WO, X_WC, INTR)
    assert np.array_equal(d1, d2) and np.array_equal(m1, m2)


def test_object_out_of_view_and_behind_camera(box_scene):
    renderer, _, X_WC = box_scene
    far_away = make_pose(np.eye(3), [5.0, 0.0, 0.1])
    depth, mask = renderer.render(far_away, X_WC, INTR)
    assert not mask.any()
    # Camera inside the box: corners behind the camera, every ray cast, back faces hit.
    X_WO = make_pose(np.eye(3), X_WC[:3, 3])
    depth, mask = renderer.render(X_WO, X_WC, INTR)
    assert mask.all() and np.all(depth > 0)


def test_bad_inputs_raise(box_scene):
    renderer, X_WO, X_WC = box_scene
    with pytest.raises(ValueError, match="X_WO"):
        renderer.render(X_WO[:3], X_WC, INTR)
    with pytest.raises(ValueError, match="X_WC"):
        renderer.render(X_WO, np.full((4, 4), np.nan), INTR)
    with pytest.raises(ValueError, match="intrinsics"):
        renderer.render(X_WO, X_WC, INTR.K)
    with pytest.raises(ValueError, match="dtype"):
        renderer.render(X_WO, X_WC, INTR, dtype=np.int32)


# The shared Embree scene (dexgen.scene.embree): one BVH for the renderer and the ray caster.


def test_one_bvh_shared_by_renderer_and_caster(monkeypatch):
    import dexgen.scene.embree as embree_module

    built = []
    scene_class = embree_module.rtcore_scene.EmbreeScene

    def counting_scene():
        built.append(1)
        return scene_class()

    monkeypatch.setattr(embree_module.rtcore_scene, "EmbreeScene", counting_scene)
    mesh = trimesh.creation.box(extents=EXTENTS)
    renderer = DepthRenderer(mesh)
    caster = MeshRayCaster(mesh, renderer.scene)
    assert len(built) == 1 and isinstance(renderer.scene, EmbreeMesh)
    assert caster.scene is renderer.scene
    # An EmbreeMesh given to either is used as it is.
    shared = EmbreeMesh(mesh)
    assert DepthRenderer(shared).scene is shared and MeshRayCaster(shared).scene is shared
    assert MeshRayCaster(mesh, shared).scene is shared
    assert len(built) == 2
    with pytest.raises(ValueError, match="another mesh"):
        MeshRayCaster(trimesh.creation.box(extents=2 * EXTENTS), shared)
    with pytest.raises(TypeError, match="EmbreeMesh"):
        MeshRayCaster(mesh, shared.scene)


def test_caster_and_renderer_agree(box_scene):
    # The pixel rays of a view cast by the ray caster (unit directions, object frame) meet the
    # box where the renderer's depth says: t |d_C| = camera z.
    renderer, X_WO, X_WC = box_scene
    caster = MeshRayCaster(renderer.scene.to_trimesh(), renderer.scene)
    depth, mask = renderer.render(X_WO, X_WC, INTR, table=False, dtype=np.float64)
    X_OC = invert(X_WO) @ X_WC
    d_C = INTR.pixel_rays()[mask]
    length = np.linalg.norm(d_C, axis=1)
    d_O = (d_C / length[:, None]) @ X_OC[:3, :3].T
    t, face = caster.first_hits(np.broadcast_to(X_OC[:3, 3], d_O.shape), d_O)
    assert np.all(face >= 0)
    np.testing.assert_allclose(t / length, depth[mask], rtol=0, atol=1e-12)


def test_embree_mesh_pickles_by_its_mesh(box_scene):
    renderer, X_WO, X_WC = box_scene
    mesh = renderer.scene
    copy = pickle.loads(pickle.dumps(mesh))
    assert copy is not mesh and copy.scene is not mesh.scene
    for name in ("vertices", "faces", "planes"):
        assert np.array_equal(getattr(copy, name), getattr(mesh, name))
    rng = np.random.default_rng(0)
    o = rng.uniform(-0.1, 0.1, (1000, 3)).astype(np.float32)
    d = rng.normal(size=(1000, 3)).astype(np.float32)
    for a, b in zip(mesh.intersect(o, d), copy.intersect(o, d)):
        assert np.array_equal(a, b)
    # A renderer and a caster pickled together still share one scene.
    caster = MeshRayCaster(mesh.to_trimesh(), mesh)
    r2, c2 = pickle.loads(pickle.dumps((renderer, caster)))
    assert r2.scene is c2.scene
    t1, f1 = caster.first_hits(o.astype(np.float64), d / np.linalg.norm(d, axis=1)[:, None])
    t2, f2 = c2.first_hits(o.astype(np.float64), d / np.linalg.norm(d, axis=1)[:, None])
    assert np.array_equal(t1, t2) and np.array_equal(f1, f2)
    assert np.array_equal(renderer.render(X_WO, X_WC, INTR)[0], r2.render(X_WO, X_WC, INTR)[0])


def test_planes_are_unit_and_hold_the_vertices():
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    emb = EmbreeMesh(mesh)
    assert emb.planes.shape == (len(mesh.faces), 4)
    np.testing.assert_allclose(np.linalg.norm(emb.normals, axis=1), 1.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(emb.normals, mesh.face_normals, atol=1e-12)  # outward
    for i in range(3):
        p = emb.vertices[emb.faces[:, i]]
        np.testing.assert_allclose(np.einsum("ij,ij->i", emb.normals, p), emb.offsets,
                                   rtol=0, atol=1e-16)
    caster = MeshRayCaster(emb)
    assert np.array_equal(caster.face_normals, emb.normals)
    assert np.array_equal(caster.plane_offsets, emb.offsets)


def test_accept_rule():
    rtol, floor = embree.REFINE_RTOL, embree.REFINE_MIN_T
    te = np.array([0.5, 0.5, 0.5, 1e-6, 1e-6, 0.5, 0.5])
    t = np.array([0.5, 0.5 * (1 + 0.9 * rtol), 0.5 * (1 + 1.1 * rtol),
                  1e-6 + 0.9 * rtol * floor, 1e-6 + 1.1 * rtol * floor, np.nan, np.inf])
    accepted = embree.accept_refined(t, te)
    assert accepted.tolist() == [True, True, False, True, False, False, False]
    chosen = embree.choose_refined(t.copy(), te.astype(np.float32))
    assert np.array_equal(chosen[accepted], t[accepted])
    assert np.array_equal(chosen[~accepted], te.astype(np.float32).astype(np.float64)[~accepted])


def test_embree_mesh_validates_the_mesh():
    box = trimesh.creation.box(extents=EXTENTS)
    bad_vertices = box.vertices.copy()
    bad_vertices[0, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        DepthRenderer(trimesh.Trimesh(bad_vertices, box.faces, process=False))
    with pytest.raises(ValueError, match="out of range"):
        MeshRayCaster(trimesh.Trimesh(box.vertices, box.faces + 100, process=False))
    with pytest.raises(ValueError, match="faces"):
        EmbreeMesh(trimesh.Trimesh(box.vertices, np.zeros((0, 3), int), process=False))
    with pytest.raises(TypeError, match="float32"):
        EmbreeMesh(box).intersect(np.zeros((1, 3)), np.ones((1, 3)))
