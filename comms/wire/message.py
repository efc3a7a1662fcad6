"""The messages drones exchange: scan batches (one, or a whole log), poses and intents.

A :class:`Message` is transport-independent: the codec (:mod:`comms.wire.codec`, byte layout in
``docs/wire.md``) turns it into bytes, the in-process bus and Zenoh carry those. Every field is
validated on construction, so a ``Message`` that exists is one the codec can put on the wire and a
receiver can apply without further checks of its own, except the ones that need state (which
batches it holds, the last pose or intent of an origin).

Cells are ``(x, y)`` pairs, ``0 <= x, y < b``: the first index of the threat map's ``(b, b)`` array
is ``x``. Evidence travels as the scans themselves (:class:`swarm.fusion.ScanBatch`), never as map
values: every receiver recomputes what they add under the mission's parameters, whose fingerprint
(:meth:`swarm.params.SearchParams.fingerprint`) each message carries.
"""

from __future__ import annotations

import enum
import math
import operator
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm.fusion import MAX_SCANS, EvidenceUpdate, ScanBatch, same_batch
from swarm.sensor import Cell

UINT16_MAX = 2**16 - 1
UINT32_MAX = 2**32 - 1
SEQ_MAX = 2**63 - 1
"""Largest sequence number: the wire field is a u64 whose top bit must be 0, so that receivers keep
sequence numbers in int64 arrays."""


class Kind(enum.IntEnum):
    """What a message carries; the value is the low nibble of its first byte on the wire.

    - ``PHASE``: one batch of the origin's scans (a sensing phase, or part of one).
    - ``LOG``: every batch of the origin's (the keyframe: repairs lost phases, catches up late joiners).
    - ``POSE``: the cell the drone is in and the code of its phase (:class:`Phase`).
    - ``INTENT``: the cell the drone means to go to and the number of scans it plans there.
    """

    PHASE = 1
    LOG = 2
    POSE = 3
    INTENT = 4


class Phase(enum.IntEnum):
    """What a drone is doing, as a pose message says it."""

    SCAN = 0
    FLY = 1
    MOVE = 2


class PayloadError(ValueError):
    """The payload does not fit the message's kind or the grid.

    ``reason`` is the :mod:`comms.wire.codec` rejection code of the failed check, so that the decoder
    reports the same check the constructor makes instead of making it a second time.
    """

    def __init__(self, reason: str, text: str) -> None:
        super().__init__(text)
        self.reason = reason
        """The codec's code for the check that failed."""


def _uint(name: str, value: Any, maximum: int) -> int:
    # bool is an int to operator.index, but True as a drone id is a bug, not an id
    if isinstance(value, bool):
        raise ValueError(f"{name}: must be an integer, got {value!r}")
    try:
        number = operator.index(value)
    except TypeError:
        raise ValueError(f"{name}: must be an integer, got {value!r}") from None
    if not 0 <= number <= maximum:
        raise ValueError(f"{name}: must be in [0, {maximum}], got {number}")
    return number


