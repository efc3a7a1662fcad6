"""Decentralised fusion of the drones' evidence without double counting (DESIGN.md, "Decentralised fusion").

Drone ``i``'s map is ``ℓ = ℓ_0 + E_i + Σ_j E_j``: the prior, its own evidence ``E_i``
(:attr:`ThreatMap.own <swarm.threatmap.ThreatMap.own>`) and, for every other drone ``j``, the latest
copy of ``E_j`` it has received. Messages (:class:`EvidenceUpdate`) carry *cumulative* own evidence
for the cells that changed since the sender's previous message, with a full keyframe every
``keyframe_every`` messages. The receiver keeps, per origin and per cell, the value and the sequence
number it came with, and a cell takes a message's value only if that message is newer than the one the
cell holds (latest wins per cell). Because values replace rather than add:

- duplicates, reordered, resent and relayed copies never count twice;
- a lost sparse message leaves the cells it carried one version old (never wrong by more than that
  origin's newer evidence), until a later message covering them or the next keyframe arrives.

Multi-hop: on a message a drone calls :meth:`Fusion.receive` (which validates it) and then
:meth:`Fusion.relay` to decide whether to forward it, unchanged, to its neighbours.

The wire format (``comms``) converts to and from :class:`EvidenceUpdate`; this module never sees bytes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm.threatmap import ThreatMap

RELAY_WINDOW = 64
"""Per origin, :meth:`Fusion.relay` remembers which of the last ``RELAY_WINDOW`` sequence numbers
(counting back from the highest it has relayed) it forwarded; anything older is never forwarded."""

_WINDOW_MASK = (1 << RELAY_WINDOW) - 1
_MAX_SEQ = int(np.iinfo(np.int64).max)


@dataclass(frozen=True, eq=False)
class EvidenceUpdate:
    """One drone's own evidence at some cells, as it stood when the message was made.

    Equality is identity: the fields hold arrays, which have no single truth value. The updates
    :class:`Fusion` makes hold read-only arrays, so one object can safely go to many receivers.
    """

    origin: int
    """Id of the drone whose own evidence this is (not the relaying sender)."""
    seq: int
    """The origin's sequence number, one per update, from 0."""
    time: float
    """Simulation time at which the update was made."""
    cells: np.ndarray
    """Flat row-major cell indices (int64), distinct and ascending."""
    values: np.ndarray
    """The origin's cumulative own log-likelihood ratios at ``cells`` (float64), not increments."""
    keyframe: bool
    """Whether ``cells`` is every cell ``0 .. b*b-1`` and ``values`` the whole own evidence, flattened."""


def centralised_logodds(prior: np.ndarray, owns: list[np.ndarray]) -> np.ndarray:
    """The map a centre holding every drone's own evidence would have: ``prior + Σ owns``."""
    total = np.array(prior, dtype=np.float64)
    for own in owns:
        total += own
    return total


@dataclass
class _OriginState:
    values: np.ndarray
    """Latest own evidence of the origin per cell (flat)."""
    cell_seq: np.ndarray
    """Sequence number of the update each cell's value came from; -1 before any."""


