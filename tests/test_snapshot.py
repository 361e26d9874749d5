"""``dexgen snapshot``: one rendered, noisy image that ``gqcnn plan`` and ``gqcnn serve`` read as
they are, written the same bit for bit from the same seed."""

import json
import socket
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from dexgen.cli.main import main as dexgen
from dexgen.cli.snapshot_cmd import FILES
from dexgen.dataset.setups import load_setup
from dexgen.hardware.camera import Intrinsics
from dexgen.meshes.intake import read_manifest
from dexgen.meshes.procedural import generate_meshes
from gqcnn.cli import main as gqcnn


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    """Three procedural objects, none of the smoke dataset's (seed 0)."""
    out = tmp_path_factory.mktemp("snapshot_meshes")
    generate_meshes(out, 3, seed=21)
    return out


def snapshot(meshes, out, *flags) -> None:
    assert dexgen(["snapshot", str(meshes), "--out", str(out), *flags]) == 0


def test_a_snapshot_is_a_planning_image_of_the_setup_camera(meshes, tmp_path, capsys):
    snapshot(meshes, tmp_path / "s", "--seed", "4")
    assert "object pixels" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "s").iterdir()) == sorted(FILES)  # no temp left
    depth = np.load(tmp_path / "s" / "depth.npy", allow_pickle=False)
    mask = cv2.imread(str(tmp_path / "s" / "mask.png"), cv2.IMREAD_UNCHANGED)
    intr = Intrinsics.from_file(tmp_path / "s" / "camera.intr")
    assert intr == load_setup("dexnet2").camera.intrinsics
    assert depth.dtype == np.float32 and depth.shape == (intr.height, intr.width)
    assert mask.dtype == np.uint8 and mask.shape == depth.shape and mask.ndim == 2
    on = mask > 0
    assert on.sum() > 100 and set(np.unique(mask)) == {0, 255}
    assert np.isfinite(depth[on]).all() and (depth[on] > 0).mean() > 0.8  # a few sensor holes
    # the object stands above the table: nearer the camera than the table around it
    assert np.median(depth[on & (depth > 0)]) < np.median(depth[~on & (depth > 0)])
    record = json.loads((tmp_path / "s" / "snapshot.json").read_text())
    assert record["seed"] == 4 and record["setup"] == "dexnet2" and record["noise"] == "sensor"
    assert record["object"] in {e.id for e in read_manifest(meshes)}
    assert record["object_pixels"] == int(on.sum())
    picture = cv2.imread(str(tmp_path / "s" / "depth.png"))
    assert picture.shape == (*depth.shape, 3)


def test_the_same_seed_gives_the_same_bytes(meshes, tmp_path):
    snapshot(meshes, tmp_path / "a", "--seed", "7")
    snapshot(meshes, tmp_path / "b", "--seed", "7")
    snapshot(meshes, tmp_path / "c", "--seed", "8")
    for name in FILES:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    depth = [(tmp_path / k / "depth.npy").read_bytes() for k in "ac"]
    assert depth[0] != depth[1]


def test_object_setup_and_noise_are_chosen(meshes, tmp_path):
    entry = read_manifest(meshes)[2]
    snapshot(meshes, tmp_path / "n", "--object", entry.id, "--noise", "none", "--seed", "1")
    snapshot(meshes, tmp_path / "s", "--object", entry.id, "--seed", "1")
    clean = np.load(tmp_path / "n" / "depth.npy")
    noisy = np.load(tmp_path / "s" / "depth.npy")
    assert json.loads((tmp_path / "n" / "snapshot.json").read_text())["object"] == entry.id
    # the noise has its own stream: the same state, seen without and with the sensor
    assert (tmp_path / "n" / "mask.png").read_bytes() == (tmp_path / "s" / "mask.png").read_bytes()
    assert (clean > 0).all() and (noisy == 0).any() and not np.array_equal(clean, noisy)
    snapshot(meshes, tmp_path / "d", "--setup", "robotiq_d435")
    d435 = load_setup("robotiq_d435").camera.intrinsics
    assert Intrinsics.from_file(tmp_path / "d" / "camera.intr") == d435
    assert np.load(tmp_path / "d" / "depth.npy").shape == (d435.height, d435.width)


def test_bad_arguments_name_what_is_wrong(meshes, tmp_path, capsys):
    out = tmp_path / "o"
    assert dexgen(["snapshot", str(meshes), "--out", str(out), "--object", "no-such"]) == 2
    assert "no object 'no-such'" in capsys.readouterr().err
    assert dexgen(["snapshot", str(tmp_path / "nothing"), "--out", str(out)]) == 2
    assert "nothing" in capsys.readouterr().err
    assert dexgen(["snapshot", str(meshes), "--out", str(out), "--setup", "nope"]) == 2
    assert "no such setup file" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    assert dexgen(["snapshot", str(meshes), "--out", str(tmp_path / "file")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert not out.exists()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_snapshot_then_plan_then_serve(meshes, smoke_model, tmp_path, capsys):
    """The README's chain: `dexgen snapshot`, `gqcnn plan` on its files, and `gqcnn serve`
    answering the same plan for the same files posted as curl -F posts them."""
    httpx = pytest.importorskip("httpx")
    pytest.importorskip("uvicorn")
    snap = tmp_path / "snap"
    snapshot(meshes, snap, "--seed", "2")
    files = {"depth": snap / "depth.npy", "intrinsics": snap / "camera.intr",
             "segmask": snap / "mask.png"}
    status = gqcnn(["plan", str(smoke_model), "--depth", str(files["depth"]), "--intrinsics",
                    str(files["intrinsics"]), "--segmask", str(files["segmask"]),
                    "--out", str(tmp_path / "plan.png")])
    local = json.loads(capsys.readouterr().out)
    assert status == (0 if local["found"] else 1)
    assert cv2.imread(str(tmp_path / "plan.png")).shape[:2] == np.load(files["depth"]).shape
    if local["found"]:  # the grasp lies on the object
        mask = cv2.imread(str(files["segmask"]), cv2.IMREAD_UNCHANGED) > 0
        assert mask[int(round(local["row"])), int(round(local["col"]))]
    port = _free_port()
    server = subprocess.Popen([sys.executable, "-m", "gqcnn.cli", "serve", str(smoke_model),
                               "--port", str(port)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE)
    try:
        url = f"http://127.0.0.1:{port}"
        deadline = time.time() + 120
        while True:
            assert server.poll() is None, server.stderr.read().decode()
            try:
                if httpx.get(url + "/health").status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert time.time() < deadline, "gqcnn serve did not become ready"
            time.sleep(0.2)
        handles = {k: open(p, "rb") for k, p in files.items()}  # noqa: SIM115
        try:
            r = httpx.post(url + "/plan", files=handles, timeout=60)
        finally:
            for h in handles.values():
                h.close()
        assert r.status_code == 200, r.text
        assert r.json() == local
    finally:
        server.terminate()
        server.wait(20)