@dataclass(frozen=True, eq=False, slots=True)
class Message:
    """One message on the wire, validated on construction (invalid fields raise ValueError naming them).

    | kind   | ``batches``                   | ``cell``            | ``value``                 |
    |--------|-------------------------------|---------------------|---------------------------|
    | PHASE  | one batch                     | None                | 0                         |
    | LOG    | one or more, ascending seq    | None                | 0                         |
    | POSE   | ``()``                        | where the drone is  | its :class:`Phase`        |
    | INTENT | ``()``                        | where it will go    | scans it plans there      |

    Build them with :meth:`phase`, :meth:`log`, :meth:`pose` and :meth:`intent`. Equality compares
    batches by value; messages are not hashable.
    """

    kind: Kind
    mission: int
    """Mission id (u32): messages of other missions are not for us."""
    params: int
    """Fingerprint (u32) of the parameters the origin's scans were made under."""
    sender: int
    """Drone that put the message on the wire (u16); differs from ``origin`` when relayed."""
    origin: int
    """Drone whose scans, pose or intent it is (u16)."""
    seq: int
    """The origin's number of the message: the newest batch's seq for PHASE and LOG, a counter per
    channel for POSE and INTENT (a receiver keeps the newest)."""
    time: float
    """Mission time at which the origin made the message (finite)."""
    b: int
    """Grid size the cells are checked against (not on the wire: the fingerprint covers it)."""
    batches: tuple[ScanBatch, ...] = ()
    cell: Cell | None = None
    value: int = 0

    __hash__ = None  # type: ignore[assignment]  # equality is by value

    def __post_init__(self) -> None:
        try:
            kind = Kind(self.kind)
        except ValueError:
            raise ValueError(f"kind: must be one of {[k.value for k in Kind]}, got {self.kind!r}") from None
        fields: dict[str, Any] = {
            "kind": kind,
            "mission": _uint("mission", self.mission, UINT32_MAX),
            "params": _uint("params", self.params, UINT32_MAX),
            "sender": _uint("sender", self.sender, UINT16_MAX),
            "origin": _uint("origin", self.origin, UINT16_MAX),
            "seq": _uint("seq", self.seq, SEQ_MAX),
            "b": _uint("b", self.b, UINT16_MAX),
        }
        time = self.time
        if isinstance(time, bool) or not isinstance(time, (int, float, np.integer, np.floating)):
            raise ValueError(f"time: must be a real number, got {time!r}")
        if not math.isfinite(float(time)):
            raise PayloadError("bad_time", f"time: must be finite, got {time}")
        fields["time"] = float(time)
        b = fields["b"]
        if b < 1:
            raise ValueError("b: must be at least 1")
        if kind in (Kind.PHASE, Kind.LOG):
            fields["batches"] = _batches(kind, self.batches, b)
            if self.cell is not None or self.value != 0:
                raise PayloadError("bad_layout", f"{kind.name} carries batches only, no cell or value")
            if kind is Kind.PHASE and fields["batches"][0].seq != fields["seq"]:
                raise PayloadError("bad_layout", "a PHASE message's seq is its batch's")
            if kind is Kind.LOG and fields["batches"][-1].seq != fields["seq"]:
                raise PayloadError("bad_layout", "a LOG message's seq is its newest batch's")
        else:
            if self.batches:
                raise PayloadError("bad_layout", f"{kind.name} carries no batches")
            if self.cell is None:
                raise ValueError(f"cell: a {kind.name} message needs one")
            fields["cell"] = _cell("cell", self.cell, b)
            value = _uint("value", self.value, UINT16_MAX)
            if kind is Kind.POSE and value not in set(Phase):
                raise PayloadError("bad_phase", f"value: a POSE's phase must be one of {[p.value for p in Phase]}")
            if kind is Kind.INTENT and value < 1:
                raise PayloadError("bad_scans", "value: an INTENT plans at least one scan")
            fields["value"] = value
        for name, value in fields.items():
            object.__setattr__(self, name, value)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Message):
            return NotImplemented
        return (
            (self.kind, self.mission, self.params, self.sender, self.origin, self.seq, self.time, self.b)
            == (other.kind, other.mission, other.params, other.sender, other.origin, other.seq, other.time, other.b)
            and self.cell == other.cell
            and self.value == other.value
            and len(self.batches) == len(other.batches)
            and all(same_batch(x, y) for x, y in zip(self.batches, other.batches))
        )

    def update(self) -> EvidenceUpdate:
        """The evidence update a PHASE or LOG message carries."""
        if self.kind not in (Kind.PHASE, Kind.LOG):
            raise ValueError(f"kind: a {self.kind.name} message carries no evidence")
        return EvidenceUpdate(self.origin, self.seq, self.time, self.batches, self.kind is Kind.LOG)

    @classmethod
    def evidence(
        cls, update: EvidenceUpdate, *, mission: int, params: int, b: int, sender: int | None = None
    ) -> Message:
        """The PHASE (one batch, not a keyframe) or LOG message that carries ``update``.

        A LOG carries at most 65535 batches (a u16 count): the newest, if an origin has made more (a
        mission of more than 65535 sensing phases); its seq stays the newest batch's.
        """
        kind = Kind.LOG if update.keyframe or len(update.batches) != 1 else Kind.PHASE
        sender = update.origin if sender is None else sender
        batches = update.batches[-UINT16_MAX:]
        return cls(kind, mission, params, sender, update.origin, update.seq, update.time, b, batches)

    @classmethod
    def pose(
        cls, *, mission: int, params: int, origin: int, seq: int, time: float, b: int, cell: Cell, phase: Phase
    ) -> Message:
        """Where drone ``origin`` is and what it is doing."""
        return cls(Kind.POSE, mission, params, origin, origin, seq, time, b, (), cell, int(phase))

    @classmethod
    def intent(
        cls, *, mission: int, params: int, origin: int, seq: int, time: float, b: int, cell: Cell, scans: int
    ) -> Message:
        """Where drone ``origin`` means to go and how many scans it plans there."""
        return cls(Kind.INTENT, mission, params, origin, origin, seq, time, b, (), cell, scans)


