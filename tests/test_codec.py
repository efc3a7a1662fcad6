"""The wire format, version 2: round trips, the byte layout, every rejection reason, Message validation, fuzzing.

The layout is written out here with :mod:`struct` rather than taken from the codec, so that a change of
the bytes fails a test. The helpers at the end (:func:`fuzz_messages`, :func:`mutate`,
:class:`FusionCheck`) are shared with ``tests/test_codec_security.py`` and ``tests/test_zenoh_fuzz.py``.
"""

from __future__ import annotations

import doctest
import struct
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np
import pytest

import comms.wire.codec
from comms import DecodeError, Decoder, Kind, Message, decode, encode
from comms.wire.codec import DEFAULT_MAX_BYTES, FLAG_SIGNED, FLAG_TAGGED, HEADER_SIZE, REASONS, TAG_SIZE, signed_bytes
from comms.wire.identity import SIGNATURE_SIZE, Identity, issue
from comms.wire.message import SEQ_MAX, PayloadError, Phase
from comms.wire.peer import DronePeer
from swarm.fusion import MAX_SCANS, Fusion, ScanBatch
from swarm.params import SearchParams
from swarm.threatmap import ThreatMap, scan_evidence

B = 9
"""Grid of the unit tests (any b works: the codec never sees the parameters behind a fingerprint)."""
FP = 0x1B5C455D
"""A parameter fingerprint."""
HEADER = struct.Struct("<BBIIHHQd")
"""head, flags, mission, params, sender, origin, seq, time."""
NAN, INF = float("nan"), float("inf")


def cells(*pairs: tuple[int, int]) -> np.ndarray:
    """``(k, 2)`` int64 cells."""
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


def batch(seq: int, position: tuple[int, int], scans: int, *detections: tuple[int, int]) -> ScanBatch:
    return ScanBatch(seq, position, scans, cells(*detections))


def _detections(detections: Iterable) -> np.ndarray:
    """An array as given (to test the constructor's checks), else the pairs as ``(k, 2)`` cells."""
    return detections if isinstance(detections, np.ndarray) else cells(*detections)


def phase(
    seq: int = 17, position: tuple[int, int] = (4, 5), scans: int = 15, detections: Iterable = (), **fields: object
) -> Message:
    """A PHASE message of drone 3 on mission 42 (``fields`` override the header's)."""
    header: dict[str, object] = {"mission": 42, "params": FP, "sender": 3, "origin": 3, "time": 12.5, "b": B}
    header.update(fields)
    only = ScanBatch(seq, position, scans, _detections(detections))
    return Message(Kind.PHASE, seq=seq, batches=(only,), **header)  # type: ignore[arg-type]


def log(*batches: ScanBatch, **fields: object) -> Message:
    header: dict[str, object] = {"mission": 42, "params": FP, "sender": 3, "origin": 3, "time": 20.0, "b": B}
    header.update(fields)
    seq = header.pop("seq", batches[-1].seq if batches else 0)
    return Message(Kind.LOG, seq=seq, batches=tuple(batches), **header)  # type: ignore[arg-type]


def pose(cell: tuple[int, int] = (8, 0), value: int = Phase.MOVE, seq: int = 19, **fields: object) -> Message:
    header: dict[str, object] = {"mission": 42, "params": FP, "sender": 3, "origin": 3, "time": 13.5, "b": B}
    header.update(fields)
    return Message(Kind.POSE, seq=seq, cell=cell, value=value, **header)  # type: ignore[arg-type]


def intent(cell: tuple[int, int] = (2, 1), value: int = 15, seq: int = 2, **fields: object) -> Message:
    header: dict[str, object] = {"mission": 42, "params": FP, "sender": 3, "origin": 4, "time": 0.0, "b": B}
    header.update(fields)
    return Message(Kind.INTENT, seq=seq, cell=cell, value=value, **header)  # type: ignore[arg-type]


EXTREME_B = 2**16 - 1


def _messages() -> dict[str, Message]:
    return {
        "phase_no_detection": phase(),
        "phase_one_detection": phase(detections=[(4, 6)]),
        # duplicates: a cell detected in two scans of the batch appears twice
        "phase_duplicates": phase(scans=40, detections=[(0, 0), (0, 8), (3, 4), (3, 4), (3, 4), (8, 8)]),
        "phase_relayed": phase(seq=3, sender=9, detections=[(4, 4), (5, 5)]),
        "log_one_batch": log(batch(17, (4, 5), 15, (4, 6))),
        "log_several_batches": log(
            batch(2, (0, 0), 1),
            batch(3, (8, 8), 12, (7, 7), (7, 7), (8, 8)),
            batch(10, (4, 4), MAX_SCANS, (0, 1), (1, 0)),
            batch(2**40, (2, 3), 7, (2, 3)),
            time=33.25,
        ),
        "log_relayed_copy": log(batch(5, (1, 1), 3), batch(6, (1, 2), 3, (1, 2)), sender=0, origin=7),
        **{f"pose_{p.name}": pose(value=p) for p in Phase},
        "intent": intent(),
        "extremes_phase": Message(
            Kind.PHASE,
            mission=2**32 - 1,
            params=2**32 - 1,
            sender=2**16 - 1,
            origin=2**16 - 1,
            seq=SEQ_MAX,
            time=-0.0,
            b=EXTREME_B,
            batches=(
                batch(SEQ_MAX, (EXTREME_B - 1, 0), MAX_SCANS, (0, EXTREME_B - 1), (EXTREME_B - 1, EXTREME_B - 1)),
            ),
        ),
        "extremes_pose": pose(
            cell=(EXTREME_B - 1, EXTREME_B - 1),
            mission=0,
            params=0,
            sender=0,
            origin=0,
            seq=0,
            time=5e-324,
            b=EXTREME_B,
        ),
        "extremes_intent": intent(
            cell=(0, EXTREME_B - 1), value=2**16 - 1, seq=SEQ_MAX, time=-1.7976931348623157e308, b=EXTREME_B
        ),
    }


MESSAGES = _messages()


