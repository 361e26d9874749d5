"""Benchmark: `gqcnn serve` round trips beside the in-process plan, measured in one run.

    python -m benchmarks.bench_serve [--model data/models/default] [--requests 20]

Without ``--model`` it times a model of the default recipe's network and crops trained for a few
hundred samples on a small dataset it makes in a temporary folder (:func:`small_model`; the
timing does not depend on the weights).

On the warm-up image of the model's camera (a block on a table): the in-process plan
(``Planner.plan``, median / p95), then a real ``gqcnn serve`` (a subprocess, uvicorn) with one
worker of all the cores' torch threads, one of one thread, and two of one thread each: for each,
one client's sequential round trips (median / p95, beside the server's own time from its
``Server-Timing`` header) and 4 concurrent clients' round trips and throughput. The clients send
pre-encoded requests and share one list of them (a closed loop; see :func:`throughput`).
Targets: round trip <= plan + 20 ms; with 2 workers >= 1.8 x the single-client throughput (given
against each of the three single-client figures).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import queue
import socket
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from gqcnn.client import PlanClient
from gqcnn.planner import Planner
from gqcnn.serve import warm_up_image


def free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def start(model: str, workers: int, threads: int) -> tuple[subprocess.Popen, str]:
    port = free_port()
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    proc = subprocess.Popen([sys.executable, "-m", "gqcnn.cli", "serve", model, "--port",
                             str(port), "--workers", str(workers)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    client = PlanClient(url)
    deadline = time.time() + 120
    while True:
        try:
            if client.health().get("status") == "ready":
                break
        except Exception:  # noqa: BLE001 - not listening yet
            pass
        if time.time() > deadline or proc.poll() is not None:
            raise RuntimeError(f"gqcnn serve did not come up on {url}")
        time.sleep(0.2)
    # with several workers each warms up on its own: a few requests reach them all
    depth, intr = warm_up_image(Planner(model))
    for s in range(2 * workers):
        client.plan(depth, intr, seed=s)
    return proc, url


def encoded_requests(depth, intr, seeds) -> list[tuple[bytes, dict]]:
    """The bodies and headers of ``POST /plan`` requests (multipart, as PlanClient sends them),
    encoded once before the clock starts: the load generator shares the 2 cores with the server,
    and re-encoding a 640 x 480 image per request would be its own work, not the server's."""
    import httpx

    buf = io.BytesIO()
    np.save(buf, np.asarray(depth), allow_pickle=False)
    files = {"depth": ("depth.npy", buf.getvalue(), "application/octet-stream"),
             "intrinsics": ("camera.json", json.dumps(intr.to_dict()).encode(),
                            "application/json")}
    out = []
    for s in seeds:
        req = httpx.Request("POST", "http://x/plan", files=files, data={"seed": str(s)})
        out.append((req.read(), {"content-type": req.headers["content-type"]}))
    return out


def throughput(url: str, depth, intr, clients: int, requests: int
               ) -> tuple[float, list[float], float]:
    """Plans per second of ``clients`` concurrent clients that share ``clients * requests``
    requests (each takes the next one when its answer is in: a closed loop), the round trips
    (s) and the load generator's own CPU seconds per request.

    Shared, not ``requests`` each: uvicorn's workers accept connections, not requests, so with
    keep-alive the 4 connections may split 3 : 1 between 2 workers; with a fixed share per
    client the lone client's worker would then idle for the last third of the run.
    """
    import httpx

    work: queue.SimpleQueue = queue.SimpleQueue()
    latency: list[float] = []
    for item in encoded_requests(depth, intr, range(clients * requests)):
        work.put(item)

    def run(k: int) -> None:
        with httpx.Client(base_url=url, timeout=120) as c:
            while True:
                try:
                    body, headers = work.get_nowait()
                except queue.Empty:
                    return
                t = time.perf_counter()
                r = c.post("/plan", content=body, headers=headers)
                if r.status_code != 200 or "found" not in r.json():
                    raise RuntimeError(f"{url}: HTTP {r.status_code}: {r.text[:200]}")
                latency.append(time.perf_counter() - t)

    cpu0, t0 = time.process_time(), time.perf_counter()
    with ThreadPoolExecutor(clients) as pool:
        list(pool.map(run, range(clients)))
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    return clients * requests / wall, latency, cpu / (clients * requests)


def sequential(url: str, depth, intr, requests: int) -> tuple[list[float], list[float]]:
    """Round trips (s) of one client's requests one after another, and the server's own time
    of each (its ``Server-Timing`` header)."""
    import httpx

    rtt, server = [], []
    with httpx.Client(base_url=url, timeout=120) as c:
        for body, headers in encoded_requests(depth, intr, range(requests)):
            t = time.perf_counter()
            r = c.post("/plan", content=body, headers=headers)
            rtt.append(time.perf_counter() - t)
            if r.status_code != 200:
                raise RuntimeError(f"{url}: HTTP {r.status_code}: {r.text[:200]}")
            server.append(float(r.headers["server-timing"].split("dur=")[1]) / 1000)
    return rtt, server


