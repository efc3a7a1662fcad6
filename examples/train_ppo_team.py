"""Train a team of 4 drones with one shared PPO policy (Stable-Baselines3 + SuperSuit), then evaluate it.

Four drones fuse their scans over ideal links (the ``fusion`` mode of ``swarm-search scaling``) in a small sea
(``b = 30``, ``a = 3``, ``t_max = 200``), through the learner's options of the PettingZoo env: the flat
observation, the candidate-choice actions and the time reward (every drone's return is ``1[target found] -
T / t_max``). SuperSuit turns the ParallelEnv into a vector env of one entry per drone, so the drones share
the policy's parameters; a busy drone's action is ignored by the env (its mask allows only the no-op). The
deterministic policy then runs on held-out missions beside the same team running random intermittent search
and the project's team strategy (the paper's, with fused maps) on the same missions. Needs the extra ``rl``.

    python examples/train_ppo_team.py --json            # the default budget: about 10 minutes on 2 cores
    python examples/train_ppo_team.py --timesteps 300 --eval-seeds 5 --out /tmp/ppo_team   # a smoke run

Writes ``OUT/learning_curve.png``, ``OUT/evaluation.json`` and ``OUT/policy.zip``.
"""

from __future__ import annotations

import sys
import time

try:
    import supersuit as ss
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecMonitor
    from training import OPTIONS, PARAMS, PPO_SETTINGS, LearningCurve, arguments, evaluate, set_threads
except ImportError as missing:
    sys.exit(f"this example needs the extra 'rl' ({missing.name} is missing): pip install '.[rl]'")

from envs import ThreatSearchEnv
from envs.cli.experiments import MODES

DRONES = 4
COMM, INTENTS = MODES["fusion"]


def make_env() -> ThreatSearchEnv:
    return ThreatSearchEnv(DRONES, PARAMS, comm=COMM, intents=INTENTS, **OPTIONS)


def main() -> None:
    args = arguments(__doc__, timesteps=600_000, eval_seeds=100, envs=4, out="ppo_team")
    set_threads()
    started = time.perf_counter()
    env = ss.flatten_v0(ss.pad_observations_v0(make_env()))
    vec = ss.concat_vec_envs_v1(
        ss.pettingzoo_env_to_vec_env_v1(env), args.envs, num_cpus=0, base_class="stable_baselines3"
    )
    # SuperSuit's SB3 wrapper forwards seed() to a vector env that no longer has one (SuperSuit 3.11, SB3
    # 2.x): the missions are seeded through the concatenated env itself, and torch through SB3's helper.
    vec.venv.reset(seed=args.seed)
    set_random_seed(args.seed)
    vec = VecMonitor(vec)
    model = PPO("MlpPolicy", vec, **PPO_SETTINGS)
    curve = LearningCurve()
    model.learn(total_timesteps=args.timesteps, callback=curve)
    vec.close()
    title = f"PPO, {DRONES} drones sharing one policy (b = 30)"
    evaluate(model, curve, make_env(), args, started, title, comm=COMM, intents=INTENTS)


if __name__ == "__main__":
    main()
