"""Strict config loading and the scene commands of the ``dexgen`` CLI."""

import pytest
import yaml

from dexgen.cli import main
from dexgen.config import ConfigError, SceneConfig, dump_config, load_config, to_dict


def test_strict_loader_names_key_and_file(tmp_path):
    path = tmp_path / "scene.yaml"
    dump_config(SceneConfig(), path)
    assert load_config(SceneConfig, path) == SceneConfig()
    data = yaml.safe_load(path.read_text())
    data["state"]["colour"] = 1
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"scene.yaml: unknown key 'state.colour'"):
        load_config(SceneConfig, path)
    del data["state"]["colour"], data["state"]["friction_std"]
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"missing key 'state.friction_std'"):
        load_config(SceneConfig, path)
    data["state"]["friction_std"] = "wide"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"'state.friction_std' must be a number"):
        load_config(SceneConfig, path)


def test_shipped_scene_config_loads():
    cfg = load_config(SceneConfig, "configs/scene.yaml")
    assert to_dict(cfg) == to_dict(SceneConfig())


def test_generate_then_show_state(tmp_path, capsys):
    meshes = tmp_path / "meshes"
    assert main(["meshes", "generate", str(meshes), "-n", "2", "-s", "4"]) == 0
    cfg = tmp_path / "scene.yaml"
    dump_config(SceneConfig(meshes_dir=str(meshes)), cfg)
    out = tmp_path / "state.png"
    assert main(["show-state", str(cfg), "--seed", "1", "--out", str(out), "--noise"]) == 0
    assert out.stat().st_size > 10_000 and out.read_bytes()[:4] == b"\x89PNG"
    assert "proc-s4-" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    dump_config(SceneConfig(meshes_dir=str(tmp_path / "nowhere")), bad)
    assert main(["show-state", str(bad), "--out", str(out)]) == 2
    assert "manifest" in capsys.readouterr().err