def expected_bytes(message: Message) -> bytes:
    """The bytes of ``message`` as docs/wire.md lays them out, built without the codec."""
    header = HEADER.pack(
        0x20 | int(message.kind),
        0,
        message.mission,
        message.params,
        message.sender,
        message.origin,
        message.seq,
        message.time,
    )
    if message.kind is Kind.PHASE:
        (only,) = message.batches
        payload = struct.pack("<3H", *only.position, only.scans)
        payload += b"".join(struct.pack("<2H", x, y) for x, y in only.detections.tolist())
    elif message.kind is Kind.LOG:
        payload = struct.pack("<H", len(message.batches))
        for one in message.batches:
            payload += struct.pack("<Q4H", one.seq, *one.position, one.scans, len(one.detections))
            payload += b"".join(struct.pack("<2H", x, y) for x, y in one.detections.tolist())
    elif message.kind is Kind.POSE:
        payload = struct.pack("<2HB", *message.cell, message.value)
    else:
        payload = struct.pack("<3H", *message.cell, message.value)
    return header + payload


def expected_size(message: Message) -> int:
    if message.kind is Kind.PHASE:
        return 30 + 6 + 4 * len(message.batches[0].detections)
    if message.kind is Kind.LOG:
        return 30 + 2 + sum(16 + 4 * len(one.detections) for one in message.batches)
    return 30 + (5 if message.kind is Kind.POSE else 6)


# ------------------------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("name", MESSAGES)
def test_round_trip_of_every_kind_is_bit_exact(name: str) -> None:
    message = MESSAGES[name]
    data = encode(message)
    decoded = decode(data, b=message.b)
    assert decoded == message
    assert encode(decoded) == data
    assert struct.pack("<d", decoded.time) == struct.pack("<d", message.time)  # -0.0 and denormals too
    for got, sent in zip(decoded.batches, message.batches):
        assert got.detections.dtype == np.int64 and got.detections.shape == sent.detections.shape
        assert not got.detections.flags.writeable
        assert got.detections.tolist() == sent.detections.tolist()  # duplicates kept, order kept
    if decoded.kind in (Kind.PHASE, Kind.LOG):
        assert decoded.batches[-1].seq == decoded.seq  # the newest batch's


@pytest.mark.parametrize("name", MESSAGES)
def test_bytes_are_the_documented_layout_and_size(name: str) -> None:
    message = MESSAGES[name]
    data = encode(message)
    assert data == expected_bytes(message)
    assert len(data) == expected_size(message)
    assert len(encode(message, b"k")) == len(data) + TAG_SIZE


def test_sizes_fit_the_acoustic_frame() -> None:
    assert HEADER_SIZE == HEADER.size == 30 and TAG_SIZE == 16
    # a tagged PHASE of up to 3 detections, a tagged pose and a tagged intent fit one 64-byte frame
    assert len(encode(phase(detections=[(1, 1), (2, 2), (3, 3)]), b"k")) == 64
    assert len(encode(pose(), b"k")) == 51 and len(encode(intent(), b"k")) == 52
    assert len(encode(MESSAGES["log_several_batches"])) == 30 + 2 + 4 * 16 + 4 * 6


def test_round_trip_is_exact_in_float64_time() -> None:
    for time in (np.nextafter(1.0, 2.0), 1e-310, 2.0**1023, -12.375, 0.1):
        message = phase(time=time)
        assert decode(encode(message), b=B).time == time
    assert phase(time=np.float32(0.5)).time == 0.5 and type(phase(time=np.int64(3)).time) is float


def test_decode_takes_any_buffer_and_keeps_copies() -> None:
    message = MESSAGES["phase_duplicates"]
    data = bytearray(encode(message))
    for buffer in (bytes(data), data, memoryview(data)):
        assert decode(buffer, b=B) == message
    decoded = decode(data, b=B)
    data[36:40] = b"\xff" * 4  # the first detection's bytes
    assert decoded == message


def test_the_length_limit_comes_before_anything_else() -> None:
    k = 2**16 - 1
    many = Message(Kind.PHASE, 1, FP, 0, 0, 0, 0.0, 1, (ScanBatch(0, (0, 0), 1, np.zeros((k, 2), np.int64)),))
    data = encode(many)
    assert len(data) == 36 + 4 * k <= DEFAULT_MAX_BYTES
    assert decode(data, b=1) == decode(data, b=1, max_bytes=len(data)) == many
    with pytest.raises(DecodeError, match="too_long"):
        decode(data, b=1, max_bytes=len(data) - 1)
    # a PHASE of more detections than a batch holds is refused once its length is allowed
    with pytest.raises(DecodeError, match="bad_layout"):
        decode(data + bytes(4), b=1, max_bytes=len(data) + 4)


# ------------------------------------------------------------------------------------------- Message


def test_helpers_build_the_documented_messages() -> None:
    p = Message.pose(mission=1, params=FP, origin=2, seq=3, time=4.0, b=B, cell=(5, 6), phase=Phase.FLY)
    i = Message.intent(mission=1, params=FP, origin=2, seq=3, time=4.0, b=B, cell=(5, 6), scans=15)
    assert (p.kind, p.sender, p.origin, p.cell, p.value, p.batches) == (Kind.POSE, 2, 2, (5, 6), 1, ())
    assert (i.kind, i.sender, i.origin, i.cell, i.value) == (Kind.INTENT, 2, 2, (5, 6), 15)
    single = MESSAGES["phase_one_detection"].update()
    assert not single.keyframe and single.origin == 3 and single.seq == 17
    assert Message.evidence(single, mission=42, params=FP, b=B) == MESSAGES["phase_one_detection"]
    relayed = Message.evidence(single, mission=42, params=FP, b=B, sender=8)
    assert (relayed.kind, relayed.sender, relayed.origin) == (Kind.PHASE, 8, 3)
    keyframe = MESSAGES["log_several_batches"].update()
    assert keyframe.keyframe and len(keyframe.batches) == 4
    assert Message.evidence(keyframe, mission=42, params=FP, b=B).kind is Kind.LOG
    one_batch_keyframe = MESSAGES["log_one_batch"].update()
    assert Message.evidence(one_batch_keyframe, mission=42, params=FP, b=B).kind is Kind.LOG  # a keyframe stays a LOG
    with pytest.raises(ValueError, match=r"^kind:"):
        pose().update()


def test_message_is_frozen_compared_by_value_and_unhashable() -> None:
    message = MESSAGES["phase_duplicates"]
    twin = phase(scans=40, detections=np.array([(0, 0), (0, 8), (3, 4), (3, 4), (3, 4), (8, 8)], dtype=np.uint16))
    assert message == twin and twin.batches[0].detections.dtype == np.int64
    assert message != phase(scans=40, detections=[(0, 0), (0, 8), (3, 4), (3, 4), (8, 8)])
    assert message != phase(scans=41, detections=[(0, 0), (0, 8), (3, 4), (3, 4), (3, 4), (8, 8)])
    assert phase() != phase(sender=4) and phase() != phase(time=12.25) and phase() != phase(b=10)
    assert pose() != pose(value=Phase.FLY) and pose() != pose(cell=(8, 1))
    assert message != "not a message"
    with pytest.raises(TypeError):
        hash(message)
    with pytest.raises(AttributeError):
        message.seq = 3  # type: ignore[misc]
    detections = np.array([[1, 1], [2, 2]])
    held = phase(detections=detections)
    detections[0] = (8, 8)
    assert held.batches[0].detections.tolist() == [[1, 1], [2, 2]]  # a copy, read-only
    with pytest.raises(ValueError, match="read-only"):
        held.batches[0].detections[0, 0] = 0


