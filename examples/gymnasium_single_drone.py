"""The single-drone Gymnasium environment, driven by the paper's strategy.

python examples/gymnasium_single_drone.py --seed 5
"""

from __future__ import annotations

import argparse

import gymnasium

import envs  # noqa: F401  # registers swarm/ThreatSearch-v0
from envs import EnvPolicy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=5)
    args = parser.parse_args()

    env = gymnasium.make("swarm/ThreatSearch-v0")
    observation, info = env.reset(seed=args.seed)
    policy = EnvPolicy("intermittent", env.unwrapped.params, seed=args.seed)
    total, steps, terminated, truncated = 0.0, 0, False, False
    while not (terminated or truncated):
        observation, reward, terminated, truncated, info = env.step(policy.act(observation, info))
        total += reward
        steps += 1
    result = env.unwrapped.result()
    print(
        f"{steps} steps, return {total:.4f} bits/cell; declared {result.declared_cell} at t = {result.search_time:.1f}"
    )
    print(f"target {result.target}: {'correct' if result.correct else 'wrong or none'}")


if __name__ == "__main__":
    main()
