"""A 4-drone mission with evidence fusion and shared intents, written as an animated GIF.

python examples/swarm_mission.py --out swarm_mission.gif --seed 2
"""

from __future__ import annotations

import argparse

from PIL import Image

from comms.wire.bus import CommModel
from envs import ThreatSearchEnv, make_policies
from swarm import PAPER_TARGET, SearchParams


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=2)
    parser.add_argument("--drones", type=int, default=4)
    parser.add_argument("--out", default="swarm_mission.gif")
    parser.add_argument("--every", type=int, default=4, help="keep one frame every this many steps")
    parser.add_argument("--max-steps", type=int, default=20_000)
    args = parser.parse_args()

    env = ThreatSearchEnv(
        n_drones=args.drones,
        params=SearchParams(),
        comm=CommModel(radius=40.0, loss=0.1),
        intents=True,
        target=PAPER_TARGET,
        render_mode="rgb_array",
    )
    observations, infos = env.reset(seed=args.seed)
    policies = make_policies(env)
    frames = [env.render()]
    steps = 0
    while env.agents and steps < args.max_steps:
        actions = {a: policies[a].act(observations[a], infos[a]) for a in env.agents if infos[a]["ready"]}
        observations, _, _, _, infos = env.step(actions)
        steps += 1
        if steps % args.every == 0:
            frames.append(env.render())
    frames.append(env.render())
    result = env.result()
    print(
        f"{args.drones} drones: declared {result.declared_cell} at t = {result.search_time:.1f} "
        f"by drone_{result.declared_by}, {steps} steps"
    )
    images = [Image.fromarray(frame) for frame in frames]
    images[0].save(args.out, save_all=True, append_images=images[1:], duration=80, loop=0)
    print(f"{len(images)} frames: {args.out}")


if __name__ == "__main__":
    main()
