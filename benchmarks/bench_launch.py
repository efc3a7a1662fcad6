"""Seeded missions of drones as separate processes (Zenoh on loopback) beside the same missions in the env.

    python benchmarks/bench_launch.py [--drones 4] [--missions 20] [--json]

Runs ``swarm-search launch --drones N --seed s --insecure --json`` for ``s = 0 .. missions-1`` and
reports how many found the target and declared the correct cell, the mean search time with its 95 %
interval and the wall times; then the same seeds through ``ThreatSearchEnv`` with full fusion.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
from pathlib import Path

from envs.experiments import SwarmScenario, swarm_monte_carlo

SCRIPT = Path(sys.executable).parent / "swarm-search"


def _ci(values: list[float]) -> tuple[float, float, float]:
    m = statistics.mean(values)
    h = 1.96 * statistics.stdev(values) / math.sqrt(len(values)) if len(values) > 1 else math.inf
    return m, m - h, m + h


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--drones", type=int, default=4)
    parser.add_argument("--missions", type=int, default=20)
    parser.add_argument("--timeout", type=float, default=240.0, help="per mission, seconds")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    rows = []
    for seed in range(args.missions):
        command = [str(SCRIPT), "launch", "--drones", str(args.drones), "--seed", str(seed), "--insecure", "--json"]
        done = subprocess.run(
            [*command, "--timeout", str(args.timeout)], capture_output=True, text=True, timeout=args.timeout + 60
        )
        rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
    found = [r for r in rows if r["found"]]
    mean, low, high = _ci([r["search_time"] for r in found])
    env = swarm_monte_carlo(SwarmScenario(n_drones=args.drones, mode="fusion"), args.missions, workers=1).summary()
    out = {
        "benchmark": "launch",
        "drones": args.drones,
        "missions": args.missions,
        "found": len(found),
        "correct": sum(r["correct"] for r in rows),
        "mean_search_time": mean,
        "mean_search_time_ci95": [low, high],
        "wall_seconds_median": statistics.median(r["wall_seconds"] for r in rows),
        "wall_seconds_max": max(r["wall_seconds"] for r in rows),
        "env_mean_search_time": env["mean_search_time"],
        "env_mean_search_time_ci95": env["mean_search_time_ci95"],
    }
    if args.json:
        print(json.dumps(out))
        return
    print(
        f"{args.drones} drones as processes, {args.missions} seeded missions: found {out['found']}, "
        f"correct {out['correct']}; mean search time {mean:.1f} [{low:.1f}, {high:.1f}]; wall time median "
        f"{out['wall_seconds_median']:.1f} s, max {out['wall_seconds_max']:.1f} s"
    )
    lo, hi = out["env_mean_search_time_ci95"]
    print(
        f"the same seeds in the env (fusion): mean search time {out['env_mean_search_time']:.1f} [{lo:.1f}, {hi:.1f}]"
    )


if __name__ == "__main__":
    main()
