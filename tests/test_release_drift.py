"""studies.release_drift: a record is repeatable in one environment, and the comparisons see what
moved (a value, an outcome, a frame) and what did not (the solid)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import trimesh
from extras import need

from dexgen.meshes.intake import read_manifest
from dexgen.meshes.procedural import generate_meshes
from studies.release_drift import compare, compare_folders, record


def test_compare_counts_identical_arrays_differences_and_flips():
    a = {"render/x/depth0": np.zeros((2, 3), np.float32), "labels/x/positive": np.zeros(4, bool),
         "labels/x/robust_epsilon": np.ones(4)}
    b = {"render/x/depth0": np.zeros((2, 3), np.float32),
         "labels/x/positive": np.array([True, False, False, False]),
         "labels/x/robust_epsilon": np.array([1.0, 1.0, 1.5, 1.0])}
    rows = {r["stage"]: r for r in compare(a, b)}
    assert rows["render"]["identical"] == rows["render"]["arrays"] == 1
    assert rows["labels"]["identical"] == 0 and rows["labels"]["flipped"] == 1
    assert rows["labels"]["compared"] == 4
    assert rows["labels"]["max_abs_diff"] == pytest.approx(0.5)
    assert rows["labels"]["worst"] == "labels/x/robust_epsilon"


def test_folders_tell_a_turned_frame_from_another_solid(tmp_path):
    generate_meshes(tmp_path / "a", 3, seed=0, family="extrusion")
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    rows = compare_folders(tmp_path / "a", tmp_path / "b")
    assert all(r["identical"] and r["same_solid"] and not r["frame_moved"] for r in rows)
    # The first object turned half a turn about z: the same solid in another frame.
    entry = read_manifest(tmp_path / "b")[0]
    mesh = trimesh.load(tmp_path / "b" / entry.file, force="mesh", process=False)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi, [0, 0, 1]))
    mesh.export(tmp_path / "b" / entry.file)
    # The second object scaled by 1 %: another solid.
    entry2 = read_manifest(tmp_path / "b")[1]
    mesh2 = trimesh.load(tmp_path / "b" / entry2.file, force="mesh", process=False)
    mesh2.apply_scale(1.01)
    mesh2.export(tmp_path / "b" / entry2.file)
    rows = compare_folders(tmp_path / "a", tmp_path / "b")
    assert rows[0]["same_solid"] and rows[0]["frame_moved"]
    assert not rows[1]["same_solid"]
    assert rows[2]["same_solid"] and not rows[2]["frame_moved"]
    assert json.dumps(rows)  # the rows are what --out writes


def test_record_is_repeatable(tmp_path):
    need("mujoco", "physics")
    generate_meshes(tmp_path / "m", 1, seed=0, family="convex")
    a, b = record(tmp_path / "m"), record(tmp_path / "m")
    stages = {k.split("/", 1)[0] for k in a}
    assert stages == {"poses", "render", "sensor", "labels", "physics"}
    rows = compare(a, b)
    assert all(r["identical"] == r["arrays"] for r in rows), rows
    # Physics on another record's grasps gives the same trials when the grasps are the same.
    np.savez(tmp_path / "a.npz", **a)
    c = record(tmp_path / "m", grasps_from=tmp_path / "a.npz")
    assert all(np.array_equal(a[k], c[k]) for k in a if k.startswith("physics/"))
