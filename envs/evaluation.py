"""Held-out evaluation of a learned policy beside the paper's strategy and random intermittent search.

The learned policy runs in the learner's env (any observation and action option of
:class:`~envs.threat_search.ThreatSearchEnv`); the baselines run in an env of the default options with the
same drones, links and mission seeds, so each seed is the same mission (target, starts, sensor streams) for
all three and the comparison is paired. A run succeeds when the target's own cell is declared by ``t_max``;
a failed run's search time counts as ``t_max``, so that the mean search time ranks policies that fail often
fairly (the return of ``reward="time"`` is ``1[found] - T / t_max``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from comms.wire.bus import CommModel
from envs.policies import rollout
from envs.threat_search import AgentInfo, AgentObservation, EnvAction, ThreatSearchEnv
from swarm.params import SearchParams
from swarm.policies import team_policy_kwargs
from swarm.stats import mean_ci, paired_difference_ci, wilson
from swarm.world import SearchResult

Act = Callable[[Mapping[str, AgentObservation], Mapping[str, AgentInfo]], Mapping[str, EnvAction]]
"""``act(observations, infos)``: actions for the ready drones (a learned policy's decision)."""

BASELINES = ("intermittent", "random")
"""The scripted policies a learned one is compared with: the paper's strategy and random intermittent search."""


def learned_results(env: ThreatSearchEnv, act: Act, seeds: Sequence[int]) -> list[SearchResult]:
    """One episode of ``act`` in ``env`` per mission seed."""
    results = []
    for seed in seeds:
        observations, infos = env.reset(seed=int(seed))
        while env.agents:
            ready = {agent for agent in env.agents if infos[agent]["ready"]}
            actions = act({a: observations[a] for a in ready}, {a: infos[a] for a in ready})
            observations, _, _, _, infos = env.step(actions)
        results.append(env.result())
    return results


def baseline_results(
    params: SearchParams,
    seeds: Sequence[int],
    policy: str,
    n_drones: int = 1,
    comm: CommModel | None = None,
    intents: bool = False,
) -> list[SearchResult]:
    """Policy ``policy`` of :data:`swarm.policies.POLICIES` on every drone, one mission per seed (a team's
    drones take :func:`swarm.policies.team_policy_kwargs`)."""
    env = ThreatSearchEnv(n_drones, params, comm=comm, intents=intents)
    kwargs = team_policy_kwargs(params, policy) if n_drones > 1 else {}
    return [rollout(env, seed=int(seed), policy=policy, **kwargs) for seed in seeds]


def summary(results: Sequence[SearchResult], t_max: float) -> dict[str, Any]:
    """Runs, the correct rate (the target's cell declared by ``t_max``) with its Wilson interval, and the mean
    search time (failures at ``t_max``) with its 95 % interval."""
    correct = [r.declared and r.correct for r in results]
    times = search_times(results, t_max)
    ci = mean_ci(times)
    return {
        "runs": len(results),
        "correct_rate": float(np.mean(correct)),
        "correct_ci95": list(wilson(int(sum(correct)), len(results))),
        "mean_search_time": ci.mean,
        "mean_search_time_ci95": [ci.low, ci.high],
        "median_search_time": float(np.median(times)),
    }


def search_times(results: Sequence[SearchResult], t_max: float) -> list[float]:
    """Per run, the search time, ``t_max`` for a run that did not find the target's cell."""
    return [r.search_time if r.declared and r.correct else t_max for r in results]


def comparison(
    learned: Sequence[SearchResult], baselines: Mapping[str, Sequence[SearchResult]], t_max: float
) -> dict[str, Any]:
    """The summaries of the learned policy and of each baseline, and per baseline the paired difference of
    search times (learned minus baseline) with its 95 % interval."""
    out: dict[str, Any] = {"learned": summary(learned, t_max)}
    mine = search_times(learned, t_max)
    for name, results in baselines.items():
        if [r.seed for r in results] != [r.seed for r in learned]:
            raise ValueError(f"baseline {name!r} ran other missions than the learned policy")
        diff = paired_difference_ci(mine, search_times(results, t_max))
        out[name] = summary(results, t_max) | {
            "learned_minus_baseline_search_time": diff.mean,
            "learned_minus_baseline_ci95": [diff.low, diff.high],
        }
    return out
