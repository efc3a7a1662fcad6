"""Decentralised fusion by measurement sharing, without double counting (docs/design.md, "Fusion and the wire").

Log-likelihood ratios of independent scans add (eqs. 2-3 in log-odds), so what a drone's scans
did to its map is fully described by *the scans themselves*: the cell they were made from, how many
there were, and the cells where they detected. A drone shares those (:class:`ScanBatch`) instead of
the map cells they changed, and every receiver adds their evidence with the same kernels the sender
used (:func:`swarm.threatmap.scan_evidence`), under the mission's parameters.

Drone ``i``'s map is ``ℓ = ℓ_0 + E_i + Σ_j E_j``: the prior, its own evidence ``E_i``
(:attr:`ThreatMap.own <swarm.threatmap.ThreatMap.own>`) and, for every other drone ``j``, the sum of
the batches of ``j`` it holds. Each batch has a sequence number, unique per origin; a receiver
applies a batch once, whatever copy brings it, so that:

- duplicates, reordered, resent and relayed copies never count twice;
- a lost batch is missing until a later message carries it: every ``keyframe_every``-th message is
  a *log* (:attr:`EvidenceUpdate.keyframe`), all the batches of its origin, which late joiners and
  restarted drones also ask for;
- a receiver holding every batch has the centralised map ``ℓ_0 + Σ_i E_i`` to rounding (1e-9 is
  tested), since addition commutes.

Multi-hop: on a message a drone calls :meth:`Fusion.receive` (which validates it) and then
:meth:`Fusion.relay` to decide whether to forward it, unchanged, to its neighbours.

The wire format (``comms``) converts to and from :class:`EvidenceUpdate`; this module never sees bytes.
"""

from __future__ import annotations

import functools
import math
import operator
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from swarm.arrays import FloatArray, IntArray
from swarm.scanmodel import ScanModel
from swarm.sensor import Cell, disc_offsets
from swarm.threatmap import ScanEvidence, ThreatMap, scan_evidence
from swarm.trust import (
    batch_log_chance,
    corroborating,
    decisive_evidence,
    false_alarms_log_bound,
    log_threshold,
    reports_log_chance,
)

RELAY_WINDOW = 64
"""Per origin, :meth:`Fusion.relay` remembers which of the last ``RELAY_WINDOW`` sequence numbers
(counting back from the highest it has relayed) it forwarded; anything older is never forwarded."""

MAX_SCANS = 2**16 - 1
"""Most scans one batch holds (the wire's u16); a drone that scans longer at one cell starts a new batch."""
MAX_DETECTIONS = 2**16 - 1
"""Most detections one batch holds (the wire's u16), for the same reason."""

_WINDOW_MASK = (1 << RELAY_WINDOW) - 1
_MAX_SEQ = int(np.iinfo(np.int64).max)


@dataclass(frozen=True, eq=False)
class ScanBatch:
    """Consecutive scans of one drone from one cell, and where they detected.

    Equality is identity (the detections are an array); :func:`same_batch` compares by value.
    """

    seq: int
    """The origin's number for this batch, unique per origin (not necessarily consecutive)."""
    position: Cell
    """The cell ``(x, y)`` the scans were made from."""
    scans: int
    """How many scans, in ``[1, MAX_SCANS]``."""
    detections: IntArray
    """``(k, 2)`` int64 cells ``(x, y)``, one row per detection (a cell detected in two scans appears twice),
    in ascending order of ``x * b + y``."""


def same_batch(first: ScanBatch, second: ScanBatch) -> bool:
    """Whether two batches hold the same scans."""
    return (
        first.seq == second.seq
        and first.position == second.position
        and first.scans == second.scans
        and np.array_equal(first.detections, second.detections)
    )


