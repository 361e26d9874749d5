"""Every ``dexgen`` and ``gqcnn`` subcommand, run from its reference line: ``--help`` and usage
errors answer before any heavy module loads, each command has a test that runs it on a real input
(:data:`COVERED` names where; a new command without one fails here), and the commands no other
module runs are run here (the gqcnn ones in tests/test_commands_gqcnn.py)."""

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
import trimesh
from extras import need

from dexgen.cli.main import build_parser as dexgen_parser
from dexgen.cli.main import main as dexgen
from dexgen.dataset.shards import read_manifest as read_dataset
from dexgen.dataset.shards import verify_dataset
from dexgen.meshes.intake import read_manifest
from dexgen.meshes.procedural import generate_meshes
from gqcnn.cli import build_parser as gqcnn_parser

TESTS = Path(__file__).resolve().parent

#: Each subcommand and the test module that runs it on a real input and checks what it promises.
COVERED = {
    ("dexgen", "quality"): "test_quality_cli.py",
    ("dexgen", "meshes", "import"): "test_meshes.py",
    ("dexgen", "meshes", "generate"): "test_config_cli.py",
    ("dexgen", "meshes", "import-pybullet"): "test_commands.py",
    ("dexgen", "meshes", "merge"): "test_commands.py",
    ("dexgen", "physics-check"): "test_physics.py",
    ("dexgen", "show-setup"): "test_setups.py",
    ("dexgen", "show-scene"): "test_heap.py",
    ("dexgen", "show-state"): "test_config_cli.py",
    ("dexgen", "show-grasps"): "test_commands.py",
    ("dexgen", "label-stats"): "test_commands.py",
    ("dexgen", "snapshot"): "test_snapshot.py",
    ("dexgen", "generate"): "test_setups.py",
    ("dexgen", "inspect"): "test_dataset.py",
    ("dexgen", "concat"): "test_concat.py",
    ("dexgen", "recrop"): "test_commands.py",
    ("dexgen", "show"): "test_fuzz.py",
    ("gqcnn", "plan"): "test_policy.py",
    ("gqcnn", "train"): "test_commands_gqcnn.py",
    ("gqcnn", "baseline"): "test_commands_gqcnn.py",
    ("gqcnn", "analyze"): "test_commands_gqcnn.py",
    ("gqcnn", "evaluate"): "test_commands_gqcnn.py",
    ("gqcnn", "clutter"): "test_clutter.py",
    ("gqcnn", "serve"): "test_snapshot.py",
}

#: What --help and a usage error must not import (seconds and hundreds of MB before).
HEAVY = {"torch", "numpy", "trimesh", "cv2", "h5py", "matplotlib", "mujoco", "scipy", "sklearn",
         "embreex", "fcl", "fastapi", "uvicorn", "ray"}


