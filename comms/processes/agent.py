"""``agent``: one drone of a mission as its own process over Zenoh.

The drone's knowledge and message rules are its :class:`~comms.wire.peer.DronePeer` (the same the environment's
drones have); this module drives it over a :class:`~comms.net.zenoh_bus.ZenohBus` and a second Zenoh session,
the world link, for the world's queries and the control messages (:mod:`comms.wire.protocol`). The policy is
``--policy`` with :func:`swarm.policies.team_policy_kwargs`, seeded from the mission's seed tree
(:func:`swarm.sea.mission_seeds`), as the simulator seeds it.

At each of its event points (the end of a scan, the end of a move) the drone takes in what the others sent
before it (:meth:`DronePeer.take_in <comms.wire.peer.DronePeer.take_in>`); in lockstep it first waits for the
messages the world counted in its grant. A moving filter predicts the map to the drone's clock there, before
a scan is integrated and at the end of a move, as :class:`~swarm.world.Mission` does.

With several targets (``--targets K``) a declaration does not end the drone's search: it clears the cell in
its own map and goes on; so does a notice from the world of another drone's declaration
(:class:`~comms.wire.protocol.Notice`). A drone never declares a cell it knows declared (it clears it again, as
:class:`~swarm.world.Mission`'s drones do), and stops once it knows of ``K`` declared cells, or at the
world's status.
"""

from __future__ import annotations

import contextlib
import hashlib
import secrets
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Final, TypeVar

import numpy as np
import zenoh

from comms.net.zenoh_bus import CONTROL_CONGESTION, NetworkConfig, ZenohBus
from comms.processes.config import MissionConfig, check_identity
from comms.wire.bus import CommModel
from comms.wire.codec import DecodeError, authenticate
from comms.wire.identity import WORLD, Identity, Roster
from comms.wire.intake import Intake, Refused
from comms.wire.message import Kind, Message, Phase
from comms.wire.peer import DronePeer, Outgoing
from comms.wire.protocol import (
    NO_GRANT,
    NOTICE,
    Grant,
    Notice,
    Start,
    control_key,
    read_grant,
    read_notice,
    read_report,
    read_start,
    run_key,
    seal,
    team_of,
    unseal_from,
    world_key,
)
from swarm.actions import Fly, Scan
from swarm.drone import Drone, Sensor, Step, detected_cells
from swarm.fusion import EvidenceUpdate, ScanBatch
from swarm.policies import make_policy, team_policy_kwargs
from swarm.sea import mission_seeds
from swarm.sensor import Cell, ScanReport
from swarm.threatmap import scan_evidence

_Read = TypeVar("_Read")
"""What a reader takes from a world's reply (:meth:`Agent._query`)."""
QUERY_TIMEOUT: Final = 30.0
"""Seconds an agent waits for the world to answer one query (the world holds the scans of a drone ahead)."""

JOIN_TIMEOUT: Final = 15.0
"""Seconds an agent waits for the world and its peers at start."""

STATUS_QUEUE: Final = 16
"""Authentic statuses kept until the drone looks (the world puts its status a few times); forged ones are
dropped as they arrive and take no room."""
REPLAY: Final = "replay"
"""The reason a notice of a number heard before is refused."""
NOTICE_QUEUE: Final = 64
"""Authentic notices of judged declarations kept until the drone looks (one per declaration of the mission;
forged ones are dropped as they arrive and take no room)."""
STATUS_SETTLE: Final = 1.0
"""Wall seconds an agent still waits for the world's status once the world's token has gone."""
HEARTBEAT: Final = 1.0
"""Wall seconds between two reports of a drone that sends nothing else (a flight in real time), so that the
world, which treats a silent drone as gone, knows it is there."""
POLL: Final = 0.0002
"""Seconds between two looks at a pending query's replies."""


def batches_digest(batches: Sequence[ScanBatch]) -> str:
    """SHA-256 of scan batches (seq, cell, scans, detections, in seq order): equal digests, equal evidence."""
    digest = hashlib.sha256()
    for batch in sorted(batches, key=lambda batch: batch.seq):
        digest.update(struct.pack("<QHHH", batch.seq, *batch.position, batch.scans))
        digest.update(np.ascontiguousarray(batch.detections, dtype="<i8").tobytes())
        digest.update(b";")
    return digest.hexdigest()


class MissionRefused(Exception):
    """The world will not have this drone in its mission (its parameters or policy differ)."""


