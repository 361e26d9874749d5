"""Bad inputs by class, through the commands a user types (issue 15): each exits 2 with one
``PROG: error:`` line naming the file and the field, raises nothing (a traceback would fail the
test), and leaves no output behind. More cases per class: test_config_ranges.py (every config
field), test_bad_model_files.py, test_quality_cli.py, test_dataset.py (dataset files),
test_meshes.py (mesh files), test_policy.py (depth, intrinsics, mask)."""

import json

import numpy as np
import pytest

from dexgen.cli import main as dexgen
from gqcnn.cli import main as gqcnn


@pytest.fixture()
def world(tmp_path):
    """A mesh folder of two objects, a broken dataset folder and a model folder without model."""
    from dexgen.procedural import generate_meshes

    generate_meshes(tmp_path / "meshes", 2, seed=5)
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "manifest.json").write_text("{}")
    return tmp_path


def yaml_file(tmp_path, text, name="c.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


CASES = {
    # configs (dexgen generate)
    "shard_size 0": (dexgen, ["generate", "{cfg:meshes_dir: {w}/meshes\nshard_size: 0}"],
                     "'shard_size' must be >= 1"),
    "negative friction_std": (dexgen, ["generate", "{cfg:meshes_dir: {w}/meshes\nstate: "
                                                   "{friction_std: -0.1}}"], "friction_std"),
    "nan friction": (dexgen, ["generate", "{cfg:meshes_dir: {w}/meshes\nstate: "
                                          "{friction_mean: .nan}}"], "finite"),
    "unknown key": (dexgen, ["generate", "{cfg:meshes_dir: {w}/meshes\nviews: 3}"],
                    "unknown key 'views'"),
    "not YAML": (dexgen, ["generate", "{cfg:views_per_pose: [1}"], "not valid YAML"),
    "a list": (dexgen, ["generate", "{cfg:- 1}"], "must be a mapping"),
    "no mesh folder": (dexgen, ["generate", "{cfg:meshes_dir: {w}/none}"], "none"),
    # training configs and datasets (gqcnn train)
    "epochs 0": (gqcnn, ["train", "{cfg:epochs: 0}", "--dataset", "{w}/broken"],
                 "'epochs' must be >= 1"),
    "validation_fraction 2": (gqcnn, ["train", "{cfg:validation_fraction: 2.0}", "--dataset",
                                      "{w}/broken"], "'validation_fraction' must be > 0"),
    "manifest {}": (gqcnn, ["train", "{cfg:epochs: 1}", "--dataset", "{w}/broken"],
                    "not a dexgen dataset manifest"),
    # evaluation and audit flags, model folders
    "trials 0": (gqcnn, ["evaluate", "{w}/nomodel", "--meshes", "{w}/meshes", "--trials", "0"],
                 "'trials' must be >= 1"),
    "no model": (gqcnn, ["evaluate", "{w}/nomodel", "--meshes", "{w}/meshes"], "nomodel"),
    "grasps 0": (dexgen, ["physics-check", "{w}/meshes", "--grasps", "0"], "'grasps'"),
    # mesh intake
    "mesh source missing": (dexgen, ["meshes", "import", "{w}/nowhere"], "nowhere"),
    "min-probability 2": (dexgen, ["meshes", "import", "{w}/meshes", "--min-probability", "2"],
                          "'min_stable_probability' must be >= 0 and <= 1"),
    "max-faces 5": (dexgen, ["meshes", "generate", "-n", "1", "-s", "0", "--max-faces", "5"],
                    "'max_faces' must be >= 100"),
    # datasets (inspect)
    "inspect manifest {}": (dexgen, ["inspect", "{w}/broken"], "not a dexgen dataset manifest"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_exits_2_naming_it_and_leaves_nothing(world, capsys, case):
    main, args, message = CASES[case]
    out = world / "out"
    argv = []
    for a in args:
        a = a.replace("{w}", str(world))
        if a.startswith("{cfg:"):
            a = yaml_file(world, a[len("{cfg:"):-1])
        argv.append(a)
    if argv[0] in ("generate", "train", "evaluate", "physics-check"):
        argv += ["--out", str(out)]
    elif argv[:2] in (["meshes", "import"], ["meshes", "generate"]):
        argv.insert(2 if argv[1] == "generate" else 3, str(out))
    status = main(argv)
    stdout, stderr = capsys.readouterr()
    assert status == 2, (case, stderr)
    assert stderr.count("error:") == 1 and message in stderr, (case, stderr)
    assert not out.exists() or not any(out.iterdir()), (case, sorted(out.rglob("*")))


def test_a_good_run_after_the_bad_ones_works(world, capsys):
    """The checks do not refuse what is right: the smoke config on the same meshes."""
    import dataclasses

    from dexgen.config import dump_config, load_config
    from dexgen.unit import DatasetConfig

    cfg = dataclasses.replace(load_config(DatasetConfig, "configs/smoke.yaml"),
                              meshes_dir=str(world / "meshes"))
    dump_config(cfg, world / "smoke.yaml")
    assert dexgen(["generate", str(world / "smoke.yaml"), "--out", str(world / "ds")]) == 0
    assert dexgen(["inspect", str(world / "ds")]) == 0
    m = json.loads((world / "ds" / "manifest.json").read_text())
    assert m["datapoints"] > 0 and np.isfinite(m["positive_rate"])
