"""The HMAC-SHA256 tag and the replay check of the wire format."""

from __future__ import annotations

import numpy as np
import pytest

from comms.codec import TAG_SIZE, DecodeError, Decoder, decode, encode
from comms.message import Message

KEY = b"mission-42-secret-key-0123456789"
SHAPE = (12, 10)


def _evidence(seq: int = 5, origin: int = 3, sender: int | None = None) -> Message:
    return Message.evidence(
        mission=42,
        origin=origin,
        sender=sender,
        seq=seq,
        time=7.5,
        shape=SHAPE,
        cells=[1, 4, 9],
        values=[0.5, -2.0, 3.25],
    )


def test_tagged_round_trip_and_tag_layout():
    message = _evidence()
    plain, tagged = encode(message), encode(message, KEY)
    assert len(tagged) == len(plain) + TAG_SIZE
    assert tagged[6:8] == b"\x01\x00"  # flags: TAGGED
    assert decode(tagged, key=KEY) == message


@pytest.mark.parametrize(
    ("data", "key", "reason"),
    [
        (encode(_evidence(), b"another key of the same length!!"), KEY, "bad_tag"),
        (encode(_evidence()), KEY, "untagged"),
        (encode(_evidence(), KEY), None, "bad_flags"),  # a receiver without a key cannot check a tag
        (encode(_evidence(), KEY)[:-1], KEY, "length_mismatch"),
    ],
)
def test_rejections(data, key, reason):
    with pytest.raises(DecodeError) as error:
        decode(data, key=key)
    assert error.value.reason == reason
    decoder = Decoder(SHAPE, key=key)
    assert decoder.decode(data) is None and decoder.rejected == {reason: 1}


def test_any_changed_byte_breaks_the_tag():
    data = bytearray(encode(_evidence(), KEY))
    decoder = Decoder(SHAPE, key=KEY)
    for i in range(len(data)):
        forged = bytearray(data)
        forged[i] ^= 0x01
        assert decoder.decode(bytes(forged)) is None
    assert decoder.accepted == 0 and decoder.total_rejected == len(data)
    assert decoder.rejected["bad_tag"] > len(data) // 2


def test_fuzz_mutated_tagged_messages_are_never_accepted():
    rng = np.random.default_rng(2)
    original = encode(_evidence(), KEY)
    decoder = Decoder(SHAPE, key=KEY)
    accepted_other = 0
    for _ in range(20_000):
        data = bytearray(original)
        for _ in range(rng.integers(1, 4)):
            data[rng.integers(len(data))] = rng.integers(256)
        result = decoder.decode(bytes(data))
        accepted_other += result is not None and bytes(data) != original
    assert accepted_other == 0
    assert decoder.rejected["unexpected"] == 0


def test_replays_are_rejected_per_origin_and_channel():
    decoder = Decoder(SHAPE, key=KEY, reject_replays=True)
    first = encode(_evidence(seq=5), KEY)
    assert decoder.decode(first) is not None
    assert decoder.decode(first) is None  # the same bytes again
    assert decoder.decode(encode(_evidence(seq=4), KEY)) is None  # an older one
    assert decoder.decode(encode(_evidence(seq=5, sender=7), KEY)) is None  # relayed copy of a known one
    assert decoder.rejected == {"replay": 3}
    assert decoder.decode(encode(_evidence(seq=6), KEY)) is not None
    assert decoder.decode(encode(_evidence(seq=1, origin=4), KEY)) is not None  # another origin counts apart
    pose = Message.pose(mission=42, origin=3, seq=1, time=8.0, shape=SHAPE, cell=(1, 1), phase=1)
    assert decoder.decode(encode(pose, KEY)) is not None  # poses count apart from evidence


def test_without_replay_check_duplicates_pass():
    decoder = Decoder(SHAPE, key=KEY)
    data = encode(_evidence(), KEY)
    assert decoder.decode(data) is not None and decoder.decode(data) is not None
