"""Seeded missions of drones as separate processes (Zenoh on loopback) beside the same missions in the env.

    python benchmarks/bench_launch.py [--drones 4] [--missions 20] [--insecure] [--lockstep] [--json]

Runs ``swarm-search launch --drones N --seed s --key-file K --json`` for ``s = 0 .. missions-1`` (a fresh
random mission key in a temporary file; ``--insecure`` runs without one) and reports how many found the
target and declared the correct cell, the mean search time with its 95 % interval and the wall times
(``launch``'s own ``wall_seconds``: from starting the world to the last child's exit). Then the same
seeds through ``ThreatSearchEnv`` as the agents fly (full fusion and intents: mode ``fusion+intent``, and the
processes' ``--declarers``: launch's default, 2 for a team, unless ``--declarers`` is given),
one mission at a time in this process: their mean
search time, their wall time per mission, and the paired difference of search times (process minus env,
seed by seed) with its 95 % interval. Free-running processes are not bit-for-bit reproducible (what a
drone has received when it decides depends on scheduling), so those missions agree in distribution, not
one by one. With ``--lockstep`` the world grants each drone's steps by conservative synchronisation, and
every mission must be the env's: ``identical`` counts the missions whose search time and declared cell
equal the env's, ``identical_messages`` those whose number of evidence and intent messages does too.
"""

from __future__ import annotations

import argparse
import json
import math
import secrets
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from envs.cli.experiments import SwarmScenario
from swarm.params import SearchParams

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
    parser.add_argument("--insecure", action="store_true", help="run the missions without a key")
    parser.add_argument("--max-lead", type=float, default=None, help="launch's --max-lead (default: launch's)")
    parser.add_argument("--lockstep", action="store_true", help="run the missions in lockstep (launch --lockstep)")
    parser.add_argument("--declarers", type=int, default=None, help="launch's --declarers (default: launch's)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    rows = []
    with tempfile.TemporaryDirectory() as folder:
        key_file = Path(folder) / "mission.key"
        key_file.write_bytes(secrets.token_bytes(32))
        keys = ["--insecure"] if args.insecure else ["--key-file", str(key_file)]
        if args.max_lead is not None:
            keys += ["--max-lead", str(args.max_lead)]
        if args.lockstep:
            keys.append("--lockstep")
        if args.declarers is not None:
            keys += ["--declarers", str(args.declarers)]
        for seed in range(args.missions):
            command = [str(SCRIPT), "launch", "--drones", str(args.drones), "--seed", str(seed), *keys, "--json"]
            done = subprocess.run(
                [*command, "--timeout", str(args.timeout)], capture_output=True, text=True, timeout=args.timeout + 60
            )
            rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
    found = [r for r in rows if r["found"]]
    mean, low, high = _ci([r["search_time"] for r in found])

    # the env configured as the processes were: a team of processes confirms its declarations by default
    declarers = rows[0]["team"]["params"]["declarers"]
    scenario = SwarmScenario(n_drones=args.drones, mode="fusion+intent", params=SearchParams(declarers=declarers))
    env_rows, env_walls = [], []
    for seed in range(args.missions):
        start = time.perf_counter()
        env_rows.append(scenario.run(seed))
        env_walls.append(time.perf_counter() - start)
    env_mean, env_low, env_high = _ci([r["search_time"] for r in env_rows])
    both = [(r["search_time"], e["search_time"]) for r, e in zip(rows, env_rows) if r["found"] and e["declared"]]
    diff, diff_low, diff_high = _ci([p - e for p, e in both])
    walls = [r["wall_seconds"] for r in rows]
    same = [
        r["found"] == bool(e["declared"])
        and r["search_time"] == e["search_time"]
        and (not r["found"] or list(r["declared_cell"]) == [e["declared_x"], e["declared_y"]])
        for r, e in zip(rows, env_rows)
    ]
    messages = [sum(d.get("published", 0) for d in r["drones"]) == e["messages_sent"] for r, e in zip(rows, env_rows)]
    out = {
        "benchmark": "launch",
        "drones": args.drones,
        "missions": args.missions,
        "lockstep": args.lockstep,
        "identical": sum(same),
        "identical_messages": sum(s and m for s, m in zip(same, messages)),
        "secure": not args.insecure,
        "declarers": declarers,
        "identities": rows[0].get("identities"),
        "found": len(found),
        "correct": sum(bool(r["correct"]) for r in rows),
        "mean_search_time": mean,
        "mean_search_time_ci95": [low, high],
        "wall_seconds_median": statistics.median(walls),
        "wall_seconds_max": max(walls),
        "env_mean_search_time": env_mean,
        "env_mean_search_time_ci95": [env_low, env_high],
        "env_wall_seconds_median": statistics.median(env_walls),
        "wall_over_env_median": statistics.median(w / e for w, e in zip(walls, env_walls)),
        "paired_difference": diff,
        "paired_difference_ci95": [diff_low, diff_high],
    }
    if args.json:
        print(json.dumps(out))
        return
    print(
        f"{args.drones} drones as processes ({'with a key' if out['secure'] else 'insecure'}), {args.missions} "
        f"seeded missions: found {out['found']}, correct {out['correct']}; mean search time {mean:.1f} "
        f"[{low:.1f}, {high:.1f}]; wall time median {out['wall_seconds_median']:.2f} s, "
        f"max {out['wall_seconds_max']:.2f} s"
    )
    print(
        f"the same seeds in the env (fusion+intent): mean search time {env_mean:.1f} [{env_low:.1f}, {env_high:.1f}], "
        f"wall time median {out['env_wall_seconds_median']:.3f} s per mission "
        f"(processes / env, median per mission: {out['wall_over_env_median']:.0f}x)"
    )
    print(
        f"paired difference, processes minus env: {diff:.1f} [{diff_low:.1f}, {diff_high:.1f}] ({len(both)} missions)"
    )
    print(
        f"identical to the env (search time and declared cell): {out['identical']} of {args.missions}; with the "
        f"same number of messages too: {out['identical_messages']}" + (" (lockstep)" if args.lockstep else "")
    )


if __name__ == "__main__":
    main()
