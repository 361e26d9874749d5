"""``gqcnn serve``: a real uvicorn server on a free port, a real HTTP client (httpx);
the client, ``gqcnn plan --server`` and batch planning."""

import json
import socket
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx  # the serve extra (make install installs it)
import numpy as np
import pytest
import uvicorn

from gqcnn.cli import main as gqcnn
from gqcnn.client import PlanClient, ServerBusy
from gqcnn.planner import InputError, Planner
from gqcnn.serve import create_app, warm_up_image

FAST = {"num_gmm_samples": 20, "num_iters": 1}


@pytest.fixture(scope="module")
def model(smoke_model):
    return smoke_model


def policy():
    from dexgen.common.config import with_overrides
    from gqcnn.policy import PolicyConfig

    return with_overrides(PolicyConfig(), FAST)


class Server:
    """uvicorn serving ``app`` in a thread, on a socket bound to a free port."""

    def __init__(self, app) -> None:
        self.app = app
        sock = socket.socket()
        sock.bind(("127.0.0.1", 0))
        self.url = f"http://127.0.0.1:{sock.getsockname()[1]}"
        self.server = uvicorn.Server(uvicorn.Config(app, log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [sock]},
                                       daemon=True)
        self.thread.start()
        deadline = time.time() + 30
        while not self.server.started:
            assert time.time() < deadline, "uvicorn did not start"
            time.sleep(0.02)

    def wait_ready(self) -> None:
        deadline = time.time() + 60
        while httpx.get(self.url + "/health").status_code != 200:
            assert time.time() < deadline, "the server did not warm up"
            time.sleep(0.05)

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(10)


@pytest.fixture(scope="module")
def server(model):
    s = Server(create_app(model, queue_size=8, policy=policy()))
    s.wait_ready()
    yield s
    s.stop()


@pytest.fixture(scope="module")
def image(model):
    return warm_up_image(Planner(model, policy()))


def test_health_before_and_after_the_warm_up(model):
    s = Server(create_app(model, warm_up=False, policy=policy()))
    try:
        r = httpx.get(s.url + "/health")
        assert r.status_code == 503 and r.json() == {"status": "warming up"}
        depth, intr = warm_up_image(s.app.state.service.planner)
        assert PlanClient(s.url).health() == {"status": "warming up"}
        with pytest.raises(ServerBusy, match="warming up"):
            PlanClient(s.url).plan(depth, intr)
        s.app.state.service.warm_up()
        r = httpx.get(s.url + "/health")
        assert r.status_code == 200 and r.json() == {"status": "ready"}
    finally:
        s.stop()


def test_a_plan_over_http_equals_the_in_process_plan(server, model, image):
    depth, intr = image
    local = Planner(model, policy())
    with PlanClient(server.url) as client:
        for seed in (0, 5):
            remote = client.plan(depth, intr, seed=seed)
            assert remote.to_dict() == local.plan(depth, intr, None, seed).to_dict()
        mask = depth < depth.max() - 0.01
        assert client.plan(depth, intr, mask, 1).to_dict() == \
            local.plan(depth, intr, mask, 1).to_dict()
        info = client.model()
    assert info["variant"] == "small" and info["setup"]["name"] == "dexnet2"


def test_a_plan_answer_carries_the_server_time(server, image):
    depth, intr = image
    buf = __import__("io").BytesIO()
    np.save(buf, depth)
    t0 = time.perf_counter()
    r = httpx.post(server.url + "/plan", files={
        "depth": ("d.npy", buf.getvalue()),
        "intrinsics": ("c.json", json.dumps(intr.to_dict()).encode())}, timeout=60)
    wall_ms = 1000 * (time.perf_counter() - t0)
    name, dur = r.headers["server-timing"].split(";dur=")
    assert r.status_code == 200 and name == "plan" and 0 < float(dur) <= wall_ms


