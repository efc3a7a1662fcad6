"""The messages drones exchange: evidence (sparse and keyframes), poses and intents.

A :class:`Message` is transport-independent: the in-process bus passes it as it is, the
codec (:mod:`comms.codec`) turns it into bytes. Every field is validated on construction, so
a ``Message`` that exists is one the codec can put on the wire (up to the ``int32`` limit on
cell indices, see :func:`comms.codec.encode`) and a receiver can apply without further checks
of its own, except the ones that need state (the sequence number against the last one seen).
"""

from __future__ import annotations

import enum
import math
import operator
from dataclasses import dataclass
from typing import Any

import numpy as np

_UINT16_MAX = 2**16 - 1
_UINT32_MAX = 2**32 - 1
SEQ_MAX = 2**63 - 1
"""Largest sequence number: the wire field is a u64 whose top bit must be 0, so that receivers keep
sequence numbers in int64 arrays."""


class Kind(enum.IntEnum):
    """What a message carries; the value is the ``kind`` byte on the wire.

    - ``EVIDENCE``: the cells of the origin's own evidence that changed since its previous
      evidence message, with their *cumulative* values (sums of the origin's own scans'
      log-likelihood ratios), so that a duplicate or a resent message changes nothing.
    - ``KEYFRAME``: the origin's whole own-evidence array, row-major; repairs lost updates.
    - ``POSE``: the cell the drone is in and the code of its phase (as a float).
    - ``INTENT``: the cell the drone means to go to and the number of scans it plans there.
    """

    EVIDENCE = 1
    KEYFRAME = 2
    POSE = 3
    INTENT = 4


