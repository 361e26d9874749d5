"""The ``dexgen quality`` command: output for good input, exit status 2 with a clear message."""

import io
import json
import subprocess
import sys

import pytest

from dexgen.cli.main import main

LRW_GRASP = {"points": [[-1, -1], [1, 1], [-2, -1], [2, 1]],
             "normals": [[0, 1], [0, -1], [1, 0], [-1, 0]], "mu": 0}
SOFT_PAIR = {"points": [[0, 0, -0.02], [0.001, 0, 0.02]], "normals": [[0, 0, 1], [0, 0, -1]],
             "mu": 0.5, "soft_fingers": True, "num_cone_faces": 8, "finger_radius": 0.01,
             "torque_origin": [0, 0, 0], "torque_scaling": 50.0, "power": "sum"}


def run(tmp_path, data, capsys):
    path = tmp_path / "grasps.json"
    path.write_text(json.dumps(data))
    code = main(["quality", str(path), "--workers", "1"])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_outputs_every_measure_in_input_order(tmp_path, capsys):
    wrench_grasp = {"wrenches": [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1],
                                 [0, 0, -1]]}
    code, out, _ = run(tmp_path, [LRW_GRASP, SOFT_PAIR, wrench_grasp], capsys)
    assert code == 0
    res = json.loads(out)
    assert len(res) == 3
    assert res[0]["epsilon"] == pytest.approx(0.4472136, abs=1e-6)
    assert res[0]["volume"] == pytest.approx(4 / 3)
    assert res[0]["sgp"] == pytest.approx(0.6257, abs=1e-4) and res[0]["form_closure"] is True
    for key in ("force_closure", "epsilon", "volume", "msv", "vew", "gii", "q_f", "q_tau"):
        assert key in res[1] and key in res[2]
    assert res[1]["force_closure"] and res[1]["antipodal"]
    assert res[2]["epsilon"] == pytest.approx(1 / 3**0.5)  # octahedron: facet distance 1/sqrt(3)


def test_single_object_and_stdin(monkeypatch, capsys):
    monkeypatch.setattr(sys, "stdin", io.StringIO(json.dumps(LRW_GRASP)))
    assert main(["quality", "-"]) == 0
    assert json.loads(capsys.readouterr().out)["force_closure"] is True


def bad(base, **changes):
    g = json.loads(json.dumps(base))
    for k, v in changes.items():
        if v is None:
            del g[k]
        else:
            g[k] = v
    return g


@pytest.mark.parametrize(
    "grasp,field,words",
    [
        (bad(LRW_GRASP, mu=None), "mu", "missing"),
        (bad(LRW_GRASP, points=[[0, 0, 0, 0]]), "points", "shape"),
        (bad(LRW_GRASP, normals=[[0, 1], [0, -1], [1, 0]]), "normals", "shape"),
        (bad(LRW_GRASP, points=[[-1, "x"], [1, 1], [-2, -1], [2, 1]]), "points", "numeric"),
        (bad(LRW_GRASP, normals=[[0, 1], [0, -1], [1, 0], [-1, float("nan")]]), "normals", "NaN"),
        (bad(LRW_GRASP, mu=-0.1), "mu", ">= 0"),
        (bad(LRW_GRASP, normals=[[0, 2], [0, -1], [1, 0], [-1, 0]]), "normals", "not unit"),
        (bad(LRW_GRASP, power="both"), "power", "'sum' or 'each'"),
        (bad(LRW_GRASP, colour=1), "colour", "unknown key"),
        (bad(LRW_GRASP, soft_fingers=True), "soft_fingers", "spatial"),
        ({"wrenches": [[1, 2]]}, "wrenches", "(k, 3) or (k, 6)"),
        # what used to crash, hang, run out of memory or print nonsense
        (bad(SOFT_PAIR, mu=1e155), "mu", "must be <= 100"),
        (bad(SOFT_PAIR, points=[[0.03e300, 0, 0], [-0.03e300, 0, 0]]), "points", "beyond"),
        (bad(LRW_GRASP, points=[[True, 1], [1, 1], [-2, -1], [2, 1]]), "points", "true/false"),
        (bad(SOFT_PAIR, num_cone_faces=1e7), "num_cone_faces", "from 2 to 64"),
        (bad(SOFT_PAIR, points=[[0.03, 0, 0]] * 200, normals=[[-1, 0, 0]] * 200), "points",
         "beyond the limit 1024"),
        ({"wrenches": [[1, 0, 0]] * 2000}, "wrenches", "beyond the limit"),
        (bad(SOFT_PAIR, joint_angles=[0.1, 0.2]), "joint_mid", "missing"),
        (bad(SOFT_PAIR, hand_jacobian=[[1, 0], [0, 1]]), "hand_jacobian", "expected 8 rows"),
        (bad(SOFT_PAIR, torque_scaling=1e12), "torque_scaling", "must be in"),
    ],
)
def test_bad_input_names_grasp_and_field(tmp_path, capsys, grasp, field, words):
    code, out, err = run(tmp_path, [LRW_GRASP, grasp], capsys)
    assert code == 2 and out == ""
    assert "grasp 1" in err and f"'{field}'" in err and words in err


def test_unreadable_and_invalid_json(tmp_path, capsys):
    assert main(["quality", str(tmp_path / "missing.json")]) == 2
    assert "missing.json" in capsys.readouterr().err
    p = tmp_path / "broken.json"
    p.write_text("[{")
    assert main(["quality", str(p)]) == 2
    assert "not valid JSON" in capsys.readouterr().err


def test_console_script_runs(tmp_path):
    path = tmp_path / "g.json"
    path.write_text(json.dumps([LRW_GRASP] * 3))
    proc = subprocess.run([sys.executable, "-m", "dexgen.cli.main", "quality", str(path)],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    assert len(json.loads(proc.stdout)) == 3


def test_deep_nesting_and_binary_files_exit_2(tmp_path, capsys):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    assert main(["quality", str(deep)]) == 2
    assert "nested too deeply" in capsys.readouterr().err
    binary = tmp_path / "binary.json"
    binary.write_bytes(bytes(range(256)))
    assert main(["quality", str(binary)]) == 2
    assert "binary.json" in capsys.readouterr().err


def test_output_is_strict_json(tmp_path, capsys):
    """A measure undefined for a grasp is null, never NaN or Infinity (not JSON)."""
    flat = {"points": [[0.0, 0.0, 0.0], [1e-9, 0.0, 0.0]], "normals": [[1, 0, 0], [-1, 0, 0]],
            "mu": 0.0}
    code, out, _ = run(tmp_path, [SOFT_PAIR, flat], capsys)
    assert code == 0

    def refuse(name):
        raise AssertionError(f"{name} in the output")
    json.loads(out, parse_constant=refuse)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3, 4e5])
def test_a_force_closure_grasp_stays_closed_at_every_scale(tmp_path, capsys, scale):
    """The grasp scaled by s with torques scaled by 1/s has the same measures (large
    scales once gave 'not closed'), up to the input limit of 1e6."""
    g = bad(LRW_GRASP, points=[[scale * a for a in p] for p in LRW_GRASP["points"]],
            torque_scaling=1.0 / scale)
    code, out, err = run(tmp_path, g, capsys)
    assert code == 0, err
    res = json.loads(out)
    assert res["force_closure"] is True and res["form_closure"] is True
    assert res["epsilon"] == pytest.approx(0.4472136, abs=1e-6)
    assert res["volume"] == pytest.approx(4 / 3, rel=1e-9)