@dataclass(frozen=True, eq=False)
class EvidenceUpdate:
    """Batches of one origin's scans, as one message carries them."""

    origin: int
    """Id of the drone whose scans these are (not the relaying sender)."""
    seq: int
    """The message's number: the newest batch's seq (a receiver orders nothing by it; relays dedupe by it)."""
    time: float
    """Simulation time at which the origin made the message (its batches are no later)."""
    batches: tuple[ScanBatch, ...]
    """One batch, or the origin's whole log."""
    keyframe: bool
    """Whether ``batches`` is every batch the origin has made (or a holder has of it)."""


def centralised_logodds(prior: npt.ArrayLike, owns: list[FloatArray]) -> FloatArray:
    """The map a centre holding every drone's own evidence would have: ``prior + Σ owns``."""
    total = np.array(prior, dtype=np.float64)
    for own in owns:
        total += own
    return total


@dataclass
class _OriginState:
    batches: dict[int, ScanBatch] = field(default_factory=dict)
    """The batches held, by seq, in the order applied. What a drone knows of another is its batches (a few
    bytes a scan), never a map of its own: a drone's memory is its one map whatever the team's size."""
    newest: int = -1
    """The highest seq held (-1: none): read on every env step, where ``max(batches)`` grew with the mission."""


@dataclass
class _Pending:
    position: Cell
    scans: int
    detections: list[IntArray]
    since: float
    """Time the first of these scans ended."""
    detections_count: int


