"""Strict config loading and the scene commands of the ``dexgen`` CLI."""

import dataclasses

import pytest
import yaml

from dexgen.cli.main import main
from dexgen.common.config import ConfigError, dump_config, from_dict, load_config, to_dict
from dexgen.scene.state import SceneConfig


def test_strict_loader_names_key_and_file(tmp_path):
    path = tmp_path / "scene.yaml"
    dump_config(SceneConfig(), path)
    assert load_config(SceneConfig, path) == SceneConfig()
    data = yaml.safe_load(path.read_text())
    data["state"]["colour"] = 1
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"scene.yaml: unknown key 'state.colour'"):
        load_config(SceneConfig, path)
    del data["state"]["colour"]
    data["state"]["friction_std"] = "wide"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"'state.friction_std' must be a number"):
        load_config(SceneConfig, path)


def test_missing_keys_take_the_defaults(tmp_path):
    path = tmp_path / "partial.yaml"
    path.write_text("state:\n  friction_std: 0.2\n")
    cfg = load_config(SceneConfig, path)
    assert cfg.state.friction_std == 0.2
    assert cfg.state.friction_mean == SceneConfig().state.friction_mean
    assert cfg.meshes_dir == SceneConfig().meshes_dir
    path.write_text("")  # an empty file is every default
    assert load_config(SceneConfig, path) == SceneConfig()


def test_required_fields_and_dataclass_checks_are_config_errors():
    @dataclasses.dataclass(frozen=True)
    class Needs:
        size: int
        rate: float = 0.5

        def __post_init__(self):
            if self.rate <= 0:
                raise ValueError(f"rate must be positive, got {self.rate}")

    with pytest.raises(ConfigError, match=r"x.yaml: missing required key 'size'"):
        from_dict(Needs, {"rate": 1.0}, "x.yaml")
    with pytest.raises(ConfigError, match=r"x.yaml: .*rate must be positive"):
        from_dict(Needs, {"size": 1, "rate": -1.0}, "x.yaml")


def test_shipped_configs_hold_only_overrides():
    from dexgen.dataset.pipeline import DatasetConfig
    from gqcnn.train import TrainConfig

    default = load_config(DatasetConfig, "configs/default.yaml")
    # Dex-Net 2.0's settings, plus the planner's own candidates (on_policy) and finer crops
    # (projection.crop_size), and nothing else.
    assert dataclasses.replace(default, on_policy=DatasetConfig().on_policy,
                               projection=DatasetConfig().projection) == DatasetConfig()
    assert default.on_policy.per_view > 0
    assert default.projection == dataclasses.replace(DatasetConfig().projection, crop_size=64)
    smoke = load_config(DatasetConfig, "configs/smoke.yaml")
    assert smoke.labels.robust.num_samples == 10 and smoke.labels.gripper == default.labels.gripper
    shipped = (("configs/default.yaml", DatasetConfig), ("configs/smoke.yaml", DatasetConfig),
               ("configs/train.yaml", TrainConfig), ("configs/finetune.yaml", TrainConfig),
               ("configs/scene.yaml", SceneConfig))
    for path, cls in shipped:
        written = yaml.safe_load(open(path)) or {}
        assert not _repeated_defaults(written, to_dict(cls())), path
    assert _repeated_defaults({"epochs": 10, "augment": {"enabled": True}},
                              to_dict(TrainConfig())) == [".epochs", ".augment.enabled"]


def _repeated_defaults(data: dict, ref: dict, where: str = "") -> list[str]:
    """The keys of ``data`` whose value is the default ``ref`` holds."""
    out = []
    for k, v in data.items():
        if isinstance(v, dict):
            out += _repeated_defaults(v, ref[k], f"{where}.{k}")
        elif v == ref[k]:
            out.append(f"{where}.{k}")
    return out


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


def test_progress_lines_in_a_log(caplog):
    """Off a terminal (pytest captures standard error) progress is log lines: one per interval
    and one at the end, with the count, share, rate and postfix."""
    import logging

    from dexgen.common.progress import LogProgress, progress_bar

    bar = progress_bar(10, "objects", "obj", interval_s=0.0)
    assert isinstance(bar, LogProgress)
    with caplog.at_level(logging.INFO, logger="progress"):
        with bar:
            for _ in range(10):
                bar.set_postfix(datapoints=5)
                bar.update()
    lines = [r.getMessage() for r in caplog.records if r.name == "progress"]
    assert len(lines) == 11  # ten updates at interval 0, and the close
    assert lines[4].startswith("objects: 5/10 obj (50%)") and "datapoints=5" in lines[4]
    assert "eta" in lines[4] and "eta" not in lines[-1]
    quiet = LogProgress(10, "trials", "trial", interval_s=3600.0)
    with caplog.at_level(logging.INFO, logger="progress"):
        caplog.clear()
        for _ in range(10):
            quiet.update()
        quiet.close()
        quiet.close()
    assert len([r for r in caplog.records if r.name == "progress"]) == 1
    slow = LogProgress(4, "physics", "obj", interval_s=3600.0)
    slow.t0 -= 60.0  # one object done after a minute: a rate in seconds per object
    slow.update()
    with caplog.at_level(logging.INFO, logger="progress"):
        caplog.clear()
        slow.close()
    assert "60.0 s/obj" in caplog.records[-1].getMessage()