class PayloadError(ValueError):
    """``cells`` and ``values`` do not fit the message's kind and shape.

    ``reason`` is the :mod:`comms.codec` rejection code of the failed check (``bad_layout``,
    ``index_out_of_range``, ``duplicate_index`` or ``not_finite``), so that the decoder reports
    the same check the constructor makes instead of making it a second time.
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


def _frozen_array(name: str, value: Any, dtype: type[np.generic], kinds: str) -> np.ndarray:
    array = np.asarray(value)
    if array.ndim != 1:
        raise ValueError(f"{name}: must be one-dimensional, got shape {array.shape}")
    # an empty list arrives as float64: only non-empty arrays have a meaningful dtype
    if array.size and array.dtype.kind not in kinds:
        raise ValueError(f"{name}: must have a dtype of kind {kinds!r}, got {array.dtype}")
    copy = np.array(array, dtype=dtype)
    copy.setflags(write=False)
    return copy


@dataclass(frozen=True, eq=False, slots=True)
class Message:
    """One message on the wire, validated on construction.

    Invalid fields raise :class:`ValueError` whose text starts with the field's name. The
    arrays are stored as read-only copies (``int64`` cells, ``float64`` values), so neither the
    sender changing its buffers afterwards nor a receiver can alter a message. Equality
    compares the arrays by value; messages are not hashable.

    Layout of ``cells`` and ``values`` by kind (cells are flat row-major indices, each in
    ``[0, rows*cols)``, without duplicates; values are finite):

    | kind     | ``cells``                    | ``values``                         |
    |----------|------------------------------|------------------------------------|
    | EVIDENCE | the cells that changed       | cumulative own evidence there      |
    | KEYFRAME | empty                        | all ``rows*cols`` cells, row-major |
    | POSE     | ``[cell of the drone]``      | ``[phase code]``                   |
    | INTENT   | ``[intended destination]``   | ``[number of scans planned there]``|

    Build them with :meth:`evidence`, :meth:`keyframe`, :meth:`pose` and :meth:`intent`.
    """

    kind: Kind
    """What the message carries (:class:`Kind`)."""
    mission: int
    """Mission id (uint32): messages of other missions are not for us."""
    sender: int
    """Drone that put the message on the wire (uint16)."""
    origin: int
    """Drone whose evidence, pose or intent it is (uint16); differs from ``sender`` when relayed."""
    seq: int
    """The origin's sequence number (uint64). EVIDENCE and KEYFRAME share one counter per origin
    that strictly increases, so that a receiver keeps the latest and drops replays."""
    time: float
    """Simulated time at which the origin produced the message (finite)."""
    shape: tuple[int, int]
    """Grid ``(rows, cols)``, each in ``[1, 65535]``."""
    cells: np.ndarray
    """Flat row-major cell indices (read-only ``int64``)."""
    values: np.ndarray
    """Values at those cells, or the whole grid for a keyframe (read-only ``float64``)."""

    __hash__ = None  # type: ignore[assignment]  # equality is by array value

    def __post_init__(self) -> None:
        try:
            kind = Kind(self.kind)
        except ValueError:
            raise ValueError(f"kind: must be one of {[k.value for k in Kind]}, got {self.kind!r}") from None
        mission = _uint("mission", self.mission, _UINT32_MAX)
        sender = _uint("sender", self.sender, _UINT16_MAX)
        origin = _uint("origin", self.origin, _UINT16_MAX)
        seq = _uint("seq", self.seq, SEQ_MAX)
        time = self.time
        if isinstance(time, bool) or not isinstance(time, (int, float, np.integer, np.floating)):
            raise ValueError(f"time: must be a real number, got {time!r}")
        time = float(time)
        if not math.isfinite(time):
            raise ValueError(f"time: must be finite, got {time}")
        shape = _shape(self.shape)
        cells = _frozen_array("cells", self.cells, np.int64, "iu")
        values = _frozen_array("values", self.values, np.float64, "iuf")

        _check_payload(kind, shape, cells, values)

        for name, value in (
            ("kind", kind),
            ("mission", mission),
            ("sender", sender),
            ("origin", origin),
            ("seq", seq),
            ("time", time),
            ("shape", shape),
            ("cells", cells),
            ("values", values),
        ):
            object.__setattr__(self, name, value)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Message):
            return NotImplemented
        return (
            self.kind == other.kind
            and self.mission == other.mission
            and self.sender == other.sender
            and self.origin == other.origin
            and self.seq == other.seq
            and self.time == other.time
            and self.shape == other.shape
            and np.array_equal(self.cells, other.cells)
            and np.array_equal(self.values, other.values)
        )

    def cell(self) -> tuple[int, int]:
        """``(row, col)`` of the single cell of a POSE or INTENT message."""
        if self.kind not in (Kind.POSE, Kind.INTENT):
            raise ValueError(f"cell: a {self.kind.name} message has no single cell")
        row, col = divmod(int(self.cells[0]), self.shape[1])
        return row, col

    @classmethod
    def evidence(
        cls,
        *,
        mission: int,
        origin: int,
        seq: int,
        time: float,
        shape: tuple[int, int],
        cells: Any,
        values: Any,
        sender: int | None = None,
    ) -> Message:
        """Sparse evidence: cumulative own evidence of ``origin`` at the flat ``cells`` that changed.

        ``sender`` defaults to ``origin`` (a drone sending its own evidence).
        """
        return cls(
            Kind.EVIDENCE, mission, origin if sender is None else sender, origin, seq, time, shape, cells, values
        )

    @classmethod
    def keyframe(
        cls,
        *,
        mission: int,
        origin: int,
        seq: int,
        time: float,
        evidence: np.ndarray,
        sender: int | None = None,
    ) -> Message:
        """The whole own-evidence array of ``origin`` (2-D, its shape is the grid's)."""
        evidence = np.asarray(evidence)
        if evidence.ndim != 2:
            raise ValueError(f"evidence: must be two-dimensional (rows, cols), got shape {evidence.shape}")
        return cls(
            Kind.KEYFRAME,
            mission,
            origin if sender is None else sender,
            origin,
            seq,
            time,
            (evidence.shape[0], evidence.shape[1]),
            np.empty(0, np.int64),
            evidence.ravel(),
        )

    @classmethod
    def pose(
        cls,
        *,
        mission: int,
        origin: int,
        seq: int,
        time: float,
        shape: tuple[int, int],
        cell: tuple[int, int],
        phase: int,
        sender: int | None = None,
    ) -> Message:
        """Where drone ``origin`` is (``(row, col)``) and the code of its current phase."""
        return cls._one_cell(Kind.POSE, mission, origin, seq, time, shape, cell, phase, sender)

    @classmethod
    def intent(
        cls,
        *,
        mission: int,
        origin: int,
        seq: int,
        time: float,
        shape: tuple[int, int],
        cell: tuple[int, int],
        scans: int,
        sender: int | None = None,
    ) -> Message:
        """Where drone ``origin`` means to go (``(row, col)``) and how many scans it plans there."""
        return cls._one_cell(Kind.INTENT, mission, origin, seq, time, shape, cell, scans, sender)

    @classmethod
    def _one_cell(
        cls,
        kind: Kind,
        mission: int,
        origin: int,
        seq: int,
        time: float,
        shape: tuple[int, int],
        cell: tuple[int, int],
        value: float,
        sender: int | None,
    ) -> Message:
        sender = origin if sender is None else sender
        return cls(kind, mission, sender, origin, seq, time, shape, np.array([_flat(cell, shape)]), np.array([value]))


def _check_payload(kind: Kind, shape: tuple[int, int], cells: np.ndarray, values: np.ndarray) -> None:
    n = shape[0] * shape[1]
    if kind == Kind.EVIDENCE:
        if len(cells) != len(values):
            raise PayloadError(
                "bad_layout", f"values: EVIDENCE has one value per cell, got {len(cells)} cells, {len(values)} values"
            )
    elif kind == Kind.KEYFRAME:
        if len(cells):
            raise PayloadError("bad_layout", f"cells: KEYFRAME has no cells, got {len(cells)}")
        if len(values) != n:
            raise PayloadError("bad_layout", f"values: KEYFRAME of {shape} has {n} values, got {len(values)}")
    elif len(cells) != 1 or len(values) != 1:
        raise PayloadError(
            "bad_layout", f"cells: {kind.name} has one cell and one value, got {len(cells)} and {len(values)}"
        )
    if cells.size:
        if cells.min() < 0 or cells.max() >= n:
            raise PayloadError("index_out_of_range", f"cells: indices must be in [0, {n}) for shape {shape}")
        # senders build sparse updates in order (np.flatnonzero), and receivers merge them as such
        if not np.all(cells[1:] > cells[:-1]):
            ordered = np.sort(cells)
            if np.any(ordered[1:] == ordered[:-1]):
                raise PayloadError("duplicate_index", "cells: duplicate cell index")
            raise PayloadError("unsorted_index", "cells: indices must be in ascending order")
    if not np.all(np.isfinite(values)):
        raise PayloadError("not_finite", "values: must be finite")


def _shape(value: Any) -> tuple[int, int]:
    if not (isinstance(value, (tuple, list)) and len(value) == 2):
        raise ValueError(f"shape: must be (rows, cols), got {value!r}")
    rows, cols = (_uint("shape", n, _UINT16_MAX) for n in value)
    if rows == 0 or cols == 0:
        raise ValueError(f"shape: rows and cols must be positive, got {(rows, cols)}")
    return rows, cols


def _flat(cell: tuple[int, int], shape: tuple[int, int]) -> int:
    rows, cols = _shape(shape)
    if not (isinstance(cell, (tuple, list)) and len(cell) == 2):
        raise ValueError(f"cell: must be (row, col), got {cell!r}")
    row, col = (_uint("cell", v, _UINT16_MAX) for v in cell)
    # without this check (row, col) = (0, cols) would silently alias (1, 0)
    if row >= rows or col >= cols:
        raise ValueError(f"cell: {(row, col)} is outside the grid {(rows, cols)}")
    return row * cols + col
