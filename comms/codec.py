"""Binary wire format of :class:`~comms.message.Message`, version 1.

A message is a fixed 44-byte header followed by the payload, all little-endian, no padding:

| offset           | size        | type      | field      | meaning                                         |
|------------------|-------------|-----------|------------|-------------------------------------------------|
| 0                | 4           | bytes     | magic      | ``b"SWRM"``                                     |
| 4                | 1           | u8        | version    | ``1``                                           |
| 5                | 1           | u8        | kind       | :class:`~comms.message.Kind` (1-4)              |
| 6                | 2           | u16       | flags      | bit 0 ``TAGGED`` (reserved); others must be 0   |
| 8                | 4           | u32       | mission    | mission id                                      |
| 12               | 2           | u16       | sender     | drone that put the message on the wire          |
| 14               | 2           | u16       | origin     | drone whose evidence/pose/intent it is          |
| 16               | 8           | u64       | seq        | origin's sequence number, below 2**63           |
| 24               | 8           | f64       | time       | simulated time                                  |
| 32               | 2           | u16       | rows       | grid rows                                       |
| 34               | 2           | u16       | cols       | grid columns                                    |
| 36               | 4           | u32       | n_cells    | number of cell indices                          |
| 40               | 4           | u32       | n_values   | number of values                                |
| 44               | 4 n_cells   | i32[]     | cells      | flat row-major cell indices                     |
| 44 + 4 n_cells   | 8 n_values  | f64[]     | values     | values (see the layout table of ``Message``)    |

The values are float64, not the float32 of DESIGN.md: the decentralised fusion must reproduce the
centralised map to 1e-9, and float32 keeps only about 7 significant digits of a log-likelihood
sum. Cell indices are int32 (grids up to 2**31 cells), which makes a sparse update 12 bytes a
cell rather than 16. Nothing is padded, so the values need not be 8-byte aligned in the buffer.

Flags: bit 0 (``FLAG_TAGGED``): 32 bytes of HMAC-SHA256 over header and payload, with the
mission's key, follow the values. :func:`encode` with a ``key`` sets it; :func:`decode` with a
``key`` requires it (``untagged`` otherwise) and checks the tag in constant time before it reads
the payload (``bad_tag``). A decoder without a key cannot check a tag and rejects a tagged
message (``bad_flags``), as it rejects every flag it does not know.

:func:`decode` checks, in this order, and raises :class:`DecodeError` with the first failing
reason (:data:`REASONS`):

| reason               | the bytes are rejected when                                              |
|----------------------|--------------------------------------------------------------------------|
| ``too_short``        | shorter than the header                                                  |
| ``too_long``         | longer than ``max_bytes`` (checked before anything else is read)         |
| ``bad_magic``        | the first four bytes are not ``b"SWRM"``                                 |
| ``bad_version``      | version is not 1                                                         |
| ``bad_kind``         | kind is not one of :class:`~comms.message.Kind`                          |
| ``bad_flags``        | a flag bit is set that this decoder does not implement                   |
| ``untagged``         | the decoder has a key and the message carries no tag                     |
| ``length_mismatch``  | the length is not header + 4 n_cells + 8 n_values (+ 32 if tagged)       |
| ``bad_tag``          | the tag is not the HMAC-SHA256 of header and payload under the key       |
| ``bad_time``         | time is NaN or infinite                                                  |
| ``bad_seq``          | seq is 2**63 or more (the top bit is reserved)                           |
| ``bad_shape``        | rows or cols is 0                                                        |
| ``shape_mismatch``   | an expected ``shape`` was given and the header's differs                 |
| ``bad_layout``       | counts do not fit the kind (keyframe with cells or not rows*cols values, |
|                      | evidence with n_cells != n_values, pose/intent without exactly 1 and 1)  |
| ``index_out_of_range`` | a cell index is negative or >= rows*cols                               |
| ``duplicate_index``  | a cell index appears twice                                               |
| ``unsorted_index``   | cell indices are distinct but not in ascending order                     |
| ``not_finite``       | a value is NaN or infinite                                               |
| ``replay``           | (:class:`Decoder` with ``reject_replays``) the origin already sent this  |
|                      | sequence number, or a later one, on this channel                         |
| ``unexpected``       | any other exception while decoding (only :class:`Decoder` reports it)    |

``bad_layout`` to ``not_finite`` are the checks of the :class:`~comms.message.Message`
constructor, reported under these codes (:class:`~comms.message.PayloadError`), so that a
message is validated once. The checks
that need state (the origin's last sequence number, later the tag's key) are the receiver's.
"""

from __future__ import annotations

