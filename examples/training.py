"""What the two PPO examples share: the sea and the env's options, PPO's settings, the command line, the
learning curve, and the held-out evaluation beside the baselines.

Episodes are read from the ``episode`` entry Stable-Baselines3's monitors put in an info at an episode's end.
With ``reward="time"`` an episode's return ``r`` is ``1[found] - T / t_max``, so the curve recovers both the
the correct rate and the search time (a failure's counted as ``t_max``, as :mod:`envs.evaluation` does).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import set_random_seed

from comms.wire.bus import CommModel
from envs import ThreatSearchEnv
from envs.evaluation import BASELINES, Act, baseline_results, comparison, learned_results
from swarm.params import SearchParams

PARAMS = SearchParams(b=30, a=3.0, t_max=200.0)
"""The sea both examples train and evaluate on: small enough to learn on 2 cores, with a budget tight enough
that random intermittent search fails one mission in five."""
OPTIONS: dict[str, Any] = {"observation": "flat", "actions": "candidates", "reward": "time", "view_radius": 5}
"""The env's learner options both examples use (:mod:`envs.learning`)."""
EVAL_SEEDS_FROM = 1_000_000
"""Held-out missions are seeds from here on; training episodes draw theirs from the vector env's seed."""


def arguments(description: str | None, timesteps: int, eval_seeds: int, envs: int, out: str) -> argparse.Namespace:
    """The command line both examples take, with their defaults; counts below 1 exit with a usage error."""
    parser = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=timesteps, help="PPO steps, summed over drones (%(default)s)")
    parser.add_argument("--eval-seeds", type=int, default=eval_seeds, help="held-out missions (%(default)s)")
    parser.add_argument("--envs", type=int, default=envs, help="missions stepped together (%(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of training (%(default)s)")
    parser.add_argument("--out", type=Path, default=Path(out), help="output directory (%(default)s)")
    parser.add_argument("--json", action="store_true", help="print the evaluation as JSON")
    args = parser.parse_args()
    for name in ("timesteps", "eval_seeds", "envs"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    return args


PPO_SETTINGS: dict[str, Any] = {
    "n_steps": 1024,
    "batch_size": 1024,
    "n_epochs": 10,
    "gamma": 0.995,
    "learning_rate": 3e-4,
    "ent_coef": 0.005,
    "policy_kwargs": {"net_arch": [128, 128]},
    "verbose": 0,
}
"""PPO's settings in both examples. Rollouts of 1024 steps per env and minibatches of 1024: search times are
heavy-tailed, and with SB3's defaults (2048 steps over 64-sample minibatches), or 256-step rollouts, one
drone's deterministic policy stayed at random intermittent search's level after 200-300k steps."""


def set_threads() -> None:
    """One torch thread per core, at most 2: the env steps on the same cores, and small MLPs gain
    nothing from more."""
    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))


class LearningCurve(BaseCallback):
    """Records ``(timestep, return)`` at the end of every training episode."""

    def __init__(self) -> None:
        super().__init__()
        self.points: list[tuple[int, float]] = []

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", ()):
            episode = info.get("episode")
            if episode is not None:
                self.points.append((self.num_timesteps, float(episode["r"])))
        return True


def policy_act(model: BaseAlgorithm, deterministic: bool) -> Act:
    """The trained policy as :mod:`envs.evaluation` runs it: the ready drones' observations in one batch,
    each drone's most probable action (``deterministic``) or one drawn from the policy (torch's generator,
    which :func:`evaluate` seeds)."""

    def act(observations: Mapping[str, Any], infos: Mapping[str, Any]) -> dict[str, Any]:
        agents = list(observations)
        if not agents:
            return {}
        actions, _ = model.predict(np.stack([observations[a] for a in agents]), deterministic=deterministic)
        return {a: int(k) for a, k in zip(agents, actions)}

    return act


