"""The wire format: round trips, the byte layout, every rejection reason, Message validation, fuzzing."""

from __future__ import annotations

import doctest
import struct

import numpy as np
import pytest

import comms.codec
from comms import DecodeError, Decoder, Kind, Message, decode, encode
from comms.codec import DEFAULT_MAX_BYTES, FLAG_TAGGED, HEADER_SIZE, REASONS
from comms.evidence import message_to_update
from swarm.fusion import Fusion
from swarm.params import SearchParams
from swarm.threatmap import ThreatMap

SHAPE = (6, 7)
# written out here rather than taken from the codec, so that a change of the layout fails a test
HEADER = struct.Struct("<4sBBHIHHQdHHII")


def _evidence(**overrides: object) -> Message:
    fields: dict[str, object] = {
        "mission": 42,
        "origin": 3,
        "seq": 17,
        "time": 12.5,
        "shape": SHAPE,
        "cells": [0, 5, 20, 41],
        "values": [-0.25, 1e-300, -7.5, 3.0],
    }
    fields.update(overrides)
    return Message.evidence(**fields)  # type: ignore[arg-type]


def _messages() -> list[Message]:
    grid = np.arange(SHAPE[0] * SHAPE[1], dtype=float).reshape(SHAPE) / 7 - 2
    return [
        _evidence(),
        _evidence(sender=9, cells=[], values=[]),
        Message.keyframe(mission=42, origin=3, seq=18, time=13.0, evidence=grid),
        Message.pose(mission=42, origin=3, seq=19, time=13.5, shape=SHAPE, cell=(5, 6), phase=2),
        Message.intent(mission=42, origin=4, sender=3, seq=2**63 - 1, time=0.0, shape=SHAPE, cell=(2, 1), scans=15),
    ]


def _header(**overrides: int | float | bytes) -> bytes:
    """A header with fields overridden, for crafted inputs."""
    fields: dict[str, int | float | bytes] = {
        "magic": b"SWRM",
        "version": 1,
        "kind": Kind.EVIDENCE,
        "flags": 0,
        "mission": 42,
        "sender": 3,
        "origin": 3,
        "seq": 17,
        "time": 12.5,
        "rows": SHAPE[0],
        "cols": SHAPE[1],
        "n_cells": 0,
        "n_values": 0,
    }
    fields.update(overrides)
    return HEADER.pack(*fields.values())


def _crafted(cells: list[int], values: list[float], **overrides: int | float | bytes) -> bytes:
    header = _header(n_cells=len(cells), n_values=len(values), **overrides)
    return header + np.asarray(cells, "<i4").tobytes() + np.asarray(values, "<f8").tobytes()


@pytest.mark.parametrize("message", _messages(), ids=lambda m: m.kind.name)
def test_round_trip_of_every_kind(message: Message) -> None:
    data = encode(message)
    decoded = decode(data, shape=SHAPE)
    assert decoded == message
    assert encode(decoded) == data
    assert decoded.cells.dtype == np.int64 and decoded.values.dtype == np.float64
    assert not decoded.cells.flags.writeable and not decoded.values.flags.writeable


def test_round_trip_is_exact_in_float64() -> None:
    # the fusion must reproduce the centralised map to 1e-9: values and time cross unrounded
    values = np.random.default_rng(5).normal(scale=1e3, size=SHAPE[0] * SHAPE[1])
    message = Message.keyframe(mission=1, origin=0, seq=1, time=np.nextafter(1.0, 2.0), evidence=values.reshape(SHAPE))
    decoded = decode(encode(message))
    assert decoded.time == np.nextafter(1.0, 2.0)
    assert np.array_equal(decoded.values.view(np.uint64), values.view(np.uint64))


def test_header_layout_matches_a_hand_built_struct() -> None:
    message = _evidence(sender=9)
    expected = (
        HEADER.pack(b"SWRM", 1, 1, 0, 42, 9, 3, 17, 12.5, 6, 7, 4, 4)
        + struct.pack("<4i", 0, 5, 20, 41)
        + struct.pack("<4d", -0.25, 1e-300, -7.5, 3.0)
    )
    assert HEADER_SIZE == HEADER.size == 44
    assert encode(message) == expected
    assert len(encode(_messages()[2])) == 44 + 8 * SHAPE[0] * SHAPE[1]


