"""A model directory is verified when it is loaded: every bad file is a clear error naming it:
missing or malformed model.json fields, unreadable, mismatched, corrupted (checksum) or
non-finite weights."""

import json
import subprocess
import sys

import pytest
import torch

from gqcnn.model import GraspQualityModel, Normalization, build_model

NORM = Normalization(im_mean=0.6, im_std=0.02, z_mean=0.6, z_std=0.03)


@pytest.fixture()
def model_dir(tmp_path):
    torch.manual_seed(0)
    d = tmp_path / "model"
    GraspQualityModel(build_model("small"), "small", NORM, 0.002).save(d)
    return d


def edit_meta(d, change):
    meta = json.loads((d / "model.json").read_text())
    change(meta)
    (d / "model.json").write_text(json.dumps(meta))


def test_a_saved_model_records_and_passes_its_checksum(model_dir):
    meta = json.loads((model_dir / "model.json").read_text())
    assert len(meta["weights_sha256"]) == 64
    assert GraspQualityModel.load(model_dir).variant == "small"


def test_relative_crops_survive_saving_and_old_models_load_as_absolute(model_dir, tmp_path):
    import dataclasses

    rel = tmp_path / "relative"
    GraspQualityModel(build_model("small"), "small", dataclasses.replace(NORM, relative=True),
                      0.002).save(rel)
    assert GraspQualityModel.load(rel).norm.relative is True
    edit_meta(model_dir, lambda m: m["normalization"].pop("relative"))  # saved before the flag
    assert GraspQualityModel.load(model_dir).norm == NORM and NORM.relative is False


@pytest.mark.parametrize("case,match", [
    ("no model.json", r"model.json: cannot read the model description"),
    ("model.json not JSON", r"model.json: corrupted model description"),
    ("model.json a list", r"model.json: must hold a JSON object"),
    ("model.json {}", r"model.json: 'variant' must be one of"),
    ("unknown variant",
     r"'variant' must be one of \['gqcnn', 'medium', 'paper', 'small'\], "
     r"got 'huge'"),
    ("no normalization", r"model.json: 'normalization' must hold finite numbers"),
    ("NaN normalization", r"model.json: 'normalization' must hold finite numbers"),
    ("zero std", r"positive standard deviations"),
    ("relative not a flag", r"'relative' true or false"),
    ("no weights", r"model.pt: the model's weights are missing"),
    ("empty weights", r"model.pt: checksum mismatch"),
    ("flipped byte", r"model.pt: checksum mismatch with .*model.json"),
    ("empty weights, no checksum", r"model.pt: not readable GQ-CNN weights"),
    ("pickled object, no checksum", r"model.pt: not readable GQ-CNN weights"),
    ("other variant's weights", r"model.pt: not the weights of a 'small' network"),
    ("NaN weights", r"model.pt: the weights hold NaN"),
])
def test_bad_model_files_name_the_file(model_dir, tmp_path, capsys, case, match):
    weights = model_dir / "model.pt"
    if case == "no model.json":
        (model_dir / "model.json").unlink()
    elif case == "model.json not JSON":
        (model_dir / "model.json").write_text("{variant: small")
    elif case == "model.json a list":
        (model_dir / "model.json").write_text("[]")
    elif case == "model.json {}":
        (model_dir / "model.json").write_text("{}")
    elif case == "unknown variant":
        edit_meta(model_dir, lambda m: m.update(variant="huge"))
    elif case == "no normalization":
        edit_meta(model_dir, lambda m: m.pop("normalization"))
    elif case == "NaN normalization":
        edit_meta(model_dir, lambda m: m["normalization"].update(im_mean=float("nan")))
    elif case == "zero std":
        edit_meta(model_dir, lambda m: m["normalization"].update(z_std=0.0))
    elif case == "relative not a flag":
        edit_meta(model_dir, lambda m: m["normalization"].update(relative=1))
    elif case == "no weights":
        weights.unlink()
    elif case == "empty weights":
        weights.write_bytes(b"")
    elif case == "flipped byte":
        data = bytearray(weights.read_bytes())
        data[len(data) // 2] ^= 0x40
        weights.write_bytes(bytes(data))
    else:
        edit_meta(model_dir, lambda m: m.pop("weights_sha256"))
        if case == "empty weights, no checksum":
            weights.write_bytes(b"")
        elif case == "pickled object, no checksum":
            import pickle
            weights.write_bytes(pickle.dumps({"not": "weights"}))
        elif case == "other variant's weights":
            torch.save(build_model("gqcnn").state_dict(), weights)
        elif case == "NaN weights":
            state = build_model("small").state_dict()
            next(iter(state.values())).fill_(float("nan"))
            torch.save(state, weights)
    with pytest.raises((ValueError, FileNotFoundError), match=match):
        GraspQualityModel.load(model_dir)
    # The same through the command: exit 2, the file named, nothing planned.
    import re

    import numpy as np

    from gqcnn.cli import main

    np.save(tmp_path / "depth.npy", np.full((48, 64), 0.7, np.float32))
    (tmp_path / "cam.json").write_text(json.dumps(
        {"fx": 50.0, "fy": 50.0, "cx": 31.5, "cy": 23.5, "width": 64, "height": 48}))
    status = main(["plan", str(model_dir), "--depth", str(tmp_path / "depth.npy"),
                   "--intrinsics", str(tmp_path / "cam.json")])
    out, err = capsys.readouterr()
    assert status == 2 and out == "" and re.search(match, err), err
    assert err.count("error:") == 1 and "Traceback" not in err


def test_gqcnn_plan_with_a_corrupted_model_exits_2_without_a_traceback(model_dir, tmp_path):
    import numpy as np

    data = bytearray((model_dir / "model.pt").read_bytes())
    data[-100] ^= 0x01
    (model_dir / "model.pt").write_bytes(bytes(data))
    np.save(tmp_path / "depth.npy", np.full((48, 64), 0.7, np.float32))
    (tmp_path / "cam.intr").write_text(json.dumps(
        {"fx": 50.0, "fy": 50.0, "cx": 31.5, "cy": 23.5, "width": 64, "height": 48}))
    r = subprocess.run([sys.executable, "-m", "gqcnn.cli", "plan", str(model_dir), "--depth",
                        str(tmp_path / "depth.npy"), "--intrinsics", str(tmp_path / "cam.intr")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "model.pt: checksum mismatch" in r.stderr and "Traceback" not in r.stderr
