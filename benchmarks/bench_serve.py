"""Benchmark: `gqcnn serve` round trips beside the in-process plan, measured in one run.

    python -m benchmarks.bench_serve [--model data/models/default] [--requests 20]

On the warm-up image of the model's camera (a block on a table): the in-process plan time
(``Planner.plan``), then a real ``gqcnn serve`` (a subprocess, uvicorn) with one worker: the
round trip of sequential requests (median / p95) and the throughput of 4 concurrent clients; then
the same server with 2 worker processes (one torch thread each). Targets: round trip <= plan +
20 ms; 2 workers >= 1.8 x the throughput of one.
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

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


def throughput(url: str, depth, intr, clients: int, requests: int) -> float:
    def run(k: int) -> None:
        with PlanClient(url) as c:
            for i in range(requests):
                c.plan(depth, intr, seed=k * 1000 + i)

    t0 = time.perf_counter()
    with ThreadPoolExecutor(clients) as pool:
        list(pool.map(run, range(clients)))
    return clients * requests / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="data/models/default")
    ap.add_argument("--requests", type=int, default=20)
    args = ap.parse_args()
    planner = Planner(args.model)
    depth, intr = warm_up_image(planner)
    planner.plan(depth, intr, None, 0)
    local = []
    for s in range(args.requests):
        t0 = time.perf_counter()
        planner.plan(depth, intr, None, s)
        local.append(time.perf_counter() - t0)
    plan_ms = 1000 * float(np.median(local))
    print(f"in-process plan: median {plan_ms:.1f} ms, p95 {1000 * np.percentile(local, 95):.1f}")
    proc, url = start(args.model, 1, os.cpu_count() or 1)
    try:
        rtt = []
        with PlanClient(url) as c:
            for s in range(args.requests):
                t0 = time.perf_counter()
                c.plan(depth, intr, seed=s)
                rtt.append(time.perf_counter() - t0)
        rtt_ms = 1000 * float(np.median(rtt))
        print(f"1 worker, sequential round trip: median {rtt_ms:.1f} ms, p95 "
              f"{1000 * np.percentile(rtt, 95):.1f} (plan + {rtt_ms - plan_ms:.1f} ms; target "
              f"<= plan + 20 ms)")
        one = throughput(url, depth, intr, 4, args.requests // 2)
        print(f"1 worker, 4 concurrent clients: {one:.2f} plans/s")
    finally:
        proc.terminate()
        proc.wait(30)
    rates = {}
    for workers in (1, 2):
        proc, url = start(args.model, workers, 1)
        try:
            rates[workers] = throughput(url, depth, intr, 4, args.requests // 2)
        finally:
            proc.terminate()
            proc.wait(30)
        print(f"{workers} worker(s) of 1 torch thread, 4 concurrent clients: "
              f"{rates[workers]:.2f} plans/s")
    print(f"2 workers: {rates[2] / rates[1]:.2f} x one worker of one thread, {rates[2] / one:.2f} "
          f"x one of {os.cpu_count()} threads (target >= 1.8 x)")


if __name__ == "__main__":
    main()
