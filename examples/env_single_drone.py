"""The paper's strategy through the PettingZoo environment with one drone.

The environment draws the same random numbers as `swarm.World`, and the policy is seeded as
World seeds it, so this prints the same mission as `swarm-search run --seed SEED`.

    python examples/env_single_drone.py --seed 3
"""

from __future__ import annotations

import argparse

from envs import ThreatSearchEnv, rollout
from swarm import PAPER_TARGET, SearchParams, World


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args()

    params = SearchParams()
    env = ThreatSearchEnv(n_drones=1, params=params, target=PAPER_TARGET)
    through_env = rollout(env, seed=args.seed)
    direct = World(params, seed=args.seed, target=PAPER_TARGET, record=False).run()
    print(f"env:   declared {through_env.declared_cell} at t = {through_env.search_time:.1f}")
    print(f"World: declared {direct.declared_cell} at t = {direct.search_time:.1f}")
    print("identical" if through_env.search_time == direct.search_time else "different")


if __name__ == "__main__":
    main()
