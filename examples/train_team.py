"""Train a team of 4 fused drones with one shared policy: cloned from the scripted team, then torchrl's MAPPO.

The team of ``examples/train_ppo_team.py`` (4 drones fusing their scans over ideal links, with intents, in a
small sea: ``b = 30``, ``a = 3``, ``t_max = 200``; the flat observation, the candidate-choice actions and the time
reward, every drone's return ``1[target found] - T / t_max``), trained with torchrl instead of SB3 + SuperSuit:

- **Masks.** torchrl's ``PettingZooWrapper`` reads the env's ``action_mask``, and the actor is a
  ``MaskedCategorical``: a busy drone's mask allows only its no-op, so its step has probability 1, log-probability 0
  and no gradient in the policy's loss. The learner's choices are the ready drones' only (in SB3 + SuperSuit the
  no-ops are trained on as choices: about three agent-steps in four with 4 drones).
- **Parameter sharing.** One actor and one critic for all drones (``MultiAgentMLP(share_params=True)``); the
  critic is centralised (it sees every drone's observation: MAPPO), the actor each drone's own.
- **Warm start by behaviour cloning.** From scratch, 160 000 env steps of MAPPO left the deterministic policy
  slower than random intermittent search (52.1 against 32.3 on the held-out missions). So the shared actor is
  first cloned from a teacher, and **the teacher is the scripted team strategy**: :func:`teacher` is the paper's
  rule in the candidate actions (a diffusion phase after a flight, then the suspect if a cell reaches ``ζ``, else
  action 3, the best candidate by expected gain), every drone of the team running it with fused maps and intents
  on ``--bc-missions`` missions (seeds from 0: neither the held-out nor the validation ones). The actor learns the
  ready drones' choices only (a cross-entropy under the mask) for ``--bc-epochs`` epochs. Cloning a scripted
  expert is the usual warm start of policy-gradient learning (the policy starts where the expert is and PPO
  only has to improve on it); the price is that the result is first of all an imitation of the team strategy,
  and what MAPPO adds is measured, not assumed. The teacher is not the evaluation's team strategy exactly: the
  candidate actions have neither its global candidates nor a flight to a suspect (action 2 is a surface move).
- **Fine-tuning.** MAPPO then starts from the cloned actor: its first ``--critic-warmup`` iterations train the
  critic alone (so that the first policy updates follow advantages of a critic that has seen the cloned policy's
  returns, not a random one's; no run without it was made), then both, the actor with a learning rate ten times
  smaller than the critic's (``--actor-lr``).

The options were chosen on validation missions (seeds from 500 000: ``--eval-from 500000``), never on the
held-out ones. On 300 validation missions the cloned policy alone took 21.4 (the team strategy 19.9, the teacher
20.3, random search 30.8); fine-tuned with the actor's learning rate 3e-5 it took 21.3, 20.6, 20.3 and 20.4 after
20 000, 40 000, 60 000 and 80 000 env steps, and with 3e-4 20.4, 20.1, 20.6 and 20.8 (its sampled returns falling
after 40 000 steps): MAPPO makes up what cloning lost of the teacher, and no more. The default is 3e-5 for
60 000 steps.

Why torchrl: it is PyTorch's own library for RL, its PettingZoo wrapper takes every option of the env
(``tests/test_torchrl.py``) and honours masks, and its MAPPO pieces (multi-agent MLPs, masked distributions, the
clipped PPO loss with GAE) need no code of ours. The deterministic policy (the most probable allowed action) then
runs on held-out missions (seeds from 10⁶) beside the same team running random intermittent search and the
project's team strategy (the paper's, with fused maps and intents) on the same missions (``envs/evaluation.py``).
Everything is seeded (``--seed``, the missions' seeds): a rerun gives the same numbers.

    python examples/train_team.py --json                      # the default budget
    python examples/train_team.py --frames 2000 --eval-seeds 5 --out /tmp/team   # a smoke run
    python examples/train_team.py --frames 0 --eval-from 500000 --json           # the clone alone, validation

Writes ``OUT/learning_curve.png``, ``OUT/learning_curve.json``, ``OUT/evaluation.json`` and ``OUT/policy.pt``;
with ``--json`` the last line of stdout is the evaluation as one JSON object (``trained_mean``, ``random_mean``,
``scripted_mean``, ``paired_vs_random_ci95``, ``paired_vs_scripted_ci95``, ``cloning``, ...).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

try:
    import torch
    from tensordict.nn import TensorDictModule
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.envs import RewardSum, TransformedEnv
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.modules import MaskedCategorical, MultiAgentMLP, ProbabilisticActor
    from torchrl.objectives import ClipPPOLoss, ValueEstimators
except ImportError as missing:
    sys.exit(f"this example needs the extra 'rl' ({missing.name} is missing): pip install '.[rl]'")

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from envs import ThreatSearchEnv
from envs.cli.experiments import MODES
from envs.evaluation import baseline_results, comparison, learned_results
from envs.learning import CANDIDATE_FEATURES, FEATURES, scripted_choice
from swarm.params import SearchParams

PARAMS = SearchParams(b=30, a=3.0, t_max=200.0)
"""The sea of the PPO examples (``examples/training.py``)."""
OPTIONS: dict[str, Any] = {"observation": "flat", "actions": "candidates", "reward": "time", "view_radius": 5}
DRONES = 4
COMM, INTENTS = MODES["fusion+intent"]
EVAL_SEEDS_FROM = 1_000_000
"""The held-out missions' first seed (the final evaluation's)."""
VALIDATION_SEEDS_FROM = 500_000
"""The missions the options were chosen on (``--eval-from 500000``): neither the held-out ones nor the cloned ones."""
BC_SEEDS_FROM = 0
"""The scripted missions the actor is cloned from: seeds ``0 .. --bc-missions - 1``."""
GROUP = "drone"
"""torchrl's group of the drones (the agents' names before their number)."""


def make_env() -> ThreatSearchEnv:
    return ThreatSearchEnv(DRONES, PARAMS, comm=COMM, intents=INTENTS, **OPTIONS)


def arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=60_000, help="env steps of MAPPO, 0 for none (%(default)s)")
    parser.add_argument("--frames-per-batch", type=int, default=4000, help="env steps a PPO iteration (%(default)s)")
    parser.add_argument("--epochs", type=int, default=8, help="PPO epochs an iteration (%(default)s)")
    parser.add_argument("--minibatch", type=int, default=1000, help="env steps a minibatch (%(default)s)")
    parser.add_argument("--lr", type=float, default=3e-4, help="Adam's learning rate of the critic (%(default)s)")
    parser.add_argument("--actor-lr", type=float, default=3e-5, help="Adam's learning rate of the actor (%(default)s)")
    parser.add_argument(
        "--critic-warmup", type=int, default=5, help="first MAPPO iterations training the critic only (%(default)s)"
    )
    parser.add_argument(
        "--bc-missions", type=int, default=400, help="scripted missions to clone, 0 for none (%(default)s)"
    )
    parser.add_argument("--bc-epochs", type=int, default=30, help="epochs of behaviour cloning (%(default)s)")
    parser.add_argument(
        "--eval-from", type=int, default=EVAL_SEEDS_FROM, help="first held-out mission seed (%(default)s)"
    )
    parser.add_argument("--eval-seeds", type=int, default=100, help="held-out missions (%(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of training (%(default)s)")
    parser.add_argument("--out", type=Path, default=Path("team"), help="output directory (%(default)s)")
    parser.add_argument("--json", action="store_true", help="print the evaluation as JSON")
    args = parser.parse_args()
    for name in ("frames_per_batch", "epochs", "minibatch", "eval_seeds", "bc_epochs"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    for name in ("frames", "critic_warmup", "bc_missions"):
        if getattr(args, name) < 0:
            parser.error(f"--{name.replace('_', '-')} must be >= 0")
    for name in ("lr", "actor_lr"):
        if not getattr(args, name) > 0:
            parser.error(f"--{name.replace('_', '-')} must be > 0")
    return args


def wrapped(seed: int) -> TransformedEnv:
    with warnings.catch_warnings():
        # torchrl warns that its wrapper is tested with PettingZoo 1.24.3 only (tests/test_torchrl.py tries 1.28)
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested using version")
        env = PettingZooWrapper(make_env(), categorical_actions=True, seed=seed)
    return TransformedEnv(env, RewardSum(in_keys=[(GROUP, "reward")], out_keys=[(GROUP, "episode_reward")]))


def networks(env: TransformedEnv) -> tuple[ProbabilisticActor, TensorDictModule, torch.nn.Module]:
    """The shared actor (each drone's own observation, a masked categorical) and the centralised critic."""
    observation_size = env.observation_spec[GROUP, "observation"].shape[-1]
    actions = env.full_action_spec[GROUP, "action"].space.n
    shared = {"n_agents": DRONES, "share_params": True, "depth": 2, "num_cells": 128, "activation_class": torch.nn.Tanh}
    logits = MultiAgentMLP(n_agent_inputs=observation_size, n_agent_outputs=actions, centralised=False, **shared)
    actor = ProbabilisticActor(
        TensorDictModule(logits, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "logits")]),
        in_keys={"logits": (GROUP, "logits"), "mask": (GROUP, "action_mask")},
        out_keys=[(GROUP, "action")],
        distribution_class=MaskedCategorical,
        return_log_prob=True,
        log_prob_key=(GROUP, "sample_log_prob"),
    )
    value = MultiAgentMLP(n_agent_inputs=observation_size, n_agent_outputs=1, centralised=True, **shared)
    critic = TensorDictModule(value, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "state_value")])
    return actor, critic, logits


