"""The ``gqcnn`` subcommands no other module runs from the command line: ``train`` (the smoke
config on the smoke dataset), ``baseline``, ``analyze`` and ``evaluate`` (two trials on held-out
procedural objects). See tests/test_commands.py for the list of every subcommand and its test."""

import json
import shutil

import pytest

from dexgen.meshes.procedural import generate_meshes
from gqcnn.baseline import BASELINE_FILE, LogisticBaseline
from gqcnn.cli import main as gqcnn


@pytest.fixture
def model_copy(smoke_model, tmp_path):
    """A copy of the smoke model that a command may write into (the fixture's is read-only)."""
    return shutil.copytree(smoke_model, tmp_path / "model")


def test_train_from_the_smoke_config(smoke_dataset, tmp_path, capsys):
    data, _ = smoke_dataset
    cfg = tmp_path / "train.yaml"  # configs/train_smoke.yaml, one short epoch
    cfg.write_text(open("configs/train_smoke.yaml").read()
                   + "\nepochs: 1\nmax_train_samples_per_epoch: 256\nbaseline_rows: 500\n")
    out = tmp_path / "model"
    assert gqcnn(["train", str(cfg), "--dataset", str(data), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"{out}: 1 epochs, validation accuracy" in err and "nan" not in err
    desc = json.loads((out / "model.json").read_text())
    assert desc["variant"] == "small" and (out / "model.pt").stat().st_size > 10_000
    assert (out / BASELINE_FILE).is_file()
    assert gqcnn(["train", str(tmp_path / "none.yaml"), "--dataset", str(data), "--out",
                  str(tmp_path / "m2")]) == 2
    assert "none.yaml" in capsys.readouterr().err


def test_baseline_is_refit_into_the_model(model_copy, smoke_dataset, capsys):
    (model_copy / BASELINE_FILE).unlink()
    assert gqcnn(["baseline", str(model_copy), str(smoke_dataset[0])]) == 0
    assert f"wrote {model_copy}/{BASELINE_FILE}" in capsys.readouterr().err
    assert LogisticBaseline.load(model_copy) is not None


def test_analyze_writes_its_summary(model_copy, smoke_dataset, capsys):
    assert gqcnn(["analyze", str(model_copy), str(smoke_dataset[0])]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert "logistic_baseline" in summary and summary["variant"] == "small"
    assert (model_copy / "analysis.json").is_file()
    assert gqcnn(["analyze", str(model_copy), str(model_copy / "nothing")]) == 2
    assert "nothing" in capsys.readouterr().err


def test_evaluate_two_trials_on_held_out_objects(smoke_model, tmp_path, capsys):
    generate_meshes(tmp_path / "heldout", 2, seed=31)
    cfg = tmp_path / "eval.yaml"
    cfg.write_text("policy: {num_gmm_samples: 20, num_iters: 1}\n")
    out = tmp_path / "eval"
    assert gqcnn(["evaluate", str(smoke_model), "--meshes", str(tmp_path / "heldout"),
                  "--trials", "2", "--config", str(cfg), "--out", str(out)]) == 0
    assert f"report in {out}/report.md" in capsys.readouterr().err
    report = json.loads((out / "report.json").read_text())
    assert report["trials_run"] == 2 and len(report["trials"]) == 2
    assert 0.0 <= report["policies"]["gqcnn"]["success_rate"] <= 1.0
    assert (out / "report.md").read_text().strip()
