"""One drone of a team, whatever carries its messages: :class:`DronePeer`.

A peer holds what a drone knows and decides what it says: its threat map, its fusion state, its
decoder, the other drones' intents, and the rules for sending and receiving. The environment
(:mod:`envs.threat_search`) drives N peers over the simulated bus on the mission clock; a drone
process (:mod:`comms.processes.agent`) drives one over Zenoh. Neither has rules of its own: both hand the
peer the bytes that arrive and send the bytes it returns.

Sending. The drone's own scans (already integrated in its map) are noted with :meth:`DronePeer.scanned`;
they go out as one PHASE message when the drone leaves its cell (:meth:`DronePeer.leaving`), before it
declares, and, if ``period`` is finite, whenever the oldest of them is ``period`` old. Every
``keyframe_every``-th evidence message is the drone's whole LOG instead. Intents and poses are small
messages of their own.

Receiving. :meth:`DronePeer.hear` decodes and validates bytes (tag, parameter fingerprint, grid) and
holds what is for this drone. :meth:`DronePeer.take_in` is called at the drone's own event points — the
end of each of its scans (before the scan is integrated) and the end of each flight or surface move —
and applies the messages held that were made *strictly before* that time, in a canonical order (time,
origin, evidence before intent, seq) that does not depend on when or in which order they arrived. A drone therefore
acts on no evidence from its future, and what it knows at each point depends only on what was sent,
not on the transport: the simulator and a mission of processes in lockstep (``world --lockstep``)
give the same map bit for bit. Evidence goes to :class:`~swarm.fusion.Fusion` (each batch applied once,
whatever the copy); an intent is kept if it is the newest of its origin's; a pose is not the drone's
business (a monitor's).
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass
from typing import Final, Literal

import numpy as np

from comms.wire.codec import Decoder, encode
from comms.wire.identity import Identity
from comms.wire.message import Kind, Message, Phase
from swarm.fusion import MAX_DETECTIONS, MAX_SCANS, Fusion
from swarm.mvt import phase_scans
from swarm.params import SearchParams
from swarm.posterior import new_threat_map
from swarm.sensor import Cell
from swarm.threatmap import ThreatMap

Channel = Literal["evidence", "pose", "intent"]
"""Which stream a message goes on (a Zenoh key's last chunk)."""
CHANNEL: Final[dict[Kind, Channel]] = {
    Kind.PHASE: "evidence",
    Kind.LOG: "evidence",
    Kind.POSE: "pose",
    Kind.INTENT: "intent",
}


@dataclass(frozen=True)
class Outgoing:
    """Bytes a peer asks its transport to send, and on which channel."""

    channel: Channel
    data: bytes
    kind: Kind


_RANK: Final = {Kind.PHASE: 0, Kind.LOG: 0, Kind.INTENT: 1}
"""Order of the kinds made at one time by one drone: its evidence before its intent."""


def intent_scans(params: SearchParams) -> int:
    """The scans a drone announces with an intent: one diffusion phase (:attr:`SearchParams.phase_scans`)."""
    return phase_scans(params)


class DronePeer:
    """One drone's knowledge and its message rules (see the module docstring).

    ``threat_map`` is the drone's map (a new one if None): the environment passes the one its
    :class:`~swarm.world.Mission` integrates scans into. ``first_seq`` starts every counter this drone
    puts on the wire (a restarted process starts above its earlier run's, e.g. at the wall-clock
    microsecond). ``identity``: the drone's own (:mod:`comms.wire.identity`), in a mission with identities: it
    signs what this peer sends, and the peer takes a message only if its sender signed it, and evidence or an
    intent only from its origin itself (there is no relaying under identities: a relay cannot sign in the
    origin's name).
    """

    def __init__(
        self,
        params: SearchParams,
        drone_id: int,
        *,
        mission: int,
        key: bytes | None = None,
        threat_map: ThreatMap | None = None,
        keyframe_every: int = 20,
        period: float = math.inf,
        relay: bool = False,
        first_seq: int = 0,
        identity: Identity | None = None,
    ) -> None:
        if not (isinstance(period, (int, float)) and period >= 0) or math.isnan(period):
            raise ValueError(f"period={period!r} is out of range: period must be >= 0 (inf: at the end of a phase)")
        if identity is not None and identity.who != drone_id:
            raise ValueError(f"identity: it is {identity.who}'s, not drone {drone_id}'s")
        if identity is not None and relay:
            raise ValueError("relay: a relayed message cannot carry its origin's signature (identities)")
        self.params = params
        self.id = drone_id
        self.mission = mission
        self.key = key
        self.period = float(period)
        self.relay = relay
        self.identity = identity
        self.fingerprint = params.fingerprint()
        self.threat_map = threat_map if threat_map is not None else new_threat_map(params)
        self.fusion = Fusion(drone_id, self.threat_map, keyframe_every=keyframe_every, first_seq=first_seq)
        self.decoder = Decoder(
            params.b, params=self.fingerprint, key=key, roster=None if identity is None else identity.roster
        )
        self.stop_logodds = params.stop_logodds
        self.intents: dict[int, tuple[int, Cell, int]] = {}
        """Per other drone, its newest intent: (seq, cell, scans)."""
        self.other_mission = 0
        """Valid messages of another mission (dropped)."""
        self.not_from_origin = 0
        """Signed messages whose sender is not their origin (dropped under identities: only a drone speaks for
        its scans and intents)."""
        self._seq = dict.fromkeys(("pose", "intent"), first_seq)
        self._held: list[tuple[float, int, int, int, int, Message]] = []
        self._arrivals = itertools.count()
        self.heard: dict[int, int] = {}
        """Per other drone, the evidence and intent messages heard from it (valid, this mission)."""

    def rekey(self, key: bytes | None) -> None:
        """Tag and check every message under ``key`` from now on (a drone process learns its run's key in
        the start exchange, after its peer exists)."""
        self.key = key
        self.decoder.key = key

    # ---- sending

    def scanned(self, now: float, position: Cell, scans: int, detections: np.ndarray) -> list[Outgoing]:
        """Note ``scans`` own scans from ``position`` ending at ``now`` (integrated in the map already)
        that detected at ``detections``; the messages to send now."""
        out = []
        pending = self.fusion.pending()
        if pending is not None and (
            pending[0] != position or pending[1] + scans > MAX_SCANS or pending[3] + len(detections) > MAX_DETECTIONS
        ):
            out += self.flush(now)
        self.fusion.note_scans(now, position, scans, detections)
        since = self.fusion.pending()
        assert since is not None
        if now - since[2] >= self.period:
            out += self.flush(now)
        return out

    def leaving(self, now: float) -> list[Outgoing]:
        """The drone is about to leave its cell: its pending scans go out."""
        return self.flush(now)

    def declaring(self, now: float) -> list[Outgoing]:
        """The drone declares: the scans behind the declaration go out first (the others and a monitor
        then hold them)."""
        return self.flush(now)

    def flush(self, now: float) -> list[Outgoing]:
        """The pending own scans as a PHASE (or the LOG, when one is due); nothing if none are pending."""
        update = self.fusion.outgoing(now)
        if update is None:
            return []
        return [self._out(Message.evidence(update, mission=self.mission, params=self.fingerprint, b=self.params.b))]

    def keyframe(self, now: float) -> bytes | None:
        """The whole own LOG for one receiver (a late joiner's request), or None before any batch."""
        update = self.fusion.keyframe(now)
        if update is None:
            return None
        message = Message.evidence(update, mission=self.mission, params=self.fingerprint, b=self.params.b)
        return encode(message, self.key, self.identity)

    def copy_of(self, origin: int, now: float) -> bytes | None:
        """What this drone holds of ``origin``'s batches, as a LOG in ``origin``'s name (for ``origin``
        itself, restarted), or None."""
        update = self.fusion.copy_of(origin, now)
        if update is None:
            return None
        message = Message.evidence(
            update, mission=self.mission, params=self.fingerprint, b=self.params.b, sender=self.id
        )
        return encode(message, self.key, self.identity)

    def intent(self, now: float, cell: Cell) -> Outgoing:
        """An INTENT: the drone is going to ``cell`` for one diffusion phase."""
        message = Message.intent(
            mission=self.mission,
            params=self.fingerprint,
            origin=self.id,
            seq=self._next("intent"),
            time=now,
            b=self.params.b,
            cell=cell,
            scans=intent_scans(self.params),
        )
        return self._out(message)

    def pose(self, now: float, cell: Cell, phase: Phase) -> Outgoing:
        """A POSE: where the drone is and what it is doing (for monitors)."""
        message = Message.pose(
            mission=self.mission,
            params=self.fingerprint,
            origin=self.id,
            seq=self._next("pose"),
            time=now,
            b=self.params.b,
            cell=cell,
            phase=phase,
        )
        return self._out(message)

    def _next(self, channel: str) -> int:
        self._seq[channel] += 1
        return self._seq[channel]

    def _out(self, message: Message) -> Outgoing:
        return Outgoing(CHANNEL[message.kind], encode(message, self.key, self.identity), message.kind)

    # ---- receiving

    def hear(self, data: bytes) -> Message | None:
        """Decode ``data`` and hold it until :meth:`take_in`, if it is for this drone; the message, or None."""
        message = self.decoder.decode(data)
        if message is None:
            return None
        if message.mission != self.mission:
            self.other_mission += 1
            return None
        if message.origin == self.id or message.kind is Kind.POSE:
            return message
        if self.identity is not None and message.sender != message.origin:
            self.not_from_origin += 1
            return None
        if message.sender == message.origin:
            self.heard[message.origin] = self.heard.get(message.origin, 0) + 1
        rank = _RANK[message.kind]
        heapq.heappush(self._held, (message.time, message.origin, rank, message.seq, next(self._arrivals), message))
        return message

    def take_in(self, now: float) -> tuple[bool, list[Outgoing]]:
        """At one of the drone's event points: apply the held messages made before ``now``, in canonical order.

        Returns whether the map changed and the relays to send (with ``relay``: evidence forwarded
        unchanged but for the sender, the first time its origin and seq are seen).
        """
        changed = False
        relays = []
        while self._held and self._held[0][0] < now:
            message = heapq.heappop(self._held)[-1]
            if message.kind is Kind.INTENT:
                known = self.intents.get(message.origin)
                if known is None or message.seq > known[0]:
                    assert message.cell is not None
                    self.intents[message.origin] = (message.seq, message.cell, message.value)
                continue
            update = message.update()
            changed |= self.fusion.receive(update)
            if self.relay and self.fusion.relay(update):
                forward = Message.evidence(
                    update, mission=self.mission, params=self.fingerprint, b=self.params.b, sender=self.id
                )
                relays.append(self._out(forward))
        return changed, relays

    @property
    def held(self) -> int:
        """Messages heard but not yet due."""
        return len(self._held)

    # ---- deciding

    def announced(self) -> tuple[tuple[Cell, int], ...]:
        """The other drones' newest intents, ``(cell, scans)``, as a policy's observation takes them."""
        return tuple((cell, scans) for _, (_, cell, scans) in sorted(self.intents.items()))

    def should_declare(self) -> bool:
        """Whether a cell of the map has reached ``1 - ε``."""
        return self.threat_map.reaches(self.stop_logodds)
