"""How fast is each dependency set? The speed benchmarks and the dataset rate in two environments.

    python -m studies.release_speed OLD_ENV NEW_ENV [--rounds 2] [--objects 16] [--out F.json]

Runs, for each round, every job once in each environment, the environments taking turns (old,
new; then new, old), so that the machine's drift falls on both alike:

* ``bench_render``: the median of ``render`` (ms; a 640 x 480 image of a 10k-face mesh);
* ``bench_quality``: exact spatial epsilon evaluations per second on one core (b);
* ``bench_physics``: MuJoCo trials per second, default protocol, one worker;
* ``dataset``: ``dexgen generate configs/default.yaml`` on the first ``--objects`` procedural
  objects of seed 0 with 2 workers: rows per hour of generation (the manifest's rows over the
  wall time of the command).

Each job's figure is reported per environment as the median over the rounds, with the new/old
ratio of the medians and of each round (the two runs of a round are minutes apart, so the
round's ratio is the steadier figure on a drifting machine). ``OLD_ENV`` and ``NEW_ENV`` are
virtual environments holding this project, e.g. one made with a previous ``constraints.txt`` and
``.venv-latest`` from ``make test-latest``.
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

log = logging.getLogger(__name__)

#: job -> (arguments after the environment's python, regex of the figure, unit, higher is better)
BENCHES = {
    "bench_render": (["-m", "benchmarks.bench_render"], r"^render\s+([\d.]+)", "ms", False),
    "bench_quality": (["-m", "benchmarks.bench_quality"],
                      r"\(b\) epsilon_soft_pair, 1 core\s*:\s*([\d.]+)", "evals/s", True),
    "bench_physics": (["-m", "benchmarks.bench_physics"],
                      r"default protocol, 1 worker\(s\):\s*([\d.]+)", "trials/s", True),
}


def run_bench(python: Path, name: str) -> float:
    argv, pattern, _, _ = BENCHES[name]
    out = subprocess.run([str(python), *argv], capture_output=True, text=True, check=True).stdout
    found = re.search(pattern, out, re.MULTILINE)
    if not found:
        raise RuntimeError(f"{name}: no figure matching {pattern!r} in its output:\n{out}")
    return float(found.group(1))


def run_dataset(env: Path, meshes: Path, work: Path) -> float:
    """Rows per hour of ``dexgen generate configs/default.yaml`` on ``meshes``."""
    out = work / f"dataset_{env.name}_{time.monotonic_ns()}"
    t0 = time.perf_counter()
    subprocess.run([str(env / "bin" / "dexgen"), "generate", "configs/default.yaml",
                    "--out", str(out), "--workers", "2", "--meshes", str(meshes)],
                   capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    rows = json.loads((out / "manifest.json").read_text())["datapoints"]
    return rows / wall * 3600.0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("old", help="the virtual environment of the old set")
    p.add_argument("new", help="the virtual environment of the new set")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--objects", type=int, default=16)
    p.add_argument("--out", help="write the figures here (JSON)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    envs = {"old": Path(args.old), "new": Path(args.new)}
    figures: dict[str, dict[str, list[float]]] = {}
    with tempfile.TemporaryDirectory(prefix="release_speed_") as tmp:
        work = Path(tmp)
        meshes = work / "meshes"
        subprocess.run([str(envs["old"] / "bin" / "dexgen"), "meshes", "generate", str(meshes),
                        "-n", str(args.objects), "-s", "0"], capture_output=True, check=True)
        for r in range(args.rounds):
            order = ("old", "new") if r % 2 == 0 else ("new", "old")
            for job in (*BENCHES, "dataset"):
                for which in order:
                    env = envs[which]
                    value = (run_dataset(env, meshes, work) if job == "dataset"
                             else run_bench(env / "bin" / "python", job))
                    figures.setdefault(job, {}).setdefault(which, []).append(value)
                    log.info("round %d %-13s %-3s %.4g", r + 1, job, which, value)
    units = {k: v[2] for k, v in BENCHES.items()} | {"dataset": "rows/h"}
    rows = []
    for job, by_env in figures.items():
        old, new = statistics.median(by_env["old"]), statistics.median(by_env["new"])
        rounds = [n / o for o, n in zip(by_env["old"], by_env["new"])]
        rows.append({"job": job, "unit": units[job], "old": old, "new": new, "ratio": new / old,
                     "round_ratios": rounds, "old_all": by_env["old"], "new_all": by_env["new"]})
        log.info("%-13s %-9s old %10.4g  new %10.4g  new/old %.3f (rounds: %s)", job,
                 units[job], old, new, new / old, ", ".join(f"{r:.3f}" for r in rounds))
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
