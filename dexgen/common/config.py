"""The typed config loader: frozen dataclasses are the schema, a YAML file holds what it overrides.

Each config dataclass lives beside the code it configures (``dexgen.scene.state.StateConfig``,
``dexgen.grasps.labels.LabelConfig``, ``gqcnn.train.TrainConfig``, ...) and its field defaults are
the
one home of every setting. A YAML file (or mapping) names only what differs: the loader fills the
missing keys from the dataclass defaults (as Drake's typed YAML loading does), rejects unknown keys
and wrong types naming the key path and the file, and builds nested dataclasses. A field without
a default is required. ``to_dict`` gives back the resolved config, which is written next to every
output it produced. A removed option is listed in its class's ``RETIRED`` ({name: its old
default}): a file or record (a dataset manifest, a model's ``model.json``) that holds it at that
value, where it did nothing, still loads; any other value is refused.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path

import yaml

from dexgen.common.files import write_text


class ConfigError(ValueError):
    """A config file is malformed; the message names the file and the key."""


@dataclasses.dataclass(frozen=True)
class Range:
    """The allowed values of a number, declared beside its field as
    ``Annotated[float, Range(gt=0)]`` and checked when a config is loaded (each element of a
    tuple; ``None`` of an optional field passes). Every float must also be finite unless
    ``finite`` is false (a bound may then be ``inf``)."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    finite: bool = True

    def describe(self) -> str:
        low = (f">= {self.ge:g}" if self.ge is not None else
               f"> {self.gt:g}" if self.gt is not None else "")
        high = (f"<= {self.le:g}" if self.le is not None else
                f"< {self.lt:g}" if self.lt is not None else "")
        return " and ".join(p for p in (low, high) if p) or "finite"

    def allows(self, v: float) -> bool:
        if self.finite and not math.isfinite(v):
            return False
        return not ((self.ge is not None and not v >= self.ge)
                    or (self.gt is not None and not v > self.gt)
                    or (self.le is not None and not v <= self.le)
                    or (self.lt is not None and not v < self.lt))


#: Common ranges.
POSITIVE = Range(gt=0.0)
NON_NEGATIVE = Range(ge=0.0)
FRACTION = Range(ge=0.0, le=1.0)
AT_LEAST_ONE = Range(ge=1)


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(value, tp, where: str, source: str):
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Annotated:
        out = _convert(value, args[0], where, source)
        for rule in (a for a in args[1:] if isinstance(a, Range)):
            _check_range(out, rule, where, source)
        return out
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
        if not math.isfinite(value):
            raise ConfigError(f"{source}: '{where}' must be a finite number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{source}: '{where}' must be a string, got {value!r}")
        return value
    raise ConfigError(f"{source}: '{where}': unsupported type {_type_name(tp)}")


def _check_range(value, rule: Range, where: str, source: str) -> None:
    """Raise ConfigError unless ``value`` (a number, a tuple of numbers or None) is in
    ``rule``."""
    if value is None:
        return
    for i, v in enumerate(value if isinstance(value, tuple) else (value,)):
        if not rule.allows(v):
            at = f"{where}[{i}]" if isinstance(value, tuple) else where
            raise ConfigError(f"{source}: '{at}' must be {rule.describe()}, got {v!r}")


def _build(cls, data, where: str, source: str):
    prefix = f"{where}." if where else ""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: '{where or '<top>'}' must be a mapping, got {data!r}")
    hints = typing.get_type_hints(cls, include_extras=True)
    names = {f.name for f in dataclasses.fields(cls)}
    retired = getattr(cls, "RETIRED", {})
    for key in data:
        if key in retired and key not in names:
            if not _inert(data[key], retired[key]):
                raise ConfigError(f"{source}: '{prefix}{key}' is no longer an option (a record "
                                  f"of it at its old default {retired[key]!r} loads, as nothing)")
        elif key not in names:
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


def _inert(value, default) -> bool:
    """Whether a retired option's recorded ``value`` is its old ``default`` (a bool only as a
    bool)."""
    return isinstance(value, bool) == isinstance(default, bool) and value == default


def from_dict(cls, data: dict, source: str = "<config>"):
    """Build dataclass ``cls`` from a mapping holding what differs from its defaults."""
    return _build(cls, data, "", source)


def with_overrides(cfg, overrides: dict, source: str = "command line"):
    """``cfg`` with the nested ``overrides`` (e.g. ``{"physics": {"grip_force": 10.0}}``, the
    values of command-line flags) applied and checked as a loaded file's values are: a
    :class:`ConfigError` names ``source`` and the key path."""
    def merge(base: dict, over: dict) -> dict:
        out = dict(base)
        for key, value in over.items():
            out[key] = (merge(base.get(key) or {}, value) if isinstance(value, dict)
                        else value)
        return out
    return from_dict(type(cfg), merge(to_dict(cfg), overrides), source)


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