import collections
import hashlib
import hmac
import math
import struct
from typing import Final, Literal, get_args

import numpy as np

from comms.message import SEQ_MAX, Kind, Message, PayloadError

MAGIC: Final = b"SWRM"
VERSION: Final = 1
FLAG_TAGGED: Final = 0x0001
"""An HMAC-SHA256 tag of header and payload follows the values."""
TAG_SIZE: Final = 32

_HEADER: Final = struct.Struct("<4sBBHIHHQdHHII")
HEADER_SIZE: Final = _HEADER.size
DEFAULT_MAX_BYTES: Final = HEADER_SIZE + 8 * 1000 * 1000
"""Largest message a decoder accepts by default: a keyframe of a 1000 x 1000 grid."""

_INT32_MAX: Final = 2**31 - 1
_KINDS: Final = frozenset(k.value for k in Kind)
_CELLS: Final = np.dtype("<i4")
_VALUES: Final = np.dtype("<f8")

Buffer = bytes | bytearray | memoryview
"""What :func:`decode` reads: any contiguous bytes (a Zenoh payload's ``to_bytes()``, a socket's buffer)."""

Reason = Literal[
    "too_short",
    "too_long",
    "bad_magic",
    "bad_version",
    "bad_kind",
    "bad_flags",
    "untagged",
    "length_mismatch",
    "bad_tag",
    "bad_time",
    "bad_seq",
    "bad_shape",
    "shape_mismatch",
    "bad_layout",
    "index_out_of_range",
    "duplicate_index",
    "unsorted_index",
    "not_finite",
    "replay",
    "unexpected",
]
"""Why bytes were rejected (the table in the module docstring)."""
REASONS: Final[tuple[Reason, ...]] = get_args(Reason)