def teacher(observation: np.ndarray, mask: np.ndarray) -> int:
    """The scripted team strategy's choice in the candidate actions, read from a ready drone's flat observation
    (:func:`envs.learning.scripted_choice`, the paper's rule, which is ``World``'s mission draw for draw). Unlike
    the team strategy of the evaluation it has no global candidates and moves to a suspect on the surface rather
    than flying (neither is a candidate action)."""
    return scripted_choice(observation[-_FEATURE_SIZE:], PARAMS.zeta, mask[3:])


_FEATURE_SIZE = len(FEATURES) + len(CANDIDATE_FEATURES) * PARAMS.A
"""The features at the end of the flat observation (:data:`envs.learning.FEATURES`, then each candidate's)."""


def demonstrations(missions: int) -> dict[str, torch.Tensor]:
    """The scripted team (:func:`teacher` on every drone) on ``missions`` seeds from :data:`BC_SEEDS_FROM`: per
    step where a drone decides, every drone's observation and mask, the teacher's actions and who was ready."""
    env = make_env()
    agents = env.possible_agents
    rows: dict[str, list[np.ndarray]] = {"observation": [], "mask": [], "action": [], "ready": []}
    for seed in range(BC_SEEDS_FROM, BC_SEEDS_FROM + missions):
        observations, infos = env.reset(seed=seed)
        while env.agents:
            masks = np.stack([np.asarray(infos[a]["action_mask"], dtype=bool) for a in agents])
            ready = np.array([bool(infos[a]["ready"]) for a in agents])
            actions = {a: teacher(observations[a], masks[i]) for i, a in enumerate(agents) if ready[i]}
            rows["observation"].append(np.stack([observations[a] for a in agents]))
            rows["mask"].append(masks)
            rows["action"].append(np.array([actions.get(a, 0) for a in agents]))
            rows["ready"].append(ready)
            observations, _, _, _, infos = env.step(actions)
    return {key: torch.as_tensor(np.stack(value)) for key, value in rows.items()}


