"""Typed configs: frozen dataclasses as the schema and a strict YAML loader.

The loader rejects unknown keys and missing keys, naming the key path and the file, checks the
types of scalars, and builds nested dataclasses. ``to_dict`` gives back the resolved config, which
is written next to every output it produced.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .camera import Intrinsics


class ConfigError(ValueError):
    """A config file is malformed; the message names the file and the key."""


@dataclass(frozen=True)
class MeshConfig:
    """Mesh intake: scaling and stable poses."""

    #: Scale so that the smallest extent is this many metres; null keeps the file's scale.
    target_min_extent: float | None = 0.04
    #: Stable poses with a lower probability are dropped.
    min_stable_probability: float = 0.01
    #: Holes with at most this many boundary edges are filled.
    max_hole_edges: int = 64


@dataclass(frozen=True)
class StateConfig:
    """The Dex-Net 2.0 state sampler; angles in radians, lengths in metres."""

    friction_mean: float = 0.5
    friction_std: float = 0.1
    friction_min: float = 0.0
    friction_max: float = 1.0
    #: Draw the stable pose by its probability instead of uniformly over the kept poses.
    pose_by_probability: bool = False
    planar_translation: float = 0.1
    camera_radius: tuple[float, float] = (0.65, 0.75)
    camera_azimuth: tuple[float, float] = (0.0, 2.0 * math.pi)
    camera_polar: tuple[float, float] = (0.05 * math.pi, 0.1 * math.pi)
    intrinsics: Intrinsics = field(default_factory=Intrinsics)


@dataclass(frozen=True)
class SceneConfig:
    """What ``dexgen show-state`` needs: the mesh folder and the state sampler."""

    meshes_dir: str = "data/meshes/train"
    state: StateConfig = field(default_factory=StateConfig)


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(value, tp, where: str, source: str):
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _convert(value, inner[0], where, source)
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, where, source)
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{source}: '{where}' must be a list, got {value!r}")
        return tuple(_convert(v, args[0], f"{where}[{i}]", source) for i, v in enumerate(value))
    if origin is tuple:
        if not isinstance(value, (list, tuple)) or len(value) != len(args):
            raise ConfigError(f"{source}: '{where}' must be a list of {len(args)} values, "
                              f"got {value!r}")
        return tuple(_convert(v, a, f"{where}[{i}]", source) for i, (a, v) in
                     enumerate(zip(args, value)))
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{source}: '{where}' must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{source}: '{where}' must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{source}: '{where}' must be a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{source}: '{where}' must be a string, got {value!r}")
        return value
    raise ConfigError(f"{source}: '{where}': unsupported type {_type_name(tp)}")


def _build(cls, data, where: str, source: str, strict: bool = True):
    prefix = f"{where}." if where else ""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: '{where or '<top>'}' must be a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for key in data:
        if key not in names:
            raise ConfigError(f"{source}: unknown key '{prefix}{key}' (expected one of "
                              f"{sorted(names)})")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            if strict:
                raise ConfigError(f"{source}: missing key '{prefix}{f.name}'")
            continue
        kwargs[f.name] = _convert(data[f.name], hints[f.name], prefix + f.name, source)
    return cls(**kwargs)


def from_dict(cls, data: dict, source: str = "<config>", strict: bool = True):
    """Build dataclass ``cls`` from a mapping; strict rejects missing keys too."""
    return _build(cls, data, "", source, strict)


def load_config(cls, path: str | Path, strict: bool = True):
    """Load a YAML file into dataclass ``cls``, rejecting unknown (and, if strict, missing) keys."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    return from_dict(cls, data if data is not None else {}, str(path), strict)


def to_dict(cfg) -> dict:
    """A plain, YAML/JSON-ready dict of a config (tuples become lists)."""
    def plain(v):
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v
    return plain(dataclasses.asdict(cfg))


def dump_config(cfg, path: str | Path) -> None:
    """Write the resolved config as YAML."""
    Path(path).write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