class Fusion:
    """One drone's fusion state: its own batches (sent and pending) and the others' it holds.

    The drone's own scans go to :meth:`ThreatMap.integrate <swarm.threatmap.ThreatMap.integrate>` as
    before; :meth:`note_scans` records what was integrated, and :meth:`outgoing` turns it into a batch
    to send. Evidence of other drones is added to ``threat_map`` by :meth:`receive`.

    ``first_seq`` is the sequence number of the first batch: a drone process that may be restarted
    starts above its previous run's numbers (e.g. at the wall-clock microsecond), since receivers apply
    a number once.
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
        self._first_seq = first_seq
        self._next_seq = first_seq
        self._log: list[ScanBatch] = []
        self._pending: _Pending | None = None
        self._messages = 0
        self._origins: dict[int, _OriginState] = {}
        # Per origin: (highest seq relayed, bit i set = seq highest - i relayed).
        self._relayed: dict[tuple[int, bool], tuple[int, int]] = {}
        self._received = 0
        self._applied = 0
        params = threat_map.params
        self.corroborate = corroborating(params)
        """The corroboration rules (:mod:`swarm.trust`) apply: origins whose claims this drone's own scans
        contradict are excluded."""
        if self.corroborate and not threat_map.keeps_own:
            raise ValueError("the corroboration rules (declarers > 1) need the map's record of its own evidence")
        self.excluded: dict[int, Cell] = {}
        """The origins excluded, each with the cell where this drone's own scans contradicted it."""
        self._reporters: dict[Cell, set[int]] = {}
        """Per cell another origin reported, those origins (what a cell this drone clears is tested against)."""
        self._settled: set[Cell] = set()
        """Cells where this drone's own evidence has been decisive after one of its scans: their claims were
        tested then, and those that arrive later are tested as they arrive."""
        self._decisive = decisive_evidence(params)
        self._threshold = log_threshold(params) if self.corroborate else -math.inf
        self._disc = disc_offsets(params.sensing_radius / params.R0)

    @property
    def sent(self) -> int:
        """Updates made by :meth:`outgoing`."""
        return self._messages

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
        """Received updates that left the map as it was: own origin, or only batches already held."""
        return self._received - self._applied

    @property
    def log(self) -> tuple[ScanBatch, ...]:
        """This drone's own batches so far (taken back ones included), oldest first."""
        return tuple(self._log)

    def pending(self) -> tuple[Cell, int, float, int] | None:
        """The own scans not yet in a batch: their cell, how many, when the first ended and how many
        detections they made (None if none)."""
        pending = self._pending
        return None if pending is None else (pending.position, pending.scans, pending.since, pending.detections_count)

    def note_scans(self, time: float, position: Cell, scans: int, detections: npt.ArrayLike) -> None:
        """Record ``scans`` own scans from ``position`` ending at ``time``, already integrated in the map.

        ``detections`` are the cells they detected, one row per detection, as the map integrated them.
        Scans from another cell than the pending ones' must come after :meth:`outgoing` took those.
        """
        cells = np.asarray(detections, dtype=np.int64).reshape(-1, 2)
        pending = self._pending
        if pending is not None and (
            pending.position != position
            or pending.scans + scans > MAX_SCANS
            or pending.detections_count + len(cells) > MAX_DETECTIONS
        ):
            raise ValueError(f"scans from {position} do not extend the pending batch: call outgoing() first")
        if isinstance(scans, bool) or not isinstance(scans, int) or not 1 <= scans <= MAX_SCANS:
            raise ValueError(f"scans={scans!r} is out of range: it must be an integer in [1, {MAX_SCANS}]")
        if len(cells) > MAX_DETECTIONS:
            raise ValueError(f"{len(cells)} detections is out of range: a batch holds at most {MAX_DETECTIONS}")
        if pending is None:
            self._pending = _Pending(position, scans, [cells], time, len(cells))
        else:
            pending.scans += scans
            pending.detections.append(cells)
            pending.detections_count += len(cells)
        if self.corroborate and self._origins:
            self._check_own(position)

    def outgoing(self, time: float) -> EvidenceUpdate | None:
        """The pending own scans as a new batch (None if there are none), or the whole log when one is due.

        Every ``keyframe_every``-th update is the log (:attr:`EvidenceUpdate.keyframe`), which repairs
        what receivers lost.
        """
        if self._pending is None:
            return None
        batch = self._close()
        self._messages += 1
        if self._messages % self.keyframe_every == 0:
            return EvidenceUpdate(self.drone_id, batch.seq, time, self.log, True)
        return EvidenceUpdate(self.drone_id, batch.seq, time, (batch,), False)

    def keyframe(self, time: float) -> EvidenceUpdate | None:
        """The whole own log now, for one receiver (a late joiner's request); None before any batch."""
        if not self._log:
            return None
        return EvidenceUpdate(self.drone_id, self._log[-1].seq, time, self.log, True)

    def _close(self) -> ScanBatch:
        pending = self._pending
        assert pending is not None
        cells = np.concatenate(pending.detections) if len(pending.detections) > 1 else pending.detections[0]
        order = np.argsort(cells[:, 0] * self._b + cells[:, 1], kind="stable")
        detections = np.ascontiguousarray(cells[order])
        detections.setflags(write=False)
        batch = ScanBatch(self._next_seq, pending.position, pending.scans, detections)
        self._next_seq += 1
        self._log.append(batch)
        self._pending = None
        return batch

    def receive(self, update: EvidenceUpdate) -> bool:
        """Take in another drone's batches, each once; returns whether the map changed.

        Batches of this drone's own origin are ignored. Raises ValueError, changing nothing, if the
        update is malformed.
        """
        origin = self._validated(update)
        self._received += 1
        if origin == self.drone_id or origin in self.excluded:
            return False
        state = self._origins.get(origin)
        if state is None:
            state = self._origins[origin] = _OriginState()
        fresh = []
        reported: set[Cell] = set()
        for batch in update.batches:
            if batch.seq in state.batches:
                continue
            if self.corroborate:
                cells, counts = _tally(batch.detections)
                if not self._possible(batch, counts):
                    return self._exclude(origin, batch.position)
                reported.update((x, y) for x, y in cells.tolist())
            state.batches[batch.seq] = batch
            state.newest = max(state.newest, batch.seq)
            self.threat_map.add_scans(self._evidence(batch))
            fresh.append(batch)
        if fresh:
            self._applied += 1
            if self.corroborate:
                self._check_claims(origin, fresh, reported)
        return bool(fresh)

    # ---- the corroboration rules (swarm.trust)

    def _check_claims(self, origin: int, batches: list[ScanBatch], reported: set[Cell]) -> None:
        """Test ``origin``'s claims in ``batches`` (which report the cells ``reported``) at the cells where this
        drone's own evidence is decisive: their reports (detections where it saw nothing) and around them
        (misses where it detected)."""
        for cell in reported:
            self._reporters.setdefault(cell, set()).add(origin)
        own = self.threat_map.own
        if any(own[cell] <= -self._decisive and self._contradicted(origin, cell, False) for cell in reported):
            return
        for batch in batches:
            for cell, positive in self._decisive_near(batch.position):
                if positive and self._contradicted(origin, cell, True):
                    return

    def _possible(self, batch: ScanBatch, counts: IntArray) -> bool:
        """Whether the true sensor could have made ``batch``, whose reported cells it reported ``counts`` times
        (:func:`swarm.trust.batch_log_chance`)."""
        cells = np.asarray(batch.position, dtype=np.int64) + self._disc
        on_grid = int(((cells >= 0) & (cells < self._b)).all(axis=1).sum())
        return batch_log_chance(self.threat_map.params, on_grid, batch.scans, counts) > self._threshold

    def _decisive_near(self, position: Cell) -> list[tuple[Cell, bool]]:
        """The cells within the sensing disc's square around ``position`` where this drone's own evidence is
        decisive, each with its sign (True: ``>= Λ``, a target; False: ``<= -Λ``, none)."""
        params = self.threat_map.params
        reach = math.floor(params.sensing_radius / params.R0)
        x, y = position
        x0, y0 = max(x - reach, 0), max(y - reach, 0)
        window = self.threat_map.own[x0 : x + reach + 1, y0 : y + reach + 1]
        hits = np.argwhere(np.abs(window) >= self._decisive)
        return [((int(i) + x0, int(j) + y0), bool(window[i, j] > 0)) for i, j in hits]

    def _contradicted(self, origin: int, cell: Cell, target_there: bool) -> bool:
        """Test ``origin``'s reports of ``cell`` against this drone's own verdict there (``target_there``: its
        own scans detected it; else they cleared it); exclude the origin if they are implausible."""
        params = self.threat_map.params
        batches = [
            (b.position, b.scans, int(np.all(b.detections == cell, axis=1).sum()))
            for b in self._origins[origin].batches.values()
        ]
        if target_there:
            chance = reports_log_chance(params, batches, cell)
        else:
            reports = sum(k for _, _, k in batches)
            reach = params.sensing_radius + 1e-9
            covering = sum(n for position, n, _ in batches if params.R0 * math.dist(position, cell) <= reach)
            chance = false_alarms_log_bound(params, reports, covering)
        if chance > self._threshold:
            return False
        self._exclude(origin, cell)
        return True

    def _exclude(self, origin: int, cell: Cell) -> bool:
        """Take ``origin``'s evidence out of the map and nothing more of it (its claims at ``cell`` failed);
        whether the map changed."""
        state = self._origins.pop(origin, _OriginState())
        for batch in state.batches.values():
            self.threat_map.add_scans(_negated(self._evidence(batch)))
        self.excluded[origin] = cell
        return bool(state.batches)

    def _check_own(self, position: Cell) -> None:
        """After own scans from ``position``: test the claims at the cells around it where this drone's own
        evidence has just become decisive (each cell once: later claims are tested as they arrive). A cleared
        cell is tested against the origins that reported it, a detected one against every origin."""
        fresh = [(cell, positive) for cell, positive in self._decisive_near(position) if cell not in self._settled]
        self._settled.update(cell for cell, _ in fresh)
        for cell, positive in fresh:
            origins = list(self._origins) if positive else self._reporters.get(cell, set()) - set(self.excluded)
            for origin in list(origins):
                if origin in self._origins:
                    self._contradicted(origin, cell, positive)

    def _evidence(self, batch: ScanBatch) -> ScanEvidence:
        detections = np.ascontiguousarray(batch.detections, dtype=np.int64)
        return _shared_evidence(self.threat_map.model, batch.position, batch.scans, detections.tobytes())

    def copy_of(self, origin: int, time: float) -> EvidenceUpdate | None:
        """What this drone holds of ``origin``'s batches, as a log in ``origin``'s name (None if nothing).

        It is for ``origin`` itself, restarted with an empty map, to take back its earlier evidence
        (:meth:`restore_own`).
        """
        state = self._origins.get(origin)
        if state is None or not state.batches:
            return None
        batches = tuple(state.batches[seq] for seq in sorted(state.batches))
        return EvidenceUpdate(origin, batches[-1].seq, time, batches, True)

    def restore_own(self, update: EvidenceUpdate) -> None:
        """Take back this drone's own earlier batches from copies other drones held (:meth:`copy_of`).

        For a drone restarted with an empty map: the batches become its own evidence and part of its
        log, and the receivers, which already hold them, do not apply them again. Several copies may
        be given one after the other; a batch already taken back is skipped. Raises ValueError,
        changing nothing, for an update of another origin, a malformed one, or batches numbered at or
        above this run's first seq.
        """
        origin = self._validated(update)
        if origin != self.drone_id:
            raise ValueError(f"update of drone {origin}: only drone {self.drone_id}'s own evidence restores")
        held = {own.seq for own in self._log}
        fresh = []
        for batch in update.batches:
            if batch.seq not in held:
                held.add(batch.seq)
                fresh.append(batch)
        if any(batch.seq >= self._first_seq for batch in fresh):
            raise ValueError(f"a batch is not numbered below this run's first seq {self._first_seq}")
        for batch in fresh:
            self.threat_map.add_scans(self._evidence(batch), own=True)
        self._log = sorted([*self._log, *fresh], key=lambda batch: batch.seq)

    def relay(self, update: EvidenceUpdate) -> bool:
        """Whether to forward ``update`` to the neighbours: the first time its (origin, seq, kind) is seen.

        Call it after :meth:`receive` has accepted the update. Never for this drone's own updates.
        Memory is bounded: per origin the highest seq relayed and which of the :data:`RELAY_WINDOW`
        seqs below it were; an update older than that window is not forwarded (the origin's next
        log carries its batches).
        """
        origin, seq = _origin_and_seq(update)
        if origin == self.drone_id:
            return False
        channel = (origin, update.keyframe)
        highest, mask = self._relayed.get(channel, (-1, 0))
        if seq > highest:
            shift = seq - highest
            # A big jump forgets the whole window; shifting by it would build a huge integer.
            mask = 1 if shift >= RELAY_WINDOW else ((mask << shift) | 1) & _WINDOW_MASK
            self._relayed[channel] = (seq, mask)
            return True
        age = highest - seq
        if age >= RELAY_WINDOW or (mask >> age) & 1:
            return False
        self._relayed[channel] = (highest, mask | (1 << age))
        return True

    def others(self) -> FloatArray:
        """The summed evidence held of all other origins, ``b x b`` (computed from their batches)."""
        total = np.zeros((self._b, self._b))
        for state in self._origins.values():
            total += self._sum(state)
        return total

    def evidence_of(self, origin: int) -> FloatArray | None:
        """The evidence held of ``origin``, flat and read-only (computed from its batches, added in the order
        they were applied), or None if none arrived yet."""
        state = self._origins.get(origin)
        if state is None:
            return None
        values = self._sum(state).reshape(-1)
        values.setflags(write=False)
        return values

    def _sum(self, state: _OriginState) -> FloatArray:
        values = np.zeros((self._b, self._b))
        for batch in state.batches.values():
            _add(values, self._evidence(batch))
        return values

    def holds(self, origin: int, seq: int) -> bool:
        """Whether this drone holds ``origin``'s batch ``seq`` (its own origin: whether it made it)."""
        if origin == self.drone_id:
            return any(batch.seq == seq for batch in self._log)
        state = self._origins.get(origin)
        return state is not None and seq in state.batches

    def positions(self) -> dict[int, Cell]:
        """Per other origin heard of, the cell of its newest batch held: where this drone last knew it to be."""
        return {
            origin: state.batches[state.newest].position
            for origin, state in sorted(self._origins.items())
            if state.batches
        }

    def batches_of(self, origin: int) -> int:
        """How many of ``origin``'s batches this drone holds."""
        state = self._origins.get(origin)
        return 0 if state is None else len(state.batches)

    def _validated(self, update: EvidenceUpdate) -> int:
        """The update's origin, or ValueError saying what is wrong with it."""
        origin, _ = _origin_and_seq(update)
        if not isinstance(update.batches, tuple) or not update.batches:
            raise ValueError("update batches must be a non-empty tuple of ScanBatch")
        b = self._b
        for batch in update.batches:
            if not isinstance(batch, ScanBatch):
                raise ValueError(f"update batch {batch!r} is not a ScanBatch")
            if isinstance(batch.seq, bool) or not isinstance(batch.seq, (int, np.integer)):
                raise ValueError(f"batch seq={batch.seq!r} is not an integer")
            if not 0 <= batch.seq <= _MAX_SEQ:
                raise ValueError(f"batch seq={batch.seq!r} is out of range: it must be in [0, 2**63)")
            try:
                x, y = (operator.index(v) for v in batch.position)
            except (TypeError, ValueError):
                raise ValueError(f"batch position {batch.position!r} is not two integers") from None
            if not (0 <= x < b and 0 <= y < b):
                raise ValueError(f"batch position {batch.position} is off the {b}x{b} grid")
            if isinstance(batch.scans, bool) or not isinstance(batch.scans, (int, np.integer)):
                raise ValueError(f"batch scans={batch.scans!r} is not an integer")
            if not 1 <= batch.scans <= MAX_SCANS:
                raise ValueError(f"batch scans={batch.scans} is out of range: it must be in [1, {MAX_SCANS}]")
            cells = np.asarray(batch.detections)
            if cells.ndim != 2 or cells.shape[1] != 2 or (cells.size and cells.dtype.kind not in "iu"):
                raise ValueError(f"batch detections must be (k, 2) integer cells, got {cells.dtype} {cells.shape}")
            if cells.size and (cells.min() < 0 or cells.max() >= b):
                raise ValueError(f"batch detections must be cells of the {b}x{b} grid")
        return origin


