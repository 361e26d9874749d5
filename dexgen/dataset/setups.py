"""A setup: one file that says which gripper and which camera the data, the model and the planner
are for (``configs/setups/*.yaml``).

The gripper (:class:`dexgen.hardware.gripper.GripperConfig`: opening, jaw and palm boxes or a mesh,
the
contact patch's radius for the soft-finger model) and the camera (intrinsics, working distance
and view angles, the sensor model's constants). :func:`apply_setup` writes these values into the
homes the pipeline reads them from (the labels' gripper and finger radius, the state sampler's
camera, the sensor model of the on-policy rows and of the views), so a dataset made with a setup
is a dataset made with those values; the setup's name and contents are recorded in the dataset's
manifest, and from there in every model trained on it. A config file that sets one of the values
the setup owns to something else is refused, naming both files.

``dexnet2`` is Dex-Net 2.0's setup (the defaults of every config: the dataset it gives is byte for
byte the one the defaults give).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

from dexgen.common.config import NON_NEGATIVE, POSITIVE, ConfigError, Range, load_config, to_dict
from dexgen.hardware.camera import Intrinsics
from dexgen.hardware.gripper import GripperConfig
from dexgen.scene.sensor import SensorConfig

#: The folder of the shipped setups; a setup is named by its file there or given as a path.
SETUPS_DIR = Path(__file__).resolve().parents[2] / "configs" / "setups"


@dataclass(frozen=True)
class CameraSetup:
    """A depth camera and where it looks from (metres, radians)."""

    intrinsics: Intrinsics
    #: Distance from the camera to the table's origin, (min, max).
    radius: Annotated[tuple[float, float], POSITIVE] = (0.65, 0.75)
    #: Angle of the view axis from the table normal, (min, max).
    polar: Annotated[tuple[float, float], Range(ge=0.0, lt=math.pi / 2)] = (
        0.05 * math.pi, 0.1 * math.pi)
    #: Angle around the table normal, (min, max).
    azimuth: Annotated[tuple[float, float], Range(ge=-4 * math.pi, le=4 * math.pi)] = (
        0.0, 2.0 * math.pi)
    #: The sensor model's constants (:mod:`dexgen.scene.sensor`).
    sensor: SensorConfig = field(default_factory=SensorConfig)

    def __post_init__(self) -> None:
        for name in ("radius", "polar", "azimuth"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"{name}: the low end {lo} is above the high end {hi}")


@dataclass(frozen=True)
class SetupConfig:
    """A gripper and a camera (see the module docstring). ``name``, ``gripper`` and ``camera``
    (with its ``intrinsics``) are required: a setup file states them."""

    name: str
    gripper: GripperConfig
    camera: CameraSetup
    #: Radius of the soft contact patch of each pad, m (the torsion the pads resist,
    #: gamma = 2/3 mu r; :mod:`dexgen.grasps.robust`).
    finger_radius: Annotated[float, NON_NEGATIVE] = 0.01
    #: Metric crops: the window (m) each crop covers at the grasp's depth (e.g. 2.56 x the
    #: opening, the window of Dex-Net's 96 px at 0.7 m); None: Dex-Net's 96 px crops.
    crop_window: Annotated[float | None, Range(gt=0.0, le=10.0)] = None

    def __post_init__(self) -> None:
        if not self.name or not self.name.replace("_", "").replace("-", "").isalnum():
            raise ValueError(f"name must be letters, digits, '-' and '_', got {self.name!r}")

    def to_json(self) -> dict:
        return to_dict(self)


def setup_path(name_or_path: str | Path) -> Path:
    """The file of a setup given by its name (a file of :data:`SETUPS_DIR`) or path."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.parent != Path("."):
        return p
    return SETUPS_DIR / f"{p}.yaml"


def load_setup(name_or_path: str | Path) -> SetupConfig:
    """The setup of a shipped name (``dexnet2``) or a YAML file; a :class:`ConfigError` names
    the file and the key for an unknown key, a missing required one or a bad value."""
    path = setup_path(name_or_path)
    if not path.is_file():
        shipped = sorted(p.stem for p in SETUPS_DIR.glob("*.yaml"))
        raise ConfigError(f"{path}: no such setup file (shipped setups: {', '.join(shipped)})")
    return load_config(SetupConfig, path)


def setup_from_json(data: dict, source: str) -> SetupConfig:
    """A setup recorded in a manifest or a model's description."""
    from dexgen.common.config import from_dict

    return from_dict(SetupConfig, data, source)


def _owned(cfg) -> dict[str, object]:
    """The values a setup owns in a dataset config, by key path."""
    return {"labels.gripper": cfg.labels.gripper,
            "labels.robust.finger_radius": cfg.labels.robust.finger_radius,
            "state.intrinsics": cfg.state.intrinsics,
            "state.camera_radius": cfg.state.camera_radius,
            "state.camera_polar": cfg.state.camera_polar,
            "state.camera_azimuth": cfg.state.camera_azimuth,
            "on_policy.noise.sensor": cfg.on_policy.noise.sensor,
            "view_noise.sensor": cfg.view_noise.sensor,
            "projection.crop_window": cfg.projection.crop_window}


