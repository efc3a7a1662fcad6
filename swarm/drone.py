"""One drone's life, written once: decide, fly or scan, take in evidence, check the time budget, declare.

A :class:`Drone` knows where it is, its threat map and what it is doing. It does not own a clock: a driver
starts each of its actions (:meth:`Drone.begin`) and tells it when each :class:`Step` of the action has
ended (:meth:`Drone.complete`). Everything outside the drone comes through three small ports:

- a :class:`Sensor`, asked for the :class:`Reading` of a scan batch where the drone is;
- a :class:`Link`, which carries the drone's evidence and intents to the others and hands it what they
  sent (at the drone's own event points: the end of a scan, before it is integrated, and the end of a move);
- a :class:`MissionPort`, the drone's view of the mission: the time horizon, whether the mission is decided,
  the cells known declared, and where a declaration goes.

Three drivers use it, with nothing of their own but the clock and the ports:

- :class:`swarm.world.Mission` drives N drones on one event heap, over a simulated :class:`swarm.sea.Sea`
  (the sensor and the judge of declarations);
- the PettingZoo environment drives the same :class:`~swarm.world.Mission`, the learner's actions as the
  decisions and the drones' peers as their links;
- a drone process (``swarm-search agent``) drives one drone, its sensor the world's scan service, its link
  Zenoh. A user's own sensor or vehicle plugs into the same ports (``examples/custom_sensor_agent.py``).

One step of a scanning action is one scan (a team: drones interleave exactly) or, with ``batch_scans``, the
whole phase (a single drone: one windowed update of its map); both draw the same random numbers.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass, field
from typing import Final, Protocol

import numpy as np

from swarm.actions import Action, Fly, Observation, Scan, SurfaceMove, scans_that_fit, travel_time
from swarm.arrays import FloatArray, IntArray
from swarm.params import SearchParams
from swarm.policies import Policy
from swarm.posterior import new_threat_map
from swarm.sensor import Cell, ScanReport
from swarm.threatmap import ThreatMap


class Reading(Protocol):
    """What a batch of scans sensed (the sensor's answer to :meth:`Sensor.scan`)."""

    def report(self) -> ScanReport:
        """The batch's detections (scan index, cell), every target not found yet reported."""
        ...

    def after_declaration(self, scans: int) -> ScanReport:
        """The batch's detections once a declaration was judged after its first ``scans`` scans: a target it
        found is no longer reported from scan ``scans`` on (several targets, a single drone's batch)."""
        ...


class Sensor(Protocol):
    """A drone's sensor: the simulator's sea, the world's scan service, or a real one."""

    def scan(self, drone: int, position: Cell, start: float, count: int) -> Reading:
        """``count`` scans of ``drone`` at ``position``, the first starting at ``start``."""
        ...


class Link(Protocol):
    """What carries a drone's messages: nothing (:data:`NO_LINK`), the simulated bus, or Zenoh."""

    def departing(self, drone: int, time: float, cell: Cell) -> None:
        """``drone`` starts a flight or a surface move to ``cell`` at ``time`` (its scans here go out now)."""
        ...

    def point(self, drone: int, time: float) -> bool:
        """One of ``drone``'s event points at ``time``: take in what the others sent before it; whether the
        drone's map changed (it may then have to declare)."""
        ...

    def scanned(self, drone: int, time: float, scans: int, report: ScanReport) -> None:
        """``drone`` integrated the first ``scans`` scans of ``report``, ending at ``time``, in its map."""
        ...

    def declaring(self, drone: int, time: float) -> None:
        """``drone`` declared at ``time`` and searches on (a suspect, ``declarers > 1``): its pending scans go
        out now, for the others to confirm from."""
        ...


class MissionPort(Protocol):
    """A drone's view of its mission: the simulator's :class:`~swarm.world.Mission`, or a drone process's."""

    @property
    def decided(self) -> bool:
        """The mission's last declaration has been made: no drone has anything left to do."""
        ...

    @property
    def declared_cells(self) -> Collection[Cell]:
        """The cells the drone knows declared: never declared again (cleared again if they top its map)."""
        ...

    def horizon(self) -> float:
        """The time after which nothing a drone does counts (``t_max``, or the mission's end)."""
        ...

    def declare(self, drone: int, cell: Cell, time: float) -> None:
        """``drone`` declares ``cell`` at ``time``."""
        ...

    def advanced(self, time: float) -> None:
        """A step of a drone ended at ``time`` (the simulator's clock moves on to it)."""
        ...


class _NoLink:
    """The link of a drone alone or of a team that shares nothing."""

    def departing(self, drone: int, time: float, cell: Cell) -> None:
        pass

    def point(self, drone: int, time: float) -> bool:
        return False

    def scanned(self, drone: int, time: float, scans: int, report: ScanReport) -> None:
        pass

    def declaring(self, drone: int, time: float) -> None:
        pass


NO_LINK: Final[Link] = _NoLink()
"""A link that carries nothing."""


@dataclass(frozen=True)
class Step:
    """One event of a drone's action, which its driver lets pass: from ``start`` to ``end``."""

    end: float
    start: float
    action: Action
    scans: int = 0
    """The scans of this step (a scanning action)."""
    left: int = 0
    """The scans of the action after this step."""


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


class Drone:
    """One drone: its position, its threat map, its log, and its life step by step (see the module).

    ``sensor``, ``mission`` and ``link`` are its ports; ``policy`` decides its actions when its driver asks
    it to (:meth:`decide`; a learner's driver decides itself). ``record`` keeps its path and entropy trace.

    ``navigation_map``: a second map that only the drone's own scans update, on which its policy decides (a
    drone of a *hybrid* team: it shares every scan, declares on the fused :attr:`threat_map`, and navigates on
    its own evidence); None (the default): the policy reads :attr:`threat_map`.
    """

    def __init__(
        self,
        params: SearchParams,
        index: int,
        start: Cell,
        *,
        sensor: Sensor,
        mission: MissionPort,
        link: Link = NO_LINK,
        threat_map: ThreatMap | None = None,
        navigation_map: ThreatMap | None = None,
        policy: Policy | None = None,
        batch_scans: bool = False,
        record: bool = False,
    ) -> None:
        self.params = params
        self.index = index
        self.position: Cell = start
        self.threat_map = threat_map if threat_map is not None else new_threat_map(params)
        self.navigation_map = navigation_map
        """The map of the drone's own scans its policy reads, or None (the policy reads :attr:`threat_map`)."""
        self.sensor = sensor
        self.mission = mission
        self.link = link
        self.policy = policy
        self.batch_scans = batch_scans
        """A scanning action is one step (its scans in one window update) rather than one step per scan."""
        self.record = record
        self.log = DroneLog(start=start)
        self.last_action: Action | None = None
        self.last_flight_length: float | None = None
        """Length (a.u.) of the latest flight, None before the first."""
        self.busy = False
        """An action is under way; the drone is ready for a new one when this is False."""
        self.stopped = False
        """The drone can act no more (its next action would run past ``t_max``)."""
        self.recleared = 0
        """Times the map crossed the threshold at a cell known declared, which was cleared again."""
        self.declared: set[Cell] = set()
        """The cells this drone declared (never declared by it again)."""
        self._stop_logodds = params.stop_logodds
        if record:
            self.log.path.append((0.0, *start, "start"))
            self.log.entropy.append((0.0, self.threat_map.entropy()))

    @property
    def ready(self) -> bool:
        """The drone waits for an action."""
        return not self.busy and not self.stopped

    def observation(self, now: float, intents: tuple[tuple[Cell, int], ...] = ()) -> Observation:
        """What its policy sees at ``now`` (``intents``: the destinations the others announced)."""
        return Observation(
            position=self.position,
            time=now,
            threat_map=self.threat_map if self.navigation_map is None else self.navigation_map,
            last_action=self.last_action,
            last_flight_length=self.last_flight_length,
            intents=intents,
        )

    def decide(self, now: float, intents: tuple[tuple[Cell, int], ...] = ()) -> Action:
        """Its policy's next action at ``now``."""
        if self.policy is None:
            raise ValueError(f"drone {self.index} has no policy: its driver decides its actions")
        return self.policy.act(self.observation(now, intents))

    def begin(self, action: Action, now: float) -> Step | None:
        """Start ``action`` at ``now``: its first step, or None when it does not fit in ``t_max`` (the drone
        is then stopped). ValueError for an action that is none, or a drone that is not ready."""
        if self.busy or self.stopped or self.mission.decided:
            raise ValueError(f"drone {self.index} is not ready for an action")
        p = self.params
        if isinstance(action, Scan):
            if isinstance(action.count, bool) or not isinstance(action.count, int) or action.count < 1:
                raise ValueError(f"Scan.count={action.count!r} is out of range: count must be an integer >= 1")
            self.busy = True
            count = min(action.count, scans_that_fit(p, now, p.t_max))
            if count < 1:
                self.busy, self.stopped = False, True
                return None
            batch = count if self.batch_scans else 1
            return Step(now + batch * p.tau0, now, action, batch, count - batch)
        if not isinstance(action, (Fly, SurfaceMove)):
            raise ValueError(f"action={action!r} is not a Scan, Fly or SurfaceMove")
        move = type(action)(on_grid(p, "action cell", action.cell))
        self.link.departing(self.index, now, move.cell)
        self.busy = True
        end = now + travel_time(p, self.position, move)
        if end > p.t_max:
            self.busy, self.stopped = False, True
            return None
        return Step(end, now, move)

    def complete(self, step: Step) -> Step | None:
        """``step`` has ended: its effects, and the action's next step (None: the drone is ready, stopped, or
        the mission is over)."""
        if isinstance(step.action, Scan):
            return self._scanned(step)
        self._moved(step)
        return None

    def check_declaration(self, now: float, announce: bool = True) -> None:
        """Declare the map's most likely cell at ``now`` while the map has reached ``1 - ε`` (after evidence
        from elsewhere, or its own scans) and the mission goes on; a cell known declared that tops the map is
        cleared again instead (:meth:`ThreatMap.cell_to_declare <swarm.threatmap.ThreatMap.cell_to_declare>`).

        A suspect (a declaration others must confirm) sends the drone's pending scans at once, so that the others
        hold the evidence behind it; with ``announce=False`` the caller sends them (a scan step, once its own
        scans are noted: the very scans that made the drone declare)."""
        mission = self.mission
        while not mission.decided:
            known = mission.declared_cells
            if self.declared:  # its own suspects too: the mission holds them, the others confirm them
                known = {*known, *self.declared}
            cell, cleared = self.threat_map.cell_to_declare(known, self._stop_logodds)
            self.recleared += cleared
            if cell is None or not self._corroborated(cell):
                return
            self.declared.add(cell)
            mission.declare(self.index, cell, now)
            if announce and self.params.declarers > 1 and not mission.decided:
                self.link.declaring(self.index, now)

    def _corroborated(self, cell: Cell) -> bool:
        """Whether the drone may declare ``cell``: always with one declarer (the paper's); with more
        (:attr:`~swarm.params.SearchParams.declarers`), once its own scans favour a target there (own evidence
        ``> 0``), so that what others sent alone (a liar's decoy) never declares: the map has reached ``1 - ε``
        there, and the drone's own scans must agree. Until then the cell tops its map, and the drone ends its
        phase and goes to look (:meth:`_to_confirm`). A stricter bar (own evidence ``>= logit(1 - ε)``) only
        makes the confirming drone scan longer: the map's ``1 - ε`` and the second declarer carry the weight."""
        return self.params.declarers == 1 or bool(self.threat_map.own[cell] > 0.0)

    def _to_confirm(self) -> bool:
        """With more than one declarer: whether the map tops ``1 - ε`` at a cell elsewhere that this drone has not
        declared and its own scans do not support yet (another drone's find, or a decoy): it ends its phase, so
        that its policy goes to look at once rather than after the phase."""
        if self.params.declarers == 1 or not self.threat_map.reaches(self._stop_logodds):
            return False
        cell = self.threat_map.argmax()
        if cell == self.position or cell in self.declared or cell in self.mission.declared_cells:
            return False
        return not self._corroborated(cell)

    def _moved(self, step: Step) -> None:
        if step.end > self.mission.horizon():
            self.busy = False
            return
        action = step.action
        assert isinstance(action, (Fly, SurfaceMove))
        self.mission.advanced(step.end)
        length = self.params.R0 * math.dist(self.position, action.cell)
        self.position = action.cell
        self.threat_map.predict_to(step.end)
        duration = step.end - step.start
        if isinstance(action, Fly):
            self.log.flights += 1
            self.log.time_flying += duration
            self.last_flight_length = length
        else:
            self.log.surface_moves += 1
            self.log.time_surface += duration
        if self.record:
            self.log.path.append((step.end, *self.position, "fly" if isinstance(action, Fly) else "move"))
        self.last_action = action
        self.busy = False
        if self.link.point(self.index, step.end):
            self.check_declaration(step.end)

    def _scanned(self, step: Step) -> Step | None:
        p = self.params
        mission = self.mission
        count = min(step.scans, scans_that_fit(p, step.start, mission.horizon()))
        if count < 1:
            self.busy = False
            return None
        decided_before = mission.decided
        suspects = len(self.declared)
        end = step.start + count * p.tau0
        if self.link.point(self.index, end):
            self.check_declaration(end, announce=False)
        if mission.decided and not decided_before:  # what the drone received made it declare: no scan
            return None
        reading = self.sensor.scan(self.index, self.position, step.start, count)
        times = step.start + p.tau0 * np.arange(1, count + 1, dtype=np.float64) if p.filter_moves else None
        report = reading.report()
        done, stopped = self._integrate(report, count, times, 0)
        while stopped and not mission.decided:
            self.check_declaration(step.start + done * p.tau0, announce=False)
            if not mission.decided and done < count:  # the phase goes on after a declaration of one of K
                report = reading.after_declaration(done)
                done, stopped = self._integrate(report, count, times, done)
            else:
                stopped = False
        now = step.start + done * p.tau0
        mission.advanced(now)
        self.log.scans += done
        self.log.time_scanning += done * p.tau0
        if self.record:
            self.log.path.append((now, *self.position, "scan"))
            self.log.entropy.append((now, self.threat_map.entropy()))
        self.link.scanned(self.index, now, done, report)
        if len(self.declared) > suspects and self.params.declarers > 1 and not mission.decided:
            self.link.declaring(self.index, now)  # the suspects of this step, with its own scans
        if mission.decided:
            return None
        interrupted = bool(step.left) and count == step.scans and self._to_confirm()
        if step.left and count == step.scans and not interrupted:
            size = min(step.left, step.scans)
            return Step(now + size * p.tau0, now, step.action, size, step.left - size)
        self.last_action = step.action
        self.busy = False
        if (step.left or count < step.scans) and not interrupted:
            self.stopped = True
        return None

    def _integrate(self, report: ScanReport, count: int, times: FloatArray | None, first: int) -> tuple[int, bool]:
        """Integrate scans ``first .. count - 1`` of ``report`` (ending at ``times`` for a moving filter):
        ``(scans integrated from the first, stopped at a declaration)``. A static filter integrates them in one
        window update; a moving filter one prediction interval at a time, after predicting the map to it."""
        if times is None:
            rest = report if first == 0 else _scans_from(report, first)
            done, stopped = self.threat_map.integrate(self.position, count - first, rest, self._stop_logodds)
        else:
            done, stopped = self._integrate_predicted(self.threat_map, report, times, first, self._stop_logodds)
            done -= first
        if self.navigation_map is not None and done:
            own = _scans_from(report, first) if first else report
            made = ScanReport(scan=own.scan[own.scan < done], cells=own.cells[own.scan < done])
            if times is None:
                self.navigation_map.integrate(self.position, done, made)
            else:
                self._integrate_predicted(self.navigation_map, made, times[first : first + done], 0, math.inf)
        return first + done, stopped

    def _integrate_predicted(
        self, tm: ThreatMap, report: ScanReport, times: FloatArray, first: int, stop_logodds: float
    ) -> tuple[int, bool]:
        """:meth:`ThreatMap.integrate` of a moving filter into ``tm``: the scans of ``report`` from ``first`` on
        (ending at ``times``), each after the prediction of the map to its time once ``filter_step`` has passed
        since the last one (:meth:`ThreatMap.predict_to`); the scans between two predictions in one update,
        stopping at ``stop_logodds``."""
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
            done, stopped = tm.integrate(self.position, stop - k, scans, stop_logodds)
            if stopped:
                return k + done, True
            k = stop
        return len(ends), False


def detected_cells(report: ScanReport, scans: int) -> IntArray:
    """The cells detected by the first ``scans`` scans of ``report``, ``(k, 2)``, one row per detection."""
    return report.cells[report.scan < scans]


def _scans_from(report: ScanReport, first: int) -> ScanReport:
    """The scans of ``report`` from scan ``first`` on, numbered from 0."""
    later = report.scan >= first
    return ScanReport(scan=report.scan[later] - first, cells=report.cells[later])


def on_grid(params: SearchParams, name: str, cell: Cell) -> Cell:
    """``cell`` as two ints on the grid, or ValueError naming ``name``: targets, starts and actions come from
    users, whatever their type."""
    try:
        x, y = (int(v) for v in cell)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={cell!r} is not a cell: give two integers") from None
    if not (0 <= x < params.b and 0 <= y < params.b):
        raise ValueError(f"{name}={cell!r} is out of range: both coordinates must be in [0, {params.b - 1}]")
    return x, y