def _subcommands(parser, path):
    """The leaf subcommand paths of ``parser`` (nested subparsers followed)."""
    subs = [a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction"]
    if not subs:
        return [path]
    return [leaf for name, p in subs[0].choices.items() for leaf in _subcommands(p, (*path, name))]


def test_every_subcommand_has_a_test_that_runs_it():
    found = _subcommands(dexgen_parser(), ("dexgen",)) + _subcommands(gqcnn_parser(), ("gqcnn",))
    assert sorted(found) == sorted(COVERED), "a subcommand without a test, or a test without one"
    for path, module in COVERED.items():
        text = (TESTS / module).read_text()
        call = ", ".join(f'"{p}"' for p in path[1:])  # as the test passes it: "meshes", "merge"
        assert call in text, f"{module} does not run {' '.join(path)}"
    # and --help lists them: the top-level choices as argparse prints them
    for prog, parser in (("dexgen", dexgen_parser()), ("gqcnn", gqcnn_parser())):
        tops = list(dict.fromkeys(p[1] for p in COVERED if p[0] == prog))
        assert "{" + ",".join(tops) + "}" in parser.format_help()


_PROBE = """
import contextlib, io, json, sys
from dexgen.cli.main import build_parser as d, main as dm
from gqcnn.cli import build_parser as g, main as gm
d(), g()
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    codes = [dm(["--help"]), dm(["generate"]), dm(["meshes", "import", "--help"]), dm(["snapshot"]),
             gm(["--help"]), gm(["plan", "--help"]), gm(["plan"]), gm(["serve", "--help"])]
top = {m.partition(".")[0] for m in sys.modules}
ours = {"dexgen", "gqcnn"}
print(json.dumps({"codes": codes, "heavy": sorted(top & set(HEAVY)),
                  "third_party": sorted(m for m in top - set(sys.stdlib_module_names) - ours
                                        if not m.startswith("_"))}))
"""


def test_help_and_usage_errors_import_no_heavy_module():
    """The deterministic half of "--help answers at once": after both parsers are built and
    --help / usage errors of both commands answered, none of the heavy modules is loaded (nor
    any other third-party module)."""
    r = subprocess.run([sys.executable, "-c", f"HEAVY = {sorted(HEAVY)!r}\n" + _PROBE],
                       capture_output=True, text=True, timeout=60, cwd=TESTS.parent)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["codes"] == [0, 2, 0, 2, 0, 0, 2, 0]
    assert out["heavy"] == [] and out["third_party"] == [], out


@pytest.mark.parametrize(("argv", "status", "expect"), [
    (["dexgen.cli", "--help"], 0, "snapshot"),
    (["gqcnn.cli", "--help"], 0, "evaluate"),
    (["gqcnn.cli", "plan", "--help"], 0, "--segmask"),
    (["gqcnn.cli", "plan"], 2, "the following arguments are required: --depth"),
    (["dexgen.cli", "generate"], 2, "the following arguments are required: config"),
])
def test_help_and_usage_errors_answer_at_once(argv, status, expect):
    """Wall time on a loaded machine is noisy: the best of three runs, with a wide margin (the
    help took 4-6 s with torch imported; it takes about 0.1 s)."""
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", *argv], capture_output=True, text=True,
                           timeout=60, cwd=TESTS.parent)
        times.append(time.perf_counter() - t0)
        assert r.returncode == status and expect in r.stdout + r.stderr, r.stderr
        assert "Traceback" not in r.stderr
    assert min(times) < 1.5, f"{' '.join(argv)}: {times}"


def test_defaults_the_parsers_state_are_the_libraries():
    from gqcnn import plan_cmd, serve, serve_cmd
    from gqcnn.planner import DEFAULT_POLICY

    assert plan_cmd.DEFAULT_NUM_SEEDS == DEFAULT_POLICY.sampler.num_samples
    assert plan_cmd.DEFAULT_ITERS == DEFAULT_POLICY.num_iters
    assert serve_cmd.MAX_QUEUE == serve.MAX_QUEUE


@pytest.fixture(scope="module")
def clamp(tmp_path_factory):
    """A Dex-Net-like mesh file (a bar, as the bar clamp's body) and its import: several stable
    poses."""
    root = tmp_path_factory.mktemp("clamp")
    (root / "src").mkdir()
    trimesh.creation.box((0.12, 0.035, 0.025)).export(root / "src" / "bar.obj")
    assert dexgen(["meshes", "import", str(root / "src"), str(root / "meshes")]) == 0
    (entry,) = read_manifest(root / "meshes")
    assert len(entry.stable_poses) >= 3
    return root / "src" / "bar.obj", root / "meshes"


def _rate(err: str) -> float:
    m = re.search(r"positive rate (\S+)% \((\d+) of (\d+) table-parallel", err)
    assert m, err
    assert "nan" not in err.lower()
    return float(m.group(1))


