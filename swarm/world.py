"""Event-driven simulation of N drones searching for one target or several, static or moving.

Each drone performs macro-actions with durations (a scan ``τ0``, a flight ``L/V0``, a surface
move ``d/v0``) on one shared clock; events are processed in order of completion. A drone
declares a target when a cell of its map reaches ``P >= 1 - ε``; with one target (the paper's case)
the mission ends at the earliest declaration, or is truncated at ``t_max``.

With ``K = targets > 1`` targets the mission ends at the ``K``-th declaration (or at ``t_max``). The world
judges each declaration at its time: the declared cell holds a target not yet found (that target is then
found: it is marked, and no sensor reports it any more) or it is a false declaration. Either way every
drone hears of it at once and clears the cell in its map (log-odds ``-logit(1 - ε)``); a drone whose map
crosses the threshold again at a declared cell clears it again rather than declaring it twice (the
evidence still in flight there is the found target's). A declaration does not interrupt the action under
way.

:class:`Mission` is the clock and the physics, driven from outside (by :class:`World` with
policies, or by the PettingZoo environment with actions); :class:`World` runs a policy per
drone to the end of the mission.

A moving target (``target_D > 0`` or a drift, :class:`TargetWalk`) is advanced to the time of each
scan before the sensor sees it, and a declaration is judged against its cell at the declaration's
time. A moving filter (``filter_D > 0`` or a drift) predicts each drone's map just before each scan is
integrated and at the end of each flight or surface move, before the policy decides
(:meth:`ThreatMap.predict_to <swarm.threatmap.ThreatMap.predict_to>`).

Randomness: ``seed`` feeds a ``numpy.random.SeedSequence`` whose children drive the scenario
(target and start cells), and each drone's sensor and policy; the target's walk draws from a child of
the scenario's seed (:func:`walk_seed`), which no other stream uses. A seed reproduces a run bit for
bit, in one process or across processes.
"""

from __future__ import annotations

import bisect
import dataclasses
import heapq
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm.actions import Action, Fly, Observation, Scan, SurfaceMove
from swarm.actions import scans_that_fit as scans_that_fit  # re-exported: the agents use them from here
from swarm.actions import travel_time as travel_time
from swarm.arrays import FloatArray, IntArray
from swarm.params import SearchParams
from swarm.policies import Policy, PolicyKwargs, make_policy
from swarm.sensor import Cell, Draws, ScanReport, Sensor, SensorStreams
from swarm.threatmap import ThreatMap

PAPER_TARGET: Cell = (35, 60)
"""The target cell of the paper's demonstration and Monte Carlo runs (section IV)."""


def mission_seeds(
    seed: int, n_drones: int
) -> tuple[np.random.SeedSequence, list[tuple[np.random.SeedSequence, np.random.SeedSequence]]]:
    """The seed tree of a mission: the scenario's seed (target, starts) and each drone's (sensor, policy) seeds.

    Every driver of a mission (:class:`Mission`, the environment, a drone process) takes its seeds from here,
    so that the same ``seed`` gives the same mission wherever it runs.
    """
    scenario, *streams = np.random.SeedSequence(int(seed)).spawn(1 + n_drones)
    return scenario, [(sensor, policy) for sensor, policy in (stream.spawn(2) for stream in streams)]


def walk_seed(seed: int, target: int = 0) -> np.random.SeedSequence:
    """The seed of target ``target``'s walk: child ``target`` of the scenario's seed (:func:`mission_seeds`).

    The scenario draws its cells from its own generator, which children leave as it is, and a child is
    the same whatever the number of drones or of targets: a static mission draws exactly what it did
    before, and target 0 walks as the single target of a mission with the same seed would.
    """
    scenario = np.random.SeedSequence(int(seed)).spawn(1)[0]
    child: np.random.SeedSequence = scenario.spawn(target + 1)[target]
    return child


TrackPoint = tuple[float, float, float]
"""``(time, x, y)``: where a moving target was, in continuous cell coordinates (cell ``(i, j)`` is
the square of side 1 centred on ``(i, j)``)."""


