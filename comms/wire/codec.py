"""Binary wire format of :class:`~comms.wire.message.Message`, version 2 (every byte: ``docs/wire.md``).

Sized for the links such drones have (an acoustic modem's 64-byte frames): a 30-byte header, a
kind-specific payload, and a 16-byte tag. Little-endian, no padding.

| offset | size | type | field   | meaning                                                      |
|--------|------|------|---------|--------------------------------------------------------------|
| 0      | 1    | u8   | head    | ``version << 4 | kind`` (version 2, :class:`~comms.wire.message.Kind`) |
| 1      | 1    | u8   | flags   | bit 0 ``TAGGED``, bit 1 ``SIGNED``; others must be 0          |
| 2      | 4    | u32  | mission | mission id                                                   |
| 6      | 4    | u32  | params  | fingerprint of the mission's parameters                      |
| 10     | 2    | u16  | sender  | drone that put the message on the wire                       |
| 12     | 2    | u16  | origin  | drone whose scans/pose/intent it is                          |
| 14     | 8    | u64  | seq     | origin's number of the message, below 2**63                  |
| 22     | 8    | f64  | time    | mission time the origin made it                              |

Payloads (cells are ``(x, y)`` u16 pairs):

| kind   | payload                                                                                  |
|--------|------------------------------------------------------------------------------------------|
| PHASE  | ``x, y, scans`` (3 × u16), then one ``(x, y)`` per detection to the end                   |
| LOG    | ``count`` (u16), then per batch ``seq`` (u64), ``x, y, scans, k`` (4 × u16), ``k`` cells    |
| POSE   | ``x, y`` (2 × u16), ``phase`` (u8)                                                       |
| INTENT | ``x, y, scans`` (3 × u16)                                                                |

Flags: bit 0 (``FLAG_TAGGED``): the first 16 bytes of HMAC-SHA256 over header and payload, under
the mission's key, follow the payload (a tag truncated to 128 bits, as RFC 2104 and NIST SP 800-107
allow: forging one takes about 2**128 tries, and a receiver accepts a tag only once it checked it,
so there is no oracle to try them against). :func:`encode` with a ``key`` sets it; :func:`decode` with
a ``key`` requires it (``untagged`` otherwise) and checks the tag in constant time before it reads
the payload (``bad_tag``). A decoder without a key rejects a tagged message (``bad_flags``).

Flags: bit 1 (``FLAG_SIGNED``), instead of bit 0 in a mission with identities (:mod:`comms.wire.identity`):
the sender's 64-byte Ed25519 signature follows the payload, over ``SIGNED_DOMAIN``, the key (the run's)
and header and payload (:func:`signed_bytes`). :func:`encode` with a ``signer`` sets it; :func:`decode`
with a ``roster`` requires it (``unsigned`` otherwise) and verifies it against the roster's key of the
header's ``sender`` before it reads the payload (``bad_signature``; a sender the roster does not name
too). A holder of the mission's key can then tag, but not sign, in another drone's name.

The values the receivers' maps get are computed from the scans, not carried: the grid size is not
on the wire, the parameter fingerprint stands for it and for everything else the evidence of a scan
depends on (``params_mismatch`` when it differs from the receiver's).

:func:`decode` checks, in this order, and raises :class:`DecodeError` with the first failing reason
(``docs/wire.md`` §5 has the same table with every detail):

| reason            | the bytes are rejected when                                                  |
|-------------------|------------------------------------------------------------------------------|
| ``too_long``      | longer than ``max_bytes`` (checked before anything else is read)             |
| ``too_short``     | shorter than the header                                                      |
| ``bad_version``   | the version nibble is not 2                                                  |
| ``bad_kind``      | the kind nibble is not one of :class:`~comms.wire.message.Kind`              |
| ``bad_flags``     | a flag bit is set that this decoder does not implement                       |
| ``untagged``      | the decoder has a key and the message carries no tag                         |
| ``unsigned``      | the decoder has a roster and the message carries no signature                |
| ``length_mismatch`` | a tagged (signed) message is shorter than header and tag (signature)       |
| ``bad_tag``       | the tag is not the HMAC-SHA256 (first 16 bytes) of the rest under the key    |
| ``bad_signature`` | the signature is not the sender's (the roster's key of ``sender``) over the rest |
| ``bad_time``      | time is NaN or infinite                                                      |
| ``bad_seq``       | seq is 2**63 or more (the top bit is reserved)                               |
| ``params_mismatch`` | the fingerprint is not the receiver's                                      |
| ``length_mismatch`` | the payload does not fit its kind (a LOG is read batch by batch; a batch's |
|                   | seq of 2**63 or more is ``bad_seq`` as it is read)                           |
| ``bad_layout``    | a LOG of no batch, or of more than 65535; a batch of more than 65535 detections |
| ``unsorted``, ``off_grid``, ``bad_scans`` | batch by batch: a seq not above the previous batch's, the cell off |
|                   | the grid, no scans, a detection off the grid, detections not in ascending ``x*b+y`` |
| ``bad_layout``    | a LOG whose seq is not its newest batch's                                    |
| ``off_grid``, ``bad_phase``, ``bad_scans`` | a POSE's or INTENT's cell off the grid; then an unknown phase |
|                   | code, or an intent planning no scan                                          |
| ``replay``        | (:class:`Decoder` with ``reject_replays``) the origin already sent this      |
|                   | sequence number, or a later one, on this channel                             |
| ``unexpected``    | any other exception while decoding (only :class:`Decoder` reports it)        |
"""

