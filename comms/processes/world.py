"""``world``: the sea, the targets and every drone's sensor of a mission over Zenoh, and its judge.

The world holds the simulator's :class:`swarm.sea.Sea` (the same seed layout: targets, starts, each drone's
sensor streams, each moving target's walk), answers the drones' start, scan and sync queries
(:mod:`comms.wire.protocol`), judges the declarations with the sea's judge and publishes the outcome.

As in :class:`~swarm.world.Mission`, a scan reports every target not found yet, a moving one where its walk
is at the scan's time on the scanning drone's clock; the mission ends at the ``K``-th declaration
(``--targets K``), each judged at its time against the targets not found yet. A declaration of a cell
declared before (a drone that had not heard of it yet) is not judged again. While the mission goes on, the
world tells the team of each declaration it judged (:class:`~comms.wire.protocol.Notice`), and each drone
clears that cell in its map.

Each drone's clock is its own: a scan takes ``tau0``, a flight or a surface move its length over the
speed, and ``--time-scale`` seconds of wall time pass per unit of simulated time (0: as fast as possible).
The world knows each drone's clock from its queries and reports.

- Free-running (the default): it holds the scan queries of a drone whose clock is more than ``--max-lead``
  ahead of the slowest drone's, so that the drones interleave about as the simulator's events do however
  the processes are scheduled.
- ``--lockstep``: it grants a drone's step (a scan, or a sync at the end of a move) only once every other
  drone has published everything it will send before that step's end, and tells it how many messages
  each has published (``need``): conservative synchronisation. A mission of processes is then the
  simulator's, bit for bit (search time, declared cell, number of messages; ``benchmarks/bench_launch.py
  --lockstep``), static or moving targets, one or several (each drone waits, before its first point past
  a declaration, for the world's notice of it: :meth:`WorldService.step`).

It judges the declarations in time order, each once every live drone's clock has passed it (or after a
grace period): a drone cannot win on wall time.
"""

from __future__ import annotations

import collections
import contextlib
import math
import secrets
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import zenoh

from comms.net.zenoh_bus import CONTROL_CONGESTION
from comms.processes.config import MissionConfig, check_identity
from comms.wire.identity import WORLD, Identity
from comms.wire.intake import Intake, Refused
from comms.wire.protocol import (
    NOTICE,
    Notice,
    alive_key,
    control_key,
    other_mission,
    parse_key,
    reply_to,
    report_json,
    run_key,
    seal,
    team_difference,
    team_of,
    unseal_from,
    world_key,
)
from swarm.params import SearchParams
from swarm.sea import Sea
from swarm.sensor import Cell

QUERY_QUEUE: Final = 64
"""Authentic queries of one kind a drone may have waiting (it has one at a time; more are replays the world
drops in its loop)."""
BARRIER_WAIT: Final = 5.0
"""Wall seconds the start barrier waits, from the first drone heard, for drones never heard."""
STATUS_COPIES: Final = 5
"""How many times the world puts its status (a drone takes the first that checks)."""
SILENCE: Final = 10.0
"""Wall seconds without a message the key authenticates after which a drone is treated as gone."""
JUDGE_GRACE: Final = 10.0
"""Wall seconds the world waits at most, after a declaration arrived, for slower drones' clocks to pass it
(a live drone's clock does pass it, with its next scan query: the wait only guards against a stuck drone)."""
TRACK_POINTS: Final = 1000
"""Most points of the moving targets' tracks, all together, in the outcome (longer tracks are thinned): about
40 kB of the sealed status, far below :data:`~comms.wire.protocol.MAX_SEALED`."""


@dataclass
class DroneRecord:
    """The world's record of one drone: its clock, where it scanned last, what it says it published, its
    counters (from its queries and reports)."""

    clock: float = 0.0
    cell: Cell | None = None
    """Where its latest scan request was made (None before its first)."""
    done: bool = False
    published: int = 0
    """Evidence and intent messages it says it has published (its latest query or report)."""
    report: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class WorldConfig:
    """A world's configuration: the mission, its key and the world's pacing (``world``'s flags but the network's)."""

    mission: MissionConfig
    key: bytes | None
    """The mission's key (None: ``--insecure``)."""
    max_lead: float = 1.0
    """``--max-lead``: how far (simulated time) a drone's clock may run ahead of the slowest awaited drone's."""
    silence: float = SILENCE
    """``--silence``: wall seconds without an authenticated message after which a drone is treated as gone."""
    identity: Identity | None = None
    """The world's identity (``--identity`` and ``--roster``; :mod:`comms.wire.identity`): it signs every reply,
    notice and status, and takes a drone's query or control only if that drone signed it."""

    def __post_init__(self) -> None:
        if self.identity is not None:
            check_identity(self.identity, WORLD, self.mission.drones, self.key)
        if not self.max_lead >= 0:
            raise ValueError(f"--max-lead={self.max_lead}: must be a number >= 0 (inf: never hold)")
        if not self.silence > 0:
            raise ValueError(f"--silence={self.silence}: must be a number of seconds > 0 (inf: never)")


