"""The drones' links in the environment: each drone's :class:`~comms.wire.peer.DronePeer` over the simulated bus.

:class:`PeerLinks` is the :class:`swarm.drone.Link` of every drone of the environment's
:class:`~swarm.world.Mission`: what a drone sends is broadcast on the :class:`~comms.wire.bus.InProcessBus` at the
mission's time, each copy delivered (held by the receiver's peer) when the bus says it arrives, on the mission's
clock; at its event points a drone takes in what its peer holds, as a drone process does over Zenoh.
"""

from __future__ import annotations

import functools

from comms.wire.bus import Delivery, InProcessBus
from comms.wire.peer import DronePeer, Outgoing
from swarm.drone import detected_cells
from swarm.sensor import Cell, ScanReport
from swarm.world import Mission


class PeerLinks:
    """The links of ``peers`` (one per drone of ``mission``) over ``bus``; ``intents``: a drone announces
    where it goes (:meth:`DronePeer.intent <comms.wire.peer.DronePeer.intent>`) when it leaves for there."""

    def __init__(self, mission: Mission, peers: list[DronePeer], bus: InProcessBus, intents: bool) -> None:
        self.mission = mission
        self.peers = peers
        self.bus = bus
        self.intents = intents

    def departing(self, drone: int, time: float, cell: Cell) -> None:
        if self.mission.drones[drone].position != cell:
            self.send(drone, self.peers[drone].leaving(time))
        if self.intents:
            self.send(drone, [self.peers[drone].intent(time, cell)])

    def point(self, drone: int, time: float) -> bool:
        changed, relays = self.peers[drone].take_in(time)
        self.send(drone, relays)
        return changed

    def scanned(self, drone: int, time: float, scans: int, report: ScanReport) -> None:
        position = self.mission.drones[drone].position
        self.send(drone, self.peers[drone].scanned(time, position, scans, detected_cells(report, scans)))

    def send(self, sender: int, messages: list[Outgoing]) -> None:
        """Broadcast ``messages`` of ``sender`` now; each copy is delivered when the bus says."""
        mission = self.mission
        positions = [d.position for d in mission.drones]
        for message in messages:
            for delivery in self.bus.broadcast(sender, message.data, mission.time, positions, mission.params.R0):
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
        self.peers[delivery.receiver].hear(delivery.data)