_PAYLOAD_ERRORS: list[tuple[str, Callable[[], Message]]] = [
    ("off_grid", lambda: phase(position=(B, 0))),
    ("off_grid", lambda: phase(position=(0, -1))),
    ("off_grid", lambda: phase(detections=[(0, B)])),
    ("off_grid", lambda: phase(detections=[(-1, 0)])),
    ("off_grid", lambda: pose(cell=(B, 0))),
    ("off_grid", lambda: intent(cell=(0, B))),
    ("off_grid", lambda: log(batch(1, (0, 0), 1), batch(2, (0, 0), 1, (B, B)))),
    ("unsorted", lambda: phase(detections=[(1, 0), (0, 8)])),  # 9 > 8 in x*b + y
    ("unsorted", lambda: log(batch(2, (0, 0), 1), batch(2, (0, 0), 1))),
    ("unsorted", lambda: log(batch(3, (0, 0), 1), batch(2, (0, 0), 1))),
    ("bad_scans", lambda: phase(scans=0)),
    ("bad_scans", lambda: log(batch(1, (0, 0), 1), batch(2, (0, 0), 0))),
    ("bad_scans", lambda: intent(value=0)),
    ("bad_phase", lambda: pose(value=3)),
    ("bad_phase", lambda: pose(value=255)),
    ("bad_layout", lambda: log()),
    ("bad_layout", lambda: log(batch(1, (0, 0), 1), seq=2)),
    ("bad_layout", lambda: Message(Kind.PHASE, 42, FP, 3, 3, 1, 0.0, B, (batch(1, (0, 0), 1),) * 2)),
    ("bad_layout", lambda: Message(Kind.PHASE, 42, FP, 3, 3, 1, 0.0, B, ())),
    ("bad_layout", lambda: Message(Kind.PHASE, 42, FP, 3, 3, 2, 0.0, B, (batch(1, (0, 0), 1),))),
    ("bad_layout", lambda: Message(Kind.PHASE, 42, FP, 3, 3, 1, 0.0, B, (batch(1, (0, 0), 1),), (0, 0))),
    ("bad_layout", lambda: Message(Kind.LOG, 42, FP, 3, 3, 1, 0.0, B, (batch(1, (0, 0), 1),), None, 1)),
    ("bad_layout", lambda: Message(Kind.POSE, 42, FP, 3, 3, 1, 0.0, B, (batch(1, (0, 0), 1),), (0, 0), 0)),
    ("bad_time", lambda: phase(time=NAN)),
    ("bad_time", lambda: pose(time=-INF)),
]


@pytest.mark.parametrize(("reason", "build"), _PAYLOAD_ERRORS, ids=[r for r, _ in _PAYLOAD_ERRORS])
def test_constructor_raises_payload_errors_with_the_decoders_reason(reason: str, build: Callable[[], Message]) -> None:
    with pytest.raises(PayloadError) as raised:
        build()
    assert raised.value.reason == reason and reason in REASONS
    assert isinstance(raised.value, ValueError)


@pytest.mark.parametrize(
    ("name", "build"),
    [
        ("kind", lambda: Message(9, 1, FP, 1, 1, 0, 0.0, B)),  # type: ignore[arg-type]
        ("mission", lambda: phase(mission=-1)),
        ("mission", lambda: phase(mission=2**32)),
        ("mission", lambda: phase(mission=1.0)),
        ("params", lambda: phase(params=2**32)),
        ("sender", lambda: phase(sender=2**16)),
        ("sender", lambda: phase(sender=True)),
        ("origin", lambda: phase(origin=-3)),
        ("seq", lambda: pose(seq=2**63)),
        ("seq", lambda: pose(seq=-1)),
        ("batch seq", lambda: log(batch(2**63, (0, 0), 1), seq=1)),
        ("b", lambda: phase(b=0)),
        ("b", lambda: phase(b=2**16)),
        ("time", lambda: phase(time="1.0")),
        ("time", lambda: phase(time=True)),
        ("batches", lambda: Message(Kind.LOG, 1, FP, 1, 1, 1, 0.0, B, [batch(1, (0, 0), 1)])),  # type: ignore[arg-type]
        ("batches", lambda: Message(Kind.LOG, 1, FP, 1, 1, 1, 0.0, B, ((1, (0, 0), 1, cells()),))),  # type: ignore[arg-type]
        ("batch position", lambda: phase(position=(1, 2, 3))),
        ("batch scans", lambda: phase(scans=2**16)),
        ("batch scans", lambda: phase(scans=1.5)),
        (
            "batch detections",
            lambda: Message(Kind.PHASE, 1, FP, 1, 1, 1, 0.0, B, (ScanBatch(1, (0, 0), 1, np.zeros(0)),)),
        ),
        ("batch detections", lambda: phase(detections=np.array([[0.0, 1.0]]))),
        ("batch detections", lambda: phase(detections=np.array([[0, 1, 2]]))),
        ("batch detections", lambda: phase(detections=np.array([[True, False]]))),
        ("cell", lambda: pose(cell=None)),
        ("cell", lambda: pose(cell=(1, 2, 3))),
        ("cell", lambda: intent(cell="ab")),
        ("value", lambda: intent(value=2**16)),
        ("value", lambda: pose(value=-1)),
    ],
)
def test_constructor_validation_names_the_field(name: str, build: Callable[[], Message]) -> None:
    with pytest.raises(ValueError, match=rf"^{name}:"):
        build()


@pytest.mark.slow
def test_a_message_that_exists_is_one_the_codec_can_encode_up_to_the_u16_counts() -> None:
    many = tuple(batch(seq, (0, 0), 1) for seq in range(2**16 - 1))
    assert len(encode(log(*many))) == 32 + 16 * (2**16 - 1)
    full = batch(0, (0, 0), 1, *[(1, 1)] * (2**16 - 1))
    assert len(encode(log(full))) == 32 + 16 + 4 * (2**16 - 1)