class TargetWalk:
    """The true target's motion: a random walk with drift, reflected at the grid's edges.

    Between two sampled times ``Δt`` apart, each axis moves by ``drift·Δt + sqrt(2·D·Δt)·N(0, 1)`` (the
    exact law of a Brownian motion with drift over ``Δt``); a position beyond the grid is then reflected
    back onto it, mirror-like at the outer edges of the edge cells, so that it stays in
    ``[-0.5, b - 0.5]`` on each axis. The walk is advanced lazily, only to the times asked for (the
    scans), from its own generator, two normals (x, y) per step: the numbers drawn do not depend on how
    the scans are batched.
    """

    _BLOCK = 256
    """Normals drawn at a time (numpy draws ``size=k`` as ``k`` successive single draws)."""

    def __init__(self, params: SearchParams, start: Cell, rng: np.random.Generator) -> None:
        self.params = params
        self.rng = rng
        self.track: list[TrackPoint] = [(0.0, float(start[0]), float(start[1]))]
        """Every sampled ``(time, x, y)``, in time order, from the start."""
        self.cell: Cell = start
        """The cell of the latest sample."""
        self._normals: list[float] = []

    @property
    def time(self) -> float:
        """The time of the latest sample."""
        return self.track[-1][0]

    def advance(self, times: FloatArray) -> IntArray:
        """Move on to each of ``times`` (ascending, not before :attr:`time`); the cells there, ``(k, 2)``.

        A few steps per call (a scan, a phase's scans): plain Python beats numpy calls on values this few.
        """
        p = self.params
        now, x, y = self.track[-1]
        cells = np.empty((len(times), 2), dtype=np.int64)
        for k, time in enumerate(times.tolist()):
            dt = time - now
            if len(self._normals) < 2:
                self._normals = self.rng.standard_normal(self._BLOCK).tolist()[::-1]
            scale = math.sqrt(2.0 * p.target_D * dt)
            x = _reflect(x + p.target_drift_x * dt + scale * self._normals.pop(), p.b)
            y = _reflect(y + p.target_drift_y * dt + scale * self._normals.pop(), p.b)
            now = time
            self.track.append((time, x, y))
            cells[k] = _cell_of(x, p.b), _cell_of(y, p.b)
        self.cell = (int(cells[-1, 0]), int(cells[-1, 1]))
        return cells

    def cell_at(self, time: float) -> Cell:
        """The target's cell at ``time``: advanced to it if it is later than :attr:`time`, else that of the
        latest sample not after it (what the sensor last saw)."""
        if time > self.time:
            self.advance(np.array([time]))
            return self.cell
        _, x, y = self.track[bisect.bisect_right(self.track, time, key=lambda point: point[0]) - 1]
        return _cell_of(x, self.params.b), _cell_of(y, self.params.b)


def _reflect(x: float, b: int) -> float:
    """``x`` folded into ``[-0.5, b - 0.5]`` by mirrors at both ends (as many times as needed)."""
    if -0.5 <= x <= b - 0.5:
        return x
    folded = (x + 0.5) % (2.0 * b)
    return (2.0 * b - folded if folded > b else folded) - 0.5


def _cell_of(x: float, b: int) -> int:
    """The cell whose square holds coordinate ``x`` (the edges' outer boundaries belong to the edge cells)."""
    return min(max(math.floor(x + 0.5), 0), b - 1)


def verdict(declared: Cell, target: Cell) -> tuple[bool, bool]:
    """``(correct, within_one)``: the declared cell is the target's, or one of its 8 neighbours at most."""
    miss = max(abs(declared[0] - target[0]), abs(declared[1] - target[1]))
    return miss == 0, miss <= 1


@dataclass(frozen=True)
class Declaration:
    """One declaration of a mission, as the world judged it."""

    time: float
    drone: int
    cell: Cell
    target: int | None
    """The index of the target found in :attr:`cell` (one not found before), or None: a false declaration."""
    within_one: bool
    """:attr:`cell` is a target's cell not found before, or one of its 8 neighbours."""