from __future__ import annotations

import collections
import functools
import hashlib
import hmac
import math
import struct
from typing import Final, Literal, get_args

import numpy as np

from comms.wire.identity import SIGNATURE_SIZE, Identity, Roster
from comms.wire.message import SEQ_MAX, Kind, Message, PayloadError
from swarm.fusion import ScanBatch

VERSION: Final = 2
FLAG_TAGGED: Final = 0x01
"""A 16-byte HMAC-SHA256 tag of header and payload follows the payload."""
TAG_SIZE: Final = 16
FLAG_SIGNED: Final = 0x02
"""The sender's Ed25519 signature (:data:`~comms.wire.identity.SIGNATURE_SIZE` bytes) follows the payload."""
SIGNED_DOMAIN: Final = b"swarm-search message v2"
"""What a codec message's signature covers first (:func:`signed_bytes`): no other signed object starts so."""

_HEADER: Final = struct.Struct("<BBIIHHQd")
HEADER_SIZE: Final = _HEADER.size
_SENDER: Final = struct.Struct("<H")
_SENDER_OFFSET: Final = 10
_XYN: Final = struct.Struct("<HHH")
_POSE: Final = struct.Struct("<HHB")
_LOG_COUNT: Final = struct.Struct("<H")
_LOG_BATCH: Final = struct.Struct("<QHHHH")
_CELL: Final = np.dtype("<u2")
DEFAULT_MAX_BYTES: Final = 1 << 20
"""Largest message a decoder accepts by default (a LOG of a long mission is a few kB)."""

Buffer = bytes | bytearray | memoryview
"""What :func:`decode` reads: any contiguous bytes (a Zenoh payload's ``to_bytes()``, a socket's buffer)."""

Reason = Literal[
    "too_short",
    "too_long",
    "bad_version",
    "bad_kind",
    "bad_flags",
    "untagged",
    "unsigned",
    "length_mismatch",
    "bad_tag",
    "bad_signature",
    "bad_time",
    "bad_seq",
    "params_mismatch",
    "bad_layout",
    "off_grid",
    "bad_scans",
    "unsorted",
    "bad_phase",
    "replay",
    "unexpected",
]
"""Why bytes were rejected (the table in the module docstring)."""
REASONS: Final[tuple[Reason, ...]] = get_args(Reason)
_KINDS: Final = frozenset(k.value for k in Kind)