def test_pose_and_intent_helpers_store_flat_cells() -> None:
    pose, intent = _messages()[3:]
    assert (pose.kind, pose.cells.tolist(), pose.values.tolist(), pose.cell()) == (Kind.POSE, [41], [2.0], (5, 6))
    assert (intent.sender, intent.origin, intent.cells.tolist(), intent.values.tolist()) == (3, 4, [15], [15.0])
    assert intent.cell() == (2, 1)
    with pytest.raises(ValueError, match=r"^cell:"):
        _messages()[0].cell()


def test_default_limit_fits_a_1000_by_1000_keyframe() -> None:
    message = Message.keyframe(mission=1, origin=0, seq=1, time=0.0, evidence=np.zeros((1000, 1000)))
    data = encode(message)
    assert len(data) == DEFAULT_MAX_BYTES
    assert decode(data) == message


_REJECTIONS: list[tuple[str, bytes, dict[str, object]]] = [
    ("too_short", b"", {}),
    ("too_short", _header()[:-1], {}),
    ("too_long", bytes(DEFAULT_MAX_BYTES + 1), {}),  # zeros: the length is checked before the magic
    ("too_long", encode(_messages()[2]), {"max_bytes": 100}),
    ("bad_magic", _header(magic=b"SWRN"), {}),
    ("bad_version", _header(version=2), {}),
    ("bad_version", _header(version=0), {}),
    ("bad_kind", _header(kind=0), {}),
    ("bad_kind", _header(kind=5), {}),
    ("bad_flags", _header(flags=FLAG_TAGGED), {}),  # reserved, not implemented: cannot be checked
    ("bad_flags", _header(flags=0x8000), {}),
    ("length_mismatch", _header() + b"\0", {}),
    ("length_mismatch", _crafted([1], [1.0])[:-1], {}),
    ("length_mismatch", _header(n_cells=2**32 - 1), {}),
    ("bad_time", _header(time=float("nan")), {}),
    ("bad_time", _header(time=float("inf")), {}),
    ("bad_time", _header(time=float("-inf")), {}),
    ("bad_seq", _header(seq=2**63), {}),
    ("bad_seq", _header(seq=2**64 - 1), {}),
    ("bad_shape", _header(rows=0), {}),
    ("bad_shape", _header(cols=0), {}),
    ("shape_mismatch", _header(), {"shape": (7, 6)}),
    ("bad_layout", _crafted([1, 2], [1.0]), {}),
    ("bad_layout", _crafted([1], [0.0] * 42, kind=Kind.KEYFRAME), {}),
    ("bad_layout", _crafted([], [0.0] * 41, kind=Kind.KEYFRAME), {}),
    ("bad_layout", _crafted([1, 2], [1.0, 2.0], kind=Kind.POSE), {}),
    ("bad_layout", _crafted([], [], kind=Kind.INTENT), {}),
    ("index_out_of_range", _crafted([42], [1.0]), {}),
    ("index_out_of_range", _crafted([-1], [1.0], kind=Kind.POSE), {}),
    ("duplicate_index", _crafted([3, 9, 3], [1.0, 2.0, 3.0]), {}),
    ("unsorted_index", _crafted([9, 3], [1.0, 2.0]), {}),
    ("not_finite", _crafted([3], [float("nan")]), {}),
    ("not_finite", _crafted([], [0.0] * 41 + [float("-inf")], kind=Kind.KEYFRAME), {}),
]


@pytest.mark.parametrize(("reason", "data", "limits"), _REJECTIONS, ids=[r for r, _, _ in _REJECTIONS])
def test_each_rejection_reason(reason: str, data: bytes, limits: dict[str, object]) -> None:
    with pytest.raises(DecodeError) as raised:
        decode(data, **limits)  # type: ignore[arg-type]
    assert raised.value.reason == reason
    decoder = Decoder(**limits)  # type: ignore[arg-type]
    assert decoder.decode(data) is None
    assert decoder.rejected == {reason: 1}
    assert (decoder.accepted, decoder.total_rejected) == (0, 1)


def test_every_reason_is_documented_and_tested() -> None:
    # the key's and the replay's reasons are triggered in tests/test_codec_security.py
    assert set(REASONS) == {r for r, _, _ in _REJECTIONS} | {"unexpected", "untagged", "bad_tag", "replay"}
    assert comms.codec.__doc__ is not None
    for reason in REASONS:
        assert f"``{reason}``" in comms.codec.__doc__