def test_show_grasps_on_a_mesh_of_several_stable_poses(clamp, tmp_path, capsys):
    out = tmp_path / "bar.png"
    assert dexgen(["show-grasps", str(clamp[0]), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    poses = len(read_manifest(clamp[1])[0].stable_poses)
    assert f"over {poses} stable poses" in err and 0 <= _rate(err) <= 100
    assert out.read_bytes()[:4] == b"\x89PNG" and mpimg.imread(out).shape[1] > 1000


def test_show_grasps_on_procedural_objects(tmp_path, capsys):
    """The built-in objects: one with datapoints prints its rate; a lens only graspable across its
    thin axis, which no stable pose lays flat, has none and says so (it printed nan%)."""
    generate_meshes(tmp_path / "m", 2, seed=0)
    convex, lens = (tmp_path / "m" / e.file for e in read_manifest(tmp_path / "m"))
    assert dexgen(["show-grasps", str(convex), "--out", str(tmp_path / "c.png")]) == 0
    err = capsys.readouterr().err
    assert np.isfinite(_rate(err)) and "5 stable poses" in err
    assert dexgen(["show-grasps", str(lens), "--out", str(tmp_path / "l.png")]) == 0
    err = capsys.readouterr().err
    assert "no table-parallel grasp in any of its 12 stable poses (no datapoints)" in err
    assert "nan" not in err.lower()
    for name in ("c.png", "l.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
    assert dexgen(["show-grasps", str(tmp_path / "none.obj"), "--out", str(tmp_path / "x.png")]) \
        == 2
    assert "none.obj" in capsys.readouterr().err and not (tmp_path / "x.png").exists()
    bad = tmp_path / "no" / "c.png"
    assert dexgen(["show-grasps", str(convex), "--out", str(bad)]) == 2
    assert f"{bad}: No such file or directory" in capsys.readouterr().err


def test_label_stats_is_strict_json_per_object(clamp, tmp_path, capsys):
    generate_meshes(tmp_path / "m", 2, seed=0)  # the second has no datapoints (above)
    assert dexgen(["meshes", "merge", str(tmp_path / "all"), str(clamp[1]),
                   str(tmp_path / "m")]) == 0
    capsys.readouterr()
    assert dexgen(["label-stats", str(tmp_path / "all"), "--workers", "1"]) == 0
    out, err = capsys.readouterr()
    stats = json.loads(out, parse_constant=lambda c: pytest.fail(f"{c} in the JSON"))
    rows = {r["id"]: r for r in stats["objects"]}
    assert len(rows) == 3 and rows["bar"]["stable_poses"] >= 3
    for r in rows.values():
        assert 0 <= r["positives"] <= r["datapoints"] <= r["stable_poses"] * r["grasps"]
        assert r["positive_rate"] is None if not r["datapoints"] else \
            r["positive_rate"] == pytest.approx(r["positives"] / r["datapoints"])
    assert sum(r["datapoints"] == 0 for r in rows.values()) == 1
    n = sum(r["datapoints"] for r in rows.values())
    assert stats["datapoints"] == n > 0
    assert stats["positive_rate"] == pytest.approx(stats["positives"] / n)
    assert "3 objects" in err and "1 of them without datapoints" in err


def test_meshes_merge_holds_both_folders(clamp, tmp_path, capsys):
    generate_meshes(tmp_path / "m", 3, seed=5)
    out = tmp_path / "merged"
    assert dexgen(["meshes", "merge", str(out), str(clamp[1]), str(tmp_path / "m"),
                   "--first", "2"]) == 0
    ids = [e.id for e in read_manifest(out)]
    assert len(ids) == 3 and "bar" in ids and "3 meshes written" in capsys.readouterr().err
    for e in read_manifest(out):
        assert (out / e.file).is_file()
    assert dexgen(["meshes", "merge", str(tmp_path / "twice"), str(clamp[1]), str(clamp[1])]) == 2
    assert "bar" in capsys.readouterr().err


def test_meshes_import_pybullet(tmp_path, capsys):
    need("pybullet_data", "pybullet")
    assert dexgen(["meshes", "import-pybullet", str(tmp_path), "--limit", "2"]) == 0
    err = capsys.readouterr().err
    for split in ("train", "heldout"):
        entries = read_manifest(tmp_path / split)
        assert len(entries) == 1 and entries[0].id.startswith("pb-random-")
        assert f"1 meshes written to {tmp_path / split}" in err


def test_recrop_cuts_the_crops_again(smoke_dataset, tmp_path, capsys):
    data, _ = smoke_dataset
    out = tmp_path / "r"
    assert dexgen(["recrop", str(data), str(out), "--crop-size", "64", "--out-size", "16"]) == 0
    m = read_dataset(out)
    assert verify_dataset(out) == [] and m["datapoints"] == read_dataset(data)["datapoints"]
    assert m["fields"]["depth_ims_tf_table"]["shape"] == [16, 16, 1]
    assert dexgen(["recrop", str(data), str(tmp_path / "x")]) == 2
    assert "give --crop-size, --out-size and/or --no-rotate" in capsys.readouterr().err