class DecodeError(ValueError):
    """Bytes that are not a valid message; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason: str, detail: str = "") -> None:
        # a typo in a code would otherwise become a new, undocumented counter key
        if reason not in REASONS:
            raise ValueError(f"reason: must be one of {REASONS}, got {reason!r}")
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason: str = reason
        """Short code of the first check that failed."""


def tag(key: bytes, body: bytes | memoryview) -> bytes:
    """The message tag: HMAC-SHA256 of ``body`` under ``key``, truncated to :data:`TAG_SIZE` bytes."""
    return hmac.new(key, body, hashlib.sha256).digest()[:TAG_SIZE]


def signed_bytes(key: bytes | None, body: bytes | memoryview) -> bytes:
    """What a message's signature covers: :data:`SIGNED_DOMAIN`, the key's length (one byte) and the key it is
    sent under (the run's: a message of one run is not valid in another), then header and payload."""
    key = key or b""
    return SIGNED_DOMAIN + bytes([len(key)]) + key + bytes(body)


def _cells_bytes(cells: np.ndarray) -> bytes:
    return cells.astype(_CELL).tobytes()


def encode(message: Message, key: bytes | None = None, signer: Identity | None = None) -> bytes:
    """The bytes of ``message`` (version 2): signed by ``signer`` (whose id must be the message's ``sender``)
    under ``key`` if a signer is given, else tagged under ``key`` if given."""
    if signer is not None and signer.who != message.sender:
        raise ValueError(f"signer: drone {signer.who} cannot sign a message drone {message.sender} sends")
    header = _HEADER.pack(
        VERSION << 4 | message.kind,
        FLAG_SIGNED if signer is not None else 0 if key is None else FLAG_TAGGED,
        message.mission,
        message.params,
        message.sender,
        message.origin,
        message.seq,
        message.time,
    )
    if message.kind is Kind.PHASE:
        (batch,) = message.batches
        payload = _XYN.pack(*batch.position, batch.scans) + _cells_bytes(batch.detections)
    elif message.kind is Kind.LOG:
        parts = [_LOG_COUNT.pack(len(message.batches))]
        for batch in message.batches:
            parts.append(_LOG_BATCH.pack(batch.seq, *batch.position, batch.scans, len(batch.detections)))
            parts.append(_cells_bytes(batch.detections))
        payload = b"".join(parts)
    elif message.kind is Kind.POSE:
        assert message.cell is not None
        payload = _POSE.pack(*message.cell, message.value)
    else:
        assert message.cell is not None
        payload = _XYN.pack(*message.cell, message.value)
    body = header + payload
    if signer is not None:
        return body + signer.sign(signed_bytes(key, body))
    return body if key is None else body + tag(key, body)


def authenticate(
    data: Buffer, *, key: bytes | None, max_bytes: int = DEFAULT_MAX_BYTES, roster: Roster | None = None
) -> int:
    """Check what :func:`decode` checks before the payload: length, version, kind, flags and, under ``key``,
    the tag, or with a ``roster`` the sender's signature; the end of the payload, or :class:`DecodeError`
    saying why not.

    The cheap part of decoding (one HMAC or one signature check over the bytes at most, nothing allocated
    from the payload): receivers run it as messages arrive, so that forged ones are dropped before they take
    any room.
    """
    size = len(data)
    if size > max_bytes:
        raise DecodeError("too_long", f"{size} bytes, at most {max_bytes} accepted")
    if size < HEADER_SIZE:
        raise DecodeError("too_short", f"{size} bytes, the header alone has {HEADER_SIZE}")
    head, flags = data[0], data[1]
    if head >> 4 != VERSION:
        raise DecodeError("bad_version", f"version {head >> 4}, this decoder reads {VERSION}")
    kind = head & 0x0F
    if kind not in _KINDS:
        raise DecodeError("bad_kind", f"kind {kind}")
    known = FLAG_SIGNED if roster is not None else 0 if key is None else FLAG_TAGGED
    if flags & ~known:
        raise DecodeError("bad_flags", f"flags {flags:#04x}")
    if roster is not None:
        if not flags & FLAG_SIGNED:
            raise DecodeError("unsigned", "the mission has identities and the message no signature")
        end = size - SIGNATURE_SIZE
        if end < HEADER_SIZE:
            raise DecodeError("length_mismatch", f"{size} bytes cannot hold a header and a signature")
        view = memoryview(data)
        (sender,) = _SENDER.unpack_from(data, _SENDER_OFFSET)
        if not _signed_by(roster, sender, bytes(view[end:size]), signed_bytes(key, view[:end])):
            raise DecodeError("bad_signature", f"the signature is not drone {sender}'s")
        return end
    tagged = bool(flags & FLAG_TAGGED)
    if key is not None and not tagged:
        raise DecodeError("untagged", "the mission has a key and the message no tag")
    end = size - (TAG_SIZE if tagged else 0)
    if end < HEADER_SIZE:
        raise DecodeError("length_mismatch", f"{size} bytes cannot hold a header and a tag")
    if tagged:
        assert key is not None
        view = memoryview(data)
        if not hmac.compare_digest(tag(key, view[:end]), bytes(view[end:size])):
            raise DecodeError("bad_tag", "the tag does not match the mission's key")
    return end


@functools.lru_cache(maxsize=4096)
def _signed_by(roster: Roster, sender: int, signature: bytes, signed: bytes) -> bool:
    """:meth:`Roster.verify <comms.wire.identity.Roster.verify>`, once per message: a receiver checks what arrives
    as it arrives (:func:`authenticate`, on its transport's thread) and decodes it later, and one signature check
    costs about a hundred times the cache's lookup."""
    return roster.verify(sender, signature, signed)


def decode(
    data: Buffer,
    *,
    b: int,
    params: int | None = None,
    max_bytes: int = DEFAULT_MAX_BYTES,
    key: bytes | None = None,
    roster: Roster | None = None,
) -> Message:
    """The message in ``data`` for a receiver on a ``b x b`` grid, or :class:`DecodeError` saying why not.

    ``params``, if given, is the receiver's parameter fingerprint (``params_mismatch`` otherwise);
    ``max_bytes`` bounds the length before anything is read; ``key``, if given, is the mission's key:
    the message must carry a valid tag under it, or with ``roster`` its sender's signature under it. The
    message holds copies, so ``data`` can be reused.
    """
    end = authenticate(data, key=key, max_bytes=max_bytes, roster=roster)
    _, _, mission, fingerprint, sender, origin, seq, time = _HEADER.unpack_from(data)
    kind = data[0] & 0x0F
    view = memoryview(data)
    if not math.isfinite(time):
        raise DecodeError("bad_time", f"time {time}")
    if seq > SEQ_MAX:
        raise DecodeError("bad_seq", f"seq {seq} is above {SEQ_MAX}")
    if params is not None and fingerprint != params:
        raise DecodeError("params_mismatch", f"parameters {fingerprint:#010x}, this receiver's are {params:#010x}")
    payload = view[HEADER_SIZE:end]
    batches: tuple[ScanBatch, ...] = ()
    cell = None
    value = 0
    if kind == Kind.PHASE:
        if len(payload) < _XYN.size or (len(payload) - _XYN.size) % 4:
            raise DecodeError("length_mismatch", f"a PHASE payload of {len(payload)} bytes")
        x, y, scans = _XYN.unpack_from(payload)
        batches = (ScanBatch(seq, (x, y), scans, _read_cells(payload, _XYN.size, (len(payload) - _XYN.size) // 4)),)
    elif kind == Kind.LOG:
        batches = _read_log(payload)
    else:
        layout = _POSE if kind == Kind.POSE else _XYN
        if len(payload) != layout.size:
            raise DecodeError(
                "length_mismatch", f"a {Kind(kind).name} payload has {layout.size} bytes, not {len(payload)}"
            )
        x, y, value = layout.unpack_from(payload)
        cell = (x, y)
    try:
        return Message(Kind(kind), mission, fingerprint, sender, origin, seq, time, b, batches, cell, value)
    except PayloadError as error:
        raise DecodeError(error.reason, str(error)) from None


@functools.lru_cache(maxsize=256)
def _shared_decode(
    data: bytes, b: int, params: int | None, max_bytes: int, key: bytes | None, roster: Roster | None
) -> Message:
    """:func:`decode`, once for all the receivers of the same bytes under the same settings (a team simulated in
    one process: each of N receivers would decode every message, and hold a copy of each batch). A decoded
    message is immutable (its cells read only), so the receivers share it; a refusal is not kept."""
    return decode(data, b=b, params=params, max_bytes=max_bytes, key=key, roster=roster)


def _read_cells(payload: memoryview, offset: int, count: int) -> np.ndarray:
    cells = np.frombuffer(payload, _CELL, 2 * count, offset).astype(np.int64).reshape(count, 2)
    cells.setflags(write=False)
    return cells


def _read_log(payload: memoryview) -> tuple[ScanBatch, ...]:
    if len(payload) < _LOG_COUNT.size:
        raise DecodeError("length_mismatch", "a LOG payload without its count")
    (count,) = _LOG_COUNT.unpack_from(payload)
    offset = _LOG_COUNT.size
    batches = []
    for _ in range(count):
        if offset + _LOG_BATCH.size > len(payload):
            raise DecodeError("length_mismatch", f"a LOG of {count} batches ends at byte {offset}")
        seq, x, y, scans, k = _LOG_BATCH.unpack_from(payload, offset)
        offset += _LOG_BATCH.size
        if offset + 4 * k > len(payload):
            raise DecodeError("length_mismatch", f"a LOG batch of {k} detections ends past the payload")
        if seq > SEQ_MAX:
            raise DecodeError("bad_seq", f"batch seq {seq} is above {SEQ_MAX}")
        batches.append(ScanBatch(seq, (x, y), scans, _read_cells(payload, offset, k)))
        offset += 4 * k
    if offset != len(payload):
        raise DecodeError("length_mismatch", f"{len(payload) - offset} bytes after the LOG's {count} batches")
    return tuple(batches)


_CHANNEL: Final = {Kind.PHASE: "evidence", Kind.LOG: "log", Kind.POSE: "pose", Kind.INTENT: "intent"}


class Decoder:
    """Decodes bytes from the network without ever raising, counting what it rejects.

    One per receiving loop (it is not thread-safe). ``b`` is the receiver's grid, ``params`` its
    parameter fingerprint (None accepts any) and ``max_bytes`` the length limit (see :func:`decode`).
    ``reject_replays`` drops a message whose origin already sent that seq or a later one on the same
    channel (PHASE, LOG, POSE and INTENT count apart): for a listener that keeps only the newest of
    each; a drone's fusion needs no such check (it applies each batch once) and would lose the
    batches of reordered phases to it.

    >>> decoder = Decoder(b=100)
    >>> decoder.decode(b"junk") is None, decoder.rejected["too_short"], decoder.accepted
    (True, 1, 0)
    """

    def __init__(
        self,
        b: int,
        *,
        params: int | None = None,
        max_bytes: int = DEFAULT_MAX_BYTES,
        key: bytes | None = None,
        reject_replays: bool = False,
        roster: Roster | None = None,
    ) -> None:
        if isinstance(b, bool) or not isinstance(b, (int, np.integer)) or not 1 <= b <= 2**16 - 1:
            raise ValueError(f"b: must be an integer in [1, 65535], got {b!r}")
        if max_bytes < HEADER_SIZE:
            raise ValueError(f"max_bytes: must be at least the header size {HEADER_SIZE}, got {max_bytes}")
        self.b = int(b)
        """The receiver's grid size."""
        self.params = params
        """The receiver's parameter fingerprint, or None for any."""
        self.max_bytes: int = max_bytes
        """Longest message accepted."""
        self.accepted: int = 0
        """Number of messages decoded."""
        self.rejected: collections.Counter[str] = collections.Counter()
        """Number of rejected inputs per reason (:data:`REASONS`)."""
        self.key = key
        """The mission's key (tags required and checked), or None (insecure)."""
        self.roster = roster
        """The mission's identities (each message's signature by its sender required and checked instead of
        a tag), or None."""
        self.reject_replays = reject_replays
        self._last_seq: dict[tuple[int, int, str], int] = {}

    @property
    def total_rejected(self) -> int:
        """Number of rejected inputs, all reasons together."""
        return sum(self.rejected.values())

    def decode(self, data: Buffer) -> Message | None:
        """The message in ``data``, or None (counted in :attr:`rejected`) if it is not one."""
        try:
            if type(data) is bytes:
                message = _shared_decode(data, self.b, self.params, self.max_bytes, self.key, self.roster)
            else:
                message = decode(
                    data, b=self.b, params=self.params, max_bytes=self.max_bytes, key=self.key, roster=self.roster
                )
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