def test_decoder_survives_anything_and_counts() -> None:
    decoder = Decoder(SHAPE)
    assert decoder.decode(None) is None  # type: ignore[arg-type]  # not even bytes: counted, not raised
    for i, message in enumerate(_messages()):
        data = encode(message)
        assert decoder.decode(bytearray(data) if i % 2 else memoryview(data)) == message
    assert decoder.decode(b"junk") is None
    assert (decoder.accepted, decoder.total_rejected) == (5, 2)
    assert decoder.rejected == {"unexpected": 1, "too_short": 1}


def test_decoder_arguments_fail_loudly() -> None:
    with pytest.raises(ValueError, match=r"^shape:"):
        Decoder((0, 5))
    with pytest.raises(ValueError, match=r"^max_bytes:"):
        Decoder(max_bytes=HEADER_SIZE - 1)
    with pytest.raises(ValueError, match=r"^reason:"):
        DecodeError("no_such_reason")


def test_module_docstring_examples() -> None:
    assert doctest.testmod(comms.codec).failed == 0


def test_encode_refuses_cells_beyond_int32() -> None:
    message = _evidence(shape=(65535, 65535), cells=[2**31], values=[1.0])
    with pytest.raises(ValueError, match=r"^cells:"):
        encode(message)


@pytest.mark.parametrize(
    ("field", "overrides"),
    [
        ("mission", {"mission": -1}),
        ("mission", {"mission": 2**32}),
        ("mission", {"mission": 1.0}),
        ("sender", {"sender": 2**16}),
        ("sender", {"sender": True}),
        ("origin", {"origin": -3, "sender": 1}),
        ("seq", {"seq": 2**64}),
        ("time", {"time": float("nan")}),
        ("time", {"time": float("inf")}),
        ("time", {"time": "1.0"}),
        ("shape", {"shape": (0, 7)}),
        ("shape", {"shape": (6, 2**16)}),
        ("shape", {"shape": (6,)}),
        ("cells", {"cells": [[0, 1], [2, 3]], "values": [1.0, 2.0, 3.0, 4.0]}),
        ("cells", {"cells": [0.0, 1.0], "values": [1.0, 2.0]}),
        ("cells", {"cells": [0, 42], "values": [1.0, 2.0]}),
        ("cells", {"cells": [-1], "values": [1.0]}),
        ("cells", {"cells": [4, 2, 4], "values": [1.0, 2.0, 3.0]}),
        ("values", {"cells": [0, 1], "values": [1.0]}),
        ("values", {"cells": [0], "values": [np.nan]}),
        ("values", {"cells": [0], "values": ["1.0"]}),
    ],
)
def test_message_validation_names_the_field(field: str, overrides: dict[str, object]) -> None:
    with pytest.raises(ValueError, match=rf"^{field}:"):
        _evidence(**overrides)