def cloning_loss(logits: torch.nn.Module, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    """Cross-entropy of the teacher's actions under the masked policy, over the ready drones' decisions only."""
    scores = logits(batch["observation"].float()).masked_fill(~batch["mask"], -1e9)
    nll = torch.nn.functional.cross_entropy(scores.flatten(0, 1), batch["action"].flatten(), reduction="none")
    ready = batch["ready"].flatten().float()
    return (nll * ready).sum() / ready.sum().clamp(min=1.0)


def clone(logits: torch.nn.Module, data: dict[str, torch.Tensor], epochs: int, lr: float) -> dict[str, float]:
    """Behaviour cloning: Adam on :func:`cloning_loss` over ``data`` (minibatches of 256 steps); the final loss
    and the share of the ready drones' decisions whose most probable allowed action is the teacher's."""
    optimiser = torch.optim.Adam(logits.parameters(), lr=lr)
    steps = data["action"].shape[0]
    for _ in range(epochs):
        for chunk in torch.randperm(steps).split(256):
            loss = cloning_loss(logits, {key: value[chunk] for key, value in data.items()})
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    with torch.no_grad():
        scores = logits(data["observation"].float()).masked_fill(~data["mask"], -1e9)
        agree = (scores.argmax(-1) == data["action"])[data["ready"]].float().mean()
        final = cloning_loss(logits, data)
    return {"decisions": float(data["ready"].sum()), "loss": float(final), "agreement": float(agree)}


def train(args: argparse.Namespace) -> tuple[torch.nn.Module, list[dict[str, float]], dict[str, float]]:
    """Behaviour cloning from ``args.bc_missions`` scripted missions, then MAPPO for ``args.frames`` env steps;
    the actor's network, the learning curve (per iteration: frames, missions ended, their mean return, correct
    rate and search time) and the cloning's summary."""
    torch.manual_seed(args.seed)
    env = wrapped(args.seed)
    actor, critic, logits = networks(env)
    cloned: dict[str, float] = {"missions": float(args.bc_missions)}
    demos = demonstrations(args.bc_missions) if args.bc_missions else None
    if demos is not None:
        cloned |= clone(logits, demos, args.bc_epochs, lr=1e-3)
    curve: list[dict[str, float]] = []
    if not args.frames:
        return logits, curve, cloned
    collector = Collector(
        env,
        actor,
        frames_per_batch=args.frames_per_batch,
        total_frames=args.frames,
        device="cpu",
        auto_register_policy_transforms=False,
    )
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(args.frames_per_batch), sampler=SamplerWithoutReplacement(), batch_size=args.minibatch
    )
    loss = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=0.2, entropy_coeff=0.005)
    loss.set_keys(
        reward=(GROUP, "reward"),
        action=(GROUP, "action"),
        sample_log_prob=(GROUP, "sample_log_prob"),
        value=(GROUP, "state_value"),
        done=(GROUP, "done"),
        terminated=(GROUP, "terminated"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.995, lmbda=0.95)
    optimiser = torch.optim.Adam(
        [{"params": logits.parameters(), "lr": args.actor_lr}, {"params": critic.parameters(), "lr": args.lr}]
    )
    frames = 0
    for iteration, data in enumerate(collector):
        with torch.no_grad():
            loss.value_estimator(
                data, params=loss.critic_network_params, target_params=loss.target_critic_network_params
            )
        buffer.extend(data.reshape(-1))
        warming = iteration < args.critic_warmup  # the critic learns the cloned policy's values first
        for _ in range(args.epochs):
            for _ in range(max(1, args.frames_per_batch // args.minibatch)):
                terms = loss(buffer.sample())
                total = terms["loss_critic"]
                if not warming:
                    total = total + terms["loss_objective"] + terms["loss_entropy"]
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                optimiser.step()
                optimiser.zero_grad()
        collector.update_policy_weights_()
        frames += data.numel()
        ended = data["next", "done"].squeeze(-1)
        returns = data["next", GROUP, "episode_reward"][ended][..., 0, 0]
        point = {"frames": float(frames), "missions": float(ended.sum())}
        if returns.numel():
            found = (returns > 0).float()  # 1[found] - T/t_max: positive exactly when the target was found
            point.update(
                mean_return=float(returns.mean()),
                correct=float(found.mean()),
                mean_search_time=float(((found - returns) * PARAMS.t_max).mean()),
            )
        curve.append(point)
    collector.shutdown()
    return logits, curve, cloned


def deterministic(logits: torch.nn.Module) -> Callable[[Any, Any], dict[str, int]]:
    """``act`` of :func:`envs.evaluation.learned_results`: each ready drone's most probable allowed action (the
    shared network is applied to all drones' observations at once; a busy drone's row is not used)."""
    agents = [f"{GROUP}_{i}" for i in range(DRONES)]
    last: dict[str, np.ndarray] = {}

    def act(observations: Any, infos: Any) -> dict[str, int]:
        last.update({agent: np.asarray(observation) for agent, observation in observations.items()})
        rows = np.stack([last.get(agent, next(iter(last.values()))) for agent in agents])
        with torch.no_grad():
            scores = logits(torch.as_tensor(rows, dtype=torch.float32).unsqueeze(0))[0].numpy()
        out = {}
        for agent in observations:
            i = agents.index(agent)
            allowed = np.asarray(infos[agent]["action_mask"], dtype=bool)
            out[agent] = int(np.flatnonzero(allowed)[np.argmax(scores[i][allowed])])
        return out

    return act


def plot(curve: list[dict[str, float]], path: Path, baselines: dict[str, float]) -> None:
    points = [p for p in curve if "mean_search_time" in p]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot([p["frames"] for p in points], [p["mean_search_time"] for p in points], label="MAPPO fine-tuning (sampled)")
    for (name, value), color in zip(baselines.items(), ("C1", "C2", "C3")):
        ax.axhline(value, color=color, linestyle="--", linewidth=1, label=f"{name} (held-out)")
    ax.set_xlabel("env steps")
    ax.set_ylabel("mean search time (failures at t_max)")
    ax.set_title(f"cloned, then torchrl MAPPO: {DRONES} fused drones, one policy (b = {PARAMS.b})", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    args = arguments()
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # its INFO lines would go to stdout, before the JSON
    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
    started = time.perf_counter()
    logits, curve, cloned = train(args)
    trained_in = time.perf_counter() - started
    seeds = list(range(args.eval_from, args.eval_from + args.eval_seeds))
    learned = learned_results(make_env(), deterministic(logits), seeds)
    baselines = {
        name: baseline_results(PARAMS, seeds, policy, n_drones=DRONES, comm=COMM, intents=INTENTS)
        for name, policy in (("random", "random"), ("scripted", "intermittent"))
    }
    report = comparison(learned, baselines, PARAMS.t_max)
    out = {
        "example": "train_team",
        "library": "torchrl",
        "drones": DRONES,
        "frames": args.frames,
        "eval_seeds": args.eval_seeds,
        "eval_seeds_from": args.eval_from,
        "options": {k: v for k, v in vars(args).items() if k not in ("out", "json")},
        "cloning": cloned,
        "trained_mean": report["learned"]["mean_search_time"],
        "trained_correct_rate": report["learned"]["correct_rate"],
        "random_mean": report["random"]["mean_search_time"],
        "scripted_mean": report["scripted"]["mean_search_time"],
        "paired_vs_random": report["random"]["learned_minus_baseline_search_time"],
        "paired_vs_random_ci95": report["random"]["learned_minus_baseline_ci95"],
        "paired_vs_scripted": report["scripted"]["learned_minus_baseline_search_time"],
        "paired_vs_scripted_ci95": report["scripted"]["learned_minus_baseline_ci95"],
        "trained_over_scripted": report["learned"]["mean_search_time"] / report["scripted"]["mean_search_time"],
        "training_seconds": trained_in,
        "wall_seconds": time.perf_counter() - started,
        "comparison": report,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "evaluation.json").write_text(json.dumps(out, indent=1))
    (args.out / "learning_curve.json").write_text(json.dumps(curve))
    torch.save(logits.state_dict(), args.out / "policy.pt")
    held_out = {"cloned + MAPPO, deterministic": out["trained_mean"], "random": out["random_mean"]}
    plot(curve, args.out / "learning_curve.png", {**held_out, "scripted team": out["scripted_mean"]})
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"trained {out['trained_mean']:.1f}, random {out['random_mean']:.1f}, scripted {out['scripted_mean']:.1f}; "
            f"trained - random {out['paired_vs_random']:.1f} {out['paired_vs_random_ci95']}, "
            f"trained - scripted {out['paired_vs_scripted']:.1f} {out['paired_vs_scripted_ci95']} "
            f"({out['wall_seconds'] / 60:.1f} min)"
        )


if __name__ == "__main__":
    main()
