"""The policies of :mod:`swarm.policies` acting through the environment's observations.

:class:`EnvPolicy` hands a ``swarm`` policy's macro-actions to the environment, whole (a
diffusion phase of ``n`` scans is one ``Scan(n)`` action) or as the environment's ``(mode, x, y)``
actions (``n`` scan actions), and rebuilds what the policy reads — the drone's map, position,
last action, last flight, the other drones' intents — from the observation and the info.
:func:`rollout` runs an episode.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from envs.learning import announced_intents
from envs.threat_search import MODE_FLY, MODE_MOVE, MODE_SCAN, AgentInfo, AgentObservation, ThreatSearchEnv
from swarm.actions import Action, Fly, Observation, Scan
from swarm.arrays import IntArray
from swarm.params import SearchParams
from swarm.policies import make_policy
from swarm.sensor import Cell
from swarm.threatmap import BeliefMap, ProbabilityMap
from swarm.world import SearchResult


class EnvPolicy:
    """Policy ``name`` of :data:`swarm.policies.POLICIES` for one drone of the environment.

    ``seed`` seeds the policy's stream; :meth:`ThreatSearchEnv.policy_seed` gives the one
    :class:`swarm.World` uses, so that the env reproduces World's missions. With ``whole_phases``
    (the default) :meth:`act` returns the policy's :mod:`swarm.actions` macro-action itself, else the
    ``(mode, x, y)`` array of the action space; both give the same missions, the first with one env
    step per sensing phase rather than per scan. ``threat_map``, if given, is the drone's own map, read
    in place of the observation's ``belief`` (float32): a scripted drone then decides on exactly what
    :class:`swarm.World`'s and a drone process's policies read.
    """

    def __init__(
        self,
        name: str,
        params: SearchParams,
        seed: int | np.random.SeedSequence,
        whole_phases: bool = True,
        threat_map: ProbabilityMap | None = None,
        **kwargs: Any,
    ) -> None:
        self.params = params
        self.whole_phases = whole_phases
        self._live = threat_map
        self.policy = make_policy(name, params, np.random.default_rng(seed), **kwargs)
        self._belief = BeliefMap(params)
        self._macro: Action | None = None
        self._scans_left = 0
        self._from: Cell | None = None
        self._last_flight: float | None = None

    def act(self, observation: AgentObservation, info: AgentInfo) -> Action | IntArray:
        """The environment action for a ready drone."""
        if not isinstance(observation, dict) or "belief" not in observation:
            raise ValueError("EnvPolicy reads the default observation (observation='dict'): build the env with it")
        position = (int(observation["position"][0]), int(observation["position"][1]))
        if self._scans_left:
            self._scans_left -= 1
            return np.array([MODE_SCAN, *position], dtype=np.int64)
        if isinstance(self._macro, Fly) and self._from is not None:
            self._last_flight = self.params.R0 * math.dist(self._from, position)
        if self._live is None:
            self._belief.set_probabilities(observation["belief"])
        action = self.policy.act(
            Observation(
                position=position,
                time=float(observation["time"][0]),
                threat_map=self._belief if self._live is None else self._live,
                last_action=self._macro,
                last_flight_length=self._last_flight,
                intents=announced_intents(info.get("intents")),
            )
        )
        self._macro, self._from = action, position
        if self.whole_phases:
            return action
        if isinstance(action, Scan):
            self._scans_left = action.count - 1
            return np.array([MODE_SCAN, *position], dtype=np.int64)
        mode = MODE_FLY if isinstance(action, Fly) else MODE_MOVE
        return np.array([mode, *action.cell], dtype=np.int64)


def make_policies(
    env: ThreatSearchEnv, name: str = "intermittent", live_maps: bool = False, **kwargs: Any
) -> dict[str, EnvPolicy]:
    """One :class:`EnvPolicy` per drone, seeded as :class:`swarm.World` seeds its policies.

    Call after ``env.reset(seed=...)``: the seeds follow from the episode's seed. ``live_maps``: each
    policy reads its drone's own map rather than the observation's float32 copy.
    """
    mission = env.mission
    assert mission is not None, "call env.reset() first"
    return {
        agent: EnvPolicy(
            name,
            env.params,
            env.policy_seed(agent),
            threat_map=mission.drones[env.agent_index[agent]].threat_map if live_maps else None,
            **kwargs,
        )
        for agent in env.possible_agents
    }


def rollout(
    env: ThreatSearchEnv,
    seed: int | None = None,
    policy: str = "intermittent",
    whole_phases: bool = True,
    live_maps: bool = True,
    **kwargs: Any,
) -> SearchResult:
    """Reset ``env`` with ``seed`` and run policy ``policy`` on every drone to the episode's end.

    ``live_maps`` (the default): the scripted policies read their drones' own maps, as :class:`swarm.World`'s
    and the drone processes' do (see :class:`EnvPolicy`).
    """
    observations, infos = env.reset(seed=seed)
    policies = make_policies(env, policy, live_maps=live_maps, whole_phases=whole_phases, **kwargs)
    while env.agents:
        actions = {
            agent: policies[agent].act(observations[agent], infos[agent])
            for agent in env.agents
            if infos[agent]["ready"]
        }
        observations, _, _, _, infos = env.step(actions)
    return env.result()