def test_message_layout_by_kind_is_validated() -> None:
    with pytest.raises(ValueError, match=r"^kind:"):
        Message(9, 1, 1, 1, 1, 0.0, SHAPE, np.zeros(0, int), np.zeros(0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^cells:"):
        Message(Kind.KEYFRAME, 1, 1, 1, 1, 0.0, SHAPE, np.array([0]), np.zeros(42))
    with pytest.raises(ValueError, match=r"^values:"):
        Message(Kind.KEYFRAME, 1, 1, 1, 1, 0.0, SHAPE, np.zeros(0, int), np.zeros(41))
    with pytest.raises(ValueError, match=r"^cells:"):
        Message(Kind.POSE, 1, 1, 1, 1, 0.0, SHAPE, np.array([1, 2]), np.ones(2))
    with pytest.raises(ValueError, match=r"^evidence:"):
        Message.keyframe(mission=1, origin=0, seq=0, time=0.0, evidence=np.zeros(42))
    with pytest.raises(ValueError, match=r"^cell:"):
        Message.pose(mission=1, origin=0, seq=0, time=0.0, shape=SHAPE, cell=(0, 7), phase=0)


def test_message_arrays_are_read_only_copies() -> None:
    cells, values = np.array([1, 2], dtype=np.int32), np.array([0.5, 1.5], dtype=np.float32)
    message = _evidence(cells=cells, values=values)
    cells[0], values[0] = 9, 9.0
    assert message.cells.tolist() == [1, 2] and message.values.tolist() == [0.5, 1.5]
    assert message.cells.dtype == np.int64 and message.values.dtype == np.float64
    with pytest.raises(ValueError, match="read-only"):
        message.values[0] = 1.0
    with pytest.raises(AttributeError):
        message.seq = 3  # type: ignore[misc]


def test_message_equality_is_by_value() -> None:
    message = _evidence()
    assert message == _evidence(cells=np.array(message.cells), values=list(message.values))
    assert message != _evidence(values=[-0.25, 1e-300, -7.5, 3.25])
    assert message != _evidence(cells=[0, 5, 21, 41])
    assert message != _evidence(sender=4)
    assert message != "not a message"
    with pytest.raises(TypeError):
        hash(message)


# NaN and inf (time, values), a negative index, and indices the valid messages already hold (duplicates)
_EDGES = [struct.pack("<d", np.nan), struct.pack("<d", np.inf), *(struct.pack("<i", v) for v in (-1, 0, 5))]


def _mutate(rng: np.random.Generator, data: bytes) -> bytes:
    choice = rng.integers(7)
    if choice == 0:  # flip 1-3 bits anywhere
        buffer = np.frombuffer(data, np.uint8).copy()
        for position in rng.integers(0, len(buffer) * 8, size=rng.integers(1, 4)):
            buffer[position // 8] ^= np.uint8(1 << (position % 8))
        return bytes(buffer)
    if choice == 1:  # flip bits in the header, where most of the checks are
        buffer = np.frombuffer(data, np.uint8).copy()
        position = rng.integers(0, HEADER_SIZE * 8)
        buffer[position // 8] ^= np.uint8(1 << (position % 8))
        return bytes(buffer)
    if choice == 2:
        return data[: rng.integers(0, len(data))]
    if choice == 3:
        return data + rng.bytes(int(rng.integers(1, 64)))
    if choice == 4:  # overwrite a run of bytes
        start = int(rng.integers(0, len(data)))
        return data[:start] + rng.bytes(int(rng.integers(1, 16))) + data[start + 16 :]
    if choice == 5:  # random flips rarely make these: write one over an aligned word
        buffer = bytearray(data)
        start = 4 * int(rng.integers(0, len(data) // 4))
        edge = _EDGES[rng.integers(len(_EDGES))]
        buffer[start : start + len(edge)] = edge
        return bytes(buffer[: len(data)])
    return rng.bytes(int(rng.integers(0, 200)))


# header fields (offset, struct format) that a header-field edit sets to an edge of their range
_FIELDS = [(4, "<B"), (5, "<B"), (6, "<H"), (8, "<I"), (12, "<H"), (14, "<H"), (16, "<Q"), (24, "<d")]
_FIELDS += [(32, "<H"), (34, "<H"), (36, "<I"), (40, "<I")]
_FIELD_EDGES = {
    "<B": [0, 1, 2, 4, 5, 255],
    "<H": [0, 1, 2, 6, 7, 8, 0x8000, 0xFFFF],
    "<I": [0, 1, 2, 4, 41, 42, 2**31, 2**32 - 1],
    "<Q": [0, 1, 2**63 - 1, 2**63, 2**64 - 1],
    "<d": [0.0, -0.0, 1e308, -1e308, 5e-324, float("nan"), float("inf")],
}


def mutate(rng: np.random.Generator, data: bytes, pool: list[bytes]) -> bytes:
    """A mutation of ``data``: one of :func:`_mutate`'s, a splice with another message of ``pool``,
    or a header field set to an edge of its range (or to its value +-1)."""
    choice = rng.integers(10)
    if choice < 7:
        return _mutate(rng, data)
    if choice == 7:  # the head of one message on the tail of another
        other = pool[rng.integers(len(pool))]
        return data[: rng.integers(0, len(data) + 1)] + other[rng.integers(0, len(other) + 1) :]
    buffer = bytearray(data)
    for _ in range(rng.integers(1, 3)):
        offset, form = _FIELDS[rng.integers(len(_FIELDS))]
        (current,) = struct.unpack_from(form, buffer, offset)
        if rng.integers(2) or form == "<d":
            value = _FIELD_EDGES[form][rng.integers(len(_FIELD_EDGES[form]))]
        else:  # a neighbour of the true value, wrapped into the field's range
            value = (current + (1 if rng.integers(2) else -1)) % (1 << (8 * struct.calcsize(form)))
        struct.pack_into(form, buffer, offset, value)
    return bytes(buffer)


FUZZ_SHAPE = (8, 8)
"""A square grid: a :class:`~swarm.fusion.Fusion` over a ``b x b`` map takes messages of it."""


def fuzz_messages(shape: tuple[int, int] = FUZZ_SHAPE) -> list[Message]:
    """Sparse evidence of two origins with rising seqs, a keyframe, a pose and an intent on ``shape``."""
    rng = np.random.default_rng(7)
    n = shape[0] * shape[1]
    out = []
    for seq in range(1, 7):
        for origin in (1, 2):
            cells = np.sort(rng.choice(n, size=int(rng.integers(1, 12)), replace=False))
            out.append(
                Message.evidence(
                    mission=42,
                    origin=origin,
                    seq=seq,
                    time=float(seq),
                    shape=shape,
                    cells=cells,
                    values=rng.normal(size=cells.size),
                )
            )
    out.append(Message.keyframe(mission=42, origin=3, seq=1, time=7.0, evidence=rng.normal(size=shape)))
    out.append(Message.pose(mission=42, origin=1, seq=1, time=7.0, shape=shape, cell=(2, 3), phase=1))
    out.append(Message.intent(mission=42, origin=2, seq=1, time=7.0, shape=shape, cell=(7, 0), scans=15))
    return out


def fusion_receiver() -> Fusion:
    """Drone 0's fusion state over a fresh map of :data:`FUZZ_SHAPE`."""
    return Fusion(0, ThreatMap(SearchParams(b=FUZZ_SHAPE[0])))


def apply(fusion: Fusion, message: Message) -> None:
    """Fuse ``message`` as a receiver does: whatever the decoder accepts, Fusion takes without raising."""
    if message.kind in (Kind.EVIDENCE, Kind.KEYFRAME):
        fusion.receive(message_to_update(message))


def test_fuzz_no_exception_escapes_and_accepted_bytes_re_encode_to_themselves() -> None:
    rng = np.random.default_rng(20240611)
    valid = [encode(m) for m in _messages()]
    decoder = Decoder(SHAPE, max_bytes=max(map(len, valid)) + 16)  # so that some extensions are too long
    n = 20_000
    for i in range(n):
        data = _mutate(rng, valid[i % len(valid)])
        message = decoder.decode(data)
        if message is not None:
            assert encode(message) == data
            assert decode(encode(message)) == message
    assert decoder.accepted + decoder.total_rejected == n
    assert decoder.rejected["unexpected"] == 0
    assert decoder.accepted > 1000 and decoder.total_rejected > 1000
    # the mutations reach every check, not just the first ones
    assert set(decoder.rejected) == set(REASONS) - {"unexpected", "untagged", "bad_tag", "replay"}, decoder.rejected


def test_fuzz_100k_mutations_never_raise_and_a_rejection_never_changes_the_map() -> None:
    # the bound: >= 10^5 mutated valid messages through the decoder, none raising, the map a
    # receiver fuses the accepted ones into unchanged by every rejected one
    rng = np.random.default_rng(1_000_003)
    valid = [encode(m) for m in fuzz_messages()]
    decoder = Decoder(FUZZ_SHAPE, max_bytes=max(map(len, valid)) + 16)
    fusion = fusion_receiver()
    logodds = fusion.threat_map.logodds
    n = 100_000
    for i in range(n):
        data = mutate(rng, valid[i % len(valid)], valid)
        before = logodds.tobytes()
        message = decoder.decode(data)  # never raises: an escaping exception fails the test
        if message is None:
            assert logodds.tobytes() == before
            continue
        assert encode(message) == data
        apply(fusion, message)  # raises if Fusion refuses what the decoder accepted
    assert decoder.accepted + decoder.total_rejected == n
    assert decoder.rejected["unexpected"] == 0
    assert set(decoder.rejected) <= set(REASONS)
    assert decoder.total_rejected > n // 2 and decoder.accepted > n // 20
    # every check without a key is reached
    assert set(decoder.rejected) == set(REASONS) - {"unexpected", "untagged", "bad_tag", "replay"}, decoder.rejected
    assert np.all(np.isfinite(logodds))