@pytest.mark.parametrize("what", ["batches", "detections"])
def test_a_log_beyond_the_u16_counts_is_refused_by_the_constructor_not_by_encode(what: str) -> None:
    if what == "batches":
        build = lambda: log(*(batch(seq, (0, 0), 1) for seq in range(2**16)))  # noqa: E731
    else:
        build = lambda: log(batch(0, (0, 0), 1, *[(1, 1)] * 2**16))  # noqa: E731
    with pytest.raises(ValueError, match="at most 65535"):
        build()


# ------------------------------------------------------------------------------------------- rejections


def raw(
    kind: int = Kind.PHASE,
    payload: bytes = b"",
    *,
    version: int = 2,
    flags: int = 0,
    mission: int = 42,
    params: int = FP,
    sender: int = 3,
    origin: int = 3,
    seq: int = 17,
    time: float = 12.5,
) -> bytes:
    """A header with these fields, then ``payload``: crafted bytes, valid or not."""
    return HEADER.pack(version << 4 | kind, flags, mission, params, sender, origin, seq, time) + payload


def phase_payload(x: int = 4, y: int = 5, scans: int = 15, *detections: tuple[int, int]) -> bytes:
    return struct.pack("<3H", x, y, scans) + b"".join(struct.pack("<2H", *cell) for cell in detections)


def log_payload(*batches: tuple, count: int | None = None) -> bytes:
    """``batches`` as ``(seq, x, y, scans, cells...)``; ``count`` overrides the batch count."""
    out = struct.pack("<H", len(batches) if count is None else count)
    for seq, x, y, scans, *detections in batches:
        out += struct.pack("<Q4H", seq, x, y, scans, len(detections))
        out += b"".join(struct.pack("<2H", *cell) for cell in detections)
    return out


def tagged(data: bytes, key: bytes) -> bytes:
    """``data`` with its flags byte set to TAGGED and the tag appended (made without the codec)."""
    import hashlib
    import hmac

    body = data[:1] + bytes([data[1] | FLAG_TAGGED]) + data[2:]
    return body + hmac.new(key, body, hashlib.sha256).digest()[:16]


KEY = b"codec-test-mission-key"
VALID = encode(MESSAGES["phase_one_detection"])
ROSTER, _, TEAM = issue(4)
"""Identities of drones 0 to 3 (the valid messages are drone 3's)."""


def signed(data: bytes, identity: Identity, key: bytes | None) -> bytes:
    """``data`` with its flags byte set to SIGNED and ``identity``'s signature appended (whoever the sender is)."""
    body = data[:1] + bytes([data[1] | FLAG_SIGNED]) + data[2:]
    return body + identity.sign(signed_bytes(key, body))


def with_sender(data: bytes, sender: int) -> bytes:
    """``data`` with another sender in its header (a signature over it no longer checks)."""
    return data[:10] + struct.pack("<H", sender) + data[12:]


VALID_LOG = encode(MESSAGES["log_several_batches"])


@dataclass(frozen=True)
class Rejection:
    """Inputs to one Decoder; the last one is rejected for ``reason``."""

    reason: str
    inputs: tuple[object, ...]
    options: dict[str, object] = field(default_factory=dict)
    """Decoder (and decode) keyword arguments besides ``b``."""
    decoder_only: bool = False
    """``replay`` and ``unexpected`` exist only in the Decoder."""
    id: str = ""


def _r(reason: str, data: object, id: str, **options: object) -> Rejection:
    return Rejection(reason, (data,), dict(options), id=id)