def test_bad_input_is_a_422_naming_the_field(server, image):
    depth, intr = image
    good_intr = ("c.json", json.dumps(intr.to_dict()).encode())
    buf = __import__("io").BytesIO()
    np.save(buf, depth)
    good_depth = ("d.npy", buf.getvalue())
    cases = [
        ({"depth": ("d.npy", b"garbage"), "intrinsics": good_intr}, {}, "depth",
         "not a .npy file"),
        ({"intrinsics": good_intr}, {}, "depth", "Field required"),
        ({"depth": good_depth}, {}, "intrinsics", "Field required"),
        ({"depth": good_depth, "intrinsics": ("c.json", b'{"fx": 1}')}, {}, "intrinsics",
         "miss the fields"),
        ({"depth": good_depth, "intrinsics": ("c.json", b"[1]")}, {}, "intrinsics",
         "must be a JSON object"),
        ({"depth": good_depth, "intrinsics": good_intr, "segmask": ("m.png", b"not a png")}, {},
         "segmask", "cannot read the mask image"),
        ({"depth": good_depth, "intrinsics": good_intr}, {"seed": "-1"}, "seed", "seed"),
        ({"depth": good_depth, "intrinsics": good_intr}, {"seed": "two"}, "seed", "seed"),
    ]
    for files, data, field, words in cases:
        r = httpx.post(server.url + "/plan", files=files, data=data, timeout=60)
        assert r.status_code == 422, (field, r.text)
        body = r.json()
        assert body["field"] == field and words in body["detail"], body
        assert "Traceback" not in r.text
    wrong = np.zeros((10, 10), np.float32)
    with pytest.raises(InputError, match="intrinsics are for 640 x 480") as err:
        PlanClient(server.url).plan(wrong, intr)
    assert err.value.field == "intrinsics"


def test_eight_concurrent_requests_all_answer_correctly(server, model, image):
    depth, intr = image
    local = Planner(model, policy())
    want = {seed: local.plan(depth, intr, None, seed).to_dict() for seed in range(8)}

    def one(seed):
        with PlanClient(server.url) as client:
            return seed, client.plan(depth, intr, seed=seed).to_dict()

    with ThreadPoolExecutor(8) as pool:
        got = dict(pool.map(one, range(8)))
    assert got == want


def test_a_full_queue_answers_503(model, image):
    depth, intr = image
    s = Server(create_app(model, queue_size=1, policy=policy()))
    s.wait_ready()
    try:
        def one(seed):
            with PlanClient(s.url) as client:
                try:
                    client.plan(depth, intr, seed=seed)
                    return 200
                except ServerBusy as exc:
                    assert "queue is full (1 requests in)" in str(exc)
                    return 503

        with ThreadPoolExecutor(6) as pool:
            codes = list(pool.map(one, range(6)))
    finally:
        s.stop()
    assert codes.count(200) >= 1 and codes.count(503) >= 1, codes


def test_plan_on_the_server_from_the_command_line(server, model, image, tmp_path, capsys):
    depth, intr = image
    np.save(tmp_path / "d.npy", depth)
    (tmp_path / "c.json").write_text(json.dumps(intr.to_dict()))
    args = ["--depth", str(tmp_path / "d.npy"), "--intrinsics", str(tmp_path / "c.json"),
            "--seed", "2"]
    assert gqcnn(["plan", "--server", server.url, *args]) in (0, 1)
    remote = json.loads(capsys.readouterr().out)
    (tmp_path / "fast.yaml").write_text(json.dumps(FAST))  # the server's policy
    assert gqcnn(["plan", str(model), *args, "--config", str(tmp_path / "fast.yaml")]) in (0, 1)
    assert json.loads(capsys.readouterr().out) == remote
    assert gqcnn(["plan", "--server", server.url, *args, "--iters", "3"]) == 2
    assert "--iters is the server's setting" in capsys.readouterr().err
    assert gqcnn(["plan", "--server", server.url, "--depth", str(tmp_path / "none.npy"),
                  "--intrinsics", str(tmp_path / "c.json")]) == 2
    assert "none.npy: cannot read" in capsys.readouterr().err
    assert gqcnn(["plan", "--depth", str(tmp_path / "d.npy"), "--intrinsics",
                  str(tmp_path / "c.json")]) == 2
    assert "give a model directory or --server URL" in capsys.readouterr().err