def ms(values) -> str:
    """Median / p95 of seconds, in ms."""
    return f"{1000 * np.median(values):.0f} / {1000 * np.percentile(values, 95):.0f} ms"


def small_model(root: Path, objects: int = 4) -> Path:
    """A model with the default recipe's network and inputs (configs/train.yaml: ``small``,
    relative crops; configs/default.yaml's 64 px crops) trained on 300 samples of the smoke
    dataset (configs/smoke.yaml) of ``objects`` procedural objects, in ``root``."""
    import dataclasses

    from dexgen.common.config import load_config
    from dexgen.dataset.pipeline import DatasetConfig, generate_dataset
    from dexgen.meshes.procedural import generate_meshes
    from gqcnn.train import TrainConfig, train

    generate_meshes(root / "meshes", objects, seed=0, workers=2)
    data = dataclasses.replace(load_config(DatasetConfig, "configs/smoke.yaml"),
                               meshes_dir=str(root / "meshes"),
                               projection=load_config(DatasetConfig,
                                                      "configs/default.yaml").projection)
    generate_dataset(data, root / "dataset", workers=2)
    recipe = dataclasses.replace(load_config(TrainConfig, "configs/train.yaml"), epochs=1,
                                 max_train_samples_per_epoch=300)
    train(recipe, root / "dataset", root / "model")
    return root / "model"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=None,
                    help="a model folder (default: a small one made here, see small_model)")
    ap.add_argument("--requests", type=int, default=12, help="per client and round")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    if args.model is not None:
        measure(args.model, args.requests, args.rounds)
        return
    with tempfile.TemporaryDirectory(prefix="bench_serve_") as tmp:
        t0 = time.perf_counter()
        model = small_model(Path(tmp))
        print(f"a model of the default recipe's network and crops (300 training samples) "
              f"made in {time.perf_counter() - t0:.1f} s")
        measure(str(model), args.requests, args.rounds)


def measure(model: str, requests: int, rounds: int) -> None:
    """Print the round trips and throughputs of ``model`` served (module docstring)."""
    planner = Planner(model)
    depth, intr = warm_up_image(planner)
    planner.plan(depth, intr, None, 0)
    cores = os.cpu_count() or 1
    configs = {f"{w} worker(s) of {t} torch thread(s)": (w, t) for w, t in
               ((1, cores), (1, 1), (2, 1))}
    # All three servers up at once (idle, they cost nothing) and measured in turns, round after
    # round: this machine's speed drifts by tens of percent over minutes, and a ratio of two
    # figures taken minutes apart would measure the drift.
    servers = {}
    try:
        for name, (w, t) in configs.items():
            servers[name] = start(model, w, t)
        single = {n: [] for n in configs}
        many = {n: [] for n in configs}
        rtt = {n: [] for n in configs}
        rest = {n: [] for n in configs}
        lat = {n: [] for n in configs}
        local: list[float] = []
        for _ in range(rounds):
            for s in range(requests):
                t0 = time.perf_counter()
                planner.plan(depth, intr, None, s)
                local.append(time.perf_counter() - t0)
            for name, (_, url) in servers.items():
                r, own = sequential(url, depth, intr, requests)
                rtt[name] += r
                rest[name] += list(np.subtract(r, own))
                single[name].append(1.0 / float(np.mean(r)))
                rate, latency, _ = throughput(url, depth, intr, 4, requests // 2)
                many[name].append(rate)
                lat[name] += latency
    finally:
        for proc, _ in servers.values():
            proc.terminate()
            proc.wait(30)
    print(f"in-process plan: {ms(local)} (median / p95)")
    for name in configs:
        print(f"{name}: 1 client {ms(rtt[name])} a round trip (of which the server's own time "
              f"leaves {ms(rest[name])}), {np.median(single[name]):.2f} plans/s; 4 clients "
              f"{ms(lat[name])}, {np.median(many[name]):.2f} plans/s")
    first = next(iter(configs))
    print(f"round trip - in-process plan (medians, {first}): "
          f"{1000 * (np.median(rtt[first]) - np.median(local)):.1f} ms; round trip - the "
          f"server's own time: {1000 * np.median(rest[first]):.1f} ms (target <= 20 ms)")
    two = np.array(many["2 worker(s) of 1 torch thread(s)"])
    for name in configs:
        ratios = two / np.array(single[name])
        print(f"2 workers with 4 clients / {name} with 1 client: median {np.median(ratios):.2f} x "
              f"(rounds: {', '.join(f'{x:.2f}' for x in ratios)}; target >= 1.8 x)")


if __name__ == "__main__":
    main()