def judge(declared: Cell, targets: dict[int, Cell]) -> tuple[int | None, bool]:
    """``(target found, within_one)`` of a declaration of ``declared`` among the targets not yet found
    (``{index: cell}``): the first of them in that cell, or None; and whether one is within one cell."""
    found, near = None, False
    for k, cell in targets.items():
        correct, within_one = verdict(declared, cell)
        if correct and found is None:
            found = k
        near = near or within_one
    return found, near


ScanListener = Callable[[int, float, int, IntArray], None]
"""``listener(drone, time, scans, detections)``: ``scans`` scans of ``drone`` ending at ``time`` were
integrated in its map, detecting at ``detections`` (``(k, 2)`` cells, one row per detection)."""


_Event = tuple[float, float, int, int, Callable[[float], None] | tuple[Action, int, int]]
"""``(end, start, drone, order, payload)`` on the event heap: a drone's action with the scans of its batch
and the scans left (``(action, batch, left)``), or a :meth:`Mission.call_at` callback (drone -1)."""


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
    """The target's cell; a moving target's at the declaration, or at its latest sample when there was none
    (several targets: target 0's)."""
    search_time: float
    """Time of the (``K``-th) declaration, or ``t_max`` if there was none."""
    declared: bool
    """The drones declared a cell (``K`` cells) before ``t_max`` (the paper's success)."""
    declared_cell: Cell | None
    """The cell of the (``K``-th) declaration."""
    declared_by: int | None
    correct: bool
    """The declared cell is the target's cell (at the declaration's time); with several targets, each of the
    ``K`` declarations found a target."""
    within_one: bool
    """The declared cell is the target's cell or one of its 8 neighbours (every declaration, with several)."""
    drones: tuple[DroneLog, ...]
    maps: tuple[ThreatMap, ...] | None = None
    """The drones' final maps, when the world was asked to keep them."""
    target_track: tuple[TrackPoint, ...] | None = None
    """A moving target's ``(time, x, y)`` samples from the start (:class:`TargetWalk`); None when static
    (several targets: target 0's, and all of them in :attr:`target_tracks`)."""
    declarations: tuple[Declaration, ...] = ()
    """Every declaration, in the order made."""
    targets: tuple[Cell, ...] = ()
    """Each target's cell: where it was found, or its latest one when it was not."""
    found_times: tuple[float | None, ...] = ()
    """When each target was found (by a correct declaration), or None."""
    target_tracks: tuple[tuple[TrackPoint, ...], ...] | None = None
    """Each moving target's track; None when the targets are static."""

    @property
    def timed_out(self) -> bool:
        return not self.declared

    @property
    def found(self) -> int:
        """How many targets were found."""
        return sum(time is not None for time in self.found_times)

    @property
    def false_declarations(self) -> int:
        """Declarations of a cell without a target not yet found."""
        return sum(d.target is None for d in self.declarations)

    def row(self) -> dict[str, float]:
        """One flat record (for CSV): outcome and totals over the drones (counts and flags as ints)."""
        cell = self.declared_cell or (-1, -1)
        total = {
            key: sum(getattr(d, key) for d in self.drones)
            for key in ("scans", "flights", "surface_moves", "time_scanning", "time_flying", "time_surface")
        }
        several = {}
        if len(self.found_times) > 1:
            times = sorted(time for time in self.found_times if time is not None)
            several = {
                "targets": len(self.found_times),
                "found": self.found,
                "false_declarations": self.false_declarations,
                # the time to the k-th target found (NaN when fewer were)
                **{f"time_to_{k + 1}": times[k] if k < len(times) else math.nan for k in range(len(self.found_times))},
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
            **several,
        }


@dataclass
class DroneState:
    """One drone of a :class:`Mission`: where it is, what it knows, what it is doing."""

    position: Cell
    threat_map: ThreatMap
    sensor_streams: SensorStreams
    policy_seed: np.random.SeedSequence
    """Seed of this drone's policy stream (so that any driver builds the same policy)."""
    log: DroneLog
    last_action: Action | None = None
    last_flight_length: float | None = None
    busy: bool = False
    """An action is under way; the drone is ready for a new one when this is False."""
    stopped: bool = False
    """The drone can act no more (its last action would run past ``t_max``)."""

    def observation(self, now: float) -> Observation:
        return Observation(
            position=self.position,
            time=now,
            threat_map=self.threat_map,
            last_action=self.last_action,
            last_flight_length=self.last_flight_length,
        )


