"""Macro-actions of a drone, their durations, and what a policy sees when it chooses one."""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarm.params import SearchParams
from swarm.sensor import Cell
from swarm.threatmap import ProbabilityMap


@dataclass(frozen=True)
class Scan:
    """Stay on the surface and scan ``count`` times (``count * τ0`` of time)."""

    count: int = 1


@dataclass(frozen=True)
class Fly:
    """Ballistic flight to ``cell`` at ``V0``; nothing is sensed on the way."""

    cell: Cell


@dataclass(frozen=True)
class SurfaceMove:
    """Move on the sea surface to ``cell`` at ``v0``; nothing is sensed on the way."""

    cell: Cell


Action = Scan | Fly | SurfaceMove


def travel_time(params: SearchParams, start: Cell, action: Fly | SurfaceMove) -> float:
    """Duration of a flight (at ``V0``) or a surface move (at ``v0``) from ``start`` to ``action.cell``."""
    speed = params.V0 if isinstance(action, Fly) else params.v0
    return params.R0 * math.dist(start, action.cell) / speed


def scans_that_fit(params: SearchParams, now: float, horizon: float) -> int:
    """How many scans of ``τ0`` started at ``now`` end by ``horizon`` (e.g. ``t_max``)."""
    return math.floor((horizon - now) / params.tau0 + 1e-9)


@dataclass(frozen=True)
class Observation:
    """What a drone's policy sees: its own threat map and its own state.

    ``threat_map`` is the drone's map (its live :class:`~swarm.threatmap.ThreatMap` in the
    simulator, a drone process and ``envs.rollout``; probabilities rebuilt from an observation for
    an :class:`envs.policies.EnvPolicy` without ``threat_map``): policies read it and must not change it.
    """

    position: Cell
    time: float
    threat_map: ProbabilityMap
    last_action: Action | None
    last_flight_length: float | None
    """Length (a.u.) of the drone's latest ballistic flight, ``None`` before the first."""
    intents: tuple[tuple[Cell, int], ...] = ()
    """Destinations other drones announced, with the scans they plan there."""
