"""The team's mission as PettingZoo's AEC API, asking only the drones that decide: every step a learner sees is a
choice.

In :class:`~envs.threat_search.ThreatSearchEnv` (the parallel API) every live drone acts at every step, and a busy
drone's action (mid-flight, mid-phase) is a masked no-op the env ignores: with 4 drones about three agent-steps in
four are such no-ops, which a learner that trains on every agent-step takes for choices. :class:`DecisionEnv` is
the same mission through the AEC API, where the environment says whose turn it is (``agent_selection``): it
selects only the drones that are ready, one after another; once each of them has chosen, the mission advances
(one step of the parallel env, the busy drones passing their no-op) to the next moment any drone is ready, and
those are asked. A drone's reward accumulates over the steps it did not choose (``last()`` gives the reward
since its last choice). At the mission's end every drone is terminated (or truncated) at once and each is
stepped with ``None`` once, as PettingZoo's AEC protocol has it: those are the only agent-steps that are not
choices (:func:`choice_share` measures the share).

Everything else is the parallel env's: its options (``DecisionEnv(n_drones=4, observation="flat", ...)`` takes
:class:`ThreatSearchEnv`'s arguments), spaces, observations, infos, rewards and missions (the same seed, the same
actions: the same mission).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv

from envs.threat_search import AgentInfo, AgentObservation, EnvAction, ThreatSearchEnv


class DecisionEnv(AECEnv[str, AgentObservation, EnvAction | None]):
    """:class:`ThreatSearchEnv`'s mission (``**kwargs`` are its arguments) through the AEC API, selecting only the
    drones that decide (see the module docstring)."""

    # AECEnv declares metadata an instance attribute: a ClassVar here would not override it
    metadata: dict[str, Any] = {  # noqa: RUF012
        "name": "threat_search_decisions_v0",
        "render_modes": ["rgb_array", "ansi", "human"],
        "is_parallelizable": False,
    }

    def __init__(self, **kwargs: Any) -> None:
        # no super().__init__(): AECEnv's does nothing (and is untyped)
        self.parallel = ThreatSearchEnv(**kwargs)
        self.possible_agents = list(self.parallel.possible_agents)
        self.render_mode = self.parallel.render_mode
        self.agents: list[str] = []
        self._observations: dict[str, AgentObservation] = {}
        self._pending: dict[str, EnvAction] = {}
        self._turns: list[str] = []
        space = self.parallel.action_space(self.possible_agents[0])
        # a busy drone's action is ignored: any valid one will do
        self._pass: EnvAction = np.zeros(space.shape, space.dtype) if isinstance(space, spaces.MultiDiscrete) else 0

    def observation_space(self, agent: str) -> spaces.Space[Any]:
        return self.parallel.observation_space(agent)

    def action_space(self, agent: str) -> spaces.Space[Any]:
        return self.parallel.action_space(agent)

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> None:
        observations, infos = self.parallel.reset(seed=seed, options=options)
        self.agents = list(self.parallel.agents)
        self._observations, self.infos = observations, dict(infos)
        self.rewards = dict.fromkeys(self.agents, 0.0)
        self._cumulative_rewards = dict.fromkeys(self.agents, 0.0)
        self.terminations = dict.fromkeys(self.agents, False)
        self.truncations = dict.fromkeys(self.agents, False)
        self._pending = {}
        self._ask(infos)

    def _ask(self, infos: dict[str, AgentInfo]) -> None:
        """The ready drones' turns, in drone order (at least one: the parallel env's step ends when one is ready)."""
        self._turns = [agent for agent in self.agents if infos[agent]["ready"]]
        self.agent_selection = self._turns[0] if self._turns else self.agents[0]

    def observe(self, agent: str) -> AgentObservation:
        return self._observations[agent]

    def step(self, action: EnvAction | None) -> None:
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            return
        if action is None:
            raise ValueError(f"action of {agent}: None is only for an agent that is done")
        self._cumulative_rewards[agent] = 0.0
        self._pending[agent] = action
        self._turns.remove(agent)
        if self._turns:
            self.agent_selection = self._turns[0]
            self._clear_rewards()
        else:
            self._advance()
        self._accumulate_rewards()

    def _advance(self) -> None:
        """Every ready drone has chosen: the mission to the next moment a drone is ready (or its end)."""
        actions = {agent: self._pending.get(agent, self._pass) for agent in self.parallel.agents}
        self._pending = {}
        observations, rewards, terminations, truncations, infos = self.parallel.step(actions)
        self._observations.update(observations)
        self.rewards = {agent: float(rewards.get(agent, 0.0)) for agent in self.agents}
        self.infos.update(infos)
        self.terminations = {agent: bool(terminations.get(agent, False)) for agent in self.agents}
        self.truncations = {agent: bool(truncations.get(agent, False)) for agent in self.agents}
        if any(self.terminations.values()) or any(self.truncations.values()):
            self._turns = []
            self._deads_step_first()
        else:
            self._ask(infos)

    def render(self) -> Any:
        return self.parallel.render()

    def close(self) -> None:
        self.parallel.close()

    def state(self) -> Any:
        return self.parallel.state()


def choice_share(env: DecisionEnv, episodes: int, seed: int = 0) -> float:
    """The share of ``env``'s agent-steps that are choices (not the dead agents' ``None``), over ``episodes``
    missions of random masked actions from seeds ``seed, seed + 1, ...``."""
    choices = steps = 0
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        for agent in env.agent_iter():
            observation, _, terminated, truncated, info = env.last()
            steps += 1
            if terminated or truncated:
                env.step(None)
                continue
            choices += 1
            mask = observation.get("action_mask") if isinstance(observation, dict) else info.get("action_mask")
            env.action_space(agent).seed(seed + steps)
            env.step(env.action_space(agent).sample(mask))
    return choices / steps if steps else 0.0
