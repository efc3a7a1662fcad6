"""Event-driven simulation of N drones searching for one target or several, static or moving.

Each drone (:class:`swarm.drone.Drone`) performs macro-actions with durations (a scan ``τ0``, a flight
``L/V0``, a surface move ``d/v0``) on one shared clock; a :class:`Mission` processes the drones' steps in
order of completion. A drone declares a target when a cell of its map reaches ``P >= 1 - ε``; with one
target (the paper's case) the mission ends at the earliest declaration, or is truncated at ``t_max``.

With ``K = targets > 1`` targets the mission ends at the ``K``-th declaration (or at ``t_max``). The sea
(:class:`swarm.sea.Sea`) judges each declaration at its time: the declared cell holds a target not yet found
(that target is then found: it is marked, and no sensor reports it any more) or it is a false declaration.
Either way every drone hears of it at once and clears the cell in its map (log-odds ``-logit(1 - ε)``); a
drone whose map crosses the threshold again at a declared cell clears it again rather than declaring it
twice (the evidence still in flight there is the found target's). A declaration does not interrupt the
action under way.

:class:`Mission` is the clock, driven from outside (by :class:`World` with policies, or by the PettingZoo
environment with actions); :class:`World` runs a policy per drone to the end of the mission.

A moving target (``target_D > 0`` or a drift, :class:`swarm.sea.TargetWalk`) is advanced to the time of each
scan before the sensor sees it, and a declaration is judged against its cell at the declaration's time. A
moving filter (``filter_D > 0`` or a drift) predicts each drone's map just before each scan is integrated and
at the end of each flight or surface move, before the policy decides
(:meth:`ThreatMap.predict_to <swarm.threatmap.ThreatMap.predict_to>`).

Randomness: ``seed`` feeds a ``numpy.random.SeedSequence`` whose children drive the scenario (target and start
cells), and each drone's sensor and policy (:func:`swarm.sea.mission_seeds`); the target's walk draws from a
child of the scenario's seed (:func:`swarm.sea.walk_seed`), which no other stream uses. A seed reproduces a
run bit for bit, in one process or across processes.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import math
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm.actions import Action
from swarm.arrays import IntArray
from swarm.drone import NO_LINK, Drone, DroneLog, Link, Step, detected_cells
from swarm.params import SearchParams
from swarm.policies import PolicyKwargs, make_policy
from swarm.posterior import new_threat_map
from swarm.sea import Declaration, Sea, TrackPoint
from swarm.sensor import Cell, ScanReport
from swarm.threatmap import ThreatMap

PAPER_TARGET: Cell = (35, 60)
"""The target cell of the paper's demonstration and Monte Carlo runs (section IV)."""


ScanListener = Callable[[int, float, int, IntArray], None]
"""``listener(drone, time, scans, detections)``: ``scans`` scans of ``drone`` ending at ``time`` were
integrated in its map, detecting at ``detections`` (``(k, 2)`` cells, one row per detection)."""


_Event = tuple[float, float, int, int, Callable[[float], None] | Step]
"""``(end, start, drone, order, payload)`` on the event heap: a drone's :class:`~swarm.drone.Step`, or a
:meth:`Mission.call_at` callback (drone -1)."""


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
    def declaring_distance(self) -> float:
        """The declaring drone's distance (a.u.) to its target at the declaration that ended the mission (the
        ``K``-th; :attr:`Declaration.distance <swarm.sea.Declaration.distance>`), NaN when there was none."""
        return self.declarations[-1].distance if self.declared and self.declarations else math.nan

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


class _Links:
    """The link of every drone of a :class:`Mission`: the driver's (:meth:`Mission.connect`), then the
    observers of scans (:meth:`Mission.on_scan`)."""

    def __init__(self, link: Link, listeners: list[ScanListener]) -> None:
        self.link = link
        self.listeners = listeners

    def departing(self, drone: int, time: float, cell: Cell) -> None:
        self.link.departing(drone, time, cell)

    def point(self, drone: int, time: float) -> bool:
        return self.link.point(drone, time)

    def declaring(self, drone: int, time: float) -> None:
        self.link.declaring(drone, time)

    def scanned(self, drone: int, time: float, scans: int, report: ScanReport) -> None:
        self.link.scanned(drone, time, scans, report)
        if self.listeners:
            cells = detected_cells(report, scans)
            for listener in self.listeners:
                listener(drone, time, scans, cells)


