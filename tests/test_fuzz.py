"""Bad inputs by class, through the commands a user types: each exits 2 with one
``PROG: error:`` line naming the file and the field, raises nothing (a traceback would fail the
test), and leaves no output behind.

Here: configs and flags of every command (:data:`CASES`), and damaged datasets given to every
command that reads one (:func:`test_a_damaged_dataset_is_named_by_every_command`). The other
classes have their tables beside the code they test:

* every numeric field of every config (NaN, inf, just outside its range):
  test_config_ranges.py;
* model folders (missing, malformed or corrupted model.json and model.pt, through
  ``GraspQualityModel.load`` and ``gqcnn plan``): test_bad_model_files.py;
* grasp JSON for ``dexgen quality`` (huge numbers, friction, cone faces, contact counts,
  booleans, missing or misshapen fields, deep nesting, binary files, strict JSON out):
  test_quality_cli.py;
* depth, intrinsics and mask files for ``gqcnn plan`` (shape, NaN, units, inf/NaN/null/off-image
  intrinsics, wrong mask size, empty or pickled .npy): test_policy.py;
* dataset files for ``dexgen inspect`` and a resumed ``generate`` (corrupted, truncated,
  missing, stray, duplicated or twice-listed shards, views.h5, malformed manifests):
  test_dataset.py;
* mesh files (empty, text, NaN, open, warped holes, text as .stl, links to nothing, folders
  named like meshes, other file types, faces beyond the limit, unwritable output folders):
  test_meshes.py.
"""

import json

import numpy as np
import pytest

from dexgen.cli.main import main as dexgen
from gqcnn.cli import main as gqcnn


@pytest.fixture()
def world(tmp_path):
    """A mesh folder of two objects, a broken dataset folder and a model folder without model."""
    from dexgen.meshes.procedural import generate_meshes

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
    "crop_size 0": (dexgen, ["generate", "{cfg:meshes_dir: {w}/meshes\nprojection: "
                                         "{crop_size: 0}}"], "'projection.crop_size' must be >= 2"),
    "max_objects -1": (dexgen, ["generate", "{cfg:meshes_dir: {w}/meshes\nmax_objects: -1}"],
                       "'max_objects' must be >= 1"),
    "views_per_pose 0": (dexgen, ["generate", "{cfg:meshes_dir: {w}/meshes\n"
                                              "views_per_pose: 0}"], "'views_per_pose' must be"),
    # flags: workers and seeds of every command that takes them
    "generate workers 0": (dexgen, ["generate", "configs/smoke.yaml", "--workers", "0"],
                           "argument --workers: must be >= 1"),
    "meshes generate workers 0": (dexgen, ["meshes", "generate", "-n", "1", "-s", "0",
                                           "--workers", "0"], "argument --workers"),
    "meshes import workers -2": (dexgen, ["meshes", "import", "{w}/meshes", "--workers", "-2"],
                                 "argument --workers: must be >= 1"),
    "meshes generate seed -1": (dexgen, ["meshes", "generate", "-n", "1", "-s", "-1"],
                                "argument -s/--seed: must be >= 0, got -1"),
    "meshes generate count 0": (dexgen, ["meshes", "generate", "-n", "0", "-s", "0"],
                                "argument -n/--count: must be >= 1, got 0"),
    "physics-check workers 0": (dexgen, ["physics-check", "{w}/meshes", "--workers", "0"],
                                "argument --workers"),
    "quality workers 0": (dexgen, ["quality", "{w}/none.json", "--workers", "0"],
                          "argument --workers"),
    "workers not a number": (dexgen, ["generate", "configs/smoke.yaml", "--workers", "two"],
                             "argument --workers: must be an integer, got 'two'"),
    "show count 0": (dexgen, ["show", "{w}/broken", "--out", "{w}/out/o.png", "--count", "0"],
                     "argument --count: must be >= 1"),
    "plan threads 0": (gqcnn, ["plan", "{w}/nomodel", "--depth", "d.npy", "--intrinsics",
                               "c.json", "--threads", "0"], "argument --threads"),
    "evaluate seed -3": (gqcnn, ["evaluate", "{w}/nomodel", "--meshes", "{w}/meshes", "--seed",
                                 "-3"], "argument --seed: must be >= 0"),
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
    # datasets (inspect, show, analyze, baseline)
    "inspect manifest {}": (dexgen, ["inspect", "{w}/broken"], "not a dexgen dataset manifest"),
    "show manifest {}": (dexgen, ["show", "{w}/broken", "--out", "{w}/out/o.png"],
                         "not a dexgen dataset manifest"),
    "show no dataset": (dexgen, ["show", "{w}/none", "--out", "{w}/out/o.png"],
                        "cannot read the dataset manifest"),
    "analyze no model": (gqcnn, ["analyze", "{w}/nomodel", "{w}/broken"], "no such model"),
    "baseline no model": (gqcnn, ["baseline", "{w}/nomodel", "{w}/broken"], "nomodel"),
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