# in the order of the codec's reasons table (REASONS); test_reasons_come_in_the_documented_order checks it
REJECTIONS: list[Rejection] = [
    _r("too_short", b"", "empty"),
    _r("too_short", raw()[:-1], "29_bytes"),
    _r("too_long", bytes(DEFAULT_MAX_BYTES + 1), "zeros_past_the_default"),  # the length is read first
    _r("too_long", VALID_LOG, "past_max_bytes", max_bytes=len(VALID_LOG) - 1),
    _r("bad_version", raw(version=1, payload=phase_payload()), "v1"),
    _r("bad_version", raw(version=0, payload=phase_payload()), "v0"),
    _r("bad_version", raw(version=15, payload=phase_payload()), "v15"),
    _r("bad_version", b"SWRM" + bytes(40), "a_v1_magic"),  # 'S' = 0x53: version 5
    _r("bad_kind", raw(kind=0, payload=phase_payload()), "kind_0"),
    _r("bad_kind", raw(kind=5, payload=phase_payload()), "kind_5"),
    _r("bad_kind", raw(kind=15, payload=phase_payload()), "kind_15"),
    _r("bad_flags", raw(flags=0x02, payload=phase_payload()), "flag_bit_1"),
    _r("bad_flags", raw(flags=0x80, payload=phase_payload()), "flag_bit_7"),
    _r("bad_flags", tagged(VALID, KEY), "tagged_but_no_key"),
    _r("bad_flags", raw(flags=0x03, payload=phase_payload()), "tag_and_unknown_bit_with_key", key=KEY),
    _r("untagged", VALID, "untagged_with_key", key=KEY),
    _r("unsigned", VALID, "plain_with_roster", key=KEY, roster=ROSTER),
    _r("unsigned", VALID, "plain_with_roster_no_key", roster=ROSTER),
    _r("length_mismatch", raw(payload=phase_payload()[:5]), "phase_5_bytes"),
    _r("length_mismatch", raw(payload=phase_payload() + b"\0\0"), "phase_half_a_cell"),
    _r("length_mismatch", raw(Kind.POSE, struct.pack("<2H", 1, 1)), "pose_4_bytes"),
    _r("length_mismatch", raw(Kind.POSE, struct.pack("<3H", 1, 1, 1)), "pose_6_bytes"),
    _r("length_mismatch", raw(Kind.INTENT, struct.pack("<2HB", 1, 1, 1)), "intent_5_bytes"),
    _r("length_mismatch", raw(Kind.INTENT, struct.pack("<3HB", 1, 1, 1, 1)), "intent_7_bytes"),
    _r("length_mismatch", raw(Kind.LOG), "log_without_count"),
    _r("length_mismatch", raw(Kind.LOG, log_payload(count=1)), "log_count_without_batch"),
    _r("length_mismatch", raw(Kind.LOG, log_payload((17, 1, 1, 1, (1, 1), (2, 2)))[:-4]), "log_cells_cut"),
    _r("length_mismatch", raw(Kind.LOG, log_payload((17, 1, 1, 1)) + b"\0"), "log_trailing_byte"),
    _r("length_mismatch", raw(Kind.LOG, log_payload((17, 1, 1, 1), count=2**16 - 1)), "log_count_65535"),
    _r("length_mismatch", raw(flags=FLAG_TAGGED) + bytes(TAG_SIZE - 1), "tag_does_not_fit", key=KEY),
    _r("length_mismatch", raw(flags=FLAG_SIGNED) + bytes(SIGNATURE_SIZE - 1), "signature_does_not_fit", roster=ROSTER),
    _r("bad_tag", tagged(VALID, b"another key"), "other_key", key=KEY),
    _r("bad_tag", tagged(VALID, KEY)[:-1] + b"\0", "last_byte", key=KEY),
    _r("bad_tag", tagged(VALID, KEY)[:-1], "cut_by_one", key=KEY),
    _r("bad_signature", signed(VALID, TEAM[2], KEY), "another_drones_signature", key=KEY, roster=ROSTER),
    _r("bad_signature", signed(VALID, TEAM[3], b"another run"), "another_runs_key", key=KEY, roster=ROSTER),
    _r("bad_signature", with_sender(signed(VALID, TEAM[3], KEY), 0), "sender_changed", key=KEY, roster=ROSTER),
    _r("bad_signature", with_sender(signed(VALID, TEAM[3], KEY), 9), "sender_off_the_roster", key=KEY, roster=ROSTER),
    _r("bad_signature", signed(VALID, TEAM[3], KEY)[:-1] + b"\0", "last_byte", key=KEY, roster=ROSTER),
    _r("bad_time", raw(time=NAN, payload=phase_payload()), "nan"),
    _r("bad_time", raw(time=INF, payload=phase_payload()), "inf"),
    _r("bad_time", raw(time=-INF, payload=phase_payload()), "minus_inf"),
    _r("bad_seq", raw(seq=2**63, payload=phase_payload()), "2**63"),
    _r("bad_seq", raw(Kind.POSE, struct.pack("<2HB", 1, 1, 1), seq=2**64 - 1), "2**64-1"),
    _r("bad_seq", raw(Kind.LOG, log_payload((2**63, 1, 1, 1))), "log_batch_seq"),
    _r("params_mismatch", VALID, "other_fingerprint", params=FP + 1),
    _r("params_mismatch", tagged(VALID, KEY), "tagged_other_fingerprint", params=0, key=KEY),
    _r("bad_layout", raw(Kind.LOG, log_payload()), "empty_log"),
    _r("bad_layout", raw(Kind.LOG, log_payload((16, 1, 1, 1))), "log_seq_is_not_its_newest_batch"),
    _r("off_grid", raw(payload=phase_payload(B, 0)), "phase_position"),
    _r("off_grid", raw(payload=phase_payload(0, 0, 1, (0, B))), "phase_detection"),
    _r("off_grid", raw(Kind.POSE, struct.pack("<2HB", 0, B, 0)), "pose_cell"),
    _r("off_grid", raw(Kind.INTENT, struct.pack("<3H", 2**16 - 1, 0, 1)), "intent_cell"),
    _r("off_grid", raw(Kind.LOG, log_payload((17, 1, 1, 1, (B, 1)))), "log_detection"),
    _r("off_grid", encode(MESSAGES["extremes_pose"]), "a_bigger_grid"),
    _r("bad_scans", raw(payload=phase_payload(scans=0)), "phase"),
    _r("bad_scans", raw(Kind.INTENT, struct.pack("<3H", 1, 1, 0)), "intent"),
    _r("bad_scans", raw(Kind.LOG, log_payload((16, 1, 1, 1), (17, 1, 1, 0))), "log_second_batch"),
    _r("unsorted", raw(payload=phase_payload(0, 0, 1, (1, 0), (0, 8))), "phase_detections"),
    _r("unsorted", raw(Kind.LOG, log_payload((17, 1, 1, 1, (2, 2), (2, 1)))), "log_detections"),
    _r("unsorted", raw(Kind.LOG, log_payload((17, 1, 1, 1), (17, 1, 1, 1))), "log_equal_seqs"),
    _r("unsorted", raw(Kind.LOG, log_payload((18, 1, 1, 1), (17, 1, 1, 1))), "log_descending_seqs"),
    _r("bad_phase", raw(Kind.POSE, struct.pack("<2HB", 1, 1, 3)), "3"),
    _r("bad_phase", raw(Kind.POSE, struct.pack("<2HB", 1, 1, 255)), "255"),
    Rejection("replay", (VALID, VALID), {"reject_replays": True}, True, "same_bytes_twice"),
    Rejection("unexpected", (None,), {}, True, "not_bytes"),
    Rejection("unexpected", ("a str, not bytes, of more than 30 chars",), {}, True, "a_str"),
]


@pytest.mark.parametrize("case", REJECTIONS, ids=[f"{c.reason}-{c.id}" for c in REJECTIONS])
def test_each_rejection_reason(case: Rejection) -> None:
    *before, data = case.inputs
    if not case.decoder_only:
        options = {k: v for k, v in case.options.items() if k != "reject_replays"}
        with pytest.raises(DecodeError) as raised:
            decode(data, b=B, **options)  # type: ignore[arg-type]
        assert raised.value.reason == case.reason
        assert str(raised.value).startswith(case.reason)
    decoder = Decoder(B, **case.options)  # type: ignore[arg-type]
    for earlier in before:
        assert decoder.decode(earlier) is not None  # type: ignore[arg-type]
    assert decoder.decode(data) is None  # type: ignore[arg-type]  # never raises
    assert decoder.rejected == {case.reason: 1}
    assert (decoder.accepted, decoder.total_rejected) == (len(before), 1)


def test_reasons_come_in_the_documented_order_and_each_is_produced() -> None:
    produced = list(dict.fromkeys(case.reason for case in REJECTIONS))
    assert produced == list(REASONS)
    doc = comms.wire.codec.__doc__
    assert doc is not None
    table = doc[doc.index("| reason") :]
    assert all(f"``{reason}``" in table for reason in REASONS)  # the docstring's table names every reason


def test_crafted_valid_bytes_are_accepted() -> None:
    # the rejections above are one edit away from these
    assert decode(raw(payload=phase_payload(4, 6, 15, (0, 0), (0, 8), (1, 0))), b=B).batches[0].detections.tolist() == [
        [0, 0],
        [0, 8],
        [1, 0],
    ]
    assert decode(raw(Kind.LOG, log_payload((16, 1, 1, 1), (17, 8, 8, 1, (8, 8)))), b=B).seq == 17
    assert decode(raw(Kind.POSE, struct.pack("<2HB", 8, 8, 2)), b=B).cell == (8, 8)
    assert decode(tagged(VALID, KEY), b=B, key=KEY, params=FP) == MESSAGES["phase_one_detection"]
    assert decode(signed(VALID, TEAM[3], KEY), b=B, key=KEY, roster=ROSTER) == MESSAGES["phase_one_detection"]