@dataclass(frozen=True)
class AgentConfig:
    """An agent's configuration: which drone of which mission, its key and its publishing cadence
    (``agent``'s flags but the network's)."""

    mission: MissionConfig
    drone: int
    """This drone's id (``--id``), in ``[0, drones)``."""
    key: bytes | None
    """The mission's key (None: ``--insecure``)."""
    period: float = CommModel.period
    """``--period``: scans made at one cell are published once the oldest is this old."""
    keyframe_every: int = CommModel.keyframe_every
    """``--keyframe-every``: every this many evidence messages is the drone's whole log."""
    identity: Identity | None = None
    """This drone's identity (``--identity`` and ``--roster``; :mod:`comms.wire.identity`): it signs all the drone
    says, and the drone takes only what its sender signed (None: the mission's key alone authenticates)."""

    def __post_init__(self) -> None:
        if not 0 <= self.drone < self.mission.drones:
            raise ValueError(f"--id={self.drone}: must be in [0, {self.mission.drones})")
        if self.identity is not None:
            check_identity(self.identity, self.drone, self.mission.drones, self.key)
        if not self.period >= 0:
            raise ValueError(f"--period={self.period}: must be a number >= 0")
        if isinstance(self.keyframe_every, bool) or not isinstance(self.keyframe_every, int) or self.keyframe_every < 1:
            raise ValueError(f"--keyframe-every={self.keyframe_every}: must be an integer >= 1")

    @property
    def late(self) -> bool:
        """Whether this drone may join after the others started (``--late-drone``)."""
        return self.mission.late_drone == self.drone


@dataclass
class SearchProgress:
    """Where a drone's search stands: its clock, its scans, whether it declared, and the world's status once
    it came (what :meth:`Agent.run` returns)."""

    drone: int
    clock: float = 0.0
    scans: int = 0
    declared: bool = False
    status: dict[str, Any] | None = None


@dataclass
class CatchUp:
    """A drone's catching up and its part in the others': what a late or restarted drone took back when it
    joined, and the logs and copies this drone served on request (printed when it exits)."""

    late: bool = False
    """Whether this drone joins after the others started: it then catches up on their logs."""
    resumed: bool = False
    """Whether the world started this drone where an earlier run of it left off (a restarted process)."""
    caught_up: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Late or restarted drone only: per other origin, the log it fused on joining and what it then held."""
    restored: dict[str, Any] | None = None
    """Restarted drone only: the batches of its earlier run it took back (seq, digest, holders)."""
    keyframes_served: list[dict[str, Any]] = field(default_factory=list)
    """The logs this drone served on request: seq, time and :func:`batches_digest` of each."""
    copies_served: list[dict[str, Any]] = field(default_factory=list)
    """The copies of other drones' batches this drone served on request: origin, seq and digest of each."""


def _start_reader(challenge: str, b: int) -> Callable[[dict[str, Any]], Start | str | None]:
    """The reader of the world's start reply to the exchange ``challenge`` on a ``b x b`` grid: a reply to another
    exchange (a replay), or one that is not a start on this grid, is not taken."""

    def read(obj: dict[str, Any]) -> Start | str | None:
        return read_start(obj, b) if obj.get("challenge") == challenge else None

    return read


class WorldScans:
    """The default sensor of a drone process (:class:`swarm.drone.Sensor`): the world's scan service. The agent
    asks the world for each scan as its step begins (the reply is also its lockstep grant) and holds the
    report here until the drone reads it."""

    def __init__(self) -> None:
        self.held: ScanReport | None = None

    def scan(self, drone: int, position: Cell, start: float, count: int) -> WorldScans:
        return self

    def report(self) -> ScanReport:
        if self.held is None:
            raise RuntimeError("no scan reply held: the world's scan is asked for before the scan step ends")
        return self.held

    def after_declaration(self, scans: int) -> ScanReport:
        # one scan a step: a declaration after it leaves nothing of the step to report
        return self.report()


