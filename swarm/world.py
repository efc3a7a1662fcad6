"""Event-driven simulation of N drones searching for one static target.

Each drone performs macro-actions with durations (a scan ``τ0``, a flight ``L/V0``, a surface
move ``d/v0``) on one shared clock; events are processed in order of completion. A drone
declares the target when a cell of its map reaches ``P >= 1 - ε`` after a scan; the mission
ends at the earliest declaration, or is truncated at ``t_max``.

Randomness: ``seed`` feeds a ``numpy.random.SeedSequence`` whose children drive the scenario
(target and start cells), and each drone's sensor and policy; a seed reproduces a run bit for
bit, in one process or across processes.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm.actions import Action, Fly, Observation, Scan
from swarm.params import SearchParams
from swarm.policies import Policy, make_policy
from swarm.sensor import Cell, ScanReport, Sensor, SensorStreams
from swarm.threatmap import ThreatMap, logit

PAPER_TARGET: Cell = (35, 60)
"""The target cell of the paper's demonstration and Monte Carlo runs (section IV)."""


@dataclass
class DroneLog:
    """What one drone did: counters, time by activity, path and entropy trace."""

    start: Cell
    scans: int = 0
    flights: int = 0
    surface_moves: int = 0
    time_scanning: float = 0.0
    time_flying: float = 0.0
    time_surface: float = 0.0
    path: list[tuple[float, int, int, str]] = field(default_factory=list)
    """``(time, x, y, kind)`` at the start and at the end of every macro-action."""
    entropy: list[tuple[float, float]] = field(default_factory=list)
    """``(time, H)`` at the start and after every scanning macro-action (eq. 5)."""


@dataclass(frozen=True)
class SearchResult:
    """Outcome of one mission."""

    seed: int
    target: Cell
    search_time: float
    """Time of the declaration, or ``t_max`` if there was none."""
    declared: bool
    """A drone declared a cell before ``t_max`` (the paper's success)."""
    declared_cell: Cell | None
    declared_by: int | None
    correct: bool
    """The declared cell is the target's cell."""
    within_one: bool
    """The declared cell is the target's cell or one of its 8 neighbours."""
    drones: tuple[DroneLog, ...]
    maps: tuple[ThreatMap, ...] | None = None
    """The drones' final maps, when the world was asked to keep them."""

    @property
    def timed_out(self) -> bool:
        return not self.declared

    def row(self) -> dict[str, Any]:
        """One flat record (for CSV): outcome and totals over the drones."""
        cell = self.declared_cell or (-1, -1)
        total = {
            key: sum(getattr(d, key) for d in self.drones)
            for key in ("scans", "flights", "surface_moves", "time_scanning", "time_flying", "time_surface")
        }
        return {
            "seed": self.seed,
            "search_time": self.search_time,
            "declared": int(self.declared),
            "correct": int(self.correct),
            "within_one": int(self.within_one),
            "declared_x": cell[0],
            "declared_y": cell[1],
            "target_x": self.target[0],
            "target_y": self.target[1],
            "start_x": self.drones[0].start[0],
            "start_y": self.drones[0].start[1],
            **total,
        }


_Events = list[tuple[float, float, int, Action, int, int]]
"""Queue of ``(end, start, drone, action, scans in this event, scans of the phase after it)``."""


@dataclass
class _Drone:
    position: Cell
    threat_map: ThreatMap
    policy: Policy
    sensor_streams: SensorStreams
    log: DroneLog
    last_action: Action | None = None
    last_flight_length: float | None = None
    reports: ScanReport | None = None
    """What the scans of the current diffusion phase will report (sampled when it starts)."""
    phase_scans: int = 0
    """Scans of the current diffusion phase that fit before ``t_max``."""