class DecodeError(ValueError):
    """Bytes that are not a valid message; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason: str, detail: str = "") -> None:
        # a typo in a code would otherwise become a new, undocumented counter key
        if reason not in REASONS:
            raise ValueError(f"reason: must be one of {REASONS}, got {reason!r}")
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason: str = reason
        """Short code of the first check that failed."""


def encode(message: Message, key: bytes | None = None) -> bytes:
    """The bytes of ``message`` (version 1), tagged with HMAC-SHA256 under ``key`` if given.

    Raises :class:`ValueError` if a cell index does not fit the int32 of the wire, which only a
    grid of more than 2**31 cells allows.
    """
    cells = message.cells
    if cells.size and cells.max() > _INT32_MAX:
        raise ValueError(f"cells: index {int(cells.max())} does not fit the int32 of the wire format")
    rows, cols = message.shape
    header = _HEADER.pack(
        MAGIC,
        VERSION,
        message.kind,
        0 if key is None else FLAG_TAGGED,
        message.mission,
        message.sender,
        message.origin,
        message.seq,
        message.time,
        rows,
        cols,
        cells.size,
        message.values.size,
    )
    body = b"".join((header, cells.astype(_CELLS).tobytes(), message.values.astype(_VALUES, copy=False).tobytes()))
    if key is None:
        return body
    return body + hmac.new(key, body, hashlib.sha256).digest()


def decode(
    data: Buffer,
    *,
    shape: tuple[int, int] | None = None,
    max_bytes: int = DEFAULT_MAX_BYTES,
    key: bytes | None = None,
) -> Message:
    """The message in ``data``, or :class:`DecodeError` with the reason it is not one.

    ``shape``, if given, is the grid the receiver expects (``shape_mismatch`` otherwise);
    ``max_bytes`` bounds the length before the payload is read; ``key``, if given, is the
    mission's key: the message must carry a valid tag under it. The returned arrays are copies,
    so ``data`` can be reused.
    """
    size = len(data)
    if size < HEADER_SIZE:
        raise DecodeError("too_short", f"{size} bytes, the header alone has {HEADER_SIZE}")
    if size > max_bytes:
        raise DecodeError("too_long", f"{size} bytes, at most {max_bytes} accepted")
    magic, version, kind, flags, mission, sender, origin, seq, time, rows, cols, n_cells, n_values = (
        _HEADER.unpack_from(data)
    )
    if magic != MAGIC:
        raise DecodeError("bad_magic", f"{magic!r}")
    if version != VERSION:
        raise DecodeError("bad_version", f"version {version}, this decoder reads {VERSION}")
    if kind not in _KINDS:
        raise DecodeError("bad_kind", f"kind {kind}")
    known = 0 if key is None else FLAG_TAGGED
    if flags & ~known:
        raise DecodeError("bad_flags", f"flags {flags:#06x}")
    tagged = bool(flags & FLAG_TAGGED)
    if key is not None and not tagged:
        raise DecodeError("untagged", "the mission has a key and the message no tag")
    expected = HEADER_SIZE + _CELLS.itemsize * n_cells + _VALUES.itemsize * n_values + (TAG_SIZE if tagged else 0)
    if size != expected:
        raise DecodeError("length_mismatch", f"{size} bytes, the header announces {expected}")
    if tagged:
        assert key is not None
        body = memoryview(data)[: size - TAG_SIZE]
        if not hmac.compare_digest(hmac.new(key, body, hashlib.sha256).digest(), bytes(data[size - TAG_SIZE :])):
            raise DecodeError("bad_tag", "the tag does not match the mission's key")
    if not math.isfinite(time):
        raise DecodeError("bad_time", f"time {time}")
    if seq > SEQ_MAX:
        raise DecodeError("bad_seq", f"seq {seq} is above {SEQ_MAX}")
    if rows == 0 or cols == 0:
        raise DecodeError("bad_shape", f"shape {(rows, cols)}")
    if shape is not None and (rows, cols) != tuple(shape):
        raise DecodeError("shape_mismatch", f"shape {(rows, cols)}, expected {tuple(shape)}")
    cells = np.frombuffer(data, _CELLS, n_cells, HEADER_SIZE)
    values = np.frombuffer(data, _VALUES, n_values, HEADER_SIZE + _CELLS.itemsize * n_cells)
    try:
        return Message(Kind(kind), mission, sender, origin, seq, time, (rows, cols), cells, values)
    except PayloadError as error:
        raise DecodeError(error.reason, str(error)) from None


_CHANNEL: Final = {Kind.EVIDENCE: "evidence", Kind.KEYFRAME: "evidence", Kind.POSE: "pose", Kind.INTENT: "intent"}
"""Sequence numbers count per origin and channel; evidence and keyframes share one counter."""


class Decoder:
    """Decodes bytes from the network without ever raising, counting what it rejects.

    One per receiving loop (it is not thread-safe). ``shape`` is the grid this receiver
    expects (None accepts any) and ``max_bytes`` the length limit (see :func:`decode`).

    >>> decoder = Decoder(shape=(100, 100))
    >>> decoder.decode(b"junk") is None, decoder.rejected["too_short"], decoder.accepted
    (True, 1, 0)
    """

    def __init__(
        self,
        shape: tuple[int, int] | None = None,
        *,
        max_bytes: int = DEFAULT_MAX_BYTES,
        key: bytes | None = None,
        reject_replays: bool = False,
    ) -> None:
        if shape is not None:
            if not (
                isinstance(shape, (tuple, list))
                and len(shape) == 2
                and all(isinstance(v, (int, np.integer)) and 0 < v < 2**16 for v in shape)
            ):
                raise ValueError(f"shape: must be None or (rows, cols), each in [1, 65535], got {shape!r}")
            shape = (int(shape[0]), int(shape[1]))
        if max_bytes < HEADER_SIZE:
            raise ValueError(f"max_bytes: must be at least the header size {HEADER_SIZE}, got {max_bytes}")
        self.shape: tuple[int, int] | None = shape
        """Expected grid, or None for any."""
        self.max_bytes: int = max_bytes
        """Longest message accepted."""
        self.accepted: int = 0
        """Number of messages decoded."""
        self.rejected: collections.Counter[str] = collections.Counter()
        """Number of rejected inputs per reason (:data:`REASONS`)."""
        self.key = key
        """The mission's key (tags required and checked), or None (insecure)."""
        self.reject_replays = reject_replays
        """Drop a message whose origin already sent that sequence number or a later one."""
        self._last_seq: dict[tuple[int, int, str], int] = {}

    @property
    def total_rejected(self) -> int:
        """Number of rejected inputs, all reasons together."""
        return sum(self.rejected.values())

    def decode(self, data: Buffer) -> Message | None:
        """The message in ``data``, or None (counted in :attr:`rejected`) if it is not one."""
        try:
            message = decode(data, shape=self.shape, max_bytes=self.max_bytes, key=self.key)
            if self.reject_replays:
                channel = (message.mission, message.origin, _CHANNEL[message.kind])
                if message.seq <= self._last_seq.get(channel, -1):
                    raise DecodeError("replay", f"seq {message.seq} of drone {message.origin}")
                self._last_seq[channel] = message.seq
        except DecodeError as error:
            self.rejected[error.reason] += 1
            return None
        except Exception:
            # a bug in decode must cost one message, not the agent: bytes come from anyone
            self.rejected["unexpected"] += 1
            return None
        self.accepted += 1
        return message