class Mission:
    """The shared clock, the sea and the drones' sensors; actions come from outside.

    ``submit(i, action)`` starts an action of a ready drone; ``advance()`` processes events in
    time order until some drone is ready again or the mission is over. With ``batch_scans``
    a ``Scan(count)`` is one event (a single drone: scans of a phase then integrate in one
    window update); otherwise each scan is an event of its own, so that drones interleave
    exactly and no drone's work runs past the declaration. Both draw the same random numbers.
    A moving filter integrates the scans of a batch one at a time, each after the prediction of its
    map to that scan's time.
    """

    def __init__(
        self,
        params: SearchParams,
        *,
        seed: int = 0,
        n_drones: int = 1,
        target: Cell | Sequence[Cell] | None = None,
        starts: list[Cell] | None = None,
        record: bool = True,
        batch_scans: bool | None = None,
    ) -> None:
        if isinstance(n_drones, bool) or not isinstance(n_drones, int) or n_drones < 1:
            raise ValueError(f"n_drones={n_drones!r} is out of range: n_drones must be an integer >= 1")
        if starts is not None and len(starts) != n_drones:
            raise ValueError(f"starts has {len(starts)} cells: starts must give one cell per drone ({n_drones})")
        self.params = params
        self.seed = int(seed)
        self.record = record
        if batch_scans and n_drones > 1:
            # a batch started before another drone's declaration could hold an earlier one
            raise ValueError("batch_scans=True needs n_drones=1: drones of a team scan one scan per event")
        self.batch_scans = n_drones == 1 if batch_scans is None else batch_scans
        self.sensor = Sensor(params)
        scenario, streams = mission_seeds(self.seed, n_drones)
        scenario_rng = np.random.default_rng(scenario)
        self._targets = _target_cells(params, target) if target is not None else _random_targets(scenario_rng, params)
        self._target = self._targets[0]
        self.walks = (
            [
                TargetWalk(params, cell, np.random.default_rng(walk_seed(self.seed, k)))
                for k, cell in enumerate(self._targets)
            ]
            if params.target_moves
            else None
        )
        """Each target's walk when the targets move (``target_D > 0`` or a drift), else None."""
        self.walk = None if self.walks is None else self.walks[0]
        """Target 0's walk (the only one with one target), or None."""
        if starts is None:
            starts = [_random_cell(scenario_rng, params) for _ in range(n_drones)]
        self.drones: list[DroneState] = []
        for i, (sensor_seed, policy_seed) in enumerate(streams):
            start = _cell(params, f"starts[{i}]", starts[i])
            drone = DroneState(
                position=start,
                threat_map=ThreatMap(params),
                sensor_streams=SensorStreams.from_seed(sensor_seed),
                policy_seed=policy_seed,
                log=DroneLog(start=start),
            )
            if record:
                drone.log.path.append((0.0, *start, "start"))
                drone.log.entropy.append((0.0, drone.threat_map.entropy()))
            self.drones.append(drone)
        self.time = 0.0
        self.declaration: tuple[float, int, Cell] | None = None
        """``(time, drone, cell)`` of the declaration that ended the mission (the ``K``-th), or None."""
        self.declarations: list[Declaration] = []
        """Every declaration, in the order made (:class:`Declaration`)."""
        self.found: list[tuple[float, int] | None] = [None] * len(self._targets)
        """``(time, drone)`` at which each target was found, or None."""
        self._declared_target = self._target
        self._declared_cells: set[Cell] = set()
        self._stop_logodds = params.stop_logodds
        self._events: list[_Event] = []
        self._order = itertools.count()
        self._scan_listeners: list[ScanListener] = []
        self._point_listeners: list[Callable[[int, float], None]] = []

    @property
    def target(self) -> Cell:
        """The target's cell: a moving target's at its latest sample (the latest scan's time); target 0's
        when there are several (:attr:`targets`)."""
        return self._target if self.walk is None else self.walk.cell

    @property
    def targets(self) -> list[Cell]:
        """Every target's cell, found or not (a moving one's at its latest sample)."""
        return list(self._targets) if self.walks is None else [walk.cell for walk in self.walks]

    def target_at(self, time: float) -> Cell:
        """The target's cell at ``time`` (:meth:`TargetWalk.cell_at` for a moving target); target 0's."""
        return self._target if self.walk is None else self.walk.cell_at(time)

    def targets_at(self, time: float) -> list[Cell]:
        """Every target's cell at ``time``."""
        return list(self._targets) if self.walks is None else [walk.cell_at(time) for walk in self.walks]

    @property
    def over(self) -> bool:
        """No event can change the outcome any more."""
        return not self._events and not self.ready()

    def ready(self) -> list[int]:
        """Drones waiting for an action."""
        if self.declaration is not None:
            return []
        return [i for i, d in enumerate(self.drones) if not d.busy and not d.stopped]

    def on_scan(self, listener: ScanListener) -> None:
        """Call ``listener(drone, time, scans, detections)`` after each scan event has updated that drone's map."""
        self._scan_listeners.append(listener)

    def on_point(self, listener: Callable[[int, float], None]) -> None:
        """Call ``listener(drone, time)`` at each of a drone's own event points: before a scan ending at
        ``time`` is integrated, and when a flight or surface move ends at ``time``.

        This is where a drone takes in what it has received (the environment's
        :meth:`DronePeer.take_in <comms.peer.DronePeer.take_in>`); a listener may make it declare
        (:meth:`check_declaration`), and the scan is then not made.
        """
        self._point_listeners.append(listener)

    def call_at(self, time: float, callback: Callable[[float], None]) -> None:
        """Run ``callback(time)`` when the clock reaches ``time`` (e.g. a message delivery)."""
        heapq.heappush(self._events, (time, time, -1, next(self._order), callback))

    def check_declaration(self, i: int, now: float) -> None:
        """Declare for drone ``i`` if its map reached ``1 - ε`` (after evidence from elsewhere)."""
        tm = self.drones[i].threat_map
        if tm.logodds.max() >= self._stop_logodds:
            self._declare(i, now)

    def submit(self, i: int, action: Action) -> None:
        """Start ``action`` for ready drone ``i`` at the current time."""
        drone = self.drones[i]
        if drone.busy or drone.stopped or self.declaration is not None:
            raise ValueError(f"drone {i} is not ready for an action")
        p = self.params
        now = self.time
        if isinstance(action, Scan):
            if isinstance(action.count, bool) or not isinstance(action.count, int) or action.count < 1:
                raise ValueError(f"Scan.count={action.count!r} is out of range: count must be an integer >= 1")
            drone.busy = True
            count = min(action.count, scans_that_fit(p, now, p.t_max))
            if count < 1:
                drone.busy, drone.stopped = False, True
                return
            batch = count if self.batch_scans else 1
            heapq.heappush(
                self._events, (now + batch * p.tau0, now, i, next(self._order), (action, batch, count - batch))
            )
            return
        if not isinstance(action, (Fly, SurfaceMove)):
            raise ValueError(f"action={action!r} is not a Scan, Fly or SurfaceMove")
        cell = _cell(p, "action cell", action.cell)
        drone.busy = True
        end = now + travel_time(p, drone.position, type(action)(cell))
        if end > p.t_max:
            drone.busy, drone.stopped = False, True
            return
        heapq.heappush(self._events, (end, now, i, next(self._order), (action, 0, 0)))

    def advance(self) -> list[int]:
        """Process events in time order until a drone is ready or nothing is left; the ready drones."""
        # Events due at the current time (e.g. deliveries of what a scan just sent) go before
        # the ready drones act, so that they act on everything that has happened.
        while self._events and (not self.ready() or self._events[0][0] <= self.time):
            self._process(heapq.heappop(self._events))
        if self.declaration is not None:
            self._events.clear()
        return self.ready()

    def _process(self, event: _Event) -> None:
        end, start, i, _, payload = event
        horizon = self.params.t_max if self.declaration is None else self.declaration[0]
        if not isinstance(payload, tuple):  # a call_at callback (drone -1)
            if end <= horizon:
                self.time = end
                payload(end)
            return
        drone = self.drones[i]
        action, batch, left = payload
        if isinstance(action, Scan):
            self._scan(i, start, batch, left, action, horizon)
            return
        if end > horizon:
            drone.busy = False
            return
        self.time = end
        length = self.params.R0 * math.dist(drone.position, action.cell)
        drone.position = action.cell
        drone.threat_map.predict_to(end)
        if isinstance(action, Fly):
            drone.log.flights += 1
            drone.log.time_flying += end - start
            drone.last_flight_length = length
        else:
            drone.log.surface_moves += 1
            drone.log.time_surface += end - start
        if self.record:
            drone.log.path.append((end, *drone.position, "fly" if isinstance(action, Fly) else "move"))
        drone.last_action = action
        drone.busy = False
        for point in self._point_listeners:
            point(i, end)

    def _scan(self, i: int, start: float, batch: int, left: int, action: Scan, horizon: float) -> None:
        p = self.params
        drone = self.drones[i]
        count = min(batch, scans_that_fit(p, start, horizon))
        if count < 1:
            drone.busy = False
            return
        if self._point_listeners:
            declared = self.declaration
            for point in self._point_listeners:
                point(i, start + count * p.tau0)
            if self.declaration is not declared:  # what the drone received made it declare: no scan
                return
        draws, times = self._sample(drone, start, count)
        # None while no target is found: the paper's one-target scans take the shortest path
        hidden = None if all(found is None for found in self.found) else [0 if f else count for f in self.found]
        report = draws.report(hidden)
        done, stopped = self._integrate(drone, report, count, times, 0)
        while stopped and self.declaration is None:
            self._declare(i, start + done * p.tau0)
            if self.declaration is None and done < count:  # the phase goes on after a declaration of one of K
                # the targets found by now are not seen by the scans left
                shown = hidden or [count] * len(self.found)
                hidden = [min(hide, done) if found else hide for hide, found in zip(shown, self.found, strict=True)]
                report = draws.report(hidden)
                done, stopped = self._integrate(drone, report, count, times, done)
            else:
                stopped = False
        now = start + done * p.tau0
        self.time = max(self.time, now)
        drone.log.scans += done
        drone.log.time_scanning += done * p.tau0
        if self.record:
            drone.log.path.append((now, *drone.position, "scan"))
            drone.log.entropy.append((now, drone.threat_map.entropy()))
        if self._scan_listeners:
            detections = report.cells[report.scan < done]
            for listener in self._scan_listeners:
                listener(i, now, done, detections)
        if self.declaration is not None:
            return
        if left and count == batch:
            step = min(left, batch)
            heapq.heappush(self._events, (now + step * p.tau0, now, i, next(self._order), (action, step, left - step)))
            return
        drone.last_action = action
        drone.busy = False
        if left or count < batch:
            drone.stopped = True

    def _sample(self, drone: DroneState, start: float, count: int) -> tuple[Draws, FloatArray | None]:
        """``count`` scans of ``drone`` from ``start``: what they detect (of every target, found or not, so
        that the draws do not depend on when targets are found), and their times when a target or the
        filter moves (None otherwise). Moving targets are advanced to each scan's time."""
        p = self.params
        targets: list[Cell] | list[IntArray] = self._targets
        if self.walks is None and not p.filter_moves:
            return self.sensor.draw(drone.sensor_streams, drone.position, targets, count), None
        times = start + p.tau0 * np.arange(1, count + 1, dtype=np.float64)
        if self.walks is not None:
            targets = [walk.advance(times) for walk in self.walks]
        return self.sensor.draw(drone.sensor_streams, drone.position, targets, count), times

    def _integrate(
        self, drone: DroneState, report: ScanReport, count: int, times: FloatArray | None, first: int
    ) -> tuple[int, bool]:
        """Integrate scans ``first .. count - 1`` of ``report`` (ending at ``times``, when known): ``(scans
        integrated from the first, stopped at a declaration)``. A static filter integrates them in one window
        update; a moving filter one at a time, each after the prediction of the map to its time."""
        if times is None or not self.params.filter_moves:
            rest = report if first == 0 else _scans_from(report, first)
            done, stopped = drone.threat_map.integrate(drone.position, count - first, rest, self._stop_logodds)
            return first + done, stopped
        return _integrate_predicted(drone, report, times, first, self._stop_logodds)

    def _declare(self, i: int, now: float) -> None:
        """Drone ``i`` declares its map's most likely cell at ``now`` (it reached ``1 - ε``)."""
        tm = self.drones[i].threat_map
        if self.declaration is not None:
            if len(self._targets) == 1 and now < self.declaration[0]:  # an earlier declaration ends it first
                winner = tm.argmax()
                self.declaration = (now, i, winner)
                self._declared_target = self.target_at(now)
                self.declarations[-1] = Declaration(now, i, winner, *judge(winner, {0: self._declared_target}))
                self.found[0] = (now, i) if self.declarations[-1].target is not None else None
            return
        cell, _ = tm.cell_to_declare(self._declared_cells, self._stop_logodds)
        if cell is None:
            return
        unfound = {k: cell for k, cell in enumerate(self.targets_at(now)) if self.found[k] is None}
        found, within_one = judge(cell, unfound)
        self.declarations.append(Declaration(now, i, cell, found, within_one))
        if found is not None:
            self.found[found] = (now, i)
        if len(self.declarations) == len(self._targets):
            self.declaration = (now, i, cell)
            self._declared_target = self.target_at(now)
            for drone in self.drones:
                drone.busy = False
            return
        self._declared_cells.add(cell)
        for drone in self.drones:
            drone.threat_map.clear(cell, -self._stop_logodds)
        if tm.logodds.max() >= self._stop_logodds:
            self._declare(i, now)

    def result(self, keep_maps: bool = False) -> SearchResult:
        """The outcome so far (final once :attr:`over`)."""
        maps = tuple(d.threat_map for d in self.drones) if keep_maps else None
        logs = tuple(d.log for d in self.drones)
        track = None if self.walk is None else tuple(self.walk.track)
        found_cells = {d.target: d.cell for d in self.declarations if d.target is not None}
        outcome = SearchResult(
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
            target_track=track,
            declarations=tuple(self.declarations),
            targets=tuple(found_cells.get(k, cell) for k, cell in enumerate(self.targets)),
            found_times=tuple(None if found is None else found[0] for found in self.found),
            target_tracks=None if self.walks is None else tuple(tuple(walk.track) for walk in self.walks),
        )
        if self.declaration is None:
            return outcome
        now, i, cell = self.declaration
        correct, within_one = verdict(cell, self._declared_target)
        if len(self._targets) > 1:
            correct = all(d.target is not None for d in self.declarations)
            within_one = all(d.within_one for d in self.declarations)
        return dataclasses.replace(
            outcome,
            target=self._declared_target,
            search_time=now,
            declared=True,
            declared_cell=cell,
            declared_by=i,
            correct=correct,
            within_one=within_one,
        )