class Agent:
    """One drone as a process: a :class:`swarm.drone.Drone` with its :class:`~comms.wire.peer.DronePeer` and
    policy, over a :class:`ZenohBus` and a world link (the peer holds the map, fusion and message rules the
    environment's drones have).

    The agent drives its drone step by step on its own clock, and is the drone's
    :class:`~swarm.drone.MissionPort` (the declarations it knows of, its own sent to the world) and its
    :class:`~swarm.drone.Link` (Zenoh). Its sensor is the world's scan service (:class:`WorldScans`), or
    ``sensor``: a drone whose scans come from code of its own (a real sonar's driver), the world then only
    judging the declarations and, in lockstep, granting the steps.
    """

    base_key: bytes | None
    """The mission's key: the start exchange is sealed under it."""
    key: bytes | None
    """This run's key (:func:`comms.wire.protocol.run_key`), learnt in the start exchange; every other message
    is tagged under it (None in an insecure mission)."""
    published: int
    """Evidence and intent messages this drone has published (the world counts them for lockstep)."""
    declarations: list[dict[str, Any]]
    """This drone's declarations (cell and time), in the order made."""
    declared_cells: set[Cell]
    """The cells this drone knows declared (its own declarations and the world's notices): each is cleared
    in its map when it learns of it, and never declared again."""
    notices: Intake[zenoh.Sample, Notice]
    """The world's notices of judged declarations, checked as they arrive (a replay is refused there)."""
    _numbers_heard: set[int]
    """The numbers (:attr:`Notice.number`) of the notices let in, on the link's callback thread alone."""
    notices_taken: list[int]
    """The numbers of the notices taken, in the order taken."""
    statuses: Intake[zenoh.Sample, dict[str, Any]]
    """The world's statuses, checked as they arrive."""
    replies_rejected: int
    """World replies dropped: not authentic, or answering another request."""
    other_mission: str | None
    """Why the world of another mission (same id and key, another seed) refused this drone, if one did."""
    waiting: str | None
    """What this drone is waiting for, if anything (a query, a point's messages, the status, its sessions'
    close): printed when it exits, so that a drone stopped from outside says where it was."""
    peers_gone: set[int]
    """Peers whose liveliness token was up and went while this drone still ran (e.g. a killed drone)."""

    def __init__(self, config: AgentConfig, sensor: Sensor | None = None) -> None:
        self.config = config
        mission = config.mission
        self.params = params = mission.params
        self.base_key, self.key = config.key, None
        self.identity = config.identity
        self.roster: Roster | None = None if config.identity is None else config.identity.roster
        self.id, self.mission = config.drone, mission.id
        # every counter this drone puts on the wire starts at the wall-clock microsecond: the receivers keep
        # what they hold by number, so a restarted drone must start above its previous run's
        first = time.time_ns() // 1000
        self.peer = DronePeer(
            params,
            self.id,
            mission=self.mission,
            key=config.key,
            keyframe_every=config.keyframe_every,
            period=config.period,
            first_seq=first,
            identity=config.identity,
        )
        self.threat_map = self.peer.threat_map
        _, seeds = mission_seeds(mission.seed, mission.drones)
        rng = np.random.default_rng(seeds[self.id][1])
        self.team = team_of(mission.team)
        kwargs = {**team_policy_kwargs(params, mission.team.policy), **self.team["policy_kwargs"]}
        self.world_scans: WorldScans | None = None
        if sensor is None:
            sensor = self.world_scans = WorldScans()
        self.drone = Drone(
            params,
            self.id,
            (0, 0),
            sensor=sensor,
            mission=self,
            link=self,
            threat_map=self.threat_map,
            policy=make_policy(mission.team.policy, params, rng, **kwargs),
        )
        self.query_seq, self.published = first, 0
        self.declarations, self.declared_cells = [], set()
        self._to_put: list[tuple[dict[str, Any], bool]] = []
        self._grant: Grant | None = None
        self.notices = Intake(self._check_notice, NOTICE_QUEUE)
        self._numbers_heard, self.notices_taken = set(), []
        self.progress = SearchProgress(self.id)
        self.world_gone = False
        self.statuses = Intake(self._check_status, STATUS_QUEUE)
        self.replies_rejected, self.other_mission, self.waiting = 0, None, None
        self.peers_seen: set[int] = set()
        self.peers_gone = set()
        self.catch_up = CatchUp(late=config.late)

    # ---- wiring

    def run(self, conf: zenoh.Config, link_conf: zenoh.Config) -> SearchProgress:
        """Join, search and wait for the status; ``link_conf`` opens the world link's session."""
        with contextlib.ExitStack() as stack:
            self.bus = stack.enter_context(ZenohBus(conf, self.mission, self.id, admit=self._admit))
            self.bus.set_keyframe_provider(self._keyframe)
            self.bus.set_copy_provider(self._copy)
            # the world link: a session of its own, since ZenohBus keeps its session to itself
            self.link = stack.enter_context(zenoh.open(link_conf))
            stack.enter_context(self.link.declare_subscriber(world_key(self.mission, "status"), self.statuses))
            stack.enter_context(self.link.declare_subscriber(world_key(self.mission, NOTICE), self.notices))
            self.world_alive = stack.enter_context(
                self.link.liveliness().declare_subscriber(
                    world_key(self.mission, "alive"), zenoh.handlers.RingChannel(16), history=True
                )
            )
            if self._join():
                self._search()
            self._wait_status()
            self.waiting = "close"
        self.waiting = None
        return self.progress

    def _join(self) -> bool:
        """Take the start from the world and wait for the team; False if the mission ended first."""
        deadline = time.monotonic() + JOIN_TIMEOUT
        start = None
        while start is None:
            # what arrives meanwhile is drained (and the world may end the mission before answering:
            # it never answers a drone whose key it does not know)
            if self._receive():
                return False
            if time.monotonic() > deadline:
                if self.other_mission is not None:
                    raise MissionRefused(f"only the world of another mission answered: {self.other_mission}")
                raise TimeoutError("the world did not answer the start query")
            challenge = secrets.token_hex(16)
            reader = _start_reader(challenge, self.drone.params.b)
            start = self._query("start", {"team": self.team, "challenge": challenge}, reader, timeout=5.0)
            if start is None:
                time.sleep(0.1)
        if isinstance(start, str):
            raise MissionRefused(f"the world refused this drone: {start}")
        self.key = None if self.base_key is None else run_key(self.base_key, start.run)
        self.peer.rekey(self.key)
        self.drone.position = start.cell
        self.progress.clock = start.time
        # the world knows where this drone scanned last: an earlier run of it searched, then stopped
        self.catch_up.resumed = not self.catch_up.late and self.progress.clock > 0
        # no wait for the team here: the world answers the starts once it has heard every drone not allowed
        # to be late, and a drone asks for its start only once its bus is up and subscribed
        if self.catch_up.resumed:
            self._take_back()
        if self.catch_up.late or self.catch_up.resumed:
            self._catch_up()
        return self._await_team() if self.config.mission.lockstep else True

    def _await_team(self) -> bool:
        """Lockstep: wait until every other drone's liveliness token is seen (at most :data:`JOIN_TIMEOUT`), so
        that none of this drone's messages goes out before the others' subscriptions have reached its
        session (each declares its token after them). A message lost so would stall the mission: the others
        wait for every message the world counted. False if the mission ended first."""
        others = set(range(self.config.mission.drones)) - {self.id}
        deadline = time.monotonic() + JOIN_TIMEOUT
        while not others <= self.bus.peers():
            if self._receive():
                return False
            if time.monotonic() > deadline:
                raise TimeoutError(f"lockstep: drones {sorted(others - self.bus.peers())} never appeared")
            time.sleep(POLL)
        return True

    def _take_back(self) -> None:
        """Ask the others for their copies of this drone's own batches and take back all they hold.

        A restarted process starts with an empty map; the others hold the batches its earlier run sent,
        and each holder may miss some: the union of their copies is taken back. With identities a copy is
        signed by its holder, not by this drone: a batch is taken back only if two holders' copies hold it
        alike (:func:`_vouched`), so that one liar cannot hand this drone batches it never made.
        """
        copies = {}
        for holder, replies in sorted(self.bus.request_keyframes(timeout=5.0, origin=self.id).items()):
            message = self._first_log(replies, self.id, sender=holder)
            if message is not None:
                copies[holder] = message.update()
        holders = []
        for holder, update in copies.items():
            if self.identity is not None:
                update = _vouched(update, [other for other in copies.values() if other is not update])
            try:
                self.peer.fusion.restore_own(update)
            except ValueError:
                continue
            holders.append(holder)
        if holders:
            log = self.peer.fusion.log
            self.catch_up.restored = {
                "seq": log[-1].seq,
                "batches": len(log),
                "digest": batches_digest(log),
                "holders": holders,
            }

    def _first_log(self, replies: list[bytes], origin: int, sender: int) -> Message | None:
        """The newest of ``replies`` that is a LOG of ``origin`` sent by ``sender`` in this run (tag or signature,
        parameters, mission), if any: anyone may answer a keyframe query, so a reply counts only once it checks,
        and an authentic LOG sent again later (a replay) is older than the holder's own answer."""
        newest = None
        for data in replies:
            message = self.peer.decoder.decode(data)
            wanted = (self.mission, Kind.LOG, origin, sender)
            if message is None or (message.mission, message.kind, message.origin, message.sender) != wanted:
                continue
            # the same batches may go out in two LOGs (nothing new between them): the later one is the answer
            if newest is None or (message.seq, message.time) > (newest.seq, newest.time):
                newest = message
        return newest

    def _catch_up(self) -> None:
        """Request the others' logs and fuse them now: the map a late drone starts from.

        Its clock moves to the latest log's time (it joins the mission now, and the logs are the others'
        present evidence). What it holds of each origin right after is recorded (``caught_up``) with the
        digest of the log, which the origin records too (``keyframes_served``).
        """
        messages = []
        for sender, replies in sorted(self.bus.request_keyframes(timeout=5.0).items()):
            message = None if sender == self.id else self._first_log(replies, sender, sender)
            if message is not None:
                messages.append(message)
        if messages:
            self.progress.clock = max(self.progress.clock, max(message.time for message in messages))
        for message in messages:
            self.peer.fusion.receive(message.update())
            held = self.peer.fusion.evidence_of(message.origin)
            assert held is not None
            logged = np.zeros(self.params.C)
            for batch in message.batches:
                evidence = scan_evidence(self.threat_map.model, batch.position, batch.scans, batch.detections)
                logged.reshape(self.params.b, self.params.b)[evidence.region] += evidence.window
                logged.reshape(self.params.b, self.params.b)[tuple(evidence.far_cells.T)] += evidence.far_values
            self.catch_up.caught_up[str(message.origin)] = {
                "seq": message.seq,
                "time": message.time,
                "digest": batches_digest(message.batches),
                "batches": len(message.batches),
                "held_batches": self.peer.fusion.batches_of(message.origin),
                "max_abs_diff": float(np.max(np.abs(held - logged))),
            }
        self.drone.check_declaration(self.progress.clock)
        self._put_declarations()

    def _query(
        self,
        what: str,
        payload: dict[str, Any],
        read: Callable[[dict[str, Any]], _Read | None],
        timeout: float = QUERY_TIMEOUT,
    ) -> _Read | None:
        """What ``read`` takes from the world's authentic reply to the ``what`` query ``payload`` (None if none
        that ``read`` takes came in ``timeout``)."""
        self.query_seq += 1
        req = self.query_seq
        key = self.base_key if what == "start" else self.key
        # set until the answer is in: a drone stopped meanwhile (SIGTERM) reports the query it was in
        self.waiting = f"query {what}"
        # every queryable on the key is asked, and the first reply the key authenticates is kept: anyone on
        # the network may declare a queryable there
        replies = self.link.get(
            world_key(self.mission, what, self.id),
            payload=seal({**payload, "kind": what, **self._signature(), "req": req}, key, self.identity),
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
            timeout=timeout,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        reply = self._first_reply(replies, what, key, req, read)
        self.waiting = None
        return reply

    def _first_reply(
        self,
        replies: zenoh.Handler[zenoh.Reply],
        what: str,
        key: bytes | None,
        req: int,
        read: Callable[[dict[str, Any]], _Read | None],
    ) -> _Read | None:
        """What ``read`` takes from the first of ``replies`` that ``key`` authenticates as the answer to request
        ``req`` and that ``read`` takes (None if the stream ends without one, or the mission ends first)."""
        while True:
            try:
                reply = replies.try_recv()
            except zenoh.ZError:  # the stream has ended (every reply in, or the timeout)
                return None
            if reply is None:
                # a query can outlive the world's loop (it arrived as the world ended): the status or the
                # world's token going ends the wait, not the query's timeout
                if self._world_over():
                    return None
                # the world may hold this query a while: keep answering keyframe queries meanwhile
                self.bus.serve()
                time.sleep(POLL)
                continue
            if reply.ok is None:
                continue
            obj = unseal_from(
                reply.ok.payload.to_bytes(), key, self.mission, self.id, f"{what}-reply", self.roster, WORLD
            )
            if obj is not None and obj.get("req") == req:
                if obj.get("other_mission") is True:
                    # the world of another mission under this id and key: ours may answer still
                    self.other_mission = str(obj.get("refused"))
                    continue
                taken = read(obj)
                if taken is not None:
                    return taken
            self.replies_rejected += 1

    def _copy(self, origin: int) -> bytes | None:
        update = self.peer.fusion.copy_of(origin, self.progress.clock)
        if update is None:
            return None
        self.catch_up.copies_served.append(
            {"origin": origin, "seq": update.seq, "digest": batches_digest(update.batches)}
        )
        return self.peer.copy_of(origin, self.progress.clock)

    def _keyframe(self) -> bytes | None:
        data = self.peer.keyframe(self.progress.clock)
        if data is not None:
            log = self.peer.fusion.log
            served = {"seq": log[-1].seq, "time": self.progress.clock, "digest": batches_digest(log)}
            self.catch_up.keyframes_served.append(served)
        return data

    # ---- receiving

    def _receive(self) -> bool:
        """Drain the bus (what arrives is held by the peer) and the world link; whether the mission is over."""
        if not self._keyless():
            # until the run's key is known, what the peers send waits in the bus (a peer may start first)
            for channel, sender, data in self.bus.drain():
                self._hear(channel, sender, data)
        over = self._world_over()
        peers = self.bus.peers()
        self.peers_gone |= self.peers_seen - peers
        self.peers_seen |= peers
        return over

    def _hear(self, channel: str, sender: int, data: bytes) -> None:
        """What arrived from drone ``sender`` on ``channel``: held by the peer (which checks it)."""
        self.peer.hear(data)

    def _world_over(self) -> bool:
        """Take in what the world link holds (notices, statuses, the world's token); whether the mission is over."""
        # the notices before the status: the world puts each notice before its status
        for notice in self.notices.drain():
            self._take_notice(notice)
        for status in self.statuses.drain():
            self.progress.status = status
        while (sample := self.world_alive.try_recv()) is not None:
            self.world_gone = sample.kind == zenoh.SampleKind.DELETE
        return self.progress.status is not None or self.world_gone

    def _keyless(self) -> bool:
        """Whether this drone is in a keyed mission but has not learnt the run's key yet (before its start)."""
        return self.key is None and self.base_key is not None

    def _admit(self, data: bytes) -> None:
        """On the bus's callback thread: refuse a message the run's key does not authenticate. Before the key is
        known nothing can be checked: what comes waits, bounded per sender, and is checked when heard."""
        if self._keyless():
            return
        try:
            authenticate(data, key=self.key, max_bytes=self.peer.decoder.max_bytes, roster=self.roster)
        except DecodeError as error:
            raise Refused(error.reason) from None

    def _check_status(self, sample: zenoh.Sample) -> tuple[int, dict[str, Any]]:
        """On the link's callback thread: the world's status if authentic under the run's key (in a keyed mission
        nothing is a status before that key is known: an untagged one is forged)."""
        if self._keyless():
            raise Refused("before_start")
        status = unseal_from(sample.payload.to_bytes(), self.key, self.mission, None, "status", self.roster, WORLD)
        if status is None:
            raise Refused("unauthentic")
        return 0, status

    def _check_notice(self, sample: zenoh.Sample) -> tuple[int, Notice]:
        """On the link's callback thread: the world's notice if authentic under the run's key, a declaration of
        this mission's grid and team, and of a number not heard before (nothing is one before that key is
        known). A replay (an authentic notice put again) is refused here, so that replays take no room."""
        if self._keyless():
            raise Refused("before_start")
        notice = read_notice(
            sample.payload.to_bytes(), self.key, self.mission, self.params.b, self.config.mission.drones, self.roster
        )
        if notice is None:
            raise Refused("unauthentic")
        if notice.number in self._numbers_heard:
            raise Refused(REPLAY)
        self._numbers_heard.add(notice.number)
        return 0, notice

    def _take_notice(self, notice: Notice) -> None:
        """The world judged a declaration: its cell is cleared, unless this drone knew it declared already."""
        self.notices_taken.append(notice.number)
        self._learn_declared(notice.cell)

    def _learn_declared(self, cell: Cell) -> None:
        """``cell`` is declared: cleared in the map, as :class:`~swarm.world.Mission` clears it in every
        drone's, and never declared again (the drone stops once it knows of ``K`` declared cells)."""
        if cell in self.declared_cells:
            return
        self.declared_cells.add(cell)
        if not self._finished():
            self.threat_map.clear(cell, -self.peer.stop_logodds)

    def _finished(self) -> bool:
        """Whether this drone knows of as many declared cells as the mission has targets: the mission ends at
        the declaration of the last of them. A declaration that needs other drones' (``declarers > 1``) may
        leave a suspect: the drone then searches on until the world's status says the mission is over."""
        return self.params.declarers == 1 and len(self.declared_cells) >= self.params.targets

    # ---- the drone's mission port (swarm.drone.MissionPort)

    @property
    def decided(self) -> bool:
        return self._finished()

    def horizon(self) -> float:
        return self.params.t_max

    def advanced(self, at: float) -> None:
        """Nothing: the agent moves its clock on before it tells the drone a step has ended."""

    def declare(self, drone: int, cell: Cell, at: float) -> None:
        """The drone declares ``cell`` at ``at``: cleared in its map (unless it is the mission's last), and
        sent to the world once the drone's step is over (:meth:`_put_declarations`), after the scan's
        evidence, as the simulator's drones send it."""
        x, y = cell
        self.progress.declared = True
        # where the drone is as it declares: the world's declaring distance (it knows no drone's position)
        declaration = {"x": x, "y": y, "time": at, "at": list(self.drone.position)}
        self.declarations.append(declaration)
        self._learn_declared(cell)
        self._to_put.append((declaration, self._finished()))

    def _put_declarations(self) -> None:
        """Send the world the declarations the drone made in its last step; the scans behind the mission's last
        declaration go out with it, as the simulator's do (after another, the search goes on and they go out
        as they would have)."""
        for declaration, last in self._to_put:
            if last:
                self._send(self.peer.declaring(self.progress.clock))
            self.link.put(
                control_key(self.mission, self.id, "declare"),
                seal({"kind": "declare", **self._signature(), **declaration}, self.key, self.identity),
                congestion_control=CONTROL_CONGESTION,
            )
        self._to_put.clear()

    # ---- the drone's link (swarm.drone.Link)

    def declaring(self, drone: int, at: float) -> None:
        self._send(self.peer.declaring(at))

    def departing(self, drone: int, at: float, cell: Cell) -> None:
        if cell != self.drone.position:
            self._send(self.peer.leaving(at))
        self._send([self.peer.intent(at, cell)])

    def point(self, drone: int, at: float) -> bool:
        """One of this drone's event points (the end of a scan or of a move), at its clock: take in what
        the others sent before it, as :class:`~comms.wire.peer.DronePeer` and the simulator do.

        In lockstep, the world's grant of the step (its reply) gives ``need``: per other drone, how many
        messages it had published when the grant was made; and with several targets ``notices``: how many
        notices it had put. They are waited for, so that every message made before this point is held and
        every declaration made before it cleared.
        """
        wanted, notices = self._grant or NO_GRANT
        over = self._receive()
        deadline = time.monotonic() + QUERY_TIMEOUT
        self.waiting = "point"
        # once the mission is over, what the world counted no longer matters: the drone only stops
        while not over and (
            len(self.notices_taken) < notices
            or any(self.peer.heard.get(drone, 0) < count for drone, count in wanted.items())
        ):
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"lockstep: the messages ({wanted}) and notices ({notices}) the world counted did not all arrive"
                )
            time.sleep(POLL)
            over = self._receive()
        self.waiting = None
        changed, relays = self.peer.take_in(self.progress.clock)
        self._send(relays)
        return changed

    def scanned(self, drone: int, at: float, scans: int, report: ScanReport) -> None:
        self.progress.scans += scans
        self._send(self.peer.scanned(at, self.drone.position, scans, detected_cells(report, scans)))

    def _send(self, messages: list[Outgoing]) -> None:
        for message in messages:
            self.bus.publish(message.channel, message.data)
            if message.kind is not Kind.POSE:
                self.published += 1
            if message.kind in (Kind.PHASE, Kind.LOG):
                self._publish_pose(Phase.SCAN)

    def _publish_pose(self, phase: Phase) -> None:
        """Where this drone is and what it does, to a monitor; its clock and counters, to the world."""
        self._send([self.peer.pose(self.progress.clock, self.drone.position, phase)])
        self._report(done=False)

    # ---- acting

    def _search(self) -> None:
        """Drive the drone: decide, then let each step of the action pass (the world's scan or grant, the
        clock) and tell the drone it has ended, until the mission is over or the time budget spent."""
        drone = self.drone
        while not self._receive() and not self._finished():
            action = drone.decide(self.progress.clock, self.peer.announced())
            step = drone.begin(action, self.progress.clock)
            while step is not None:
                if not self._wait_for(step):
                    return
                step = drone.complete(step)
                self._put_declarations()
                if not isinstance(action, Scan):
                    self._publish_pose(Phase.FLY if isinstance(action, Fly) else Phase.MOVE)
                # between scans, take in what the others sent: they may declare, or their evidence may
                elif self._receive() or self._finished():
                    break
            if drone.stopped:
                return

    def _wait_for(self, step: Step) -> bool:
        """Let ``step`` pass: the world's scan (its reply, the scan's report, is the step's grant) or, in
        lockstep, its grant of the step's end; the clock moved on to the step's end. False when the world
        ended the mission meanwhile."""
        self._grant = None
        if isinstance(step.action, Scan) and self.world_scans is not None:
            x, y = self.drone.position
            request = {"x": x, "y": y, "n": step.scans, "time": step.start, "published": self.published}
            b, drones, scans = self.drone.params.b, self.config.mission.drones, step.scans

            def scan_and_grant(obj: dict[str, Any]) -> tuple[ScanReport, Grant] | None:
                report, grant = read_report(obj, b, scans), read_grant(obj, drones, self.id)
                return None if report is None or grant is None else (report, grant)

            reply = self._step_query("scan", request, scan_and_grant)
            if reply is None:
                return False
            self.world_scans.held, self._grant = reply
            self._advance(step.end)
            return True
        self._advance(step.end)
        if self.config.mission.lockstep:
            drones = self.config.mission.drones
            payload = {"time": self.progress.clock, "published": self.published}
            self._grant = self._step_query("sync", payload, lambda obj: read_grant(obj, drones, self.id))
            return self._grant is not None
        return True

    def _step_query(
        self, what: str, payload: dict[str, Any], read: Callable[[dict[str, Any]], _Read | None]
    ) -> _Read | None:
        """What ``read`` takes from the world's reply to a step's ``what`` query, or None when the world has just
        ended the mission (no answer is normal then: its token goes with it); TimeoutError when it is there and
        does not answer."""
        reply = self._query(what, payload, read)
        if reply is None and not self._world_ended(timeout=2.0):
            raise TimeoutError(f"the world did not answer a {what} query")
        return reply

    def _world_ended(self, timeout: float) -> bool:
        """Whether the status arrives or the world's token goes within ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while not self._receive():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.005)
        # the world puts its status before its token goes, but the two travel apart
        settle = time.monotonic() + STATUS_SETTLE
        while self.progress.status is None and time.monotonic() < settle:
            self._receive()
            time.sleep(0.005)
        return True

    def _advance(self, until: float) -> None:
        """Move the clock on to ``until``, in real time with ``--time-scale``."""
        if self.config.mission.time_scale > 0:
            # in slices, answering keyframe queries between them: a flight in real time can last minutes
            end = time.monotonic() + self.config.mission.time_scale * (until - self.progress.clock)
            beat = time.monotonic() + HEARTBEAT
            while (left := end - time.monotonic()) > 0:
                time.sleep(min(left, 0.05))
                self.bus.serve()
                if time.monotonic() > beat:
                    self._report(done=False)
                    beat = time.monotonic() + HEARTBEAT
        self.progress.clock = until

    def counters(self) -> dict[str, int]:
        decoder = self.peer.decoder
        return {
            "sent": self.bus.counters.messages_sent,
            "received": self.bus.counters.messages_received,
            "accepted": decoder.accepted,
            "rejected": decoder.total_rejected + sum(self.bus.rejected.values()) + self.peer.not_from_origin,
            "overflowed": self.bus.overflowed,
        }

    def _signature(self) -> dict[str, int]:
        return {"mission": self.mission, "drone": self.id}

    def _report(self, done: bool) -> None:
        body = {"kind": "report", **self._signature(), "time": self.progress.clock, "done": done}
        body["published"] = self.published
        if done and self.declarations:
            # the declarations again: the world may see this report first, and must not take "done" without them
            body["declared"] = self.declarations[-1]
            if len(self.declarations) > 1:
                body["declarations"] = self.declarations
        body.update(self.counters())
        self.link.put(
            control_key(self.mission, self.id, "report"),
            seal(body, self.key, self.identity),
            congestion_control=CONTROL_CONGESTION,
        )

    def _wait_status(self) -> None:
        """Tell the world this drone is done, then keep serving until the status comes or the world goes."""
        self._report(done=True)
        self.waiting = "status"
        self._world_ended(timeout=60.0)

    def summary(self) -> dict[str, Any]:
        """The line the agent prints when it exits (launch reads its counters): its progress, its
        declarations and notices with several targets, its peers gone, what it rejected, served and took back."""
        line: dict[str, Any] = {"drone": self.id, "clock": self.progress.clock, "scans": self.progress.scans}
        line.update(published=self.published)
        line.update(declared=self.progress.declared, status_seen=self.progress.status is not None)
        line.update(waiting=self.waiting)
        if self.params.targets > 1:
            line.update(declarations=self.declarations, declared_cells=sorted(self.declared_cells))
            refused = self.notices.rejected
            replayed = refused.pop(REPLAY, 0)
            line.update(notices=self.notices_taken, notices_replayed=replayed)
            line.update(notices_rejected=sum(refused.values()), recleared=self.drone.recleared)
        line.update(peers_gone=sorted(self.peers_gone), excluded=sorted(self.peer.fusion.excluded))
        status_rejected = sum(self.statuses.rejected.values())
        line.update(status_rejected=status_rejected, replies_rejected=self.replies_rejected)
        catch_up = self.catch_up
        line.update(keyframes_served=catch_up.keyframes_served)
        if catch_up.late:
            line.update(late=True, caught_up=catch_up.caught_up)
        if catch_up.resumed:
            line.update(resumed=True, restored=catch_up.restored, caught_up=catch_up.caught_up)
        line.update(copies_served=catch_up.copies_served)
        line.update(self.counters())
        return line


def _vouched(update: EvidenceUpdate, others: Sequence[EvidenceUpdate]) -> EvidenceUpdate:
    """The batches of a holder's copy ``update`` that another holder's copy (``others``) holds identically: a
    copy is signed by its holder, not by the drone whose batches it holds, so one holder alone cannot give a
    restarted drone a batch it never made (with fewer than two holders, nothing is taken back)."""
    seen = {(batch.seq, _batch_digest(batch)) for other in others for batch in other.batches}
    batches = tuple(batch for batch in update.batches if (batch.seq, _batch_digest(batch)) in seen)
    return replace(update, batches=batches)


def _batch_digest(batch: ScanBatch) -> str:
    return batches_digest([batch])


def link_network(network: NetworkConfig) -> NetworkConfig:
    """The network of an agent's world link: ``network`` with each listener on a port the system picks
    (``tcp/127.0.0.1:7447`` -> ``tcp/127.0.0.1:0``): the link's session listens on the bus's interface but
    cannot share its port."""
    return replace(network, listen=tuple(_any_port(endpoint) for endpoint in network.listen))


def _any_port(endpoint: str) -> str:
    """``endpoint`` on a port the system picks (``tcp/127.0.0.1:7447`` -> ``tcp/127.0.0.1:0``)."""
    address, sep, port = endpoint.rpartition(":")
    return f"{address}:0" if sep and port.isdigit() else endpoint
