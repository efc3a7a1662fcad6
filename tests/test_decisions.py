"""The AEC env that asks only the drones that decide (envs/decisions.py): PettingZoo's own test on every option,
the share of agent-steps that are choices, and the parallel env's mission for the same choices."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from pettingzoo.test import api_test

from comms.wire.bus import CommModel
from envs.decisions import DecisionEnv, choice_share
from envs.learning import ACTIONS, OBSERVATIONS
from envs.threat_search import ThreatSearchEnv
from swarm.params import SearchParams

SMALL = SearchParams(b=30, a=3.0, t_max=200.0)
LEARNER = {"observation": "flat", "actions": "candidates", "view_radius": 5, "reward": "time"}


# PettingZoo's AEC test advises Box or Discrete actions (a warning): the absolute actions are MultiDiscrete
@pytest.mark.filterwarnings("ignore:Action space for each agent probably should be:UserWarning")
@pytest.mark.parametrize("drones", [1, 3])
@pytest.mark.parametrize("actions", ACTIONS)
@pytest.mark.parametrize("observation", OBSERVATIONS)
def test_pettingzoos_aec_test_passes_on_every_option(observation: str, actions: str, drones: int) -> None:
    env = DecisionEnv(
        n_drones=drones, params=SMALL, comm=CommModel(), observation=observation, actions=actions, view_radius=4
    )
    api_test(env, num_cycles=100)


def parallel_choice_share(env: ThreatSearchEnv, episodes: int, seed: int = 0) -> float:
    """The share of the parallel env's agent-steps that are choices (its drones ready), random masked actions."""
    choices = steps = 0
    for episode in range(episodes):
        _, infos = env.reset(seed=seed + episode)
        while env.agents:
            steps += len(env.agents)
            choices += sum(bool(infos[agent]["ready"]) for agent in env.agents)
            actions = {}
            for agent in env.agents:
                space = env.action_space(agent)
                space.seed(seed + steps)
                actions[agent] = space.sample(infos[agent]["action_mask"])
            _, _, _, _, infos = env.step(actions)
    return choices / steps


@pytest.mark.slow  # 20 missions of 4 drones: about 2.5 s
def test_at_least_nine_agent_steps_in_ten_are_choices_with_four_drones() -> None:
    decisions = choice_share(DecisionEnv(n_drones=4, params=SMALL, comm=CommModel(), **LEARNER), episodes=10)
    parallel = parallel_choice_share(ThreatSearchEnv(4, SMALL, comm=CommModel(), **LEARNER), episodes=10)
    print(
        f"choices among the agent-steps, 4 drones, 10 missions: AEC decisions {decisions:.3f}, parallel {parallel:.3f}"
    )
    assert decisions >= 0.9 > 0.5 > parallel


def _choose(agent: str, observation: Any, mask: np.ndarray) -> int:
    """A deterministic choice of a ready drone's (the highest allowed index below a hash of its observation)."""
    allowed = np.flatnonzero(mask)
    return int(allowed[int(np.asarray(observation).sum() * 1000 + len(agent)) % len(allowed)])


def test_the_same_choices_make_the_parallel_envs_mission() -> None:
    seed = 4
    parallel = ThreatSearchEnv(3, SMALL, comm=CommModel(), **LEARNER)
    observations, infos = parallel.reset(seed=seed)
    while parallel.agents:
        actions = {
            agent: _choose(agent, observations[agent], infos[agent]["action_mask"]) if infos[agent]["ready"] else 0
            for agent in parallel.agents
        }
        observations, _, _, _, infos = parallel.step(actions)
    expected = parallel.result()

    env = DecisionEnv(n_drones=3, params=SMALL, comm=CommModel(), **LEARNER)
    env.reset(seed=seed)
    for agent in env.agent_iter():
        observation, _, terminated, truncated, info = env.last()
        env.step(None if terminated or truncated else _choose(agent, observation, info["action_mask"]))
    result = env.parallel.result()
    assert (result.search_time, result.declared_cell, result.correct) == (
        expected.search_time,
        expected.declared_cell,
        expected.correct,
    )


def test_a_drones_reward_is_the_sum_since_its_last_choice() -> None:
    env = DecisionEnv(n_drones=3, params=SMALL, comm=CommModel(), **LEARNER)
    env.reset(seed=1)
    total: dict[str, float] = dict.fromkeys(env.possible_agents, 0.0)
    seen: dict[str, float] = dict.fromkeys(env.possible_agents, 0.0)
    for agent in env.agent_iter():
        observation, reward, terminated, truncated, info = env.last()
        seen[agent] += reward
        for other, r in env.rewards.items():
            total[other] += r
        env.step(None if terminated or truncated else _choose(agent, observation, info["action_mask"]))
    # every reward the env gave reached its drone through last(): none lost, none counted twice
    assert np.allclose([seen[a] for a in env.possible_agents], [total[a] for a in env.possible_agents])
    assert any(value != 0 for value in seen.values())
