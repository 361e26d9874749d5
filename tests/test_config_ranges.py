"""Every config value is checked when it is loaded: each declared range, and finiteness of every
number, with an error naming the file, the key path and the allowed values."""

import dataclasses
import math
import typing

import pytest

from dexgen.audit.physics_check import AuditConfig
from dexgen.common.config import ConfigError, Range, from_dict, to_dict
from dexgen.dataset.unit import DatasetConfig
from dexgen.meshes.intake import MeshConfig
from dexgen.scene.state import SceneConfig
from gqcnn.evaluate import EvalConfig
from gqcnn.train import TrainConfig

#: The top-level configs a user writes (every other config is nested in one of them).
TOP = (DatasetConfig, TrainConfig, EvalConfig, AuditConfig, MeshConfig, SceneConfig)


def numeric_fields(cls, prefix=()):
    """(key path, base type, Range or None, default) of every numeric field, nested included
    (the default of a field inside an optional config that is None by default: its class's)."""
    hints = typing.get_type_hints(cls, include_extras=True)
    defaults = to_dict(cls())
    for f in dataclasses.fields(cls):
        tp, rule = hints[f.name], None
        if typing.get_origin(tp) is typing.Annotated:
            tp, *meta = typing.get_args(tp)
            rule = next((m for m in meta if isinstance(m, Range)), None)
        if typing.get_origin(tp) in (typing.Union, __import__("types").UnionType):
            tp = next(a for a in typing.get_args(tp) if a is not type(None))
        path = (*prefix, f.name)
        if dataclasses.is_dataclass(tp):
            yield from numeric_fields(tp, path)
        elif typing.get_origin(tp) is tuple:
            inner = typing.get_args(tp)[0]
            if inner in (int, float):
                yield path, inner, rule, defaults[f.name]
        elif tp in (int, float):
            yield path, tp, rule, defaults[f.name]


def nested(path, value):
    out = value
    for key in reversed(path):
        out = {key: out}
    return out


def outside(rule: Range, tp):
    """A value just outside ``rule``."""
    if rule.ge is not None:
        return rule.ge - 1 if tp is int else rule.ge - max(1e-6, abs(rule.ge) * 0.01)
    if rule.gt is not None:
        return int(rule.gt) if tp is int else rule.gt
    if rule.le is not None:
        return rule.le + 1 if tp is int else rule.le + max(1e-6, abs(rule.le) * 0.01)
    return rule.lt


CASES = [(cls, *f) for cls in TOP for f in numeric_fields(cls)]


@pytest.mark.parametrize("cls", TOP, ids=lambda c: c.__name__)
def test_defaults_pass_their_own_checks(cls):
    assert from_dict(cls, to_dict(cls()), "defaults") == cls()


@pytest.mark.parametrize("cls,path,tp,rule,default", CASES,
                         ids=[f"{c[0].__name__}.{'.'.join(c[1])}" for c in CASES])
def test_out_of_range_and_non_finite_values_name_the_key(cls, path, tp, rule, default):
    key = ".".join(path)
    is_tuple = isinstance(default, list)
    bad_values = []
    if tp is float:
        bad_values += [math.nan, math.inf]
    if rule is not None:
        bad_values.append(outside(rule, tp))
    for bad in bad_values:
        if is_tuple:
            value = [bad, *default[1:]]
        else:
            value = bad
        with pytest.raises(ConfigError) as err:
            from_dict(cls, nested(path, value), "my.yaml")
        msg = str(err.value)
        assert msg.startswith("my.yaml: ") and key in msg, msg


def test_every_numeric_field_a_user_sets_has_a_declared_range():
    """New fields get a range too (seed-like integers may be any non-negative number)."""
    missing = sorted({".".join(p) for cls in TOP for p, tp, rule, _ in numeric_fields(cls)
                      if rule is None and tp is not float})
    assert missing == [], missing


def test_the_message_says_what_is_allowed():
    with pytest.raises(ConfigError, match=r"'shard_size' must be >= 1 and <= 1e\+07, got 0"):
        from_dict(DatasetConfig, {"shard_size": 0}, "d.yaml")
    with pytest.raises(ConfigError, match=r"'validation_fraction' must be > 0 and < 1, got 2.0"):
        from_dict(TrainConfig, {"validation_fraction": 2.0}, "t.yaml")
    with pytest.raises(ConfigError, match=r"'state.friction_mean' must be a finite number"):
        from_dict(DatasetConfig, {"state": {"friction_mean": math.nan}}, "d.yaml")
    with pytest.raises(ConfigError, match=r"'state.friction_std' must be >= 0, got -0.1"):
        from_dict(DatasetConfig, {"state": {"friction_std": -0.1}}, "d.yaml")
    with pytest.raises(ConfigError, match=r"'max_objects' must be >= 1, got -1"):
        from_dict(DatasetConfig, {"max_objects": -1}, "d.yaml")
    with pytest.raises(ConfigError, match=r"'views_per_pose' must be >= 1, got 0"):
        from_dict(DatasetConfig, {"views_per_pose": 0}, "d.yaml")
    with pytest.raises(ConfigError, match=r"'projection.crop_size' must be >= 2"):
        from_dict(DatasetConfig, {"projection": {"crop_size": 0}}, "d.yaml")
    with pytest.raises(ConfigError, match=r"'trials' must be >= 1"):
        from_dict(EvalConfig, {"trials": 0}, "e.yaml")


def test_pairs_must_be_ordered():
    with pytest.raises(ConfigError, match=r"d.yaml: 'state': friction_min, friction_max: the low"):
        from_dict(DatasetConfig, {"state": {"friction_min": 0.9, "friction_max": 0.1}}, "d.yaml")
    with pytest.raises(ConfigError, match=r"camera_radius: the low end 0.9 is above"):
        from_dict(DatasetConfig, {"state": {"camera_radius": [0.9, 0.6]}}, "d.yaml")
    with pytest.raises(ConfigError, match=r"sampler.*min_depth_offset"):
        from_dict(DatasetConfig, {"on_policy": {"sampler": {"min_depth_offset": 0.05}}}, "d.yaml")


def test_command_line_flags_are_checked_as_config_values(capsys, tmp_path):
    from dexgen.cli.main import main as dexgen_main
    from gqcnn.cli import main as gqcnn_main

    assert gqcnn_main(["evaluate", str(tmp_path / "model"), "--meshes", str(tmp_path),
                       "--trials", "0"]) == 2
    assert "command line: 'trials' must be >= 1" in capsys.readouterr().err
    assert dexgen_main(["physics-check", str(tmp_path), "--out", str(tmp_path / "o"),
                        "--grasps", "0"]) == 2
    assert "command line: 'grasps' must be >= 1" in capsys.readouterr().err
    assert dexgen_main(["physics-check", str(tmp_path), "--out", str(tmp_path / "o"),
                        "--grip-force", "-5"]) == 2
    assert "command line: 'physics.grip_force' must be > 0" in capsys.readouterr().err
    np = pytest.importorskip("numpy")
    np.save(tmp_path / "d.npy", np.full((48, 64), 0.7, np.float32))
    (tmp_path / "c.intr").write_text('{"fx": 50, "fy": 50, "cx": 31.5, "cy": 23.5, '
                                     '"width": 64, "height": 48}')
    assert gqcnn_main(["plan", str(tmp_path / "model"), "--depth", str(tmp_path / "d.npy"),
                       "--intrinsics", str(tmp_path / "c.intr"), "--num-seeds", "0"]) == 2
    assert "'sampler.num_samples' must be >= 1" in capsys.readouterr().err
