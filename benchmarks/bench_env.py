"""Overhead of the PettingZoo environment over the simulator, and swarm throughput.

    python benchmarks/bench_env.py [--seeds 20] [--json]

1. ``env_over_world``: the paper's strategy on one drone, run through ``ThreatSearchEnv`` with
   ``envs.rollout`` and directly by ``swarm.World`` on the same seeds, alternately in this process;
   the ratio of the summed times (and whether every mission was the same).
2. ``episodes_per_second`` of 4 and 8 drones with full fusion and intents (one process).
"""

from __future__ import annotations

import argparse
import json
import time

from comms.bus import CommModel
from envs import ThreatSearchEnv, rollout
from swarm import PAPER_TARGET, SearchParams, World


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    params = SearchParams()

    env = ThreatSearchEnv(params=params, target=PAPER_TARGET)
    t_env = t_world = 0.0
    same = 0
    for seed in range(args.seeds):
        start = time.perf_counter()
        through_env = rollout(env, seed=seed)
        t_env += time.perf_counter() - start
        start = time.perf_counter()
        direct = World(params, seed=seed, target=PAPER_TARGET, record=False).run()
        t_world += time.perf_counter() - start
        same += through_env.search_time == direct.search_time and through_env.declared_cell == direct.declared_cell

    swarm = {}
    for n in (4, 8):
        env = ThreatSearchEnv(n_drones=n, params=params, comm=CommModel(), intents=True, target=PAPER_TARGET)
        start = time.perf_counter()
        for seed in range(max(args.seeds // 2, 2)):
            rollout(env, seed=seed, suspect_radius=params.sensing_radius)
        swarm[f"episodes_per_second_{n}_drones"] = max(args.seeds // 2, 2) / (time.perf_counter() - start)

    out = {
        "benchmark": "env",
        "seeds": args.seeds,
        "env_over_world": t_env / t_world,
        "same_missions": f"{same}/{args.seeds}",
        "env_ms_per_episode": 1e3 * t_env / args.seeds,
        "world_ms_per_episode": 1e3 * t_world / args.seeds,
        **swarm,
    }
    if args.json:
        print(json.dumps(out))
        return
    print(
        f"one drone: env {out['env_ms_per_episode']:.1f} ms, World {out['world_ms_per_episode']:.1f} ms per mission: "
        f"{out['env_over_world']:.2f}x; same missions {out['same_missions']}"
    )
    for key, value in swarm.items():
        print(f"{key}: {value:.2f}")


if __name__ == "__main__":
    main()
