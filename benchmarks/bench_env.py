"""Overhead of the PettingZoo environment over the simulator, and swarm throughput.

    python benchmarks/bench_env.py [--seeds 20] [--rounds 5] [--json]

1. ``env_over_world``: the paper's strategy on one drone, run through ``ThreatSearchEnv`` with
   ``envs.rollout`` and directly by ``swarm.World`` on the same seeds, alternately in this process;
   per round the ratio of the summed times, and the median over the rounds (and whether every mission
   was the same). Measured twice: with whole sensing phases as one ``Scan(n)`` action (how a scripted
   policy drives the env) and with one ``(mode, x, y)`` scan action per scan (how an RL policy does).
   Beside them ``world_per_scan_over_world``: ``World(batch_scans=False)``, the model alone making one event
   and one window update per scan, the part of the env's scan-by-scan cost that is the model's own.
2. ``episodes_per_second`` of 4 and 8 drones with full fusion and intents (one process).
3. ``env_steps_per_second`` of 1 drone and of 4 (full fusion and intents), driven scan by scan through the
   action space as an RL trainer drives it (a step is one ``env.step`` call).
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import statistics
import time

try:
    from comms.wire.bus import CommModel
except ImportError:  # a revision from before comms/wire/ (a22bd95 and earlier), run by bench_revisions.py
    from comms.bus import CommModel
from envs import ThreatSearchEnv, rollout
from swarm import PAPER_TARGET, SearchParams, World
from swarm.policies import team_policy_kwargs

ONE_SCAN_EVENTS = "batch_scans" in inspect.signature(World).parameters
"""Whether this ``World`` takes ``batch_scans`` (an earlier revision's, run by bench_revisions.py, may not)."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    params = SearchParams()

    env = ThreatSearchEnv(params=params, target=PAPER_TARGET)
    ratios: dict[bool, list[float]] = {True: [], False: []}
    ms: dict[str, list[float]] = {"env": [], "env_per_scan": [], "world": [], "world_per_scan": []}
    model_ratios: list[float] = []
    same = 0
    for _ in range(args.rounds):
        t_env = {True: 0.0, False: 0.0}
        t_world = t_world_per_scan = 0.0
        for seed in range(args.seeds):
            start = time.perf_counter()
            direct = World(params, seed=seed, target=PAPER_TARGET, record=False).run()
            t_world += time.perf_counter() - start
            if ONE_SCAN_EVENTS:
                start = time.perf_counter()
                per_scan = World(params, seed=seed, target=PAPER_TARGET, record=False, batch_scans=False).run()
                t_world_per_scan += time.perf_counter() - start
                same += (per_scan.search_time, per_scan.declared_cell) == (direct.search_time, direct.declared_cell)
            for whole_phases in (True, False):
                start = time.perf_counter()
                through_env = rollout(env, seed=seed, whole_phases=whole_phases)
                t_env[whole_phases] += time.perf_counter() - start
                outcome = (through_env.search_time, through_env.declared_cell)
                same += outcome == (direct.search_time, direct.declared_cell)
        for whole_phases in (True, False):
            ratios[whole_phases].append(t_env[whole_phases] / t_world)
        ms["env"].append(1e3 * t_env[True] / args.seeds)
        ms["env_per_scan"].append(1e3 * t_env[False] / args.seeds)
        ms["world"].append(1e3 * t_world / args.seeds)
        if ONE_SCAN_EVENTS:
            ms["world_per_scan"].append(1e3 * t_world_per_scan / args.seeds)
            model_ratios.append(t_world_per_scan / t_world)

    swarm = {}
    for n in (4, 8):
        env = ThreatSearchEnv(n_drones=n, params=params, comm=CommModel(), intents=True, target=PAPER_TARGET)
        start = time.perf_counter()
        for seed in range(max(args.seeds // 2, 2)):
            rollout(env, seed=seed, **team_policy_kwargs(params))
        swarm[f"episodes_per_second_{n}_drones"] = max(args.seeds // 2, 2) / (time.perf_counter() - start)
    for n in (1, 4):
        team = n > 1
        env = ThreatSearchEnv(
            n_drones=n, params=params, comm=CommModel() if team else None, intents=team, target=PAPER_TARGET
        )
        steps, start = 0, time.perf_counter()
        for seed in range(max(args.seeds // 2, 2)):
            rollout(env, seed=seed, whole_phases=False, **(team_policy_kwargs(params) if team else {}))
            steps += env.num_cycles
        swarm[f"env_steps_per_second_{n}_drone{'s' if team else ''}"] = steps / (time.perf_counter() - start)

    out = {
        "benchmark": "env",
        "seeds": args.seeds,
        "rounds": args.rounds,
        "env_over_world": statistics.median(ratios[True]),
        "env_over_world_rounds": ratios[True],
        "env_per_scan_over_world": statistics.median(ratios[False]),
        "env_per_scan_over_world_rounds": ratios[False],
        "world_per_scan_over_world": statistics.median(model_ratios) if model_ratios else None,
        "same_missions": f"{same}/{(3 if ONE_SCAN_EVENTS else 2) * args.rounds * args.seeds}",
        **{f"{name}_ms_per_episode": statistics.median(values) for name, values in ms.items() if values},
        **swarm,
    }
    if args.json:
        print(json.dumps(out))
        return
    print(
        f"one drone, median of {args.rounds} rounds of {args.seeds} missions: "
        f"World {out['world_ms_per_episode']:.1f} ms per mission; "
        f"env with whole phases {out['env_ms_per_episode']:.1f} ms ({out['env_over_world']:.2f}x), "
        f"scan by scan {out['env_per_scan_ms_per_episode']:.1f} ms ({out['env_per_scan_over_world']:.2f}x), of "
        f"which the model's own one scan an event {out.get('world_per_scan_ms_per_episode', math.nan):.1f} ms "
        f"({out['world_per_scan_over_world'] or math.nan:.2f}x); "
        f"same missions {out['same_missions']}"
    )
    for key, value in swarm.items():
        print(f"{key}: {value:.2f}")


if __name__ == "__main__":
    main()
