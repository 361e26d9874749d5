"""Mesh intake: cleaning, canonical frame, scaling, stable poses, bad files, procedural objects."""

import json

import numpy as np
import pytest
import trimesh

from dexgen.meshes.intake import (
    MeshConfig,
    import_meshes,
    load_entry_mesh,
    read_manifest,
)
from dexgen.meshes.merge import merge_meshes
from dexgen.meshes.procedural import FAMILIES, generate_meshes, generate_object


def write_bad_files(src):
    (src / "empty.obj").write_bytes(b"")
    (src / "notes.obj").write_text("this is a text file, not a mesh\n")
    box = trimesh.creation.box()
    v = box.vertices.copy()
    v[3] = np.nan
    lines = [f"v {a} {b} {c}" for a, b, c in v] + [f"f {a + 1} {b + 1} {c + 1}"
                                                  for a, b, c in box.faces]
    (src / "nan.obj").write_text("\n".join(lines) + "\n")
    bowl = trimesh.creation.icosphere(3)
    bowl.update_faces(bowl.triangles_center[:, 2] > -0.2)  # a big open hole
    bowl.export(src / "open.ply")


def test_import_good_and_bad_files(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    trimesh.creation.box((0.05, 0.03, 0.02)).export(src / "box.stl")
    trimesh.creation.cylinder(0.02, 0.06, sections=24).export(src / "can.off")
    cross = trimesh.util.concatenate([trimesh.creation.box((0.04, 0.01, 0.01)),
                                      trimesh.creation.box((0.01, 0.04, 0.01))])
    cross.export(src / "cross.glb")
    holed = trimesh.creation.box((0.03, 0.03, 0.03))
    holed.update_faces(np.arange(1, 12))  # one missing triangle: a small hole
    holed.export(src / "holed.obj")
    write_bad_files(src)
    manifest = import_meshes(src, tmp_path / "out")
    good = {m["id"] for m in manifest["meshes"]}
    assert good == {"box", "can", "cross", "holed"}
    reasons = {r["source"].split("/")[-1]: r["reason"] for r in manifest["rejected"]}
    assert set(reasons) == {"empty.obj", "notes.obj", "nan.obj", "open.ply"}
    assert "empty" in reasons["empty.obj"]
    assert "not a mesh" in reasons["notes.obj"]
    assert "NaN" in reasons["nan.obj"]
    assert "open surface" in reasons["open.ply"]
    entries = {e.id: e for e in read_manifest(tmp_path / "out")}
    on_disk = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert on_disk["meshes"][0]["sha256"] and on_disk["meshes"][0]["source_sha256"]
    cross_mesh = load_entry_mesh(tmp_path / "out", entries["cross"], verify=True)
    assert cross_mesh.is_watertight and len(cross_mesh.split()) == 1  # two bodies, one solid
    for e in entries.values():
        m = load_entry_mesh(tmp_path / "out", e, verify=True)
        assert m.is_watertight and m.volume > 0
        assert min(e.extents) == pytest.approx(0.04, rel=1e-6)  # Dex-Net's default scaling
        assert np.allclose(m.center_mass, 0, atol=1e-9)
        inertia = m.moment_inertia
        assert np.allclose(inertia - np.diag(np.diag(inertia)), 0, atol=1e-9 * inertia.max())
        assert e.extents[0] >= e.extents[1] >= e.extents[2]
        for X_WO in e.stable_poses:
            rest = m.copy().apply_transform(X_WO)
            assert rest.bounds[0, 2] == pytest.approx(0.0, abs=1e-9)  # on the table


def test_a_warped_hole_is_refused_a_flat_one_filled_exactly():
    """A hole whose fills differ in volume is refused with the size of the doubt; a flat one
    is filled, and the volume comes back exactly."""
    from dexgen.meshes.repair import MeshError, clean_mesh, hole_volume_bound

    octa = trimesh.convex.convex_hull(np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0],
                                                 [0, 0, 1], [0, 0, -1.0]]))
    assert len(octa.faces) == 8 and octa.volume == pytest.approx(4 / 3)
    # Two faces that share an edge: their quad of boundary vertices is warped; its two fills
    # differ by the tetrahedron of its corners, 1/3: trimesh fills it across the other
    # diagonal, volume 1, and the doubt is 1/3 of that.
    top = int(np.argmax(octa.vertices[:, 2]))
    at_top = np.flatnonzero((octa.faces == top).any(axis=1))
    shared = [f for f in at_top[1:] if len(set(octa.faces[f]) & set(octa.faces[at_top[0]])) == 2]
    open_octa = octa.copy()
    open_octa.update_faces(np.setdiff1d(np.arange(8), [at_top[0], shared[0]]))
    loop = np.unique(octa.faces[[at_top[0], shared[0]]])
    assert hole_volume_bound(octa.vertices[loop]) == pytest.approx(1 / 3)
    with pytest.raises(MeshError, match=r"differ by up to 33.3 % of the volume "
                                        r"\(max_fill_volume 2 %\)"):
        clean_mesh(open_octa)
    allowed = clean_mesh(open_octa, max_fill_volume=0.5)  # when the user allows it
    assert allowed.is_watertight and allowed.volume == pytest.approx(1.0)
    box = trimesh.creation.box((0.03, 0.02, 0.01))
    flat = box.copy()
    flat.update_faces(box.face_normals[:, 2] < 0.5)  # no top: a flat rectangular hole
    filled = clean_mesh(flat)
    assert filled.volume == pytest.approx(box.volume, rel=1e-12)