def test_batch_planning_of_a_folder(model, image, tmp_path, capsys):
    depth, intr = image
    folder = tmp_path / "images"
    folder.mkdir()
    for k in range(3):
        np.save(folder / f"view{k}.npy", depth + 0.001 * k)
    (folder / "broken.npy").write_bytes(b"nope")
    (tmp_path / "c.json").write_text(json.dumps(intr.to_dict()))
    status = gqcnn(["plan", str(model), "--depth", str(folder), "--intrinsics",
                    str(tmp_path / "c.json"), "--out", str(tmp_path / "plans"), "--num-seeds",
                    "20", "--iters", "1"])
    out, err = capsys.readouterr()
    lines = [json.loads(x) for x in out.splitlines()]
    assert status == 2 and "1 of 4 images could not be planned" in err
    assert [x["file"].rsplit("/", 1)[1] for x in lines] == ["broken.npy", "view0.npy",
                                                            "view1.npy", "view2.npy"]
    assert "not a .npy file" in lines[0]["error"]
    assert all("found" in x for x in lines[1:])
    assert sorted(p.name for p in (tmp_path / "plans").iterdir()) == [
        "view0.png", "view1.png", "view2.png"]
    # the same through a glob, one plan equal to the single-image command's
    status = gqcnn(["plan", str(model), "--depth", str(folder / "view*.npy"), "--intrinsics",
                    str(tmp_path / "c.json"), "--num-seeds", "20", "--iters", "1"])
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert status == 0 and len(lines) == 3
    gqcnn(["plan", str(model), "--depth", str(folder / "view1.npy"), "--intrinsics",
           str(tmp_path / "c.json"), "--num-seeds", "20", "--iters", "1"])
    single = json.loads(capsys.readouterr().out)
    assert {k: v for k, v in lines[1].items() if k != "file"} == single


def test_ray_serve_replicas_answer_the_same_plans(model, image, monkeypatch):
    """`gqcnn serve --ray`: two Ray Serve replicas of the same app on a local Ray."""
    # Serve gives its HTTP proxy 5 s to report ready; on a machine whose cores are busy (a
    # dataset run beside the tests) it can take longer, and Serve then kills it: more time here.
    monkeypatch.setenv("RAY_SERVE_PROXY_READY_CHECK_TIMEOUT_S", "60")
    import ray
    from ray import serve

    from gqcnn.serve_ray import deployment

    depth, intr = image
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        serve.start(http_options={"host": "127.0.0.1", "port": port})
        serve.run(deployment(model, 2), name="gqcnn", route_prefix="/")
        url = f"http://127.0.0.1:{port}"
        client = PlanClient(url)
        deadline = time.time() + 120
        while client.health().get("status") != "ready":
            assert time.time() < deadline, client.health()
            time.sleep(0.2)
        local = Planner(model)
        with ThreadPoolExecutor(4) as pool:
            got = list(pool.map(lambda s: client.plan(depth, intr, seed=s).to_dict(), range(4)))
        assert got == [local.plan(depth, intr, None, s).to_dict() for s in range(4)]
    finally:
        serve.shutdown()
        ray.shutdown()


def test_batch_output_that_cannot_be_a_folder_exits_2(model, image, tmp_path, capsys):
    depth, intr = image
    folder = tmp_path / "images"
    folder.mkdir()
    np.save(folder / "a.npy", depth)
    (tmp_path / "c.json").write_text(json.dumps(intr.to_dict()))
    (tmp_path / "file").write_text("x")
    for out in (tmp_path / "file", "/sys/dexgen_batch"):
        assert gqcnn(["plan", str(model), "--depth", str(folder), "--intrinsics",
                      str(tmp_path / "c.json"), "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert str(out) in err and "Traceback" not in err