def test_a_signed_message_is_the_codecs_own_and_costs_a_signature_instead_of_a_tag() -> None:
    message = MESSAGES["phase_one_detection"]
    assert message.sender == 3
    data = encode(message, KEY, TEAM[3])
    assert data == signed(VALID, TEAM[3], KEY)  # Ed25519 is deterministic: the bytes are the layout's
    assert len(data) - len(encode(message, KEY)) == SIGNATURE_SIZE - TAG_SIZE
    assert decode(data, b=B, key=KEY, roster=ROSTER) == message
    with pytest.raises(ValueError, match="signer: drone 0 cannot sign a message drone 3 sends"):
        encode(message, KEY, TEAM[0])
    with pytest.raises(DecodeError, match="bad_flags"):
        decode(data, b=B, key=KEY)  # a receiver without identities does not take it


# When bytes fail several checks, the first in the documented order (comms/wire/codec.py, docs/wire.md §5) is
# reported: the header's checks, then the payload's length, then the batches one by one.

_PRECEDENCE = [
    ("too_long", "too_short", bytes(10), {"max_bytes": 5}),  # 'checked before anything else is read'
    ("too_short", "bad_version", b"\x10" * 29, {}),
    ("bad_version", "bad_kind", raw(version=3, kind=0, payload=phase_payload()), {}),
    ("bad_kind", "bad_flags", raw(kind=0, flags=0x80, payload=phase_payload()), {}),
    ("bad_flags", "untagged", raw(flags=0x02, payload=phase_payload()), {"key": KEY}),
    ("untagged", "length_mismatch", raw(), {"key": KEY}),
    ("length_mismatch", "bad_tag", raw(flags=FLAG_TAGGED) + bytes(8), {"key": KEY}),
    ("bad_tag", "bad_time", tagged(raw(time=NAN, payload=phase_payload()), b"other"), {"key": KEY}),
    ("bad_time", "bad_seq", raw(time=NAN, seq=2**63, payload=phase_payload()), {}),
    ("bad_seq", "params_mismatch", raw(seq=2**63, payload=phase_payload()), {"params": FP + 1}),
    ("params_mismatch", "bad_layout", raw(Kind.LOG, log_payload()), {"params": FP + 1}),
    ("params_mismatch", "off_grid", raw(payload=phase_payload(B, B)), {"params": FP + 1}),
    ("off_grid", "bad_scans", raw(Kind.INTENT, struct.pack("<3H", B, 0, 0)), {}),
    ("off_grid", "bad_phase", raw(Kind.POSE, struct.pack("<2HB", B, 0, 9)), {}),
    ("off_grid", "unsorted", raw(payload=phase_payload(0, 0, 1, (1, 0), (0, B))), {}),
    ("bad_scans", "unsorted", raw(payload=phase_payload(0, 0, 0, (1, 0), (0, 1))), {}),
    # the payload's length is checked after bad_time, bad_seq and params_mismatch
    (
        "bad_time",
        "length_mismatch",
        raw(time=NAN, payload=phase_payload() + b"\0"),
        {},
    ),
    (
        "params_mismatch",
        "length_mismatch",
        raw(Kind.POSE, b"\0" * 4),
        {"params": 0},
    ),
    # a LOG batch's seq is read with the payload, after the fingerprint
    (
        "params_mismatch",
        "bad_seq",
        raw(Kind.LOG, log_payload((2**63, 1, 1, 1))),
        {"params": 0},
    ),
    # the Message constructor checks batch by batch, and in a batch seq, position, scans, detections
    (
        "off_grid",
        "bad_layout",
        raw(Kind.LOG, log_payload((16, B, 1, 1))),
        {},
    ),
    (
        "bad_scans",
        "off_grid",
        raw(payload=phase_payload(0, 0, 0, (0, B))),
        {},
    ),
    (
        "unsorted",
        "off_grid",
        raw(Kind.LOG, log_payload((17, 1, 1, 1), (17, B, 1, 1))),
        {},
    ),
    (
        "unsorted",
        "bad_scans",
        raw(Kind.LOG, log_payload((16, 1, 1, 1, (2, 2), (1, 1)), (17, 1, 1, 0))),
        {},
    ),
]


@pytest.mark.parametrize(
    ("first", "second", "data", "options"),
    _PRECEDENCE,
    ids=[f"{c[0]}-before-{c[1]}" for c in _PRECEDENCE],
)
def test_the_first_failing_check_in_the_documented_order_is_reported(
    first: str, second: str, data: bytes, options: dict[str, object]
) -> None:
    with pytest.raises(DecodeError) as raised:
        decode(data, b=B, **options)  # type: ignore[arg-type]
    assert raised.value.reason == first


def test_decoder_never_raises_and_counts_by_reason() -> None:
    decoder = Decoder(B)
    expected: Counter[str] = Counter()
    for case in REJECTIONS:
        if not case.options and not case.decoder_only:
            assert decoder.decode(case.inputs[-1]) is None  # type: ignore[arg-type]
            expected[case.reason] += 1
    for junk in (None, 42, "text" * 10, object()):
        assert decoder.decode(junk) is None  # type: ignore[arg-type]
    expected["unexpected"] += 4
    assert decoder.decode([1, 2]) is None  # type: ignore[arg-type]  # has a length: too short
    expected["too_short"] += 1
    for i, message in enumerate(m for m in MESSAGES.values() if m.b == B):
        data = encode(message)
        assert decoder.decode((bytes, bytearray, memoryview)[i % 3](data)) == message
    assert decoder.rejected == expected
    assert decoder.total_rejected == sum(expected.values())
    assert decoder.accepted == sum(m.b == B for m in MESSAGES.values())
    assert decoder.decode(b"junk") is None and decoder.rejected["too_short"] == expected["too_short"] + 1


def test_decoder_options_are_the_decode_functions() -> None:
    assert Decoder(B).decode(encode(phase(params=FP + 1))) is not None  # params None: any fingerprint
    assert Decoder(B, params=FP + 1).decode(VALID) is None
    short = Decoder(B, max_bytes=HEADER_SIZE)
    assert short.decode(encode(phase())) is None and short.rejected == {"too_long": 1}
    assert short.decode(raw(Kind.POSE)) is None and short.rejected == {"too_long": 1, "length_mismatch": 1}