class World:
    """A sea with one static target and ``n_drones`` independent searchers.

    ``policy`` names a policy of :data:`swarm.policies.POLICIES`, built per drone with
    ``policy_kwargs``. ``target=None`` draws the target cell uniformly; ``starts=None`` draws
    each drone's start cell uniformly. ``record`` keeps paths and entropy traces;
    ``keep_maps`` returns the final maps in the result.
    """

    def __init__(
        self,
        params: SearchParams,
        *,
        seed: int = 0,
        n_drones: int = 1,
        policy: str = "intermittent",
        policy_kwargs: dict[str, Any] | None = None,
        target: Cell | None = None,
        starts: list[Cell] | None = None,
        record: bool = True,
        keep_maps: bool = False,
    ) -> None:
        if n_drones < 1:
            raise ValueError(f"n_drones={n_drones!r} is out of range: n_drones must be >= 1")
        if starts is not None and len(starts) != n_drones:
            raise ValueError(f"starts has {len(starts)} cells: starts must give one cell per drone ({n_drones})")
        self.params = params
        self.seed = int(seed)
        self.record = record
        self.keep_maps = keep_maps
        self.sensor = Sensor(params)
        scenario, *streams = np.random.SeedSequence(self.seed).spawn(1 + n_drones)
        scenario_rng = np.random.default_rng(scenario)
        self.target = _cell(params, "target", target) if target is not None else _random_cell(scenario_rng, params)
        if starts is None:
            starts = [_random_cell(scenario_rng, params) for _ in range(n_drones)]
        self.drones: list[_Drone] = []
        for i, stream in enumerate(streams):
            sensor_seed, policy_seed = stream.spawn(2)
            start = _cell(params, f"starts[{i}]", starts[i])
            self.drones.append(
                _Drone(
                    position=start,
                    threat_map=ThreatMap(params),
                    policy=make_policy(policy, params, np.random.default_rng(policy_seed), **(policy_kwargs or {})),
                    sensor_streams=SensorStreams.from_seed(sensor_seed),
                    log=DroneLog(start=start),
                )
            )
        self._stop_logodds = logit(1.0 - params.eps)

    def run(self) -> SearchResult:
        """Simulate the mission to its end and return its outcome."""
        p = self.params
        # One drone integrates a diffusion phase in one event. Several drones interleave: each
        # scan is then an event of its own, so that no drone's work runs past the declaration.
        # Either way a phase's reports are drawn when it starts, so a drone's random stream is
        # the same whether it searches alone or in a team.
        self._scan_unit = math.inf if len(self.drones) == 1 else 1
        events: _Events = []
        for i, drone in enumerate(self.drones):
            if self.record:
                drone.log.path.append((0.0, *drone.position, "start"))
                drone.log.entropy.append((0.0, drone.threat_map.entropy()))
            self._schedule(events, i, 0.0)
        declaration: tuple[float, int, Cell] | None = None
        while events:
            end, start, i, action, planned, scans_left = heapq.heappop(events)
            horizon = p.t_max if declaration is None else declaration[0]
            if end > horizon and not isinstance(action, Scan):
                continue
            drone = self.drones[i]
            if isinstance(action, Scan):
                count = min(planned, math.floor((horizon - start) / p.tau0 + 1e-9))
                if count < 1:
                    continue
                report = _slice_report(drone.reports, drone.phase_scans - scans_left - planned, count)
                done, stopped = drone.threat_map.integrate(drone.position, count, report, self._stop_logodds)
                now = start + done * p.tau0
                drone.log.scans += done
                drone.log.time_scanning += done * p.tau0
                if self.record:
                    drone.log.path.append((now, *drone.position, "scan"))
                    drone.log.entropy.append((now, drone.threat_map.entropy()))
                if stopped:
                    if declaration is None or now < declaration[0]:
                        declaration = (now, i, drone.threat_map.argmax())
                    continue
                if scans_left:
                    if count == planned:
                        self._push(events, i, now, action, scans_left)
                    continue
                if drone.phase_scans < action.count or count < planned:
                    continue
            else:
                length = p.R0 * math.dist(drone.position, action.cell)
                drone.position = action.cell
                if isinstance(action, Fly):
                    drone.log.flights += 1
                    drone.log.time_flying += end - start
                    drone.last_flight_length = length
                else:
                    drone.log.surface_moves += 1
                    drone.log.time_surface += end - start
                now = end
                if self.record:
                    drone.log.path.append((now, *drone.position, "fly" if isinstance(action, Fly) else "move"))
            drone.last_action = action
            self._schedule(events, i, now)
        return self._result(declaration)

    def _schedule(self, events: _Events, i: int, now: float) -> None:
        drone = self.drones[i]
        obs = Observation(
            position=drone.position,
            time=now,
            threat_map=drone.threat_map,
            last_action=drone.last_action,
            last_flight_length=drone.last_flight_length,
        )
        action = drone.policy.act(obs)
        scans = 0
        if isinstance(action, Scan):
            if action.count < 1:
                raise ValueError(f"Scan.count={action.count!r} is out of range: count must be >= 1")
            scans = min(action.count, math.floor((self.params.t_max - now) / self.params.tau0 + 1e-9))
            drone.reports = self.sensor.sample(drone.sensor_streams, drone.position, self.target, scans)
            drone.phase_scans = scans
        self._push(events, i, now, action, scans)

    def _push(self, events: _Events, i: int, now: float, action: Action, scans: int) -> None:
        """Queue ``action`` of drone ``i`` from ``now``; a scan action holds ``scans`` scans still to do."""
        p = self.params
        if isinstance(action, Scan):
            batch = int(min(scans, self._scan_unit))
            heapq.heappush(events, (now + batch * p.tau0, now, i, action, batch, scans - batch))
            return
        _cell(p, "action cell", action.cell)
        speed = p.V0 if isinstance(action, Fly) else p.v0
        duration = p.R0 * math.dist(self.drones[i].position, action.cell) / speed
        heapq.heappush(events, (now + duration, now, i, action, 0, 0))

    def _result(self, declaration: tuple[float, int, Cell] | None) -> SearchResult:
        maps = tuple(d.threat_map for d in self.drones) if self.keep_maps else None
        logs = tuple(d.log for d in self.drones)
        if declaration is None:
            return SearchResult(
                seed=self.seed,
                target=self.target,
                search_time=self.params.t_max,
                declared=False,
                declared_cell=None,
                declared_by=None,
                correct=False,
                within_one=False,
                drones=logs,
                maps=maps,
            )
        now, i, cell = declaration
        miss = max(abs(cell[0] - self.target[0]), abs(cell[1] - self.target[1]))
        return SearchResult(
            seed=self.seed,
            target=self.target,
            search_time=now,
            declared=True,
            declared_cell=cell,
            declared_by=i,
            correct=miss == 0,
            within_one=miss <= 1,
            drones=logs,
            maps=maps,
        )


def _random_cell(rng: np.random.Generator, params: SearchParams) -> Cell:
    x, y = rng.integers(0, params.b, size=2)
    return int(x), int(y)


def _cell(params: SearchParams, name: str, cell: Any) -> Cell:
    try:
        x, y = (int(v) for v in cell)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={cell!r} is not a cell: give two integers") from None
    if not (0 <= x < params.b and 0 <= y < params.b):
        raise ValueError(f"{name}={cell!r} is out of range: both coordinates must be in [0, {params.b - 1}]")
    return x, y


def simulate(params: SearchParams | None = None, seed: int = 0, **kwargs: Any) -> SearchResult:
    """Run one mission: ``World(params, seed=seed, **kwargs).run()``."""
    return World(params or SearchParams(), seed=seed, **kwargs).run()


def _slice_report(report: ScanReport | None, first: int, count: int) -> ScanReport:
    """The detections of scans ``first .. first + count - 1`` of ``report``, renumbered from 0."""
    assert report is not None
    if first == 0 and (report.empty or report.scan[-1] < count):
        return report
    keep = (report.scan >= first) & (report.scan < first + count)
    return ScanReport(scan=report.scan[keep] - first, cells=report.cells[keep])
