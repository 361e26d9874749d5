"""Every YAML file under configs/ loads, strictly, as the command that takes it loads it.

:data:`KINDS` maps each file to what it is; a file missing from the table (or a table entry
without its file) fails, so a new config cannot ship untested.
"""

import re
from pathlib import Path

import pytest

from dexgen.common.config import load_config
from dexgen.dataset.setups import SETUPS_DIR, apply_setup, load_setup, setup_path
from dexgen.dataset.unit import DatasetConfig
from dexgen.scene.state import SceneConfig
from gqcnn.train import TrainConfig

CONFIGS = Path(__file__).resolve().parent.parent / "configs"

#: file (relative to configs/) -> kind: "dataset" (`dexgen generate`), "train" (`gqcnn train`),
#: "volume_train" (`gqcnn train` of the volumetric network), "angular_train" (`gqcnn train` of
#: the angular GQ-CNN), "scene" (`dexgen show-state`) or
#: "setup" (`--setup`).
KINDS = {
    "default.yaml": "dataset",
    "smoke.yaml": "dataset",
    "physics_labels.yaml": "dataset",
    "clutter.yaml": "dataset",
    "clutter_volume.yaml": "dataset",
    "clutter_physics.yaml": "dataset",
    "finetune_clutter_physics.yaml": "train",
    "volume_train.yaml": "volume_train",
    "train_angular.yaml": "angular_train",
    "finetune_angular.yaml": "angular_train",
    "train.yaml": "train",
    "finetune.yaml": "train",
    "finetune_physics.yaml": "train",
    "train_smoke.yaml": "train",
    "scene.yaml": "scene",
    "setups/dexnet2.yaml": "setup",
    "setups/robotiq_d435.yaml": "setup",
    "studies/default_r100.yaml": "dataset",
    "studies/on_policy.yaml": "dataset",
    "studies/on_policy_sensor.yaml": "dataset",
    "studies/on_policy_x2.yaml": "dataset",
    "studies/physics_mixed.yaml": "dataset",
    "studies/physics_mixed_b.yaml": "dataset",
    "studies/scale.yaml": "dataset",
    "studies/clutter_rows.yaml": "dataset",
    "studies/finetune_clutter.yaml": "train",
    "studies/finetune_on_policy.yaml": "train",
    "studies/scale/train_69.yaml": "train",
    "studies/scale/train_69_gqcnn.yaml": "train",
    "studies/scale/train_69_paper.yaml": "train",
    "studies/scale/train_277.yaml": "train",
    "studies/scale/train_1106.yaml": "train",
    "studies/scale/finetune_277.yaml": "train",
    "studies/scale/finetune_1106.yaml": "train",
}

#: Fine-tuning config -> the training config that makes the model it starts from: the network
#: and its inputs must match (``gqcnn train`` refuses a mismatch only once the run starts).
STARTS_FROM = {
    "finetune.yaml": "train.yaml",
    "finetune_physics.yaml": "finetune.yaml",
    "studies/finetune_on_policy.yaml": "train.yaml",
    "studies/finetune_clutter.yaml": "finetune.yaml",
    "finetune_clutter_physics.yaml": "finetune.yaml",
    "studies/scale/finetune_277.yaml": "studies/scale/train_277.yaml",
    "studies/scale/finetune_1106.yaml": "studies/scale/train_1106.yaml",
}


def shipped() -> list[str]:
    return sorted(p.relative_to(CONFIGS).as_posix() for p in CONFIGS.rglob("*.y*ml"))


def test_every_shipped_yaml_has_a_kind():
    files = shipped()
    assert [f for f in files if f not in KINDS] == [], "add them to KINDS"
    assert [f for f in KINDS if f not in files] == [], "gone from configs/: drop them from KINDS"
    assert sorted(p.name for p in SETUPS_DIR.glob("*.yaml")) == sorted(
        Path(f).name for f, kind in KINDS.items() if kind == "setup")


@pytest.mark.parametrize("name", sorted(KINDS))
def test_shipped_config_loads(name):
    path = CONFIGS / name
    kind = KINDS[name]
    if kind == "dataset":
        cfg = load_config(DatasetConfig, path)
        for setup in sorted(SETUPS_DIR.glob("*.yaml")):  # as `dexgen generate --setup NAME`
            apply_setup(cfg, load_setup(setup.stem), str(path), str(setup_path(setup.stem)))
    elif kind == "train":
        cfg = load_config(TrainConfig, path)
        assert (cfg.init_from is not None) == (name in STARTS_FROM), name
    elif kind == "volume_train":
        from gqcnn.volume_train import VolumeTrainConfig

        assert load_config(VolumeTrainConfig, path).kind == "volumetric"
    elif kind == "angular_train":
        from gqcnn.dense_train import AngularTrainConfig

        assert load_config(AngularTrainConfig, path).kind == "angular"
    elif kind == "scene":
        load_config(SceneConfig, path)
    else:
        assert load_setup(path).name == path.stem


@pytest.mark.parametrize("name", sorted(STARTS_FROM))
def test_fine_tuning_configs_match_the_model_they_start_from(name):
    tuned = load_config(TrainConfig, CONFIGS / name)
    start = load_config(TrainConfig, CONFIGS / STARTS_FROM[name])
    assert (tuned.variant, tuned.relative_crops) == (start.variant, start.relative_crops)


def test_config_comments_say_what_the_recipe_is():
    """No config cites the numbering of the project's work or its tracker: it says what it is,
    and may point to a docs page."""
    cited = re.compile(r"\b([s]ession|issue)s? \d", re.IGNORECASE)
    bad = [f"{name}:{i}" for name in shipped()
           for i, line in enumerate((CONFIGS / name).read_text().splitlines(), 1)
           if cited.search(line)]
    assert bad == []