def test_decoder_and_error_arguments_fail_loudly() -> None:
    for bad in (0, 2**16, True, 9.0, "9"):
        with pytest.raises(ValueError, match=r"^b:"):
            Decoder(bad)  # type: ignore[arg-type]
    assert Decoder(np.int64(9)).b == 9
    with pytest.raises(ValueError, match=r"^max_bytes:"):
        Decoder(B, max_bytes=HEADER_SIZE - 1)
    with pytest.raises(ValueError, match=r"^reason:"):
        DecodeError("no_such_reason")
    assert DecodeError("bad_tag", "detail").reason == "bad_tag" and str(DecodeError("bad_tag")) == "bad_tag"


def test_module_docstring_examples() -> None:
    assert doctest.testmod(comms.wire.codec).failed == 0


# ------------------------------------------------------------------------------------------- fuzzing helpers

FUZZ_PARAMS = SearchParams(b=12, a=2.0, update_window=1.5)
"""A small grid whose update window (3 cells) is smaller than the grid, so that some detections fall
beyond it (the fusion's far cells)."""
FUZZ_B = FUZZ_PARAMS.b
FUZZ_FP = FUZZ_PARAMS.fingerprint()
MISSION = 42


def fuzz_messages() -> list[Message]:
    """What drones 1 and 2 (:class:`~comms.wire.peer.DronePeer`, a LOG every 3rd evidence message) and a
    relaying drone 5 put on the wire in a short mission: PHASEs of 0 to many detections (duplicates
    among them), LOGs of several batches, poses and intents; seqs rise per origin and channel."""
    rng = np.random.default_rng(7)
    peers = {
        origin: DronePeer(FUZZ_PARAMS, origin, mission=MISSION, keyframe_every=3, first_seq=first)
        for origin, first in ((1, 1), (2, 1000))
    }
    out: list[Message] = []

    def take(data: bytes) -> None:
        out.append(decode(data, b=FUZZ_B, params=FUZZ_FP))

    now = 0.0
    for step in range(7):
        for peer in peers.values():
            position = (int(rng.integers(FUZZ_B)), int(rng.integers(FUZZ_B)))
            take(peer.intent(now, position).data)
            for _ in range(int(rng.integers(1, 4))):
                k = int(rng.integers(0, 4)) if step else 0
                detections = rng.integers(0, FUZZ_B, size=(k, 2))
                if k and rng.random() < 0.5:
                    detections = np.concatenate([detections, detections[:1]])  # a duplicate
                now += 1.0
                for sent in peer.scanned(now, position, int(rng.integers(1, 20)), detections):
                    take(sent.data)
            for sent in peer.leaving(now):
                take(sent.data)
            take(peer.pose(now, position, Phase.SCAN).data)
    # drone 5 relays drone 2's whole log in 2's name (as a holder answers a restarted drone 2)
    update = peers[2].fusion.keyframe(now)
    assert update is not None
    out.append(Message.evidence(update, mission=MISSION, params=FUZZ_FP, b=FUZZ_B, sender=5))
    kinds = Counter(m.kind for m in out)
    assert kinds[Kind.LOG] >= 4 and kinds[Kind.PHASE] >= 8 and kinds[Kind.POSE] and kinds[Kind.INTENT]
    return out


def _fields(data: bytes) -> list[tuple[int, str]]:
    """(offset, struct format) of every field of a valid message, header and payload."""
    out = [(0, "<B"), (1, "<B"), (2, "<I"), (6, "<I"), (10, "<H"), (12, "<H"), (14, "<Q"), (22, "<d")]
    kind = data[0] & 0x0F
    tag = TAG_SIZE if data[1] & FLAG_TAGGED else 0
    end = len(data) - tag
    if kind == Kind.PHASE:
        out += [(30, "<H"), (32, "<H"), (34, "<H")]
        out += [(offset, "<H") for offset in range(36, end, 2)]
    elif kind == Kind.LOG:
        out.append((30, "<H"))
        offset = 32
        while offset < end:
            (k,) = struct.unpack_from("<H", data, offset + 14)
            out += [(offset, "<Q"), (offset + 8, "<H"), (offset + 10, "<H"), (offset + 12, "<H"), (offset + 14, "<H")]
            out += [(offset + 16 + 2 * i, "<H") for i in range(2 * k)]
            offset += 16 + 4 * k
    elif kind == Kind.POSE:
        out += [(30, "<H"), (32, "<H"), (34, "<B")]
    else:
        out += [(30, "<H"), (32, "<H"), (34, "<H")]
    return out


_EDGES = {
    "<B": [0, 1, 2, 3, 4, 0x20, 0x21, 0x22, 0x23, 0x24, 0x25, 0x12, 0x31, 255],
    "<H": [0, 1, 2, FUZZ_B - 1, FUZZ_B, FUZZ_B + 1, 0x7FFF, 0x8000, 0xFFFF],
    "<I": [0, 1, FUZZ_FP, MISSION, 2**31, 2**32 - 1],
    "<Q": [0, 1, 2**63 - 1, 2**63, 2**64 - 1],
    "<d": [0.0, -0.0, 5e-324, 1e308, -1e308, NAN, INF, -INF],
}
_FIELD_CACHE: dict[bytes, list[tuple[int, str]]] = {}


