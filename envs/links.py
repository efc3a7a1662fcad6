"""The drones' links in the environment: each drone's :class:`~comms.wire.peer.DronePeer` over the simulated bus.

:class:`PeerLinks` is the :class:`swarm.drone.Link` of every drone of the environment's
:class:`~swarm.world.Mission`: what a drone sends is broadcast on the :class:`~comms.wire.bus.InProcessBus` at the
mission's time, each copy delivered (held by the receiver's peer) when the bus says it arrives, on the mission's
clock; at its event points a drone takes in what its peer holds, as a drone process does over Zenoh.

:meth:`PeerLinks.build` makes the peers, the bus and the links of a mission, for the environment
(:meth:`ThreatSearchEnv.reset <envs.threat_search.ThreatSearchEnv.reset>`) and for the team runner without
observations (:mod:`envs.team`), which therefore carry the same messages on the same random numbers.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from comms.wire.bus import CommModel, Delivery, InProcessBus
from comms.wire.peer import DronePeer, Outgoing
from swarm.drone import detected_cells
from swarm.sensor import Cell, ScanReport
from swarm.world import Mission


def mission_id(seed: int) -> int:
    """The mission id a mission of seed ``seed`` puts on the wire (u32): messages of another are dropped."""
    return seed & 0xFFFFFFFF


class PeerLinks:
    """The links of ``peers`` (one per drone of ``mission``) over ``bus``; ``intents``: a drone announces
    where it goes (:meth:`DronePeer.intent <comms.wire.peer.DronePeer.intent>`) when it leaves for there."""

    def __init__(self, mission: Mission, peers: list[DronePeer], bus: InProcessBus, intents: bool) -> None:
        self.mission = mission
        self.peers = peers
        self.bus = bus
        self.intents = intents
        self.muted: dict[int, Callable[[Delivery], None]] = {}
        """Drones whose own messages are dropped (liars, :mod:`envs.byzantine`), each with what it is handed
        instead of its peer when a message is delivered to it."""

    @classmethod
    def build(cls, mission: Mission, comm: CommModel, *, intents: bool = False, key: bytes | None = None) -> PeerLinks:
        """The links of every drone of ``mission`` under ``comm``, connected to it: a
        :class:`~comms.wire.peer.DronePeer` per drone on the drone's own map, tagging its messages with ``key``,
        over one :class:`~comms.wire.bus.InProcessBus` whose losses draw from the last of ``n + 2`` children of
        the mission's seed (no other stream of the mission uses it)."""
        n = len(mission.drones)
        streams = np.random.SeedSequence(mission.seed).spawn(n + 2)
        bus = InProcessBus(comm, n, np.random.default_rng(streams[-1]))
        peers = [
            DronePeer(
                mission.params,
                i,
                mission=mission_id(mission.seed),
                key=key,
                threat_map=drone.threat_map,
                keyframe_every=comm.keyframe_every,
                period=comm.period,
                relay=comm.relay,
            )
            for i, drone in enumerate(mission.drones)
        ]
        links = cls(mission, peers, bus, intents)
        mission.connect(links)
        return links

    def counters(self) -> dict[str, float]:
        """The team's message counters a Monte Carlo row carries, in its order: totals over the drones, the
        longest wait of one message for a transmitter, and the copies the peers' decoders rejected."""
        links = self.bus.counters
        return {
            "messages_sent": sum(c.messages_sent for c in links),
            "messages_received": sum(c.messages_received for c in links),
            "messages_lost": sum(c.messages_lost for c in links),
            "bytes_sent": sum(c.bytes_sent for c in links),
            "frames_sent": sum(c.frames_sent for c in links),
            "messages_refused": sum(c.messages_refused for c in links),
            "queue_delay": sum(c.queue_delay for c in links),
            "max_queue_delay": max(c.max_queue_delay for c in links),
            "messages_rejected": sum(p.decoder.total_rejected for p in self.peers),
        }

    def declared(self) -> None:
        """After the mission's final declaration: the declarer's last scans go out as a drone process's do,
        every copy handed over at once (:meth:`hand_over`: the clock has stopped)."""
        assert self.mission.declaration is not None, "the mission has no declaration yet"
        now, i, _ = self.mission.declaration
        if i not in self.muted:
            self.hand_over(i, self.peers[i].declaring(now), now)

    def departing(self, drone: int, time: float, cell: Cell) -> None:
        if self.mission.drones[drone].position != cell:
            self.send(drone, self.peers[drone].leaving(time))
        if self.intents:
            self.send(drone, [self.peers[drone].intent(time, cell)])

    def declaring(self, drone: int, time: float) -> None:
        self.send(drone, self.peers[drone].declaring(time))

    def point(self, drone: int, time: float) -> bool:
        changed, relays = self.peers[drone].take_in(time)
        self.send(drone, relays)
        return changed

    def scanned(self, drone: int, time: float, scans: int, report: ScanReport) -> None:
        position = self.mission.drones[drone].position
        self.send(drone, self.peers[drone].scanned(time, position, scans, detected_cells(report, scans)))

    def send(self, sender: int, messages: list[Outgoing]) -> None:
        """Broadcast ``messages`` of ``sender`` now (nothing if ``sender`` is muted); each copy is delivered when
        the bus says."""
        if sender not in self.muted:
            self.inject(sender, messages, self.mission.time)

    def mute(self, drone: int, hear: Callable[[Delivery], None]) -> None:
        """Drop every message ``drone``'s own peer would send from now on, and hand what is delivered to it to
        ``hear`` instead (a liar: it puts only what it forges, by :meth:`inject`)."""
        self.muted[drone] = hear

    def inject(self, sender: int, messages: list[Outgoing], now: float) -> None:
        """Broadcast ``messages`` as ``sender``'s at ``now``, muted or not."""
        for message in messages:
            self.inject_bytes(sender, message.data, now)

    def inject_bytes(self, sender: int, data: bytes, now: float) -> None:
        """Broadcast the bytes ``data`` from ``sender``'s transmitter at ``now``; each copy is delivered when the
        bus says."""
        mission = self.mission
        positions = [d.position for d in mission.drones]
        for delivery in self.bus.broadcast(sender, data, now, positions, mission.params.R0):
            mission.call_at(delivery.time, functools.partial(self.deliver, delivery))

    def hand_over(self, sender: int, messages: list[Outgoing], now: float) -> None:
        """Broadcast ``messages`` of ``sender`` at ``now`` and hand every copy over at once (the clock has
        stopped: the mission is over)."""
        positions = [d.position for d in self.mission.drones]
        for message in messages:
            for delivery in self.bus.broadcast(sender, message.data, now, positions, self.mission.params.R0):
                self.deliver(delivery, now)

    def deliver(self, delivery: Delivery, now: float) -> None:
        self.bus.delivered(delivery)
        hear = self.muted.get(delivery.receiver)
        if hear is None:
            self.peers[delivery.receiver].hear(delivery.data)
        else:
            hear(delivery)
