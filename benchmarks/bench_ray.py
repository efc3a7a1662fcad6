"""Benchmark of Monte Carlo on Ray against the process pool: the same seeds, the same summary.

    python benchmarks/bench_ray.py                    # 400 runs, 3 rounds, human-readable
    python benchmarks/bench_ray.py --runs 1000 --repeats 5 --json

Each round runs, one after the other (interleaved, so that a change of the machine's load falls on both),

    swarm-search mc --runs RUNS --executor ray --json     (a local Ray instance it starts and stops)
    swarm-search mc --runs RUNS --workers 2 --json        (the process pool)

checks that the two summaries are equal but for how the runs ran (``wall_seconds``, ``runs_per_second``,
``workers``, ``executor``, ``startup_seconds``, ``ray``), and reports the medians of ``runs_per_second``
(which leaves Ray's start out: ``startup_seconds``), of ``startup_seconds`` and of each command's whole
time from start to exit. Needs ``pip install '.[ray]'``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

SCRIPT = Path(sys.executable).parent / "swarm-search"
TIMING = {"wall_seconds", "runs_per_second", "workers", "executor", "startup_seconds", "ray"}


def _mc(runs: int, *extra: str) -> tuple[dict[str, Any], float]:
    began = time.perf_counter()
    done = subprocess.run(
        [str(SCRIPT), "mc", "--runs", str(runs), "--json", "--no-progress", *extra],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(done.stdout.strip().splitlines()[-1]), time.perf_counter() - began


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", action="store_true", help="one JSON line")
    args = parser.parse_args()
    rounds: dict[str, list[tuple[dict[str, Any], float]]] = {"ray": [], "pool": []}
    for _ in range(args.repeats):
        rounds["ray"].append(_mc(args.runs, "--executor", "ray"))
        rounds["pool"].append(_mc(args.runs, "--workers", "2"))
    same = all(
        {k: v for k, v in ray.items() if k not in TIMING} == {k: v for k, v in pool.items() if k not in TIMING}
        for (ray, _), (pool, _) in zip(rounds["ray"], rounds["pool"])
    )
    out = {
        "runs": args.runs,
        "repeats": args.repeats,
        "same_summary": same,
        "ray_runs_per_second": statistics.median(s["runs_per_second"] for s, _ in rounds["ray"]),
        "pool_runs_per_second": statistics.median(s["runs_per_second"] for s, _ in rounds["pool"]),
        "ray_startup_seconds": statistics.median(s["startup_seconds"] for s, _ in rounds["ray"]),
        "ray_command_seconds": statistics.median(t for _, t in rounds["ray"]),
        "pool_command_seconds": statistics.median(t for _, t in rounds["pool"]),
        "ray_tasks": rounds["ray"][0][0]["ray"]["tasks"],
        "ray_chunk_runs": rounds["ray"][0][0]["ray"]["chunk_runs"],
        "load_average": os.getloadavg(),
    }
    out["ray_over_pool"] = out["ray_runs_per_second"] / out["pool_runs_per_second"]
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"{args.runs} runs, median of {args.repeats}: ray {out['ray_runs_per_second']:.1f} runs/s "
            f"({out['ray_tasks']} tasks of {out['ray_chunk_runs']} runs; start {out['ray_startup_seconds']:.1f} s "
            f"not counted), pool {out['pool_runs_per_second']:.1f} runs/s: ratio {out['ray_over_pool']:.2f}; "
            f"whole commands {out['ray_command_seconds']:.1f} s and {out['pool_command_seconds']:.1f} s; "
            f"summaries {'equal' if same else 'DIFFERENT'} but for timing; load {out['load_average'][0]:.2f}"
        )
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
