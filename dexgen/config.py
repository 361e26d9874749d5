"""The typed config loader: frozen dataclasses are the schema, a YAML file holds what it overrides.

Each config dataclass lives beside the code it configures (``dexgen.state.StateConfig``,
``dexgen.labels.LabelConfig``, ``gqcnn.train.TrainConfig``, ...) and its field defaults are the
one home of every setting. A YAML file (or mapping) names only what differs: the loader fills the
missing keys from the dataclass defaults (as Drake's typed YAML loading does), rejects unknown keys
and wrong types naming the key path and the file, and builds nested dataclasses. A field without
a default is required. ``to_dict`` gives back the resolved config, which is written next to every
output it produced.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path

import yaml

from .files import write_text


class ConfigError(ValueError):
    """A config file is malformed; the message names the file and the key."""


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


def _build(cls, data, where: str, source: str):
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
            required = (f.default is dataclasses.MISSING
                        and f.default_factory is dataclasses.MISSING)
            if required:
                raise ConfigError(f"{source}: missing required key '{prefix}{f.name}'")
            continue  # the dataclass default
        kwargs[f.name] = _convert(data[f.name], hints[f.name], prefix + f.name, source)
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:  # a dataclass's own check (__post_init__)
        raise ConfigError(f"{source}: '{where or '<top>'}': {exc}") from None


def from_dict(cls, data: dict, source: str = "<config>"):
    """Build dataclass ``cls`` from a mapping holding what differs from its defaults."""
    return _build(cls, data, "", source)


def load_config(cls, path: str | Path):
    """Load a YAML file into dataclass ``cls``: missing keys take the defaults, unknown keys and
    wrong types are a :class:`ConfigError` naming the file and the key."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    return from_dict(cls, data if data is not None else {}, str(path))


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
    write_text(path, yaml.safe_dump(to_dict(cfg), sort_keys=False))
