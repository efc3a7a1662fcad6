"""Train one drone with Stable-Baselines3's PPO, then evaluate it on held-out missions.

The drone searches a small sea (``b = 30``, ``a = 3``, ``t_max = 200``) through the learner's options of the
Gymnasium env: the flat observation (an egocentric crop of radius 5 and the features), the candidate-choice
actions (scan, go to the most likely cell, or fly to one of the paper's 16 random jumps) and the time reward
(an episode's return is ``1[target found] - T / t_max``). After training, the deterministic policy runs on
held-out mission seeds beside random intermittent search and the paper's strategy on the same missions
(:mod:`envs.evaluation`). Needs the extra ``rl`` (``pip install '.[rl]'``).

    python examples/train_ppo.py --json                 # the default budget: about 9 minutes on 2 cores
    python examples/train_ppo.py --timesteps 300 --eval-seeds 5 --out /tmp/ppo   # a smoke run

Writes ``OUT/learning_curve.png``, ``OUT/evaluation.json`` and ``OUT/policy.zip``.
"""

from __future__ import annotations

import sys
import time

try:
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from training import OPTIONS, PARAMS, PPO_SETTINGS, LearningCurve, arguments, evaluate, set_threads
except ImportError as missing:
    sys.exit(f"this example needs the extra 'rl' ({missing.name} is missing): pip install '.[rl]'")

from envs import ThreatSearchEnv, ThreatSearchGymEnv


def main() -> None:
    args = arguments(__doc__, timesteps=600_000, eval_seeds=100, envs=8, out="ppo_single")
    set_threads()
    started = time.perf_counter()
    vec = make_vec_env(lambda: ThreatSearchGymEnv(params=PARAMS, **OPTIONS), n_envs=args.envs, seed=args.seed)
    model = PPO("MlpPolicy", vec, seed=args.seed, **PPO_SETTINGS)
    curve = LearningCurve()
    model.learn(total_timesteps=args.timesteps, callback=curve)
    evaluate(model, curve, ThreatSearchEnv(1, PARAMS, **OPTIONS), args, started, "PPO, one drone (b = 30)")


if __name__ == "__main__":
    main()