@functools.lru_cache(maxsize=4096)
def _shared_evidence(model: ScanModel, position: Cell, scans: int, detections: bytes) -> ScanEvidence:
    """:func:`scan_evidence` of a batch, computed once for every drone of the process that receives it (a team
    simulated in one process: each of N receivers would compute the same arrays). Its arrays are read only."""
    cells = np.frombuffer(detections, dtype=np.int64).reshape(-1, 2)
    evidence = scan_evidence(model, (int(position[0]), int(position[1])), int(scans), cells)
    for array in (evidence.window, evidence.far_cells, evidence.far_values):
        array.setflags(write=False)
    return evidence


def _tally(detections: IntArray) -> tuple[IntArray, IntArray]:
    """The distinct cells of ``detections`` and how many times each is reported."""
    if not detections.size:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=np.int64)
    cells, counts = np.unique(detections, axis=0, return_counts=True)
    return cells, counts


def _negated(evidence: ScanEvidence) -> ScanEvidence:
    """What takes ``evidence`` back out of a map (log-likelihood ratios add, so they subtract)."""
    return ScanEvidence(evidence.region, -evidence.window, evidence.far_cells, -evidence.far_values)


def _add(values: FloatArray, evidence: ScanEvidence) -> None:
    values[evidence.region] += evidence.window
    if evidence.far_cells.size:
        values[evidence.far_cells[:, 0], evidence.far_cells[:, 1]] += evidence.far_values


def _origin_and_seq(update: EvidenceUpdate) -> tuple[int, int]:
    """The update's origin and seq as ints, or ValueError if they are not non-negative integers."""
    for name in ("origin", "seq"):
        value = getattr(update, name)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ValueError(f"update {name}={value!r} is not an integer")
        if not 0 <= value <= _MAX_SEQ:
            raise ValueError(f"update {name}={value!r} is out of range: {name} must be in [0, 2**63)")
    return int(update.origin), int(update.seq)