def _cell(name: str, value: Any, b: int) -> Cell:
    try:
        x, y = (operator.index(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be two integers (x, y), got {value!r}") from None
    if not (0 <= x < b and 0 <= y < b):
        raise PayloadError("off_grid", f"{name}: {(x, y)} is off the {b}x{b} grid")
    return int(x), int(y)


def _batches(kind: Kind, value: Any, b: int) -> tuple[ScanBatch, ...]:
    if not isinstance(value, tuple) or not all(isinstance(batch, ScanBatch) for batch in value):
        raise ValueError("batches: must be a tuple of ScanBatch")
    if not value or (kind is Kind.PHASE and len(value) != 1):
        raise PayloadError(
            "bad_layout", f"batches: a {kind.name} message has {'one' if kind is Kind.PHASE else 'some'}"
        )
    if len(value) > UINT16_MAX:
        raise PayloadError("bad_layout", f"batches: a LOG holds at most {UINT16_MAX}, got {len(value)}")
    out = []
    previous = -1
    for batch in value:
        seq = _uint("batch seq", batch.seq, SEQ_MAX)
        if seq <= previous:
            raise PayloadError("unsorted", "batches: seqs must be ascending and distinct")
        previous = seq
        position = _cell("batch position", batch.position, b)
        scans = _uint("batch scans", batch.scans, UINT16_MAX)
        if not 1 <= scans <= MAX_SCANS:
            raise PayloadError("bad_scans", f"batch scans: must be in [1, {MAX_SCANS}], got {scans}")
        cells = np.asarray(batch.detections)
        if cells.ndim != 2 or cells.shape[1] != 2 or (cells.size and cells.dtype.kind not in "iu"):
            raise ValueError(f"batch detections: must be (k, 2) integer cells, got {cells.dtype} {cells.shape}")
        cells = np.array(cells, dtype=np.int64)
        if len(cells) > UINT16_MAX:
            raise PayloadError("bad_layout", f"batch detections: at most {UINT16_MAX}, got {len(cells)}")
        if cells.size and (cells.min() < 0 or cells.max() >= b):
            raise PayloadError("off_grid", f"batch detections: cells must be on the {b}x{b} grid")
        flat = cells[:, 0] * b + cells[:, 1]
        if np.any(flat[1:] < flat[:-1]):
            raise PayloadError("unsorted", "batch detections: must be in ascending order of x*b + y")
        cells.setflags(write=False)
        out.append(ScanBatch(seq, position, scans, cells))
    return tuple(out)
