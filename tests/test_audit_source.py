"""What a physics audit labels: a dataset's own config, or a mesh folder labelled as a given
dataset config (``dexgen physics-check MESH_DIR --dataset-config CONFIG``) or the defaults."""

import pytest

from dexgen.audit.physics_check import audit_source
from dexgen.meshes.procedural import generate_meshes


def test_mesh_folder_with_a_dataset_config(tmp_path):
    meshes = tmp_path / "meshes"
    generate_meshes(meshes, 1, seed=0)
    path = tmp_path / "ds.yaml"
    path.write_text("meshes_dir: somewhere/else\nlabels: {threshold: 0.0005}\n"
                    "views_per_pose: 2\n")
    cfg, natural = audit_source(meshes, path)
    assert cfg.meshes_dir == str(meshes) and natural is None
    assert cfg.labels.threshold == 0.0005 and cfg.views_per_pose == 2
    default, _ = audit_source(meshes)
    assert default.labels.threshold == 0.002 and default.meshes_dir == str(meshes)
    bad = tmp_path / "bad.yaml"
    bad.write_text("labels: {treshold: 0.001}\n")
    with pytest.raises(Exception, match="treshold"):
        audit_source(meshes, bad)


def test_a_dataset_is_audited_with_its_own_config(tmp_path):
    (tmp_path / "manifest.json").write_text('{"kind": "dexgen-dataset"}')
    with pytest.raises(ValueError, match="its own config"):
        audit_source(tmp_path, tmp_path / "any.yaml")