class World:
    """A sea with one target or ``targets`` (static, or moving: see :class:`Mission`) and ``n_drones``
    independent searchers, each run by a policy.

    ``policy`` names a policy of :data:`swarm.policies.POLICIES`, built per drone with
    ``policy_kwargs`` from the drone's own policy stream. ``target`` is one cell, or ``targets`` distinct
    cells; None draws them uniformly. ``starts=None`` draws each drone's start cell uniformly. ``record``
    keeps paths and entropy traces; ``keep_maps`` returns the final maps in the result. ``batch_scans``
    is :class:`Mission`'s (False: one event, one window update, per scan, as an env stepped scan by scan
    makes them: the same mission, at that cost).
    """

    def __init__(
        self,
        params: SearchParams,
        *,
        seed: int = 0,
        n_drones: int = 1,
        policy: str = "intermittent",
        policy_kwargs: PolicyKwargs | None = None,
        target: Cell | Sequence[Cell] | None = None,
        starts: list[Cell] | None = None,
        record: bool = True,
        keep_maps: bool = False,
        batch_scans: bool | None = None,
    ) -> None:
        self.params = params
        self.seed = int(seed)
        self.keep_maps = keep_maps
        self.mission = Mission(
            params,
            seed=seed,
            n_drones=n_drones,
            target=target,
            starts=starts,
            record=record,
            batch_scans=batch_scans,
        )
        self.target = self.mission.target
        self.drones = self.mission.drones
        self.policies: list[Policy] = [
            make_policy(policy, params, np.random.default_rng(d.policy_seed), **(policy_kwargs or {}))
            for d in self.drones
        ]

    def run(self) -> SearchResult:
        """Simulate the mission to its end and return its outcome."""
        mission = self.mission
        ready = mission.ready()
        while ready:
            for i in ready:
                drone = self.drones[i]
                mission.submit(i, self.policies[i].act(drone.observation(mission.time)))
            ready = mission.advance()
        return mission.result(self.keep_maps)