def test_corrupted_mesh_detected(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    trimesh.creation.box((0.05, 0.03, 0.02)).export(src / "box.stl")
    import_meshes(src, tmp_path / "out")
    (entry,) = read_manifest(tmp_path / "out")
    with open(tmp_path / "out" / entry.file, "ab") as fh:
        fh.write(b"garbage")
    with pytest.raises(ValueError, match="checksum"):
        load_entry_mesh(tmp_path / "out", entry, verify=True)


def test_cube_has_six_equally_likely_stable_poses(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    trimesh.creation.box((1.0, 1.0, 1.0)).export(src / "cube.stl")
    import_meshes(src, tmp_path / "out", MeshConfig(target_min_extent=None))
    (entry,) = read_manifest(tmp_path / "out")
    assert entry.scale == 1.0 and len(entry.stable_poses) == 6
    assert np.allclose(entry.stable_probabilities, 1 / 6, atol=1e-6)


def test_procedural_families_are_watertight_and_graspable(tmp_path):
    for i, fam in enumerate(FAMILIES):
        _, raw = generate_object(seed=3, index=i, complexity=3, family=fam)
        assert raw.is_watertight and raw.volume > 0, fam
    small = generate_object(5, 0, complexity=1, family="superquadric")[1]
    big = generate_object(5, 0, complexity=4, family="superquadric")[1]
    assert len(big.faces) > 4 * len(small.faces)
    m = generate_meshes(tmp_path / "a", 8, seed=1, complexity=2)
    assert len(m["meshes"]) == 8 and not m["rejected"]
    assert {e["id"].split("-")[-1] for e in m["meshes"]} == set(FAMILIES)
    for e in m["meshes"]:
        assert min(e["extents"]) == pytest.approx(0.04) and e["num_stable_poses"] >= 1


def test_procedural_determinism_and_disjoint_seeds(tmp_path):
    a = generate_meshes(tmp_path / "a", 6, seed=7)
    b = generate_meshes(tmp_path / "b", 6, seed=7, workers=2)
    c = generate_meshes(tmp_path / "c", 6, seed=8)
    sha = lambda m: {e["sha256"] for e in m["meshes"]}  # noqa: E731
    assert sha(a) == sha(b)
    assert not sha(a) & sha(c)
    assert not {e["id"] for e in a["meshes"]} & {e["id"] for e in c["meshes"]}


def test_pybullet_objects_become_single_solids(tmp_path):
    from dexgen.meshes.pybullet import import_pybullet, sources

    items = sources()
    assert sum(i.startswith("pb-random-") for i, _, _ in items) >= 1000
    assert {"pb-duck", "pb-bunny", "pb-teddy2"} <= {i for i, _, _ in items}
    manifests = import_pybullet(tmp_path, limit=6)
    ids = {s: {e["id"] for e in m["meshes"]} for s, m in manifests.items()}
    assert ids["heldout"] == {"pb-random-000", "pb-random-005"}
    assert ids["train"] == {f"pb-random-00{k}" for k in range(1, 5)}
    for split in ("train", "heldout"):
        for e in read_manifest(tmp_path / split):
            m = load_entry_mesh(tmp_path / split, e, verify=True)
            assert m.is_watertight and len(m.split(only_watertight=False)) == 1


def test_pieces_with_a_gap_are_grown_until_they_unite():
    """Two 1 cm cubes 0.4 mm apart: 2 % growth leaves them apart, 5 % unites them; 5 mm apart
    they stay two bodies and the error says so."""
    from dexgen.meshes.intake import MeshError
    from dexgen.meshes.pybullet import solidify_pieces

    def pair(gap: float) -> trimesh.Trimesh:
        a = trimesh.creation.box(extents=(0.01, 0.01, 0.01))
        b = a.copy()
        b.apply_translation([0.01 + gap, 0.0, 0.0])
        return trimesh.util.concatenate([a, b])

    with pytest.raises(MeshError, match="2 separate bodies after growing them by 2%"):
        solidify_pieces(pair(0.0004), grows=(0.02,))
    solid = solidify_pieces(pair(0.0004))
    assert solid.is_watertight and len(solid.split(only_watertight=False)) == 1
    assert solid.volume == pytest.approx(2e-6, rel=0.2)
    with pytest.raises(MeshError, match="2 separate bodies after growing them by 10%"):
        solidify_pieces(pair(0.005))


def test_merged_folders_hold_every_mesh_once(tmp_path):
    generate_meshes(tmp_path / "a", 3, seed=0)
    generate_meshes(tmp_path / "b", 2, seed=1)
    manifest = merge_meshes(tmp_path / "ab", [tmp_path / "a", tmp_path / "b"])
    merged = read_manifest(tmp_path / "ab")
    ids = [e.id for e in read_manifest(tmp_path / "a") + read_manifest(tmp_path / "b")]
    assert [e.id for e in merged] == sorted(ids) and len(manifest["merged_from"]) == 2
    for e in merged:  # every file there and as its manifest says
        load_entry_mesh(tmp_path / "ab", e, verify=True)
    with pytest.raises(ValueError, match="also in an earlier folder"):
        merge_meshes(tmp_path / "aa", [tmp_path / "a", tmp_path / "a"])
    (tmp_path / "b" / merged[-1].file).write_bytes(b"ply\n")
    with pytest.raises(ValueError, match="checksum mismatch"):
        merge_meshes(tmp_path / "ab2", [tmp_path / "a", tmp_path / "b"])


def test_merging_the_first_meshes_of_each_folder_brings_their_physics_cache(tmp_path):
    from dexgen.physics.trials import CACHE

    generate_meshes(tmp_path / "a", 3, seed=0)
    generate_meshes(tmp_path / "b", 2, seed=1)
    a, b = read_manifest(tmp_path / "a"), read_manifest(tmp_path / "b")
    (tmp_path / "a" / CACHE).mkdir()
    for e in a:  # stand-ins for cached decompositions, named by the mesh's hash
        (tmp_path / "a" / CACHE / f"{e.sha256}-0.npz").write_bytes(e.id.encode())
    merge_meshes(tmp_path / "ab", [tmp_path / "a", tmp_path / "b"], first=2)
    merged = read_manifest(tmp_path / "ab")
    assert sorted(e.id for e in merged) == sorted(e.id for e in a[:2] + b[:2])
    cached = sorted(p.name for p in (tmp_path / "ab" / CACHE).iterdir())
    assert cached == sorted(f"{e.sha256}-0.npz" for e in a[:2])
    with pytest.raises(ValueError, match="first must be at least 1"):
        merge_meshes(tmp_path / "ab3", [tmp_path / "a"], first=0)
    # the next ones: skip what the first merge took, and nothing of it comes twice
    merge_meshes(tmp_path / "next", [tmp_path / "a", tmp_path / "b"], first=2, skip=2)
    assert sorted(e.id for e in read_manifest(tmp_path / "next")) == [a[2].id]
    with pytest.raises(ValueError, match="skip must be at least 0"):
        merge_meshes(tmp_path / "ab4", [tmp_path / "a"], skip=-1)


def test_a_mesh_above_the_face_limit_is_decimated_and_rests_on_the_table():
    from dexgen.meshes.intake import MeshConfig, process_mesh

    sphere = trimesh.creation.icosphere(subdivisions=5)  # 20,480 faces, 10,242 hull vertices
    sphere.apply_scale([0.05, 0.03, 0.02])
    cfg = MeshConfig(max_faces=2000, max_hull_vertices=100)
    canon, scale, poses, probs = process_mesh(sphere, cfg)
    assert len(canon.faces) <= 2000 and canon.is_watertight
    assert len(poses) >= 1 and np.all(probs >= cfg.min_stable_probability)
    for X in poses:  # the mesh itself, not only the decimated hull, rests on z = 0
        z = canon.vertices @ X[2, :3] + X[2, 3]
        assert z.min() == pytest.approx(0.0, abs=1e-9)
    # the ellipsoid rests on its flattest side (its smallest extent vertical) most often
    R = poses[0][:3, :3]
    assert abs(R[2] @ np.array([0.0, 0.0, 1.0])) > 0.99


def test_a_1_3_m_face_mesh_is_imported_within_a_minute_and_2_gb(tmp_path):
    """The issue's case: 1.3 M faces (an icosphere of 8 subdivisions) through `dexgen meshes
    import`, in a child process whose peak memory is measured."""
    import resource
    import subprocess
    import sys

    src = tmp_path / "src"
    src.mkdir()
    big = trimesh.creation.icosphere(subdivisions=8)
    assert len(big.faces) == 1_310_720
    big.apply_scale([0.05, 0.03, 0.02])
    big.export(src / "huge.ply")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run([sys.executable, "-m", "dexgen.cli.main", "meshes", "import", str(src),
                        str(tmp_path / "out")], capture_output=True, text=True, timeout=300)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    # CPU seconds, not wall time: a shared machine's other jobs do not count
    seconds = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    peak_gb = after.ru_maxrss / 1024 ** 2
    assert r.returncode == 0, r.stderr
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert len(manifest["meshes"]) == 1 and not manifest["rejected"]
    assert seconds <= 60 and peak_gb <= 2.0, (seconds, peak_gb)


def test_every_skipped_entry_is_named(tmp_path, capsys):
    """Links to nothing, folders named like meshes and other file types are reported, and OBJ
    text saved as .stl is called what it is."""
    from dexgen.cli.main import main

    src = tmp_path / "src"
    src.mkdir()
    trimesh.creation.box((0.05, 0.03, 0.02)).export(src / "box.stl")
    (src / "gone.obj").symlink_to(src / "nowhere.obj")
    (src / "folder.obj").mkdir()
    (src / "readme.txt").write_text("not a mesh")
    (src / "obj_as.stl").write_text(trimesh.creation.box((0.02, 0.02, 0.02)).export(
        file_type="obj"))
    assert main(["meshes", "import", str(src), str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    skipped = {r["source"].split("/")[-1]: r["reason"] for r in manifest["skipped"]}
    assert skipped == {"gone.obj": "a link to nothing",
                       "folder.obj": "a folder named like a .obj file",
                       "readme.txt": skipped["readme.txt"]}
    assert "not a mesh file type (.txt" in skipped["readme.txt"]
    rejected = {r["source"].split("/")[-1]: r["reason"] for r in manifest["rejected"]}
    assert "not ASCII STL" in rejected["obj_as.stl"]
    for name in ("gone.obj", "folder.obj", "readme.txt", "obj_as.stl"):
        assert name in err


@pytest.mark.parametrize("where", ["a file", "under a file"])
def test_an_output_folder_that_cannot_be_one_exits_2(tmp_path, capsys, where):
    from dexgen.cli.main import main

    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    out = blocker if where == "a file" else blocker / "meshes"
    assert main(["meshes", "generate", str(out), "-n", "1", "-s", "0"]) == 2
    err = capsys.readouterr().err
    assert str(out) in err and "Traceback" not in err
    assert main(["generate", "configs/smoke.yaml", "--out", str(out)]) == 2
    assert str(out) in capsys.readouterr().err
