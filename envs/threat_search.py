"""# Threat Search

| Import             | `from envs import ThreatSearchEnv`                        |
|--------------------|-----------------------------------------------------------|
| Creation           | `pettingzoo.make("parallel", "swarm/threat_search-v0")`   |
| AEC creation       | `pettingzoo.make("aec", "swarm/threat_search-v0")`        |
| Actions            | Discrete (multi); `Discrete` with the learner's options   |
| Parallel API       | Yes                                                       |
| Manual Control     | No                                                        |
| Agents             | `agents = ["drone_0", ..., "drone_{n-1}"]`                |
| Agents             | `n_drones` (default 1)                                    |
| Action Shape       | `(3,)`                                                    |
| Action Values      | `MultiDiscrete([3, b, b])`: (mode, x, y)                  |
| Observation Shape  | `Dict(belief (b, b), position (2,), time (1,), last_mode)`|
| Observation Values | belief in [0, 1] (float32), position in [0, b)            |
| State Shape        | `(2, b, b)`                                               |
| State Values       | channel 0: targets still sought (1); 1: drones per cell   |

Drones search a `b x b` sea for one target or several (`targets = K`), static or moving (Ristic &
Skvortsov, *Intermittent Information-Driven Search for Underwater Targets*; the motion is a random walk
with drift, `target_D` and the drifts of `swarm.SearchParams`, which the filter may predict with its own
`filter_D`). Each drone keeps its **own** Bayesian threat
map and is a `comms.wire.peer.DronePeer`, the object a drone process drives over Zenoh; with a comm
model it broadcasts its scans (one PHASE message when it leaves a cell, and its whole LOG every
`keyframe_every` messages, through the same codec as the Zenoh transport) and fuses what it hears
from its neighbours at its own event points, never counting a scan twice.

Time is event-driven: an action takes simulated time (a scan `τ0`, a flight `L/V0` at the
ballistic speed, a surface move `d/v0`). `step` starts the actions of the drones that are
ready, advances the clock to the next completion, and returns observations for every live
drone; `infos[agent]["ready"]` says which drones need a new action. Actions of busy drones
are ignored. One drone therefore follows the paper's clock exactly. `infos[agent]["found"]` counts the
targets found so far and `infos[agent]["false_declarations"]` the declarations of a cell without one.

### Action space

`(mode, x, y)`: mode 0 scans once where the drone is (the cell is ignored), mode 1 flies to
cell `(x, y)` (blind), mode 2 moves there on the surface (blind, slow).

An action must be one of the action space: a fraction, a value outside it or an agent name that
is not one of `possible_agents` raises `ValueError` (integer-valued floats are taken, as some
trainers hand them over). These actions need no mask: every one is valid, and a busy drone's is ignored
(`infos[agent]["ready"]` says which drones decide). A mask of a tuple of arrays, as `MultiDiscrete` takes it,
is one no library can make a tensor of (torchrl), and a flat one is one PettingZoo's own checks cannot sample
with.

The discrete options below have a mask, one flat int8 array in one place, as PettingZoo's convention has it:
the observation's `action_mask` with `observation="egocentric"`, else `infos[agent]["action_mask"]`.

`actions="relative"`: `Discrete(1 + 8 + 8 L)`, a scan, a surface step to one of the 8 neighbours,
or a flight in one of 8 directions over one of `L` lengths (`flight_lengths`, a.u.; by default
0.5, 1 and 2 mean flights `γa`). `actions="candidates"`: `Discrete(3 + A)`, a scan, a diffusion
phase of `round(n)` scans, a move to the most likely cell, or a flight to one of the `A` random jumps
the paper's strategy scores (drawn from the drone's policy stream when it first decides in a cell,
listed best first by expected gain). Index 0 of both is the busy drone's no-op. See `envs.learning`.

`step` also takes the macro-actions of `swarm.actions` (`Scan(n)`, `Fly(cell)`,
`SurfaceMove(cell)`), which scripted policies make: a diffusive sensing phase `Scan(n)` is then
one action, and the drone is ready again after its `n` scans (or when the mission ends). The
scans, the evidence sent and the declaration check are the same as `n` single scan actions;
only the observations, rewards and infos come once per phase instead of once per scan. With one
drone, the phase is integrated in one windowed update, as `swarm.World` does.

### Observation space

`belief`: the drone's fused threat map, `P(target in cell)`; `position`: its cell; `time`:
the simulated time; `last_mode`: 0 before the first action, else 1 + the mode of its last
completed action. With the exact filter and one target (`preset="exact"`) the map is one target's
posterior (`swarm.posterior.TargetPosterior`): `belief` is its probabilities, which sum to 1 over the cells.

`observation="egocentric"`: `Dict(observation=Box(0, 1, (5, 2r+1, 2r+1), float32), features=Box(F,),
action_mask=Box(0, 1, (n,), int8))`, PettingZoo's masked-observation convention (the mask is then in the
observation only; with absolute actions there is none): a crop of radius
`r = view_radius` cells centred on the drone (channels `envs.learning.CHANNELS`: belief, own belief,
teammates, intents, on-grid) and normalised scalars (`envs.learning.FEATURES`: time over `t_max`,
position, readiness, last action, scans in this cell over `n`, largest `P`, the most likely cell's
offset, the expected gain here; with `actions="candidates"` each candidate's gain, offset and flight
time). `observation="flat"`: the crop and the features in one float32 `Box` (for MLP policies and
SuperSuit's wrappers), the mask in `infos`.

With several targets the spaces are the same. When a declaration finds one target of `K` (or is false)
and the search goes on, every drone's map is cleared at the declared cell at once (`P = ε` there, the
declaration shared as an event): `belief`, and the crop's `belief` channel, show the cell cleared, while
`own_belief` keeps the drone's own scans' evidence there (the clearing is no scan). Moving targets leave
the spaces as they are too; a predicting filter (`filter_D > 0`) spreads the maps as time passes.

### Rewards

Each drone's own entropy reduction (eq. 5, bits per cell) over the step: the paper's reward (a
declared cell cleared in a drone's map counts in its reduction of that step).
`reward="time"`: `-Δt / t_max` for the step's simulated time, and `+1 / K` to every drone for each
target found in the step (its cell declared), so that an episode's return is `found / K - T / t_max`
(`1[correct] - T / t_max` with one target), at most 1.

### Episode end

Terminated for all drones at the end of the mission: when one of them declares (`max P >= 1 - ε` in
its map), the `K`-th declaration with `K` targets; truncated at `t_max` of simulated time or after
`max_cycles` steps.

### Arguments

``` python
ThreatSearchEnv(n_drones=1, params=None, comm=None, intents=False, target=None,
                max_cycles=100_000, render_mode=None, render_drone=0, key=None,
                observation="dict", actions="absolute", reward="entropy", view_radius=15,
                flight_lengths=None, *, preset=None, targets=None, target_D=None, filter_D=None)
```

`n_drones`: number of drones. `params`: `swarm.SearchParams` (the paper's by default). `preset`: instead of
`params`, the name of one of `swarm.params.PRESETS` (the command line's `--preset`): `preset="exact"` is
`params=swarm.params.preset("exact")`, the ranged sensor and one target's exact posterior, whose `belief` is
that posterior (it sums to 1 over the cells); give `params=preset("exact", b=30)` to change its values.
`comm`: `comms.wire.bus.CommModel` (radius, loss, latency, relay, keyframe cadence), or `None` for
drones that never communicate. `intents`: drones also broadcast the destination they chose,
and a scripted policy scores its candidates against the others' announced scans (needs
`comm`). `target`: fixed target cell (`K` distinct cells with `K` targets), or `None` for uniformly
random ones per episode.
`max_cycles`: step limit. `render_mode`: `"rgb_array"`, `"ansi"` or `"human"` (no window:
the latest frame is kept in `last_frame`). `render_drone`: whose map the frames show. `key`: the
mission's key: messages are tagged (16 bytes each, as a keyed mission of processes sends them) and
checked, so that a link with a rate carries their real size. `observation`, `actions`, `reward`,
`view_radius`, `flight_lengths`: the learner's options above (the defaults are the spaces of v0).
`targets`, `target_D`, `filter_D`: the number of targets `K`, the true targets' diffusion coefficient and
the filter's model of it (cells²/a.u.), each `None` to keep the value of `params` or a value replacing it
(`targets` an integer in `[1, b²]`, the others `>= 0`; a ValueError names the argument otherwise).
`target_D` moves the truth only: set `filter_D` too for drones that predict the motion.

### Version History

* v0: initial release (swarm-search 0.1.0).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping, Sequence
from typing import Any, TypeAlias

import numpy as np
import numpy.typing as npt
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from comms.wire.bus import CommModel
from comms.wire.peer import DronePeer
from envs.learning import (
    ACTIONS,
    OBSERVATIONS,
    REWARDS,
    CandidateActions,
    DroneView,
    Egocentric,
    action_coding,
    intents_array,
)
from envs.links import PeerLinks, mission_id
from envs.rendering import Frame, render_ansi, render_rgb
from swarm.actions import Action, Fly, Scan, SurfaceMove
from swarm.arrays import IntArray
from swarm.params import PRESETS, SearchParams
from swarm.params import preset as named_preset
from swarm.sensor import Cell
from swarm.world import Mission, SearchResult

MODE_SCAN, MODE_FLY, MODE_MOVE = 0, 1, 2
"""The ``mode`` entry of an action."""

EnvAction: TypeAlias = Action | npt.ArrayLike
"""One drone's action for :meth:`ThreatSearchEnv.step`: ``(mode, x, y)`` (an array of the action space, or
any sequence of three integers) or a :mod:`swarm.actions` macro-action; ``step`` also takes None (one
scan), as PettingZoo's AEC wrapper gives for a drone that is done."""