class Fusion:
    """One drone's fusion state: what it has sent of its own evidence and holds of the others'.

    Evidence of other drones is added to ``threat_map`` through
    :meth:`ThreatMap.add_cell_evidence <swarm.threatmap.ThreatMap.add_cell_evidence>`; the drone's
    own scans keep going to :meth:`ThreatMap.integrate <swarm.threatmap.ThreatMap.integrate>`, and
    :meth:`outgoing` picks up what they changed.

    ``first_seq`` is the sequence number of the first update: a drone process that may be restarted
    starts above its previous run's numbers (e.g. at the wall-clock microsecond), since the receivers
    keep only updates newer than what they hold.
    """

    def __init__(self, drone_id: int, threat_map: ThreatMap, keyframe_every: int = 20, first_seq: int = 0) -> None:
        if isinstance(keyframe_every, bool) or not isinstance(keyframe_every, int) or keyframe_every < 1:
            raise ValueError(f"keyframe_every={keyframe_every!r} is out of range: it must be an integer >= 1")
        if isinstance(first_seq, bool) or not isinstance(first_seq, int) or not 0 <= first_seq < 2**62:
            raise ValueError(f"first_seq={first_seq!r} is out of range: it must be an integer in [0, 2**62)")
        self.drone_id = drone_id
        self.threat_map = threat_map
        self.keyframe_every = keyframe_every
        self._b = threat_map.params.b
        self._size = self._b * self._b
        self._last_sent = np.zeros(self._size)
        self._first_seq = first_seq
        self._next_seq = first_seq
        self._origins: dict[int, _OriginState] = {}
        # Per origin: (highest seq relayed, bit i set = seq highest - i relayed).
        self._relayed: dict[int, tuple[int, int]] = {}
        self._received = 0
        self._applied = 0

    @property
    def sent(self) -> int:
        """Updates made by :meth:`outgoing` and :meth:`keyframe`."""
        return self._next_seq - self._first_seq

    @property
    def received(self) -> int:
        """Valid updates passed to :meth:`receive`, own-origin ones included."""
        return self._received

    @property
    def applied(self) -> int:
        """Received updates that changed the map."""
        return self._applied

    @property
    def ignored(self) -> int:
        """Received updates that left the map as it was: own origin, duplicates, older or no news."""
        return self._received - self._applied

    def outgoing(self, time: float) -> EvidenceUpdate | None:
        """The own evidence that changed since the previous update, or a keyframe when one is due.

        Every ``keyframe_every``-th update, the first one included, is a keyframe. Returns None when
        no keyframe is due and no own cell changed; the sequence number then stays, so a drone that
        stops scanning sends no more keyframes either.
        """
        if self.sent % self.keyframe_every == 0:
            return self.keyframe(time)
        own = self.threat_map.own.reshape(-1)
        # Exact comparison: any change, however small, is news to the receivers, who replace values.
        changed = np.flatnonzero(own != self._last_sent)
        if not changed.size:
            return None
        values = own[changed]
        self._last_sent[changed] = values
        return self._make(time, changed, values, keyframe=False)

    def keyframe(self, time: float, *, broadcast: bool = True) -> EvidenceUpdate:
        """A keyframe of the whole own evidence now; it takes a new seq.

        ``broadcast=False`` makes one for a single receiver (a late joiner's request): the next
        :meth:`outgoing` update then still carries every change since the last update all
        receivers were sent.
        """
        values = self.threat_map.own.reshape(-1).copy()
        if broadcast:
            self._last_sent[:] = values
        return self._make(time, np.arange(self._size, dtype=np.int64), values, keyframe=True)

    def _make(self, time: float, cells: np.ndarray, values: np.ndarray, keyframe: bool) -> EvidenceUpdate:
        cells.setflags(write=False)
        values.setflags(write=False)
        update = EvidenceUpdate(self.drone_id, self._next_seq, time, cells, values, keyframe)
        self._next_seq += 1
        return update

    def receive(self, update: EvidenceUpdate) -> bool:
        """Take in another drone's evidence, latest wins per cell; returns whether the map changed.

        A cell takes the update's value if the update's seq is higher than that of the value the
        cell holds for this origin; the map then moves by (new - held). Updates of this drone's
        own origin are ignored. Raises ValueError, changing nothing, if the update is malformed.
        """
        cells, values = self._validated(update)
        self._received += 1
        if update.origin == self.drone_id:
            return False
        state = self._origins.get(update.origin)
        if state is None:
            state = _OriginState(np.zeros(self._size), np.full(self._size, -1, dtype=np.int64))
            self._origins[update.origin] = state
        newer = update.seq > state.cell_seq[cells]
        cells, values = cells[newer], values[newer]
        delta = values - state.values[cells]
        state.values[cells] = values
        state.cell_seq[cells] = update.seq
        # Keyframes mostly repeat what is held: only cells whose value moved need the map's refresh.
        moved = delta != 0.0
        if not moved.any():
            return False
        self.threat_map.add_flat_evidence(cells[moved], delta[moved])
        self._applied += 1
        return True

    def copy_of(self, origin: int, time: float) -> EvidenceUpdate | None:
        """What this drone holds of ``origin``'s evidence, as a keyframe in ``origin``'s name (None if nothing).

        Its seq is the highest of the updates the values came from. It is for ``origin`` itself, restarted
        with an empty map, to take back its earlier evidence (:meth:`restore_own`): sent to anyone else,
        latest-wins would let it stand in for newer cells it does not carry.
        """
        state = self._origins.get(origin)
        if state is None or not np.any(state.cell_seq >= 0):
            return None
        values = state.values.copy()
        values.setflags(write=False)
        cells = np.arange(self._size, dtype=np.int64)
        cells.setflags(write=False)
        return EvidenceUpdate(origin, int(state.cell_seq.max()), time, cells, values, True)

    def restore_own(self, update: EvidenceUpdate) -> None:
        """Take back this drone's own earlier evidence from a copy another drone held (:meth:`copy_of`).

        For a drone restarted with an empty map: the copy becomes its own evidence, and the receivers,
        which already hold it, are not sent it again. Raises ValueError, changing nothing, for an update of
        another origin, a malformed one, one not newer than this run's numbers allow, or a map that already
        holds own evidence.
        """
        cells, values = self._validated(update)
        if update.origin != self.drone_id:
            raise ValueError(f"update of drone {update.origin}: only drone {self.drone_id}'s own evidence restores")
        if update.seq >= self._first_seq:
            raise ValueError(f"seq {update.seq} is not below this run's first seq {self._first_seq}")
        if np.any(self.threat_map.own):
            raise ValueError("the map already holds own evidence: restore only into a fresh map")
        self.threat_map.add_flat_evidence(cells, values, own=True)
        self._last_sent[cells] = values

    def relay(self, update: EvidenceUpdate) -> bool:
        """Whether to forward ``update`` to the neighbours: the first time its (origin, seq) is seen.

        Call it after :meth:`receive` has accepted the update. Never for this drone's own updates.
        Memory is bounded: per origin the highest seq relayed and which of the
        :data:`RELAY_WINDOW` seqs below it were; an update older than that window is not forwarded
        (its cells are superseded by the newer updates already passed on, or by the next keyframe).
        """
        origin, seq = _origin_and_seq(update)
        if origin == self.drone_id:
            return False
        highest, mask = self._relayed.get(origin, (-1, 0))
        if seq > highest:
            shift = seq - highest
            # A big jump forgets the whole window; shifting by it would build a huge integer.
            mask = 1 if shift >= RELAY_WINDOW else ((mask << shift) | 1) & _WINDOW_MASK
            self._relayed[origin] = (seq, mask)
            return True
        age = highest - seq
        if age >= RELAY_WINDOW or (mask >> age) & 1:
            return False
        self._relayed[origin] = (highest, mask | (1 << age))
        return True

    def others(self) -> np.ndarray:
        """The summed evidence held of all other origins, ``b x b``."""
        total = np.zeros(self._size)
        for state in self._origins.values():
            total += state.values
        return total.reshape(self._b, self._b)

    def evidence_of(self, origin: int) -> np.ndarray | None:
        """The evidence held of ``origin`` (flat, read-only view), or None if none arrived yet."""
        state = self._origins.get(origin)
        if state is None:
            return None
        view = state.values.view()
        view.setflags(write=False)
        return view

    def _validated(self, update: EvidenceUpdate) -> tuple[np.ndarray, np.ndarray]:
        """The update's cells (int64) and values (float64), or ValueError saying what is wrong."""
        _origin_and_seq(update)
        cells = np.asarray(update.cells)
        values = np.asarray(update.values)
        if cells.ndim != 1 or cells.dtype.kind not in "iu":
            raise ValueError(f"update cells must be a 1-D integer array, got {cells.dtype} of shape {cells.shape}")
        if values.ndim != 1 or values.dtype.kind not in "fiu":
            raise ValueError(f"update values must be a 1-D real array, got {values.dtype} of shape {values.shape}")
        if values.size != cells.size:
            raise ValueError(f"update has {cells.size} cells but {values.size} values")
        if cells.size and (cells.min() < 0 or cells.max() >= self._size):
            raise ValueError(f"update cell index out of range: cells must be in [0, {self._size})")
        cells = cells.astype(np.int64, copy=False)
        if np.any(np.diff(cells) <= 0):
            raise ValueError("update cells must be distinct and ascending")
        values = values.astype(np.float64, copy=False)
        if not np.all(np.isfinite(values)):
            raise ValueError("update values must be finite")
        if update.keyframe and cells.size != self._size:
            raise ValueError(f"keyframe has {cells.size} cells, not all {self._size}")
        return cells, values


def _origin_and_seq(update: EvidenceUpdate) -> tuple[int, int]:
    """The update's origin and seq as ints, or ValueError if they are not non-negative integers."""
    for name in ("origin", "seq"):
        value = getattr(update, name)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ValueError(f"update {name}={value!r} is not an integer")
        if not 0 <= value <= _MAX_SEQ:
            raise ValueError(f"update {name}={value!r} is out of range: {name} must be in [0, 2**63)")
    return int(update.origin), int(update.seq)