def apply_setup(cfg, setup: SetupConfig, config_source: str = "the config",
                setup_source: str = "the setup"):
    """The dataset config ``cfg`` (a :class:`dexgen.dataset.unit.DatasetConfig`) with the setup's
    gripper and camera in their homes. A value the config itself sets (other than its default)
    that differs from the setup's is a :class:`ConfigError` naming both sources."""
    default = _owned(type(cfg)())
    rep = dataclasses.replace
    new = rep(cfg, labels=setup_labels(cfg.labels, setup), state=setup_state(cfg.state, setup),
              on_policy=rep(cfg.on_policy, noise=setup_noise(cfg.on_policy.noise, setup)),
              view_noise=setup_noise(cfg.view_noise, setup),
              projection=setup_projection(cfg.projection, setup))
    for key, value in _owned(cfg).items():
        if value != default[key] and value != _owned(new)[key]:
            raise ConfigError(f"{config_source}: '{key}' is set by the setup "
                              f"({setup_source}, '{setup.name}'); remove it from the config "
                              f"or change the setup")
    return new


def setup_labels(labels, setup: SetupConfig):
    """A :class:`dexgen.grasps.labels.LabelConfig` with the setup's gripper and finger radius."""
    return dataclasses.replace(labels, gripper=setup.gripper, robust=dataclasses.replace(
        labels.robust, finger_radius=setup.finger_radius))


def setup_state(state, setup: SetupConfig):
    """A :class:`dexgen.scene.state.StateConfig` with the setup's camera."""
    cam = setup.camera
    return dataclasses.replace(state, intrinsics=cam.intrinsics, camera_radius=cam.radius,
                               camera_polar=cam.polar, camera_azimuth=cam.azimuth)


def setup_noise(noise, setup: SetupConfig):
    """A :class:`dexgen.scene.noise.ImageNoiseConfig` with the setup's sensor constants."""
    return dataclasses.replace(noise, sensor=setup.camera.sensor)


def setup_projection(projection, setup: SetupConfig):
    """A :class:`dexgen.grasps.project.ProjectionConfig` with the setup's crop window."""
    return dataclasses.replace(projection, crop_window=setup.crop_window)


def setup_policy(policy, setup: SetupConfig, keep_gripper: bool = False):
    """A policy config (``gqcnn.policy.PolicyConfig``: its image sampler and its crops) for the
    setup: its gripper (unless ``keep_gripper``) and crop window."""
    sampler = policy.sampler if keep_gripper else dataclasses.replace(
        policy.sampler, gripper=setup.gripper)
    return dataclasses.replace(policy, sampler=sampler,
                               projection=setup_projection(policy.projection, setup))


def setup_of(cfg, name: str = "custom") -> SetupConfig:
    """The setup a dataset config (:class:`dexgen.dataset.unit.DatasetConfig`) holds in its homes:
    named ``dexnet2`` when it is that one, else ``name``."""
    s = cfg.state
    setup = SetupConfig(name, cfg.labels.gripper,
                        CameraSetup(s.intrinsics, s.camera_radius, s.camera_polar,
                                    s.camera_azimuth, cfg.on_policy.noise.sensor),
                        cfg.labels.robust.finger_radius, cfg.projection.crop_window)
    dexnet2 = load_setup("dexnet2")
    return dexnet2 if dataclasses.replace(setup, name="dexnet2") == dexnet2 else setup


def dataset_setup(manifest: dict, source: str) -> dict:
    """The setup of a dataset, as JSON: recorded in its manifest (made with ``--setup``), or
    the one its config holds."""
    from dexgen.dataset.unit import dataset_config

    if "setup" in manifest:
        return setup_from_json(manifest["setup"], f"{source}: setup").to_json()
    return setup_of(dataset_config(manifest, source)).to_json()


#: How far (relative) an image's median depth may lie outside the setup's camera distances.
DEPTH_SLACK = 0.25


def misfits(setup: SetupConfig, intrinsics: Intrinsics, median_depth: float) -> list[str]:
    """Why an image (its intrinsics, its median depth in metres) cannot be planned on with a
    model of ``setup``: the median depth lies outside the camera distances by more than
    :data:`DEPTH_SLACK`. Empty when it fits. Other focal lengths are no misfit: the planner
    resamples the image to the setup's (:func:`other_focal_lengths`); the size and principal
    point do not matter to the network, which sees crops."""
    lo, hi = setup.camera.radius
    if not lo * (1 - DEPTH_SLACK) <= median_depth <= hi * (1 + DEPTH_SLACK):
        return [f"the median depth {median_depth:.3f} m is outside the setup's camera "
                f"distances {lo:g}-{hi:g} m (+/- {DEPTH_SLACK:.0%})"]
    return []


def other_focal_lengths(setup: SetupConfig, intrinsics: Intrinsics) -> str | None:
    """How the image's focal lengths differ from the setup camera's (beyond 0.1 %), or None."""
    want = setup.camera.intrinsics
    out = [f"{k} = {getattr(intrinsics, k):g} px, the setup's {getattr(want, k):g}"
           for k in ("fx", "fy")
           if abs(getattr(intrinsics, k) - getattr(want, k)) > 1e-3 * abs(getattr(want, k))]
    return "; ".join(out) or None