AgentObservation: TypeAlias = dict[str, Any] | npt.NDArray[np.float32]
"""One drone's observation: by default a dict of ``belief``, ``position``, ``time``, ``last_mode`` (the samples
of Gymnasium's ``spaces.Dict``, whose type fixes this one); with ``observation="egocentric"`` a dict of
``observation``, ``features``, ``action_mask``; with ``observation="flat"`` one float32 array."""

AgentInfo: TypeAlias = dict[str, Any]
"""One drone's info: ``ready``, ``time``, its counters and the mission's (``found``: the targets found so far,
``false_declarations``), with discrete actions the ``action_mask`` unless the observation holds it, with a comm
model its message
counters, with intents the others' announced destinations (``intents``: an ``(n_drones, 3)`` int64 array of
``(x, y, scans)``, :func:`envs.learning.intents_array`; :func:`envs.learning.announced_intents` reads it). Every
value has a fixed shape and dtype, so that a library can stack them into tensors (PettingZoo's API types infos
as ``dict[str, Any]``)."""


class ThreatSearchEnv(ParallelEnv[str, AgentObservation, EnvAction | None]):
    """PettingZoo ``ParallelEnv`` of ``n_drones`` drones searching for one target or several (see the module)."""

    # ParallelEnv declares metadata an instance attribute: a ClassVar here would not override it
    metadata: dict[str, Any] = {  # noqa: RUF012
        "render_modes": ["human", "rgb_array", "ansi"],
        "name": "threat_search_v0",
        "is_parallelizable": True,
        "render_fps": 4,
    }

    def __init__(
        self,
        n_drones: int = 1,
        params: SearchParams | None = None,
        comm: CommModel | None = None,
        intents: bool = False,
        target: Cell | Sequence[Cell] | None = None,
        max_cycles: int = 100_000,
        render_mode: str | None = None,
        render_drone: int = 0,
        key: bytes | None = None,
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
        # SearchParams validates each value given and names it, in its range, in the ValueError
        overrides = {"targets": targets, "target_D": target_D, "filter_D": filter_D}
        changes = {name: value for name, value in overrides.items() if value is not None}
        base = _base_params(params, preset)
        self.params = base.with_(**changes) if changes else base
        for name, value, allowed in (
            ("observation", observation, OBSERVATIONS),
            ("actions", actions, ACTIONS),
            ("reward", reward, REWARDS),
        ):
            if value not in allowed:
                raise ValueError(f"{name}={value!r} is unknown: use one of {', '.join(allowed)}")
        if isinstance(view_radius, bool) or not isinstance(view_radius, int) or view_radius < 1:
            raise ValueError(f"view_radius={view_radius!r} is out of range: view_radius must be an integer >= 1")
        if flight_lengths is not None and actions != "relative":
            raise ValueError("flight_lengths is an option of actions='relative'")
        if isinstance(n_drones, bool) or not isinstance(n_drones, int) or n_drones < 1:
            raise ValueError(f"n_drones={n_drones!r} is out of range: n_drones must be an integer >= 1")
        if self.params.declarers > n_drones:
            raise ValueError(f"declarers={self.params.declarers} needs as many drones: the env has {n_drones}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is unknown: use one of {self.metadata['render_modes']}")
        if intents and comm is None:
            raise ValueError("intents=True needs a comm model: drones announce their destinations over it")
        if not 0 <= render_drone < n_drones:
            raise ValueError(f"render_drone={render_drone!r} is out of range: it must be in [0, {n_drones - 1}]")
        self.comm = comm
        self.key = key
        self.intents = intents
        self.target = target
        self.max_cycles = max_cycles
        self.render_mode = render_mode
        self.render_drone = render_drone
        self.n_drones = n_drones
        self.possible_agents = [f"drone_{i}" for i in range(n_drones)]
        self.agent_index = {agent: i for i, agent in enumerate(self.possible_agents)}
        b = self.params.b
        self.observation_option = observation
        self.actions_option = actions
        self.reward_option = reward
        self.coding = action_coding(actions, self.params, flight_lengths)
        # PettingZoo's convention: the mask in the observation when it is a dict the learner reads; absolute
        # actions have none (every action is valid, a busy drone's ignored)
        self._masked = actions != "absolute"
        self._mask_in_observation = self._masked and observation == "egocentric"
        self._action_space = self.coding.space
        self._egocentric = Egocentric(
            self.params, view_radius, self.coding.count if isinstance(self.coding, CandidateActions) else 0
        )
        self._observation_space: spaces.Space[Any]
        if observation == "dict":
            self._observation_space = spaces.Dict(
                {
                    "belief": spaces.Box(0.0, 1.0, (b, b), np.float32),
                    "position": spaces.MultiDiscrete([b, b]),
                    "time": spaces.Box(0.0, np.float32(self.params.t_max), (1,), np.float32),
                    "last_mode": spaces.Discrete(4),
                }
            )
        elif observation == "egocentric":
            egocentric: dict[str, spaces.Space[Any]] = {
                "observation": self._egocentric.crop_space(),
                "features": self._egocentric.feature_space(),
            }
            if self._mask_in_observation:
                egocentric["action_mask"] = spaces.Box(0, 1, (self.coding.mask_size,), np.int8)
            self._observation_space = spaces.Dict(egocentric)
        else:
            self._observation_space = self._egocentric.flat_space()
        self.state_space = spaces.Box(0.0, float(n_drones), (2, b, b), np.float32)
        self.last_frame: Frame | None = None
        self._np_random = np.random.default_rng()
        self.agents: list[str] = []
        self.mission: Mission | None = None

    @functools.cache  # noqa: B019  # one space object per agent, as PettingZoo checks
    def observation_space(self, agent: str) -> spaces.Space[Any]:
        return self._observation_space

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Space[Any]:
        return self._action_space

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, AgentObservation], dict[str, AgentInfo]]:
        if seed is not None:
            self._np_random = np.random.default_rng(seed)
        mission_seed = int(seed) if seed is not None else int(self._np_random.integers(2**31))
        self.mission = Mission(
            self.params,
            seed=mission_seed,
            n_drones=self.n_drones,
            target=self.target,
            record=self.render_mode is not None,
            # one drone's phase is one windowed update; a team's drones scan one scan per event
            batch_scans=self.n_drones == 1,
        )
        self.mission_id = mission_id(mission_seed)
        self.agents = self.possible_agents[:]
        self.num_cycles = 0
        self._entropy = [d.threat_map.entropy() for d in self.mission.drones]
        self._last_mode = [0] * self.n_drones
        self._scans_here = [0] * self.n_drones
        self._decisions = [0] * self.n_drones
        self._candidates: list[tuple[Cell, IntArray] | None] = [None] * self.n_drones
        self._candidate_rngs = [np.random.default_rng(seed) for seed in self.mission.sea.policy_seeds]
        self._gains = [np.zeros(0)] * self.n_drones
        self._views: dict[int, DroneView] = {}
        self._declared = False
        self._found = 0
        self.links: PeerLinks | None = None
        self.peers: list[DronePeer] = []
        """The drones' :class:`~comms.wire.peer.DronePeer` (with a comm model): maps, fusion, decoders, intents."""
        if self.comm is not None:
            # the peers, the bus and its stream as envs.team builds them: the same messages
            self.links = PeerLinks.build(self.mission, self.comm, intents=self.intents, key=self.key)
            self.bus = self.links.bus
            self.peers = self.links.peers
        self.last_frame = None
        ready = set(self.mission.ready())
        if self.render_mode == "human":
            self.last_frame = self._frame()
        self._decide_views(ready)
        return self._observations(), self._infos(ready)

    def policy_seed(self, agent: str) -> np.random.SeedSequence:
        """The seed a scripted policy of ``agent`` should use: the one :class:`swarm.World` uses."""
        return self._require_mission().sea.policy_seeds[self.agent_index[agent]]

    def step(
        self, actions: Mapping[str, EnvAction | None]
    ) -> tuple[
        dict[str, AgentObservation],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, AgentInfo],
    ]:
        mission = self._require_mission()
        if not self.agents:
            raise RuntimeError("step() after the episode ended: call reset()")
        if not self.agent_index.keys() >= actions.keys():
            unknown = sorted(set(actions) - set(self.possible_agents), key=str)
            raise ValueError(f"actions for unknown agents {unknown}: the agents are {self.possible_agents}")
        ready_now = mission.ready()
        decided = {i: self._to_action(i, actions.get(self.possible_agents[i])) for i in ready_now}
        for agent, value in actions.items():
            i = self.agent_index[agent]
            if i not in decided and value is not None and not isinstance(value, (Scan, Fly, SurfaceMove)):
                self._to_action(i, value)  # a busy drone's action is ignored, but it must be one of the space
        start_time = mission.time
        for i, action in decided.items():
            self._decisions[i] += 1
            self._scans_here[i] = self._scans_here[i] + action.count if isinstance(action, Scan) else 0
            mission.submit(i, action)
        ready = set(mission.advance())
        if mission.declaration is not None and self.links is not None and not self._declared:
            # the declarer's last scans go out as a drone process's do; the clock has stopped, so the
            # copies are handed over at once (held by the receivers, as at the end of any mission)
            self._declared = True
            self.links.declared()
        self.num_cycles += 1
        declared = mission.declaration is not None
        # the mission's own verdicts (against a moving target's cell at the declaration's time); 1/K a target
        # keeps the return at most 1, and is the 1 of one target
        found_before, self._found = self._found, sum(found is not None for found in mission.found)
        bonus = (self._found - found_before) / len(mission.found)
        rewards = {}
        for agent in self.agents:
            i = self.agent_index[agent]
            drone = mission.drones[i]
            if self.reward_option == "entropy":
                h = drone.threat_map.entropy()
                rewards[agent] = self._entropy[i] - h
                self._entropy[i] = h
            else:
                rewards[agent] = (start_time - mission.time) / self.params.t_max + bonus
            if i in ready or mission.declaration is not None or mission.over:
                self._last_mode[i] = _mode_code(drone.last_action)
        self._decide_views(ready)
        observations = self._observations()
        infos = self._infos(ready)
        truncated = not declared and (mission.over or self.num_cycles >= self.max_cycles)
        terminations = dict.fromkeys(self.agents, declared)
        truncations = dict.fromkeys(self.agents, truncated)
        if self.render_mode == "human":
            self.last_frame = self._frame()
        if declared or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def result(self) -> SearchResult:
        """The mission's outcome (search time, declared cell, per-drone counters)."""
        return self._require_mission().result()

    def state(self) -> npt.NDArray[np.float32]:
        """The global state ``(2, b, b)``: channel 0 is 1 at the cell of each target still sought (a moving
        one's latest), channel 1 the number of drones in each cell.

        A target found by a declaration after which the search goes on leaves channel 0; the declaration
        that ends the mission changes nothing, so that the final state shows where the targets were (with
        one target, channel 0 marks it throughout).
        """
        mission = self._require_mission()
        layout = np.zeros(self.state_space.shape, np.float32)
        final = mission.declarations[-1].target if mission.declaration is not None else None
        for k, cell in enumerate(mission.targets):
            if mission.found[k] is None or k == final:
                layout[0][cell] = 1.0
        for drone in mission.drones:
            layout[1][drone.position] += 1.0
        return layout

    def render(self) -> Frame | str | None:
        if self.render_mode is None:
            return None
        if self.render_mode == "ansi":
            return render_ansi(self._require_mission(), self.render_drone)
        frame = self._frame()
        if self.render_mode == "rgb_array":
            return frame
        self.last_frame = frame
        return None

    def close(self) -> None:
        self.last_frame = None

    def _frame(self) -> Frame:
        comm_radius = None if self.comm is None else self.comm.radius
        return render_rgb(self._require_mission(), self.render_drone, comm_radius=comm_radius)

    def _require_mission(self) -> Mission:
        if self.mission is None:
            raise RuntimeError("call reset() first")
        return self.mission

    def _to_action(self, i: int, action: EnvAction | None) -> Action:
        if action is None:
            return Scan(1)
        if isinstance(action, (Scan, Fly, SurfaceMove)):
            return action
        return self.coding.decode(self.possible_agents[i], action, self._views[i])

    def _decide_views(self, ready: set[int]) -> None:
        """Each live drone's :class:`DroneView` for this step, which its observation, mask and next action
        read. At a ready drone's decision point its candidates are drawn (on its first decision in a cell)
        and its gains computed, the candidates then listed best first."""
        mission = self._require_mission()
        self._views = {}
        for agent in self.agents:
            i = self.agent_index[agent]
            if i in ready and isinstance(self.coding, CandidateActions):
                position = mission.drones[i].position
                held = self._candidates[i]
                if held is None or held[0] != position:
                    self._candidates[i] = (position, self.coding.draw(self._candidate_rngs[i], position))
            view = self._view(i, i in ready)
            if i in ready and (self.observation_option != "dict" or view.candidates is not None):
                gains = self._egocentric.gains(view, intents_map=self.intents)
                if view.candidates is not None:
                    # best first: action 3 is then the paper's greedy choice, wherever the draw put it
                    order = np.argsort(-gains[1:], kind="stable")
                    best_first = view.candidates[order]
                    self._candidates[i] = (view.position, best_first)
                    view = dataclasses.replace(view, candidates=best_first)
                    gains = np.concatenate([gains[:1], gains[1:][order]])
                self._gains[i] = gains
            self._views[i] = view

    def _view(self, i: int, ready: bool) -> DroneView:
        mission = self._require_mission()
        drone = mission.drones[i]
        held = self._candidates[i]
        teammates: tuple[Cell, ...] = ()
        intents: tuple[tuple[Cell, int], ...] = ()
        if self.peers:
            teammates = tuple(self.peers[i].fusion.positions().values())
            intents = self.peers[i].announced()
        return DroneView(
            position=drone.position,
            threat_map=drone.threat_map,
            time=min(mission.time, self.params.t_max),
            ready=ready,
            last_mode=self._last_mode[i],
            scans_here=self._scans_here[i],
            teammates=teammates,
            intents=intents,
            candidates=None if held is None else held[1],
        )

    def _observations(self) -> dict[str, AgentObservation]:
        mission = self._require_mission()
        if self.observation_option != "dict":
            return {agent: self._learner_observation(self.agent_index[agent]) for agent in self.agents}
        t = np.array([min(mission.time, self.params.t_max)], np.float32)
        out: dict[str, AgentObservation] = {}
        for agent in self.agents:
            i = self.agent_index[agent]
            drone = mission.drones[i]
            out[agent] = {
                "belief": drone.threat_map.p.astype(np.float32),
                "position": np.array(drone.position, dtype=np.int64),
                "time": t,
                "last_mode": self._last_mode[i],
            }
        return out

    def _learner_observation(self, i: int) -> AgentObservation:
        view = self._views[i]
        crop = self._egocentric.crop(view)
        features = self._egocentric.features(view, self._gains[i])
        if self.observation_option == "flat":
            return np.concatenate([crop.ravel(), features])
        observation: dict[str, npt.NDArray[Any]] = {"observation": crop, "features": features}
        if self._mask_in_observation:
            observation["action_mask"] = self.coding.mask(view)
        return observation

    def _infos(self, ready: set[int]) -> dict[str, AgentInfo]:
        mission = self._require_mission()
        false_declarations = sum(d.target is None for d in mission.declarations)
        infos = {}
        for agent in self.agents:
            i = self.agent_index[agent]
            log = mission.drones[i].log
            info: AgentInfo = {
                "ready": i in ready,
                "decisions": self._decisions[i],
                "time": mission.time,
                "scans": log.scans,
                "flights": log.flights,
                "surface_moves": log.surface_moves,
                "found": self._found,
                "false_declarations": false_declarations,
            }
            if self.comm is not None:
                link = self.bus.counters[i]
                info.update(
                    messages_sent=link.messages_sent,
                    messages_received=link.messages_received,
                    messages_rejected=self.peers[i].decoder.total_rejected,
                    bytes_sent=link.bytes_sent,
                    bytes_received=link.bytes_received,
                )
            if self._masked and not self._mask_in_observation:
                # one place for the mask: the observation's when it has one (PettingZoo's convention)
                info["action_mask"] = self.coding.mask(self._views[i])
            if self.intents:
                info["intents"] = intents_array(self.peers[i].intents, self.n_drones)
            infos[agent] = info
        return infos


def _base_params(params: SearchParams | None, preset: str | None) -> SearchParams:
    """The parameters ``params`` or ``preset`` name (the paper's if neither); ValueError naming the argument."""
    if preset is None:
        return params or SearchParams()
    if params is not None:
        raise ValueError("params, preset: give one of them (preset(name, **changes) changes a preset's values)")
    if not isinstance(preset, str) or preset not in PRESETS:
        raise ValueError(f"preset={preset!r} is unknown: use one of {', '.join(PRESETS)}")
    return named_preset(preset)


def _mode_code(action: Action | None) -> int:
    if action is None:
        return 0
    if isinstance(action, Scan):
        return 1 + MODE_SCAN
    return 1 + (MODE_FLY if isinstance(action, Fly) else MODE_MOVE)


def parallel_env(**kwargs: Any) -> ThreatSearchEnv:
    """``ThreatSearchEnv(**kwargs)``: the parallel API (PettingZoo's module convention)."""
    return ThreatSearchEnv(**kwargs)


def env(**kwargs: Any) -> AECEnv[str, AgentObservation, EnvAction | None]:
    """The same environment through PettingZoo's AEC API."""
    return parallel_to_aec(ThreatSearchEnv(**kwargs))
