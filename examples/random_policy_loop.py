"""The plain PettingZoo loop with random actions (what an RL trainer starts from).

python examples/random_policy_loop.py --drones 3 --steps 500
"""

from __future__ import annotations

import argparse

import numpy as np
import pettingzoo

import envs  # noqa: F401  # registers swarm/threat_search-v0
from swarm import SearchParams


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--drones", type=int, default=3)
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    env = pettingzoo.make("parallel", "swarm/threat_search-v0", n_drones=args.drones, params=SearchParams(b=50))
    _, infos = env.reset(seed=args.seed)
    rng = np.random.default_rng(args.seed)
    returns = dict.fromkeys(env.possible_agents, 0.0)
    for _ in range(args.steps):
        if not env.agents:
            break
        # scan three times out of four, otherwise fly to a random cell
        b = env.params.b
        actions = {agent: np.array([0 if rng.random() < 0.75 else 1, *rng.integers(b, size=2)]) for agent in env.agents}
        _, rewards, _, _, infos = env.step(actions)
        for agent, reward in rewards.items():
            returns[agent] += reward
    t = max(info["time"] for info in infos.values()) if infos else float("nan")
    print(f"simulated time {t:.1f}; entropy removed per drone (bits per cell):")
    for agent, total in returns.items():
        print(f"  {agent}: {total:.4f}")


if __name__ == "__main__":
    main()