def evaluate(
    model: BaseAlgorithm,
    curve: LearningCurve,
    env: ThreatSearchEnv,
    args: argparse.Namespace,
    started: float,
    title: str,
    comm: CommModel | None = None,
    intents: bool = False,
) -> dict[str, Any]:
    """Save the trained ``model``, run it in ``env`` on the held-out missions beside :data:`BASELINES` (a team
    of ``env.n_drones`` with the same links) — its most probable actions (``learned``) and, seeded, actions
    drawn from it as in training (``stochastic``, a comparison of its own) — and write
    ``OUT/learning_curve.png``, ``OUT/evaluation.json`` and ``OUT/policy.zip``; the report also goes to stdout
    (JSON with ``--json``, else one line a policy)."""
    training_seconds = time.perf_counter() - started
    args.out.mkdir(parents=True, exist_ok=True)
    model.save(args.out / "policy.zip")
    seeds = range(EVAL_SEEDS_FROM, EVAL_SEEDS_FROM + args.eval_seeds)
    learned = learned_results(env, policy_act(model, deterministic=True), seeds)
    set_random_seed(args.seed)  # torch's generator, which the sampled actions draw from
    sampled = learned_results(env, policy_act(model, deterministic=False), seeds)
    baselines = {
        name: baseline_results(PARAMS, seeds, name, n_drones=env.n_drones, comm=comm, intents=intents)
        for name in BASELINES
    }
    report = comparison(learned, baselines, PARAMS.t_max) | {
        "stochastic": comparison(sampled, baselines, PARAMS.t_max),
        "drones": env.n_drones,
        "timesteps": args.timesteps,
        "training_seconds": training_seconds,
        "total_seconds": time.perf_counter() - started,
        "params": {"b": PARAMS.b, "a": PARAMS.a, "t_max": PARAMS.t_max},
        "options": OPTIONS,
        "ppo": {k: v for k, v in PPO_SETTINGS.items() if k != "verbose"},
        "eval_seeds": [seeds.start, seeds.stop],
    }
    plot_curve(curve, report, args.out / "learning_curve.png", title)
    (args.out / "evaluation.json").write_text(json.dumps(report, indent=2) + "\n")
    if args.json:
        print(json.dumps(report, indent=2))
        return report
    for name in ("learned", "stochastic", *BASELINES):
        row = report["stochastic"]["learned"] if name == "stochastic" else report[name]
        print(f"{name:12s} correct {row['correct_rate']:.3f}  mean search time {row['mean_search_time']:.1f}")
    return report


def plot_curve(curve: LearningCurve, report: dict[str, Any], path: Path, title: str, window: int = 100) -> None:
    """Success rate and mean search time over a moving window of training episodes, with the held-out
    evaluation of the learned policy and of the baselines as horizontal lines."""
    t_max = float(report["params"]["t_max"])
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    if curve.points:
        steps = np.array([s for s, _ in curve.points], dtype=float)
        returns = np.array([r for _, r in curve.points])
        found = returns > 0
        times = np.where(found, (1.0 - returns) * t_max, t_max)
        w = min(window, len(returns))
        kernel = np.ones(w) / w
        x = steps[w - 1 :]
        top.plot(x, np.convolve(found, kernel, mode="valid"), color="black", label=f"training ({w}-episode mean)")
        bottom.plot(x, np.convolve(times, kernel, mode="valid"), color="black")
    colours = {"learned": "tab:blue", "stochastic": "tab:purple", "intermittent": "tab:green", "random": "tab:red"}
    labels = {
        "learned": "learned, deterministic (held-out)",
        "stochastic": "learned, sampled (held-out)",
        "intermittent": "paper's strategy",
        "random": "random intermittent",
    }
    for name, colour in colours.items():
        row = report["stochastic"]["learned"] if name == "stochastic" else report[name]
        top.axhline(row["correct_rate"], color=colour, linestyle="--", label=labels[name])
        bottom.axhline(row["mean_search_time"], color=colour, linestyle="--")
    top.set_ylabel("correct rate")
    top.legend(loc="lower right", fontsize=8)
    bottom.set_ylabel(f"mean search time (failures at t_max = {t_max:g})")
    bottom.set_xlabel("training steps")
    top.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