class Mission:
    """The shared clock over a :class:`~swarm.sea.Sea` and its drones (:class:`~swarm.drone.Drone`); actions
    come from outside.

    ``submit(i, action)`` starts an action of a ready drone; ``advance()`` processes the drones' steps in time
    order until some drone is ready again or the mission is over. With ``batch_scans`` a ``Scan(count)`` is one
    step (a single drone: scans of a phase then integrate in one window update); otherwise each scan is a step
    of its own, so that drones interleave exactly and no drone's work runs past the declaration. Both draw the
    same random numbers. A moving filter integrates the scans of a batch one at a time, each after the
    prediction of its map to that scan's time. ``keep_own=False``: the drones' maps keep no record of their own
    scans' evidence (:attr:`ThreatMap.own <swarm.threatmap.ThreatMap.own>`), a third less memory, for drivers
    that never read it. ``navigators``: the drones that decide on a map of their own scans alone (their
    :attr:`~swarm.drone.Drone.navigation_map`) while they declare on the fused one.

    The mission is each drone's :class:`~swarm.drone.MissionPort`: a declaration is judged by the sea at once,
    every drone knows of it at once, and the mission's horizon is the final declaration's time.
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
        keep_own: bool = True,
        navigators: Collection[int] = (),
    ) -> None:
        if isinstance(n_drones, bool) or not isinstance(n_drones, int) or n_drones < 1:
            raise ValueError(f"n_drones={n_drones!r} is out of range: n_drones must be an integer >= 1")
        if params.declarers > n_drones:
            raise ValueError(f"declarers={params.declarers} needs as many drones: the mission has {n_drones}")
        if starts is not None and len(starts) != n_drones:
            raise ValueError(f"starts has {len(starts)} cells: starts must give one cell per drone ({n_drones})")
        if batch_scans and n_drones > 1:
            # a batch started before another drone's declaration could hold an earlier one
            raise ValueError("batch_scans=True needs n_drones=1: drones of a team scan one scan per event")
        self.params = params
        self.seed = int(seed)
        self.record = record
        self.sea = Sea(params, self.seed, n_drones, target, starts)
        """The targets, the drones' sensors and the judge of declarations."""
        self.walks = self.sea.walks
        """Each target's walk when the targets move (``target_D > 0`` or a drift), else None."""
        self.walk = None if self.walks is None else self.walks[0]
        """Target 0's walk (the only one with one target), or None."""
        self._links = _Links(NO_LINK, [])
        self.drones: list[Drone] = [
            Drone(
                params,
                i,
                start,
                sensor=self.sea,
                mission=self,
                threat_map=new_threat_map(params, keep_own=keep_own),
                navigation_map=new_threat_map(params, keep_own=False) if i in navigators else None,
                record=record,
                batch_scans=n_drones == 1 if batch_scans is None else batch_scans,
            )
            for i, start in enumerate(self.sea.starts)
        ]
        self.time = 0.0
        self.declaration: tuple[float, int, Cell] | None = None
        """``(time, drone, cell)`` of the declaration that ended the mission (the ``K``-th), or None."""
        self._declared_target = self.sea.targets[0]
        self._stop_logodds = params.stop_logodds
        self._events: list[_Event] = []
        self._order = itertools.count()

    @property
    def batch_scans(self) -> bool:
        """A drone's scanning action is one step (a single drone's phase in one window update)."""
        return self.drones[0].batch_scans

    @batch_scans.setter
    def batch_scans(self, value: bool) -> None:
        for drone in self.drones:
            drone.batch_scans = value

    @property
    def declarations(self) -> list[Declaration]:
        """Every declaration, in the order made (as the sea judged them)."""
        return self.sea.declarations

    @property
    def found(self) -> list[tuple[float, int] | None]:
        """``(time, drone)`` at which each target was found, or None."""
        return self.sea.found

    @property
    def target(self) -> Cell:
        """The target's cell: a moving target's at its latest sample (the latest scan's time); target 0's
        when there are several (:attr:`targets`)."""
        return self.sea.targets[0]

    @property
    def targets(self) -> list[Cell]:
        """Every target's cell, found or not (a moving one's at its latest sample)."""
        return self.sea.targets

    @property
    def decided(self) -> bool:
        """The final declaration has been made (:class:`~swarm.drone.MissionPort`)."""
        return self.declaration is not None

    @property
    def over(self) -> bool:
        """No event can change the outcome any more."""
        return not self._events and not self.ready()

    @property
    def declared_cells(self) -> Collection[Cell]:
        return self.sea.declared_cells

    def horizon(self) -> float:
        return self.params.t_max if self.declaration is None else self.declaration[0]

    def advanced(self, time: float) -> None:
        self.time = max(self.time, time)

    def declare(self, drone: int, cell: Cell, time: float) -> None:
        """``drone`` declares ``cell`` at ``time``: judged by the sea; the ``K``-th ends the mission, any other
        is cleared in every drone's map (:class:`~swarm.drone.MissionPort`). A drone declares where it is (at the
        end of a move, or between scans): the declaration's distance is from its position."""
        if self.sea.declare(time, drone, cell, self._drone(drone).position) is None and cell in self.sea.suspects:
            return  # a suspect: the others confirm it from their own maps, which keep it
        if self.sea.decided:
            self.declaration = (time, drone, cell)
            self._declared_target = self.sea.targets_at(time)[0]
            for each in self.drones:
                each.busy = False
            return
        for each in self.drones:
            each.threat_map.clear(cell, -self._stop_logodds)

    def _drone(self, index: int) -> Drone:
        """The drone of index ``index`` (the ``index``-th, unless a driver kept only some of them)."""
        drones = self.drones
        if index < len(drones) and drones[index].index == index:
            return drones[index]
        return next(drone for drone in drones if drone.index == index)

    def ready(self) -> list[int]:
        """Drones waiting for an action."""
        if self.declaration is not None:
            return []
        return [i for i, d in enumerate(self.drones) if d.ready]

    def connect(self, link: Link) -> None:
        """Carry every drone's messages by ``link`` (the environment's peers over its simulated bus)."""
        self._links.link = link
        self._wire()

    def on_scan(self, listener: ScanListener) -> None:
        """Call ``listener(drone, time, scans, detections)`` after each scan step has updated that drone's map."""
        self._links.listeners.append(listener)
        self._wire()

    def _wire(self) -> None:
        link = self._links if self._links.link is not NO_LINK or self._links.listeners else NO_LINK
        for drone in self.drones:
            drone.link = link

    def call_at(self, time: float, callback: Callable[[float], None]) -> None:
        """Run ``callback(time)`` when the clock reaches ``time`` (e.g. a message delivery)."""
        heapq.heappush(self._events, (time, time, -1, next(self._order), callback))

    def check_declaration(self, i: int, now: float) -> None:
        """Declare for drone ``i`` if its map reached ``1 - ε`` (after evidence from elsewhere)."""
        self.drones[i].check_declaration(now)

    def submit(self, i: int, action: Action) -> None:
        """Start ``action`` for ready drone ``i`` at the current time."""
        step = self.drones[i].begin(action, self.time)
        if step is not None:
            heapq.heappush(self._events, (step.end, step.start, i, next(self._order), step))

    def advance(self) -> list[int]:
        """Process events in time order until a drone is ready or nothing is left; the ready drones."""
        # Events due at the current time (e.g. deliveries of what a scan just sent) go before
        # the ready drones act, so that they act on everything that has happened.
        events = self._events
        # a drone turns ready only as one of its steps ends: one look at the team, then one per step
        anyone_ready = any(drone.ready for drone in self.drones)
        while events and (self.declaration is not None or not anyone_ready or events[0][0] <= self.time):
            end, _, i, _, payload = heapq.heappop(events)
            if isinstance(payload, Step):
                drone = self.drones[i]
                step = drone.complete(payload)
                if step is not None:
                    heapq.heappush(events, (step.end, step.start, i, next(self._order), step))
                anyone_ready = anyone_ready or drone.ready
            elif end <= self.horizon():  # a call_at callback (drone -1)
                self.time = end
                payload(end)
        if self.declaration is not None:
            events.clear()
        return self.ready()

    def result(self, keep_maps: bool = False) -> SearchResult:
        """The outcome so far (final once :attr:`over`)."""
        sea = self.sea
        found_cells = {d.target: d.cell for d in sea.declarations if d.target is not None}
        outcome = SearchResult(
            seed=self.seed,
            target=self.target,
            search_time=self.params.t_max,
            declared=False,
            declared_cell=None,
            declared_by=None,
            correct=False,
            within_one=False,
            drones=tuple(d.log for d in self.drones),
            maps=tuple(d.threat_map for d in self.drones) if keep_maps else None,
            target_track=None if self.walk is None else tuple(self.walk.track),
            declarations=tuple(sea.declarations),
            targets=tuple(found_cells.get(k, cell) for k, cell in enumerate(sea.targets)),
            found_times=tuple(None if found is None else found[0] for found in sea.found),
            target_tracks=None if self.walks is None else tuple(tuple(walk.track) for walk in self.walks),
        )
        if self.declaration is None:
            return outcome
        now, i, cell = self.declaration
        return dataclasses.replace(
            outcome,
            target=self._declared_target,
            search_time=now,
            declared=True,
            declared_cell=cell,
            declared_by=i,
            correct=sea.correct,
            within_one=sea.within_one,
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
        for drone, seed_of_policy in zip(self.drones, self.mission.sea.policy_seeds, strict=True):
            drone.policy = make_policy(policy, params, np.random.default_rng(seed_of_policy), **(policy_kwargs or {}))

    def run(self) -> SearchResult:
        """Simulate the mission to its end and return its outcome."""
        mission = self.mission
        ready = mission.ready()
        while ready:
            for i in ready:
                mission.submit(i, self.drones[i].decide(mission.time))
            ready = mission.advance()
        return mission.result(self.keep_maps)


def simulate(params: SearchParams | None = None, seed: int = 0, **kwargs: Any) -> SearchResult:
    """Run one mission: ``World(params, seed=seed, **kwargs).run()``."""
    return World(params or SearchParams(), seed=seed, **kwargs).run()
