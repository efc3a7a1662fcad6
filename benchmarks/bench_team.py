"""The team runner without observations (``envs.team.Team``) against the environment's rollout, on the same missions.

    python benchmarks/bench_team.py [--drones 8] [--b 100] [--mode fusion] [--seeds 10] [--json]

Each seed's mission of ``swarm-mc``'s scenario (``--mode``: the team's policy, links and key) is flown twice,
alternately, in one process each (a fork, so that each has its own peak memory): through
``ThreatSearchEnv`` with ``envs.rollout`` (every drone's observation built at every step), and by
``envs.team.Team``. Per way: the summed core-seconds (``time.process_time`` of the process) and the largest
peak resident memory (``ru_maxrss``); ``same``: how many missions gave the same row and message counters.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import resource
import time
from multiprocessing.connection import Connection
from typing import Any

from envs import ThreatSearchEnv, rollout
from envs.cli.experiments import MODES, SIMULATION_KEY, SwarmScenario
from swarm.params import SearchParams


def _by_env(scenario: SwarmScenario, seed: int) -> dict[str, float]:
    comm, intents = scenario.links()
    env = ThreatSearchEnv(
        n_drones=scenario.n_drones,
        params=scenario.params,
        comm=comm,
        key=SIMULATION_KEY,
        intents=intents and scenario.n_drones > 1,
    )
    row = rollout(env, seed=seed, policy=scenario.policy, **scenario.kwargs()).row()
    return {**row, **({} if env.links is None else env.links.counters())}


def _fly(way: str, scenario: SwarmScenario, seed: int, sender: Connection) -> None:
    start = time.process_time()
    row = _by_env(scenario, seed) if way == "env" else scenario.run(seed)
    cpu = time.process_time() - start
    sender.send((row, cpu, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024))


def _measure(way: str, scenario: SwarmScenario, seed: int) -> tuple[dict[str, float], float, int]:
    context = multiprocessing.get_context("fork")
    receiver, sender = context.Pipe(duplex=False)
    process = context.Process(target=_fly, args=(way, scenario, seed, sender))
    process.start()
    sender.close()
    outcome: tuple[dict[str, float], float, int] = receiver.recv()
    process.join()
    return outcome


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--drones", type=int, default=8)
    parser.add_argument("--b", type=int, default=100)
    parser.add_argument("--mode", choices=tuple(MODES), default="fusion")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    scenario = SwarmScenario(params=SearchParams(b=args.b), n_drones=args.drones, mode=args.mode)
    cpu = {"env": 0.0, "team": 0.0}
    peak = {"env": 0, "team": 0}
    same = 0
    for seed in range(args.seeds):
        rows = {}
        for way in ("env", "team"):
            rows[way], seconds, rss = _measure(way, scenario, seed)
            cpu[way] += seconds
            peak[way] = max(peak[way], rss)
        same += rows["env"] == rows["team"]
    out: dict[str, Any] = {
        "drones": args.drones,
        "b": args.b,
        "mode": args.mode,
        "missions": args.seeds,
        "env_core_seconds": cpu["env"],
        "team_core_seconds": cpu["team"],
        "env_over_team": cpu["env"] / cpu["team"],
        "env_peak_rss_mib": peak["env"] / 2**20,
        "team_peak_rss_mib": peak["team"] / 2**20,
        "same": same,
    }
    if args.json:
        print(json.dumps(out))
        return
    print(
        f"{args.drones} drones, b = {args.b}, {args.mode}, {args.seeds} missions: env {cpu['env']:.2f} core-s, "
        f"team {cpu['team']:.2f} core-s ({out['env_over_team']:.2f}x); peak RSS env {out['env_peak_rss_mib']:.0f} "
        f"MiB, team {out['team_peak_rss_mib']:.0f} MiB; the same missions {same} of {args.seeds}"
    )


if __name__ == "__main__":
    main()