def _flip(rng: np.random.Generator, data: bytes, lo: int, hi: int, count: int) -> bytes:
    buffer = bytearray(data)
    for position in rng.integers(lo * 8, hi * 8, size=count):
        buffer[position // 8] ^= 1 << (position % 8)
    return bytes(buffer)


def mutate(rng: np.random.Generator, data: bytes, pool: list[bytes]) -> bytes:
    """A mutation of ``data`` (a valid message), one of: 1-3 bit flips anywhere or in the header;
    truncation; extension by random bytes or by whole cells; a run of bytes overwritten; two
    aligned cells swapped; a splice of ``data``'s head onto another message of ``pool``'s tail; random
    bytes; or 1-2 fields (header or payload, found by parsing ``data``) set to an edge of their range
    or to a neighbour of their value."""
    choice = int(rng.integers(16))
    size = len(data)
    if choice == 0:
        return _flip(rng, data, 0, size, int(rng.integers(1, 4)))
    if choice == 1:
        return _flip(rng, data, 0, HEADER_SIZE, 1)
    if choice == 2:
        return data[: rng.integers(0, size)]
    if choice == 3:
        return data + rng.bytes(int(rng.integers(1, 24)))
    if choice == 4:  # whole cells, sometimes a copy of the last ones (sorted, on the grid)
        extra = data[-4 * int(rng.integers(1, 3)) :] if rng.integers(2) else struct.pack("<2H", *rng.integers(0, 13, 2))
        return data + extra
    if choice == 5:
        start = int(rng.integers(0, size))
        return data[:start] + rng.bytes(int(rng.integers(1, 12))) + data[start + int(rng.integers(1, 12)) :]
    if choice == 6 and size >= HEADER_SIZE + 14:  # swap two 4-byte words of the payload
        i, j = sorted(HEADER_SIZE + 2 + 4 * rng.integers(0, (size - HEADER_SIZE - 2) // 4, 2))
        buffer = bytearray(data)
        buffer[i : i + 4], buffer[j : j + 4] = data[j : j + 4], data[i : i + 4]
        return bytes(buffer)
    if choice == 7:
        other = pool[rng.integers(len(pool))]
        return data[: rng.integers(0, size + 1)] + other[rng.integers(0, len(other) + 1) :]
    if choice == 8:
        return rng.bytes(int(rng.integers(0, 80)))
    fields = _FIELD_CACHE.get(data)
    if fields is None:
        fields = _FIELD_CACHE[data] = _fields(data)
    buffer = bytearray(data)
    for _ in range(int(rng.integers(1, 3))):
        # half the edits on the header, half on the payload
        index = int(rng.integers(8)) if rng.integers(2) or len(fields) == 8 else int(rng.integers(8, len(fields)))
        offset, form = fields[index]
        (current,) = struct.unpack_from(form, buffer, offset)
        if form == "<d" or rng.integers(2):
            value = _EDGES[form][rng.integers(len(_EDGES[form]))]
        else:
            value = (current + (1 if rng.integers(2) else -1)) % (1 << (8 * struct.calcsize(form)))
        struct.pack_into(form, buffer, offset, value)
    return bytes(buffer)


RECEIVER = 0
"""The fuzzed receiver's drone id (no fuzz message is its own, unless a mutation makes one)."""


class FusionCheck:
    """Drone 0's :class:`~swarm.fusion.Fusion` and, beside it, the map expected from the batches it took.

    :meth:`apply` fuses an accepted message as a receiver does (a PHASE or LOG goes to Fusion, which
    must not raise) and checks that the map moved by exactly the evidence of the batches of it not held
    before (:func:`~swarm.threatmap.scan_evidence`, one per new ``(origin, seq)``, never the receiver's own).
    """

    def __init__(self, params: SearchParams = FUZZ_PARAMS) -> None:
        self.fusion = Fusion(RECEIVER, ThreatMap(params))
        self.expected = np.array(self.fusion.threat_map.logodds)
        self.held: set[tuple[int, int]] = set()
        self.batches = 0

    @property
    def logodds(self) -> np.ndarray:
        return self.fusion.threat_map.logodds

    def apply(self, message: Message) -> None:
        if message.kind not in (Kind.PHASE, Kind.LOG):
            return
        new = [
            one for one in message.batches if message.origin != RECEIVER and (message.origin, one.seq) not in self.held
        ]
        changed = self.fusion.receive(message.update())  # raises if Fusion refuses what the decoder accepted
        assert changed == bool(new)
        model = self.fusion.threat_map.model
        for one in new:
            self.held.add((message.origin, one.seq))
            evidence = scan_evidence(model, one.position, one.scans, one.detections)
            self.expected[evidence.region] += evidence.window
            if evidence.far_cells.size:
                self.expected[evidence.far_cells[:, 0], evidence.far_cells[:, 1]] += evidence.far_values
        self.batches += len(new)
        if new:
            assert np.all(np.isfinite(self.logodds))
            assert np.allclose(self.logodds, self.expected, rtol=0, atol=1e-12)


def test_fuzz_messages_are_valid_and_varied() -> None:
    messages = fuzz_messages()
    check = FusionCheck()
    for message in messages:
        data = encode(message)
        assert decode(data, b=FUZZ_B, params=FUZZ_FP) == message
        assert {offset for offset, _ in _fields(data)} <= set(range(len(data)))
        check.apply(message)
    detections = [len(one.detections) for m in messages for one in m.batches]
    assert 0 in detections and max(detections) >= 3
    assert any(len(np.unique(one.detections, axis=0)) < len(one.detections) for m in messages for one in m.batches)
    assert any(m.kind is Kind.LOG and len(m.batches) >= 3 for m in messages)
    assert any(m.sender != m.origin for m in messages)
    assert check.batches > 10 and not np.array_equal(check.logodds, np.zeros((FUZZ_B, FUZZ_B)))


_KEYED_REASONS = {"untagged", "bad_tag", "unsigned", "bad_signature"}
_NOT_FUZZED = {"unexpected", "replay"}


@pytest.mark.slow
def test_fuzz_100k_untagged_mutations_never_raise_and_accepted_bytes_re_encode_to_themselves() -> None:
    # >= 10^5 mutated valid messages through the decoder: none raises, every accepted one is exactly
    # the bytes its re-encoding gives, and the receiver's map moves only by the accepted batches
    rng = np.random.default_rng(1_000_003)
    valid = [encode(m) for m in fuzz_messages()]
    decoder = Decoder(FUZZ_B, params=FUZZ_FP, max_bytes=max(map(len, valid)) + 16)  # some extensions too long
    check = FusionCheck()
    n, mutated_accepted = 100_000, 0
    for i in range(n):
        original = valid[i % len(valid)]
        data = mutate(rng, original, valid)
        before = check.logodds.tobytes()
        message = decoder.decode(data)  # never raises: an escaping exception fails the test
        if message is None:
            assert check.logodds.tobytes() == before
            continue
        assert encode(message) == data
        mutated_accepted += data not in valid
        check.apply(message)
    assert decoder.accepted + decoder.total_rejected == n
    assert decoder.rejected["unexpected"] == 0
    assert decoder.total_rejected > n // 2 and decoder.accepted > n // 20 and mutated_accepted > n // 100
    # every check a receiver without a key makes is reached
    assert set(decoder.rejected) == set(REASONS) - _KEYED_REASONS - _NOT_FUZZED, decoder.rejected
    assert check.batches > 100  # mutations that stay valid make new batches, and they were applied
    assert np.all(np.isfinite(check.logodds))
    assert np.allclose(check.logodds, check.expected, rtol=0, atol=1e-12)