@pytest.mark.parametrize("command", ["generate", "meshes generate", "train", "physics-check",
                                     "evaluate"])
def test_an_output_folder_that_cannot_be_written_exits_2(world, smoke_dataset, smoke_model,
                                                        capsys, command):
    """/sys refuses new folders even to root: the error names the folder, nothing is run."""
    out = "/sys/dexgen_fuzz/out"
    argv = {"generate": (dexgen, ["generate", "configs/smoke.yaml", "--meshes",
                                  str(world / "meshes"), "--out", out]),
            "meshes generate": (dexgen, ["meshes", "generate", out, "-n", "1", "-s", "0"]),
            "train": (gqcnn, ["train", "configs/train_smoke.yaml", "--dataset",
                              str(smoke_dataset[0]), "--out", out]),
            "physics-check": (dexgen, ["physics-check", str(world / "meshes"), "--out", out]),
            "evaluate": (gqcnn, ["evaluate", str(smoke_model), "--meshes",
                                 str(world / "meshes"), "--out", out])}
    main, args = argv[command]
    status = main(args)
    _, stderr = capsys.readouterr()
    assert status == 2 and stderr.count("error:") == 1, stderr
    assert "/sys/dexgen_fuzz" in stderr and "Traceback" not in stderr


@pytest.mark.parametrize("damage", ["flipped byte", "truncated", "missing"])
@pytest.mark.parametrize("command", ["show", "analyze", "baseline", "train", "inspect"])
def test_a_damaged_dataset_is_named_by_every_command(smoke_dataset, smoke_model, tmp_path,
                                                     capsys, damage, command):
    """Every command that reads a dataset checks each shard's sha256 first: exit 2 naming the
    shard (``dexgen inspect``: 1, its answer), the model folder untouched, nothing written."""
    import shutil

    folder = tmp_path / "ds"
    shutil.copytree(smoke_dataset[0], folder)
    shard = folder / "shard_00000.h5"
    if damage == "flipped byte":
        raw = bytearray(shard.read_bytes())
        raw[len(raw) // 2] ^= 0x10
        shard.write_bytes(bytes(raw))
    elif damage == "truncated":
        shard.write_bytes(shard.read_bytes()[:200])
    else:
        shard.unlink()
    before = {p.name: p.read_bytes() for p in smoke_model.iterdir()}
    out = tmp_path / "out"
    argv = {"show": (dexgen, ["show", str(folder), "--out", str(out / "o.png")]),
            "analyze": (gqcnn, ["analyze", str(smoke_model), str(folder)]),
            "baseline": (gqcnn, ["baseline", str(smoke_model), str(folder)]),
            "train": (gqcnn, ["train", "configs/train_smoke.yaml", "--dataset", str(folder),
                              "--out", str(out)]),
            "inspect": (dexgen, ["inspect", str(folder)])}
    main, args = argv[command]
    status = main(args)
    _, stderr = capsys.readouterr()
    assert status == (1 if command == "inspect" else 2), stderr
    assert "shard_00000.h5" in stderr and ("checksum mismatch" in stderr or "missing" in stderr)
    assert "Traceback" not in stderr
    assert not out.exists()
    assert {p.name: p.read_bytes() for p in smoke_model.iterdir()} == before


def test_a_good_run_after_the_bad_ones_works(world, capsys):
    """The checks do not refuse what is right: the smoke config on the same meshes."""
    import dataclasses

    from dexgen.common.config import dump_config, load_config
    from dexgen.dataset.unit import DatasetConfig

    cfg = dataclasses.replace(load_config(DatasetConfig, "configs/smoke.yaml"),
                              meshes_dir=str(world / "meshes"))
    dump_config(cfg, world / "smoke.yaml")
    assert dexgen(["generate", str(world / "smoke.yaml"), "--out", str(world / "ds")]) == 0
    assert dexgen(["inspect", str(world / "ds")]) == 0
    assert dexgen(["show", str(world / "ds"), "--out", str(world / "ds.png")]) == 0
    assert (world / "ds.png").stat().st_size > 10_000
    m = json.loads((world / "ds" / "manifest.json").read_text())
    assert m["datapoints"] > 0 and np.isfinite(m["positive_rate"])
