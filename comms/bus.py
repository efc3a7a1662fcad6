"""The in-process bus: the simulated radio links between drones of one mission.

A broadcast from a drone reaches every other drone within ``radius`` of it (a disc comm graph),
each copy lost independently with probability ``loss``, after ``latency`` of simulated time.
The bus carries bytes — the same bytes the Zenoh transport carries, made by the same codec —
and counts what each drone sent and received. It does not keep the clock: it tells its caller
who receives what and when, and the caller delivers at that time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class CommModel:
    """Parameters of the simulated links."""

    radius: float = math.inf
    """Comm radius ``R_comm`` in a.u.: a drone hears the drones within it."""
    loss: float = 0.0
    """Probability that one copy of a message is lost."""
    latency: float = 0.0
    """Delay of every delivery, in simulated time."""
    relay: bool = False
    """Drones forward evidence they receive (multi-hop), once per origin and sequence number."""
    keyframe_every: int = 20
    """Every this many evidence messages of a drone is a full keyframe."""
    period: float = 5.0
    """A drone broadcasts its new evidence after a scan once this much simulated time has passed
    since its previous evidence message (0: after every scan)."""

    def __post_init__(self) -> None:
        if not (isinstance(self.radius, (int, float)) and self.radius > 0):
            raise ValueError(f"radius={self.radius!r} is out of range: radius must be > 0 (inf for no limit)")
        if not (isinstance(self.loss, (int, float)) and 0.0 <= self.loss < 1.0):
            raise ValueError(f"loss={self.loss!r} is out of range: loss must be in [0, 1)")
        if not (isinstance(self.latency, (int, float)) and math.isfinite(self.latency) and self.latency >= 0):
            raise ValueError(f"latency={self.latency!r} is out of range: latency must be finite and >= 0")
        if not (isinstance(self.period, (int, float)) and math.isfinite(self.period) and self.period >= 0):
            raise ValueError(f"period={self.period!r} is out of range: period must be finite and >= 0")
        if isinstance(self.keyframe_every, bool) or not isinstance(self.keyframe_every, int) or self.keyframe_every < 1:
            raise ValueError(f"keyframe_every={self.keyframe_every!r} is out of range: it must be an integer >= 1")


@dataclass(frozen=True)
class Delivery:
    """One copy of a broadcast: who gets which bytes, when."""

    receiver: int
    time: float
    data: bytes


@dataclass
class LinkCounters:
    """What one drone put on and took from the bus."""

    messages_sent: int = 0
    bytes_sent: int = 0
    messages_received: int = 0
    bytes_received: int = 0
    messages_lost: int = 0
    """Copies addressed to this drone that the link lost."""


@dataclass
class InProcessBus:
    """Broadcast medium of ``n_drones`` drones under ``model``, lossy through ``rng``."""

    model: CommModel
    n_drones: int
    rng: np.random.Generator
    counters: list[LinkCounters] = field(init=False)

    def __post_init__(self) -> None:
        self.counters = [LinkCounters() for _ in range(self.n_drones)]

    def broadcast(
        self, sender: int, data: bytes, now: float, positions: list[tuple[int, int]], R0: float = 1.0
    ) -> list[Delivery]:
        """Send ``data`` from ``sender`` at ``now``; the copies that will arrive (in receiver order).

        ``positions`` are the drones' cells at ``now`` (grid period ``R0``) and set who is in range.
        """
        out = self.counters[sender]
        out.messages_sent += 1
        out.bytes_sent += len(data)
        sx, sy = positions[sender]
        deliveries = []
        arrival = now + self.model.latency
        for receiver in range(self.n_drones):
            if receiver == sender:
                continue
            x, y = positions[receiver]
            if R0 * math.hypot(x - sx, y - sy) > self.model.radius:
                continue
            if self.model.loss and self.rng.random() < self.model.loss:
                self.counters[receiver].messages_lost += 1
                continue
            deliveries.append(Delivery(receiver, arrival, data))
        return deliveries

    def delivered(self, delivery: Delivery) -> None:
        """Count ``delivery`` as received (call when it is handed to its receiver)."""
        counters = self.counters[delivery.receiver]
        counters.messages_received += 1
        counters.bytes_received += len(delivery.data)
