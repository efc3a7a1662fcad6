"""Where a fused team loses time against independent drones: the target's cell in the team's maps.

A study (``examples/diagnose_fusion.py`` writes ``docs/fusion_tail``). Each mission is run through
:class:`~envs.threat_search.ThreatSearchEnv` as :class:`~envs.cli.experiments.SwarmScenario` runs it, with a
listener on every scan recording, for scans made within the sensing radius (``3a``) of the target, who made
them, from how far, how many detections fell on (or next to) the target, how many were to be expected
(``Σ Pd``, eq. 1) and the target cell's probability in the scanning drone's map afterwards.

A **pass** is what the team does near the target before it is found: it starts with the first scan within
the sensing radius and ends when no drone has scanned within it for :data:`PASS_GAP` a.u. The row of a
mission says when the team first came near (``approach``), how long it then took to find the target
(``approach_to_find``), how many passes failed, and where the first pass left the target's probability in
the map of the drone that made its last scan (``p_after_first_pass``; the prior is 0.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from envs.cli.experiments import MODES, SIMULATION_KEY
from envs.policies import make_policies
from envs.threat_search import ThreatSearchEnv
from swarm.arrays import IntArray
from swarm.montecarlo import JSONObject, Row
from swarm.params import SearchParams
from swarm.policies import team_policy_kwargs
from swarm.sensor import Cell

PASS_GAP = 10.0
"""A.u. without any scan near the target that end a pass."""
NEAR_TARGET = 1.5
"""Cells: a detection this close to the target counts as the target's (it and its 8 neighbours)."""


@dataclass(frozen=True)
class TailScenario:
    """``n_drones`` drones under ``mode`` (``fusion`` or ``independent``) running the team's paper strategy,
    their scans near the target recorded (:meth:`run` gives a row per mission)."""

    params: SearchParams = field(default_factory=SearchParams)
    n_drones: int = 8
    mode: str = "fusion"
    target: Cell | None = None

    def run(self, seed: int) -> Row:
        """One mission; its row (see the module's docstring)."""
        p = self.params
        comm, intents = MODES[self.mode]
        env = ThreatSearchEnv(
            n_drones=self.n_drones,
            params=p,
            comm=comm,
            key=SIMULATION_KEY,
            intents=intents and self.n_drones > 1,
            target=self.target,
        )
        observations, infos = env.reset(seed=seed)
        mission = env.mission
        assert mission is not None
        target = mission.target
        radius = p.sensing_radius / p.R0
        near: list[tuple[float, int, float, int, float]] = []  # time, drone, distance, detections, p_target

        def on_scan(drone: int, time: float, scans: int, detections: IntArray) -> None:
            state = mission.drones[drone]
            distance = math.dist(state.position, target)
            if distance > radius:
                return
            hits = sum(1 for cell in detections if math.dist((int(cell[0]), int(cell[1])), target) <= NEAR_TARGET)
            near.extend([(time, drone, distance, 0, 0.0)] * (scans - 1))
            near.append((time, drone, distance, hits, float(state.threat_map.p[target])))

        mission.on_scan(on_scan)
        policies = make_policies(env, "intermittent", live_maps=True, whole_phases=True, **team_policy_kwargs(p))
        while env.agents:
            actions = {a: policies[a].act(observations[a], infos[a]) for a in env.agents if infos[a]["ready"]}
            observations, _, _, _, infos = env.step(actions)
        result = env.result()
        return {
            "seed": float(seed),
            "search_time": result.search_time,
            "correct": float(result.correct),
            "target_x": float(target[0]),
            "target_y": float(target[1]),
            **_passes(near, result.search_time, p.a / p.R0),
        }

    def describe(self) -> JSONObject:
        return {
            "study": "fusion tail",
            "mode": self.mode,
            "n_drones": self.n_drones,
            "target": list(self.target) if self.target else "random",
        }


def _passes(near: list[tuple[float, int, float, int, float]], found: float, a: float) -> dict[str, float]:
    """The row's pass statistics from the scans near the target, in time order (see the module's docstring)."""
    nan = float("nan")
    if not near:
        return {
            "approach": nan,
            "approach_to_find": nan,
            "failed_passes": 0.0,
            "first_pass_drones": 0.0,
            "first_pass_detections": 0.0,
            "first_pass_expected": 0.0,
            "first_pass_min_distance": nan,
            "p_after_first_pass": nan,
        }
    times = np.array([scan[0] for scan in near])
    breaks = np.flatnonzero(np.diff(times) > PASS_GAP)
    ends = [*breaks.tolist(), len(near) - 1]
    first = near[: ends[0] + 1]
    return {
        "approach": float(times[0]),
        "approach_to_find": float(found - times[0]),
        # every pass but the last failed; the last too if the mission ended unfound after it
        "failed_passes": float(len(ends) - 1),
        "first_pass_drones": float(len({scan[1] for scan in first})),
        "first_pass_detections": float(sum(scan[3] for scan in first)),
        "first_pass_expected": float(sum(math.exp(-scan[2] / a) for scan in first)),
        "first_pass_min_distance": float(min(scan[2] for scan in first)),
        "p_after_first_pass": first[-1][4],
    }