class WorldService:
    """The world's state: the sea (:class:`~swarm.sea.Sea`: the scenario, the sensors, the judge), the drones' clocks
    and the declarations."""

    key: bytes | None
    """The mission's key (None: insecure): the start exchange and the run query are sealed under it."""
    run: bytes
    """This run's nonce, drawn now and given to each drone in its start reply (and to monitors)."""
    run_key: bytes | None
    """Every other message of this run is tagged under it: nothing of another run is valid here."""
    team: dict[str, Any]
    """What the drones must share (:func:`team_of`): an agent that differs is refused at its start."""
    lockstep: bool
    """Grant steps by conservative synchronisation (:meth:`lockstep_bound`) instead of ``max_lead``."""
    max_lead: float
    """How far (simulated time) a drone's clock may run ahead of the slowest awaited drone's."""
    drones: list[DroneRecord]
    # -- who is there
    silence: float
    """Wall seconds after which a drone no message of which the key authenticates is treated as gone,
    whatever liveliness tokens exist (tokens say who might be there; authenticated messages who is)."""
    contact: dict[int, float]
    """Per drone, when (wall clock) the latest message the key authenticates came from it."""
    holding: set[int]
    """Drones with a query held by the world (they are there: they wait for it)."""
    started: float | None
    """When the start barrier opened (None before)."""
    first_heard: float | None
    """When the first message the key authenticates came (the start barrier waits :data:`BARRIER_WAIT`
    from then at most)."""
    last_request: list[int]
    """Per drone, the ``req`` of its latest accepted start or scan query."""
    refused: set[int]
    """Drones whose parameters or policy differed from the mission's: not awaited."""
    late: set[int]
    """Drones that may join late: the mission starts without them, and they are awaited once seen."""
    joining: set[int]
    """Late drones seen but not yet scanning: they are catching up on the others' keyframes, which the
    others serve in their own loops, so the others' scans are not held for them meanwhile."""
    # -- the declarations
    declarations: list[tuple[float, int, Cell]]
    """Every declaration received, ``(time, drone, cell)``, once each, in the order received."""
    declared_from: dict[tuple[float, int, Cell], Cell]
    """Where each declaring drone says it was (its ``at``), for the declaring distance."""
    sea: Sea
    """The targets, every drone's sensor, and the judge of the declarations (:meth:`Sea.judge
    <swarm.sea.Sea.judge>`, the simulator's): what it judged, found and saw repeated."""
    notices: list[Notice]
    """Judged declarations the team has not been told of yet (:func:`run_world` puts them, then empties this)."""
    _settled: set[tuple[float, int, Cell]]
    """Received declarations judged or found repeated."""
    # -- what was dropped
    rejected: int
    """Control messages and queries dropped (bad tag, bad payload, unknown drone)."""
    foreign: int
    """Start queries of drones of another mission sharing this one's id and key (:func:`other_mission`)."""

    def __init__(
        self,
        params: SearchParams,
        seed: int,
        n_drones: int,
        target: Cell | Sequence[Cell] | None,
        max_lead: float = math.inf,
        late: Sequence[int] = (),
        team: dict[str, Any] | None = None,
        lockstep: bool = False,
        key: bytes | None = None,
        silence: float = SILENCE,
        clock: Callable[[], float] = time.monotonic,
        identity: Identity | None = None,
    ) -> None:
        self.params = params
        self.identity = identity
        self.key, self.run = key, secrets.token_bytes(16)
        self.run_key = None if key is None else run_key(key, self.run)
        self.team = team if team is not None else {"params": params.to_dict()}
        self.lockstep, self.max_lead = lockstep, max_lead
        self.sea = Sea(params, seed, n_drones, target)
        self.drones = [DroneRecord() for _ in range(n_drones)]
        self.silence, self._clock = silence, clock
        self.contact, self.holding = {}, set()
        self.started = self.first_heard = None
        self.last_request = [-1] * n_drones
        self.refused, self.late, self.joining = set(), set(late), set()
        self.declarations, self.notices, self.declared_from = [], [], {}
        self._settled = set()
        self.rejected = self.foreign = 0

    @classmethod
    def from_config(cls, config: WorldConfig) -> WorldService:
        """The world of ``config``'s mission."""
        mission = config.mission
        late = () if mission.late_drone is None else (mission.late_drone,)
        return cls(
            mission.params,
            mission.seed,
            mission.drones,
            mission.target,
            max_lead=config.max_lead,
            late=late,
            team=team_of(mission.team),
            lockstep=mission.lockstep,
            key=config.key,
            silence=config.silence,
            identity=config.identity,
        )

    def start(self, drone: int, request: dict[str, Any]) -> dict[str, Any]:
        """Where and when ``drone`` starts: at its start cell at 0, or, if it has scanned before (its
        process was restarted), where it scanned last at its clock; a late drone at its joining time.
        A drone whose parameters or policy (the request's ``team``) differ from the mission's is refused."""
        difference = team_difference(self.team, request.get("team"))
        if difference is not None:
            self.refused.add(drone)
            return {
                "refused": f"its parameters differ from the mission's ({difference})",
                "challenge": request.get("challenge"),
            }
        record = self.drones[drone]
        x, y = self.sea.starts[drone] if record.cell is None else record.cell
        start: dict[str, Any] = {"x": x, "y": y, "b": self.params.b}
        start.update(challenge=request.get("challenge"), run=self.run.hex())
        if drone in self.late or record.cell is not None:
            # it joins the mission at its current time (see :meth:`joined`), not at 0
            start["time"] = record.clock
        if record.cell is not None:
            self.joining.add(drone)
        return start

    def authentic(self, drone: int, what: str, data: bytes, mission: int) -> dict[str, Any] | None:
        """The ``what`` message ``data`` of ``drone`` if its seal checks, else None; changes nothing.

        A start query is sealed under the mission's key; every other query and control under the run's; with
        identities each is signed by ``drone``. Pure, so that it can run as messages arrive, on another thread
        (:class:`comms.wire.intake.Intake`).
        """
        key = self.key if what == "start" else self.run_key
        roster = None if self.identity is None else self.identity.roster
        return unseal_from(data, key, mission, drone, what, roster, drone)

    def request(self, drone: int, what: str, data: bytes, mission: int) -> dict[str, Any] | None:
        """The ``what`` query ``data`` of ``drone``, if authentic and newer than the last; else None.

        A start query carries the drone's ``challenge``. A rejected query is counted in :attr:`rejected` and
        changes nothing else.
        """
        return self.accept(drone, what, self.authentic(drone, what, data, mission))

    def accept(self, drone: int, what: str, obj: dict[str, Any] | None) -> dict[str, Any] | None:
        """The authentic ``what`` query ``obj`` of ``drone`` (see :meth:`authentic`) if newer than the last."""
        req = None if obj is None else obj.get("req")
        if obj is None or not isinstance(req, int) or isinstance(req, bool) or req <= self.last_request[drone]:
            self.rejected += 1
            return None
        if what == "start" and not _is_challenge(obj.get("challenge")):
            self.rejected += 1
            return None
        self.last_request[drone] = req
        self.heard(drone)
        return obj

    def heard(self, drone: int) -> None:
        """A message the key authenticates came from ``drone`` now (a late drone joins with its first)."""
        if drone in self.late and drone not in self.contact:
            self.joining.add(drone)
            clocks = [self.drones[i].clock for i in self.awaited() if i != drone and not self.drones[i].done]
            record = self.drones[drone]
            record.clock = max(record.clock, min(clocks, default=0.0))
        self.contact[drone] = self._clock()
        if self.first_heard is None:
            self.first_heard = self.contact[drone]

    def run_reply(self, request: dict[str, Any]) -> dict[str, Any] | None:
        """The reply to a run query (a monitor's, or anyone's): this run's nonce, with the query's challenge, and
        the mission's roster if it has identities (public keys: a monitor without ``--roster`` learns them)."""
        challenge = request.get("challenge")
        if not _is_challenge(challenge):
            return None
        reply: dict[str, Any] = {"challenge": challenge, "run": self.run.hex()}
        if self.identity is not None:
            reply["roster"] = self.identity.roster.to_dict()
        return reply

    def check_step(self, drone: int, what: str, request: Any) -> tuple[float, float]:
        """``(start, end)`` of a valid scan or sync request (and the drone's clock is at least its start),
        else ValueError. A sync request (lockstep: the drone has reached ``time``) starts and ends there."""
        now = float(request["time"])
        published = request.get("published", 0)
        if not math.isfinite(now) or isinstance(published, bool) or not isinstance(published, int) or published < 0:
            raise ValueError(f"bad {what} request {request!r}")
        if what == "scan":
            x, y, n = int(request["x"]), int(request["y"]), int(request["n"])
            if not (0 <= x < self.params.b and 0 <= y < self.params.b) or not 1 <= n <= 10_000:
                raise ValueError(f"bad scan request {request!r}")
            end = now + n * self.params.tau0
            self.drones[drone].cell = (x, y)
        elif what == "sync" and self.lockstep:
            end = now
        else:
            raise ValueError(f"a {what} request outside lockstep")
        record = self.drones[drone]
        record.clock = max(record.clock, now)
        record.published = max(record.published, published)
        self.joining.discard(drone)
        return now, end

    def lockstep_bound(self, drone: int, pending: dict[int, float], live: set[int], seen: set[int]) -> float:
        """The latest end a step of ``drone`` may have to be granted in lockstep.

        Every other drone still searching has published all it will ever send before the end of its own
        pending step (or, with none pending, before its clock): a step ending no later than the earliest
        of those can be granted, knowing every message made before its end (conservative
        synchronisation). The drones whose steps end earliest are always granted: it never deadlocks.
        """
        others = [i for i in self.awaited(live, seen) if i != drone and not self.drones[i].done]
        return min((pending.get(i, self.drones[i].clock) for i in others), default=math.inf)

    def pending(self) -> list[tuple[float, int, Cell]]:
        """The declarations received and not judged yet, earliest first (at one time, by drone, and one drone's
        in the order it made them: it declares its next cell at once if its map is still at ``1 - ε``)."""
        order = {declaration: k for k, declaration in enumerate(self.declarations)}
        waiting = [declaration for declaration in self.declarations if declaration not in self._settled]
        return sorted(waiting, key=lambda declaration: (declaration[0], declaration[1], order[declaration]))

    def declared_by(self) -> float:
        """The time of the earliest declaration not judged yet (inf: none): in lockstep no step ends after it
        before it is judged, as no event of the simulator's does."""
        pending = self.pending()
        return pending[0][0] if pending else math.inf

    def step(self, drone: int, what: str, request: dict[str, Any]) -> dict[str, Any]:
        """The reply to a granted scan or sync request; in lockstep with ``need``: per other drone, how many
        messages it had published (the drone waits to have heard them all before its step's end), and with
        several targets ``notices``: how many notices the world has put (every one before the grant)."""
        answer = self.scan(drone, request) if what == "scan" else {}
        if what == "sync":
            record = self.drones[drone]
            record.clock = max(record.clock, float(request["time"]))
        if self.lockstep:
            answer["need"] = {str(i): record.published for i, record in enumerate(self.drones) if i != drone}
            if self.params.targets > 1:
                # no step ends past a declaration not judged yet, so the drone clears each declared cell
                # before its first point after the declaration, as the simulator's drones do
                answer["notices"] = len(self.sea.declarations)
        return answer

    def horizon(self, live: set[int], seen: set[int]) -> float:
        """Latest request time served now: ``max_lead`` past the clock of the slowest drone still searching.

        The slowest drone's own request is always within it, so holding the others never deadlocks.
        """
        searching = [i for i in self.awaited(live, seen) if not self.drones[i].done and i not in self.joining]
        return min((self.drones[i].clock for i in searching), default=math.inf) + self.max_lead

    def scan(self, drone: int, request: dict[str, Any]) -> dict[str, Any]:
        """The report of the scans ``request`` (checked by :meth:`check_scan`) asks of ``drone``'s sensor."""
        position = (int(request["x"]), int(request["y"]))
        n = int(request["n"])
        start = float(request["time"])
        record = self.drones[drone]
        record.clock = max(record.clock, start + n * self.params.tau0)
        # as the simulator's: every target is drawn (the numbers do not depend on when targets are found),
        # the found ones are not reported
        return report_json(self.sea.scan(drone, position, start, n).report())

    def declare(self, drone: int, obj: dict[str, Any]) -> None:
        """Take ``drone``'s declaration ``{x, y, time}`` (ValueError if it is not one of this grid); once."""
        x, y, when = obj["x"], obj["y"], obj["time"]
        if not (_on_grid(x, self.params.b) and _on_grid(y, self.params.b)):
            raise ValueError(f"a declaration's cell {(x, y)!r} is not one of the grid")
        if isinstance(when, bool) or not isinstance(when, (int, float)) or not math.isfinite(when) or when < 0:
            raise ValueError(f"a declaration's time {when!r} is not a time")
        declaration = (float(when), drone, (x, y))
        if declaration not in self.declarations:
            self.declarations.append(declaration)
            at = obj.get("at")
            if isinstance(at, list) and len(at) == 2 and all(_on_grid(v, self.params.b) for v in at):
                self.declared_from[declaration] = (at[0], at[1])
        self.drones[drone].clock = max(self.drones[drone].clock, float(when))

    def report(self, drone: int, obj: dict[str, Any]) -> None:
        record = self.drones[drone]
        when = obj.get("time", 0.0)
        if isinstance(when, bool) or not isinstance(when, (int, float)) or not math.isfinite(when):
            raise ValueError(f"a report's time {when!r} is not a time")
        if isinstance(obj.get("declared"), dict):
            self.declare(drone, obj["declared"])
        declarations = obj.get("declarations")
        for declared in declarations if isinstance(declarations, list) else ():
            self.declare(drone, declared)
        record.clock = max(record.clock, float(when))
        record.done = record.done or obj.get("done") is True
        published = obj.get("published", 0)
        if isinstance(published, int) and not isinstance(published, bool) and published >= 0:
            record.published = max(record.published, published)
        # counters only, integers only: the status carries them, and must stay a control object
        record.report = {
            k: obj[k]
            for k in ("sent", "received", "rejected", "accepted", "overflowed")
            if isinstance(obj.get(k), int) and not isinstance(obj[k], bool)
        }

    def outcome(
        self,
        live: set[int],
        seen: set[int],
        force: bool,
        pending: dict[int, float] | None = None,
        overdue: bool = False,
    ) -> dict[str, Any] | None:
        """The status once the mission is decided, else None; ``force`` decides with what is known.

        The declarations are judged in time order (:meth:`_judge`), each once every drone awaited has passed
        its time; ``overdue`` (the grace period is over) judges the earliest one at once. The mission is
        decided at the ``K``-th declaration judged, or once no drone is awaited any more (``t_max``).

        ``pending`` gives the end of each drone's step held by the world (lockstep): such a drone can
        declare no earlier than that.

        ``live`` are the drones whose token is up, ``seen`` those whose token ever was: a drone not yet
        seen is still awaited, a drone seen and gone (e.g. its process killed: on loopback its token goes
        at once) can change nothing any more and is not waited for, and neither is one whose messages the
        key rejects. The status reports the gone drones (``gone`` per drone).
        """
        waiting = [i for i in self.awaited(live, seen) if not self.drones[i].done]
        ahead = pending or {}
        for declaration in self.pending():
            passed = all(max(self.drones[i].clock, ahead.get(i, -math.inf)) >= declaration[0] for i in waiting)
            if not (force or overdue or passed):
                return None
            overdue = False  # the grace is the earliest declaration's: the next ones wait for the clocks again
            self._judge(declaration)
            if self.sea.decided:
                last = self.sea.declarations[-1]
                return self._status(
                    live,
                    seen,
                    search_time=last.time,
                    declared_cell=list(last.cell),
                    found=True,
                    correct=self.sea.correct,
                    within_one=self.sea.within_one,
                    declared_by=last.drone,
                    # from where the declarer says it was (None: it did not say)
                    declaring_distance=None if math.isnan(last.distance) else last.distance,
                    target=self.sea.targets_at(last.time)[0],
                )
        if waiting and not force:
            return None
        return self._status(
            live,
            seen,
            found=False,
            correct=False,
            within_one=False,
            declared_by=None,
            search_time=self.params.t_max,
            target=self.sea.targets[0],
        )

    def _judge(self, declaration: tuple[float, int, Cell]) -> None:
        """Judge the received ``declaration`` as :class:`~swarm.world.Mission` does, at its time against the
        targets not found yet, unless its cell was declared before; the team is told of it (:attr:`notices`)
        unless it is the ``K``-th."""
        self._settled.add(declaration)
        now, by, cell = declaration
        judged = self.sea.declare(now, by, cell, self.declared_from.get(declaration))
        if judged is not None and not self.sea.decided:
            self.notices.append(Notice(len(self.sea.declarations) - 1, by, cell, now))

    def tracks(self) -> list[list[list[float]]] | None:
        """Each moving target's track, ``[time, x, y]`` points from the start (thinned to about
        :data:`TRACK_POINTS` over all the targets, the latest kept), or None when the targets are static."""
        if self.sea.walks is None:
            return None
        out = []
        points = max(2, TRACK_POINTS // len(self.sea.walks))
        for walk in self.sea.walks:
            track = walk.track
            kept = track[:: max(1, math.ceil(len(track) / points))]
            if kept[-1] is not track[-1]:
                kept.append(track[-1])
            out.append([list(point) for point in kept])
        return out

    def awaited(self, live: set[int] | None = None, seen: set[int] | None = None) -> list[int]:
        """The drones the mission waits for: those heard within :attr:`silence` (or with a query held),
        and, until the start barrier has been open that long, those not heard yet (but late ones).

        Nothing a sender without the key does changes it: forged messages are not contact. A drone whose
        liveliness token went (``seen`` and not in ``live``: its process died, which nobody else can fake)
        is not waited for at once; a token alone (anyone can declare one) keeps nobody waited for.
        """
        now = self._clock()
        out = []
        for i in range(len(self.drones)):
            if i in self.refused or (seen is not None and live is not None and i in seen and i not in live):
                continue
            heard = self.contact.get(i)
            if (
                i in self.holding
                or (heard is not None and now - heard <= self.silence)
                or (
                    heard is None
                    and i not in self.late
                    and (self.started is None or now - self.started <= self.silence)
                )
            ):
                out.append(i)
        return out

    def ready(self) -> bool:
        """Whether the start queries are answered: every drone not allowed to be late has been heard (so
        has subscribed), or :data:`BARRIER_WAIT` has passed since the first was (the others may never be:
        a drone with the wrong key, or none at all)."""
        if self.started is None:
            expected = set(range(len(self.drones))) - self.late - self.refused
            first = self.first_heard
            if expected <= set(self.contact) or (first is not None and self._clock() - first > BARRIER_WAIT):
                self.started = self._clock()
        return self.started is not None

    def _status(self, live: set[int], seen: set[int], target: Cell, **fields: Any) -> dict[str, Any]:
        # ``gone``: the drone's token was up and went before the mission was decided (its process died or
        # was cut off); ``alive``: its token is up now
        return {
            **fields,
            "declared_cell": fields.get("declared_cell"),
            "target": list(target),
            **self._targets_status(),
            **({} if (tracks := self.tracks()) is None else {"target_tracks": tracks}),
            "drones": [
                dict(
                    record.report,
                    clock=record.clock,
                    done=record.done,
                    trusted=i in self.contact,
                    refused=i in self.refused,
                    silent=i not in self.holding
                    and (i not in self.contact or self._clock() - self.contact[i] > self.silence),
                    alive=i in live,
                    gone=i in seen and i not in live,
                )
                for i, record in enumerate(self.drones)
            ],
            "rejected": self.rejected,
            "foreign": self.foreign,
            "team": self.team,
        }

    def _targets_status(self) -> dict[str, Any]:
        """With several targets, the status's account of each (``targets``) and of every declaration."""
        if self.params.targets == 1:
            return {}
        found_cells = {d.target: d.cell for d in self.sea.declarations if d.target is not None}
        cells = self.sea.targets
        return {
            "targets": [
                {
                    "cell": list(found_cells.get(k, cells[k])),
                    "found_time": None if found is None else found[0],
                    "found_by": None if found is None else found[1],
                }
                for k, found in enumerate(self.sea.found)
            ],
            "declarations": [
                {"time": d.time, "drone": d.drone, "cell": list(d.cell), "target": d.target, "within_one": d.within_one}
                for d in self.sea.declarations
            ],
            "false_declarations": sum(d.target is None for d in self.sea.declarations),
            "repeated_declarations": self.sea.repeated,
        }


Held = tuple[float, float, str, dict[str, Any], zenoh.Query]
"""A scan or sync query not granted yet: ``(start, end, what, request, query)``."""


def run_world(service: WorldService, conf: zenoh.Config, mission: int, key: bytes | None) -> dict[str, Any]:
    """Serve ``service`` on a session opened with ``conf`` until the mission is decided; its status."""
    with contextlib.ExitStack() as stack:
        session = stack.enter_context(zenoh.open(conf))
        loop = _WorldLoop(service, session, stack, mission, key)
        status = None
        while status is None:
            status = loop.step()
        loop.finish(status)
    return status


class _WorldLoop:
    """:func:`run_world` on its open session: the queryables and subscriptions it declared, the queries it
    holds, the drones' tokens, and one turn of its loop (:meth:`step`)."""

    def __init__(
        self,
        service: WorldService,
        session: zenoh.Session,
        stack: contextlib.ExitStack,
        mission: int,
        key: bytes | None,
    ) -> None:
        self.service, self.session, self.mission, self.key = service, session, mission, key
        n = len(service.drones)
        ring = zenoh.handlers.RingChannel
        # every query and control is checked as it arrives (its seal under the key it needs): what fails is
        # counted and dropped there, so forged ones never take a real one's place in a queue
        self.starts = [self._queries("start", i) for i in range(n)]
        self.steps = {what: [self._queries(what, i) for i in range(n)] for what in ("scan", "sync")}
        for what, query_intakes in (("start", self.starts), *self.steps.items()):
            for i, query_intake in enumerate(query_intakes):
                stack.enter_context(session.declare_queryable(world_key(mission, what, i), query_intake))
        self.runs = stack.enter_context(session.declare_queryable(world_key(mission, "run"), ring(64)))
        self.held_starts: dict[int, tuple[dict[str, Any], zenoh.Query]] = {}
        self.controls = {what: self._controls_of(what) for what in ("declare", "report")}
        for what, control_intake in self.controls.items():
            stack.enter_context(session.declare_subscriber(control_key(mission, "*", what), control_intake))
        self.alive = stack.enter_context(
            session.liveliness().declare_subscriber(alive_key(mission, "*"), ring(1024), history=True)
        )
        stack.enter_context(session.liveliness().declare_token(world_key(mission, "alive")))
        self.live: set[int] = set()
        self.seen: set[int] = set()
        self.judge_by: float | None = None
        self.forced = False  # a declaration was judged before every drone's clock had passed it (the grace was over)
        self.gone = False  # every drone that joined has gone: nobody is left to declare
        # scan and sync queries not granted yet, by drone, oldest first
        self.held: list[collections.deque[Held]] = [collections.deque() for _ in range(n)]
        self.busy = False

    def _queries(self, what: str, drone: int) -> Intake[zenoh.Query, tuple[dict[str, Any], zenoh.Query]]:
        def check(query: zenoh.Query) -> tuple[int, tuple[dict[str, Any], zenoh.Query]]:
            obj = self.service.authentic(drone, what, _query_bytes(query), self.mission)
            if obj is None:
                raise Refused(f"{what}_query")
            return drone, (obj, query)

        return Intake(check, QUERY_QUEUE)

    def _controls_of(self, what: str) -> Intake[zenoh.Sample, tuple[int, dict[str, Any]]]:
        n = len(self.service.drones)

        def check(sample: zenoh.Sample) -> tuple[int, tuple[int, dict[str, Any]]]:
            drone = _drone_of(str(sample.key_expr), n)
            obj = (
                None if drone is None else self.service.authentic(drone, what, sample.payload.to_bytes(), self.mission)
            )
            if drone is None or obj is None:
                raise Refused(what)
            return drone, (drone, obj)

        return Intake(check)

    def step(self) -> dict[str, Any] | None:
        """One turn: take in and answer what came, grant the steps due, judge; the status once decided."""
        self.busy = False
        self._take_starts()
        if self.service.ready():
            self._answer_starts()
        self._answer_runs()
        self._take_steps()
        self._grant_steps()
        self._take_controls()
        self._take_tokens()
        status = self._judge()
        self._put_notices()
        if not self.busy:
            time.sleep(0.0005)
        return status

    def _take_starts(self) -> None:
        # starts are the barrier: no drone begins before the whole team has been heard (and so has
        # subscribed), but for a drone allowed to be late, which catches up on the others' logs when it
        # joins; a query left without a reply is finalized: its requester stops waiting
        for i, intake in enumerate(self.starts):
            for obj, query in intake.drain():
                self.busy = True
                self._take_start(i, obj, query)

    def _take_start(self, i: int, obj: dict[str, Any], query: zenoh.Query) -> None:
        service, mission = self.service, self.mission
        foreign = other_mission(service.team, obj.get("team"))
        if foreign is not None and isinstance(obj.get("req"), int):
            # a drone of another mission under this id and key: told so, and nothing here changes
            # (not its request number, not the drone's presence), so this mission's drone i goes on
            with query:
                refusal = {"refused": foreign, "other_mission": True, "challenge": obj.get("challenge")}
                refused = reply_to(mission, i, "start", obj, refusal)
                query.reply(world_key(mission, "start", i), seal(refused, self.key, service.identity))
            service.foreign += 1
            return
        request = service.accept(i, "start", obj)
        if request is None:
            with query:
                pass
            return
        if i in self.held_starts:
            with self.held_starts.pop(i)[1]:  # the drone asked again: the older query is stale
                pass
        self.held_starts[i] = (request, query)

    def _answer_starts(self) -> None:
        mission = self.mission
        for i, (request, query) in list(self.held_starts.items()):
            self.busy = True
            del self.held_starts[i]
            with query:
                reply = reply_to(mission, i, "start", request, self.service.start(i, request))
                query.reply(world_key(mission, "start", i), seal(reply, self.key, self.service.identity))

    def _answer_runs(self) -> None:
        while (query := self.runs.try_recv()) is not None:
            self.busy = True
            with query:
                asked = unseal_from(_query_bytes(query), None, self.mission, None, kind="run")
                answer = None if asked is None else self.service.run_reply(asked)
                if answer is None:
                    self.service.rejected += 1
                else:
                    run_reply = {**answer, "kind": "run-reply", "mission": self.mission}
                    query.reply(world_key(self.mission, "run"), seal(run_reply, self.key, self.service.identity))

    def _take_steps(self) -> None:
        service = self.service
        for what, step_intakes in self.steps.items():
            for i, intake in enumerate(step_intakes):
                for obj, query in intake.drain():
                    self.busy = True
                    request = service.accept(i, what, obj)  # counts a rejection
                    try:
                        if request is not None:
                            self.held[i].append((*service.check_step(i, what, request), what, request, query))
                            continue
                    except (ValueError, KeyError, TypeError):
                        service.rejected += 1
                    with query:
                        pass

    def _grant_steps(self) -> None:
        service, live, seen = self.service, self.live, self.seen
        service.holding = {i for i, queue in enumerate(self.held) if queue} | set(self.held_starts)
        horizon = service.horizon(live, seen)
        pending = {i: queue[0][1] for i, queue in enumerate(self.held) if queue}
        for i, queue in enumerate(self.held):
            while queue and (
                queue[0][1] <= min(service.lockstep_bound(i, pending, live, seen), service.declared_by())
                if service.lockstep
                else queue[0][0] <= horizon
            ):
                self.busy = True
                _, _, what, request, query = queue.popleft()
                with query:
                    reply = reply_to(self.mission, i, what, request, service.step(i, what, request))
                    query.reply(world_key(self.mission, what, i), seal(reply, service.run_key, service.identity))

    def _take_controls(self) -> None:
        service = self.service
        for what, control_intake in self.controls.items():
            for drone, obj in control_intake.drain():
                self.busy = True
                try:
                    service.heard(drone)
                    (service.declare if what == "declare" else service.report)(drone, obj)
                except (ValueError, KeyError, TypeError):
                    service.rejected += 1

    def _take_tokens(self) -> None:
        n = len(self.service.drones)
        while (sample := self.alive.try_recv()) is not None:
            token_of = _drone_of(str(sample.key_expr), n)
            if token_of is not None:
                (self.live.add if sample.kind == zenoh.SampleKind.PUT else self.live.discard)(token_of)
                self.seen.add(token_of)

    def _judge(self) -> dict[str, Any] | None:
        service = self.service
        if self.judge_by is None and service.pending():
            self.judge_by = time.monotonic() + JUDGE_GRACE
        self.gone = bool(self.seen) and not self.live
        overdue = self.judge_by is not None and time.monotonic() > self.judge_by
        self.forced = self.forced or overdue
        judged = len(service.sea.declarations)
        steps_held = {i: queue[0][1] for i, queue in enumerate(self.held) if queue}
        status = service.outcome(self.live, self.seen, self.gone, steps_held, overdue)
        if len(service.sea.declarations) > judged:
            self.judge_by = None  # the grace of the next declaration runs from now
        return status

    def _put_notices(self) -> None:
        for notice in self.service.notices:
            self.busy = True
            sealed_notice = notice.sealed(self.mission, self.service.run_key, self.service.identity)
            self.session.put(world_key(self.mission, NOTICE), sealed_notice, congestion_control=CONTROL_CONGESTION)
        self.service.notices.clear()

    def finish(self, status: dict[str, Any]) -> None:
        """The mission is over: release the drones still waiting, complete ``status`` and put it."""
        # those whose queries came in meanwhile too (one arriving later still is never answered: its drone
        # stops on the status)
        waiting = [entry[-1] for queue in self.held for entry in queue]
        waiting += [query for _, query in self.held_starts.values()]
        for intake in (*self.starts, *self.steps["scan"], *self.steps["sync"]):
            waiting += [query for _, query in intake.drain()]
        for query in waiting:
            with query:
                pass
        intakes: list[Intake[Any, Any]] = [*self.starts, *self.steps["scan"], *self.steps["sync"]]
        intakes += self.controls.values()
        arrivals = sum(sum(intake.rejected.values()) + intake.overflowed for intake in intakes)
        status.update(
            forced=self.forced or self.gone, mission=self.mission, kind="status", rejected=status["rejected"] + arrivals
        )
        # put a few times: a flood of forged statuses on the key cannot push every copy out of a drone's queue
        sealed = seal(status, self.service.run_key, self.service.identity)
        for _ in range(STATUS_COPIES):
            self.session.put(world_key(self.mission, "status"), sealed, congestion_control=CONTROL_CONGESTION)
            time.sleep(0.05)
        # the put is asynchronous: give it time to leave before the session closes
        time.sleep(0.2)


def _on_grid(value: Any, b: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value < b


def _is_challenge(value: Any) -> bool:
    """A drone's (or a monitor's) challenge: 32 hex digits it drew itself."""
    return isinstance(value, str) and len(value) == 32 and all(c in "0123456789abcdef" for c in value)


def _query_bytes(query: zenoh.Query) -> bytes:
    return query.payload.to_bytes() if query.payload is not None else b""


def _drone_of(key: str, n: int) -> int | None:
    """The drone id of a ``swarm/<M>/drone/<id>/...`` or ``swarm/<M>/alive/<id>`` key, if in [0, n)."""
    try:
        drone = parse_key(key).drone
    except ValueError:
        return None
    return drone if drone < n else None