def _scans_from(report: ScanReport, first: int) -> ScanReport:
    """The scans of ``report`` from scan ``first`` on, numbered from 0."""
    later = report.scan >= first
    return ScanReport(scan=report.scan[later] - first, cells=report.cells[later])


def _integrate_predicted(
    drone: DroneState, report: ScanReport, times: FloatArray, first: int, stop_logodds: float
) -> tuple[int, bool]:
    """:meth:`ThreatMap.integrate` of a moving filter: the scans of ``report`` from ``first`` on (ending at
    ``times``), each after the prediction of the map to its time once ``filter_step`` has passed since the last
    one (:meth:`ThreatMap.predict_to`); the scans between two predictions in one update. Returns ``(scans
    integrated from the first, stopped)``."""
    tm = drone.threat_map
    ends = times.tolist()
    bounds = np.searchsorted(report.scan, np.arange(times.size + 1)).tolist()
    k = first
    while k < len(ends):
        tm.predict_to(ends[k])
        stop = k + 1
        while stop < len(ends) and not tm.prediction_due(ends[stop]):
            stop += 1
        lo, hi = bounds[k], bounds[stop]
        scans = ScanReport(scan=report.scan[lo:hi] - k, cells=report.cells[lo:hi])
        done, stopped = tm.integrate(drone.position, stop - k, scans, stop_logodds)
        if stopped:
            return k + done, True
        k = stop
    return len(ends), False


