"""A single-drone Gymnasium environment over the same code as the PettingZoo one."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym

from envs.rendering import Frame
from envs.threat_search import AgentInfo, AgentObservation, EnvAction, ThreatSearchEnv
from swarm.params import SearchParams
from swarm.sensor import Cell
from swarm.world import SearchResult


class ThreatSearchGymEnv(gym.Env[AgentObservation, EnvAction | None]):
    """One drone searching for one target or several; the one-agent case of :class:`ThreatSearchEnv`.

    ## Description
    The drone keeps a Bayesian threat map of a ``b x b`` sea (Ristic & Skvortsov) and scans,
    flies (blind, fast) or moves on the surface (blind, slow) until it declares the target (each of the
    ``targets = K``; a declared cell is then cleared in its map). Targets may move (``target_D``, the drifts
    of ``params``); the filter predicts the motion with ``filter_D``.

    ## Action Space
    ``MultiDiscrete([3, b, b])``: ``(mode, x, y)``; mode 0 scans where the drone is, 1 flies to
    ``(x, y)``, 2 moves there on the surface. A scripted policy may also pass a ``swarm.actions``
    macro-action (``Scan(n)``: a whole sensing phase as one step; ``Fly``, ``SurfaceMove``).
    ``actions="relative"`` and ``actions="candidates"`` are the learner's options of
    :mod:`envs.learning` (a ``Discrete`` space each, with a mask: ``info["action_mask"]``, or the observation's
    ``action_mask`` with ``observation="egocentric"``). The ``MultiDiscrete`` actions need none.

    ## Observation Space
    By default:

    | key       | space                          | meaning                                  |
    |-----------|--------------------------------|------------------------------------------|
    | belief    | ``Box(0, 1, (b, b), float32)`` | the drone's threat map ``P(target)``     |
    | position  | ``MultiDiscrete([b, b])``      | the drone's cell                         |
    | time      | ``Box(0, t_max, (1,))``        | simulated time                           |
    | last_mode | ``Discrete(4)``                | 0 before any action, else 1 + last mode  |

    ``observation="egocentric"`` (a ``Dict`` of a ``C x H x W`` crop, features and the action mask) and
    ``observation="flat"`` (one float32 ``Box``) are described in :mod:`envs.learning`. The spaces are the
    same with several or moving targets.

    ## Rewards
    The entropy reduction of the map over the step (eq. 5, bits per cell); with ``reward="time"``,
    ``-Δt / t_max`` a step and ``+1 / K`` for each target found (its cell declared): the return is
    ``found / K - T / t_max``.

    ## Starting State
    Target and start cells uniform over the grid (or the given ``target``), from the seed.

    ## Episode End
    Terminated when the drone declares (``max P >= 1 - ε``), the ``K``-th time with ``K`` targets;
    truncated at ``t_max`` (simulated) or by ``max_episode_steps`` of the registration.

    ## Arguments
    ``gymnasium.make("swarm/ThreatSearch-v0", params=None, target=None, render_mode=None,
    observation="dict", actions="absolute", reward="entropy", view_radius=15, flight_lengths=None,
    preset=None, targets=None, target_D=None, filter_D=None)``: the arguments of :class:`ThreatSearchEnv` for
    one drone (``preset="exact"``: the ranged sensor and one target's exact posterior, the ``belief``).

    ## Version History
    * v0: initial release (swarm-search 0.1.0).
    """

    # gym.Env declares metadata an instance attribute: a ClassVar here would not override it
    metadata: dict[str, Any] = {"render_modes": ["rgb_array", "ansi"], "render_fps": 4}  # noqa: RUF012

    def __init__(
        self,
        params: SearchParams | None = None,
        target: Cell | Sequence[Cell] | None = None,
        render_mode: str | None = None,
        observation: str = "dict",
        actions: str = "absolute",
        reward: str = "entropy",
        view_radius: int = 15,
        flight_lengths: Sequence[float] | None = None,
        *,
        preset: str | None = None,
        targets: int | None = None,
        target_D: float | None = None,
        filter_D: float | None = None,
    ) -> None:
        self._env = ThreatSearchEnv(
            n_drones=1,
            params=params,
            target=target,
            render_mode=render_mode,
            observation=observation,
            actions=actions,
            reward=reward,
            view_radius=view_radius,
            flight_lengths=flight_lengths,
            preset=preset,
            targets=targets,
            target_D=target_D,
            filter_D=filter_D,
        )
        self._agent = self._env.possible_agents[0]
        self.observation_space = self._env.observation_space(self._agent)
        self.action_space = self._env.action_space(self._agent)
        self.render_mode = render_mode

    @property
    def params(self) -> SearchParams:
        return self._env.params

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[AgentObservation, AgentInfo]:
        super().reset(seed=seed)
        # the mission's seed comes from Gymnasium's np_random, which reset(seed) has just seeded
        observations, infos = self._env.reset(seed=int(self.np_random.integers(2**31)))
        return observations[self._agent], infos[self._agent]

    def step(self, action: EnvAction | None) -> tuple[AgentObservation, float, bool, bool, AgentInfo]:
        observations, rewards, terminations, truncations, infos = self._env.step({self._agent: action})
        return (
            observations[self._agent],
            float(rewards[self._agent]),
            terminations[self._agent],
            truncations[self._agent],
            infos[self._agent],
        )

    def render(self) -> Frame | str | None:
        return self._env.render()

    def result(self) -> SearchResult:
        """The mission's outcome (:class:`swarm.world.SearchResult`)."""
        return self._env.result()