def _random_cell(rng: np.random.Generator, params: SearchParams) -> Cell:
    x, y = rng.integers(0, params.b, size=2)
    return int(x), int(y)


def _random_targets(rng: np.random.Generator, params: SearchParams) -> list[Cell]:
    """``targets`` distinct cells drawn uniformly (the first as the single target's: the same draws)."""
    cells = [_random_cell(rng, params)]
    while len(cells) < params.targets:
        cell = _random_cell(rng, params)
        if cell not in cells:
            cells.append(cell)
    return cells


def _target_cells(params: SearchParams, target: Cell | Sequence[Cell]) -> list[Cell]:
    """The fixed target cells a user gave: one cell, or ``targets`` distinct cells; ValueError otherwise."""
    try:
        single = np.ndim(target) == 1
    except (TypeError, ValueError):
        raise ValueError(f"target={target!r} is not a cell nor a list of cells") from None
    cells = [_cell(params, "target", target)] if single else [_cell(params, "target", c) for c in target]  # type: ignore[arg-type]
    if len(cells) != params.targets or len(set(cells)) != len(cells):
        raise ValueError(f"target={target!r} gives {len(cells)} cells: give targets={params.targets} distinct cells")
    return cells


def _cell(params: SearchParams, name: str, cell: Cell) -> Cell:
    """``cell`` as two ints on the grid, or ValueError naming ``name``: targets, starts and actions come from
    users, whatever their type."""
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
